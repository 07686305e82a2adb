"""Elastic joints (Spong's model): the rigid limit, the energy, a joint's natural frequency,
the model identity on every logged row, the laws with both torque resolvers, bad input."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main
from workbench.controllers.elastic import ElasticJoints, rotor_inertias
from workbench.controllers.laws import Composite, FeedbackLinearization, InverseDynamics, Model
from workbench.controllers.plant import Plant
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import simulate
from workbench.controllers.step import Controller
from workbench.errors import WorkbenchError
from workbench.robots import Limits, Robot
from workbench.robots.chain import REVOLUTE, Chain, Joint, Rotor

STIFF = np.array([5000.0, 1200.0, 5.0e4, np.inf])  # problems/flexible-joint-ct.toml's


def one_joint(I_link: float = 0.05, I_m: float = 2e-4, kr: float = 50.0) -> Robot:
    """One revolute joint about the vertical (no gravity torque), a link of inertia I_link
    about the axis and a rotor (I_m, k_r) on the base: B = I_link + k_r^2 I_m."""
    A = np.zeros((1, 10, 2))
    A[0, 9, 0] = 1.0  # I_zz of the link
    chain = Chain(
        joints=(Joint("q", REVOLUTE, -1, np.eye(4), np.array([0.0, 0.0, 1.0])),),
        body_params=A,
        rotors=(Rotor(0, kr, 1),),
        ee_joint=0,
    )
    one = np.ones(1)
    limits = Limits(-10 * one, 10 * one, 10 * one, 100 * one, 100 * one)
    return Robot("one", chain, np.array([I_link, I_m]), ("I_l", "I_m"), ("q",), limits, np.array([kr]))


def free_motion(plant: Plant, x0: np.ndarray, dt: float, N: int) -> np.ndarray:
    """(N + 1, state) the plant's state every dt under u = 0 (RK4, one mapaccum)."""
    x = ca.SX.sym("x", plant.state_size)
    step = ca.Function("step", [x], [plant.rk4(x, ca.DM.zeros(plant.robot.n), dt)])
    X = np.array(step.mapaccum(N)(x0)).T
    return np.vstack([x0, X])


def test_the_rotor_inertias_split_between_motor_and_link_and_sum_to_the_rigid_b(scara):
    """B_m = k_r^2 I_m from the SCARA's pi (Eq. 23's I_m, the gear ratios), and B_L + B_m = B."""
    Bm = rotor_inertias(scara)
    I_m = scara.pi[16:20]
    assert np.allclose(Bm, scara.kr**2 * I_m, rtol=1e-15)
    e = ElasticJoints.of(scara, STIFF)
    q = np.array([0.3, 1.1, 0.4, -0.2])
    B_L = np.array(ca.DM(e.link_inertia(scara, ca.DM(q))))
    drop = np.r_[Bm[:3], 0.0]  # theta4 is rigid: its rotor stays on the link side
    assert np.allclose(B_L + np.diag(drop), scara.mass_matrix(q), rtol=0, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(B_L) > 0)


def test_with_every_joint_rigid_the_plant_is_todays_exactly(scara, stairway_reference):
    """Stiffness inf on every joint (or none): the rigid path, the same numbers to 1e-9 (here: bit for bit)."""
    ref = stairway_reference
    controller = Controller(scara, InverseDynamics())
    rigid = simulate(Plant(scara), controller, ref)
    inf = simulate(Plant(scara, elastic=ElasticJoints.of(scara, np.inf)), controller, ref)
    assert inf.theta is None
    assert np.array_equal(rigid.q, inf.q) and np.array_equal(rigid.tau, inf.tau)


