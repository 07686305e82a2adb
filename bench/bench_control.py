"""Benchmark: the closed-loop simulation of the stairway at 1 kHz, workbench vs numpy + pinocchio
and roboticstoolbox-python.

The report's path ``problems/stairway.toml`` sampled at 1 kHz (30,001 control steps), its joint
trajectory by the closed-form IK, the SCARA without motor terms (pinocchio and rtb have no rotor
model) carrying the 4 kg payload at the flange; the plant is integrated by RK4 with 4 sub-steps
per control period, the torque held over the period. It times

1. computed torque in joint space with the nominal model (payload unknown), K_P = 2500,
   K_D = 100: workbench ``simulate`` (the whole loop as chained CasADi ``mapaccum`` chunks,
   interpreted and compiled) vs the same loop in numpy over pinocchio (``rnea`` for the law,
   ``aba`` for the plant, the payload a body of the plant's model) vs roboticstoolbox-python
   (``rne`` and ``accel`` of a DH model; on a prefix, scaled); the trajectories are compared;
2. the same law through the torque QP: inside the graph (CasADi's proxqp plugin) against the
   closed-form run (the daqp and proxqp plugins), and proxsuite kept warm in a Python loop
   (``step_us``);
3. impedance control (report Eq. 10-11) against a compliant plane at z = 0.5 m, which the
   stairway enters where it runs low: workbench (closed form, and the torque QP with the
   daqp plugin in the graph) vs the same loop in numpy over pinocchio (frame Jacobian and
   classical acceleration for the task, ``crba`` and ``nle`` for the law, the contact force
   through J_p^T into ``aba`` in every RK4 stage);
4. adaptive control (Slotine-Li, only m_l4 adapts, K_pi = 0.1): workbench vs a numpy +
   pinocchio loop of the same law (B, C and g of the estimate from ``crba``,
   ``computeCoriolisMatrix`` and ``computeGeneralizedGravity``, the regressor column of m_l4
   from a model with a unit mass at the flange).

Times are wall times (``time.perf_counter``), best of ``--repeats``; workbench's are the whole
``simulate`` call (building the Functions, compiling or loading the cached library, the loop)
and its loop alone (``step_us`` x steps).

Run from the repository root (needs the ``bench`` extra)::

    pip install -e .[bench]
    python bench/bench_control.py [--repeats 3] [--rtb-steps 300]
"""

from __future__ import annotations

import argparse
import time
from importlib.metadata import version
from pathlib import Path as FsPath

import numpy as np
import pinocchio as pin
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.controllers.laws import Adaptive, InverseDynamics
from workbench.controllers.plant import Payload, Plant
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import Controller, Reference, simulate
from workbench.ocp.joints import task_to_joints
from workbench.problem import read_problem_file
from workbench.robots import load
from workbench.robots.scara import URDF_PATH, motorless_pi
from workbench.stages.plan import PlanStage

PROBLEM = FsPath(__file__).resolve().parent.parent / "problems" / "stairway.toml"
DT, SUBSTEPS, K_P, K_D = 1e-3, 4, 2500.0, 100.0
PAYLOAD = 4.0  # [kg] at the flange


def reference(robot) -> Reference:
    problem = read_problem_file(PROBLEM)
    spec = PlanStage().read(problem.tables["plan"], robot, problem)
    task = spec.path.sample(1000.0)
    return Reference(task_to_joints(robot, spec.path, task, spec.elbow, spec.limits, singular_ok=True), task)


def pin_models():
    """(controller's model: the URDF, plant's model: the URDF with the payload, unit-mass model)."""
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    plant = pin.buildModelFromUrdf(str(URDF_PATH))
    last = plant.njoints - 1
    plant.inertias[last] = plant.inertias[last] + pin.Inertia(PAYLOAD, np.zeros(3), np.zeros((3, 3)))
    unit = pin.buildModelFromUrdf(str(URDF_PATH))
    for j in range(1, unit.njoints):
        unit.inertias[j] = pin.Inertia.Zero()
    unit.inertias[last] = pin.Inertia(1.0, np.zeros(3), np.zeros((3, 3)))
    return model, plant, unit


def rk4(accel, q, dq, tau, h: float, steps: int):
    for _ in range(steps):
        k1q, k1v = dq, accel(q, dq, tau)
        k2q, k2v = dq + h / 2 * k1v, accel(q + h / 2 * k1q, dq + h / 2 * k1v, tau)
        k3q, k3v = dq + h / 2 * k2v, accel(q + h / 2 * k2q, dq + h / 2 * k2v, tau)
        k4q, k4v = dq + h * k3v, accel(q + h * k3q, dq + h * k3v, tau)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq = dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, dq


