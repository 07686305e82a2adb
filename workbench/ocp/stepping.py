r"""Loops of steps, shared by the IK and the closed-loop simulation.

A loop runs ``step(x, u) -> (x_next, log)`` over the rows ``u`` of an input table from a
state ``x0``. Where the step is one expression (a closed-form resolver or control law) the
loop is a chain of CasADi ``mapaccum`` (:func:`run_chunked`). Where each step solves a QP,
the step is split into a :class:`QPStep`: ``terms(x, u)`` gives the assembled QP (H, g, A,
b, lb, ub and each limit's lb, ub) and ``advance(x, u, z)`` the next state and the log row
from its solution z. :func:`run_qp_loop` evaluates both through pinned buffers around a
solver kept across steps (proxsuite warm-started, or a qpsolvers backend);
:meth:`QPStep.in_graph` puts a CasADi conic plugin between them and gives back one step
for :func:`run_chunked`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..batch import BatchFunction, PinnedFunction
from . import qp as qpmod

CHUNK = 2048
DIVERGED = 1e6  # |q| or |dq| beyond this (or not finite): a loop has run away (IK, control, the live page)
QP_OUTPUTS = ("H", "g", "A", "b", "lb", "ub", "C", "lC", "uC")  # then lb_<limit>, ub_<limit> of each bound
FIRST_LIMIT = len(QP_OUTPUTS)


_LOOPS: dict[tuple, BatchFunction] = {}


def worth_compiling(step: ca.Function | QPStep, steps: int, expanded: int | None = None, loop: bool = True) -> bool:
    """Whether a loop of ``steps`` calls of ``step`` should run compiled by default: a C
    compiler is there, and the libraries are cached (then they are free) or compiling them
    costs less than interpreting the loop. ``expanded``: the step's instructions with the
    calls it makes counted in full (a call is one instruction of ``step``); ``loop``: false
    for a Function compiled alone and mapped over a batch (not a mapaccum chunk)."""
    from ..compiled import cache_folder, compiler, function_key, key_of, pays

    if compiler() is None:
        return False
    folder = cache_folder()
    if isinstance(step, QPStep) or not loop:
        functions = [step.terms, step.advance] if isinstance(step, QPStep) else [step]
        libraries = [folder / f"{f.name()}-{function_key(f)}.so" for f in functions]
    else:
        functions = [step]
        key = key_of(step.serialize().encode(), "mapaccum", min(CHUNK, steps))
        libraries = [folder / f"mapaccum_{step.name()}-{key}.so"]
    if all(lib.is_file() for lib in libraries):
        return True
    size = sum(f.n_instructions() for f in functions)
    return pays(size, steps, len(functions), expanded)


def _chunk_loop(step: ca.Function, size: int, compiled: bool) -> BatchFunction:
    """The ``mapaccum`` of ``size`` steps, built once per step Function (keyed by its
    serialization): building it takes longer than running a 30 s loop compiled. Compiled,
    the library's cache key is the step's serialization and ``size``, so a cached loop is
    found without generating its C code."""
    import hashlib

    from ..compiled import compiler

    cc = compiler() if compiled else None  # a loop compiled once is not taken where no compiler is found now
    serial = step.serialize().encode()
    key = (hashlib.sha256(serial).hexdigest(), size, compiled, cc)
    if key not in _LOOPS:
        from ..compiled import cached, key_of

        library = key_of(serial, "mapaccum", size, "O1")
        loop = cached(f"mapaccum_{step.name()}", library) if compiled else None  # on disk: not built again
        if loop is None:
            loop = step.mapaccum(size)
            if compiled:  # the loop as C (workbench.compiled: cached on disk, interpreted without a compiler)
                from ..compiled import compiled as to_c

                loop = to_c(loop, library, bodies="O1")  # -O1: a fifth of -O2's gcc time
        if len(_LOOPS) >= 32:
            _LOOPS.pop(next(iter(_LOOPS)))
        _LOOPS[key] = BatchFunction(loop)
    return _LOOPS[key]


def run_chunked(
    step: ca.Function, x0: np.ndarray, U: np.ndarray, chunk: int = CHUNK, compiled: bool = False
) -> np.ndarray:
    """Run ``step(x, u) -> (x_next, log)`` over the rows of ``U`` (N, nu) from ``x0``: (N, nlog).

    One ``mapaccum`` of ``chunk`` steps is built and chained (building one over all N
    steps costs more than running it: its construction grows faster than linearly);
    the last chunk is padded with the last input and its extra steps dropped. ``compiled``:
    the chunk's loop runs as compiled C.
    """
    size = min(chunk, len(U))
    run = _chunk_loop(step, size, compiled)
    logs, x = [], np.asarray(x0, dtype=float)
    for start in range(0, len(U), size):
        part = U[start : start + size]
        if len(part) < size:
            part = np.vstack([part, np.repeat(part[-1:], size - len(part), axis=0)])
        X, log = run(x, np.ascontiguousarray(part), batch=False)
        keep = min(size, len(U) - start)
        logs.append(np.asarray(log)[:, :keep].T)
        x = np.asarray(X)[:, keep - 1]
    return np.vstack(logs)


def runaway(logs: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(N,) rows where a loop ran away: a log row not finite, or a state beyond DIVERGED."""
    return ~np.isfinite(logs).all(axis=1) | (np.abs(states).max(axis=1) > DIVERGED)


