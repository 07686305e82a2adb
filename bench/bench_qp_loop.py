"""Benchmark: the workbench's proxsuite loop against a raw warm proxsuite loop on the same QPs.

For each problem (``torque-limits``: the SCARA's torque QP, 8 variables, 4 equalities,
30,001 steps; ``qp-limits``: the planar 3R arm's QP IK), the stage runs once with the
solver wrapped to record every QP it is handed (H, g, A, b, and the stacked rows of C
with l and u: the bounds as rows C = I over the inequalities, as the workbench passes
them) and the solution it gave. Then, in one run, in turn, ``--repeats`` times each:

- the workbench loop (``run_qp_loop``: the QP's terms evaluated, proxsuite updated and
  warm-started, the step advanced), its time per step (``step_us``, the loop alone);
- a raw loop over the recorded QPs: one ``proxsuite.proxqp.dense.QP`` initialized with the
  first, then ``update`` (H only where it changes) and ``solve`` for each, warm-started
  from the previous result as the workbench sets it, the solution read.

The ratio is workbench / raw (1 would be the solver's floor; the workbench step also
evaluates the QP's terms and the next state). The raw loop's solutions are checked
against the workbench's. Wall time, best of ``--repeats``.

    python bench/bench_qp_loop.py [--repeats 3] [--problems torque-limits qp-limits]
"""

from __future__ import annotations

import argparse
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import proxsuite

from workbench.ocp import qp as qpmod
from workbench.ocp import stepping
from workbench.solve import execute, read

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"


class Recorder:
    """A :class:`~workbench.ocp.qp.ProxsuiteSolver` that keeps a copy of each QP it is
    handed (bounds stacked over the inequality rows) and of its solution."""

    def __init__(self, n, n_eq, eps_abs, H_constant, n_in):
        self.solver = qpmod.ProxsuiteSolver(n, n_eq, eps_abs, H_constant, n_in)
        self.n, self.n_eq, self.eps, self.H_constant = n, n_eq, eps_abs, H_constant
        self.qps, self.z = [], []

    def bind(self, H, g, A, b, lb, ub, C=None, l=None, u=None):
        solve = self.solver.bind(H, g, A, b, lb, ub, C, l, u)

        def step():
            Cs = np.vstack([np.eye(self.n), C]) if C is not None else np.eye(self.n)
            lo = np.concatenate([lb, l]) if C is not None else np.array(lb)
            up = np.concatenate([ub, u]) if C is not None else np.array(ub)
            self.qps.append([np.array(H), np.array(g), np.array(A), np.array(b), np.ascontiguousarray(Cs), lo, up])
            z, status = solve()
            self.z.append(None if z is None else np.array(z))
            return z, status

        return step


def record(job) -> Recorder:
    """Run ``job`` with its proxsuite solver recording; the recorder of its (last) QP loop."""
    made = []
    original = stepping.step_solver

    def recording(solver, n, n_eq, eps_abs, H_constant, n_in=0):
        assert solver == "proxsuite", solver
        made.append(Recorder(n, n_eq, eps_abs, H_constant, n_in))
        return made[-1]

    stepping.step_solver = recording
    try:
        execute(job)
    finally:
        stepping.step_solver = original
    return made[0]


def workbench_step_us(job) -> float:
    """The step time [us] of the job's proxsuite loop (the loop alone, as run_qp_loop times it)."""
    times = []
    original = stepping.run_qp_loop

    def timing(*args, **kwargs):
        out = original(*args, **kwargs)
        times.append(out[2])
        return out

    stepping.run_qp_loop = timing
    try:
        execute(job)
    finally:
        stepping.run_qp_loop = original
    return times[0]


def raw_loop(rec: Recorder, held: bool = False) -> tuple[float, np.ndarray]:
    """A warm proxsuite loop over the recorded QPs: (time per step [us], solutions).
    ``held``: the solution read through a view of ``results.x`` taken once (as the
    workbench does), not ``results.x`` read anew each step (about 2 us a read)."""
    px = proxsuite.proxqp
    n, n_eq = rec.n, rec.n_eq
    first = rec.qps[0]
    qp = px.dense.QP(n, n_eq, first[4].shape[0])
    qp.settings.eps_abs, qp.settings.eps_rel = rec.eps, 0.0
    qp.settings.initial_guess = px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    eq = (lambda A, b: (A, b)) if n_eq else (lambda A, b: (None, None))
    Z = np.empty((len(rec.qps), n))
    t0 = time.perf_counter()
    H, g, A, b, C, lo, up = first
    A, b = eq(A, b)
    qp.init(H, g, A, b, C, lo, up)
    qp.solve()
    Z[0] = qp.results.x
    x = qp.results.x
    for k in range(1, len(rec.qps)):
        H, g, A, b, C, lo, up = rec.qps[k]
        A, b = eq(A, b)
        if rec.H_constant:
            qp.update(g=g, A=A, b=b, C=C, l=lo, u=up)
        else:
            qp.update(H=H, g=g, A=A, b=b, C=C, l=lo, u=up)
        qp.solve()
        Z[k] = x if held else qp.results.x
    return (time.perf_counter() - t0) / len(rec.qps) * 1e6, Z


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--problems", nargs="+", default=["torque-limits", "qp-limits"])
    args = parser.parse_args()
    print(f"proxsuite {version('proxsuite')}, numpy {np.__version__}; wall time per step, best of {args.repeats}")
    for name in args.problems:
        job = read(PROBLEMS / f"{name}.toml")
        rec = record(job)
        wb, raw, held, Z = [], [], [], None
        for _ in range(args.repeats):
            wb.append(workbench_step_us(job))
            us, Z = raw_loop(rec)
            raw.append(us)
            held.append(raw_loop(rec, held=True)[0])
        diff = max(float(np.abs(Z[k] - z).max()) for k, z in enumerate(rec.z) if z is not None)
        print(
            f"{name:14s} {len(rec.qps):6d} QPs (n {rec.n}, {rec.n_eq} equalities, {rec.qps[0][4].shape[0]} rows)  "
            f"workbench {min(wb):6.2f} us  raw proxsuite {min(raw):6.2f} us (ratio {min(wb) / min(raw):4.2f}); "
            f"x view held {min(held):6.2f} us (ratio {min(wb) / min(held):4.2f})  max |z - z_raw| {diff:.1e}"
        )


if __name__ == "__main__":
    main()
