"""The robot model against identities, finite differences, hand derivations and pinocchio."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pinocchio as pin
import pytest

from tests.helpers import PLANAR3R_URDF, ROOT, needs_compiler, random_states
from workbench import robots
from workbench.cli import main
from workbench.errors import UnreachableError, WorkbenchError
from workbench.robots.chain import lagrangian_dynamics
from workbench.robots.scara import URDF_PATH, ScaraData, inverse_kinematics, urdf

SPATIAL = ROOT / "tests" / "data" / "spatial3.urdf"
ALL = ["scara", "scara_motorless", "planar3r", "spatial3"]
IDS = ["scara", "scara-motorless", "planar3r", "spatial3"]


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_regressor_times_pi_equals_lagrangian_torque(make, request):
    robot = request.getfixturevalue(make)
    q, dq, ddq = random_states(robot, 50, seed=1)
    Y = robot.regressor(q, dq, ddq)
    B, C, g = robot.mass_matrix(q), robot.coriolis(q, dq), robot.gravity(q)
    lagrange = np.einsum("kij,kj->ki", B, ddq) + np.einsum("kij,kj->ki", C, dq) + g
    assert rel(Y @ robot.pi, lagrange) <= 1e-9
    # and the Newton-Euler inverse dynamics is the same torque
    assert rel(robot.inverse_dynamics(q, dq, ddq), lagrange) <= 1e-9


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_mass_matrix_symmetric_positive_definite_and_equal_to_kinetic_energy_hessian(make, request):
    import casadi as ca

    robot = request.getfixturevalue(make)
    q, _, _ = random_states(robot, 30, seed=2)
    B = robot.mass_matrix(q)
    assert np.max(np.abs(B - B.transpose(0, 2, 1))) <= 1e-12
    assert np.min(np.linalg.eigvalsh(B)) > 0
    qs, dqs = ca.SX.sym("q", robot.n), ca.SX.sym("dq", robot.n)
    hessian = ca.Function("B", [qs], [lagrangian_dynamics(robot.chain, qs, dqs, robot.pi).B])
    fn = robot.fn  # the composite-rigid-body B against the Jacobian of Newton-Euler in ddq too
    newton_euler = ca.Function("B_ne", [fn.q], [ca.jacobian(fn._tau, fn.ddq)])
    for k in range(5):
        assert rel(B[k], np.array(hessian(q[k]))) <= 1e-12
        assert rel(B[k], np.array(newton_euler(q[k]))) <= 1e-12


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_bdot_minus_2c_is_skew_symmetric(make, request):
    robot = request.getfixturevalue(make)
    q, dq, _ = random_states(robot, 20, seed=3)
    h = 1e-6
    for k in range(len(q)):
        Bdot = (robot.mass_matrix(q[k] + h * dq[k]) - robot.mass_matrix(q[k] - h * dq[k])) / (2 * h)
        N = Bdot - 2 * robot.coriolis(q[k], dq[k])
        assert np.max(np.abs(N + N.T)) <= 1e-7 * max(1.0, np.max(np.abs(Bdot)))


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_geometric_jacobian_equals_finite_differences_of_fk(make, request):
    robot = request.getfixturevalue(make)
    q, _, _ = random_states(robot, 10, seed=4)
    h = 1e-6
    for qk in q:
        J = robot.jacobian(qk)
        R = robot.fk(qk)[:3, :3]
        for i in range(robot.n):
            e = np.zeros(robot.n)
            e[i] = h
            Tp, Tm = robot.fk(qk + e), robot.fk(qk - e)
            assert np.allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * h), J[:3, i], atol=1e-8)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ R.T  # skew(omega)
            assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, i], atol=1e-8)


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_jdot_dq_equals_finite_differences(make, request):
    robot = request.getfixturevalue(make)
    q, dq, _ = random_states(robot, 5, seed=5)
    h = 1e-6
    for qk, dqk in zip(q, dq, strict=True):
        Jdot = (robot.jacobian(qk + h * dqk) - robot.jacobian(qk - h * dqk)) / (2 * h)
        assert np.allclose(robot.jdot_dq(qk, dqk), Jdot @ dqk, atol=1e-7)


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_forward_dynamics_inverts_inverse_dynamics(make, request):
    robot = request.getfixturevalue(make)
    q, dq, ddq = random_states(robot, 20, seed=6)
    tau = robot.inverse_dynamics(q, dq, ddq)
    assert rel(robot.forward_dynamics(q, dq, tau), ddq) <= 1e-9


def test_energy_balance_under_free_motion(scara):
    """With tau = 0, d/dt (T + U) = 0: integrate one short RK4 step and compare."""
    robot = scara
    q = np.array([0.3, 1.1, 0.5, -0.4])
    dq = np.array([1.0, -0.7, 0.3, 2.0])

    def energy(q, dq):
        B = robot.mass_matrix(q)
        m3 = robot.pi[2] + robot.pi[3] + robot.pi[15]  # masses lifted by d3
        return 0.5 * dq @ B @ dq + m3 * 9.81 * q[2]

    def f(x):
        return np.concatenate([x[4:], robot.forward_dynamics(x[:4], x[4:], np.zeros(4))])

    x, dt = np.concatenate([q, dq]), 1e-3
    e0 = energy(q, dq)
    for _ in range(20):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(energy(x[:4], x[4:]) - e0) <= 1e-9 * abs(e0)


def test_batch_equals_single_calls(scara):
    robot = scara
    q, dq, ddq = random_states(robot, 7, seed=7)
    for name, args in (("fk", (q,)), ("jacobian", (q,)), ("mass_matrix", (q,)), ("regressor", (q, dq, ddq))):
        batch = getattr(robot, name)(*args)
        for k in range(len(q)):
            assert np.array_equal(batch[k], getattr(robot, name)(*(a[k] for a in args)))
    T, J = robot.kinematics(q)
    assert np.array_equal(T, robot.fk(q)) and np.array_equal(J, robot.jacobian(q))


def test_bad_shapes_raise_a_clear_error(scara):
    with pytest.raises(WorkbenchError, match=r"inputs must all be \(4,\) or \(N, 4\)"):
        scara.fk(np.zeros(3))


# --- the SCARA against the report ------------------------------------------------------


def test_fk_at_hand_computed_configurations(scara):
    robot = scara
    # outstretched along x, d3 = 0.5
    T = robot.fk(np.array([0.0, 0.0, 0.5, 0.0]))
    assert np.allclose(T, [[1, 0, 0, 1.0], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]], atol=1e-15)
    # elbow at 90 deg: tip at (a1, a2), yaw = theta1 + theta2 + theta4
    T = robot.fk(np.array([0.0, math.pi / 2, 0.3, 0.25]))
    yaw = math.pi / 2 + 0.25
    assert np.allclose(T[:3, 3], [0.5, 0.5, 0.3], atol=1e-15)
    assert np.allclose(T[:2, :2], [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]], atol=1e-15)
    # first point of Table 1 through the closed-form IK and back
    p = np.array([0.8 / math.sqrt(2) + 0.2, 0.8 / math.sqrt(2), 13 / 25])
    for elbow in (1, -1):
        q = inverse_kinematics(robot, p, 0.3, elbow)
        T = robot.fk(q)
        assert np.allclose(T[:3, 3], p, atol=1e-14)
        assert math.isclose(math.atan2(T[1, 0], T[0, 0]), 0.3, abs_tol=1e-14)


def test_jacobian_is_appendix_a2(scara):
    robot = scara
    a1 = a2 = 0.5
    for t1, t2, d3, t4 in random_states(robot, 5, seed=8)[0]:
        s1, c1, s12, c12 = math.sin(t1), math.cos(t1), math.sin(t1 + t2), math.cos(t1 + t2)
        J = [
            [-a1 * s1 - a2 * s12, -a2 * s12, 0, 0],
            [a1 * c1 + a2 * c12, a2 * c12, 0, 0],
            [0, 0, 1, 0],
            [0, 0, 0, 0],
            [0, 0, 0, 0],
            [1, 1, 0, 1],
        ]
        assert np.allclose(robot.jacobian(np.array([t1, t2, d3, t4])), J, atol=1e-15)


def test_one_closed_form_ik_serves_points_batches_and_nlps(scara):
    """The batch, the single point and the CasADi expression are one definition: they agree
    with each other and fk inverts them on both elbows; theta1 is unwrapped along a circle."""
    import casadi as ca

    ik = scara.analytic_ik
    a = np.linspace(0, 4 * np.pi, 400)  # twice around the base: theta1 must not jump
    P = np.column_stack([0.7 * np.cos(a), 0.7 * np.sin(a), np.full_like(a, 0.4)])
    phi = 0.3 + 0.1 * a
    for elbow in (1, -1):
        Q, ok = ik.solve(P, phi, elbow)
        assert ok.all() and np.max(np.abs(np.diff(Q[:, 0]))) < 0.1
        T = scara.fk(Q)
        assert np.allclose(T[:, :3, 3], P, atol=1e-14)
        assert np.allclose(np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0])), phi, atol=1e-12)
        assert np.all(elbow * Q[:, 1] >= 0)
        p, f = ca.SX.sym("p", 3), ca.SX.sym("f")
        expr = ca.Function("ik", [p, f], [ik.expression(p, f, elbow)])
        for k in (0, 57, 399):
            single = ik.point(P[k], phi[k], elbow)
            assert np.allclose(scara.fk(single)[:3, 3], P[k], atol=1e-14)
            assert np.allclose(np.array(expr(P[k], phi[k])).ravel(), single, atol=1e-14)
    _, ok = ik.solve(np.array([[1.2, 0.0, 0.5], [0.7, 0.0, 2.0], [0.7, 0.0, 0.5]]), np.zeros(3))
    assert ok.tolist() == [False, False, True]


def test_ik_rejects_unreachable_points(scara):
    with pytest.raises(UnreachableError, match="outside"):
        inverse_kinematics(scara, np.array([1.2, 0.0, 0.5]))
    with pytest.raises(UnreachableError, match="d3 range"):
        inverse_kinematics(scara, np.array([0.7, 0.0, 2.0]))


def hand_regressor(q, dq, ddq, d: ScaraData, g0: float = 9.81) -> np.ndarray:
    """Appendix A, Eq. (24), derived again by hand, with its misprints corrected and motor 3
    on link 2 (it turns with theta1 + theta2 and does not move with d3)."""
    a1, a2 = d.a1, d.a2
    _, t2, _, _ = q
    d1, d2, _, _ = dq
    dd1, dd2, dd3, dd4 = ddq
    s2, c2 = math.sin(t2), math.cos(t2)
    kr1, kr2, kr3, kr4 = d.kr
    Y = np.zeros((4, 20))
    tip = [  # a point mass at the end of link 2 (link 3, link 4, motor 4 and motor 3)
        (a1**2 + a2**2) * dd1 + a2**2 * dd2 + a1 * a2 * (2 * dd1 + dd2) * c2 - a1 * a2 * d2 * (2 * d1 + d2) * s2,
        a2**2 * (dd1 + dd2) + a1 * a2 * dd1 * c2 + a1 * a2 * d1**2 * s2,
    ]
    Y[0, 1] = Y[0, 13] = a1**2 * dd1  # link 2 and motor 2 at the elbow
    for col in (2, 3, 14, 15):
        Y[0, col], Y[1, col] = tip
    Y[2, 2] = Y[2, 3] = Y[2, 15] = g0 + dd3  # motor 3 (col 14) does not move with d3
    Y[0, 5] = a1 * (2 * dd1 + dd2) * c2 - a1 * d2 * (2 * d1 + d2) * s2
    Y[1, 5] = a1 * dd1 * c2 + a1 * d1**2 * s2
    Y[0, 8] = dd1
    Y[0, 9] = Y[1, 9] = Y[0, 10] = Y[1, 10] = dd1 + dd2
    Y[0, 11] = Y[1, 11] = Y[3, 11] = dd1 + dd2 + dd4
    Y[0, 16] = kr1**2 * dd1
    Y[0, 17], Y[1, 17] = dd1 + kr2 * dd2, kr2 * dd1 + kr2**2 * dd2
    s3, s4 = dd1 + dd2 + kr3 * dd3, dd1 + dd2 + kr4 * dd4
    Y[0, 18] = Y[1, 18] = s3
    Y[2, 18] = kr3 * s3
    Y[0, 19] = Y[1, 19] = s4
    Y[3, 19] = kr4 * s4
    return Y


def test_regressor_equals_corrected_appendix_a(scara):
    robot, d = scara, ScaraData()
    q, dq, ddq = random_states(robot, 20, seed=9)
    for k in range(len(q)):
        assert np.allclose(robot.regressor(q[k], dq[k], ddq[k]), hand_regressor(q[k], dq[k], ddq[k], d), atol=1e-12)


def test_printed_appendix_a_entries_that_hold(scara):
    """Entries of Eqs. (19) and (22) that the report prints right, with our default data."""
    robot, d = scara, ScaraData()
    q = np.array([0.4, -1.2, 0.5, 0.3])
    B, g = robot.mass_matrix(q), robot.gravity(q)
    assert math.isclose(B[0, 2], d.I_m3 * d.k_r3, rel_tol=1e-12)  # b13
    assert math.isclose(B[1, 2], d.I_m3 * d.k_r3, rel_tol=1e-12)  # b23
    assert math.isclose(B[0, 3], d.I_l4 + d.I_m4 * d.k_r4, rel_tol=1e-12)  # b14
    assert math.isclose(B[3, 3], d.I_l4 + d.I_m4 * d.k_r4**2, rel_tol=1e-12)  # b44
    # b33 and g3 without m_m3: motor 3 rides on link 2 (the report adds m_m3 to both)
    assert math.isclose(B[2, 2], d.I_m3 * d.k_r3**2 + d.m_l3 + d.m_l4 + d.m_m4, rel_tol=1e-12)
    assert np.allclose(g, [0, 0, (d.m_l3 + d.m_l4 + d.m_m4) * 9.81, 0], atol=1e-12)


# --- pinocchio ---------------------------------------------------------------------------


def pin_model(path):
    model = pin.buildModelFromUrdf(str(path))
    return model, model.createData()


def test_motorless_scara_equals_pinocchio_crba_and_rnea(scara_motorless):
    model, data = pin_model(URDF_PATH)
    robot = scara_motorless
    q, dq, ddq = random_states(robot, 30, seed=10)
    for k in range(len(q)):
        B = pin.crba(model, data, q[k])
        B = np.triu(B) + np.triu(B, 1).T
        assert np.max(np.abs(robot.mass_matrix(q[k]) - B)) <= 1e-9
        assert (
            np.max(np.abs(robot.inverse_dynamics(q[k], dq[k], ddq[k]) - pin.rnea(model, data, q[k], dq[k], ddq[k])))
            <= 1e-9
        )


def test_motor_terms_differ_from_pinocchio_armature_by_the_rotor_coupling_only(scara):
    """Pinocchio with motor masses on the carrying links and armature k_r^2 I_m misses
    exactly sum_i I_mi (s_i s_i^T - k_ri^2 e_i e_i^T), s_i the rotor's spin map."""
    d = ScaraData()
    model, data = pin_model(URDF_PATH)
    for jid, (mass, x) in ((1, (d.m_m2, d.a1)), (2, (d.m_m3, d.a2)), (3, (d.m_m4, 0.0))):
        placement = pin.SE3(np.eye(3), np.array([x, 0.0, 0.0]))
        model.appendBodyToJoint(jid, pin.Inertia(mass, np.zeros(3), np.zeros((3, 3))), placement)
    model.armature = d.kr**2 * np.array([d.I_m1, d.I_m2, d.I_m3, d.I_m4])
    data = model.createData()
    spin = np.array([[d.k_r1, 0, 0, 0], [1, d.k_r2, 0, 0], [1, 1, d.k_r3, 0], [1, 1, 0, d.k_r4]])
    Im = np.array([d.I_m1, d.I_m2, d.I_m3, d.I_m4])
    coupling = sum(
        Im[i] * (np.outer(spin[i], spin[i]) - d.kr[i] ** 2 * np.outer(np.eye(4)[i], np.eye(4)[i])) for i in range(4)
    )
    assert np.max(np.abs(coupling)) > 1e-3  # the coupling is not negligible
    robot = scara
    q, dq, ddq = random_states(robot, 10, seed=11)
    for k in range(len(q)):
        B = pin.crba(model, data, q[k])
        B = np.triu(B) + np.triu(B, 1).T
        assert np.max(np.abs(robot.mass_matrix(q[k]) - B - coupling)) <= 1e-9
        tau = pin.rnea(model, data, q[k], dq[k], ddq[k]) + coupling @ ddq[k]  # constant coupling: no C term
        assert np.max(np.abs(robot.inverse_dynamics(q[k], dq[k], ddq[k]) - tau)) <= 1e-9


