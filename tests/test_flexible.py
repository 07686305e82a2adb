"""Flexible links (Euler-Bernoulli beams in the floating frame): the rigid limit, the energy,
a clamped link's natural frequencies (bare and with a tip mass), the static tip deflection
under gravity, bad input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from workbench.controllers.flexible import FlexibleArm, flexible_link, moments
from workbench.controllers.laws import InverseDynamics
from workbench.controllers.plant import Plant
from workbench.controllers.sim import Reference, simulate
from workbench.controllers.step import Controller
from workbench.errors import WorkbenchError
from workbench.robots.beam import Beam
from workbench.trajectory import JointTrajectory

EI = 70e9 * 1.7e-8  # [N m^2] problems/flexible-link-step.toml's link 2: an aluminium tube
RHO_A = 16.0  # [kg/m] the SCARA's link 2 (8 kg over 0.5 m)
G = 9.81

# the SCARA's pi entries outboard of link 2 (links 3, 4, motors 3, 4) and of motor 3 alone
OUTBOARD = [2, 3, 6, 7, 10, 11, 14, 15, 18, 19]
MOTOR3_MASS, MOTOR3_ROTOR = 14, 18


def link2(robot, elements: int = 4, modes: int = 2, plane: str = "motion", ei: float = EI, zeta: float = 0.0):
    return flexible_link(robot, 2, elements, modes, ei, 1.0, RHO_A, zeta, plane)


def without(robot, idx):
    pi = robot.pi.copy()
    pi[idx] = 0.0
    return robot.with_pi(pi)


def held_motion(arm: FlexibleArm, q: np.ndarray, eta0: np.ndarray, dt: float, N: int) -> np.ndarray:
    """(N + 1, m) the modal coordinates every dt with the joints held at q (RK4, 4 substeps):
    ``M_eta,eta ddeta = -h_eta(q, 0, eta, deta)`` from the plant's own mass matrix and bias."""
    n, m = arm.n, arm.m
    z = ca.SX.sym("z", 2 * m)
    X, dX = ca.vertcat(ca.DM(q), z[:m]), ca.vertcat(ca.DM.zeros(n), z[m:])
    M, h = arm.functions["mass"](X)[n:, n:], arm.functions["bias"](X, dX)[n:]
    rate = ca.Function("rate", [z], [ca.vertcat(z[m:], ca.solve(M, -h))])
    hs, x = dt / 4, z
    for _ in range(4):
        k1 = rate(x)
        k2 = rate(x + hs / 2 * k1)
        k3 = rate(x + hs / 2 * k2)
        k4 = rate(x + hs * k3)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    Z = np.array(ca.Function("step", [z], [x]).mapaccum(N)(np.r_[eta0, np.zeros(m)])).T
    return np.vstack([np.r_[eta0, np.zeros(m)], Z])[:, :m]


def crossing_frequency(t: np.ndarray, y: np.ndarray) -> float:
    """[rad/s] from the zero crossings of y (linear interpolation between samples)."""
    k = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    tz = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    return float(np.pi / np.mean(np.diff(tz)))


def test_the_beam_moments_are_the_consistent_load_and_the_first_moment_of_a_uniform_rod():
    """``∫ rho A N`` is beam.py's consistent load of w = rho A; both, dotted with the nodal
    field of w = x^2 (clamped at 0, exact in the cubic space), are its integrals
    ``rho A L^3 / 3`` and ``rho A L^4 / 4``."""
    beam = Beam(0.5, EI, RHO_A, 5)
    a, b = moments(beam)
    assert np.allclose(a, beam.load(w=RHO_A), rtol=1e-14, atol=1e-16)
    x = np.arange(1, 6) * beam.h
    parabola = np.column_stack([x**2, 2 * x]).ravel()
    assert a @ parabola == pytest.approx(RHO_A * 0.5**3 / 3, rel=1e-13)
    assert b @ parabola == pytest.approx(RHO_A * 0.5**4 / 4, rel=1e-13)