def timed(run: Callable[[], np.ndarray], N: int) -> tuple[np.ndarray, float]:
    """``run()`` and its time per step [us] over N steps."""
    t0 = time.perf_counter()
    out = run()
    return out, (time.perf_counter() - t0) / N * 1e6


@dataclass(frozen=True)
class QPStep:
    """A step that solves a QP: ``terms(x, u)`` -> H, g, A, b, lb, ub, C, l, u, then lb and ub of
    each limit; ``advance(x, u, z)`` -> (x_next, log)."""

    terms: ca.Function
    advance: ca.Function
    H_constant: bool = False  # H depends on neither input: proxsuite gets it once

    @classmethod
    def build(
        cls,
        x: ca.SX,
        u: ca.SX,
        qp: qpmod.QPTerms,
        z: ca.SX,
        x_next: ca.SX,
        log: ca.SX,
        names: tuple[str, str] = ("x_next", "log"),
    ) -> QPStep:
        """From the symbols x, u, the assembled QP and, as expressions of x, u and the
        solution symbol z, the next state and the log row (or what ``names`` says they are)."""
        each = [ca.densify(ca.SX(v)) for b in qp.bounds for v in (b.lb, b.ub)]
        outs = [*QP_OUTPUTS, *(f"{side}_{b.name}" for b in qp.bounds for side in ("lb", "ub"))]
        terms = ca.Function("qp_terms", [x, u], [*qp.outputs(), *each], ["x", "u"], outs)
        advance = ca.Function("advance", [x, u, z], [ca.densify(x_next), ca.densify(log)], ["x", "u", "z"], list(names))
        return cls.of(terms, advance)

    @classmethod
    def of(cls, terms: ca.Function, advance: ca.Function) -> QPStep:
        """The step of these two Functions (H handed to the solver once where it is constant)."""
        H_constant = not any(terms.sparsity_jac(i, 0).nnz() for i in range(terms.n_in()))
        return cls(terms, advance, H_constant)

    def compiled(self) -> QPStep:
        """The same step with both Functions compiled (:mod:`workbench.compiled`)."""
        from ..compiled import compiled

        return QPStep(compiled(self.terms), compiled(self.advance), self.H_constant)

    @property
    def n(self) -> int:
        return self.terms.size_out(0)[0]

    @property
    def n_eq(self) -> int:
        return self.terms.size_out(2)[0]

    @property
    def n_in(self) -> int:
        return self.terms.size_out(6)[0]

    def hessian_is_constant(self) -> bool:
        """True when H depends on neither input (then it is handed to proxsuite once)."""
        return self.H_constant

    def in_graph(self, plugin: str, eps_abs: float) -> ca.Function:
        """(x, u) -> (x_next, [log, |A z - b|_inf, max bound excess]) with the QP solved by the
        CasADi conic ``plugin`` inside the graph (check the last two columns afterwards)."""
        x, u = ca.MX.sym("x", self.terms.size_in(0)), ca.MX.sym("u", self.terms.size_in(1))
        H, g, A, b, lb, ub, C, low, up = self.terms(x, u)[:FIRST_LIMIT]
        # crossed bounds (limits that cannot all hold) would stop the plugin with an error:
        # it gets ub >= lb, and the excess of its solution over the true bounds reports them
        z = qpmod.conic_solution([H, g, A, b, lb, ca.fmax(ub, lb), C, low, ca.fmax(up, low)], plugin, eps_abs)
        x_next, log = self.advance(x, u, z)
        residual = ca.mmax(ca.fabs(A @ z - b)) if self.n_eq else ca.MX(0)
        excess = ca.mmax(ca.fmax(lb - z, z - ub))
        if self.n_in:
            Cz = C @ z
            excess = ca.fmax(excess, ca.mmax(ca.fmax(low - Cz, Cz - up)))
        slack = ca.vertcat(residual, excess)
        return ca.Function("qp_step", [x, u], [x_next, ca.vertcat(log, slack)])


