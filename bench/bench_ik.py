"""Benchmark: closed-loop IK along the "stairway" path, workbench vs pinocchio, pink and roboticstoolbox-python.

On the SCARA, the report's path ``problems/stairway.toml`` sampled at 1 kHz (30,001 samples) and
the same start ``q0`` (closed-form IK of the first sample plus [0.05, -0.05, 0.02, 0.1]), it times

1. the closed-form first-order CLIK ``v = dx_d + K e``, ``dq = J^-1 v``, ``q += dt dq`` on the task
   [x, y, z, phi] (K = 50, dt = 1 ms, one step per sample): workbench ``solve_clik`` (resolver
   "inverse", the whole loop in one CasADi ``mapaccum``) vs the same scheme as a Python loop over
   pinocchio on the robot's URDF; the two joint trajectories are compared;
2. the QP CLIK with joint position and velocity limits: workbench ``solve_clik`` (resolver "qp",
   proxsuite warm-started in a Python loop, and CasADi's daqp plugin inside the ``mapaccum``) vs a
   loop over pink's ``solve_ik`` (proxqp) with a ``FrameTask`` on the desired pose, task gain
   K dt = 0.05 (pink's error dynamics per step) and pink's default URDF configuration and velocity
   limits; pink has no feed-forward, so its tracking error is larger;
3. one QP IK step: workbench ``IKResult.step_us`` vs pink ``solve_ik`` at two fixed configurations;
4. for reference, roboticstoolbox-python's ``ETS.ik_LM`` (C++ Levenberg-Marquardt, position + yaw
   mask) per sample, warm-started from the previous solution (a pose solve per sample, not CLIK).

Times are wall times (``time.perf_counter``), best of ``--repeats`` after an untimed warm-up.
Workbench times are given for the whole ``solve_clik`` call (building the CasADi functions, the
loop and the result's diagnostics) and for its loop alone (``step_us`` x steps).

Run from the repository root (needs the ``bench`` extra: roboticstoolbox-python, pin-pink)::

    pip install -e .[bench]
    python bench/bench_ik.py [--repeats 3] [--calls 2000] [--rtb-samples 30001]
"""

from __future__ import annotations

import argparse
import math
import time
from importlib.metadata import version
from pathlib import Path as FsPath

import numpy as np
import pinocchio as pin
import roboticstoolbox as rtb
from pink import Configuration, solve_ik
from pink.tasks import FrameTask
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.ocp.ik import IKResult, Scheme, solve_clik
from workbench.ocp.laws import FirstOrder
from workbench.ocp.resolvers import QP, Inverse
from workbench.problem import read_problem_file
from workbench.robots import Robot, load
from workbench.robots.scara import URDF_PATH
from workbench.stages.plan import PlanStage
from workbench.tasks import TaskSpace
from workbench.trajectory import TaskTrajectory

PROBLEM = FsPath(__file__).resolve().parent.parent / "problems" / "stairway.toml"
RATE = 1000.0  # [Hz]
DT = 1.0 / RATE
N_SAMPLES = 30_001
K = 50.0  # task gain [1/s], every component
PINK_GAIN = K * DT  # pink: J dq dt = -gain e per step, i.e. e_{k+1} = (1 - gain) e_k
Q0_OFFSET = np.array([0.05, -0.05, 0.02, 0.1])
ROWS = TaskSpace.named("position_yaw").rows  # x, y, z, yaw rows of the geometric Jacobian
TOL_Q = 1e-9
PINK_BUDGET = 60.0  # [s] time pink on the whole path if it fits, otherwise on a prefix
SETTLE = 1.0  # [s] tracking errors are reported from this time on


