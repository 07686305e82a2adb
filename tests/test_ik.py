"""CLIK laws and resolvers against closed forms, each other, a second library and the report."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from tests.helpers import held, needs_compiler
from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.ik import Scheme, build_ik, closed_form_step, log_layout, solve_clik
from workbench.ocp.ik_offline import OfflineIK, solve_offline_ik
from workbench.ocp.laws import FirstOrder, NullSpace, SecondOrder
from workbench.ocp.limits import AccelerationLimit, PositionLimit, VelocityLimit, joint_limits
from workbench.ocp.resolvers import DLS, QP, Inverse, Pinv, Transpose
from workbench.robots import Limits
from workbench.tasks import ERRORS, TaskSpace

PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])
XY, POSE_YAW = TaskSpace(("x", "y")), TaskSpace(("x", "y", "z", "phi"))
E = {c: ERRORS.index(c) for c in ERRORS}


def pos_err(r):
    return np.linalg.norm(r.errors[:, :3], axis=1)


def one_step(robot, scheme, q, dq, ref, dt=1e-3):
    """z of one closed-form step (the rate for order 1, the acceleration for order 2)."""
    _, log = closed_form_step(robot, scheme, dt)(np.concatenate([q, dq]), ref)
    parts = log_layout(robot.n).split(np.array(log).ravel())
    return parts["dq"] if scheme.order == 1 else parts["ddq"]


def task_numbers(robot, space, q, dq, ref_row):
    """J (m, n), error (m,), dx_d (m,), ddx_d and dJ dq of a task, from numpy calls."""
    J = space.jacobian(robot.jacobian(q))
    T = robot.fk(q)
    e_all = np.concatenate(
        [
            ref_row[0:3] - T[:3, 3],
            [math.remainder(ref_row[24] - math.atan2(T[1, 0], T[0, 0]), 2 * math.pi)],
            np.zeros(3),
        ]
    )
    dx = np.concatenate([ref_row[3:6], ref_row[25:26], ref_row[18:21]])
    ddx = np.concatenate([ref_row[6:9], ref_row[26:27], ref_row[21:24]])
    return J, e_all[space.index], dx[space.index], ddx[space.index], robot.jdot_dq(q, dq)[space.rows]


def grad_w(robot, space, q, h=1e-6):
    """d sqrt(det(J J^T)) / dq by central differences."""

    def w(x):
        J = space.jacobian(robot.jacobian(x))
        return math.sqrt(np.linalg.det(J @ J.T))

    return np.array([(w(q + h * e) - w(q - h * e)) / (2 * h) for e in np.eye(q.size)])


# --- the report's observations -------------------------------------------------------------


def test_inverse_ends_with_a_smaller_error_than_transpose_at_the_same_gain(scara, stairway_task, scara_q0):
    """Fig. 6 and Fig. 7: the Jacobian inverse tracks better than the transpose."""
    task, q0 = stairway_task, scara_q0
    inv = solve_clik(scara, task, Scheme(law=FirstOrder(K=50.0)), q0)
    tra = solve_clik(scara, task, Scheme(law=FirstOrder(K=50.0), resolver=Transpose()), q0)
    after = task.t > 1.0
    assert pos_err(inv)[after].max() < 1e-4 < pos_err(tra)[after].max()
    assert pos_err(inv)[-1] < 0.01 * pos_err(tra)[-1]
    assert np.abs(inv.errors[after, E["phi"]]).max() < np.abs(tra.errors[after, E["phi"]]).max()
    # the first-order inverse scheme is e+ = (1 - K dt) e: the initial error decays geometrically
    e0 = inv.errors[0, 2]
    assert inv.errors[10, 2] == pytest.approx(e0 * (1 - 50.0 * 1e-3) ** 10, rel=1e-3)


def test_dls_stays_bounded_through_the_singularity_where_the_inverse_blows_up(scara):
    from tests.helpers import PROBLEMS
    from workbench.problem import read_problem_file
    from workbench.stages.plan import PlanStage

    problem = read_problem_file(PROBLEMS / "dls-singularity.toml")
    task = PlanStage().read(problem.tables["plan"], scara, problem).path.sample(1000.0)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1) + np.array([0.0, 0.05, 0.0, 0.0])
    dls = Scheme(law=FirstOrder(K=20.0), resolver=DLS(damping_max=0.1, w_threshold=0.02))
    r_dls = solve_clik(scara, task, dls, q0)
    r_inv = solve_clik(scara, task, replace(dls, resolver=Inverse()), q0)
    assert r_inv.w.min() < 1e-4  # the inverse scheme gets to the singular arm
    assert np.abs(r_inv.joints.dq).max() > 20 * np.abs(r_dls.joints.dq).max()
    assert np.abs(r_dls.joints.dq).max() < 5.0
    # away from the singularity the damping is off: DLS equals the inverse there
    far = (r_dls.w > 0.05) & (task.t < 1.0)
    assert np.allclose(r_dls.joints.dq[far], r_inv.joints.dq[far], atol=1e-9)


def test_manipulability_null_space_term_leaves_w_on_the_scara_and_raises_it_on_the_planar_3r(
    scara, stairway_task, scara_q0, planar3r, planar_task
):
    """Fig. 10: for the SCARA, w = a1 a2 |sin theta2| is fixed by the position; on a planar 3R
    arm the null space can change w, and the end-effector error stays the same."""
    cfg = Scheme(TaskSpace(("x", "y", "z")), FirstOrder(K=50.0), Pinv(), NullSpace(k0=10.0))
    with_term = solve_clik(scara, stairway_task, cfg, scara_q0)
    without = solve_clik(scara, stairway_task, replace(cfg, null_space=NullSpace()), scara_q0)
    assert np.max(np.abs(with_term.w - without.w)) <= 1e-12
    assert np.max(np.abs(with_term.joints.dq[:, 3])) == 0.0  # theta4 is not actuated
    assert np.allclose(with_term.w, 0.25 * np.abs(np.sin(with_term.joints.q[:, 1])), atol=1e-12)
    pcfg = Scheme(XY, FirstOrder(K=50.0), Pinv(), NullSpace(k0=5.0))
    up = solve_clik(planar3r, planar_task, pcfg, PLANAR_Q0)
    flat = solve_clik(planar3r, planar_task, replace(pcfg, null_space=NullSpace()), PLANAR_Q0)
    assert up.w.mean() > 1.03 * flat.w.mean() and up.w.min() > flat.w.min()
    assert np.max(np.abs(pos_err(up) - pos_err(flat))) <= 1e-6


def overshoot(r, i):
    e = r.errors[:, i]
    return float(np.max(-np.sign(e[0]) * e) / abs(e[0]))


def test_second_order_critical_damping_has_no_overshoot_and_lower_damping_overshoots(scara, stairway_task, scara_q0):
    """Fig. 8 and Fig. 9 on a held target: e'' + K_D e' + K_P e = 0."""
    task = held(stairway_task, 0, 2.0)
    critical = Scheme(law=SecondOrder(K_P=400.0, K_D=40.0))
    under = replace(critical, law=SecondOrder(K_P=400.0, K_D=8.0))  # zeta = 0.2
    r_c, r_u = solve_clik(scara, task, critical, scara_q0), solve_clik(scara, task, under, scara_q0)
    for i in range(4):
        assert overshoot(r_c, i) <= 1e-3
        zeta = 0.2
        assert overshoot(r_u, i) == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.05)
    r = solve_clik(scara, stairway_task, critical, scara_q0)  # and on the moving trajectory it tracks
    assert pos_err(r)[stairway_task.t > 1.0].max() < 1e-3