@dataclass(frozen=True)
class BlockingBound:
    """What makes a step's QP infeasible: ``z`` the solution of its equality-constrained
    problem without bounds, ``index`` the entry of z furthest outside its bounds [lb, ub],
    ``limit`` the name of the limit that sets the broken side, and ``row_excess`` the
    largest excess of an inequality row (0 without rows)."""

    z: np.ndarray
    index: int
    excess: float
    lb: float
    ub: float
    limit: str
    row_excess: float


def blocking_bound(terms: PinnedFunction) -> BlockingBound:
    """The :class:`BlockingBound` of the QP whose numbers ``terms`` (a pinned
    :attr:`QPStep.terms`) hold."""
    H, A, C = terms.output_matrix(0), terms.output_matrix(2), terms.output_matrix(6)
    g, b, lb, ub, low, up = (terms.outputs[i] for i in (1, 3, 4, 5, 7, 8))
    n, k = H.shape[0], A.shape[0]
    kkt = np.block([[H, A.T], [A, np.zeros((k, k))]])
    z = np.linalg.lstsq(kkt, np.concatenate([-g, b]), rcond=None)[0][:n]
    over = np.maximum(lb - z, z - ub)
    i = int(np.argmax(over))
    names = [terms.f.name_out(j)[3:] for j in range(FIRST_LIMIT, terms.f.n_out(), 2)]
    each = np.array([terms.outputs[j : j + 2] for j in range(FIRST_LIMIT, terms.f.n_out(), 2)])  # (limits, 2, n)
    lowest = lb[i] - z[i] > z[i] - ub[i]
    which = int(np.argmax(each[:, 0, i])) if lowest else int(np.argmin(each[:, 1, i]))
    rows = np.maximum(low - C @ z, C @ z - up) if C.shape[0] else np.zeros(1)
    return BlockingBound(z, i, float(over[i]), float(lb[i]), float(ub[i]), names[which], float(rows.max()))


def step_solver(solver: str, n: int, n_eq: int, eps_abs: float, H_constant: bool, n_in: int = 0):
    """A solver kept across the steps of a loop: proxsuite (warm) or a qpsolvers backend."""
    if solver == "proxsuite":
        return qpmod.ProxsuiteSolver(n, n_eq, eps_abs, H_constant, n_in)
    return qpmod.QpsolversSolver(solver, eps_abs)


