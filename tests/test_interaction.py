"""Interaction control on a compliant plane: the plant with contact against its identities,
each law against its closed-form behaviour, the torque QP against the closed form and its
force bound."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers import PROBLEMS, cases
from workbench.controllers.environment import CompliantPlane, Planes
from workbench.controllers.interaction import ForceInnerPosition, ForceInnerVelocity, Impedance, ParallelForcePosition
from workbench.controllers.plant import Plant
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import Controller, Reference, control_step, simulate
from workbench.errors import SolverError, WorkbenchError
from workbench.trajectory import JointTrajectory

PLANE = CompliantPlane(point=[0.0, 0.0, 0.5], normal=[0.0, 0.0, 1.0], stiffness=1e4, damping=20.0)
K_E, D_E = 1e4, 20.0


@functools.cache
def problem(name: str):
    """(robot, plant, reference, main controller) of a shipped control problem."""
    from workbench.ocp.joints import task_to_joints
    from workbench.problem import read_problem_file
    from workbench.robots import load
    from workbench.stages.control import ControlStage
    from workbench.stages.plan import PlanStage

    robot = load("scara")
    pf = read_problem_file(PROBLEMS / f"{name}.toml")
    plan = PlanStage().read(pf.tables["plan"], robot, pf)
    spec = ControlStage().read(pf.tables["control"], robot, pf)
    task = plan.path.sample(plan.rate)
    joints = task_to_joints(robot, plan.path, task, plan.elbow, plan.limits, singular_ok=True)
    return robot, spec.plant, Reference(joints, task), spec.main.controller, spec


def normal_force(log):
    return log.f @ PLANE.normal


def test_logged_rows_satisfy_the_plant_dynamics_with_contact():
    robot, plant, ref, controller, _ = problem("impedance-plane")
    log = simulate(plant, controller, ref)
    p = plant.robot
    touching = np.flatnonzero(normal_force(log) > 1.0)
    assert touching.size > 1000
    for k in touching[::397]:
        q, dq = log.q[k], log.dq[k]
        Jp = p.jacobian(q)[:3]
        lhs = p.mass_matrix(q) @ log.ddq[k] + p.coriolis(q, dq) @ dq + p.gravity(q)
        assert lhs == pytest.approx(log.tau[k] + Jp.T @ log.f[k], abs=1e-9 * max(1.0, np.abs(log.tau[k]).max()))
        # the force is the plane's model at the logged state, along the normal only
        v = Jp @ dq
        depth = (PLANE.point - p.fk(q)[:3, 3]) @ PLANE.normal
        assert log.f[k] == pytest.approx(max(0.0, K_E * depth - D_E * PLANE.normal @ v) * PLANE.normal, abs=1e-9)
        assert log.depth[k] == pytest.approx(depth, abs=1e-12)


@pytest.mark.parametrize("damping", [0.0, D_E])
def test_work_of_the_torques_balances_the_robot_and_the_plane(damping, scara_motorless):
    """W_tau - E_dissipated = dE_robot + dE_elastic (friction off; pinocchio's energies)."""
    import pinocchio as pin

    from workbench.robots.scara import URDF_PATH

    robot, _, ref, controller, _ = problem("impedance-plane")
    plane = replace(PLANE, damping=damping)
    plant = Plant(scara_motorless, environment=Planes((plane,)))
    log = simulate(plant, Controller(scara_motorless, controller.law), ref)
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    data = model.createData()
    E = np.array(
        [
            pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q)
            for q, v in zip(log.q, log.dq, strict=True)
        ]
    )
    depth = log.depth
    elastic = 0.5 * K_E * np.maximum(depth, 0.0) ** 2
    work = np.concatenate([[0.0], np.cumsum(np.einsum("ki,ki->k", log.tau[:-1], np.diff(log.q, axis=0)))])
    f_n = normal_force(log)
    rate = np.gradient(depth, log.t)
    dissipated_power = np.where(depth > 0, f_n - K_E * np.maximum(depth, 0.0), 0.0) * rate
    dissipated = np.concatenate(
        [[0.0], np.cumsum(0.5 * (dissipated_power[1:] + dissipated_power[:-1]) * np.diff(log.t))]
    )
    residual = work - dissipated - (E - E[0]) - elastic
    assert elastic.max() > 0.05  # the plane stores energy (40 N over 4 mm)
    if damping == 0.0:
        assert np.abs(residual).max() < 1e-6 * np.abs(work).max()
    else:  # the dissipation by quadrature of sampled data: about 1 % of it
        assert dissipated[-1] > 1e-3
        assert np.abs(residual).max() < 0.03 * dissipated[-1]