def time_clik(
    robot: Robot, task: TaskTrajectory, cfg: Scheme, q0: np.ndarray, repeats: int
) -> tuple[float, float, IKResult]:
    """Best wall time [s] of the whole ``solve_clik`` call, best ``step_us`` (its loop alone, timed
    inside the call) and the last result, over ``repeats`` runs after an untimed warm-up."""
    solve_clik(robot, task, cfg, q0)
    calls, steps, r = [], [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = solve_clik(robot, task, cfg, q0)
        calls.append(time.perf_counter() - t0)
        steps.append(r.step_us)
    return min(calls), min(steps), r


def bound_hits(robot: Robot, Q: np.ndarray, DQ: np.ndarray, gain: float = 0.5, tol: float = 1e-9) -> tuple[int, int]:
    """Steps whose joint rate DQ[k] from Q[k] sits on a velocity bound and on a position bound
    (``gain (q_lim - q) / dt``, workbench position_gain = pink config_limit_gain = 0.5)."""
    L = robot.limits
    vel = (np.abs(np.abs(DQ) - L.dq_max) <= tol).any(axis=1)
    lo, hi = gain * (L.q_min - Q) / DT, gain * (L.q_max - Q) / DT
    pos = ((np.abs(DQ - lo) <= tol) & (lo > -L.dq_max)) | ((np.abs(DQ - hi) <= tol) & (hi < L.dq_max))
    return int(vel.sum()), int(pos.any(axis=1).sum())


def rz(a: float) -> np.ndarray:
    """Rotation about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tracking_error(robot: Robot, task: TaskTrajectory, Q: np.ndarray) -> tuple[float, float]:
    """Max position error [m] (Euclidean) and max |yaw error| [rad] from ``SETTLE`` s on."""
    n = Q.shape[0]
    T = robot.fk(Q)
    keep = task.t[:n] >= SETTLE
    ep = np.linalg.norm(task.p[:n] - T[:, :3, 3], axis=1)[keep]
    d = task.phi[:n] - np.arctan2(T[:, 1, 0], T[:, 0, 0])
    ephi = np.abs(np.arctan2(np.sin(d), np.cos(d)))[keep]
    return float(ep.max()), float(ephi.max())


# pinocchio closed-form CLIK ----------------------------------------------------------------


def pin_clik(model: pin.Model, data: pin.Data, fid: int, task: TaskTrajectory, q0: np.ndarray) -> np.ndarray:
    """The workbench "inverse" scheme as a Python loop over pinocchio: q (N, 4), q[k] before step k."""
    X, DX = np.column_stack([task.p, task.phi]), task.rates(("x", "y", "z", "phi"))[0]
    N = X.shape[0]
    Q = np.empty((N, model.nq))
    q = np.array(q0, dtype=float)
    e = np.empty(4)
    for k in range(N):
        Q[k] = q
        pin.framesForwardKinematics(model, data, q)
        M = data.oMf[fid]
        p, R = M.translation, M.rotation
        x = X[k]
        e[:3] = x[:3] - p
        d = x[3] - math.atan2(R[1, 0], R[0, 0])
        e[3] = math.atan2(math.sin(d), math.cos(d))
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[ROWS]
        q = q + DT * np.linalg.solve(J, DX[k] + K * e)
    return Q


# pink QP CLIK ------------------------------------------------------------------------------


def pink_task() -> FrameTask:
    """Pose task on the flange, pink's weighted least squares with gain K dt."""
    return FrameTask("link4", position_cost=1.0, orientation_cost=1.0, gain=PINK_GAIN)


def pink_clik(model: pin.Model, task: TaskTrajectory, q0: np.ndarray, n: int) -> np.ndarray:
    """A loop over pink's ``solve_ik`` on the first ``n`` samples: q (n, 4), q[k] before step k.

    The target of each step is the desired pose ``SE3(Rz(phi_d), p_d)``; pink's default limits
    (URDF configuration limits with gain 0.5, URDF velocity limits) are in the QP.
    """
    configuration = Configuration(model, model.createData(), q0)
    frame = pink_task()
    P, PHI = task.p, task.phi
    Q = np.empty((n, model.nq))
    for k in range(n):
        Q[k] = configuration.q
        frame.set_target(pin.SE3(rz(PHI[k]), P[k]))
        v = solve_ik(configuration, [frame], DT, solver="proxqp")
        configuration.integrate_inplace(v, DT)
    return Q


def pink_step_us(model: pin.Model, task: TaskTrajectory, q: np.ndarray, k: int, calls: int) -> float:
    """Mean time [us] of one ``solve_ik`` at configuration ``q`` with the target of sample ``k``."""
    configuration = Configuration(model, model.createData(), q)
    frame = pink_task()
    frame.set_target(pin.SE3(rz(task.phi[k]), task.p[k]))
    solve_ik(configuration, [frame], DT, solver="proxqp")  # warm-up
    t0 = time.perf_counter()
    for _ in range(calls):
        solve_ik(configuration, [frame], DT, solver="proxqp")
    return (time.perf_counter() - t0) / calls * 1e6


# rtb ik_LM per sample ----------------------------------------------------------------------


def rtb_scara(robot: Robot) -> rtb.ETS:
    """The SCARA as an ETS (joint 3 prismatic along z) with the workbench joint limits."""
    a1, a2 = robot.link_lengths
    ets = rtb.ETS(rtb.ET.Rz() * rtb.ET.tx(a1) * rtb.ET.Rz() * rtb.ET.tx(a2) * rtb.ET.tz() * rtb.ET.Rz())
    ets.qlim = np.vstack([robot.limits.q_min, robot.limits.q_max])
    return ets


def rtb_ik(ets: rtb.ETS, task: TaskTrajectory, q0: np.ndarray, n: int) -> tuple[np.ndarray, int, float]:
    """``ik_LM`` of the first ``n`` desired poses (position + yaw mask), each warm-started from
    the previous solution: q (n, 4), number of failures (previous q kept), mean iterations."""
    mask = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 1.0])
    P, PHI = task.p, task.phi
    Q = np.empty((n, ets.n))
    T = np.eye(4)
    q = np.array(q0, dtype=float)
    fails, iters = 0, 0
    for k in range(n):
        T[:3, :3] = rz(PHI[k])
        T[:3, 3] = P[k]
        sol = ets.ik_LM(T, q0=q, mask=mask)
        iters += sol.iterations
        if sol.success:
            q = sol.q
        else:
            fails += 1
        Q[k] = q
    return Q, fails, iters / n


