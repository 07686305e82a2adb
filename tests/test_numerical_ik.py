"""Numerical IK of arms without a closed form, checked against pinocchio's forward
kinematics, and what it unblocks: plans, retiming and manipulability points of URDF arms,
points out of reach refused before anything runs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tests.helpers import example_robot_urdf
from workbench import robots
from workbench.errors import UnreachableError, WorkbenchError
from workbench.ocp.numerical_ik import NumericalIK, default_task

UR5 = "ur_description/urdf/ur5_robot.urdf"
PANDA = "panda_description/urdf/panda.urdf"


@pytest.fixture(scope="module")
def panda():
    return robots.load(example_robot_urdf(PANDA))


def pinocchio_pose(path, frame: str, q: np.ndarray) -> np.ndarray:
    """The frame's pose (4, 4) by pinocchio's own model of the file (the fingers at 0)."""
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    q_full = pin.neutral(model)
    q_full[: len(q)] = q
    pin.framesForwardKinematics(model, data, q_full)
    fid = next(i for i, f in enumerate(model.frames) if f.name == frame and f.type == pin.FrameType.BODY)
    return data.oMf[fid].homogeneous


@pytest.mark.parametrize("relative", [UR5, PANDA])
def test_a_pose_of_the_arm_is_reached_and_pinocchio_agrees(relative):
    robot = robots.load(example_robot_urdf(relative))
    ik = NumericalIK(robot)
    assert ik.task == ("x", "y", "z", "rx", "ry", "rz")
    rng = np.random.default_rng(7)
    for _ in range(3):
        q_true = robot.limits.q_min + (robot.limits.q_max - robot.limits.q_min) * rng.uniform(0.2, 0.8, robot.n)
        T = pinocchio_pose(example_robot_urdf(relative), robot.info["ee_frame"], q_true)
        q = ik.point(T[:3, 3], R=T[:3, :3])
        assert np.all(q >= robot.limits.q_min) and np.all(q <= robot.limits.q_max)
        assert np.abs(pinocchio_pose(example_robot_urdf(relative), robot.info["ee_frame"], q) - T).max() < 1e-6


def test_a_path_is_followed_on_the_branch_of_its_seed(panda):
    """A smooth joint motion's poses give back that motion from its own start (the 7th joint
    is redundant: the least-norm steps keep to the seed's branch, within a few mrad)."""
    t = np.linspace(0.0, 1.0, 501)
    q_mid = (panda.limits.q_min + panda.limits.q_max) / 2
    q_true = q_mid + 0.2 * np.sin(2 * np.pi * np.outer(t, np.linspace(0.5, 1.0, 7)))
    T = panda.fk(q_true)
    ik = NumericalIK(panda, q_seed=q_true[0])
    q, ok = ik.solve(T[:, :3, 3], np.zeros(t.size), R=T[:, :3, :3])
    assert ok.all() and np.abs(panda.fk(q) - T).max() < 1e-9
    assert np.abs(q - q_true).max() < 0.2  # the same branch (a redundant arm may drift in its self-motion)


def test_a_point_out_of_reach_says_how_far_it_is():
    robot = robots.load(example_robot_urdf(UR5))
    ik = NumericalIK(robot, default_task(robot).__class__(("x", "y", "z")))
    with pytest.raises(UnreachableError, match=r"\[3, 0, 0.5\] is out of reach: the closest ur5 gets is 2\.\d+") as exc:
        ik.point(np.array([3.0, 0.0, 0.5]), key="points[1]")
    assert exc.value.key == "points[1]"


def test_default_tasks_are_what_the_joints_can_hold(planar3r, panda):
    assert default_task(planar3r).components == ("x", "y", "phi")
    assert default_task(panda).components == ("x", "y", "z", "rx", "ry", "rz")


PLAN = """
[robot]
model = "{urdf}"
[plan]
rate = 200
q0 = [0.3, -1.2, 1.5, -1.9, -1.5, 0.4]
{extra}
[[plan.points]]
t = 0
position = {p0}
angle = {a0}
axis = {v0}
[[plan.points]]
t = 1
position = {p1}
angle = {a0}
axis = {v0}
[[plan.segments]]
kind = "line"
[ik]
task = ["x", "y", "z", "rx", "ry", "rz"]
K = 200
"""


def ur5_plan(tmp_path, p1_offset=(0.1, -0.05, 0.08), extra=""):
    from scipy.spatial.transform import Rotation

    robot = robots.load(example_robot_urdf(UR5))
    T0 = robot.fk(np.array([0.3, -1.2, 1.5, -1.9, -1.5, 0.4]))
    v = Rotation.from_matrix(T0[:3, :3]).as_rotvec()
    text = PLAN.format(
        urdf=example_robot_urdf(UR5),
        p0=T0[:3, 3].tolist(),
        p1=(T0[:3, 3] + np.array(p1_offset)).tolist(),
        a0=float(np.linalg.norm(v)),
        v0=(v / np.linalg.norm(v)).tolist(),
        extra=extra,
    )
    path = tmp_path / "ur5.toml"
    path.write_text(text)
    return robot, path


