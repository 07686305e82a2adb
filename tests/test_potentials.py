"""The potential field of report Section 9: its force against finite differences, the
energy of an undamped point mass, damped convergence, a local minimum, bad terms."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.ocp.potentials import Field, GaussianTerm, simulate_point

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
    assert hidden.equilibrium(stop, tol=1e-5)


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
    assert damped.equilibrium(xs[-1], goal=moved, tol=1e-4) and not damped.equilibrium(START, goal=moved)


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