def held_reference(robot, q: np.ndarray, duration: float) -> Reference:
    t = np.arange(int(round(duration * 1000)) + 1) / 1000.0
    joints = JointTrajectory(t=t, q=np.tile(q, (t.size, 1)), dq=np.zeros((t.size, 4)), ddq=np.zeros((t.size, 4)))
    return Reference.from_joints(robot, joints)


def test_impedance_static_balance_and_second_order_transient(scara):
    """Held 2 cm inside the plane from rest on its surface: the force settles at the series
    spring K_e K_P / (K_e + K_P) 0.02 m, and the penetration rises as the second-order system
    M_d, K_D + D_e, K_P + K_e (overshoot and 2 % settling time within 10 %; the force itself
    adds D_e d delta to it)."""
    q_d = scara.analytic_ik.point(np.array([0.65, 0.2, 0.48]), 0.1)
    ref = held_reference(scara, q_d, 1.0)
    M_d, K_D, K_P = 1.0, 60.0, 2500.0
    plant = Plant(scara, environment=Planes((PLANE,)))
    law = Impedance(M_d=M_d, K_D=K_D, K_P=K_P)
    log = simulate(plant, Controller(scara, law), ref, q0=q_d + [0.0, 0.0, 0.02, 0.0])
    f_n = normal_force(log)
    static = K_E * K_P / (K_E + K_P) * 0.02
    assert f_n[-1] == pytest.approx(static, rel=1e-6)
    w = np.sqrt((K_P + K_E) / M_d)
    zeta = (K_D + D_E) / (2 * M_d * w)
    overshoot = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    final = static / K_E
    assert log.depth[-1] == pytest.approx(final, rel=1e-6)
    assert (log.depth.max() - final) / final == pytest.approx(overshoot, rel=0.1)
    outside = np.flatnonzero(np.abs(log.depth - final) > 0.02 * final)
    settling = log.t[outside[-1] + 1]
    envelope = -np.log(0.02 * np.sqrt(1 - zeta**2)) / (zeta * w)  # the 2 % envelope of a step
    assert settling == pytest.approx(envelope, rel=0.1)


def test_force_loops_are_astatic_and_a_pure_p_leaves_the_predicted_error():
    for name in ("force-inner-position", "force-inner-velocity"):
        robot, plant, ref, controller, _ = problem(name)
        log = simulate(plant, controller, ref)
        assert abs(normal_force(log)[-1000:] - 40.0).max() < 1e-3
    robot, plant, ref, controller, _ = problem("force-inner-position")
    K_F = 1e-3
    law = replace(controller.law, K_F=np.full(4, K_F), K_I=np.zeros(4))
    log = simulate(plant, Controller(robot, law), ref)
    z0 = log.x[0, 2]
    predicted = (K_E * (0.5 - z0) + K_E * K_F * 40.0) / (1 + K_E * K_F)
    assert normal_force(log)[-1] == pytest.approx(predicted, rel=1e-6)
    assert 40.0 - predicted > 20.0  # the error a proportional outer loop leaves here