def test_stiff_joints_tend_to_the_rigid_robot_as_1_over_k(scara, stairway_reference):
    r"""The rigid computed torque on the motor encoders: the motors go where the rigid robot's
    joints go and each link lags its motor by the spring's deflection ``z / K``, z about the
    torque tau it carries, so ``max |q - q_rigid| <= 2 max |tau| / K`` per joint (the bound
    this derivation gives with a factor 2 for the dynamic part; measured 0.84, 1.2-1.4, 0.9993
    times max |tau| / K on theta1, theta2, d3: d3 carries gravity's 39.3 N, its sag exactly
    39.3 / K); and the difference shrinks as 1/K: ten times stiffer, ten times closer (to 20 %)."""
    ref = stairway_reference
    rigid = simulate(Plant(scara), Controller(scara, InverseDynamics()), ref)
    tau = np.abs(rigid.tau).max(axis=0)[:3]
    gaps = []
    for k in (1e5, 1e6):
        e = ElasticJoints.of(scara, [k, k, k, np.inf], 0.0, "both")
        log = simulate(Plant(scara, elastic=e), Controller(scara, InverseDynamics(feedback="motor")), ref)
        gap = np.abs(log.q - rigid.q).max(axis=0)[:3]
        assert np.all(gap <= 2 * tau / k), (gap, tau / k)
        gaps.append(gap)
    assert np.allclose(gaps[0] / gaps[1], 10.0, rtol=0.2), gaps[0] / gaps[1]


def test_energy_is_conserved_without_damping_and_with_no_torque(scara):
    """All four joints elastic, D = 0, u = 0: E = 1/2 dq B_L dq + 1/2 dtheta B_m dtheta +
    1/2 K (theta - q)^2 + U_g, U_g = g . q (the SCARA's g(q) is constant: every axis is
    vertical). RK4 at h = 0.25 ms over 1 s: the fastest mode (d3, 27 Hz: omega h = 0.043)
    loses (omega h)^6 / 144 = 4e-11 of its amplitude a step; measured drift 2.9e-10 (E = 16.7 J)."""
    rng = np.random.default_rng(3)
    g0 = scara.gravity(np.zeros(4))
    assert np.allclose(scara.gravity(rng.uniform(-1, 1, 4)), g0, rtol=0, atol=1e-12)
    e = ElasticJoints.of(scara, [5000.0, 1200.0, 5.0e4, 10.0], 0.0)
    plant = Plant(scara, elastic=e, tau_max=None)
    q0, dq0 = np.array([0.2, 1.0, 0.4, 0.3]), np.array([0.5, -0.8, 0.1, 1.0])
    x0 = np.concatenate([q0, dq0, q0 + [2e-3, -3e-3, 1e-3, 0.05], dq0 + [0.1, 0.2, -0.05, 2.0]])
    X = free_motion(plant, x0, 1e-3, 1000)

    def energy(x):
        return e.energy(scara, x[:4], x[4:8], x[8:12], x[12:]) + g0 @ x[:4]

    E = np.array([energy(x) for x in X[::50]])
    assert np.abs(E - E[0]).max() / E[0] < 1e-8, np.abs(E - E[0]).max() / E[0]
    assert np.ptp(X[:, 8:12] - X[:, :4], axis=0).min() > 1e-4  # the springs did work: energy moved around


def test_a_single_joint_oscillates_at_its_natural_frequency():
    """One joint, u = 0, D = 0, released from a deflection: the link oscillates at
    omega = sqrt(K (1/B_L + 1/B_m)) (B_L = 0.05 kg m^2, B_m = 50^2 2e-4 = 0.5 kg m^2,
    K = 300 N m/rad: 12.93 Hz), by its zero crossings over 2 s, to 1e-6 (measured 4.6e-8; RK4's
    phase error, (omega h)^4 / 120 per step, is 1e-9 here)."""
    robot = one_joint()
    K = 300.0
    e = ElasticJoints.of(robot, K)
    omega = np.sqrt(K * (1 / 0.05 + 1 / 0.5))
    assert np.isclose(e.frequencies(robot, np.zeros(1))[0], omega, rtol=1e-12)
    plant = Plant(robot, elastic=e, tau_max=None)
    dt = 1e-3
    X = free_motion(plant, np.array([0.0, 0.0, 0.01, 0.0]), dt, 2000)
    centre = (0.05 * X[:, 0] + 0.5 * X[:, 2]) / 0.55  # the momentum is zero: the centre stays at rest
    assert np.ptp(centre) < 1e-12
    q = X[:, 0] - centre[0]
    t = np.arange(q.size) * dt
    k = np.flatnonzero(np.sign(q[:-1]) != np.sign(q[1:]))
    crossings = t[k] - q[k] * dt / (q[k + 1] - q[k])  # linear interpolation
    period = 2 * np.mean(np.diff(crossings))
    assert abs(2 * np.pi / period - omega) / omega < 1e-6
    # the FFT of the same signal peaks in the bin of omega
    f = np.fft.rfftfreq(q.size, dt)
    assert abs(f[np.argmax(np.abs(np.fft.rfft(q)))] - omega / (2 * np.pi)) <= f[1]


