"""Where qpsolvers + OSQP's time goes on the workbench's QPs (``[*.qp] solver = "osqp"``), side
by side in one run: the torque-limits problem's QPs recorded as in bench_qp_loop.py, then per
step over the first ``--steps`` of them:

- a raw warm proxsuite loop (the workbench's default solver, as bench_qp_loop times it);
- ``qpsolvers.solve_qp(..., solver="osqp")`` as a backend call runs it (each call builds an
  OSQP instance from scratch: no warm start across calls);
- the same with ``OSQP_ALGEBRA_BACKEND=builtin`` (osqp 1.1 otherwise tries to import its CUDA
  and MKL algebras again for every instance it makes: a failed import is not cached);
- the conversion of the dense matrices to CSC alone, which qpsolvers does in each call.

    pip install osqp && python bench/bench_osqp.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import time
from importlib.metadata import version

import numpy as np
import scipy.sparse as sp
from bench_qp_loop import PROBLEMS, raw_loop, record

from workbench.solve import read


def per_step(fn, qps) -> float:
    t0 = time.perf_counter()
    for qp in qps:
        fn(*qp)
    return (time.perf_counter() - t0) / len(qps) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    import osqp
    import osqp.interface
    import qpsolvers

    rec = record(read(PROBLEMS / "torque-limits.toml"))
    rec.qps = rec.qps[: args.steps]
    qps = [(H, g, C, lo, up, A, b) for H, g, A, b, C, lo, up in rec.qps]

    def osqp_call(H, g, C, lo, up, A, b):
        G, h = np.vstack([C, -C]), np.concatenate([up, -lo])
        return qpsolvers.solve_qp(H, g, G, h, A, b, solver="osqp", eps_abs=1e-8, eps_rel=0.0, verbose=False)

    def csc_only(H, g, C, lo, up, A, b):
        sp.csc_matrix(H), sp.csc_matrix(np.vstack([C, -C])), sp.csc_matrix(A)

    raw, _ = raw_loop(rec)
    default = per_step(osqp_call, qps)
    osqp.interface.OSQP_ALGEBRA_BACKEND = "builtin"  # what the environment variable sets at import
    builtin = per_step(osqp_call, qps)
    csc = per_step(csc_only, qps)
    print(f"osqp {version('osqp')}, qpsolvers {qpsolvers.__version__}, proxsuite {version('proxsuite')}")
    print(f"torque-limits, first {len(qps)} QPs (n {rec.n}), wall time per step:")
    print(f"  raw warm proxsuite       {raw:8.1f} us  1.0x")
    print(f"  qpsolvers + osqp         {default:8.1f} us  {default / raw:.1f}x")
    print(f"  the same, builtin algebra {builtin:7.1f} us  {builtin / raw:.1f}x ({1 - builtin / default:.0%} less)")
    print(f"  of which CSC conversion  {csc:8.1f} us  ({csc / builtin:.0%} of the builtin call)")


if __name__ == "__main__":
    main()