def test_the_printed_sign_of_eq_12_diverges():
    """A plant that applies any torque diverges at t = 0.256 s on d3; the real, saturating
    one is driven out of d3's range at t = 0.253 s by commands that grow past 1e4 N."""
    from workbench.checks import check_run

    robot, plant, ref, controller, _ = problem("force-inner-position")
    printed = Controller(robot, replace(controller.law, report_sign=True))
    with pytest.raises(SolverError, match=r"diverged at t = 0.256 s \(joint d3\)"):
        simulate(replace(plant, tau_max=None), printed, ref)
    log = simulate(plant, printed, ref)
    assert np.abs(log.u[:, 2]).max() > 1e4 and np.abs(log.tau).max(axis=0) == pytest.approx(plant.tau_max, rel=1e-12)
    kinds = {
        v.kind: v.message
        for v in check_run("control", "printed", robot.joint_names, log.t, log.q, log.dq, robot.limits)
    }
    assert "joint d3 reaches 0.8001, outside its range [0.1, 0.8], at t = 0.253 s" in kinds["joint range"]


def test_parallel_control_presses_and_tracks_while_pure_force_control_drifts():
    robot, plant, ref, controller, _ = problem("force-drift")
    drift = simulate(plant, controller, ref)
    parallel = simulate(plant, Controller(robot, ParallelForcePosition(K_F=1e-4, K_I=2e-3)), ref)
    tangent = np.eye(3) - np.outer(PLANE.normal, PLANE.normal)
    for log in (drift, parallel):
        assert normal_force(log)[-1] == pytest.approx(40.0, abs=1e-3)
    e = lambda log: np.linalg.norm((log.x_d[:, :3] - log.x[:, :3]) @ tangent, axis=1)  # noqa: E731
    path = np.linalg.norm((ref.task.p[-1] - ref.task.p[0]) @ tangent)
    assert e(drift)[-1] == pytest.approx(path, rel=1e-3)  # x and y stayed where they started
    assert np.abs(drift.x[:, :2] - drift.x[0, :2]).max() < 1e-6
    assert e(parallel)[-1] < 1e-4 and e(parallel).max() < 0.01


def test_torque_qp_is_the_closed_form_in_contact_and_holds_f_max():
    import proxsuite

    robot, plant, ref, controller, _ = problem("force-inner-position")
    cf = simulate(plant, controller, ref)
    step = control_step(plant, replace(controller, resolver=TorqueQP()), 1e-3)
    U = np.column_stack([ref.rows(), np.zeros((ref.joints.t.size, 11))])  # no noise on q, dq, f
    n = robot.n
    for k in np.flatnonzero(normal_force(cf) > 1.0)[::500]:
        x = np.concatenate([cf.q[k], cf.dq[k], cf.xc[k], np.zeros(3)])  # no force filter
        H, g, A, b, lb, ub = (np.array(v) for v in step.terms(x, U[k])[:6])
        sol = proxsuite.proxqp.dense.solve(
            H, g.ravel(), A, b.ravel(), np.eye(2 * n), lb.ravel(), ub.ravel(), eps_abs=1e-12, eps_rel=0
        )
        assert sol.x[n:] == pytest.approx(cf.u[k], abs=1e-8)
    assert normal_force(cf).max() > 48.0  # the closed form overshoots
    limited = simulate(plant, replace(controller, resolver=TorqueQP(f_max=45.0, f_horizon=0.005)), ref)
    assert normal_force(limited).max() <= 45.0 + 1e-6
    assert normal_force(limited)[-1] == pytest.approx(40.0, abs=1e-3)