def test_every_row_holds_the_link_and_spring_identity(scara, stairway_reference):
    """B_L(q) ddq + C dq + g = K (theta - q) + D (dtheta - dq) on the elastic joints and = tau
    on the rigid one, on every logged row, to 1e-9 (relative to the torques)."""
    e = ElasticJoints.of(scara, STIFF, [1.0, 0.5, 20.0, 0.0], "both")
    log = simulate(
        Plant(scara, elastic=e), Controller(scara, Composite(K_v=[150.0, 38.0, 580.0, 0.0])), stairway_reference
    )
    k = slice(None, None, 97)
    q, dq, ddq = log.q[k], log.dq[k], log.ddq[k]
    lhs = scara.inverse_dynamics(q, dq, ddq) - ddq * np.r_[e.motor_inertia[:3], 0.0]
    rhs = log.tau[k].copy()
    i = e.joints
    rhs[:, i] = e.stiffness[i] * (log.theta[k] - q[:, i]) + e.damping[i] * (log.dtheta[k] - dq[:, i])
    assert np.abs(lhs - rhs).max() <= 1e-9 * max(1.0, np.abs(rhs).max())


def test_the_composite_law_runs_with_both_torque_resolvers_and_they_agree(scara, stairway_reference):
    """Closed form and QP (no bound active) give the same torques to the QP's tolerance, and
    the composite law tracks the links ten times closer than the rigid law on the motors."""
    e = ElasticJoints.of(scara, STIFF, 0.0, "both")
    plant = Plant(scara, elastic=e)
    law = Composite(K_v=[151.5, 38.3, 583.3, 0.0])
    cf = simulate(plant, Controller(scara, law), stairway_reference)
    qp = simulate(plant, Controller(scara, law, TorqueQP()), stairway_reference)
    assert np.abs(cf.u - qp.u).max() < 1e-7
    motor = simulate(plant, Controller(scara, InverseDynamics(feedback="motor")), stairway_reference)
    err = {name: np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1) for name, log in (("cf", cf), ("m", motor))}
    assert np.sqrt(np.mean(err["cf"] ** 2)) < 0.1 * np.sqrt(np.mean(err["m"] ** 2))


def test_the_library_refuses_what_the_model_cannot_hold(scara, planar3r):
    with pytest.raises(WorkbenchError, match="stiffnesses > 0"):
        ElasticJoints.of(scara, [1e4, 0.0, 1e4, np.inf])
    with pytest.raises(WorkbenchError, match="no rotor inertia"):
        ElasticJoints.of(planar3r, 1e3)  # a URDF arm: no motor side to put the spring against
    e = ElasticJoints.of(scara, STIFF * 1e4)
    # d3 at 5e8 N/m: its link is 4 kg (m_l3 + m_l4 + m_m4), its screw's rotor (2 pi / 0.02)^2 3e-5 kg
    omega = np.sqrt(5e8 * (1 / 4.0 + 1 / ((2 * np.pi / 0.02) ** 2 * 3e-5)))
    text = f"joint d3's elastic mode ({omega / 2 / np.pi:.4g} Hz, omega = {omega:.4g} rad/s): it needs a period "
    with pytest.raises(WorkbenchError, match=re.escape(text + f"below pi/omega = {np.pi / omega * 1e3:.4g} ms")):
        e.check_period(scara, np.array([0.3, 1.1, 0.4, 0.0]), 1e-3, 4)
    with pytest.raises(WorkbenchError, match=r"needs substeps >= 3 .*got 2"):  # ceil(omega dt) = ceil(0.9 pi)
        e.check_period(scara, np.array([0.3, 1.1, 0.4, 0.0]), 0.9 * np.pi / omega, 2)
    q = np.array([0.3, 1.1, 0.4, 0.0])
    B11 = scara.mass_matrix(q)[0, 0] - 80.0**2 * 2e-4  # theta1's link side: B minus k_r1^2 I_m1
    M = 1 / (1 / B11 + 1 / (80.0**2 * 2e-4))
    damped = ElasticJoints.of(scara, STIFF, [1e4, 0.0, 0.0, 0.0])  # overdamped: a fast pole at D / M
    with pytest.raises(
        WorkbenchError, match=rf"D / M = {1e4 / M:.4g} 1/s\) needs substeps >= {int(np.ceil(1e-3 * 1e4 / M))} "
    ):
        damped.check_period(scara, q, 1e-3, 4)
    with pytest.raises(WorkbenchError, match="encoders = 'both'"):
        Composite().check_measurement(ElasticJoints.of(scara, STIFF))


