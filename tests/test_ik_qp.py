"""The IK's QP resolver: its QP against the closed forms, its options, the limits it keeps and
the contributions it assembles, every solver path (proxsuite, qpsolvers, CasADi conic
plugins), and the diagnosis of a step without a solution."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from tests.helpers import grad_w, one_step, pos_err, task_numbers
from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.ik import Scheme, build_ik, solve_clik
from workbench.ocp.laws import FirstOrder, NullSpace, SecondOrder
from workbench.ocp.limits import AccelerationLimit, PositionLimit, VelocityLimit, joint_limits
from workbench.ocp.resolvers import DLS, QP, Pinv
from workbench.problem import Table
from workbench.robots import Limits
from workbench.stages.ik import read_run
from workbench.tasks import TaskSpace

PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])
XY = TaskSpace(("x", "y"))


def bounds_at(limit, q, dq, dt, order):
    qs, dqs = ca.SX.sym("q", q.size), ca.SX.sym("dq", q.size)
    b = limit.bounds(qs, dqs, dt, order)
    if b is None:
        return None
    f = ca.Function("b", [qs, dqs], [b.lb, b.ub])
    return tuple(np.array(v).ravel() for v in f(q, dq))


@pytest.mark.parametrize(
    "resolver",
    [
        Pinv(),
        DLS(damping=0.05),
        DLS(damping=0.01, damping_max=0.2, w_threshold=5.0),
        QP(),
        QP(mode="weighted", weight=50.0),
    ],
)
def test_a_resolvers_qp_equals_its_closed_form(resolver, planar3r, planar_task):
    """build_ik solved by proxsuite (through qpsolvers) against the closed form written in numpy:
    pinv and the equality QP are J^+ v + (I - J^+ J) z0, DLS is J^T (J J^T + lambda^2)^-1 v,
    the weighted QP is (w J^T J + r I)^-1 (w J^T v + r z0); no bound is near."""
    import qpsolvers

    q, dq, ref = np.array([0.2, 0.9, -0.7]), np.zeros(3), planar_task.reference()[800]
    scheme = Scheme(XY, FirstOrder(K=50.0), resolver, NullSpace(k0=3.0))
    wide = Limits(np.full(3, -10.0), np.full(3, 10.0), np.full(3, 1e3), np.full(3, 1e4), np.full(3, 1e3))
    problem = build_ik(planar3r, replace(scheme, resolver=resolver), q, dq, ref, 1e-3, wide)
    z = qpsolvers.solve_problem(problem, solver="proxqp", eps_abs=1e-12, eps_rel=0).x
    J, e, dx, _, _ = task_numbers(planar3r, XY, q, dq, ref)
    v, z0 = dx + 50.0 * e, 3.0 * grad_w(planar3r, XY, q)
    if isinstance(resolver, DLS):
        w = math.sqrt(np.linalg.det(J @ J.T))
        lam2 = resolver.damping**2 + (resolver.damping_max**2 * (1 - (w / 5.0) ** 2) if resolver.w_threshold else 0)
        expected = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(2), v)
    elif isinstance(resolver, QP) and resolver.mode == "weighted":
        expected = np.linalg.solve(50.0 * J.T @ J + np.eye(3), 50.0 * J.T @ v + z0)
    else:
        Jp = np.linalg.pinv(J)
        expected = Jp @ v + (np.eye(3) - Jp @ J) @ z0
    assert np.allclose(z, expected, atol=1e-7)
    if not isinstance(resolver, QP):  # the closed form of the same resolver
        assert np.allclose(one_step(planar3r, scheme, q, dq, ref), expected, atol=1e-7)


def test_build_ik_is_the_problem_the_loop_solves(planar3r, planar_task):
    """At logged states of the proxsuite loop, the QP of build_ik gives the rate the loop took."""
    import qpsolvers

    task = planar_task.until(0.3)
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(), NullSpace(k0=5.0))
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    r = solve_clik(planar3r, task, scheme, PLANAR_Q0, limits)
    U = task.reference()
    for k in (0, 120, 299):
        prev_dq = r.joints.dq[k - 1] if k else np.zeros(3)  # first order: the state's rate is the last one
        problem = build_ik(planar3r, scheme, r.joints.q[k], prev_dq, U[k], 1e-3, limits)
        z = qpsolvers.solve_problem(problem, solver="proxqp", eps_abs=1e-10, eps_rel=0).x
        assert np.allclose(z, r.joints.dq[k], atol=1e-7)


def test_qp_without_active_bounds_equals_the_pinv_null_space_closed_form(planar3r, planar_task):
    """The equality QP min |dq - dq0|^2, J dq = v is J^+ v + (I - J^+ J) dq0 at every step,
    through proxsuite, qpsolvers' proxqp and CasADi's daqp inside the loop."""
    task = planar_task.until(4.0)
    cfg = Scheme(XY, FirstOrder(K=50.0), Pinv(), NullSpace(k0=5.0))
    closed = solve_clik(planar3r, task, cfg, PLANAR_Q0)
    qp = solve_clik(planar3r, task, replace(cfg, resolver=QP()), PLANAR_Q0)
    assert closed.joints.q[:, 2].max() < planar3r.limits.q_max[2] - 0.5  # no bound near
    assert np.max(np.abs(qp.joints.q - closed.joints.q)) <= 1e-8
    assert np.max(np.abs(qp.joints.dq - closed.joints.dq)) <= 1e-8
    assert qp.qp_status == {"PROXQP_SOLVED": task.t.size}
    short = task.until(0.5)
    ref = solve_clik(planar3r, short, cfg, PLANAR_Q0)
    for solver in ("proxqp", "casadi:daqp"):
        other = solve_clik(planar3r, short, replace(cfg, resolver=QP(solver=solver)), PLANAR_Q0)
        assert np.max(np.abs(other.joints.q - ref.joints.q)) <= 1e-8
        assert np.max(np.abs(other.joints.dq - ref.joints.dq)) <= 1e-8  # the rate applied at each step


def test_weighted_qp_without_active_bounds_equals_its_closed_form_along_the_path(planar3r, planar_task):
    task = planar_task.until(1.0)
    cfg = Scheme(XY, FirstOrder(K=50.0), QP(mode="weighted", weight=1e4, regularization=1.0), NullSpace(k0=5.0))
    r = solve_clik(planar3r, task, cfg, PLANAR_Q0)
    U = task.reference()
    for k in (0, 400, 999):
        q = r.joints.q[k]
        J, e, dx, _, _ = task_numbers(planar3r, XY, q, np.zeros(3), U[k])
        expected = np.linalg.solve(
            1e4 * J.T @ J + np.eye(3), 1e4 * J.T @ (dx + 50.0 * e) + 5.0 * grad_w(planar3r, XY, q)
        )
        assert np.allclose(r.joints.dq[k], expected, atol=1e-6)


def test_qp_keeps_a_joint_limit_that_the_closed_form_exceeds(planar3r, planar_task):
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    cfg = Scheme(XY, FirstOrder(K=50.0), Pinv(), NullSpace(k0=5.0))
    closed = solve_clik(planar3r, planar_task, cfg, PLANAR_Q0, limits)
    qp = solve_clik(planar3r, planar_task, replace(cfg, resolver=QP()), PLANAR_Q0, limits)
    assert closed.joints.q[:, 2].max() > 1.3
    assert qp.joints.q[:, 2].max() <= 1.1 + 1e-9
    assert np.isclose(qp.joints.q[:, 2], 1.1, atol=1e-6).sum() > 100  # the bound is active for a while
    assert pos_err(qp)[planar_task.t > 1.0].max() < 1e-5  # and the task is still tracked


def test_second_order_qp_keeps_the_joint_velocity_limit(planar3r, planar_task):
    """The order-2 velocity bound (dq_max - dq)/dt: the applied rates stay within dq_max."""
    task = planar_task.until(2.0)
    limits = replace(planar3r.limits, dq_max=np.array([0.1, 0.1, 0.1]))
    cfg = Scheme(XY, SecondOrder(K_P=400.0, K_D=40.0), QP(mode="weighted"))
    free = solve_clik(planar3r, task, replace(cfg, resolver=Pinv()), PLANAR_Q0)
    r = solve_clik(planar3r, task, cfg, PLANAR_Q0, limits)
    assert np.abs(free.joints.dq[:, 0]).max() > 0.12
    assert np.abs(r.joints.dq).max() <= 0.1 + 1e-8
    assert np.isclose(np.abs(r.joints.dq[:, 0]), 0.1, atol=1e-6).sum() > 10


def test_limit_bounds_are_the_closed_forms():
    q, dq, dt = np.array([0.5, -0.2]), np.array([0.3, -0.4]), 1e-3
    q_min, q_max, dq_max, ddq_max = (
        np.array([-1.0, -1.0]),
        np.array([0.6, 1.0]),
        np.array([2.0, 3.0]),
        np.array([50.0, 60.0]),
    )
    lo, hi = bounds_at(PositionLimit(q_min, q_max, 0.5), q, dq, dt, 1)
    assert np.allclose(lo, 0.5 * (q_min - q) / dt) and np.allclose(hi, 0.5 * (q_max - q) / dt)
    assert np.all(q + dt * hi <= q_max) and np.all(q + dt * lo >= q_min)
    lo, hi = bounds_at(PositionLimit(q_min, q_max, 0.5), q, dq, dt, 2)
    assert np.allclose(hi, 0.5 * (q_max - q - dt * dq) / dt**2) and np.allclose(lo, 0.5 * (q_min - q - dt * dq) / dt**2)
    lo, hi = bounds_at(VelocityLimit(dq_max), q, dq, dt, 1)
    assert np.allclose(lo, -dq_max) and np.allclose(hi, dq_max)
    lo, hi = bounds_at(VelocityLimit(dq_max), q, dq, dt, 2)
    assert np.allclose(dq + dt * hi, dq_max) and np.allclose(dq + dt * lo, -dq_max)
    assert bounds_at(AccelerationLimit(ddq_max), q, dq, dt, 1) is None
    lo, hi = bounds_at(AccelerationLimit(ddq_max), q, dq, dt, 2)
    assert np.allclose(lo, -ddq_max) and np.allclose(hi, ddq_max)
    names = [lim.name for lim in joint_limits(Limits(q_min, q_max, dq_max, ddq_max, dq_max), 0.5)]
    assert sorted(names) == ["acceleration", "position", "velocity"]


def test_an_infeasible_qp_names_the_time_and_the_limit(scara, stairway_task, scara_q0):
    limits = Limits(**{**scara.limits.__dict__, "dq_max": np.array([3.0, 4.0, 1.0, 0.5])})
    with pytest.raises(
        SolverError, match=r"infeasible at t = 0.000 s: joint theta4 needs the rate .* set by its velocity limit"
    ):
        solve_clik(scara, stairway_task.until(1.0), Scheme(resolver=QP()), scara_q0, limits)


# --- the QP solvers: every path solves the same problem ---------------------------------------


@pytest.mark.parametrize("plugin", ["daqp", "qpoases", "qrqp", "proxqp", "osqp"])
def test_every_casadi_conic_plugin_solves_the_step_qp_quietly(plugin, capfd):
    """conic_solution with each plugin's options: the same z as a KKT solve, and nothing printed."""
    from workbench.ocp.qp import conic_solution

    H = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 1.5]])
    g, A, b = np.array([0.2, -0.4, 0.1]), np.array([[1.0, 1.0, 0.0]]), np.array([0.5])
    lb, ub = np.full(3, -10.0), np.array([10.0, 10.0, -0.2])  # the last bound is active
    syms = [
        ca.MX.sym(k, *np.atleast_2d(v).shape) if v.ndim == 2 else ca.MX.sym(k, v.size)
        for k, v in zip("HgAblu", (H, g, A, b, lb, ub), strict=True)
    ]
    f = ca.Function("qp", syms, [conic_solution(syms, plugin, 1e-9)])
    z = np.array(f(H, g, A, b, lb, ub)).ravel()
    # the solution with the active bound as an equality: KKT of min 1/2 z'Hz + g'z, Az = b, z3 = -0.2
    Ae, be = np.vstack([A, [0.0, 0.0, 1.0]]), np.array([0.5, -0.2])
    kkt = np.block([[H, Ae.T], [Ae, np.zeros((2, 2))]])
    expected = np.linalg.solve(kkt, np.concatenate([-g, be]))[:3]
    assert np.allclose(z, expected, atol=1e-6 if plugin == "osqp" else 1e-8)
    printed = capfd.readouterr().out.split("License for more details.")[-1]  # qpOASES' banner at creation
    assert printed.strip() == "", printed[:200]


