"""The task vocabulary against scipy, finite differences and its own definitions."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.errors import WorkbenchError
from workbench.tasks import ERRORS, REFERENCE, ROWS, Layout, TaskSpace, rotation_error, so3_log, task_state, wrap, yaw


def log_function():
    R = ca.SX.sym("R", 3, 3)
    v = so3_log(R)
    return ca.Function("log", [R], [v, ca.jacobian(v, ca.vec(R))])


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 1.3e-3, 1.5e-3, 0.1, 1.0, 2.5, np.pi - 1e-3])
def test_the_rotation_vector_is_scipys_at_every_angle_and_its_derivative_is_finite(angle):
    f = log_function()
    rng = np.random.default_rng(1)
    for _ in range(5):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(angle * axis).as_matrix()
        v, dv = (np.array(x) for x in f(R))
        assert np.allclose(v.ravel(), angle * axis, atol=1e-12 + 1e-9 * angle), angle
        assert np.isfinite(dv).all()
    assert np.allclose(rotation_error(R[None], np.eye(3)[None])[0], angle * axis, atol=1e-9)


def test_the_derivative_at_the_identity_is_half_the_skew_part():
    """d log(R) at R = I along R = I + S(w) h is w: the Jacobian maps vec(S(w)) to w."""
    _, dv = (np.array(x) for x in log_function()(np.eye(3)))
    w = np.array([0.3, -0.2, 0.5])
    S = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    assert np.allclose(dv @ S.T.ravel(), w, atol=1e-12)  # ca.vec is column-major: S.T.ravel()


def test_wrap_and_yaw_on_numbers_and_symbols():
    a = np.array([-7.0, -np.pi + 0.1, 0.0, 3.5, 10.0])
    assert np.allclose(wrap(a), np.angle(np.exp(1j * a)), atol=1e-15)
    x = ca.SX.sym("x")
    assert float(ca.Function("w", [x], [wrap(x)])(3.5)) == pytest.approx(3.5 - 2 * np.pi)
    R = Rotation.from_euler("z", 2.0).as_matrix()
    assert yaw(R) == pytest.approx(2.0) and yaw(np.stack([R, R.T])) == pytest.approx([2.0, -2.0])
    Rs = ca.SX.sym("R", 3, 3)
    assert float(ca.Function("y", [Rs], [yaw(Rs)])(R)) == pytest.approx(2.0)


def test_a_layout_splits_and_packs_named_slices():
    L = Layout(a=2, b=1, c=3)
    assert L.size == 6 and L["b"] == slice(2, 3) and L["c"] == slice(3, 6)
    X = L.pack(a=np.ones((4, 2)), b=np.full(4, 2.0), c=np.zeros((4, 3)))
    assert X.shape == (4, 6) and X.flags.c_contiguous and X[:, 2].tolist() == [2.0] * 4
    parts = L.split(X)
    assert parts["a"].shape == (4, 2) and parts["c"].shape == (4, 3)
    s = L.split(ca.SX.sym("v", 6))
    assert s["c"].shape == (3, 1) and str(s["b"]) == "v_2"
    with pytest.raises(ValueError, match="pack needs exactly"):
        L.pack(a=np.ones((4, 2)), b=np.ones(4))
    assert REFERENCE.size == 27 and REFERENCE["R"] == slice(9, 18)


def test_the_named_tasks_and_their_rows():
    assert TaskSpace.named("pose").rows == [0, 1, 2, 3, 4, 5]
    assert TaskSpace.named("position_yaw").rows == [0, 1, 2, 5] and TaskSpace.named("planar").m == 2
    space = TaskSpace(("rz", "x"))
    assert space.index == [ERRORS.index("rz"), 0] and space.has_rotation and space.has_position
    assert not TaskSpace(("phi",)).has_rotation and not TaskSpace(("phi",)).has_position
    J = np.arange(6 * 3).reshape(6, 3)
    assert np.array_equal(space.jacobian(J), J[[5, 0]]) and np.array_equal(space.jacobian(J[None])[0], J[[5, 0]])
    assert set(ROWS) == set(ERRORS)
    for bad in ((), ("x", "x"), ("x", "yaw")):
        with pytest.raises(WorkbenchError, match="distinct components") as exc:
            TaskSpace(bad)
        assert exc.value.key == "task"


def test_the_task_state_of_a_6_joint_arm_against_finite_differences(ur5):
    """J, errors, de and dJ dq of the pose task from task_state, against numbers computed here."""
    space = TaskSpace.named("pose")
    q, dq = ca.SX.sym("q", 6), ca.SX.sym("dq", 6)
    ref = ca.SX.sym("u", REFERENCE.size)
    s = task_state(ur5, space, q, dq, REFERENCE.split(ref))
    f = ca.Function("s", [q, dq, ref], [s.J, s.e, s.de, s.Jdot_dq, s.w, s.errors])
    q0 = np.array([0.3, -1.2, 1.5, -1.9, -1.5, 0.4])
    dq0 = np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.4])
    T0 = ur5.fk(q0)
    R_d = Rotation.from_rotvec([0.05, -0.02, 0.03]).as_matrix() @ T0[:3, :3]
    row = np.zeros(REFERENCE.size)
    row[REFERENCE["p"]] = T0[:3, 3] + [0.01, 0.0, -0.02]
    row[REFERENCE["dp"]] = [0.1, 0.2, 0.3]
    row[REFERENCE["R"]] = R_d.T.ravel()  # column-major
    row[REFERENCE["omega"]] = [0.4, 0.5, 0.6]
    J, e, de, jdq, w, errors = (np.array(v).ravel() if i else np.array(v) for i, v in enumerate(f(q0, dq0, row)))
    Jg = ur5.jacobian(q0)
    assert np.allclose(J, Jg, atol=1e-12)
    assert np.allclose(e[:3], [0.01, 0.0, -0.02], atol=1e-12) and np.allclose(e[3:], [0.05, -0.02, 0.03], atol=1e-12)
    assert np.allclose(de, np.r_[0.1, 0.2, 0.3, 0.4, 0.5, 0.6] - Jg @ dq0, atol=1e-12)
    h = 1e-6
    fd = (ur5.jacobian(q0 + h * dq0) - ur5.jacobian(q0 - h * dq0)) / (2 * h) @ dq0
    assert np.allclose(jdq, fd, atol=1e-7)
    assert w[0] == pytest.approx(abs(np.linalg.det(Jg)), rel=1e-9)
    assert errors[ERRORS.index("phi")] == pytest.approx(np.angle(np.exp(1j * (0.0 - yaw(T0[:3, :3])))), abs=1e-12)