def rows(ref: Reference):
    """(q_d, dq_d, ddq_d) with the hold-centred feed-forward workbench uses."""
    j = ref.joints
    ddq = np.vstack([np.diff(j.dq, axis=0) / DT, j.ddq[-1:]])  # the mean over each hold period
    return j.q, j.dq, ddq


def pin_computed_torque(ref: Reference, steps: int | None = None) -> np.ndarray:
    model, plant, _ = pin_models()
    data, pdata = model.createData(), plant.createData()
    q_d, dq_d, ddq_d = rows(ref)
    N = steps or len(q_d)
    q, dq = q_d[0].copy(), np.zeros(model.nv)
    accel = lambda q, dq, tau: pin.aba(plant, pdata, q, dq, tau)  # noqa: E731
    out = np.empty((N, model.nq))
    for k in range(N):
        out[k] = q
        y = ddq_d[k] + K_D * (dq_d[k] - dq) + K_P * (q_d[k] - q)
        tau = pin.rnea(model, data, q, dq, y)
        q, dq = rk4(accel, q, dq, tau, DT / SUBSTEPS, SUBSTEPS)
    return out


def rtb_computed_torque(ref: Reference, steps: int) -> np.ndarray:
    import roboticstoolbox as rtb
    from bench_model import rtb_robot  # noqa: E402

    from workbench.robots.scara import ScaraData

    d = ScaraData()
    ctrl = rtb_robot(load("scara"), d)
    plant = rtb_robot(load("scara"), d)
    plant.links[3].m = d.m_l4 + PAYLOAD
    plant.links[3].r = np.array([0.0, 0.0, d.m_l4 * d.l4 / (d.m_l4 + PAYLOAD)])
    assert isinstance(plant, rtb.DHRobot)
    q_d, dq_d, ddq_d = rows(ref)
    q, dq = q_d[0].copy(), np.zeros(4)
    out = np.empty((steps, 4))
    for k in range(steps):
        out[k] = q
        y = ddq_d[k] + K_D * (dq_d[k] - dq) + K_P * (q_d[k] - q)
        tau = ctrl.rne(q, dq, y)
        q, dq = rk4(lambda q, dq, tau: plant.accel(q, dq, tau), q, dq, tau, DT / SUBSTEPS, SUBSTEPS)
    return out


def pin_adaptive(ref: Reference, law: Adaptive, m_l4: float) -> tuple[np.ndarray, float]:
    model, plant, unit = pin_models()
    data, pdata, udata = model.createData(), plant.createData(), unit.createData()
    q_d, dq_d, ddq_d = rows(ref)
    N, n, last = len(q_d), model.nq, model.njoints - 1
    base = model.inertias[last]
    q, dq, mass = q_d[0].copy(), np.zeros(n), m_l4
    Lam, KD, gain = law.Lambda, law.K_D, 1.0 / float(np.asarray(law.K_pi).ravel()[0])
    accel = lambda q, dq, tau: pin.aba(plant, pdata, q, dq, tau)  # noqa: E731

    def torque(m, d, q, dq, dq_r, ddq_r):
        B = pin.crba(m, d, q)
        B = np.triu(B) + np.triu(B, 1).T
        return B @ ddq_r + pin.computeCoriolisMatrix(m, d, q, dq) @ dq_r + pin.computeGeneralizedGravity(m, d, q)

    out = np.empty((N, n))
    for k in range(N):
        out[k] = q
        e, de = q_d[k] - q, dq_d[k] - dq
        dq_r, ddq_r = dq_d[k] + Lam * e, ddq_d[k] + Lam * de
        sigma = dq_r - dq
        model.inertias[last] = pin.Inertia(mass, base.lever, base.inertia)  # the estimate of link 4
        tau = torque(model, data, q, dq, dq_r, ddq_r) + KD * sigma
        column = torque(unit, udata, q, dq, dq_r, ddq_r)  # Y_r's column of m_l4
        mass += DT * gain * column @ sigma
        q, dq = rk4(accel, q, dq, tau, DT / SUBSTEPS, SUBSTEPS)
    return out, mass


PLANE_Z, K_E, D_E = 0.5, 1e4, 20.0
M_D, KD_X, KP_X = 1.0, 100.0, 2500.0


