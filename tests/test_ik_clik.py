"""CLIK with the closed-form resolvers (J^-1, J^T, J^+, DLS): each law and resolver against its closed
form written again in numpy, against each other, pinocchio and the report's observations; schemes
that do not fit refused where they are built; the compiled loop and its step times."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers import grad_w, held, needs_compiler, one_step, pos_err, task_numbers
from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.ik import Scheme, solve_clik
from workbench.ocp.laws import FirstOrder, NullSpace, SecondOrder
from workbench.ocp.resolvers import DLS, QP, Inverse, Pinv, Transpose
from workbench.tasks import ERRORS, TaskSpace

PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])
XY, POSE_YAW = TaskSpace(("x", "y")), TaskSpace(("x", "y", "z", "phi"))
E = {c: ERRORS.index(c) for c in ERRORS}


def overshoot(r, i):
    e = r.errors[:, i]
    return float(np.max(-np.sign(e[0]) * e) / abs(e[0]))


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


def test_variable_dls_with_no_threshold_is_the_fixed_damping(scara, stairway_task):
    task = stairway_task.until(0.5)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1) + [0.01, 0.0, 0.0, 0.0]
    fixed = solve_clik(scara, task, Scheme(resolver=DLS(damping=0.1)), q0)
    zero = solve_clik(scara, task, Scheme(resolver=DLS(damping=0.1, damping_max=0.5, w_threshold=0.0)), q0)
    assert np.isfinite(zero.joints.q).all() and np.array_equal(fixed.joints.q, zero.joints.q)


def test_step_times_are_microseconds_per_step(planar3r, planar_task):
    task = planar_task.until(1.0)
    for resolver in (Pinv(), QP(), QP(solver="casadi:daqp")):
        r = solve_clik(planar3r, task, Scheme(XY, FirstOrder(K=50.0), resolver), PLANAR_Q0)
        assert 0.05 < r.step_us < 5000, (resolver, r.step_us)