@pytest.mark.e2e
def test_a_ur5_plan_maps_its_joints_retimes_and_starts_its_ik_there(tmp_path):
    """The plan's joints by the numerical IK on the branch of plan.q0; TOPP-RA keeps the
    limits (ratios <= 1 at its own grid) and so do the NLP's trapezoids; the IK starts from
    the plan's first joints."""
    from workbench.solve import solve

    robot, path = ur5_plan(tmp_path)
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    plan = summary["plan"]
    assert plan["ik"] == {"kind": "numerical", "task": ["x", "y", "z", "rx", "ry", "rz"]}
    joints = np.loadtxt(tmp_path / "out" / "plan_joints.csv", delimiter=",", skiprows=1)
    task = np.loadtxt(tmp_path / "out" / "plan.csv", delimiter=",", skiprows=1)
    assert np.abs(robot.fk(joints[:, 1:7])[:, :3, 3] - task[:, 1:4]).max() < 1e-8
    assert summary["ik"]["q0"] == pytest.approx([0.3, -1.2, 1.5, -1.9, -1.5, 0.4], abs=1e-6)
    assert summary["ik"]["max_position_error_m"] < 1e-4  # first order, K = 200 at 200 Hz
    toppra = plan["time_optimal"]["methods"]["toppra"]
    assert toppra["status"] == "ok" and max(toppra["max_dq_ratio"]) < 1.0 + 1e-6
    nlp = plan["time_optimal"]["methods"]["trapezoid"]  # the implicit-IK NLP (six joints, six components)
    assert nlp["status"] == "Solve_Succeeded" and nlp["worst_ratio"] <= 1.0 + 1e-6


def test_a_point_3_m_from_the_ur5_is_refused_before_any_stage_runs(tmp_path):
    from workbench.solve import solve

    _, path = ur5_plan(tmp_path, p1_offset=(3.0, 0.0, 0.0))
    with pytest.raises(WorkbenchError, match=r"plan.points\[1\] \(point 2\): .* is out of reach: the closest ur5 gets"):
        solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_manipulability_positions_of_a_urdf_arm(tmp_path):
    """Positions (no orientation) through the numerical IK: the ellipsoid's centre is the point."""
    from workbench.solve import solve

    path = tmp_path / "m.toml"
    path.write_text(
        f'[robot]\nmodel = "{example_robot_urdf(UR5)}"\n[manipulability]\npositions = [[0.4, 0.2, 0.3], [0.3, -0.3, 0.5]]\n'
        'tasks = ["position"]\n'
    )
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    points = summary["manipulability"]["points"]
    assert [p["ee_position"] for p in points] == [
        pytest.approx([0.4, 0.2, 0.3], abs=1e-6),
        pytest.approx([0.3, -0.3, 0.5], abs=1e-6),
    ]


def test_a_misspelled_key_is_reported_before_the_error_it_causes(tmp_path):
    from tests.helpers import PROBLEMS
    from workbench.solve import solve

    text = (PROBLEMS / "clik-inverse.toml").read_text()
    path = tmp_path / "p.toml"
    text = text.replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    text = text.replace('resolver = "inverse"', 'resolvr = "qp"').replace(
        'task = ["x", "y", "z", "phi"]', 'task = ["x", "y"]'
    )
    path.write_text(text)  # the default resolver (inverse) needs a square task: the typo is the cause
    with pytest.raises(WorkbenchError, match=r"ik.resolvr: expected a known key \(did you mean 'resolver'\?\)"):
        solve(path, tmp_path / "out", progress=lambda m: None, plots=False)


@pytest.mark.e2e
def test_operational_space_control_of_a_ur5_holds_the_full_orientation(tmp_path):
    """Computed torque in operational space on x, y, z, rx, ry, rz (the UR5 carrying 1 kg
    the model knows): the joints follow the plan's numerical-IK joints, which hold the
    planned orientation, to 1e-5 rad, so position and orientation are tracked."""
    from workbench.solve import solve

    robot, path = ur5_plan(tmp_path)
    text = path.read_text().split("[ik]")[0] + (
        '[control]\nlaw = "operational_inverse_dynamics"\ntask = ["x", "y", "z", "rx", "ry", "rz"]\n'
        'model = "true"\nK_P = 2500.0\nK_D = 100.0\n[control.plant]\npayload = { mass = 1.0 }\n'
    )
    path.write_text(text)
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    c = summary["control"]
    assert c["max_joint_error"] < 1e-5 and c["max_position_error_m"] < 1e-5 and c["payload_kg"] == 1.0
    sim = np.loadtxt(tmp_path / "out" / "sim.csv", delimiter=",", skiprows=1)
    joints = np.loadtxt(tmp_path / "out" / "plan_joints.csv", delimiter=",", skiprows=1)
    R_sim, R_plan = robot.fk(sim[:, 1:7])[:, :3, :3], robot.fk(joints[:, 1:7])[:, :3, :3]
    assert np.abs(R_sim - R_plan).max() < 1e-5