def pin_impedance(ref: Reference) -> np.ndarray:
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    data = model.createData()
    last = model.njoints - 1
    local = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    rows = [0, 1, 2, 5]
    task = ref.task
    dt = DT
    ddp = np.vstack([np.diff(task.dp, axis=0) / dt, task.ddp[-1:]])
    ddphi = np.concatenate([np.diff(task.dphi) / dt, task.ddphi[-1:]])

    def contact(q, dq):
        pin.forwardKinematics(model, data, q, dq)
        pin.computeJointJacobians(model, data, q)
        Jp = pin.getJointJacobian(model, data, last, local)[:3]
        p, v = data.oMi[last].translation, Jp @ dq
        depth = PLANE_Z - p[2]
        fz = max(0.0, K_E * depth - D_E * v[2]) if depth > 0 else 0.0
        return Jp, np.array([0.0, 0.0, fz])

    def accel(q, dq, tau):
        Jp, f = contact(q, dq)
        return pin.aba(model, data, q, dq, tau + Jp.T @ f)

    q, dq = ref.joints.q[0].copy(), np.zeros(model.nv)
    out = np.empty((len(task.t), model.nq))
    for k in range(len(task.t)):
        out[k] = q
        pin.forwardKinematics(model, data, q, dq, np.zeros(model.nv))
        pin.computeJointJacobians(model, data, q)
        J6 = pin.getJointJacobian(model, data, last, local)
        J = J6[rows]
        a = pin.getClassicalAcceleration(model, data, last, local)
        Jdot_dq = np.concatenate([a.linear, a.angular])[rows]
        R, p = data.oMi[last].rotation, data.oMi[last].translation
        phi = np.arctan2(R[1, 0], R[0, 0])
        e = np.concatenate([task.p[k] - p, [np.angle(np.exp(1j * (task.phi[k] - phi)))]])
        de = np.concatenate([task.dp[k], [task.dphi[k]]]) - J @ dq
        ddx = np.concatenate([ddp[k], [ddphi[k]]])
        Jp, f = contact(q, dq)
        h = np.concatenate([-f, [0.0]])
        acc = M_D * ddx + KD_X * de + KP_X * e - M_D * Jdot_dq - h
        y = np.linalg.solve(J, acc / M_D)
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        tau = B @ y + pin.nonLinearEffects(model, data, q, dq) + J.T @ h
        q, dq = rk4(accel, q, dq, tau, DT / SUBSTEPS, SUBSTEPS)
    return out


