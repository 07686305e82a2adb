"""More of the IK axes against independent numbers: option tables, QP paths, diagnosis, offline NLP."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.ik import Scheme, build_ik, solve_clik
from workbench.ocp.ik_offline import OfflineIK, solve_offline_ik
from workbench.ocp.laws import FirstOrder, NullSpace, SecondOrder
from workbench.ocp.resolvers import DLS, QP, Pinv
from workbench.problem import Table
from workbench.robots import Limits
from workbench.stages.ik import read_run
from workbench.tasks import TaskSpace

XY = TaskSpace(("x", "y"))
PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])


def test_qp_options_are_read_inherited_and_overridden(scara):
    main = read_run(
        Table(
            {"resolver": "qp", "qp": {"mode": "weighted", "position_gain": 0.3, "weight": 50, "regularization": 2}},
            "p.toml",
            "ik",
        ),
        scara,
    )
    assert main.scheme.resolver == QP(mode="weighted", position_gain=0.3, weight=50.0, regularization=2.0)
    same = read_run(Table({"qp": {"solver": "casadi:daqp"}}, "p.toml", "ik.compare[0]"), scara, main)
    assert same.scheme.resolver == replace(main.scheme.resolver, solver="casadi:daqp")
    fresh = read_run(Table({"resolver": "qp"}, "p.toml", "ik"), scara)
    assert fresh.scheme.resolver == QP()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"mode": "soft"}, "ik.qp.mode: expected one of 'equality', 'weighted'"),
        ({"position_gain": 1.5}, "ik.qp.position_gain: expected a number in (0, 1], got 1.5"),
        ({"position_gain": 0}, "ik.qp.position_gain: expected a number in (0, 1], got 0"),
        ({"weight": 0}, "ik.qp.weight: expected a number > 0, got 0"),
        ({"regularization": -1}, "ik.qp.regularization: expected a number > 0, got -1"),
        ({"mode": 3}, "ik.qp.mode: expected a string, got 3"),
        ({"weight": "w"}, "ik.qp.weight: expected only the constants"),
        ({"regularization": "r"}, "ik.qp.regularization: expected only the constants"),
        (
            {"solver": "nosuch"},
            "ik.qp.solver: expected 'proxsuite', 'casadi:<conic plugin>' or an installed qpsolvers backend",
        ),
    ],
)
def test_bad_qp_options_name_their_key(options, message, scara):
    with pytest.raises(WorkbenchError, match=message.replace(".", r"\.").replace("(", r"\(").replace(")", r"\)")):
        read_run(Table({"resolver": "qp", "qp": options}, "p.toml", "ik"), scara)


def test_unknown_names_list_the_known_ones():
    with pytest.raises(WorkbenchError, match="expected one of planar, position, position_yaw, pose, got 'roll'") as exc:
        TaskSpace.named("roll")
    assert exc.value.key == "task"
    import qpsolvers

    with pytest.raises(WorkbenchError, match=", ".join(qpsolvers.available_solvers)) as exc:
        QP(solver="nosuch")
    assert exc.value.key == "solver"  # relative to the options table (control.qp.solver in a file)
    with pytest.raises(
        WorkbenchError, match=r"\(daqp, highs, ipqp, osqp, piqp, proxqp, qpoases, qrqp, superscs\), got 'casadi:nosuch'"
    ):
        QP(solver="casadi:nosuch")


def test_build_ik_defaults_to_the_robots_limits_and_has_no_equality_when_weighted(planar3r, planar_task):
    q, dq, ref = np.array([0.2, 0.9, -0.7]), np.zeros(3), planar_task.reference()[10]
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(mode="weighted"))
    p = build_ik(planar3r, scheme, q, dq, ref, 1e-3)
    q_ = build_ik(planar3r, scheme, q, dq, ref, 1e-3, planar3r.limits)
    assert p.A is None and p.b is None
    assert np.array_equal(p.lb, q_.lb) and np.array_equal(p.ub, q_.ub)
    L = planar3r.limits
    expected_ub = np.minimum(L.dq_max, 0.5 * (L.q_max - q) / 1e-3)
    assert np.allclose(p.ub, expected_ub) and np.allclose(p.lb, np.maximum(-L.dq_max, 0.5 * (L.q_min - q) / 1e-3))
    eq = build_ik(planar3r, replace(scheme, resolver=QP()), q, dq, ref, 1e-3)
    assert eq.A.shape == (2, 3) and np.allclose(eq.A, XY.jacobian(planar3r.jacobian(q)))


def test_variable_dls_with_no_threshold_is_the_fixed_damping(scara, stairway_task):
    task = stairway_task.until(0.5)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1) + [0.01, 0.0, 0.0, 0.0]
    fixed = solve_clik(scara, task, Scheme(resolver=DLS(damping=0.1)), q0)
    zero = solve_clik(scara, task, Scheme(resolver=DLS(damping=0.1, damping_max=0.5, w_threshold=0.0)), q0)
    assert np.isfinite(zero.joints.q).all() and np.array_equal(fixed.joints.q, zero.joints.q)


def test_weighted_qp_in_the_graph_equals_proxsuite(planar3r, planar_task):
    task = planar_task.until(0.5)
    cfg = Scheme(XY, FirstOrder(K=50.0), QP(mode="weighted", weight=100.0), NullSpace(k0=2.0))
    a = solve_clik(planar3r, task, cfg, PLANAR_Q0)
    b = solve_clik(
        planar3r, task, replace(cfg, resolver=QP(mode="weighted", weight=100.0, solver="casadi:daqp")), PLANAR_Q0
    )
    assert np.max(np.abs(a.joints.q - b.joints.q)) <= 1e-8
    assert b.qp_status == {"SOLVED (constraints and bounds checked)": task.t.size} and 0 < b.step_us < 1e4


def test_an_infeasible_qp_in_the_graph_names_the_limit_and_the_state(planar3r, planar_task):
    """The in-graph plugin's failure is diagnosed as the warm solver's is (one run_loop)."""
    limits = replace(planar3r.limits, dq_max=np.array([0.3, 0.3, 0.3]))
    q0 = PLANAR_Q0 + [1.23456e-5, 0.0, 0.0]  # printed to 4 decimals
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(solver="casadi:daqp"))
    expected = r"infeasible at t = 0.000 s: joint q1 needs the rate -0.7452 outside \[-0.3, 0.3\], set by its velocity limit \(q = -0.32 in"
    with pytest.raises(SolverError, match=expected):
        solve_clik(planar3r, planar_task.until(0.1), scheme, q0, limits)


def test_the_diagnosis_is_the_least_norm_rate_against_its_bounds(planar3r, planar_task):
    """The rate the equality QP wants, J^+ v + (I - J^+ J) z0 written here in numpy, printed with
    the bounds it breaks, on the lower side."""
    ref = planar_task.reference()[0]
    limits = replace(planar3r.limits, dq_max=np.array([0.3, 0.3, 0.3]))
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(), NullSpace(k0=4.0))
    with pytest.raises(SolverError) as exc:
        solve_clik(planar3r, planar_task.until(0.1), scheme, PLANAR_Q0, limits)
    from tests.test_ik import grad_w, task_numbers

    J, e, dx, _, _ = task_numbers(planar3r, XY, PLANAR_Q0, np.zeros(3), ref)
    Jp = np.linalg.pinv(J)
    z = Jp @ (dx + 50.0 * e) + (np.eye(3) - Jp @ J) @ (4.0 * grad_w(planar3r, XY, PLANAR_Q0))
    j = int(np.argmax(np.abs(z) - 0.3))
    assert z[j] < -0.3  # the lower bound is the broken one
    assert f"joint q{j + 1} needs the rate {z[j]:.4g} outside [-0.3, 0.3], set by its velocity limit" in str(exc.value)
    # with the upper bound of that joint set by its position limit, the lower one still names the velocity
    q_max = np.where(np.arange(3) == j, PLANAR_Q0 + 1e-5, planar3r.limits.q_max)
    with pytest.raises(SolverError, match=f"joint q{j + 1} needs the rate .* set by its velocity limit"):
        solve_clik(planar3r, planar_task.until(0.1), scheme, PLANAR_Q0, replace(limits, q_max=q_max))


def test_a_second_order_velocity_limit_is_named_in_the_diagnosis(planar3r, planar_task):
    limits = replace(planar3r.limits, dq_max=np.array([1e-4, 1e-4, 1e-4]))
    scheme = Scheme(XY, SecondOrder(K_P=400.0, K_D=40.0), QP())
    with pytest.raises(SolverError, match=r"needs the acceleration .* set by its velocity limit"):
        solve_clik(planar3r, planar_task.until(0.1), scheme, PLANAR_Q0, limits)


def test_a_stride_that_leaves_three_samples_is_enough(scara, stairway_task):
    task = stairway_task.until(0.02)  # 21 samples, stride 10: samples 0, 10, 20
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = OfflineIK(stride=10).solve(scara, task, Scheme(), q0)
    assert r.joints.t.tolist() == pytest.approx([0.0, 0.01, 0.02])


def test_a_second_order_diagnosis_speaks_of_accelerations(planar3r, planar_task):
    limits = replace(planar3r.limits, ddq_max=np.array([0.01, 0.01, 0.01]))
    scheme = Scheme(XY, SecondOrder(K_P=400.0, K_D=40.0), QP())
    with pytest.raises(SolverError, match=r"needs the acceleration .* set by its acceleration limit"):
        solve_clik(planar3r, planar_task.until(0.1), scheme, PLANAR_Q0, limits)


def test_a_conic_plugin_keeps_an_active_lower_bound():
    import casadi as ca

    from workbench.ocp.qp import conic_solution

    H, g = np.eye(2), np.array([1.0, -1.0])  # unconstrained minimum (-1, 1)
    syms = [
        ca.MX.sym("H", 2, 2),
        ca.MX.sym("g", 2),
        ca.MX.sym("A", 0, 2),
        ca.MX.sym("b", 0),
        ca.MX.sym("l", 2),
        ca.MX.sym("u", 2),
    ]
    for plugin in ("daqp", "proxqp"):
        f = ca.Function("qp", syms, [conic_solution(syms, plugin, 1e-10)])
        z = np.array(f(H, g, np.zeros((0, 2)), np.zeros(0), [-0.5, -5.0], [5.0, 0.5])).ravel()
        assert np.allclose(z, [-0.5, 0.5], atol=1e-8), plugin


def test_the_offline_nlp_starts_from_q0_without_a_guess_and_keeps_its_limits(scara, stairway_task, capfd):
    task = stairway_task.until(2.0).every(50)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = solve_offline_ik(scara, task, Scheme(), q0)
    assert np.abs(r.errors[:, :4]).max() < 1e-8
    assert capfd.readouterr().out == ""  # IPOPT stays quiet
    lim = 0.5 * (q0[1] + r.joints.q[:, 1].max())  # halfway along the elbow's travel
    assert r.joints.q[:, 1].max() > q0[1] + 0.02, r.joints.q[:, 1].max() - q0[1]
    tight = replace(scara.limits, q_max=np.array([10.0, lim, 1.0, 10.0]))
    held = solve_offline_ik(scara, task, Scheme(), q0, tight)
    assert held.joints.q[:, 1].max() <= lim + 1e-8
    assert np.abs(held.errors[:, :3]).max() > 1e-3  # the limit costs tracking


def test_offline_ik_refuses_too_few_samples_and_too_many_components(scara, planar3r, stairway_task, planar_task):
    with pytest.raises(WorkbenchError, match="100 leaves fewer than 3 of the 101 samples") as exc:
        OfflineIK(stride=100).solve(scara, stairway_task.until(0.1), Scheme(), np.zeros(4))
    assert exc.value.key == "offline.stride"
    with pytest.raises(WorkbenchError, match="4 components for 3 joints") as exc:
        solve_offline_ik(planar3r, planar_task.until(0.1), Scheme(TaskSpace(("x", "y", "z", "phi"))), PLANAR_Q0)
    assert exc.value.key == "task"


def test_offline_ik_uses_its_limits_in_the_warm_start_and_the_nlp(planar3r, planar_task):
    """OfflineIK.solve hands its limits on: the joint stays under q_max in the result."""
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    r = OfflineIK(stride=20).solve(planar3r, planar_task, Scheme(XY, FirstOrder(K=50.0), Pinv()), PLANAR_Q0, limits)
    assert r.joints.q[:, 2].max() <= 1.1 + 1e-8 and r.joints.t.size == len(range(0, planar_task.t.size, 20))
    assert np.abs(r.errors[:, :2]).max() < 1e-5


def test_the_qp_assembles_every_contribution():
    """Objectives add up, equalities stack, bounds intersect (two of each here)."""
    import casadi as ca

    from workbench.ocp.qp import Bounds, Equality, Objective, assemble

    I2 = ca.SX.eye(2)
    terms = [
        Objective(2 * I2, ca.SX([1.0, 0.0])),
        Equality(ca.SX([[1.0, 0.0]]), ca.SX([0.5])),
        Objective(I2, ca.SX([0.0, -3.0])),
        Equality(ca.SX([[0.0, 2.0]]), ca.SX([1.0])),
        Bounds(ca.SX([-1.0, -2.0]), ca.SX([1.0, 4.0]), "a"),
        Bounds(ca.SX([-3.0, 0.0]), ca.SX([0.5, 5.0]), "b"),
    ]
    qp = assemble(terms, 2)
    H, g, A, b, lb, ub = (np.array(ca.DM(ca.evalf(v))) for v in (qp.H, qp.g, qp.A, qp.b, qp.lb, qp.ub))
    assert np.array_equal(H, 3 * np.eye(2)) and np.array_equal(g.ravel(), [1.0, -3.0])
    assert np.array_equal(A, [[1.0, 0.0], [0.0, 2.0]]) and np.array_equal(b.ravel(), [0.5, 1.0])
    assert np.array_equal(lb.ravel(), [-1.0, 0.0]) and np.array_equal(ub.ravel(), [0.5, 4.0])
    assert [c.name for c in qp.bounds] == ["a", "b"] and qp.n_eq == 2
    with pytest.raises(TypeError, match="not a QP contribution: str"):
        assemble(["H"], 2)


def test_the_weighted_regularization_weight_counts(planar3r, planar_task):
    from tests.test_ik import grad_w, task_numbers

    q, ref = np.array([0.2, 0.9, -0.7]), planar_task.reference()[200]
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(mode="weighted", weight=30.0, regularization=2.5), NullSpace(k0=3.0))
    import qpsolvers

    wide = Limits(np.full(3, -10.0), np.full(3, 10.0), np.full(3, 1e3), np.full(3, 1e4), np.full(3, 1e3))
    problem = build_ik(planar3r, scheme, q, np.zeros(3), ref, 1e-3, wide)
    z = qpsolvers.solve_problem(problem, solver="proxqp", eps_abs=1e-12, eps_rel=0).x
    J, e, dx, _, _ = task_numbers(planar3r, XY, q, np.zeros(3), ref)
    z0 = 3.0 * grad_w(planar3r, XY, q)
    expected = np.linalg.solve(30.0 * J.T @ J + 2.5 * np.eye(3), 30.0 * J.T @ (dx + 50.0 * e) + 2.5 * z0)
    assert np.allclose(z, expected, atol=1e-7)


def test_the_position_gain_sets_how_a_joint_approaches_its_limit(planar3r, planar_task):
    """On the position bound the remaining distance shrinks by (1 - gain) per step."""
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    for gain in (0.5, 0.2):
        cfg = Scheme(XY, FirstOrder(K=50.0), QP(position_gain=gain), NullSpace(k0=5.0))
        r = solve_clik(planar3r, planar_task, cfg, PLANAR_Q0, limits)
        d = 1.1 - r.joints.q[:, 2]
        on = (np.abs(r.joints.dq[:, 2] - gain * d / 1e-3) < 1e-7) & (d > 1e-5)
        k = int(np.argmax(on))
        assert on.sum() >= 3 and d[k + 1] == pytest.approx((1 - gain) * d[k], rel=1e-4)


def test_the_proxsuite_loop_keeps_an_active_lower_bound(planar3r, planar_task):
    """The warm proxsuite problem updates its lower bounds too: a q_min that binds holds."""
    cfg = Scheme(XY, FirstOrder(K=50.0), Pinv(), NullSpace(k0=5.0))
    free = solve_clik(planar3r, planar_task, cfg, PLANAR_Q0)
    j = int(np.argmin(free.joints.q.min(axis=0) - planar3r.limits.q_min))
    lo = 0.5 * (free.joints.q[:, j].min() + free.joints.q[0, j])
    limits = replace(planar3r.limits, q_min=np.where(np.arange(3) == j, lo, planar3r.limits.q_min))
    r = solve_clik(planar3r, planar_task, replace(cfg, resolver=QP()), PLANAR_Q0, limits)
    ref = solve_clik(planar3r, planar_task, replace(cfg, resolver=QP(solver="proxqp")), PLANAR_Q0, limits)
    assert free.joints.q[:, j].min() < lo - 0.05 and r.joints.q[:, j].min() >= lo - 1e-9
    assert np.max(np.abs(r.joints.q - ref.joints.q)) <= 1e-7


def test_step_times_are_microseconds_per_step(planar3r, planar_task):
    task = planar_task.until(1.0)
    for resolver in (Pinv(), QP(), QP(solver="casadi:daqp")):
        r = solve_clik(planar3r, task, Scheme(XY, FirstOrder(K=50.0), resolver), PLANAR_Q0)
        assert 0.05 < r.step_us < 5000, (resolver, r.step_us)


def test_a_constant_hessian_is_found_and_a_changing_one_too(planar3r):
    from workbench.ocp.ik import qp_step
    from workbench.ocp.limits import joint_limits

    lims = joint_limits(planar3r.limits)
    assert qp_step(planar3r, Scheme(XY, FirstOrder(), QP()), 1e-3, lims).hessian_is_constant()
    assert not qp_step(planar3r, Scheme(XY, FirstOrder(), QP(mode="weighted")), 1e-3, lims).hessian_is_constant()


def test_plugins_that_solve_no_qps_are_refused():
    for name in ("casadi:clp", "casadi:cbc", "casadi:nlpsol", "casadi:cplex", "casadi:../x"):
        with pytest.raises(WorkbenchError, match="expected a CasADi conic plugin") as exc:
            QP(solver=name)
        assert exc.value.key == "solver"  # relative to the options table (control.qp.solver in a file)


def test_the_offline_result_holds_every_error_w_and_rates_by_central_differences(scara, stairway_task):
    task = stairway_task.until(1.0).every(20)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = solve_offline_ik(scara, task, Scheme(), q0)
    assert r.errors.shape == (task.t.size, 7) and r.w.shape == (task.t.size,)
    assert np.allclose(r.w, 0.25 * np.abs(np.sin(r.joints.q[:, 1])), atol=1e-12)
    dq = np.gradient(r.joints.q, task.t, axis=0)
    assert np.allclose(r.joints.dq, dq, atol=1e-12) and np.allclose(r.joints.ddq, np.gradient(dq, task.t, axis=0))
    assert list(r.qp_status.values()) == [1] and list(r.qp_status)[0].startswith("Solve")
    assert 0.1 < r.step_us < 1e6  # IPOPT's time over the samples [us]
    j = int(np.argmax(q0 - r.joints.q.min(axis=0)))  # the joint that moves down the most
    assert r.joints.q[:, j].min() < q0[j] - 0.01
    bound = 0.5 * (q0[j] + r.joints.q[:, j].min())
    low = replace(scara.limits, q_min=np.where(np.arange(4) == j, bound, scara.limits.q_min))
    held = solve_offline_ik(scara, task, Scheme(), q0, low)
    assert held.joints.q[:, j].min() >= bound - 1e-8 and held.joints.q[:, j].min() < bound + 1e-4


def test_an_infeasibility_later_on_the_path_is_reported_at_its_time(planar3r, planar_task):
    """Started on the path (no transient), the QP meets a velocity limit only where the path is fast:
    proxsuite's loop and the in-graph daqp name the same instant."""
    from workbench.trajectory import TaskTrajectory

    cfg = Scheme(XY, FirstOrder(K=50.0), Pinv())
    free = solve_clik(planar3r, planar_task, cfg, PLANAR_Q0)
    k0 = 1000
    task = TaskTrajectory(**{f: getattr(planar_task, f)[k0:] for f in planar_task.__dataclass_fields__})
    task = replace(task, t=task.t - task.t[0])
    limits = replace(planar3r.limits, dq_max=np.full(3, 0.4))
    assert np.abs(free.joints.dq[k0 + 5 :]).max() > 0.4 > np.abs(free.joints.dq[k0 + 5 : k0 + 500]).max()
    times = []
    for solver in ("proxsuite", "casadi:daqp"):
        with pytest.raises(SolverError, match=r"infeasible at t = (\d+\.\d+) s") as exc:
            solve_clik(planar3r, task, replace(cfg, resolver=QP(solver=solver)), free.joints.q[k0], limits)
        times.append(float(str(exc.value).split("t = ")[1].split(" s")[0]))
    assert times[0] == times[1] and times[0] > 1.0
