"""The potential field of report Section 9: its force against finite differences, the
energy of an undamped point mass, damped convergence, a local minimum, bad terms."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.ocp.potentials import Field, GaussianTerm, released_deviation, simulate_point

GOAL = np.array([0.6, 0.3, 0.5])
START = np.array([0.3, 0.0, 0.5])
TOWARDS = (GOAL - START) / np.linalg.norm(GOAL - START)


def field(damping: float = 0.0, hill: bool = False) -> Field:
    """A goal well (width 0.3 m) and, with ``hill``, a narrow repulsive term 10 cm in front
    of it on the way from START: the goal hidden behind it."""
    terms = [GaussianTerm(GOAL, -2.0, 0.3)]
    if hill:
        terms.append(GaussianTerm(GOAL - 0.1 * TOWARDS, 3.0, 0.05))
    return Field(tuple(terms), goal=0, damping=damping)


def field_force(f: Field, x: np.ndarray, goal: np.ndarray) -> float:
    """|f| [N] of the field at rest at x (no damping)."""
    return float(np.linalg.norm(np.array(f.functions()[1](x, np.zeros(x.size), goal)).ravel()))


def test_force_is_minus_the_finite_difference_gradient():
    U, f = field(damping=1.5).functions()
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, dx = rng.uniform(0.2, 0.8, 3), rng.normal(size=3)
        h = 1e-6
        grad = np.array([(float(U(x + h * e, GOAL)) - float(U(x - h * e, GOAL))) / (2 * h) for e in np.eye(3)])
        assert np.array(f(x, dx, GOAL)).ravel() == pytest.approx(-grad - 1.5 * dx, abs=1e-7)


def test_an_undamped_point_mass_keeps_its_energy_to_the_integrators_order():
    """Semi-implicit Euler is symplectic: the energy error stays bounded and O(dt); halving
    the step halves it (measured: 7e-3 J at dt = 1 ms over 5 s, with the 3 J hill of 5 cm
    width crossed at speed; tolerance 0.5 % of the well's depth)."""
    undamped = field(hill=True)
    U, _ = undamped.functions()
    drift = []
    for dt in (1e-3, 5e-4):
        t, x, v = simulate_point(undamped, START, dt, int(round(5.0 / dt)))
        energy = 0.5 * np.sum(v**2, axis=1) + np.array([float(U(xi, GOAL)) for xi in x])
        drift.append(np.abs(energy - energy[0]).max())
        assert np.linalg.norm(x - GOAL, axis=1).min() < 0.2  # it swings past the hill and the goal
    assert drift[0] < 5e-3 * abs(float(U(GOAL, GOAL)))
    assert drift[1] == pytest.approx(drift[0] / 2, rel=0.3)


def test_damping_brings_the_mass_to_the_goal():
    t, x, v = simulate_point(field(damping=4.0), START, 1e-3, 8000)
    assert np.linalg.norm(x[-1] - GOAL) < 1e-4 and np.linalg.norm(v[-1]) < 1e-4


def test_a_goal_hidden_behind_a_hill_is_a_local_minimum():
    hidden = field(damping=4.0, hill=True)
    t, x, v = simulate_point(hidden, START, 1e-3, 8000)
    stop = x[-1]
    assert np.linalg.norm(v[-1]) < 1e-6 and np.linalg.norm(stop - GOAL) > 0.1  # stopped, not at the goal
    U, _ = hidden.functions()
    h = 1e-6
    grad = np.array([(float(U(stop + h * e, GOAL)) - float(U(stop - h * e, GOAL))) / (2 * h) for e in np.eye(3)])
    assert np.linalg.norm(grad) < 1e-5  # a zero of the gradient, by finite differences
    assert field_force(hidden, stop, GOAL) < 1e-5


def test_bad_terms_are_refused_with_their_key():
    with pytest.raises(WorkbenchError, match="widths > 0") as exc:
        GaussianTerm([0.0, 0.0, 0.0], -1.0, 0.0)
    assert exc.value.key == "width"
    with pytest.raises(WorkbenchError, match="goal must be one of the attractive terms"):
        Field((GaussianTerm([0.0, 0.0, 0.0], 1.0, 0.1),), goal=0)
    with pytest.raises(WorkbenchError, match="centres of one size"):
        Field((GaussianTerm([0.0, 0.0, 0.0], -1.0, 0.1), GaussianTerm([0.0, 0.0], 1.0, 0.1)))


def test_the_scara_end_effector_moves_as_the_fields_point_mass(scara, stairway_task):
    """The field as an IK task law (x, y, z; J^+ resolver): the end effector follows the
    free point mass of the same field to within the integrators' O(dt) difference."""
    from dataclasses import replace

    from tests.helpers import held
    from workbench.ocp.ik import Scheme, solve_clik
    from workbench.ocp.potentials import potential_law
    from workbench.ocp.resolvers import Pinv
    from workbench.tasks import TaskSpace

    damped = field(damping=4.0)
    goal = held(stairway_task, 0, 3.0)
    goal = replace(goal, p=np.tile(GOAL, (goal.t.size, 1)))
    scheme = Scheme(TaskSpace(("x", "y", "z")), potential_law(damped, ("x", "y", "z")), Pinv())
    q0 = scara.analytic_ik.point(START, 0.0)
    result = solve_clik(scara, goal, scheme, q0)
    x = scara.fk(result.joints.q)[:, :3, 3]
    _, xs, _ = simulate_point(damped, START, 1e-3, goal.t.size - 1)
    assert np.abs(x - xs).max() < 2e-3
    assert np.linalg.norm(x[-1] - GOAL) < 2e-3 and np.abs(x[:, 2] - 0.5).max() < 1e-9  # z stays: no force along it


def test_mass_and_a_moved_goal_enter_the_dynamics():
    """M ddx = -grad U(x; goal) with the goal term centred where the caller puts it: the
    acceleration is the force over M, and a mass of 2 kg swings with 1/2 M |v|^2 + U kept."""
    heavy = Field((GaussianTerm(GOAL, -2.0, 0.3), GaussianTerm([0.45, 0.6, 0.5], 0.4, 0.08)), goal=0, mass=2.0)
    moved = GOAL + np.array([0.05, -0.1, 0.0])  # the goal's centre, not the term's own
    U, f = heavy.functions()
    x, dx = np.array([0.4, 0.2, 0.5]), np.array([0.1, -0.2, 0.0])
    h = 1e-6
    grad = np.array([(float(U(x + h * e, moved)) - float(U(x - h * e, moved))) / (2 * h) for e in np.eye(3)])
    import casadi as ca

    acc = np.array(ca.Function("a", [], [heavy.acceleration(ca.DM(x), ca.DM(dx), ca.DM(moved))])()["o0"]).ravel()
    assert acc == pytest.approx(-grad / 2.0, abs=1e-7)
    t, xs, vs = simulate_point(heavy, START, 5e-4, 4000, goal=moved)
    assert t == pytest.approx(np.arange(4001) * 5e-4)
    energy = 0.5 * 2.0 * np.sum(vs**2, axis=1) + np.array([float(U(xi, moved)) for xi in xs])
    assert np.abs(energy - energy[0]).max() < 5e-3 * 2.0
    damped = Field(heavy.terms, goal=0, damping=6.0, mass=2.0)
    _, xs, _ = simulate_point(damped, START, 1e-3, 12000, goal=moved)
    assert np.linalg.norm(xs[-1] - moved) < 0.02  # near the moved goal (the hill shifts the well a little)
    assert field_force(damped, xs[-1], moved) < 1e-4 and field_force(damped, START, moved) > 0.1


def test_field_values_are_checked():
    term = GaussianTerm(GOAL, -1.0, 0.2)
    with pytest.raises(WorkbenchError, match="nonzero amplitude") as exc:
        GaussianTerm(GOAL, 0.0, 0.2)
    assert exc.value.key == "amplitude"
    with pytest.raises(WorkbenchError, match="a list of numbers") as exc:
        GaussianTerm([[0.0, 1.0]], -1.0, 0.2)
    assert exc.value.key == "center"
    for kwargs in ({"damping": -1.0}, {"mass": 0.0}):
        with pytest.raises(WorkbenchError, match="damping >= 0 and mass > 0"):
            Field((term,), **kwargs)
    with pytest.raises(WorkbenchError, match="goal must be one of the attractive terms"):
        Field((term,), goal=1)
    with pytest.raises(WorkbenchError, match="at least one term"):
        Field(())
    assert Field((term,), goal=0).m == 3 and term.attracts and not GaussianTerm(GOAL, 1.0, 0.2).attracts


def planar_run(scara, field: Field, resolver, start, duration: float = 4.0, rate: float = 1000.0, goal=None):
    """The field over x, y as the IK law of the SCARA (task x, y, z, phi; z and the yaw held)
    from rest at ``start`` (x, y) at z = 0.5; ``goal(t)`` (N, 2) moves the goal."""
    from workbench.ocp.ik import Scheme, solve_clik
    from workbench.ocp.potentials import goal_trajectory, potential_law
    from workbench.tasks import TaskSpace

    task = ("x", "y", "z", "phi")
    t = np.arange(int(round(duration * rate)) + 1) / rate
    q0 = scara.analytic_ik.point(np.array([*start, 0.5]), 0.0)
    g = np.tile(field.goal_center, (t.size, 1)) if goal is None else goal(t)
    reference = goal_trajectory(t, g, np.array([*start, 0.5, 0.0]), field.coordinates)
    return solve_clik(scara, reference, Scheme(TaskSpace(task), potential_law(field, task), resolver), q0)


def gaussian_U(terms, x: np.ndarray) -> np.ndarray:
    """U at points x (N, m) of terms ((centre, amplitude, width), ...), written out in numpy."""
    U = np.zeros(len(x))
    for c, a, w in terms:
        U += a * np.exp(-0.5 * np.sum(((x - np.asarray(c)) / np.asarray(w)) ** 2, axis=1))
    return U


def planar_state(scara, result):
    """The end effector's (x, y) and its rate (N, 2), from fk and the Jacobian."""
    T, J = scara.kinematics(result.joints.q)
    return T[:, :2, 3], np.einsum("kij,kj->ki", J[:, :2, :], result.joints.dq)


def test_an_undamped_kinematic_run_keeps_its_energy_to_the_integrators_order(scara):
    """The field as the IK law (J^-1, unit mass, no damping): 1/2 |dx|^2 + U, taken from fk
    and U written out in numpy, drifts O(dt). Measured over 4 s at dt = 1 ms: 9.8e-3 J of a
    well 3 J deep (tolerance 0.5 % of it, 1.5e-2 J); at dt = 0.5 ms 4.9e-3 J, half (rate 1 +- 0.3)."""
    from workbench.ocp.resolvers import Inverse

    terms = (([0.5, 0.2], -3.0, 0.4), ([0.65, 0.15], 0.3, 0.1))
    field = Field(tuple(GaussianTerm(*t[:1], t[1], t[2]) for t in terms), goal=0, coordinates=("x", "y"))
    drift = []
    for rate in (1000.0, 2000.0):
        r = planar_run(scara, field, Inverse(), [0.65, -0.1], rate=rate)
        x, dx = planar_state(scara, r)
        energy = 0.5 * np.sum(dx**2, axis=1) + gaussian_U(terms, x)
        assert np.linalg.norm(x - [0.5, 0.2], axis=1).min() < 0.05  # it swings through the goal
        drift.append(np.abs(energy - energy[0]).max())
    assert drift[0] < 5e-3 * 3.0
    assert drift[1] == pytest.approx(drift[0] / 2, rel=0.3)


def test_dls_is_bounded_where_the_jacobian_inverse_blows_up_and_equal_far_from_it(scara):
    """A goal beyond reach pulls the arm straight (w -> 0): J^-1 needs joint rates 20 times
    DLS's (measured: 813 against 37 rad/s) or runs away (how close a step comes to the
    singularity turns on rounding: with the Jacobian from the joint axes it runs away at
    3.24 s, w 0.0012). A goal well inside leaves w above DLS's threshold: the two runs are the same."""
    from workbench.errors import SolverError
    from workbench.ocp.resolvers import DLS, Inverse

    dls = DLS(damping_max=0.1, w_threshold=0.03)
    beyond = Field((GaussianTerm([1.3, 0.2], -3.0, 0.6),), goal=0, damping=2.0, coordinates=("x", "y"))
    b = planar_run(scara, beyond, dls, [0.5, 0.0])
    peak_dls = np.abs(b.joints.dq).max()
    assert b.w.min() < 1e-2 and peak_dls < 50.0  # DLS reaches the outstretched arm, bounded
    try:
        a = planar_run(scara, beyond, Inverse(), [0.5, 0.0])
    except SolverError as e:
        assert "passed a singularity" in str(e)
        a = e.partial  # the run up to the step before it ran away
    assert a.w.min() < 1e-2 and np.abs(a.joints.dq).max() > 20 * peak_dls
    inside = Field((GaussianTerm([0.3, 0.5], -3.0, 0.6),), goal=0, damping=2.0, coordinates=("x", "y"))
    a, b = planar_run(scara, inside, Inverse(), [0.5, -0.3]), planar_run(scara, inside, dls, [0.5, -0.3])
    assert a.w.min() > 0.03
    assert np.abs(a.joints.q - b.joints.q).max() < 1e-12


def test_a_moving_goal_is_followed_with_a_lag_that_shrinks_as_the_attraction_grows(scara):
    """The goal circles (radius 0.15 m, 0.3 Hz); critically damped wells of growing depth
    (stiffness |A| / sigma^2 = 11, 44, 178 N/m) follow it ever closer: the mean distance over
    the last 3 s falls, as 1/sqrt(k) for the stiffer wells: a critically damped mass-spring
    lags its moving anchor by about D v / k = 2 v / sqrt(k)."""
    from workbench.ocp.resolvers import Inverse

    w = 2 * np.pi * 0.3
    circle = lambda t: np.column_stack([0.6 + 0.15 * np.cos(w * t), 0.15 * np.sin(w * t)])  # noqa: E731
    lags = []
    for amplitude in (-1.0, -4.0, -16.0):
        k = abs(amplitude) / 0.3**2
        field = Field(
            (GaussianTerm([0.75, 0.0], amplitude, 0.3),), goal=0, damping=2 * np.sqrt(k), coordinates=("x", "y")
        )
        r = planar_run(scara, field, Inverse(), [0.75, 0.0], duration=6.0, goal=circle)
        x, _ = planar_state(scara, r)
        last = r.joints.t >= 3.0
        lags.append(np.linalg.norm(x[last] - circle(r.joints.t[last]), axis=1).mean())
    assert lags[0] > lags[1] > lags[2]
    assert lags[1] / lags[2] == pytest.approx(2.0, rel=0.15)


def test_the_control_law_moves_the_plant_as_the_kinematic_law_moves_the_joints(scara):
    """The field through operational-space inverse dynamics on the plant (the true model)
    makes the same end-effector motion as the kinematic run to within the two
    integrators' difference, and the torque QP, with no bound active, equals the closed form."""
    from workbench.controllers.laws import PotentialField
    from workbench.controllers.plant import Plant
    from workbench.controllers.resolvers import TorqueQP
    from workbench.controllers.sim import Controller, Reference, simulate
    from workbench.ocp.potentials import goal_trajectory
    from workbench.ocp.resolvers import Inverse

    field = Field(  # gentle enough that the QP's rate and acceleration bounds never bind
        (GaussianTerm([0.3, 0.5], -1.5, 0.6), GaussianTerm([0.45, 0.1], 0.25, 0.1)),
        goal=0,
        damping=2.0,
        coordinates=("x", "y"),
    )
    kin = planar_run(scara, field, Inverse(), [0.5, -0.3], duration=2.0)
    reference = Reference(
        kin.joints,
        goal_trajectory(
            kin.joints.t, np.tile([0.3, 0.5], (kin.joints.t.size, 1)), np.array([0.5, -0.3, 0.5, 0.0]), ("x", "y")
        ),
    )
    law = PotentialField(field=field, task=("x", "y", "z", "phi"), K_P=400.0, K_D=40.0)
    plant = Plant(scara)
    log = simulate(plant, Controller(scara, law), reference, kin.joints.q[0])
    x_kin, _ = planar_state(scara, kin)
    assert np.abs(log.x[:, :2] - x_kin).max() < 1e-3  # measured 3.8e-4
    assert np.linalg.norm(log.x[-1, :2] - x_kin[-1]) < 1e-3  # measured 5.1e-4
    assert np.all(np.abs(log.dq).max(axis=0) < scara.limits.dq_max)
    qp = simulate(plant, Controller(scara, law, TorqueQP()), reference, kin.joints.q[0])
    assert np.abs(qp.u - log.u).max() < 1e-6


def test_the_wells_bottom_and_the_hessian_follow_a_moved_goal():
    """Field.minimum and Field.hessian with the goal term centred elsewhere: the bottom is a
    zero of the finite-difference gradient there, and the Hessian its second differences."""
    f = Field((GaussianTerm(GOAL, -2.0, 0.3), GaussianTerm([0.5, 0.2, 0.5], 0.4, 0.1)), goal=0)
    moved = GOAL + np.array([-0.1, -0.05, 0.0])
    U, _ = f.functions()
    u = lambda x: float(U(x, moved))  # noqa: E731
    h = 1e-5
    grad = lambda x: np.array([(u(x + h * e) - u(x - h * e)) / (2 * h) for e in np.eye(3)])  # noqa: E731
    bottom = f.minimum(moved, moved)
    assert np.linalg.norm(grad(bottom)) < 1e-6 and np.linalg.norm(bottom - moved) > 1e-3  # the hill shifts it
    assert np.linalg.norm(f.minimum(GOAL) - moved) > 0.05  # without the moved goal: another bottom
    x = np.array([0.55, 0.25, 0.45])
    H = np.array([(grad(x + 1e-4 * e) - grad(x - 1e-4 * e)) / 2e-4 for e in np.eye(3)])
    assert f.hessian(x, moved) == pytest.approx(H, abs=1e-4)
    assert not np.allclose(f.hessian(x), H, atol=1e-2)


def test_a_run_that_is_the_point_mass_does_not_deviate_and_one_at_rest_misses_the_force():
    """The field's own point mass (its own integrator, so no integration error) leaves its
    released copies by nothing; an end effector held at rest in a wide well (force nearly
    constant over the horizon: |A| d / sigma^2 exp(-d^2 / 2 sigma^2)) misses that
    acceleration, and its released point mass moves dt^2 a h (h + 1) / 2 in h steps."""
    damped = field(damping=1.0, hill=True)
    t, x, v = simulate_point(damped, START, 1e-3, 3000)
    goal = np.tile(GOAL, (t.size, 1))
    deviation, deficit = released_deviation(damped, t, x, v, goal, 0.1)
    assert deviation < 1e-12 and deficit < 1e-9
    wide = Field((GaussianTerm(GOAL, -2e4, 100.0),), goal=0)
    d = np.linalg.norm(START - GOAL)
    a = 2e4 / 100.0**2 * d * np.exp(-0.5 * (d / 100.0) ** 2)
    held = np.tile(START, (t.size, 1))
    deviation, deficit = released_deviation(wide, t, held, np.zeros_like(held), goal, 0.05)
    assert deficit == pytest.approx(a, rel=1e-9)
    assert deviation == pytest.approx(1e-6 * a * 50 * 51 / 2, rel=1e-2)
