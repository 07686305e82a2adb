"""Benchmark: stacking the regressor over 30,000 samples and solving the least squares,
workbench vs a Python loop over pinocchio's computeJointTorqueRegressor and numpy's lstsq,
on the 7-joint Panda with friction and offsets (rigid bodies + viscous + Coulomb + offset,
the model of a real log) and on the motorless SCARA's URDF (the same ten parameters per body
in both); the physically consistent (pseudo-inertia) estimate on the Panda's samples; and the
solve time of the excitation NLP.

The Panda: the base regressor of the :class:`~workbench.identification.drive.DriveModel`
(70 rigid-body columns + 21 joint-term columns, mapped over the samples) against a loop of
``computeJointTorqueRegressor`` on pinocchio's model of the same file (fingers locked alike),
the friction and offset columns appended with numpy, the same base columns, ``lstsq``.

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
import time
from importlib.metadata import version

import numpy as np
import pinocchio as pin
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.identification.base import base_parameters
from workbench.identification.drive import DriveModel, DriveTerms
from workbench.identification.excitation import optimal_excitation, random_excitation
from workbench.robots import load
from workbench.robots.scara import URDF_PATH

PANDA = "example-robot-data:panda_description/urdf/panda.urdf"


def _wall_cpu(repeats: int, fn):
    """(best wall time [s], best CPU time [s] of this process, the last result) of ``repeats`` calls."""
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu), out


def panda(N: int, repeats: int) -> None:
    """The 7-joint arm with friction and offsets, side by side, and the consistent estimate."""
    from workbench.identification.data import IdentificationData
    from workbench.identification.estimate import _least_squares, identify
    from workbench.robots.urdf import reduced_model

    robot = load(PANDA)
    terms = DriveTerms(viscous=True, coulomb=True, offset=True, smoothing=0.01)
    model = DriveModel.of(robot, terms)
    n, p = robot.n, model.pi.size
    rng = np.random.default_rng(0)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    q = lo + (hi - lo) * rng.random((N, n))
    dq, ddq = rng.normal(size=(2, N, n))
    truth = model.pi.copy()
    truth[70:] = np.concatenate([np.full(n, 0.5), np.full(n, 1.0), np.linspace(-0.3, 0.3, n)])
    tau = model.with_pi(truth).inverse_dynamics(q, dq, ddq) + rng.normal(0.0, 0.05, (N, n))
    base = base_parameters(model)
    cols = list(base.columns)

    def workbench(compiled: bool | None = False):
        W = base.stacked(model, q, dq, ddq, compiled)
        return _least_squares(W, tau.reshape(-1), np.ones(N * n))

    pmodel = reduced_model(robot.info["urdf"], robot.info["locked_joints"])
    data = pmodel.createData()
    v_c = terms.smoothing

    def pinocchio():
        W = np.empty((N * n, p))
        for k in range(N):
            W[k * n : (k + 1) * n, :70] = pin.computeJointTorqueRegressor(pmodel, data, q[k], dq[k], ddq[k])
        rows = np.arange(N * n)
        W[:, 70:] = 0.0
        W[rows, 70 + rows % n] = dq.reshape(-1)
        W[rows, 70 + n + rows % n] = np.tanh(dq.reshape(-1) / v_c)
        W[rows, 70 + 2 * n + rows % n] = 1.0
        return np.linalg.lstsq(W[:, cols], tau.reshape(-1), rcond=None)[0]

    print(
        f"identification benchmark: {N} samples of the Panda (7 joints, rigid bodies + viscous + Coulomb + "
        f"offset: {p} parameters, {base.rank} base), casadi {version('casadi')}, pin {version('pin')}"
    )
    t0 = time.perf_counter()
    workbench(None)  # the default path (no flag): it compiles where that pays, the library then cached on disk
    first_s = time.perf_counter() - t0
    workbench()  # warm-up: the mapped buffers
    wb_s, wb_cpu, beta_wb = _wall_cpu(repeats, workbench)
    wbc_s, wbc_cpu, _ = _wall_cpu(repeats, lambda: workbench(True))
    wbd_s, wbd_cpu, _ = _wall_cpu(repeats, lambda: workbench(None))
    pin_s, pin_cpu, beta_pin = _wall_cpu(repeats, pinocchio)
    print(
        f"  stacked regressor + OLS, wall (CPU) best of {repeats}: workbench {wb_s:.3f} s ({wb_cpu:.3f}), "
        f"compiled {wbc_s:.3f} s ({wbc_cpu:.3f}; first call with the compiler or the cache {first_s:.2f} s), "
        f"pinocchio loop {pin_s:.3f} s ({pin_cpu:.3f})"
    )
    print(
        f"  ratio {pin_s / wb_s:.1f}x interpreted, {pin_s / wbc_s:.1f}x compiled, {pin_s / wbd_s:.1f}x the default "
        f"path (CPU {pin_cpu / wb_cpu:.1f}x, {pin_cpu / wbc_cpu:.1f}x, {pin_cpu / wbd_cpu:.1f}x; the default's first "
        f"call, compiler included on a fresh cache, {first_s:.2f} s)"
    )
    err = np.abs(beta_wb - beta_pin).max() / np.abs(beta_pin).max()
    print(
        f"  |beta_workbench - beta_pinocchio| / max |beta| {err:.2e}; friction and offsets (OLS) within "
        f"{np.abs(base.pi_from(beta_wb, model.pi)[70:] - truth[70:]).max():.2e} of the truth"
    )
    d = IdentificationData(t=np.arange(N) * 1e-3, q=q, dq=dq, ddq=ddq, tau=tau)
    t0 = time.perf_counter()
    result = identify(model, d, ("pseudo_inertia",), base, prior_weight=1e-4)
    nlp_s = time.perf_counter() - t0
    print(
        f"  consistent estimate (pseudo-inertia NLP, prior_weight 1e-4): {nlp_s:.2f} s in all, "
        f"NLP {result.estimates['pseudo_inertia'].solve_s:.2f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=30_000)
    args = ap.parse_args()
    panda(args.samples, args.repeats)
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