def test_undeflected_the_joints_see_the_rigid_robot_exactly(scara):
    """At eta = 0 the joints' block of M, their bias (C dq + g) and the end effector are the
    rigid robot's (pinned by its own Newton-Euler), at random states, both links flexible."""
    arm = FlexibleArm(scara, (flexible_link(scara, 1, 3, 2, EI, 1.0, 24.0), link2(scara, 3, 2, "axis")))
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, dq = rng.uniform(-1.5, 1.5, (2, 4))
        q[2] = 0.4
        X, dX = np.r_[q, np.zeros(4)], np.r_[dq, np.zeros(4)]
        M = np.array(arm.functions["mass"](X))
        h = np.array(arm.functions["bias"](X, dX)).ravel()
        assert np.allclose(M[:4, :4], scara.mass_matrix(q), rtol=0, atol=1e-12)
        assert np.allclose(h[:4], scara.nonlinear_effects(q, dq), rtol=0, atol=1e-11)
        assert np.allclose(np.array(arm.functions["fk"](X)), scara.fk(q), rtol=0, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(M) > 0)


def point_to_point(robot, T: float = 0.4, move: float = 0.3) -> Reference:
    """A quintic move of theta1 and theta2 in T [s] (then held 0.1 s), sampled at 1 kHz."""
    t = np.arange(0.0, T + 0.1 + 1e-9, 1e-3)
    s = np.clip(t / T, 0, 1)
    p, dp, ddp = (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
        (60 * s - 180 * s**2 + 120 * s**3) / T**2,
    )
    dp[t > T], ddp[t > T] = 0.0, 0.0
    q0, dq = np.array([0.0, 1.0, 0.4, 0.0]), np.array([move, -move, 0.0, 0.0])
    return Reference.from_joints(
        robot, JointTrajectory(t=t, q=q0 + np.outer(p, dq), dq=np.outer(dp, dq), ddq=np.outer(ddp, dq))
    )


def test_no_flexible_link_is_todays_plant_bit_for_bit(scara):
    ref = point_to_point(scara, 0.1)
    controller = Controller(scara, InverseDynamics())
    rigid = simulate(Plant(scara), controller, ref, compiled=False)
    none = simulate(Plant(scara).with_flexible([]), controller, ref, compiled=False)
    assert none.eta is None and np.array_equal(rigid.q, none.q) and np.array_equal(rigid.tau, none.tau)


def test_stiff_links_tend_to_the_rigid_robot_as_1_over_ei(scara):
    """The computed torque on the joint encoders, link 2 flexible: four times stiffer, the
    joints, the end effector and the tip's largest deflection at least four times closer to
    the rigid run (the quasi-static deflection is the inertial load over the stiffness,
    ~1/EI; the ringing a smooth move leaves falls faster as the mode moves up: measured
    ratios 3.5 on the joints, 5.3 on the end effector)."""
    ref = point_to_point(scara, 0.2, 0.2)
    controller = Controller(scara, InverseDynamics())
    rigid = simulate(Plant(scara), controller, ref, compiled=False)
    diffs, tips = [], []
    for k in (1.0, 4.0):
        plant = Plant(scara, substeps=8).with_flexible([link2(scara, 2, 1, ei=40 * EI * k)])
        log = simulate(plant, controller, ref, compiled=False)
        diffs.append((np.abs(log.q - rigid.q).max(), np.abs(log.x[:, :3] - rigid.x[:, :3]).max()))
        tips.append(np.abs(plant.flexible.tip_deflection(log.eta)).max())
    ratio = np.array(diffs[0]) / np.array(diffs[1])
    assert np.all((ratio > 3.3) & (ratio < 8)), ratio
    assert 3.3 < tips[0] / tips[1] < 8
    assert diffs[1][1] < 1e-4  # the stiffer link: within 0.1 mm of the rigid end effector


