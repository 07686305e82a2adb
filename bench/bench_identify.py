"""Benchmark: stacking the regressor over 30,000 samples and solving the least squares,
workbench vs a Python loop over pinocchio's computeJointTorqueRegressor and numpy's lstsq,
on the motorless SCARA's URDF (the same ten parameters per body in both); and the solve
time of the excitation NLP.

workbench: the base regressor on (30000, n) arrays (one mapped CasADi Function of the base
columns, zero-copy buffers) and its least squares (the normal equations of the equilibrated
matrix where well conditioned); pinocchio: a loop of ``computeJointTorqueRegressor``
filling the stacked matrix, the base columns, numpy's ``lstsq``. The two estimates are
compared.

Run from the repository root::

    python bench/bench_identify.py [--repeats 3] [--samples 30000]
"""

from __future__ import annotations

import argparse
from importlib.metadata import version

import numpy as np
import pinocchio as pin
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.identification.base import base_parameters
from workbench.identification.excitation import optimal_excitation, random_excitation
from workbench.robots import load
from workbench.robots.scara import URDF_PATH


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=30_000)
    args = ap.parse_args()
    robot = load(URDF_PATH)
    n, p, N = robot.n, robot.pi.size, args.samples
    rng = np.random.default_rng(0)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    q = lo + (hi - lo) * rng.random((N, n))
    dq, ddq = rng.normal(size=(2, N, n))
    tau = robot.inverse_dynamics(q, dq, ddq) + rng.normal(0.0, 0.01, (N, n))
    base = base_parameters(robot)
    cols = list(base.columns)

    from workbench.identification.estimate import _least_squares

    def workbench(compiled: bool = False):
        W = base.stacked(robot, q, dq, ddq, compiled)
        return _least_squares(W, tau.reshape(-1), np.ones(N * n))

    model = pin.buildModelFromUrdf(str(URDF_PATH))
    data = model.createData()

    def pinocchio():
        W = np.empty((N * n, p))
        for k in range(N):
            W[k * n : (k + 1) * n] = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
        return np.linalg.lstsq(W[:, cols], tau.reshape(-1), rcond=None)[0]

    print(
        f"identification benchmark: {N} samples of the motorless SCARA, casadi {version('casadi')}, pin {version('pin')}"
    )
    workbench(), workbench(True)  # warm-up: the mapped buffers, the compiled library (cached)
    wb_s, _, beta_wb = best_of(args.repeats, workbench)
    wbc_s, _, _ = best_of(args.repeats, lambda: workbench(True))
    pin_s, _, beta_pin = best_of(args.repeats, pinocchio)
    print(f"  stacked regressor + OLS: workbench {wb_s:.3f} s (compiled {wbc_s:.3f} s), pinocchio loop {pin_s:.3f} s")
    print(f"  ratio {pin_s / wb_s:.1f}x interpreted, {pin_s / wbc_s:.1f}x compiled")
    print(f"  |beta_workbench - beta_pinocchio| max {np.abs(beta_wb - beta_pin).max():.2e} (rank {base.rank})")
    scara = load("scara")
    sbase = base_parameters(scara)
    start = random_excitation([0.0, 1.2, 0.45, 0.0], [0.5, 1.0, 0.2, 2.0], 2 * np.pi / 5, 5, seed=1)
    design = optimal_excitation(scara, sbase, start, scara.limits)
    print(
        f"  excitation NLP (the SCARA with motors, 60 samples, 40 coefficients): {design.solve_s:.2f} s, "
        f"{design.status}, condition number {design.cond_random:.4g} -> {design.cond:.4g}"
    )


if __name__ == "__main__":
    main()