def test_a_qpsolvers_backend_keeps_an_active_limit_like_proxsuite(planar3r, planar_task):
    task = planar_task.until(6.0)
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    cfg = Scheme(XY, FirstOrder(K=50.0), QP(), NullSpace(k0=5.0))
    direct = solve_clik(planar3r, task, cfg, PLANAR_Q0, limits)
    assert np.isclose(direct.joints.q[:, 2], 1.1, atol=1e-6).sum() > 100
    other = solve_clik(planar3r, task, replace(cfg, resolver=QP(solver="proxqp")), PLANAR_Q0, limits)
    assert np.max(np.abs(other.joints.q - direct.joints.q)) <= 1e-7
    assert other.qp_status == {"SOLVED (qpsolvers: found)": task.t.size}
    graph = solve_clik(planar3r, task, replace(cfg, resolver=QP(solver="casadi:daqp")), PLANAR_Q0, limits)
    assert np.max(np.abs(graph.joints.q - direct.joints.q)) <= 1e-7


def test_a_second_order_qp_in_the_casadi_graph_equals_the_closed_form(planar3r, planar_task):
    task = planar_task.until(1.0)
    cfg = Scheme(XY, SecondOrder(K_P=400.0, K_D=40.0), Pinv(), NullSpace(k0=2.0, damping=1.0))
    closed = solve_clik(planar3r, task, cfg, PLANAR_Q0)
    for solver in ("casadi:daqp", "casadi:proxqp", "proxsuite"):
        qp = solve_clik(planar3r, task, replace(cfg, resolver=QP(solver=solver)), PLANAR_Q0)
        assert np.max(np.abs(qp.joints.q - closed.joints.q)) <= 1e-8, solver
        assert np.max(np.abs(qp.joints.ddq - closed.joints.ddq)) <= 1e-5, solver
        assert np.max(np.abs(qp.joints.dq - closed.joints.dq)) <= 1e-8, solver