def test_environment_and_force_law_inputs_are_checked(scara):
    with pytest.raises(WorkbenchError, match="nonzero normal") as exc:
        CompliantPlane([0, 0, 0.5], [0, 0, 0], 1e4)
    assert exc.value.key == "normal"
    with pytest.raises(WorkbenchError, match="> 0") as exc:
        CompliantPlane([0, 0, 0.5], [0, 0, 1], -1.0)
    assert exc.value.key == "stiffness"
    with pytest.raises(WorkbenchError, match=">= 0"):
        CompliantPlane([0, 0, 0.5], [0, 0, 1], 1e4, damping=-1.0)
    with pytest.raises(WorkbenchError, match="C_F is a P controller") as exc:
        Controller(scara, ForceInnerVelocity(K_I=1e-3))
    assert exc.value.key == "K_I"
    with pytest.raises(WorkbenchError, match="K_F > 0 or K_I > 0"):
        Controller(scara, ForceInnerPosition(K_F=0.0, K_I=0.0))
    with pytest.raises(WorkbenchError, match="symmetric positive definite") as exc:
        Controller(scara, Impedance(K_P=[[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    assert exc.value.key == "K_P"
    with pytest.raises(WorkbenchError, match="a list of 4 numbers"):
        Controller(scara, Impedance(M_d=[1.0, 2.0]))


IMPEDANCE = (PROBLEMS / "impedance-plane.toml").read_text()
FORCE = (PROBLEMS / "force-inner-position.toml").read_text()
BAD = {
    "zero-normal": (
        IMPEDANCE,
        "normal = [0.0, 0.0, 1.0]",
        "normal = [0, 0, 0]",
        "control.planes[0].normal: expected a nonzero normal",
    ),
    "negative-stiffness": (
        IMPEDANCE,
        "stiffness = 1e4",
        "stiffness = -1e4",
        "control.planes[0].stiffness: expected a number > 0",
    ),
    "negative-damping": (
        IMPEDANCE,
        "damping = 20.0",
        "damping = -2.0",
        "control.planes[0].damping: expected a number >= 0",
    ),
    "pulling": (FORCE, "f_d = [0.0, 0.0, 40.0]", "f_d = [0.0, 0.0, -40.0]", "control.f_d: the planes can only push"),
    "no-plane": (
        FORCE,
        "[[control.planes]]",
        "[[control.planez]]",
        "control.f_d: the force_inner_position law needs a [[control.planes]]",
    ),
    "p-only-velocity-loop": (
        FORCE,
        'law = "force_inner_position"',
        'law = "force_inner_velocity"',
        "control.K_I: the force_inner_velocity law's C_F is a P controller: K_I must be 0",
    ),
    "no-c-f": (
        FORCE,
        "K_F = 1e-4               # [m/N]\nK_I = 5e-3 ",
        "K_F = 0.0\nK_I = 0.0 ",
        "control.K_F: C_F needs K_F > 0 or K_I > 0",
    ),
    "gain-shape": (IMPEDANCE, "M_d = 1.0 ", "M_d = [1.0, 2.0] ", "control.M_d: expected a number, a list of 4 numbers"),
    "never-reaches": (
        IMPEDANCE,
        "point = [0.0, 0.0, 0.5]",
        "point = [0.0, 0.0, 0.3]",
        "control: the reference does not enter the plane: the closest it gets is 0.18 m from it",
    ),
    "printed-sign-commands-past-the-motors": (  # the saturating plant holds the state bounded: the commands tell
        FORCE.replace('limits = "report"', 'limits = "fail"'),
        "K_I = 5e-3               #",
        "K_I = 5e-3\nreport_sign = true #",
        "control: run 'force_inner_position/closed_form': joint d3 is commanded -159.4 (up to 1.048e+05), beyond its"
        " torque limit 150, at t = 0.009 s",
    ),
}


@pytest.mark.parametrize("case", cases(BAD, e2e=("printed-sign-commands-past-the-motors",)))
def test_bad_interaction_input_gives_one_line_and_no_output(case, tmp_path, capsys):
    from workbench.cli import main

    text, old, new, message = BAD[case]
    assert old in text, old
    path = tmp_path / "p.toml"
    body = text.replace(old, new, 1)
    if case == "no-plane":
        body = body[: body.index("[[control.planez]]")]
    path.write_text(body.replace('from = "impedance-plane.toml"', f'from = "{PROBLEMS / "impedance-plane.toml"}"'))
    out = tmp_path / "out"
    rc = main(["solve", str(path), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert not out.exists()


def test_force_sensor_filter_and_noise_reach_the_law_and_friction_opposes_sliding(scara):
    q_d = scara.analytic_ik.point(np.array([0.65, 0.2, 0.48]), 0.1)
    ref = held_reference(scara, q_d, 1.5)
    law = Controller(scara, Impedance(M_d=1.0, K_D=60.0, K_P=2500.0))
    start = q_d + [0.0, 0.0, 0.02, 0.0]
    ideal = simulate(Plant(scara, environment=Planes((PLANE,))), law, ref, q0=start)
    filtered = simulate(Plant(scara, environment=Planes((PLANE,)), force_filter=0.01), law, ref, q0=start)
    noisy = simulate(Plant(scara, environment=Planes((PLANE,)), noise_f=0.5, seed=3), law, ref, q0=start)
    static = K_E * 2500.0 / (K_E + 2500.0) * 0.02
    assert normal_force(filtered)[-1] == pytest.approx(static, rel=1e-4)  # the filter passes the steady state
    assert np.abs(normal_force(filtered) - normal_force(ideal)).max() > 1.0  # and lags the transient
    assert 1e-3 < np.std(noisy.u[-200:, 2] - ideal.u[-200:, 2]) < 5.0  # J^T h_e carries the noise
    # Coulomb friction on the plane: the tangential force opposes the sliding and is mu f_n
    plane = replace(PLANE, friction=0.3)
    robot, _, path_ref, controller, _ = problem("impedance-plane")
    log = simulate(Plant(robot, environment=Planes((plane,))), controller, path_ref)
    J = robot.jacobian(log.q)[:, :3]
    v = np.einsum("kij,kj->ki", J, log.dq)
    sliding = (normal_force(log) > 5.0) & (np.linalg.norm(v[:, :2], axis=1) > 0.01)
    f_t = log.f[sliding, :2]
    assert sliding.sum() > 500
    assert np.all(np.einsum("ki,ki->k", f_t, v[sliding, :2]) < 0)
    speed = np.linalg.norm(v[sliding, :2], axis=1)
    smoothed = speed / np.sqrt(speed**2 + plane.smoothing**2)  # Coulomb, smoothed at low speed
    assert np.linalg.norm(f_t, axis=1) == pytest.approx(0.3 * normal_force(log)[sliding] * smoothed, rel=1e-9)


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_the_plane_pushes_and_never_pulls_an_end_effector_leaving_it_at_speed(scara, friction):
    """1 mm inside the plane and leaving it at 1 m/s, K_e delta + D_e d(delta)/dt = 10 - 20 < 0:
    the plane lets go (no force, the free plant's acceleration), where a spring-damper would
    pull the end effector back with 10 N; entering at the same speed it pushes with 30 N."""
    q = np.array([0.3, 0.8, 0.1, 0.2])
    tip = scara.fk(q)[:3, 3]
    plane = CompliantPlane(point=tip + [0, 0, 1e-3], normal=[0, 0, 1], stiffness=K_E, damping=D_E, friction=friction)
    Jp = scara.jacobian(q)[:3]
    tau = scara.gravity(q)
    free = Plant(scara)
    for speed, expected in ((1.0, 0.0), (-1.0, K_E * 1e-3 + D_E)):  # leaving (up), entering (down)
        dq = np.linalg.lstsq(Jp, [0.0, 0.0, speed], rcond=None)[0]
        assert np.allclose(Jp @ dq, [0, 0, speed], atol=1e-12)
        ddq, f = (np.array(a).ravel() for a in Plant(scara, environment=plane).acceleration(q, dq, tau))
        assert f[2] == pytest.approx(expected, abs=1e-9) and f[2] >= 0
        if expected == 0:
            assert np.allclose(f, 0, atol=1e-12)
            assert np.allclose(ddq, np.array(free.acceleration(q, dq, tau)[0]).ravel(), atol=1e-9)