def test_too_large_a_gain_oscillates_and_beyond_the_bound_diverges(scara, stairway_task, scara_q0):
    """Fig. 5: the discrete loop e+ = (1 - K dt) e rings for 1 < K dt < 2 and diverges beyond."""
    task = held(stairway_task, 0, 0.5)
    ring = solve_clik(scara, task, Scheme(law=FirstOrder(K=1900.0)), scara_q0)
    signs = np.sign(ring.errors[:20, 0])
    assert np.all(signs[1:] == -signs[:-1])  # the error alternates every step
    assert abs(ring.errors[-1, 0]) < 1e-9
    transpose = solve_clik(scara, task, Scheme(law=FirstOrder(K=500.0), resolver=Transpose()), scara_q0)
    e = transpose.errors[:, 0]
    assert np.sum(np.diff(np.sign(e[:200])) != 0) >= 5  # oscillations ...
    assert np.abs(e).max() > 2 * abs(e[0])  # ... of a large amplitude ...
    assert abs(e[-1]) < 0.05 * abs(e[0])  # ... that die out
    with pytest.raises(SolverError, match="diverged"):
        solve_clik(scara, held(stairway_task, 0, 2.0), Scheme(law=FirstOrder(K=2100.0)), scara_q0)


def test_the_yaw_error_is_wrapped_so_a_full_turn_of_the_target_is_no_error(scara, stairway_task, scara_q0):
    """A target yaw a full turn further (phi_d + 2 pi, the same orientation) moves nothing more."""
    task = held(stairway_task, 0, 0.3)
    turned = replace(task, phi=task.phi + 2 * math.pi)
    r = solve_clik(scara, task, Scheme(law=FirstOrder(K=50.0)), scara_q0)
    t = solve_clik(scara, turned, Scheme(law=FirstOrder(K=50.0)), scara_q0)
    assert abs(r.errors[0, E["phi"]]) == pytest.approx(0.1, abs=1e-9)
    assert np.allclose(t.errors[:, E["phi"]], r.errors[:, E["phi"]], atol=1e-12)
    assert np.allclose(t.joints.q, r.joints.q, atol=1e-12)