def test_infeasible_qps_are_reported_by_every_solver_path(scara, stairway_task, scara_q0):
    limits = Limits(**{**scara.limits.__dict__, "dq_max": np.array([3.0, 4.0, 1.0, 0.5])})
    task = stairway_task.until(0.2)
    for solver, status in (("proxqp", r"not found \(qpsolvers\)"), ("casadi:daqp", "daqp infeasible")):
        with pytest.raises(SolverError, match=rf"\({status}\); the QP is infeasible at t = 0.000 s") as exc:
            solve_clik(scara, task, Scheme(resolver=QP(solver=solver)), scara_q0, limits)
        assert exc.value.key == "ik"


def test_an_infeasible_qp_names_a_position_limit(planar3r, planar_task):
    """The third joint already past the bound the QP allows: its position limit blocks the task."""
    task = planar_task.until(0.5)
    q0 = np.array([-0.32, 0.78, 0.90])
    limits = replace(planar3r.limits, q_min=q0 - [3.0, 1e-4, 1e-4], q_max=q0 + [3.0, 1e-4, 1e-4])
    with pytest.raises(
        SolverError, match=r"joint q[23] needs the rate .* set by its position limit \(q = 0.(78|9) in \["
    ) as exc:
        solve_clik(planar3r, task, Scheme(XY, FirstOrder(K=50.0), QP()), q0, limits)
    lo, hi = (float(v) for v in str(exc.value).split(" in [")[-1].rstrip(")]").split(", "))
    assert hi - lo == pytest.approx(2e-4, abs=2e-7)


