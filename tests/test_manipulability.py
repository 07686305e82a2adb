"""Manipulability ellipsoids against their definitions (report Section 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.helpers import random_states
from workbench.manipulability import DEFAULT_TASKS, manipulability, task_jacobian


@pytest.mark.parametrize("task", list(DEFAULT_TASKS))
def test_velocity_and_force_semi_axes_are_reciprocal(task, scara):
    """Theorem 1: M_f = M_v^-1, so the force semi-axes are 1 / the velocity ones, same axes."""
    robot = scara
    for q in random_states(robot, 10, seed=1)[0]:
        m = manipulability(robot, q, task)
        assert np.allclose(m.force.semi_axes * m.velocity.semi_axes, 1.0, rtol=1e-12)
        assert np.allclose(m.force.axes, m.velocity.axes)
        # the quadratic forms: v^T (J J^T)^-1 v = 1 on the velocity surface, f^T J J^T f = 1 on the force one
        J = task_jacobian(robot.jacobian(q), task)
        for i in range(J.shape[0]):
            v = m.velocity.semi_axes[i] * m.velocity.axes[:, i]
            f = m.force.semi_axes[i] * m.force.axes[:, i]
            assert math.isclose(v @ np.linalg.solve(J @ J.T, v), 1.0, rel_tol=1e-9)
            assert math.isclose(f @ (J @ J.T) @ f, 1.0, rel_tol=1e-9)


def test_measure_w_is_sqrt_det_and_a1_a2_sin_theta2_for_the_scara(scara):
    robot = scara
    for q in random_states(robot, 10, seed=2)[0]:
        for task in DEFAULT_TASKS:
            J = task_jacobian(robot.jacobian(q), task)
            m = manipulability(robot, q, task)
            assert math.isclose(m.w, math.sqrt(np.linalg.det(J @ J.T)), rel_tol=1e-9)
            assert math.isclose(
                m.ratio,
                np.linalg.svd(J, compute_uv=False).min() / np.linalg.svd(J, compute_uv=False).max(),
                rel_tol=1e-9,
            )
        assert math.isclose(manipulability(robot, q, "planar").w, 0.25 * abs(math.sin(q[1])), rel_tol=1e-9)


@pytest.mark.parametrize("theta2", [0.0, math.pi], ids=["outstretched", "retracted"])
def test_ellipsoids_degenerate_at_the_outstretched_and_retracted_arm(theta2, scara):
    """The velocity ellipse collapses to a segment (no radial velocity), and the force
    ellipse grows without bound along the arm."""
    robot = scara
    q = np.array([0.4, theta2, 0.5, 0.0])
    m = manipulability(robot, q, "planar")
    assert m.singular and m.w <= 1e-12
    assert m.velocity.semi_axes[-1] <= 1e-12 and m.velocity.semi_axes[0] > 0.1
    assert math.isinf(m.force.semi_axes[-1]) and math.isfinite(m.force.semi_axes[0])
    radial = np.array([math.cos(0.4), math.sin(0.4)])
    assert math.isclose(abs(m.velocity.axes[:, -1] @ radial), 1.0, rel_tol=1e-9)
    # in 3D (position task) the velocity ellipsoid becomes a flat ellipse, normal to the arm
    m3 = manipulability(robot, q, "position")
    assert m3.velocity.semi_axes[-1] <= 1e-12 and m3.velocity.semi_axes[1] > 0.1
    if theta2 == math.pi:  # retracted: tangential speed a1 - a2 = 0 from theta1, so only theta2 moves the tip
        assert math.isclose(m.velocity.semi_axes[0], 0.5, rel_tol=1e-12)


def test_dynamic_ellipsoid_agrees_with_its_definition(scara):
    """Semi-axes from the SVD of J B^-1 against (a) the eigenvalues of the quadratic form
    J^-T B^T B J^-1 for the square 4x4 task, and (b) the support function of the image of
    the unit torque sphere, sampled."""
    robot = scara
    rng = np.random.default_rng(3)
    for q in random_states(robot, 5, seed=3)[0]:
        m = manipulability(robot, q, "position_yaw")
        J, B = task_jacobian(robot.jacobian(q), "position_yaw"), robot.mass_matrix(q)
        Jinv = np.linalg.inv(J)
        form = Jinv.T @ B.T @ B @ Jinv
        assert np.allclose(np.sort(1 / np.sqrt(np.linalg.eigvalsh(form))), np.sort(m.dynamic.semi_axes), rtol=1e-9)
        tau = rng.normal(size=(20000, 4))
        tau /= np.linalg.norm(tau, axis=1, keepdims=True)
        acc = np.linalg.solve(B, tau.T).T @ J.T
        for i in range(4):
            reach = np.max(acc @ m.dynamic.axes[:, i])
            assert reach <= m.dynamic.semi_axes[i] * (1 + 1e-12)
            assert reach >= 0.98 * m.dynamic.semi_axes[i]
        assert np.allclose(m.dynamic.center, -J @ np.linalg.solve(B, robot.gravity(q)))


def test_redundant_arm_planar_task(planar3r):
    robot = planar3r
    q = np.array([0.3, 0.9, -0.6])
    m = manipulability(robot, q, "planar")
    assert m.velocity.semi_axes.shape == (2,) and not m.singular
    J = task_jacobian(robot.jacobian(q), "planar")
    assert np.allclose(np.sort(m.velocity.semi_axes**2), np.sort(np.linalg.eigvalsh(J @ J.T)))


# --- the stage: a problem file in, a summary and a CSV out ------------------------------------


def solve_text(tmp_path, text):
    from workbench.solve import solve

    path = tmp_path / "p.toml"
    path.write_text(text)
    return solve(path, tmp_path / "out", progress=lambda m: None, plots=False), tmp_path / "out"


@pytest.mark.e2e
def test_configurations_of_a_urdf_arm_give_the_measures_recomputed_here(tmp_path, planar3r):
    from tests.helpers import PLANAR3R_URDF

    Q = np.array([[0.1, 0.8, -0.5], [0.4, 1.5, 0.7]])
    summary, out = solve_text(
        tmp_path,
        f'[robot]\nmodel = "{PLANAR3R_URDF}"\n[manipulability]\nconfigurations = {Q.tolist()}\n'
        'tasks = ["planar", "position"]\n',
    )
    m = summary["manipulability"]
    assert m["tasks"] == ["planar", "position"] and m["task_rows"] == {"planar": [0, 1], "position": [0, 1, 2]}
    header = (out / "manipulability.csv").read_text().splitlines()[0].split(",")
    assert header == ["task_index", "point", "x", "y", "z", "w", "sigma_ratio", "sigma_max", "sigma_min"]
    csv = np.loadtxt(out / "manipulability.csv", delimiter=",", skiprows=1)
    for k, q in enumerate(Q):
        J = planar3r.jacobian(q)[:2]
        s = np.linalg.svd(J, compute_uv=False)
        point = m["points"][k]
        assert point["q"] == pytest.approx(q.tolist()) and point["ee_position"] == pytest.approx(
            planar3r.fk(q)[:3, 3].tolist()
        )
        planar = point["planar"]
        assert planar["w"] == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-12)
        assert planar["sigma_ratio"] == pytest.approx(s[1] / s[0], rel=1e-12) and not planar["singular"]
        assert planar["velocity"]["semi_axes"] == pytest.approx(s.tolist(), rel=1e-12)
        assert planar["force"]["semi_axes"] == pytest.approx((1 / s).tolist(), rel=1e-12)
        axes = np.array(planar["velocity"]["axes"])  # unit directions, one per row: J J^T a = s^2 a
        for a, sv in zip(axes, s, strict=True):
            assert np.allclose(J @ J.T @ a, sv**2 * a, atol=1e-10) and np.linalg.norm(a) == pytest.approx(1.0)
        B, g = planar3r.mass_matrix(q), planar3r.gravity(q)
        assert planar["dynamic"]["center"] == pytest.approx((-J @ np.linalg.solve(B, g)).tolist(), abs=1e-12)
        assert np.allclose(csv[k], [0, k, *planar3r.fk(q)[:3, 3], planar["w"], s[1] / s[0], s[0], s[1]], atol=1e-9)
        s3 = np.linalg.svd(planar3r.jacobian(q)[:3], compute_uv=False)  # z cannot move: singular
        assert np.allclose(csv[len(Q) + k], [1, k, *planar3r.fk(q)[:3, 3], 0.0, 0.0, s3[0], 0.0], atol=1e-9)
        assert point["position"]["singular"] and point["position"]["force"]["semi_axes"][-1] is None


@pytest.mark.e2e
def test_positions_take_the_elbow_up_and_no_yaw_by_default(tmp_path, scara):
    summary, _ = solve_text(tmp_path, "[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n")
    q = np.array(summary["manipulability"]["points"][0]["q"])
    T = scara.fk(q)
    assert q[1] > 0 and np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(0.0, abs=1e-12)
    assert summary["manipulability"]["tasks"] == ["planar", "position", "position_yaw"]


@pytest.mark.e2e
def test_positions_with_the_elbow_down_and_a_yaw(tmp_path, scara):
    summary, _ = solve_text(
        tmp_path,
        '[manipulability]\npositions = [[0.7, 0.1, 0.5]]\nelbow = "down"\nyaw = 0.4\ntasks = ["position_yaw"]\n',
    )
    point = summary["manipulability"]["points"][0]
    q = np.array(point["q"])
    T = scara.fk(q)
    assert q[1] < 0 and np.allclose(T[:3, 3], [0.7, 0.1, 0.5], atol=1e-12)
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(0.4, abs=1e-12)
    assert summary["manipulability"]["task_rows"] == {"position_yaw": [0, 1, 2, 5]}
    assert point["position_yaw"]["w"] == pytest.approx(0.25 * abs(np.sin(q[1])), rel=1e-9)


@pytest.mark.parametrize(
    "table, message",
    [
        (
            "positions = [[0.7, 0.1, 0.5]]\nconfigurations = [[0, 1, 0.5, 0]]",
            "manipulability.positions: expected exactly one of",
        ),
        ("tasks = ['planar']", "manipulability.positions: expected exactly one of"),
        ("positions = [[0.7, 0.1, 0.5]]\nelbow = 'sideways'", "manipulability.elbow: expected one of 'up', 'down'"),
        ("configurations = [[0, 1, 0.5]]", "manipulability.configurations[0]: expected a list of 4 numbers"),
        (
            "positions = [[0.7, 0.1, 0.5]]\nscale = { velocity = 0 }",
            "manipulability.scale.velocity: expected a number > 0",
        ),
        ("positions = [[0.7, 0.1, 0.5]]\nclip = -1", "manipulability.clip: expected a number > 0"),
        ("positions = [[0.7, 0.1, 0.5]]\nscale = { speed = 1 }", "manipulability.scale.speed: expected a known key"),
        ("positions = [[0.7, 0.1, 0.5]]\nq0 = [0, 1, 0.5, 0]", "manipulability.q0: expected no q0 for scara"),
    ],
)
def test_bad_manipulability_tables_name_their_key(table, message, tmp_path):
    from workbench.errors import WorkbenchError

    with pytest.raises(WorkbenchError, match=message.replace("[", r"\[").replace("]", r"\]")):
        solve_text(tmp_path, f"[manipulability]\n{table}\n")


@pytest.mark.e2e
def test_positions_of_an_arm_without_a_closed_form_go_through_its_numerical_ik(tmp_path, planar3r):
    from tests.helpers import PLANAR3R_URDF
    from workbench.errors import WorkbenchError

    summary, _ = solve_text(
        tmp_path,
        f'[robot]\nmodel = "{PLANAR3R_URDF}"\n[manipulability]\npositions = [[0.5, 0.1, 0]]\ntasks = ["planar"]\n',
    )
    point = summary["manipulability"]["points"][0]
    assert point["ee_position"] == pytest.approx([0.5, 0.1, 0.0], abs=1e-6)
    assert planar3r.fk(np.array(point["q"]))[:3, 3] == pytest.approx([0.5, 0.1, 0.0], abs=1e-6)
    (tmp_path / "b").mkdir()
    with pytest.raises(WorkbenchError, match=r"manipulability.positions\[0\]: \[1.5, 0.1, 0\] is out of reach"):
        solve_text(
            tmp_path / "b", f'[robot]\nmodel = "{PLANAR3R_URDF}"\n[manipulability]\npositions = [[1.5, 0.1, 0]]\n'
        )