def test_energy_is_conserved_without_damping_and_torque_to_rk4s_order(scara):
    """Free motion (no torque, no damping, gravity on), both links flexible (link 1 bending
    in the plane of motion, link 2 sagging): T + U from the plant's own Lagrangian drifts by
    RK4's error only. On an oscillation RK4 loses ``(omega h)^6 / 144`` of the amplitude a
    step, so over a fixed time the drift is fifth order in the step: halving it divides the
    drift by about 32 (measured: 1.5e-7 J then 4.8e-9 J of 49 J over 0.1 s, a ratio 31)."""
    arm = FlexibleArm(scara, (flexible_link(scara, 1, 2, 2, EI, 1.0, 24.0), link2(scara, 2, 2, "axis")))
    plant = Plant(scara, substeps=1, flexible=arm)
    x0 = np.r_[0.1, 1.0, 0.4, 0.0, 1.5, -2.0, 0.0, 1.0, 1e-3, 0.0, 2e-3, 0.0, 0.0, 0.5, 0.0, -0.3]
    x = ca.SX.sym("x", plant.state_size)
    drifts = []
    for dt in (2e-4, 1e-4):
        N = int(round(0.1 / dt))
        step = ca.Function("step", [x], [plant.rk4(x, ca.DM.zeros(4), dt)])
        X = np.array(step.mapaccum(N)(x0)).T
        E0 = arm.energy(np.r_[x0[:4], x0[8:12]], np.r_[x0[4:8], x0[12:]])
        E1 = arm.energy(np.r_[X[-1, :4], X[-1, 8:12]], np.r_[X[-1, 4:8], X[-1, 12:]])
        drifts.append(abs(E1 - E0))
    assert drifts[0] < 1e-6 * abs(E0)
    assert 24 < drifts[0] / drifts[1] < 40, drifts


def test_a_clamped_link_rings_at_the_beams_frequencies(scara):
    """Link 2 with nothing outboard (links 3, 4 and motors 3, 4 massless), the joints held:
    the plant's own M_eta,eta is the identity and the free vibration of the tip from the first
    mode's shape rings at beam.py's first frequency (zero crossings, to 1e-6), as
    held_frequencies says for both kept modes (to 1e-12)."""
    bare = without(scara, OUTBOARD)
    link = link2(bare, 4, 2)
    arm = FlexibleArm(bare, (link,))
    q = np.array([0.2, 0.9, 0.4, 0.0])
    beam_w = link.beam.frequencies()[:2]
    assert np.allclose(arm.held_frequencies(q), beam_w, rtol=1e-12)
    dt = 2e-4
    eta = held_motion(arm, q, np.array([1e-3, 0.0]), dt, 2000)
    tip = arm.tip_deflection(eta)[:, 0]
    assert crossing_frequency(np.arange(eta.shape[0]) * dt, tip) == pytest.approx(beam_w[0], rel=1e-6)


def tip_mass_root(mu: float) -> float:
    """beta L of a cantilever's first mode with a tip mass mu = M / (rho A L) (Euler-Bernoulli):
    ``1 + cos cosh + mu x (cos sinh - sin cosh) = 0``."""
    return brentq(
        lambda x: 1 + np.cos(x) * np.cosh(x) + mu * x * (np.cos(x) * np.sinh(x) - np.sin(x) * np.cosh(x)), 0.5, 1.9
    )


def test_a_motor_on_the_links_end_is_a_tip_mass(scara):
    """Motor 3 (1.5 kg, a point mass at link 2's end in the model) rides the deflected tip:
    with the joints held and nothing else outboard, link 2's first frequency is a cantilever's
    with that tip mass (the exact Euler-Bernoulli root: 8 cubic elements, every mode kept,
    agree to 6.7e-7; two clamped-free modes, a Ritz basis that the tip mass bends, stay
    4.4e-4 above it)."""
    robot = without(scara, [i for i in OUTBOARD if i != MOTOR3_MASS])
    arm = FlexibleArm(robot, (link2(robot, 8, 16),))
    L, m_tip = 0.5, robot.pi[MOTOR3_MASS]
    x = tip_mass_root(m_tip / (RHO_A * L))
    exact = x**2 * np.sqrt(EI / (RHO_A * L**4))
    assert arm.held_frequencies(np.array([0.0, 0.5, 0.4, 0.0]))[0] == pytest.approx(exact, rel=2e-6)


