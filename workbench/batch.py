"""Batch evaluation of CasADi Functions over N samples, without a Python loop or DM copies.

``Function.map(N)`` evaluates a Function on N columns in C++; CasADi's buffer interface
(``Function.buffer()``) then lets numpy memory be its input and output directly. An
``(N, k)`` C-ordered array is the column-major ``(k, N)`` matrix the map expects, and
the ``(rows, N*cols)`` output is written into an ``(N, cols, rows)`` array. Converting
through ``DM`` instead costs more than the evaluation itself for small expressions.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import casadi as ca
import numpy as np

_ARITIES = {(1, 1), (1, 2), (2, 1), (3, 1)}  # (inputs, outputs) with a call of their own in single()


class BatchFunction:
    """A CasADi Function evaluated on one sample or on N samples at once.

    Inputs: one array per Function input, each ``(k_i,)`` for one sample or ``(N, k_i)``
    for N samples (scalar inputs may be ``()`` / ``(N,)``). Each output comes back as
    ``(rows, cols)``, ``(rows,)`` for a column, or with a leading N; a Function with
    several outputs returns a tuple.

    Each thread evaluates in buffers of its own (a ``threading.local``): the app's threads
    or a Dask worker's may call one robot at once, and a buffer written by one thread
    between another's input and output copies would hand it a wrong result silently. A
    ``FunctionBuffer`` holds its own work memory (``checkout``), so the evaluations
    themselves do not share state.
    """

    def __init__(self, f: ca.Function) -> None:
        self.f = f
        self._local = threading.local()  # .buffers: {N: binding}; .single: the one-sample call
        self.in_sizes = [f.numel_in(i) for i in range(f.n_in())]
        self.shapes = [f.size_out(i) for i in range(f.n_out())]  # asked once: each query costs microseconds

    def _buffer(self, N: int):
        """This thread's CasADi buffer for N samples, bound once to numpy arrays it reads and
        writes: binding (``set_arg``, ``set_res``) costs 2-4 us a call through SWIG, copying
        a sample in and out a fraction of that."""
        buffers = self._local.__dict__.setdefault("buffers", {})
        if N not in buffers:
            buf, evaluate = (self.f if N == 1 else self.f.map(N)).buffer()
            ins = [np.empty(N * k) for k in self.in_sizes]
            outs = [np.empty((N, cols, rows)) for rows, cols in self.shapes]
            for i, a in enumerate(ins):
                buf.set_arg(i, memoryview(a))
            for i, out in enumerate(outs):
                buf.set_res(i, memoryview(out))
            buffers[N] = (buf, evaluate, ins, outs)
        return buffers[N]

    def single(self, shapes: tuple[tuple[int, ...], ...], otherwise: Callable[..., object]) -> Callable[..., object]:
        """The shortest call from Python for one sample: ``call(*arrays)`` for numpy arrays of
        exactly ``shapes`` (one per input, each of its input's size) returns the outputs as
        fresh arrays, ``(rows,)`` for a column, else ``(rows, cols)``, a tuple for several;
        anything else (another type or shape) goes to ``otherwise(*arrays)``, the caller's
        general path.

        Measured on a UR5's compiled mass matrix (min over many calls): 1.9 us a call, of which
        the copy of q into the bound input 0.3, the trigger of CasADi's buffer 0.45 (0.2 of it
        the trigger alone), the copy of the output 0.5 (returned arrays are the caller's: the
        next call does not overwrite them), the checks and this thread's binding the rest.
        A ctypes call into the compiled library costs 0.9-1.4 us for the trigger alone, and
        binding the caller's arrays (``set_arg``) 2-3 us: both slower than the copies."""
        if len(shapes) != len(self.in_sizes) or any(
            int(np.prod(s)) != k for s, k in zip(shapes, self.in_sizes, strict=True)
        ):
            raise ValueError(f"{self.f.name()}: shapes {shapes} do not hold inputs of sizes {self.in_sizes}")
        local, ndarray, bind = self._local, np.ndarray, self._bind_single
        if any(len(s) > 1 for s in shapes) or (len(shapes), len(self.shapes)) not in _ARITIES:
            return self._single_general(shapes, otherwise)
        if len(shapes) == 1:  # fk, jacobian, mass_matrix, gravity, skeleton; kinematics
            (s0,) = shapes
            if len(self.shapes) == 1:

                def call(a):
                    if type(a) is not ndarray or a.shape != s0:
                        return otherwise(a)
                    try:
                        evaluate, i0, v0 = local.flat
                    except AttributeError:
                        evaluate, i0, v0 = bind()
                    i0[...] = a
                    evaluate()
                    return v0.copy()

                return call

            def call(a):
                if type(a) is not ndarray or a.shape != s0:
                    return otherwise(a)
                try:
                    evaluate, i0, v0, v1 = local.flat
                except AttributeError:
                    evaluate, i0, v0, v1 = bind()
                i0[...] = a
                evaluate()
                return v0.copy(), v1.copy()

            return call
        if len(shapes) == 2:  # jdot_dq, coriolis, nonlinear_effects
            s0, s1 = shapes

            def call(a, b):
                if type(a) is not ndarray or type(b) is not ndarray or a.shape != s0 or b.shape != s1:
                    return otherwise(a, b)
                try:
                    evaluate, i0, i1, v0 = local.flat
                except AttributeError:
                    evaluate, i0, i1, v0 = bind()
                i0[...] = a
                i1[...] = b
                evaluate()
                return v0.copy()

            return call
        s0, s1, s2 = shapes  # inverse_dynamics, forward_dynamics, regressor

        def call(a, b, c):
            if (
                type(a) is not ndarray
                or type(b) is not ndarray
                or type(c) is not ndarray
                or a.shape != s0
                or b.shape != s1
                or c.shape != s2
            ):
                return otherwise(a, b, c)
            try:
                evaluate, i0, i1, i2, v0 = local.flat
            except AttributeError:
                evaluate, i0, i1, i2, v0 = bind()
            i0[...] = a
            i1[...] = b
            i2[...] = c
            evaluate()
            return v0.copy()

        return call

    def _single_general(
        self, shapes: tuple[tuple[int, ...], ...], otherwise: Callable[..., object]
    ) -> Callable[..., object]:
        """:meth:`single` for any number of inputs and outputs and inputs of any shape."""
        local, ndarray, bind = self._local, np.ndarray, self._bind_single

        def call(*arrays):
            if len(arrays) != len(shapes):
                return otherwise(*arrays)
            for a, s in zip(arrays, shapes):  # noqa: B905 (same lengths)
                if type(a) is not ndarray or a.shape != s:
                    return otherwise(*arrays)
            try:
                evaluate, ins, views = local.single
            except AttributeError:
                bind()
                evaluate, ins, views = local.single
            for dst, a in zip(ins, arrays):  # noqa: B905
                dst[...] = a.reshape(-1)
            evaluate()
            if len(views) == 1:
                return views[0].copy()
            return tuple([v.copy() for v in views])

        return call

    def _bind_single(self):
        _, evaluate, ins, bound = self._buffer(1)
        # each output as the caller gets it: (rows,) for a column, else (rows, cols)
        views = [out[0, 0] if cols == 1 else out[0].T for out, (_, cols) in zip(bound, self.shapes)]  # noqa: B905
        self._local.single = (evaluate, ins, views)
        self._local.flat = (evaluate, *ins, *views)  # what the calls of single() unpack
        return self._local.flat

    def __call__(self, *args: np.ndarray, batch: bool | None = None) -> np.ndarray:
        # the hot path of every numpy call of a robot: a few microseconds on top of the
        # evaluation for one state, so nothing is converted, checked or bound twice
        arrays = [np.asarray(a, dtype=float) for a in args]
        if len(arrays) != len(self.in_sizes):
            raise ValueError(f"{self.f.name()}: expected {len(self.in_sizes)} inputs, got {len(arrays)}")
        first = arrays[0]
        if batch is None:
            batch = first.ndim == 2 or (self.in_sizes[0] == 1 and first.ndim == 1 and first.size != 1)
        N = first.shape[0] if batch else 1
        for a, k in zip(arrays, self.in_sizes):  # noqa: B905 (same lengths, checked above)
            if a.size != N * k:
                raise ValueError(
                    f"{self.f.name()}: inputs must hold {k} values per sample for {N} samples, got shape {a.shape}"
                )
        if not N:
            outs = [np.empty((0, cols, rows)) for rows, cols in self.shapes]
        else:
            _, evaluate, ins, bound = self._buffer(N)
            for dst, a in zip(ins, arrays):  # noqa: B905
                dst[:] = a.reshape(-1)  # C order: sample after sample, as the map reads them
            evaluate()
            outs = [out.copy() for out in bound]
        results = []
        for out, (_, cols) in zip(outs, self.shapes):  # noqa: B905
            out = out.transpose(0, 2, 1)
            if cols == 1:
                out = out[:, :, 0]
            results.append(out if batch else out[0])
        return results[0] if len(results) == 1 else tuple(results)