def time_workbench(plant, controller, ref, repeats: int, compiled: bool):
    best, _, log = best_of(repeats, lambda: simulate(plant, controller, ref, compiled=compiled))
    return best, log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rtb-steps", type=int, default=300)
    args = ap.parse_args()
    scara = load("scara")
    robot = scara.with_pi(motorless_pi(scara.pi))
    ref = reference(robot)
    N = ref.joints.t.size
    plant = Plant.with_payload(robot, Payload(PAYLOAD), substeps=SUBSTEPS)
    ct = Controller(robot, InverseDynamics(K_P=K_P, K_D=K_D))
    print(
        f"workbench control benchmark: {N} steps at 1 kHz, RK4 x {SUBSTEPS}, casadi {version('casadi')}, pin {version('pin')}"
    )
    results = {}
    for compiled in (False, True):
        simulate(plant, ct, ref, compiled=compiled)  # warm-up (and, compiled, the cache)
        total, log = time_workbench(plant, ct, ref, args.repeats, compiled)
        results[compiled] = (total, log.step_us * N * 1e-6, log)
    pin_s, _, q_pin = best_of(args.repeats, lambda: pin_computed_torque(ref))
    log = results[True][2]
    diff = np.abs(log.q - q_pin).max()
    t0 = time.perf_counter()
    q_rtb = rtb_computed_torque(ref, args.rtb_steps)
    rtb_s = (time.perf_counter() - t0) * N / args.rtb_steps
    diff_rtb = np.abs(log.q[: args.rtb_steps] - q_rtb).max()
    print("\n1. computed torque, 30 s stairway (seconds; ratio = peer / workbench)")
    for compiled in (False, True):
        total, loop, _ = results[compiled]
        name = "compiled" if compiled else "interpreted"
        print(
            f"  workbench {name:12s} call {total:7.3f}  loop {loop:7.3f}  step {results[compiled][2].step_us:6.2f} us"
        )
    for name, peer in (("numpy+pinocchio", pin_s), ("roboticstoolbox", rtb_s)):
        ratios = "  ".join(
            f"{peer / results[c][0]:7.1f}x ({'compiled' if c else 'interpreted'})" for c in (False, True)
        )
        print(f"  {name:22s} {peer:8.3f} s   {ratios}")
    print(f"  |q_workbench - q_pinocchio| max {diff:.2e}; rtb over {args.rtb_steps} steps {diff_rtb:.2e}")

    print("\n2. the torque QP")
    cf_loop = results[True][1]
    for solver in ("casadi:daqp", "casadi:proxqp", "proxsuite"):
        qp = Controller(robot, InverseDynamics(K_P=K_P, K_D=K_D), TorqueQP(solver=solver))
        simulate(plant, qp, ref, compiled=True)
        total, _, qlog = best_of(args.repeats, lambda qp=qp: simulate(plant, qp, ref, compiled=True))
        loop = qlog.step_us * N * 1e-6
        same = np.abs(qlog.u - log.u).max()
        print(
            f"  {solver:14s} call {total:7.3f} s  loop {loop:7.3f} s  step {qlog.step_us:6.2f} us  "
            f"loop / closed-form loop {loop / cf_loop:5.2f}  max |u - u_cf| {same:.1e}"
        )

    print("\n3. impedance control against a compliant plane")
    from workbench.controllers.environment import CompliantPlane, Planes
    from workbench.controllers.interaction import Impedance

    plane = CompliantPlane([0.0, 0.0, PLANE_Z], [0.0, 0.0, 1.0], K_E, D_E)
    contact_plant = Plant(robot, environment=Planes((plane,)), substeps=SUBSTEPS)
    imp = Controller(robot, Impedance(M_d=M_D, K_D=KD_X, K_P=KP_X))
    imp_qp = Controller(robot, Impedance(M_d=M_D, K_D=KD_X, K_P=KP_X), TorqueQP(solver="casadi:daqp"))
    for c in (imp, imp_qp):
        simulate(contact_plant, c, ref, compiled=True)
    wb_imp = {
        (name, comp): best_of(args.repeats, lambda c=c, comp=comp: simulate(contact_plant, c, ref, compiled=comp))
        for name, c in (("cf", imp), ("qp", imp_qp))
        for comp in (False, True)
    }
    pin_imp, _, q_imp = best_of(args.repeats, lambda: pin_impedance(ref))
    ilog = wb_imp["cf", True][2]
    touching = float(np.mean(ilog.f[:, 2] > 0))
    for comp in (False, True):
        name = "compiled" if comp else "interpreted"
        cf, qp = wb_imp["cf", comp], wb_imp["qp", comp]
        print(
            f"  workbench {name:12s} {cf[0]:7.3f} s (QP daqp {qp[0]:7.3f} s, loop ratio "
            f"{qp[2].step_us / cf[2].step_us:4.2f})   numpy+pinocchio {pin_imp:7.3f} s   ratio {pin_imp / cf[0]:5.1f}x"
        )
    print(
        f"  in contact {100 * touching:.0f} % of the run; |q_workbench - q_pinocchio| max {np.abs(ilog.q - q_imp).max():.2e}"
    )

    print("\n4. adaptive control (m_l4 adapts)")
    # K_D about 17-20 times each joint's inertia, as in problems/adaptive-payload.toml, for the
    # motorless arm (B_11 = 6.4, B_22 = 1.4, B_33 = 3 + 4, B_44 = 0.001)
    law = Adaptive(Lambda=20.0, K_D=[120, 25, 120, 0.02], adapt=("m_l4",), K_pi=0.1)
    ad = Controller(robot, law)
    simulate(plant, ad, ref, compiled=True)
    wb = {c: best_of(args.repeats, lambda c=c: simulate(plant, ad, ref, compiled=c)) for c in (False, True)}
    pin_ad, _, (q_ad, mass) = best_of(args.repeats, lambda: pin_adaptive(ref, ad.law, robot.pi[3]))
    alog = wb[True][2]
    for c in (False, True):
        print(
            f"  workbench {'compiled' if c else 'interpreted':12s} {wb[c][0]:7.3f} s   numpy+pinocchio {pin_ad:7.3f} s   ratio {pin_ad / wb[c][0]:5.1f}x"
        )
    print(
        f"  m_l4 estimate: workbench {alog.xc[-1, 3]:.6f}, pinocchio loop {mass:.6f}; |dq| max {np.abs(alog.q - q_ad).max():.2e}"
    )


if __name__ == "__main__":
    main()