def test_a_sagging_link_deflects_as_the_beam_formulas_say(scara):
    """Link 2 bending vertically (plane 'axis'), every mode kept (2n = 8), the joints held:
    gravity's load on the link (w = rho A g) and on what hangs at its tip (P = the outboard
    masses' weight, 53.9 N) bend it by ``w L^4 / 8EI + P L^3 / 3EI`` at the linear
    equilibrium ``eta = -Omega^-2 dU_g/deta`` (the plant's bias at rest, to 1e-9); the
    converged one adds the outboard bodies' P-Delta effect (their centres of mass above the
    tip, tilted by the slope), 0.6 % here."""
    link = link2(scara, 4, 8, "axis")
    arm = FlexibleArm(scara, (link,))
    q = np.array([0.3, 0.8, 0.4, 0.1])
    outboard = scara.pi[[2, 3, 14, 15]].sum()  # links 3, 4, motors 3, 4
    w, P, L = RHO_A * G, outboard * G, 0.5
    want = -(w * L**4 / (8 * EI) + P * L**3 / (3 * EI))
    load = np.array(arm.functions["bias"](np.r_[q, np.zeros(8)], np.zeros(12))).ravel()[4:]  # dU_g/deta at eta = 0
    linear = arm.tip_deflection(-load / arm.omega() ** 2)[0, 0]
    assert linear == pytest.approx(want, rel=1e-9)
    full = arm.tip_deflection(arm.equilibrium(q))[0, 0]
    assert full == pytest.approx(want, rel=1e-2) and abs(full) > abs(want) * (1 + 1e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"E": 0.0}, "E: expected a number > 0"),
        ({"I": -1.0}, "I: expected a number > 0"),
        ({"elements": 0}, "elements: expected an integer >= 1"),
        ({"modes": 9}, "modes: expected between 1 and 8 modes"),
        ({"link": 3}, "link d3 has no length along which to bend"),
        ({"link": 4}, "link theta4 has no length along which to bend"),
        ({"plane": "side"}, "plane: expected one of 'motion', 'axis'"),
    ],
)
def test_bad_flexible_links_are_refused_naming_the_key(scara, kwargs, match):
    args = {"link": 2, "elements": 4, "modes": 2, "E": 70e9, "I": 1.7e-8, "rho_A": RHO_A} | kwargs
    with pytest.raises(WorkbenchError, match=match):
        flexible_link(scara, **args)


def test_a_control_period_too_long_for_the_highest_mode_is_refused(scara):
    arm = FlexibleArm(scara, (link2(scara, 4, 2),))
    q = np.array([0.0, 1.0, 0.4, 0.0])
    w = arm.free_frequencies(q).max()
    arm.check_period(q, 0.9 * np.pi / w, int(np.ceil(np.pi)))
    with pytest.raises(WorkbenchError, match=rf"\({w / (2 * np.pi):.4g} Hz.*below pi/omega = {np.pi / w * 1e3:.4g} ms"):
        arm.check_period(q, 1.1 * np.pi / w, 8)
    with pytest.raises(WorkbenchError, match="needs substeps >= 3"):
        arm.check_period(q, 0.9 * np.pi / w, 2)


def test_a_urdf_link_by_its_name_bends_and_carries_the_end_effector(planar3r):
    """The planar 3R of planar3r.urdf with its links 2 and 3 flexible by their URDF names
    (link 3 sagging, the end effector at its tip): undeflected, the rigid robot's M, bias and
    pose; link 3 carries nothing, so with the joints held it rings at its beam's frequencies;
    and the end effector moves with link 3's tip deflection, along the bending direction."""
    r = planar3r
    arm = FlexibleArm(
        r,
        (
            flexible_link(r, "link2", 3, 2, 2000.0, 1.0, 7.5),
            flexible_link(r, "link3", 3, 2, 1000.0, 1.0, 6.0, plane="axis"),
        ),
    )
    q, dq = np.array([0.3, -0.5, 0.8]), np.array([1.0, -0.5, 0.3])
    X, dX = np.r_[q, np.zeros(4)], np.r_[dq, np.zeros(4)]
    assert np.allclose(np.array(arm.functions["mass"](X))[:3, :3], r.mass_matrix(q), rtol=0, atol=1e-12)
    assert np.allclose(np.array(arm.functions["bias"](X, dX)).ravel()[:3], r.nonlinear_effects(q, dq), atol=1e-12)
    assert np.allclose(np.array(arm.functions["fk"](X)), r.fk(q), atol=1e-15)
    beam3 = arm.links[1].beam
    assert beam3.length == pytest.approx(0.3) and arm.outboard_mass()[1] == 0.0
    assert np.allclose(arm.held_frequencies(q)[[1, 3]], beam3.frequencies()[:2], rtol=1e-12)
    eta = np.r_[0.0, 0.0, 1e-3, 0.0]
    shift = np.array(arm.functions["fk"](np.r_[q, eta]))[:3, 3] - r.fk(q)[:3, 3]
    assert np.allclose(shift, [0.0, 0.0, arm.tip_deflection(eta)[0, 1]], rtol=0, atol=1e-15)
    with pytest.raises(WorkbenchError, match=r"or a link it moves \(q1, q2, q3, link1 \(link\)"):
        flexible_link(r, "forearm", 3, 2, 2000.0, 1.0, 7.5)