# main --------------------------------------------------------------------------------------


def main() -> None:
    """Run the four comparisons and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs (1 for runs over 10 s)")
    ap.add_argument("--calls", type=int, default=2000, help="pink solve_ik calls for the one-step time")
    ap.add_argument("--rtb-samples", type=int, default=N_SAMPLES, help="time ik_LM on this prefix and scale")
    args = ap.parse_args()
    R = args.repeats

    problem = read_problem_file(str(PROBLEM))
    robot = load("scara")
    spec = PlanStage().read(problem.tables["plan"], robot, problem)
    task = spec.path.sample(RATE)
    N = task.t.size
    if N != N_SAMPLES:
        raise SystemExit(f"the stairway path sampled {N} instants, expected {N_SAMPLES}")
    q0 = robot.analytic_ik.point(task.p[0], task.phi[0], 1) + Q0_OFFSET
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    data = model.createData()
    fid = model.nframes - 1
    print(
        f"stairway at {RATE:g} Hz: {N:,} samples, K = {K:g}, dt = {DT * 1e3:g} ms, q0 = {np.round(q0, 4).tolist()}; "
        f"versions: workbench {version('workbench')}, casadi {version('casadi')}, pinocchio {pin.__version__}, "
        f"pin-pink {version('pin-pink')}, proxsuite {version('proxsuite')}, qpsolvers {version('qpsolvers')}, "
        f"roboticstoolbox {version('roboticstoolbox-python')}"
    )
    print(f"pinocchio end-effector frame: {model.frames[fid].name!r}")

    # 1. closed form -----------------------------------------------------------------------
    inv = Scheme(law=FirstOrder(K=K), resolver=Inverse())
    wb_inv_s, inv_step_us, r_inv = time_clik(robot, task, inv, q0, R)
    inv_loop_s = inv_step_us * N * 1e-6
    pin_s, _, Q_pin = best_of(R, lambda: pin_clik(model, data, fid, task, q0))
    dq_max = float(np.abs(r_inv.joints.q - Q_pin).max())
    print(
        f"\n1. closed-form CLIK (J^-1), {N:,} steps: max |q_workbench - q_pinocchio| = {dq_max:.1e} "
        f"({'ok' if dq_max <= TOL_Q else 'FAIL'}, tol {TOL_Q:.0e})"
    )
    if dq_max > TOL_Q:
        raise SystemExit("the workbench and pinocchio loops disagree")
    e_inv = tracking_error(robot, task, r_inv.joints.q)
    print(f"   seconds, best of {R}          {'total':>9}{'us/step':>10}{'pin/this':>10}")
    for name, s in [
        ("workbench solve_clik (call)", wb_inv_s),
        ("workbench loop only (step_us)", inv_loop_s),
        ("pinocchio Python loop", pin_s),
    ]:
        print(f"   {name:<29}{s:>9.4f}{s / N * 1e6:>10.2f}{pin_s / s:>10.1f}")
    print("   the call builds the step Function and chained mapaccum chunks, runs them and packs the result")
    print(f"   tracking error from {SETTLE:g} s: position {e_inv[0]:.2e} m, yaw {e_inv[1]:.2e} rad")

    # 2. QP loop -----------------------------------------------------------------------------
    qp_cfgs = {
        "workbench QP proxsuite": Scheme(law=FirstOrder(K=K), resolver=QP()),
        "workbench QP casadi:daqp": Scheme(law=FirstOrder(K=K), resolver=QP(solver="casadi:daqp")),
    }
    wb_qp = {name: time_clik(robot, task, cfg, q0, R) for name, cfg in qp_cfgs.items()}

    probe = 1000
    t0 = time.perf_counter()
    pink_clik(model, task, q0, probe)  # warm-up and estimate
    estimate = (time.perf_counter() - t0) / probe * N
    n_pink = N if estimate <= PINK_BUDGET else int(PINK_BUDGET / estimate * N / 3)
    R_pink = R if estimate <= 10.0 else 1
    pink_s, pink_all, Q_pink = best_of(R_pink, lambda: pink_clik(model, task, q0, n_pink))
    pink_total = pink_s * N / n_pink
    pink_note = "whole path" if n_pink == N else f"first {n_pink:,} steps, scaled x{N / n_pink:.2f}"
    print(
        f"\n2. QP CLIK with joint position + velocity limits, {N:,} steps; pink: {pink_note}, "
        f"runs [s]: {', '.join(f'{t:.3f}' for t in pink_all)}"
    )
    print(
        f"   seconds, best of {R} / {R_pink} (pink)      {'total':>9}{'us/step':>10}{'pink/this':>11}   max error from {SETTLE:g} s"
    )
    rows: list[tuple[str, float, np.ndarray]] = []
    for name, (call_s, step_us, r) in wb_qp.items():
        rows.append((f"{name} (call)", call_s, r.joints.q))
        rows.append((f"{name} (loop)", step_us * N * 1e-6, r.joints.q))
    rows.append(("pink solve_ik loop (proxqp)", pink_total, Q_pink))
    for name, s, Q in rows:
        ep, ephi = tracking_error(robot, task, Q)
        print(
            f"   {name:<38}{s:>9.4f}{s / N * 1e6:>10.2f}{pink_total / s:>11.1f}   "
            f"position {ep:.2e} m, yaw {ephi:.2e} rad"
        )
    for name, (_, _, r) in wb_qp.items():
        vel = np.abs(r.joints.dq).max(axis=0) / robot.limits.dq_max
        hits = bound_hits(robot, r.joints.q, r.joints.dq)
        print(
            f"   {name}: status {r.qp_status}, max |dq| / dq_max per joint {np.round(vel, 3).tolist()}, "
            f"steps on a velocity / position bound: {hits[0]} / {hits[1]}"
        )
    DQ_pink = np.diff(Q_pink, axis=0) / DT
    vel = np.abs(DQ_pink).max(axis=0) / robot.limits.dq_max
    hits = bound_hits(robot, Q_pink[:-1], DQ_pink, tol=1e-6)
    print(
        f"   pink: max |dq| / dq_max per joint {np.round(vel, 3).tolist()}, "
        f"steps on a velocity / position bound (tol 1e-6): {hits[0]} / {hits[1]}"
    )
    wb_q = wb_qp["workbench QP proxsuite"][2].joints.q
    print(
        "   (the one step on a bound is the first: K e_z = 50 x 0.02 m = 1 m/s = dq_max of d3, so the bound is met,\n"
        "   not cut; along the path no limit binds and the equality QP is the J^-1 law)"
    )
    print(
        f"   max |q_QP - q_J^-1|: "
        f"proxsuite {np.abs(wb_q - r_inv.joints.q).max():.1e}, "
        f"daqp {np.abs(wb_qp['workbench QP casadi:daqp'][2].joints.q - r_inv.joints.q).max():.1e}"
    )
    print(
        f"   pink: FrameTask(position_cost=1, orientation_cost=1, gain={PINK_GAIN:g} = K dt), target SE3(Rz(phi_d), p_d),\n"
        "         no feed-forward dx_d (hence the larger error); default limits: URDF configuration limits\n"
        "         (config_limit_gain 0.5 = workbench position_gain) and URDF velocity limits (= workbench dq_max)"
    )

    # 3. one QP step ---------------------------------------------------------------------------
    k_mid = n_pink // 2
    pk_mid = min(pink_step_us(model, task, Q_pink[k_mid], k_mid, args.calls) for _ in range(R))
    pk_0 = min(pink_step_us(model, task, q0, 0, args.calls) for _ in range(R))
    print(
        f"\n3. one QP IK step [us]; workbench: step_us of the loop (best of {R} runs); pink: mean of "
        f"{args.calls:,} solve_ik calls (best of {R})\n   at pink's configuration of t = {task.t[k_mid]:g} s with "
        f"that sample's target, and at q0 with the first target (d3 on its velocity bound)"
    )
    print(f"   {'':<46}{'us':>8}{'pink/this':>11}")
    for name, (_, step_us, _) in wb_qp.items():
        print(f"   {name + ' step_us':<46}{step_us:>8.2f}{pk_mid / step_us:>11.1f}")
    print(f"   {f'pink solve_ik at t = {task.t[k_mid]:g} s':<46}{pk_mid:>8.2f}{1.0:>11.1f}")
    print(f"   {'pink solve_ik at q0':<46}{pk_0:>8.2f}")

    # 4. rtb ik_LM per sample -------------------------------------------------------------------
    ets = rtb_scara(robot)
    Qc = np.random.default_rng(0).uniform(robot.limits.q_min, robot.limits.q_max, size=(5, robot.n))
    fk_err = max(np.abs(ets.fkine(q).A - robot.fk(q[None])[0]).max() for q in Qc)
    print(
        f"\n4. rtb ik_LM per sample: ETS {ets} ({ets.n} joints), max |fkine - workbench fk| on 5 random states {fk_err:.1e}"
    )
    if ets.n != robot.n or fk_err > 1e-12:
        raise SystemExit("the rtb ETS does not match the workbench SCARA")
    n_rtb = min(args.rtb_samples, N)
    rtb_ik(ets, task, q0, min(n_rtb, 100))  # warm-up
    rtb_s, _, (Q_rtb, fails, iters) = best_of(R, lambda: rtb_ik(ets, task, q0, n_rtb))
    ep, ephi = tracking_error(robot, task, Q_rtb)
    rtb_note = "whole path" if n_rtb == N else f"first {n_rtb:,} samples, scaled x{N / n_rtb:.2f}"
    print(
        f"   {rtb_note}, best of {R}: {rtb_s / n_rtb * 1e6:.2f} us/sample, {rtb_s * N / n_rtb:.4f} s for {N:,} samples; "
        f"{iters:.2f} iterations/sample, {fails} failures; max error from {SETTLE:g} s: position {ep:.2e} m, "
        f"yaw {ephi:.2e} rad (tol 1e-6 on E = e^T W e / 2)"
    )


if __name__ == "__main__":
    main()