def test_scara_urdf_through_pinocchio_equals_casadi_scara_without_motors(scara_motorless, scara_urdf):
    assert URDF_PATH.read_text() == urdf(), "scara.urdf is stale: regenerate it with workbench.robots.scara.urdf()"
    a, b = scara_urdf, scara_motorless
    q, dq, ddq = random_states(a, 20, seed=12)
    for name, args in (("fk", (q,)), ("jacobian", (q,)), ("mass_matrix", (q,)), ("inverse_dynamics", (q, dq, ddq))):
        assert np.max(np.abs(getattr(a, name)(*args) - getattr(b, name)(*args))) <= 1e-9


@pytest.mark.parametrize(
    "path", [SPATIAL, ROOT / "workbench" / "robots" / "planar3r.urdf"], ids=["spatial3", "planar3r"]
)
def test_urdf_robot_equals_pinocchio(path):
    robot = robots.load(path)
    model, data = pin_model(path)
    fid = model.nframes - 1
    q, dq, ddq = random_states(robot, 20, seed=13)
    for k in range(len(q)):
        pin.forwardKinematics(model, data, q[k], dq[k], ddq[k])
        pin.updateFramePlacements(model, data)
        assert np.max(np.abs(robot.fk(q[k]) - data.oMf[fid].homogeneous)) <= 1e-12
        J = pin.computeFrameJacobian(model, data, q[k], fid, pin.LOCAL_WORLD_ALIGNED)
        assert np.max(np.abs(robot.jacobian(q[k]) - J)) <= 1e-12
        B = pin.crba(model, data, q[k])
        assert np.max(np.abs(robot.mass_matrix(q[k]) - (np.triu(B) + np.triu(B, 1).T))) <= 1e-9
        assert (
            np.max(np.abs(robot.inverse_dynamics(q[k], dq[k], ddq[k]) - pin.rnea(model, data, q[k], dq[k], ddq[k])))
            <= 1e-9
        )
        assert np.max(np.abs(robot.gravity(q[k]) - pin.computeGeneralizedGravity(model, data, q[k]))) <= 1e-9
        C = pin.computeCoriolisMatrix(model, data, q[k], dq[k])
        assert np.max(np.abs(robot.coriolis(q[k], dq[k]) @ dq[k] - C @ dq[k])) <= 1e-9
        Y = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
        assert np.max(np.abs(robot.regressor(q[k], dq[k], ddq[k]) - Y)) <= 1e-9
        # classical acceleration of the end effector: J ddq + dJ dq
        pin.forwardKinematics(model, data, q[k], dq[k], np.zeros(robot.n))
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        assert np.max(np.abs(robot.jdot_dq(q[k], dq[k]) - np.concatenate([acc.linear, acc.angular]))) <= 1e-9


