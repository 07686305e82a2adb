"""Benchmark: workbench batch model evaluation vs a pinocchio Python loop vs roboticstoolbox-python.

Evaluates, on the motorless SCARA and N random joint states (q uniform within the joint
limits, dq and ddq standard normal, seeded), the end-effector pose and geometric Jacobian,
the mass matrix and the inverse dynamics with

1. workbench: one mapped CasADi call per quantity on the (N, 4) batch, interpreted and
   compiled (``Robot.with_compiled``: the Functions as C, cached on disk);
2. pinocchio: a Python loop over the states on the same robot's URDF;
3. roboticstoolbox-python (rtb): the same SCARA as a standard-DH ``DHRobot`` (ETS
   ``fkine`` in batch, ``jacob0`` per state, ``inertia`` and ``rne`` in batch).

Then the same for the UR5 and the Franka Panda of example-robot-data (workbench interpreted
and compiled against pinocchio on the same URDF, the Panda's fingers locked), with the
Coriolis matrix C (pinocchio's computeCoriolisMatrix). For each robot, one state's fk + J,
B and tau from Python: the robot's methods (default and compiled) against pinocchio's
calls, side by side (``bench_single``).
The models are cross-checked on a few states before anything is timed.

Run from the repository root (needs the ``bench`` extra: roboticstoolbox-python, pin-pink)::

    pip install -e .[bench]
    python bench/bench_model.py [--states 30000] [--rtb-states 30000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
import timeit
from collections.abc import Callable
from importlib.metadata import version

import numpy as np
import pinocchio as pin
import roboticstoolbox as rtb

from workbench import robots
from workbench.robots import Robot
from workbench.robots.scara import URDF_PATH, ScaraData, motorless_pi

TOL_PIN = 1e-9
TOL_RTB = 1e-6
QUANTITIES = ("fk + J", "mass matrix", "inverse dynamics")


def best_of(repeats: int, fn: Callable[..., object], *args: np.ndarray) -> float:
    """Best wall time [s] of ``repeats`` calls of ``fn(*args)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return min(times)


# models -----------------------------------------------------------------------------


def workbench_robot() -> Robot:
    """The built-in SCARA without motors (links only, like the URDF)."""
    r = robots.load("scara")
    return r.with_pi(motorless_pi(r.pi))


def rtb_robot(robot: Robot, d: ScaraData) -> rtb.DHRobot:
    """The SCARA as a standard-DH rtb robot with the link data of ``d`` and no motor terms.

    DH link frames sit at the distal end of each link (workbench: at the joint axis), so
    the centres of mass of links 1 and 2 are at x = l - a; inertias are about the COM.
    """
    lo, hi = robot.limits.q_min, robot.limits.q_max
    motorless = {"Jm": 0.0, "G": 1.0, "B": 0.0, "Tc": [0.0, 0.0]}
    links = [
        rtb.RevoluteDH(a=d.a1, m=d.m_l1, r=[d.l1 - d.a1, 0, 0], I=[d.I_l1_xy, d.I_l1, d.I_l1], qlim=[lo[0], hi[0]], **motorless),
        rtb.RevoluteDH(a=d.a2, m=d.m_l2, r=[d.l2 - d.a2, 0, 0], I=[d.I_l2_xy, d.I_l2, d.I_l2], qlim=[lo[1], hi[1]], **motorless),
        rtb.PrismaticDH(theta=0.0, m=d.m_l3, r=[0, 0, d.l3], I=[d.I_l3_xy, d.I_l3_xy, d.I_l3], qlim=[lo[2], hi[2]], **motorless),
        rtb.RevoluteDH(m=d.m_l4, r=[0, 0, d.l4], I=[d.I_l4_xy, d.I_l4_xy, d.I_l4], qlim=[lo[3], hi[3]], **motorless),
    ]  # fmt: skip
    # rtb's gravity is the gravitational acceleration in the base frame (default [0, 0, -9.81])
    return rtb.DHRobot(links, name="scara-dh", gravity=[0.0, 0.0, -9.81])


# evaluators: each returns (T, J), M, tau as (N, 4, 4), (N, 6, 4), (N, 4, 4), (N, 4) ---------------