def test_rk4_and_cvodes_integrate_the_flexible_plant_alike(scara):
    """The computed torque over a 0.1 s move and 0.1 s at rest, link 2 flexible (one element,
    one mode: CVODES's Jacobian of a bigger plant takes seconds to build): the plant by RK4 (4
    substeps at 1 kHz) and by CVODES (tolerance 1e-12) agree on the joints and the tip to
    1e-9 (measured 1.6e-10 and 2.6e-10, of tip deflections up to 8.7 mm)."""
    ref = point_to_point(scara, 0.1, 0.1)
    plant = Plant(scara).with_flexible([link2(scara, 1, 1, zeta=0.01)])
    controller = Controller(scara, InverseDynamics(K_P=2500.0, K_D=100.0))
    rk4 = simulate(plant, controller, ref, compiled=False)
    cvodes = simulate(plant, controller, ref, integrator="cvodes")
    assert np.abs(rk4.q - cvodes.q).max() < 1e-9 and np.abs(rk4.tip - cvodes.tip).max() < 1e-9
    assert np.abs(rk4.tip).max() > 5e-3


@pytest.mark.e2e
def test_the_shipped_step_problem_logs_the_modes_and_the_bent_end_effector(shipped):
    """flexible-link-step: sim.csv's eta, deta and tip columns (tip = eta @ beam.py's modal
    tip deflections), its plot, and the logged end effector the rigid pose of the joints
    moved by link 2's tip deflection, in the horizontal plane, on every row (to sim.csv's nine digits)."""
    from workbench.robots import load

    out, summary = shipped("flexible-link-step", plots=True)
    lines = (out / "sim.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[-5:] == ["eta1", "eta2", "deta1", "deta2", "tip2"]
    data = np.loadtxt(out / "sim.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    modal = Beam(0.5, EI, RHO_A, 4).modal(2, 0.01)
    eta = np.column_stack([col["eta1"], col["eta2"]])
    assert np.allclose(col["tip2"], eta @ modal.tip, rtol=1e-7, atol=1e-15)  # as sim.csv rounds
    scara = load("scara")
    q = np.column_stack([col[f"q{i}"] for i in range(1, 5)])
    shift = np.column_stack([col["x"], col["y"], col["z"]]) - scara.fk(q)[:, :3, 3]
    assert np.allclose(np.linalg.norm(shift[:, :2], axis=1), np.abs(col["tip2"]), rtol=1e-6, atol=5e-9)
    assert np.abs(shift[:, 2]).max() < 5e-9 and np.abs(col["tip2"]).max() > 5e-4
    assert (out / "control_flexible.png").stat().st_size > 10_000
    assert "flexible links" in summary["control"]["plant"]


def test_the_beams_kinetic_energy_is_its_integral_in_the_moving_frame(scara):
    r"""Link 2 flexible, both planes, nothing outboard: the plant's T minus the rigid robot's
    ``1/2 dq^T B dq`` is the beam's elastic kinetic energy, ``1/2 ∫ rho A (|v|^2 - |v_0 +
    omega x x e|^2) dx`` with ``v = v_0 + omega x (x e + w d) + wdot d`` from link 2's frame
    (its velocity and angular velocity by CasADi's AD of the joint frames), integrated by
    Gauss quadrature (4 points an element: exact for these degree-6 integrands), to 1e-12."""
    from workbench.controllers.flexible import _hermite
    from workbench.robots.chain import joint_frames

    bare = without(scara, OUTBOARD)
    rng = np.random.default_rng(7)
    q_s, dq_s = ca.SX.sym("q", 4), ca.SX.sym("dq", 4)
    F = joint_frames(bare.chain, q_s)[1]
    Rdot = ca.jtimes(F[:3, :3], q_s, dq_s)
    frame = ca.Function("frame", [q_s, dq_s], [F[:3, :3], ca.jtimes(F[:3, 3], q_s, dq_s), Rdot])
    xg, wg = np.polynomial.legendre.leggauss(4)
    for plane, d in (("motion", np.array([0.0, 1.0, 0.0])), ("axis", np.array([0.0, 0.0, 1.0]))):
        link = link2(bare, 3, 3, plane)
        arm = FlexibleArm(bare, (link,))
        modal, beam = link.modal, link.beam
        for _ in range(2):
            q, dq = rng.uniform(-1, 1, (2, 4))
            eta, deta = rng.uniform(-1, 1, (2, 3)) * 1e-2
            T, _ = arm.functions["energy"](np.r_[q, eta], np.r_[dq, deta])
            elastic = float(T) - 0.5 * dq @ bare.mass_matrix(q) @ dq
            R, v, Rd = (np.array(a) for a in frame(q, dq))
            W = R.T @ Rd  # skew(omega) in the link frame
            omega, v0 = np.array([W[2, 1], W[0, 2], W[1, 0]]), R.T @ v.ravel()
            s, ds = np.r_[0.0, 0.0, modal.shapes @ eta], np.r_[0.0, 0.0, modal.shapes @ deta]
            want = 0.0
            for e in range(beam.elements):
                xi, wt = (xg + 1) / 2, wg / 2 * beam.h
                N = _hermite(xi, beam.h)
                w, wdot = N @ s[2 * e : 2 * e + 4], N @ ds[2 * e : 2 * e + 4]
                for x, wi, wdi, c in zip((e + xi) * beam.h, w, wdot, wt, strict=True):
                    rigid = v0 + np.cross(omega, [x, 0.0, 0.0])
                    full = rigid + np.cross(omega, wi * d) + wdi * d
                    want += 0.5 * RHO_A * c * (full @ full - rigid @ rigid)
            assert elastic == pytest.approx(want, rel=1e-10, abs=1e-12)


def test_the_tip_sensor_feeds_k_tip_a_damper_on_the_hub(scara):
    """With a tip sensor the step's x ends in link 2's tip deflection and rate (the plant's
    ``tip_w . eta`` and ``tip_w . deta``), and K_tip = 200 N m s/m changes the command by
    ``-200 dw_L`` on theta2 alone (to 1e-12), at a state with the link vibrating; without the
    sensor the law refuses K_tip."""
    from workbench.controllers.sim import control_step, input_layout

    link = link2(scara, 4, 2)
    plant = Plant(scara).with_flexible([link], tip_sensor=True)
    dt, n = 1e-3, 4
    steps = {k: control_step(plant, Controller(scara, InverseDynamics(K_tip=[0, k, 0, 0])), dt) for k in (0.0, 200.0)}
    q, dq = np.array([0.1, 1.0, 0.4, 0.0]), np.array([0.3, -0.2, 0.0, 0.1])
    eta, deta = np.array([2e-3, -1e-4]), np.array([0.05, 0.3])
    x = np.r_[q, dq, eta, deta, np.zeros(3)]
    u = np.r_[q, np.zeros(2 * n), np.zeros(input_layout(n).size - 3 * n)]
    tau = {k: np.array(f(x, u)[1]).ravel()[3 * n : 4 * n] for k, f in steps.items()}  # the log's applied torque
    dw = link.modal.tip @ deta
    assert np.allclose(tau[200.0] - tau[0.0], [0.0, -200.0 * dw, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    with pytest.raises(WorkbenchError, match="only a tip sensor reads"):
        InverseDynamics(K_tip=[0, 200.0, 0, 0]).bind(scara).check_tip(Plant(scara).with_flexible([link]).flexible)
    with pytest.raises(WorkbenchError, match=r"joint 1 moves no flexible link \(K_tip\[0\] = 5\)"):
        InverseDynamics(K_tip=[5.0, 0, 0, 0]).bind(scara).check_tip(plant.flexible)


def test_tip_rate_damping_raises_the_closed_loops_first_mode_damping(scara):
    """The computed torque (K_P = 2500, K_D = 100) at rest, link 2 flexible as in
    flexible-link-step, K_tip = 200 N m s/m on theta2: the sampled closed loop's first
    elastic mode (one period's Jacobian) against the continuous-time linearization of the same
    plant and law (the hold's half-period delay at 1 kHz: within 3 % in frequency and 0.03
    in damping ratio; measured 1.9 % and 0.020); and the
    damper doubles the mode's damping ratio, 0.26 without it (continuous linearizations; with
    it the mode moves to 11 Hz, a second pair near 8 Hz is almost critically damped)."""
    from workbench.robots.scara import inverse_kinematics
    from workbench.stages.control import closed_loop_modes

    link = link2(scara, 4, 2, zeta=0.01)
    plant = Plant(scara).with_flexible([link], tip_sensor=True)
    qf = inverse_kinematics(scara, np.array([0.75, 0.15, 0.4]))
    law = InverseDynamics(K_P=2500.0, K_D=100.0, K_tip=[0, 200.0, 0, 0])
    modes = closed_loop_modes(plant, Controller(scara, law), qf, 1e-3)
    sampled = min((m for m in modes if m["hz"] < 50), key=lambda m: m["damping_ratio"])  # the first elastic mode
    x = ca.SX.sym("x", 12)
    q, dq, deta = x[:4], x[4:8], x[10:]
    ct = scara.fn.mass_matrix(q) @ (-2500.0 * (q - qf) - 100.0 * dq) + scara.fn.nonlinear_effects(q, dq)
    first = {}
    for k in (0.0, 200.0):
        tau = ct - ca.vertcat(0, k, 0, 0) * ca.dot(ca.DM(link.modal.tip), deta)
        A = np.array(ca.Function("A", [x], [ca.jacobian(plant.dynamics(x, tau)[0], x)])(np.r_[qf, np.zeros(8)]))
        poles = [p for p in np.linalg.eigvals(A) if p.imag > 1 and abs(p) < 2 * np.pi * 50]
        s = min(poles, key=lambda p: -p.real / abs(p))  # the least damped below 50 Hz
        first[k] = (abs(s) / (2 * np.pi), -s.real / abs(s))
    assert sampled["hz"] == pytest.approx(first[200.0][0], rel=0.03)
    assert sampled["damping_ratio"] == pytest.approx(first[200.0][1], abs=0.03)
    assert first[0.0][1] == pytest.approx(0.26, abs=0.01) and first[200.0][1] > 2 * first[0.0][1]


def test_an_infinitely_stiff_link_in_a_problem_file_is_the_rigid_plant(scara):
    """``E = inf`` (or ``I = inf``) in [[control.plant.flexible_links]]: the link is checked
    and left rigid, the plant today's (no modes, the same state size); a finite E is read
    with every key as the table says."""
    import tomllib

    from tests.helpers import PROBLEMS
    from workbench.problem import Table
    from workbench.stages.runs import read_plant

    path = PROBLEMS / "flexible-link-step.toml"
    text = path.read_text()
    for old, new in (("E = 70e9", "E = inf"), ("I = 1.7e-8", 'I = "inf"')):
        data = tomllib.loads(text.replace(old, new).replace("tip_sensor = true", "tip_sensor = false"))
        plant, _ = read_plant(Table(data["control"], path, "control"), scara)
        assert plant.flexible is None and plant.state_size == 2 * scara.n
    plant, _ = read_plant(Table(tomllib.loads(text)["control"], path, "control"), scara)
    (link,) = plant.flexible.links
    assert (link.joint, link.beam.elements, link.modes, link.zeta, link.plane) == (1, 4, 2, 0.01, "motion")
    assert link.beam.EI == pytest.approx(1190.0) and link.beam.length == 0.5 and plant.flexible.tip_sensor