class PinnedFunction:
    """A CasADi Function with numpy input and output arrays bound once, for tight loops.

    ``inputs[i]`` and ``outputs[i]`` are numpy arrays (column-major data of each argument)
    that stay bound to the Function's buffers: write the inputs, call, read the outputs.
    One call costs about a microsecond, against tens for a call with conversions.
    """

    def __init__(self, f: ca.Function, shared: dict[int, np.ndarray] | None = None) -> None:
        """``shared``: input index -> an array (float, contiguous, of the input's size) bound
        instead of a new one, e.g. another pinned Function's input, so that a loop writes
        it once for both."""
        self.f = f
        self.buf, self.evaluate = f.buffer()  # evaluate(): the call without a Python wrapper
        shared = shared or {}
        self.inputs = [shared.get(i, np.zeros(f.numel_in(i))) for i in range(f.n_in())]
        for i, a in enumerate(self.inputs):
            if a.dtype != np.float64 or a.size != f.numel_in(i) or not a.flags.c_contiguous:
                raise ValueError(f"input {i} of {f.name()} wants {f.numel_in(i)} contiguous floats")
        self.outputs = [np.zeros(f.numel_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.inputs):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self.buf.set_res(i, memoryview(a))

    def __call__(self) -> None:
        self.evaluate()

    def output_matrix(self, i: int) -> np.ndarray:
        """Output ``i`` as a (rows, cols) view (CasADi stores column-major)."""
        rows, cols = self.f.size_out(i)
        return self.outputs[i].reshape(cols, rows).T


class FieldsOnly:
    """Mixin of frozen dataclasses that cache CasADi Functions in their ``__dict__``
    (``cached_property``, batch buffers): pickled, they carry their fields alone, and the
    caches are built again on first use where they are unpickled (a worker process)."""

    def __getstate__(self) -> dict:
        from dataclasses import fields

        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