def wb_kin(r: Robot, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """workbench pose and Jacobian of a batch, from one evaluation that shares subexpressions."""
    return r.kinematics(Q)


def pin_kin(model: pin.Model, data: pin.Data, fid: int, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """pinocchio pose and Jacobian (LOCAL_WORLD_ALIGNED), one state at a time, the lean way:
    ``computeFrameJacobian`` runs the forward kinematics and places that one frame, whose
    pose is then read (no ``updateFramePlacements`` over all frames, no second pass)."""
    N = Q.shape[0]
    T, J = np.empty((N, 4, 4)), np.empty((N, 6, model.nv))
    oMf, lwa = data.oMf, pin.LOCAL_WORLD_ALIGNED
    for k in range(N):
        J[k] = pin.computeFrameJacobian(model, data, Q[k], fid, lwa)
        T[k] = oMf[fid].homogeneous
    return T, J


def pin_mass(model: pin.Model, data: pin.Data, Q: np.ndarray) -> np.ndarray:
    """pinocchio CRBA, one state at a time (upper triangle is what crba guarantees)."""
    M = np.empty((Q.shape[0], model.nv, model.nv))
    for k in range(Q.shape[0]):
        M[k] = pin.crba(model, data, Q[k])
    return M


def pin_rnea(model: pin.Model, data: pin.Data, Q: np.ndarray, DQ: np.ndarray, DDQ: np.ndarray) -> np.ndarray:
    """pinocchio RNEA, one state at a time."""
    tau = np.empty_like(Q)
    for k in range(Q.shape[0]):
        tau[k] = pin.rnea(model, data, Q[k], DQ[k], DDQ[k])
    return tau


def rtb_kin(ets: rtb.ETS, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """rtb pose (ETS.fkine takes a batch) and Jacobian (ETS.jacob0 only one state: a
    (N, n) argument silently returns the Jacobian of the first row)."""
    T = np.asarray(ets.fkine(Q).A).reshape(-1, 4, 4)
    J = np.empty((Q.shape[0], 6, Q.shape[1]))
    for k in range(Q.shape[0]):
        J[k] = ets.jacob0(Q[k])
    return T, J


def rtb_mass(robot: rtb.DHRobot, Q: np.ndarray) -> np.ndarray:
    """rtb inertia matrix (batch argument; loops over the states in Python internally)."""
    return np.asarray(robot.inertia(Q)).reshape(-1, robot.n, robot.n)


def rtb_rne(robot: rtb.DHRobot, Q: np.ndarray, DQ: np.ndarray, DDQ: np.ndarray) -> np.ndarray:
    """rtb inverse dynamics (batch argument: one call of the C frne)."""
    return np.asarray(robot.rne(Q, DQ, DDQ)).reshape(-1, robot.n)


# cross-check -------------------------------------------------------------------------


def upper_to_full(M: np.ndarray) -> np.ndarray:
    """Symmetric matrices from their upper triangles (pinocchio's crba contract)."""
    U = np.triu(M)
    return U + np.swapaxes(np.triu(M, 1), -1, -2)


def cross_check(results: dict[str, tuple], ref: str = "workbench") -> bool:
    """Print max |difference| to ``ref`` of every quantity; True if all are within tolerance."""
    (T0, J0), M0, tau0 = results[ref]
    ok = True
    print("cross-check on", T0.shape[0], "states, max |difference| to workbench:")
    for name, ((T, J), M, tau) in results.items():
        if name == ref:
            continue
        tol = TOL_PIN if name == "pinocchio" else TOL_RTB
        diffs = {
            "fk position": np.abs(T[:, :3, 3] - T0[:, :3, 3]).max(),
            "fk rotation": np.abs(T[:, :3, :3] - T0[:, :3, :3]).max(),
            "jacobian": np.abs(J - J0).max(),
            "mass matrix": np.abs(M - M0).max(),
            "inverse dynamics": np.abs(tau - tau0).max(),
        }
        cells = "  ".join(f"{k} {v:.1e}" for k, v in diffs.items())
        good = all(v <= tol for v in diffs.values())
        ok &= good
        print(f"  {name:<10} {cells}  (tol {tol:.0e}: {'ok' if good else 'FAIL'})")
    return ok


# one state ------------------------------------------------------------------------------


def bench_single(
    r: Robot, c: Robot, model: pin.Model, data: pin.Data, fid: int, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
) -> dict[str, list[float]]:
    """One state's fk + J, B and tau from Python: the robot's numpy methods as a user calls
    them (default: interpreted; ``with_compiled()``) against pinocchio called as a good user
    would (one ``computeFrameJacobian``, which runs the kinematics and places that frame,
    and its pose read; ``crba``, which fills the upper triangle only; ``rnea``), on the same
    preallocated arrays. Every call returns arrays of its own. Min over interleaved rounds:
    the machine is shared, and each contender meets the same load."""
    oMf, lwa = data.oMf, pin.LOCAL_WORLD_ALIGNED

    def pin_kin_one():
        J = pin.computeFrameJacobian(model, data, q, fid, lwa)
        return oMf[fid].homogeneous, J

    calls = {
        "fk + J": (lambda: r.kinematics(q), lambda: c.kinematics(q), pin_kin_one),
        "mass matrix": (lambda: r.mass_matrix(q), lambda: c.mass_matrix(q), lambda: pin.crba(model, data, q)),
        "inverse dynamics": (
            lambda: r.inverse_dynamics(q, dq, ddq),
            lambda: c.inverse_dynamics(q, dq, ddq),
            lambda: pin.rnea(model, data, q, dq, ddq),
        ),
    }
    for name, fns in calls.items():  # built, bound, and the same numbers
        out = [f() for f in fns] + [fns[0](), fns[1]()]
        flat = [np.concatenate([np.ravel(x) for x in (o if isinstance(o, tuple) else (o,))]) for o in out]
        if name == "mass matrix":
            flat[2] = upper_to_full(out[2]).ravel()
        worst = max(float(np.abs(f - flat[0]).max()) for f in flat[1:])
        if worst > TOL_PIN:
            raise SystemExit(f"one-state {name} disagrees with pinocchio by {worst:.1e}: not timing")
    rounds, n = 40, 1000  # short blocks, many rounds: the min finds the quiet moments of a shared machine
    us = {name: [np.inf] * 3 for name in calls}
    for _ in range(rounds):
        for name, fns in calls.items():
            for i, f in enumerate(fns):
                us[name][i] = min(us[name][i], timeit.timeit(f, number=n) / n * 1e6)
    print(f"  one state from Python [us], min of {rounds} interleaved rounds of {n:,} calls")
    head = f"{'quantity':<18}{'default':>9}{'compiled':>10}{'pinocchio':>11}{'default/pin':>13}{'compiled/pin':>14}"
    print("  " + head)
    for name, (wb, cp, pn) in us.items():
        print(f"  {name:<18}{wb:>9.2f}{cp:>10.2f}{pn:>11.2f}{wb / pn:>13.2f}{cp / pn:>14.2f}")
    return us


# main ----------------------------------------------------------------------------------


def main() -> None:
    """Cross-check the three models, time them and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=30_000, help="number of random joint states")
    ap.add_argument(
        "--rtb-states", type=int, default=None, help="time rtb on this many states and scale (default: all)"
    )
    ap.add_argument("--repeats", type=int, default=3, help="best of this many repeats")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--arms", nargs="*", default=list(ARMS), help="real arms to time as well (ur5, panda)")
    args = ap.parse_args()
    N, R = args.states, args.repeats
    N_rtb = min(args.rtb_states or N, N)

    r = workbench_robot()
    rng = np.random.default_rng(args.seed)
    Q = rng.uniform(r.limits.q_min, r.limits.q_max, size=(N, r.n))
    DQ, DDQ = rng.standard_normal((N, r.n)), rng.standard_normal((N, r.n))

    model = pin.buildModelFromUrdf(str(URDF_PATH))
    data = model.createData()
    fid = model.nframes - 1
    dh = rtb_robot(r, ScaraData())
    ets = dh.ets()

    c = r.with_compiled()
    evaluators: dict[str, tuple[Callable, Callable, Callable]] = {
        "workbench": (lambda Q: wb_kin(r, Q), r.mass_matrix, r.inverse_dynamics),
        "compiled": (lambda Q: wb_kin(c, Q), c.mass_matrix, c.inverse_dynamics),
        "pinocchio": (
            lambda Q: pin_kin(model, data, fid, Q),
            lambda Q: pin_mass(model, data, Q),
            lambda Q, DQ, DDQ: pin_rnea(model, data, Q, DQ, DDQ),
        ),
        "rtb": (lambda Q: rtb_kin(ets, Q), lambda Q: rtb_mass(dh, Q), lambda Q, DQ, DDQ: rtb_rne(dh, Q, DQ, DDQ)),
    }

    print(
        f"SCARA without motors, {N:,} random states (seed {args.seed}); versions: workbench {version('workbench')}, "
        f"casadi {version('casadi')}, pinocchio {pin.__version__}, roboticstoolbox {version('roboticstoolbox-python')}"
    )
    print(f"pinocchio end-effector frame: {model.frames[fid].name!r}; rtb ETS: {ets}")

    # cross-check (the workbench call on 20 states also builds those functions)
    n_chk = 20
    qc, dqc, ddqc = Q[:n_chk], DQ[:n_chk], DDQ[:n_chk]
    results = {name: (kin(qc), mass(qc), rnea(qc, dqc, ddqc)) for name, (kin, mass, rnea) in evaluators.items()}
    kin_p, M_p, tau_p = results["pinocchio"]
    results["pinocchio"] = (kin_p, upper_to_full(M_p), tau_p)
    if not cross_check(results):
        raise SystemExit("models disagree: not timing")

    # warm-up of the batch size used below (builds and caches the mapped CasADi functions)
    t0 = time.perf_counter()
    wb_kin(r, Q), r.mass_matrix(Q), r.inverse_dynamics(Q, DQ, DDQ)
    print(f"workbench warm-up (build Function.map({N}) of fk, J, B, tau): {time.perf_counter() - t0:.3f} s")
    t0 = time.perf_counter()
    wb_kin(c, Q), c.mass_matrix(Q), c.inverse_dynamics(Q, DQ, DDQ)
    print(f"compiled warm-up (generate, compile or load from the cache, map): {time.perf_counter() - t0:.3f} s")

    # timing
    times: dict[str, list[float]] = {}
    for name, (kin, mass, rnea) in evaluators.items():
        n_states = N_rtb if name == "rtb" else N
        q, dq, ddq = Q[:n_states], DQ[:n_states], DDQ[:n_states]
        scale = N / n_states
        t = [best_of(R, kin, q), best_of(R, mass, q), best_of(R, rnea, q, dq, ddq)]
        times[name] = [x * scale for x in t]

    # table
    rtb_note = "all states" if N_rtb == N else f"timed on {N_rtb:,} states, scaled x{N / N_rtb:g}"
    print(f"\nseconds for {N:,} states, best of {R} (rtb: {rtb_note})")
    head = (
        f"{'quantity':<18}{'workbench':>11}{'compiled':>10}{'pinocchio loop':>16}{'rtb':>10}"
        f"{'pin/wb':>9}{'pin/comp':>10}{'rtb/wb':>9}"
    )
    print(head)
    print("-" * len(head))
    rows = [*QUANTITIES, "total"]
    for i, q_name in enumerate(rows):
        wb, cp, pn, rt = (
            sum(times[k]) if q_name == "total" else times[k][i] for k in ("workbench", "compiled", "pinocchio", "rtb")
        )
        print(f"{q_name:<18}{wb:>11.4f}{cp:>10.4f}{pn:>16.4f}{rt:>10.4f}{pn / wb:>9.1f}{pn / cp:>10.1f}{rt / wb:>9.1f}")
    us = {k: sum(v) / N * 1e6 for k, v in times.items()}
    print("per state, total [us]: " + ", ".join(f"{k} {v:.2f}" for k, v in us.items()))
    bench_single(r, c, model, data, fid, Q[0], DQ[0], DDQ[0])
    for arm in args.arms:
        bench_arm(arm, N, R, args.seed)


ARMS = {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}


def pin_coriolis(model: pin.Model, data: pin.Data, Q: np.ndarray, DQ: np.ndarray) -> np.ndarray:
    """pinocchio's Coriolis matrix, one state at a time."""
    C = np.empty((Q.shape[0], model.nv, model.nv))
    for k in range(Q.shape[0]):
        C[k] = pin.computeCoriolisMatrix(model, data, Q[k], DQ[k])
    return C


def pin_nle(model: pin.Model, data: pin.Data, Q: np.ndarray, DQ: np.ndarray) -> np.ndarray:
    """pinocchio's nonLinearEffects (C dq + g), one state at a time."""
    h = np.empty_like(Q)
    for k in range(Q.shape[0]):
        h[k] = pin.nonLinearEffects(model, data, Q[k], DQ[k])
    return h


def bench_arm(arm: str, N: int, R: int, seed: int) -> None:
    """A real arm of example-robot-data: workbench interpreted and compiled against a
    pinocchio loop on the same URDF (joints the workbench locks locked in pinocchio too)."""
    t0 = time.perf_counter()
    r = robots.load(f"example-robot-data:{ARMS[arm]}")
    load_s = time.perf_counter() - t0
    c = r.with_compiled()
    full = pin.buildModelFromUrdf(r.info["urdf"])
    locked = [full.getJointId(name) for name in r.info.get("locked_joints", [])]
    model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    data = model.createData()
    fid = model.getFrameId(r.info["ee_frame"], pin.FrameType.BODY)
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(r.limits.q_min), r.limits.q_min, -np.pi)
    hi = np.where(np.isfinite(r.limits.q_max), r.limits.q_max, np.pi)
    Q = rng.uniform(lo, hi, size=(N, r.n))
    DQ, DDQ = rng.standard_normal((N, r.n)), rng.standard_normal((N, r.n))
    evaluators = {
        name: (lambda Q, x=x: wb_kin(x, Q), x.mass_matrix, x.inverse_dynamics, x.coriolis, x.nonlinear_effects)
        for name, x in (("workbench", r), ("compiled", c))
    }
    evaluators["pinocchio"] = (
        lambda Q: pin_kin(model, data, fid, Q),
        lambda Q: upper_to_full(pin_mass(model, data, Q)),
        lambda Q, DQ, DDQ: pin_rnea(model, data, Q, DQ, DDQ),
        lambda Q, DQ: pin_coriolis(model, data, Q, DQ),
        lambda Q, DQ: pin_nle(model, data, Q, DQ),
    )
    n_chk = 20
    args = {"kin": (Q[:n_chk],), "mass": (Q[:n_chk],), "rnea": (Q[:n_chk], DQ[:n_chk], DDQ[:n_chk])}
    args["coriolis"] = args["nle"] = (Q[:n_chk], DQ[:n_chk])
    ref = None
    print(f"\n{arm}: {r.n} joints, end effector {r.info['ee_frame']!r}; load {load_s:.2f} s")
    for name, fns in evaluators.items():
        t0 = time.perf_counter()
        out = [f(*a) for f, a in zip(fns, args.values(), strict=True)]
        if name != "pinocchio":
            print(
                f"  {name} first call on {n_chk} states (builds, compiles or loads): {time.perf_counter() - t0:.2f} s"
            )
        flat = [*out[0], *out[1:]]
        if ref is None:
            ref = flat
            continue
        worst = max(float(np.abs(a - b).max()) for a, b in zip(flat, ref, strict=True))
        print(f"  cross-check {name} against workbench: max |difference| {worst:.1e}")
        if worst > TOL_PIN:
            raise SystemExit("models disagree: not timing")
    for x in (r, c):  # the batch size below: build and cache the mapped Functions
        wb_kin(x, Q), x.mass_matrix(Q), x.inverse_dynamics(Q, DQ, DDQ), x.coriolis(Q, DQ), x.nonlinear_effects(Q, DQ)
    times = {}
    for name, (kin, mass, rnea, cor, nle) in evaluators.items():
        times[name] = [best_of(R, kin, Q), best_of(R, mass, Q), best_of(R, rnea, Q, DQ, DDQ)]
        times[name] += [best_of(R, cor, Q, DQ), best_of(R, nle, Q, DQ)]
    head = f"{'quantity':<18}{'workbench':>11}{'compiled':>10}{'pinocchio loop':>16}{'pin/wb':>9}{'pin/comp':>10}"
    print(f"  seconds for {N:,} states, best of {R}")
    print("  " + head)
    for i, q_name in enumerate([*QUANTITIES, "Coriolis matrix", "C dq + g", "fk + J, B, tau"]):
        wb, cp, pn = (sum(times[k][:3]) if i == 5 else times[k][i] for k in ("workbench", "compiled", "pinocchio"))
        print(f"  {q_name:<18}{wb:>11.4f}{cp:>10.4f}{pn:>16.4f}{pn / wb:>9.2f}{pn / cp:>10.2f}")
    bench_single(r, c, model, data, fid, Q[0], DQ[0], DDQ[0])


if __name__ == "__main__":
    main()