ARMS = {  # example-robot-data URDF -> (joints kept, the default end effector, joints locked)
    "ur_description/urdf/ur5_robot.urdf": (6, "tool0", []),
    "panda_description/urdf/panda.urdf": (7, "panda_hand_tcp", ["panda_finger_joint1", "panda_finger_joint2"]),
    "kinova_description/robots/kinova.urdf": (6, "j2s6s200_end_effector", []),
    "xarm_description/urdf/xarm7.urdf": (7, "link_eef", []),
    "z1_description/urdf/z1.urdf": (6, "gripperStator", ["jointGripper"]),
    "talos_data/robots/talos_left_arm.urdf": (6, "wrist_left_ft_tool_link", ["gripper_left_joint"]),
    "so_arm_description/urdf/so100.urdf": (5, "gripper", ["gripper"]),
}


@pytest.mark.parametrize("relative", list(ARMS), ids=[k.split("/")[-1][:-5] for k in ARMS])
def test_real_arms_keep_the_joints_to_their_tool_and_equal_pinocchio(relative):
    """Real arms: the joints from the base to a tool frame (fingers and mimic joints locked,
    their bodies carried), continuous joints as unbounded revolute ones; fk, J, B, rnea and
    the regressor against pinocchio's own reduced model, continuous joints as (cos, sin)."""
    from tests.helpers import example_robot_urdf

    path = example_robot_urdf(relative)
    n, ee, locked = ARMS[relative]
    robot = robots.load(path)
    assert (robot.n, robot.info["ee_frame"], robot.info["locked_joints"]) == (n, ee, locked)
    # the reference: pinocchio's full model with the locked joints at rest at their neutral
    # position, whose dynamics on the kept joints are the kept rows and columns
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    fid = next(i for i, f in enumerate(model.frames) if f.name == ee and f.type == pin.FrameType.BODY)
    kept = [j for j in range(1, model.njoints) if model.names[j] not in locked]
    v = [model.joints[j].idx_v for j in kept]
    unbounded = [model.joints[j].nq == 2 for j in kept]
    assert list(np.isinf(robot.limits.q_max)) == unbounded
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(np.where(unbounded, -np.pi, robot.limits.q_min), np.where(unbounded, np.pi, robot.limits.q_max))
        dq, ddq = rng.normal(size=n), rng.normal(size=n)
        q_pin, dq_pin, ddq_pin = pin.neutral(model), np.zeros(model.nv), np.zeros(model.nv)
        for k, j in enumerate(kept):
            i = model.joints[j].idx_q
            q_pin[i : i + 1 + unbounded[k]] = [np.cos(q[k]), np.sin(q[k])] if unbounded[k] else [q[k]]
        dq_pin[v], ddq_pin[v] = dq, ddq
        pin.forwardKinematics(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        assert np.abs(robot.fk(q) - data.oMf[fid].homogeneous).max() < 1e-12
        J = pin.computeFrameJacobian(model, data, q_pin, fid, pin.LOCAL_WORLD_ALIGNED)
        assert np.abs(robot.jacobian(q) - J[:, v]).max() < 1e-12
        B = pin.crba(model, data, q_pin)
        B = np.triu(B) + np.triu(B, 1).T
        assert np.abs(robot.mass_matrix(q) - B[np.ix_(v, v)]).max() < 1e-9
        tau = pin.rnea(model, data, q_pin, dq_pin, ddq_pin)[v]
        assert np.abs(robot.inverse_dynamics(q, dq, ddq) - tau).max() < 1e-9
        assert np.abs(robot.regressor(q, dq, ddq) @ robot.pi - tau).max() < 1e-9


def test_a_wrong_frame_name_lists_the_frames():
    from tests.helpers import example_robot_urdf

    with pytest.raises(
        WorkbenchError, match="no frame named 'hand'; the frames are panda_link1, .*panda_hand_tcp"
    ) as exc:
        robots.load(example_robot_urdf("panda_description/urdf/panda.urdf"), "hand")
    assert exc.value.key == "ee_frame"


def test_casadi_functions_are_exposed_for_optimization(scara):
    import casadi as ca

    robot = scara
    q = ca.SX.sym("q", 4)
    w = ca.sqrt(ca.det(robot.fn.jacobian(q)[:3, :] @ robot.fn.jacobian(q)[:3, :].T))
    dw = ca.Function("dw", [q], [ca.gradient(w, q)])
    # w = a1 a2 |sin theta2|, so dw/dtheta2 = a1 a2 cos theta2 for theta2 in (0, pi)
    assert np.allclose(np.array(dw([0.1, 0.7, 0.5, 0.0])).ravel(), [0, 0.25 * math.cos(0.7), 0, 0], atol=1e-12)


def test_missing_and_invalid_urdf_give_workbench_errors(tmp_path):
    with pytest.raises(WorkbenchError, match="URDF file not found"):
        robots.load(tmp_path / "none.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot>\n  <link name='a'>\n")
    with pytest.raises(WorkbenchError, match="not valid XML at line 3, column 1") as exc:
        robots.load(bad)
    assert exc.value.key == "model"
    bad.write_text("<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/></joint></robot>")
    with pytest.raises(WorkbenchError, match="not a valid URDF"):
        robots.load(bad)
    bad.write_text("<sdf><model/></sdf>")
    with pytest.raises(WorkbenchError, match="its root element is <sdf>"):
        robots.load(bad)


def test_a_robot_is_loaded_once_per_file_content_and_again_when_the_file_changes(tmp_path):
    """The same URDF bytes (and frame) give the same Robot, its Functions built once; the file
    edited in place (a heavier first link) gives a new Robot with pinocchio's new mass."""
    path = tmp_path / "arm.urdf"
    path.write_text(PLANAR3R_URDF.read_text())
    first = robots.load(path)
    assert robots.load(path) is first and robots.load(path, "link3") is not first
    heavier = PLANAR3R_URDF.read_text().replace('<mass value="4.0"/>', '<mass value="6.5"/>', 1)
    assert heavier != PLANAR3R_URDF.read_text()
    path.write_text(heavier)
    second = robots.load(path)
    model = pin.buildModelFromUrdf(str(path))
    assert second is not first and not np.array_equal(second.pi, first.pi)
    assert sum(second.pi[k] for k, name in enumerate(second.pi_names) if name.endswith(".m")) == pytest.approx(
        sum(inertia.mass for inertia in model.inertias)
    )


def test_a_urdf_called_scara_has_no_closed_form_ik(tmp_path, scara_urdf, scara):
    assert scara.analytic_ik is not None and scara_urdf.analytic_ik is None and scara_urdf.name == "scara"


def test_an_end_effector_frame_fixed_to_the_base_is_refused():
    with pytest.raises(WorkbenchError, match="fixed to the base"):
        robots.load(ROOT / "workbench" / "robots" / "planar3r.urdf", "base")


@pytest.mark.e2e
def test_a_fixed_joint_named_like_a_link_and_a_one_joint_arm_load_and_agree_with_pinocchio(tmp_path, capsys):
    """Pinocchio refuses to reduce a model whose joint frame has a link's name ("Several
    frames match"): the clashing frames are renamed; and a one-joint arm keeps a (6, 1) Jacobian."""
    text = PLANAR3R_URDF.read_text()
    assert '<joint name="tool" type="fixed">' in text
    (tmp_path / "c.urdf").write_text(
        text.replace('<joint name="tool" type="fixed">', '<joint name="link3" type="fixed">')
    )
    robot = robots.load(tmp_path / "c.urdf", "link2")  # locks the third joint
    assert robot.n == 2 and robot.info["locked_joints"]
    model = pin.buildModelFromUrdf(str(tmp_path / "c.urdf"))
    data = model.createData()
    q = np.array([0.3, -0.4])
    pin.framesForwardKinematics(model, data, np.concatenate([q, [0.0]]))
    fid = next(i for i, f in enumerate(model.frames) if f.name == "link2" and f.type == pin.FrameType.BODY)
    assert np.allclose(robot.fk(q), data.oMf[fid].homogeneous, atol=1e-12)
    one = robots.load(tmp_path / "c.urdf", "link1")
    assert one.n == 1 and one.jacobian(np.array([0.2])).shape == (6, 1)
    assert one.jacobian(np.zeros((3, 1))).shape == (3, 6, 1) and one.mass_matrix(np.array([0.2])).shape == (1, 1)
    (tmp_path / "m.toml").write_text(
        '[robot]\nmodel = "c.urdf"\nee_frame = "link1"\n[manipulability]\npositions = [[0, 0.5, 0]]\ntasks = ["position"]\n'
    )
    rc = main(["solve", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 0, capsys.readouterr().err


@pytest.mark.parametrize("relative", ["ur_description/urdf/ur5_robot.urdf", "panda_description/urdf/panda.urdf"])
def test_the_coriolis_matrix_from_newton_euler_is_christoffel_s_and_pinocchio_s(relative):
    """C = 1/2 d(C dq)/d dq with C dq from Newton-Euler (ddq = 0, minus g): the Christoffel
    matrix of the Lagrangian to 1e-12, pinocchio's computeCoriolisMatrix, dB/dt - 2C skew."""
    import casadi as ca

    from tests.helpers import example_robot_urdf
    from workbench.robots.chain import lagrangian_dynamics

    path = example_robot_urdf(relative)
    robot = robots.load(path)
    n = robot.n
    qs, dqs = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    christoffel = ca.Function("C", [qs, dqs], [lagrangian_dynamics(robot.chain, qs, dqs, robot.pi).C])
    full = pin.buildModelFromUrdf(str(path))
    model = pin.buildReducedModel(full, list(range(n + 1, full.njoints)), pin.neutral(full))  # fingers locked
    data = model.createData()
    q, dq, _ = random_states(robot, 5, seed=21)
    for k in range(len(q)):
        C = robot.coriolis(q[k], dq[k])
        assert np.max(np.abs(C - np.array(christoffel(q[k], dq[k])))) <= 1e-12
        assert np.max(np.abs(C - pin.computeCoriolisMatrix(model, data, q[k], dq[k]))) <= 1e-9
        h = pin.nonLinearEffects(model, data, q[k], dq[k])
        assert np.max(np.abs(robot.nonlinear_effects(q[k], dq[k]) - h)) <= 1e-9
        assert np.max(np.abs(C @ dq[k] + robot.gravity(q[k]) - h)) <= 1e-9
        eps = 1e-6
        Bdot = (robot.mass_matrix(q[k] + eps * dq[k]) - robot.mass_matrix(q[k] - eps * dq[k])) / (2 * eps)
        N = Bdot - 2 * C
        assert np.max(np.abs(N + N.T)) <= 1e-7
    assert robot.fn.coriolis.n_instructions() < christoffel.n_instructions()


@needs_compiler
def test_a_compiled_robot_gives_the_interpreted_numbers_and_falls_back_without_a_compiler(
    ur5, monkeypatch, tmp_path, capsys
):
    """``with_compiled``: the numpy calls run the Functions as C (cached on disk), to 1e-12;
    without a C compiler they run interpreted, and one line says so."""
    import workbench.compiled as comp

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    q, dq, ddq = random_states(ur5, 50, seed=31)
    fast, slow = ur5.with_compiled(), ur5.with_compiled(False)
    assert fast.compiled and slow.compiled is False and ur5.compiled is None
    for name, args in (("kinematics", (q,)), ("inverse_dynamics", (q, dq, ddq)), ("coriolis", (q[0], dq[0]))):
        a, b = getattr(fast, name)(*args), getattr(slow, name)(*args)
        for x, y in zip(a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,), strict=True):
            assert x.shape == y.shape and np.abs(x - y).max() <= 1e-12
    assert len(list(tmp_path.glob("*.so"))) == 3  # one library per Function, in the cache
    again = robots.load(ur5.info["urdf"]).with_compiled()
    assert np.abs(again.inverse_dynamics(q, dq, ddq) - ur5.inverse_dynamics(q, dq, ddq)).max() <= 1e-12
    assert "fn" not in again.__dict__  # found in the cache by the model's key: no SX Function built
    other = robots.load(ur5.info["urdf"]).with_pi(ur5.pi * 1.1).with_compiled()
    assert (
        np.abs(other.inverse_dynamics(q, dq, ddq) - ur5.with_pi(ur5.pi * 1.1).inverse_dynamics(q, dq, ddq)).max()
        <= 1e-12
    )
    assert len(list(tmp_path.glob("*.so"))) == 4  # other parameters, another library
    monkeypatch.setattr(comp, "compiler", lambda: None)
    monkeypatch.setattr(comp, "_warned", [])
    plain = ur5.with_compiled()
    assert np.array_equal(plain.gravity(q[0]), ur5.gravity(q[0]))
    assert capsys.readouterr().err.count("no C compiler found") == 1


@needs_compiler
def test_a_default_robot_compiles_a_batch_that_pays_and_finds_the_library_for_one_state(ur5, monkeypatch, tmp_path):
    """compiled = None (the default): one state and a short batch run interpreted and build
    no library; a batch whose interpreting would outlast its compiling (90,000 states of B)
    compiles it, with the interpreted numbers; a robot made afterwards finds that library
    for one state without building its SX Functions."""
    from workbench.compiled import pays

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    robot = ur5.with_compiled(None)
    q, _, _ = random_states(ur5, 90_000, seed=4)
    robot.mass_matrix(q[0])
    robot.mass_matrix(q[:100])
    assert not list(tmp_path.glob("*.so"))
    assert pays(ur5.fn.mass_matrix.n_instructions(), len(q)) and not pays(ur5.fn.mass_matrix.n_instructions(), 100)
    B = robot.mass_matrix(q)
    assert [p.name.split("-")[0] for p in tmp_path.glob("*.so")] == ["mass_matrix"]
    assert np.abs(B[::997] - ur5.with_compiled(False).mass_matrix(q[::997])).max() <= 1e-12
    fresh = robots.load(ur5.info["urdf"]).with_compiled(None)
    assert np.abs(fresh.mass_matrix(q[1]) - B[1]).max() <= 1e-12 and "fn" not in fresh.__dict__


@pytest.mark.e2e
@needs_compiler
def test_a_corrupted_cached_library_is_rebuilt_and_an_unwritable_cache_is_replaced(tmp_path):
    """In fresh processes (a library a process has loaded stays mapped): a cached file that
    is no library is built again, and a cache folder that cannot be made is replaced by a
    temporary one with one line."""
    import json
    import subprocess
    import sys

    from tests.helpers import example_robot_urdf

    script = (
        "import json, sys, numpy as np; from workbench import robots; "
        f"r = robots.load({str(example_robot_urdf('ur_description/urdf/ur5_robot.urdf'))!r}); "
        "q = np.array([0.1, -0.5, 0.4, 0.2, 0.3, -0.1]); "
        "print(json.dumps([r.with_compiled().gravity(q).tolist(), r.gravity(q).tolist()]))"
    )

    def run(cache):
        env = {**os.environ, "WORKBENCH_CACHE": str(cache)}
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
        compiled, interpreted = json.loads(done.stdout)
        assert np.abs(np.array(compiled) - interpreted).max() <= 1e-12
        return done.stderr

    cache = tmp_path / "cache"
    run(cache)
    (library,) = cache.glob("gravity-*.so")
    corrupt = tmp_path / "corrupt"
    corrupt.write_bytes(b"not a shared library")
    os.replace(corrupt, library)
    run(cache)  # rebuilt in place
    assert library.read_bytes()[:4] == b"\x7fELF"
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder should be")
    assert "is not writable: compiled code goes to" in run(blocked / "cache")


def test_one_state_calls_take_the_short_path_and_return_their_own_arrays(ur5):
    """After the first call, one state goes straight through the bound buffer: the same
    numbers as the batch, shapes (4, 4) and (6, n), arrays that later calls do not change."""
    q = np.array([0.1, -0.5, 0.4, 0.2, 0.3, -0.1])
    ur5.kinematics(q)  # builds and binds
    T, J = ur5.kinematics(q)
    T2, J2 = ur5.kinematics(q + 0.3)
    Tb, Jb = ur5.kinematics(np.stack([q, q + 0.3]))
    assert T.shape == (4, 4) and J.shape == (6, 6) and T.flags.c_contiguous and J.flags.c_contiguous
    assert np.array_equal(T, Tb[0]) and np.array_equal(J, Jb[0]) and np.array_equal(J2, Jb[1])
    assert not np.array_equal(T, T2)  # the first result was not overwritten by the second call
    g = ur5.gravity(q)
    assert ur5.gravity(q).shape == (6,) and np.array_equal(ur5.gravity(q), g)


def test_every_one_state_call_equals_its_batch_row_and_other_inputs_take_the_general_path(scara):
    """The short calls of one, two and three inputs give the batch's numbers exactly; a list,
    an int array, and a (1, n) batch take the checked path and give the same numbers."""
    q, dq, ddq = random_states(scara, 3, seed=11)
    batch_B = scara.mass_matrix(q)
    for name, args in (
        ("mass_matrix", (q,)),
        ("coriolis", (q, dq)),
        ("nonlinear_effects", (q, dq)),
        ("inverse_dynamics", (q, dq, ddq)),
        ("forward_dynamics", (q, dq, ddq)),
    ):
        f = getattr(scara, name)
        batch = f(*args)
        for k in range(3):
            f(*(a[k] for a in args))
            assert np.array_equal(f(*(a[k] for a in args)), batch[k]), name
        assert np.array_equal(f(*(list(a[0]) for a in args)), batch[0]), name
        assert np.array_equal(f(*(a[:1] for a in args))[0], batch[0]), name
    qi = np.array([1, 0, 0, 2])
    assert np.array_equal(scara.fk(qi), scara.fk(qi.astype(float)))
    fresh = scara.with_pi(scara.pi)  # a new object: nothing built yet
    early = fresh.mass_matrix  # looked up before the first call: the method, not the short call
    assert np.array_equal(early(q[0]), scara.mass_matrix(q[0])) and np.array_equal(early(q[1]), batch_B[1])
    assert fresh.mass_matrix is not early and fresh.mass_matrix.__doc__ == early.__doc__
    with pytest.raises(WorkbenchError, match=r"inputs must all be \(4,\) or \(N, 4\)"):
        scara.inverse_dynamics(q[0], dq[0], ddq[0, :3])


def test_threads_calling_one_robot_at_once_get_their_own_results(scara):
    """Each thread evaluates in buffers of its own: four threads calling the same robot's
    one-state fk and inverse dynamics, interleaved by the interpreter, each get the numbers
    of their own inputs (the batch's, computed before)."""
    import threading

    q, dq, ddq = random_states(scara, 4, seed=5)
    T, tau = scara.fk(q), scara.inverse_dynamics(q, dq, ddq)
    scara.fk(q[0]), scara.inverse_dynamics(q[0], dq[0], ddq[0])  # the short path built
    wrong = []

    def work(k: int) -> None:
        for _ in range(1500):
            if not np.array_equal(scara.fk(q[k]), T[k]) or not np.array_equal(
                scara.inverse_dynamics(q[k], dq[k], ddq[k]), tau[k]
            ):
                wrong.append(k)
                return

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # switch threads often: a shared buffer would be caught
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert wrong == []


def test_the_c_compiler_is_cc_from_the_environment_first(monkeypatch, tmp_path):
    import workbench.compiled as comp

    for name in ("mycc", "cc", "gcc"):
        exe = tmp_path / name
        exe.write_text("#!/bin/sh\n")
        exe.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("CC", "mycc")
    assert comp.compiler() == str(tmp_path / "mycc")
    monkeypatch.delenv("CC")
    assert comp.compiler() == str(tmp_path / "cc")
    (tmp_path / "cc").unlink()
    assert comp.compiler() == str(tmp_path / "gcc")
    (tmp_path / "gcc").unlink()
    assert comp.compiler() is None