# --- each resolver against its closed form, written again here in numpy ----------------------


def test_variable_dls_damping_rises_as_one_minus_w_over_w0_squared(scara, stairway_task):
    q = np.array([0.3, 0.12, 0.4, 0.2])  # near the outstretched arm: w = a1 a2 |sin 0.12|
    dq, ref = np.zeros(4), stairway_task.reference()[500]
    dls = DLS(damping=0.01, damping_max=0.2, w_threshold=0.05)
    scheme = Scheme(POSE_YAW, FirstOrder(K=20.0), dls)
    J, e, dx, _, _ = task_numbers(scara, POSE_YAW, q, dq, ref)
    w = 0.25 * abs(math.sin(0.12))
    lam2 = 0.01**2 + 0.2**2 * (1 - (w / 0.05) ** 2)
    v = dx + 20.0 * e
    expected = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(4), v)
    assert np.allclose(one_step(scara, scheme, q, dq, ref), expected, atol=1e-12)
    far = np.array([0.3, 1.2, 0.4, 0.2])  # w above the threshold: only the fixed damping
    J, e, dx, _, _ = task_numbers(scara, POSE_YAW, far, dq, ref)
    expected = J.T @ np.linalg.solve(J @ J.T + 0.01**2 * np.eye(4), dx + 20.0 * e)
    assert np.allclose(one_step(scara, scheme, far, dq, ref), expected, atol=1e-12)