def run_qp_loop(
    step: QPStep,
    x0: np.ndarray,
    U: np.ndarray,
    solver: str,
    eps_abs: float,
    on_fail: Callable[[int, str, PinnedFunction], Exception],
) -> tuple[np.ndarray, dict[str, int], float]:
    """Run ``step`` over the rows of U from x0, one QP per row: (log (N, nlog), status
    counts, time per step [us]). ``on_fail(k, status, terms)`` makes the error raised when
    the QP of row k has no solution (``terms`` holds that QP's numbers)."""
    terms = PinnedFunction(step.terms)
    xin, uin = terms.inputs
    advance = PinnedFunction(step.advance, {0: xin, 1: uin})  # x and u written once for both
    az = advance.inputs[2]
    H, A, C = terms.output_matrix(0), terms.output_matrix(2), terms.output_matrix(6)
    g, b, lb, ub, low, up = (terms.outputs[i] for i in (1, 3, 4, 5, 7, 8))
    x_next, row = advance.outputs
    n_in = step.n_in  # a SWIG call: once, not per step
    solver = step_solver(solver, step.n, step.n_eq, eps_abs, step.hessian_is_constant(), n_in)
    solve = solver.bind(H, g, A, b, lb, ub, C, low, up) if n_in else solver.bind(H, g, A, b, lb, ub)
    evaluate_terms, evaluate_advance = terms.evaluate, advance.evaluate
    N = len(U)
    log = np.empty((N, row.size))
    status = None
    xin[:] = x0
    t0 = time.perf_counter()
    for k in range(N):
        uin[:] = U[k]
        evaluate_terms()
        z, status = solve()
        if z is None:
            raise on_fail(k, status, terms)
        az[:] = z
        evaluate_advance()
        log[k] = row
        xin[:] = x_next
    step_us = (time.perf_counter() - t0) / N * 1e6
    return log, ({status: N} if N else {}), step_us  # a solver says its one status of a solution


def in_graph_failures(logs: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Rows of an :meth:`QPStep.in_graph` log whose solution breaks the equality (relative
    to ``scale``) or a bound, or is not finite."""
    return ~np.isfinite(logs).all(axis=1) | (logs[:, -2] > 1e-6 * scale) | (logs[:, -1] > 1e-7 * scale)


def run_loop(
    step: ca.Function | QPStep,
    x0: np.ndarray,
    U: np.ndarray,
    *,
    solver: str = "proxsuite",
    eps_abs: float = 1e-9,
    on_fail: Callable[[int, str, PinnedFunction], Exception] | None = None,
    state_of: Callable[[np.ndarray], np.ndarray] | None = None,
    scale: Callable[[np.ndarray], np.ndarray] | None = None,
    compiled: bool | None = False,
    expanded: int | None = None,
) -> tuple[np.ndarray, dict[str, int], float, bool]:
    """The one driver of IK and control loops: ``step`` over the rows of U from x0, as a
    chain of ``mapaccum`` (a closed-form Function; ``compiled``: as C), or one QP per row
    (a :class:`QPStep`): through a CasADi conic plugin inside the graph where ``solver`` is
    ``casadi:<plugin>``, else a solver kept warm. Returns (log (N, nlog), status counts, time
    per step [us], whether the step ran as compiled C: what ``compiled=None`` chose). A QP without a solution at row k raises ``on_fail(k, status, terms)``
    (``terms`` holds that QP's numbers; for the in-graph path, rebuilt from the state
    ``state_of(log row)`` and row k, the rows judged against ``scale(logs)``). ``compiled``
    None: as :func:`worth_compiling` judges (``expanded``: the step's instructions with its
    calls in full)."""
    N = len(U)
    if compiled is None:
        compiled = worth_compiling(step, N, expanded)
    from ..compiled import compiler

    ran = bool(compiled) and compiler() is not None  # asked for without a compiler: interpreted (one line says so)
    if not isinstance(step, QPStep):
        logs, step_us = timed(lambda: run_chunked(step, x0, U, compiled=compiled), N)
        return logs, {}, step_us, ran
    if compiled:
        step = step.compiled()
    plugin = qpmod.casadi_plugin(solver)
    if not plugin:
        return (*run_qp_loop(step, x0, U, solver, eps_abs, on_fail), ran)
    logs, step_us = timed(lambda: run_chunked(step.in_graph(plugin, eps_abs), x0, U), N)
    bad = in_graph_failures(logs, scale(logs[:, :-2]) if scale else np.ones(N))
    if bad.any():
        k = int(np.argmax(bad))
        terms = PinnedFunction(step.terms)  # that step's QP again, to say why
        terms.inputs[0][:] = state_of(logs[k, :-2])
        terms.inputs[1][:] = U[k]
        terms()
        raise on_fail(k, f"{plugin} infeasible", terms)
    return logs[:, :-2], {qpmod.IN_GRAPH_SOLVED: N}, step_us, ran