def test_build_ik_at_a_state_on_a_bound_gives_the_bounded_rate(planar3r, planar_task):
    import qpsolvers

    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    scheme = Scheme(XY, FirstOrder(K=50.0), QP(), NullSpace(k0=5.0))
    r = solve_clik(planar3r, planar_task, scheme, PLANAR_Q0, limits)
    U = planar_task.reference()
    k = int(np.argmax(np.isclose(r.joints.q[:, 2], 1.1, atol=1e-9))) + 5  # the bound is active here
    problem = build_ik(planar3r, scheme, r.joints.q[k], r.joints.dq[k - 1], U[k], 1e-3, limits)
    z = qpsolvers.solve_problem(problem, solver="proxqp", eps_abs=1e-10, eps_rel=0).x
    assert np.allclose(z, r.joints.dq[k], atol=1e-7)
    assert z[2] == pytest.approx(0.5 * (1.1 - r.joints.q[k, 2]) / 1e-3, abs=1e-7)  # on the position bound
    free = Pinv().closed_form  # and not what the unbounded law would do
    assert problem.ub[2] == pytest.approx(z[2], abs=1e-9) and free is not None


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


@pytest.mark.parametrize("H_constant", [False, True])
def test_a_bound_proxsuite_solver_reads_its_buffers_in_place_like_a_call(H_constant):
    # a loop writes each QP into the same arrays; the bound call (its stacked rows [I; C] and
    # bounds refreshed in place) gives each QP's solution: the per-call path's to 1e-12, and a
    # cold proxsuite solve's of that QP alone to its tolerance; some bounds and rows are active
    import proxsuite

    from workbench.ocp.qp import ProxsuiteSolver

    rng = np.random.default_rng(3)
    n, n_eq, n_in = 5, 2, 3
    M = rng.standard_normal((n, n))
    H, A, C = M @ M.T + np.eye(n), np.empty((n_eq, n), order="F"), np.empty((n_in, n), order="F")
    g, b, lb, ub, low, up = (np.empty(k) for k in (n, n_eq, n, n, n_in, n_in))
    bound = ProxsuiteSolver(n, n_eq, 1e-10, H_constant, n_in)
    solve = bound.bind(H, g, A, b, lb, ub, C, low, up)
    per_call = ProxsuiteSolver(n, n_eq, 1e-10, H_constant, n_in)
    g0, A0, C0 = rng.standard_normal(n) * 5, rng.standard_normal((n_eq, n)), rng.standard_normal((n_in, n))
    active = 0
    for k in range(30):  # a QP that drifts from step to step, as along a loop
        z0 = 0.05 * np.sin(0.3 * k + np.arange(n))  # meets every bound and row: feasible
        g[:], A[:] = g0 + np.cos(0.2 * k + np.arange(n)), A0 + 0.05 * np.sin(0.1 * k)
        b[:] = A @ z0
        lb[:], ub[:] = -1.0 - 0.1 * np.cos(0.1 * k), 1.0 + 0.1 * np.sin(0.1 * k)
        C[:], low[:], up[:] = C0 + 0.05 * np.cos(0.1 * k), -0.5 - 0.1 * np.sin(0.2 * k), 0.5
        if not H_constant and k:
            H[:] = H + 0.1 * np.eye(n)
        z, status = solve()
        assert status == "PROXQP_SOLVED"
        z_call, _ = per_call(H, g, A, b, lb, ub, C, low, up)
        np.testing.assert_allclose(z, z_call, rtol=0, atol=1e-12)
        cold = proxsuite.proxqp.dense.solve(
            H, g, A, b, np.vstack([np.eye(n), C]), np.r_[lb, low], np.r_[ub, up], eps_abs=1e-10, eps_rel=0.0
        )
        np.testing.assert_allclose(z, cold.x, rtol=0, atol=1e-7)
        active += np.sum(np.isclose(z, lb) | np.isclose(z, ub)) + np.sum(np.isclose(C @ z, low) | np.isclose(C @ z, up))
    assert active > 10