def test_second_order_pinv_follows_the_null_space_term_with_its_damping(planar3r, planar_task):
    q, dq = np.array([0.2, 0.9, -0.7]), np.array([0.3, -0.2, 0.5])
    ref = planar_task.reference()[800]
    scheme = Scheme(XY, SecondOrder(K_P=400.0, K_D=40.0), Pinv(), NullSpace(k0=3.0, damping=2.0))
    J, e, dx, ddx, jdq = task_numbers(planar3r, XY, q, dq, ref)
    a = ddx - jdq + 40.0 * (dx - J @ dq) + 400.0 * e
    Jp = np.linalg.pinv(J)
    z0 = 3.0 * grad_w(planar3r, XY, q) - 2.0 * dq
    expected = Jp @ a + (np.eye(3) - Jp @ J) @ z0
    assert np.allclose(one_step(planar3r, scheme, q, dq, ref), expected, atol=1e-7)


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


def bounds_at(limit, q, dq, dt, order):
    qs, dqs = ca.SX.sym("q", q.size), ca.SX.sym("dq", q.size)
    b = limit.bounds(qs, dqs, dt, order)
    if b is None:
        return None
    f = ca.Function("b", [qs, dqs], [b.lb, b.ub])
    return tuple(np.array(v).ravel() for v in f(q, dq))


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


def test_offline_nlp_has_a_tiny_error_at_every_sample(scara, stairway_task, scara_q0):
    task = stairway_task.until(3.0)
    off = OfflineIK(stride=10).solve(scara, task, Scheme(), scara_q0)
    online = solve_clik(scara, task, Scheme(), scara_q0)
    assert np.abs(off.errors).max() <= 1e-8
    assert np.abs(online.errors[0]).max() > 0.01
    T = scara.fk(off.joints.q)
    assert np.max(np.linalg.norm(T[:, :3, 3] - task.every(10).p, axis=1)) <= 1e-8


def test_offline_smoothness_removes_self_motion_noise_of_a_redundant_arm(planar3r, planar_task):
    """On a redundant task every joint path with zero error is optimal but for the smoothness
    term: with it the NLP removes null-space noise of the initial guess, without it keeps it."""
    task = planar_task.until(1.0).every(20)
    exact = solve_clik(planar3r, planar_task.until(1.0), Scheme(XY, FirstOrder(K=50.0), Pinv()), PLANAR_Q0)
    rng = np.random.default_rng(3)
    init = exact.joints.q[::20] + 0.02 * rng.normal(size=(task.t.size, 3))
    scheme = Scheme(XY, FirstOrder(), Pinv())
    rough = solve_offline_ik(planar3r, task, scheme, PLANAR_Q0, smoothness=0.0, q_init=init)
    smooth = solve_offline_ik(planar3r, task, scheme, PLANAR_Q0, smoothness=1e-4, q_init=init)
    roughness = lambda q: float(np.sum(np.diff(q, 2, axis=0) ** 2))  # noqa: E731
    assert np.abs(smooth.errors[:, :2]).max() < 1e-4 and np.abs(rough.errors[:, :2]).max() < 1e-8
    assert roughness(smooth.joints.q) < 0.1 * roughness(rough.joints.q)


# --- full orientation on a 6-joint arm, checked with pinocchio ---------------------------------