FL_LAW = 'law = "composite"\nK_P = 400.0                       # [1/s^2]\nK_D = 40.0                        # [1/s]\nK_v = [151.5, 38.3, 583.3, 0.0]   # the critical damping of each joint\'s mode at the start'  # flexible-joint-ct's law, gains and K_v


def bad_problem(tmp_path, old: str, new: str):
    text = (PROBLEMS / "flexible-joint-ct.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new).replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"'))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("5.0e4, inf]", "-5.0e4, inf]", "control.plant.joint_stiffness[2]: expected a stiffness > 0"),
        ("5.0e4, inf]", "0, inf]", "control.plant.joint_stiffness[2]: expected a stiffness > 0"),
        (
            "[5000.0, 1200.0, 5.0e4, inf]",
            "[5000.0, 1.2e9, 5.0e4, inf]",
            "cannot resolve joint theta2's elastic mode (9",
        ),
        ('encoders = "both"', 'encoders = "motor"', "control.plant.encoders: the composite law reads the joints'"),
        ('feedback = "motor"', 'feedback = "tip"', "control.compare[0].feedback: expected one of 'link', 'motor'"),
        ('resolver = "closed_form"', 'resolver = "mpc"', "control.resolver: the MPC predicts with the rigid model"),
        ("joint_stiffness = [", "joint_stiffnesses = [", "(did you mean 'joint_stiffness'?)"),
        ("joint_stiffness = [5000.0, 1200.0, 5.0e4, inf]", "", "control.plant.joint_damping: expected joint_stiffness"),
        (FL_LAW, 'law = "feedback_linearization"', "control.plant.joint_stiffness: feedback linearization needs every"),
        (
            "joint_damping = 0.0",
            "joint_damping = 0.0\nmotor_inertia = 1.0",
            "control.plant.motor_inertia: joint theta1 has",
        ),
        (FL_LAW, 'law = "feedback_linearization"\nbandwidth = -1.0', "control.bandwidth: expected a bandwidth > 0"),
        (  # the rigid law on the motors through the MPC: its loop has no motor states (was a traceback)
            FL_LAW + '\nresolver = "closed_form"',
            'law = "inverse_dynamics"\nfeedback = "motor"\nresolver = "mpc"',
            "control.resolver: the MPC predicts with the rigid model",
        ),
    ],
)
def test_bad_elastic_input_is_one_line_and_exit_2(tmp_path, capsys, old, new, expected):
    out = tmp_path / "out"
    rc = main(["solve", str(bad_problem(tmp_path, old, new)), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and expected in err[0], err
    assert not out.exists()


@pytest.mark.e2e
def test_the_shipped_problem_measures_what_its_header_says(shipped):
    """flexible-joint-ct: the composite law within 0.3 mm of the path, the deflection's
    columns in sim.csv, its plot, the joints' frequencies (10.5, 10.0, 27.3 Hz) in the summary."""
    out, summary = shipped("flexible-joint-ct", plots=True)
    control = summary["control"]
    assert control["max_position_error_m"] < 3e-4 and control["rms_position_error_m"] < 4e-5
    hz = control["elastic"]["natural_frequency_hz_at_start"]
    assert [round(hz[j], 1) for j in ("theta1", "theta2", "d3")] == [10.5, 10.0, 27.3]
    header = (out / "sim.csv").read_text().splitlines()[0].split(",")
    assert header[-6:] == ["theta1", "theta2", "theta3", "dtheta1", "dtheta2", "dtheta3"]
    assert (out / "control_deflection.png").stat().st_size > 10_000


def test_rk4_and_cvodes_integrate_the_elastic_plant_alike(scara, stairway_spec, stairway_task):
    """The composite loop over 0.5 s, the plant by RK4 (4 substeps at 1 kHz) and by CVODES
    (tolerance 1e-12): links and motors agree to 1e-8 (measured 5e-10), a thousandth of the
    deflection (0.78 mm on d3)."""
    from workbench.controllers.sim import Reference
    from workbench.ocp.joints import task_to_joints

    task = stairway_task.until(0.5)
    spec = stairway_spec
    ref = Reference(task_to_joints(scara, spec.path, task, spec.elbow, spec.limits, singular_ok=True), task)
    e = ElasticJoints.of(scara, STIFF, [1.0, 0.5, 20.0, 0.0], "both")
    controller = Controller(scara, Composite(K_v=[151.5, 38.3, 583.3, 0.0]))
    rk4 = simulate(Plant(scara, elastic=e), controller, ref)
    cvodes = simulate(Plant(scara, elastic=e), controller, ref, integrator="cvodes")
    assert np.abs(rk4.q - cvodes.q).max() < 1e-8 and np.abs(rk4.theta - cvodes.theta).max() < 1e-8
    assert np.abs(rk4.theta - rk4.q[:, :3]).max() > 1e-4


def test_feedback_linearization_makes_each_link_s_error_the_four_fold_pole_s_response(scara, planar3r):
    """A held target 0.1 rad (m) away, the start at rest, an exact model, every joint elastic
    and undamped: each link's error is the response of four poles at -omega,
    e(t) = e0 (1 + w t + (w t)^2/2 + (w t)^3/6) exp(-w t), up to the zero-order hold's error,
    first order in the period: halving it halves the deviation (measured at 1 ms: 0.45 % of e0
    on the single joint, 0.2-2.2 % on the SCARA's joints, the most on theta4's 32 Hz mode,
    0.9-5.1 % on the planar 3R URDF with its motors given beside the model)."""
    from workbench.controllers.sim import Reference
    from workbench.trajectory import JointTrajectory

    omega = 20.0
    cases = (
        (one_joint(), ElasticJoints.of(one_joint(), 300.0, 0.0, "both"), np.zeros(1), 0.006),
        (scara, ElasticJoints.of(scara, np.r_[STIFF[:3], 40.0], 0.0, "both"), np.array([0.3, 1.2, 0.1, 0.2]), 0.03),
        # a URDF arm, its motors given beside the model (motor_inertia): B_L is the URDF's B
        (
            planar3r,
            ElasticJoints.of(planar3r, [2000.0, 1000.0, 500.0], 0.0, "both", [0.5, 0.3, 0.1]),
            np.full(3, 0.4),
            0.06,
        ),
    )
    for robot, elastic, start, bound in cases:
        plant = Plant(robot, elastic=elastic, tau_max=None)
        law = FeedbackLinearization(bandwidth=omega, model=Model("true"))
        deviation = []
        for dt in (1e-3, 5e-4):
            t = np.arange(round(1.0 / dt) + 1) * dt
            zero = np.zeros((t.size, robot.n))
            hold = JointTrajectory(t=t, q=zero + start + 0.1, dq=zero, ddq=zero)
            log = simulate(plant, Controller(robot, law), Reference.from_joints(robot, hold), start)
            wt = omega * t
            want = 0.1 * (1 + wt + wt**2 / 2 + wt**3 / 6) * np.exp(-wt)
            deviation.append(np.abs(start + 0.1 - log.q - want[:, None]).max(axis=0) / 0.1)
        assert np.all(deviation[0] < bound), deviation[0]
        assert np.all((deviation[1] / deviation[0] > 0.45) & (deviation[1] / deviation[0] < 0.55)), deviation


def test_a_urdf_arm_with_its_motors_beside_the_model_keeps_the_urdf_s_link_inertia(planar3r):
    """motor_inertia for a URDF (its model has no rotors): on every logged row the links obey
    the URDF's own inverse dynamics, B(q) ddq + C dq + g = K (theta - q) (pinocchio's RNEA, no
    motor inertia taken off), to 1e-9."""
    import pinocchio as pin

    from tests.helpers import PLANAR3R_URDF
    from workbench.controllers.sim import Reference
    from workbench.trajectory import JointTrajectory

    K, Bm = np.array([2000.0, 1000.0, 500.0]), np.array([0.5, 0.3, 0.1])
    e = ElasticJoints.of(planar3r, K, 0.0, "both", Bm)
    t = np.arange(501) * 1e-3
    z = np.zeros((t.size, 3))
    hold = JointTrajectory(t=t, q=z + 0.5, dq=z, ddq=z)
    law = FeedbackLinearization(bandwidth=20.0, model=Model("true"))
    log = simulate(
        Plant(planar3r, elastic=e, tau_max=None),
        Controller(planar3r, law),
        Reference.from_joints(planar3r, hold),
        np.full(3, 0.4),
    )
    model = pin.buildModelFromUrdf(str(PLANAR3R_URDF))
    data = model.createData()
    for k in range(0, t.size, 50):
        link = pin.rnea(model, data, log.q[k], log.dq[k], log.ddq[k])
        spring = K * (log.theta[k] - log.q[k])
        assert np.abs(link - spring).max() <= 1e-9 * max(1.0, np.abs(spring).max()), k


def test_the_mpc_runs_an_elastic_plant_on_one_set_of_encoders(scara):
    """The MPC predicts with the rigid model from the motor encoders (the rigid law on the
    motors, as an arm's controller does): it holds a step 0.05 away within its torque bounds,
    the motors end at the target, and d3's spring holds its link's weight (K (theta - q) = g)."""
    from workbench.controllers.mpc import TorqueMPC
    from workbench.controllers.sim import Reference
    from workbench.trajectory import JointTrajectory

    e = ElasticJoints.of(scara, STIFF, 0.0, "motor")
    t = np.arange(501) * 2e-3
    z = np.zeros((t.size, 4))
    start = np.array([0.3, 1.2, 0.1, 0.2])
    ref = Reference.from_joints(scara, JointTrajectory(t=t, q=z + start + 0.05, dq=z, ddq=z))
    controller = Controller(scara, InverseDynamics(feedback="motor"), TorqueMPC(horizon=5), scara.limits)
    log = simulate(Plant(scara, elastic=e), controller, ref, start)
    assert np.all(np.abs(log.u) <= scara.limits.tau_max * (1 + 1e-7))
    theta = log.q[-1].copy()
    theta[e.joints] = log.theta[-1]
    assert np.abs(theta - (start + 0.05)).max() < 2e-3  # the motors at the target (what the law feeds back)
    # d3's spring carries the link's weight (39.24 N); theta1 and theta2 still ring (no fast damping)
    d3 = list(e.joints).index(2)
    sag = (log.theta[-1, d3] - log.q[-1, 2]) * e.stiffness[2]
    assert sag == pytest.approx(scara.gravity(log.q[-1])[2], rel=1e-2)


def test_feedback_linearization_refuses_what_it_cannot_invert(scara):
    """Its bandwidth > 0; a plant with no elastic joint, a rigid joint among them (named), joint
    damping (relative degree three) or one set of encoders: each refused with its key."""
    with pytest.raises(WorkbenchError, match="expected a bandwidth > 0") as exc:
        FeedbackLinearization(bandwidth=0.0)
    assert exc.value.key == "bandwidth"
    law = FeedbackLinearization()
    cases = (
        (None, "plant.joint_stiffness", "controls elastic joints"),
        (
            ElasticJoints.of(scara, [5000.0, 1200.0, np.inf, np.inf], 0.0, "both"),
            "plant.joint_stiffness",
            "d3, theta4 is",
        ),
        (
            ElasticJoints.of(scara, [5000.0, 1200.0, 5e4, 40.0], [0.0, 1.0, 0.0, 0.0], "both"),
            "plant.joint_damping",
            "relative degree to three",
        ),
        (ElasticJoints.of(scara, [5000.0, 1200.0, 5e4, 40.0], 0.0, "motor"), "plant.encoders", "which motor encoders"),
    )
    for elastic, key, said in cases:
        with pytest.raises(WorkbenchError, match=re.escape(said)) as exc:
            law.check_measurement(elastic)
        assert exc.value.key == key
    elastic = ElasticJoints.of(scara, [5000.0, 1200.0, 5e4, 40.0], 0.0, "both")
    law.check_measurement(elastic)  # all it needs
    bound = law.for_joints(elastic)  # the joints ride with the law, not in its summary's gains
    assert bound.__dict__["joints"] is elastic and "joints" not in law.__dict__
    assert bound.gains() == {"model": "nominal", "model_scale": 1.0, "bandwidth": 30.0}