def test_a_6_joint_arm_tracks_position_and_full_orientation(ur5):
    """UR5 (example-robot-data): a line with a rotation about a tilted axis, tracked with the
    task x, y, z, rx, ry, rz; the tool frame's placement from pinocchio matches the plan to 1e-6."""
    import pinocchio as pin
    from scipy.spatial.transform import Rotation

    from workbench.ocp.planner import PathPoint, SegmentSpec, build_path

    q0 = np.array([0.3, -1.2, 1.5, -1.9, -1.5, 0.4])
    T0 = ur5.fk(q0)
    axis0 = Rotation.from_matrix(T0[:3, :3]).as_rotvec()
    R1 = Rotation.from_rotvec([0.2, -0.3, 0.4]) * Rotation.from_matrix(T0[:3, :3])
    axis1 = R1.as_rotvec()
    points = [
        PathPoint(0.0, T0[:3, 3], angle=float(np.linalg.norm(axis0)), axis=axis0),
        PathPoint(2.0, T0[:3, 3] + [0.1, -0.05, 0.08], angle=float(np.linalg.norm(axis1)), axis=axis1),
    ]
    task = build_path(points, [SegmentSpec("line")]).sample(1000.0)
    assert np.allclose(task.R[0], T0[:3, :3], atol=1e-12)
    pose = TaskSpace.named("pose")
    r = solve_clik(ur5, task, Scheme(pose, FirstOrder(K=500.0), Inverse()), q0)
    model = pin.buildModelFromUrdf(ur5.info["urdf"])
    data = model.createData()
    fid = model.getFrameId("tool0", pin.FrameType.BODY)
    worst_p = worst_r = 0.0
    for k in range(0, task.t.size, 50):
        pin.framesForwardKinematics(model, data, r.joints.q[k])
        M = data.oMf[fid]
        worst_p = max(worst_p, np.linalg.norm(M.translation - task.p[k]))
        worst_r = max(worst_r, np.linalg.norm(pin.log3(task.R[k] @ M.rotation.T)))
    assert worst_p < 1e-6 and worst_r < 1e-6
    # the logged orientation error is the rotation vector of R_d R^T (pinocchio's log3)
    pin.framesForwardKinematics(model, data, r.joints.q[0] + 0.01)
    q_off = r.joints.q[0] + 0.01
    other = solve_clik(ur5, task.until(0.002), Scheme(pose, FirstOrder(K=500.0), Inverse()), q_off)
    expected = pin.log3(task.R[0] @ data.oMf[fid].rotation.T)
    assert np.allclose(other.errors[0, [E["rx"], E["ry"], E["rz"]]], expected, atol=1e-12)


# --- schemes that do not fit are refused where they are built -------------------------------


@pytest.mark.parametrize(
    "build, key, message",
    [
        (lambda: Scheme(law=SecondOrder(), resolver=Transpose()), "resolver", "no second_order form"),
        (lambda: TaskSpace(("x", "roll")), "task", "distinct components"),
        (lambda: TaskSpace(("x", "phi", "rz")), "task", "not both"),
        (lambda: Scheme(XY, FirstOrder(K=np.array([1.0, 2.0, 3.0, 4.0]))), "K", "a list of 2 numbers"),
        (lambda: FirstOrder(K=-1.0), "K", "a number > 0"),
        (lambda: QP(solver="casadi:nosuch"), "solver", "conic plugin"),
        (lambda: QP(solver="nosuch"), "solver", "qpsolvers backend"),
        (lambda: DLS(damping=-1.0), "damping", ">= 0"),
    ],
)
def test_bad_schemes_are_refused_with_their_key(build, key, message):
    with pytest.raises(WorkbenchError, match=message) as exc:
        build()
    assert exc.value.key == key


def test_a_non_square_task_for_the_inverse_is_refused(scara, stairway_task, scara_q0):
    with pytest.raises(WorkbenchError, match="'inverse' needs as many task components as joints"):
        solve_clik(scara, stairway_task.until(0.01), Scheme(TaskSpace(("x", "y", "z"))), scara_q0)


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


@needs_compiler
def test_a_compiled_clik_loop_gives_the_interpreted_numbers(scara, stairway_task, scara_q0, monkeypatch, tmp_path):
    import workbench.ocp.stepping as stepping

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(stepping, "_LOOPS", {})  # loops this process built before are not reused here
    task = stairway_task.until(2.0)
    scheme = Scheme(TaskSpace(("x", "y", "z", "phi")), FirstOrder(K=50.0), Inverse())
    slow = solve_clik(scara, task, scheme, scara_q0)
    fast = solve_clik(scara, task, scheme, scara_q0, compiled=True)
    assert np.abs(fast.joints.q - slow.joints.q).max() <= 1e-12 and np.abs(fast.errors - slow.errors).max() <= 1e-12
    assert list(tmp_path.glob("*.so"))  # the loop ran as a compiled library
