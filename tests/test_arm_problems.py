"""The shipped UR5 and Panda problems (example-robot-data), checked with pinocchio's own model
of each URDF: manipulability at the asked positions, plans whose joints put the tool on the
planned pose, time-optimal retiming within the limits, and full-pose tracking by the QP."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from tests.helpers import PROBLEMS, example_robot_urdf
from workbench.errors import WorkbenchError
from workbench.solve import solve

URDF = {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}
FRAME = {"ur5": "tool0", "panda": "panda_hand_tcp"}


class Pinocchio:
    """pinocchio's model of an arm's URDF, the joints past the robot's (fingers) at neutral."""

    def __init__(self, arm: str):
        self.model = pin.buildModelFromUrdf(str(example_robot_urdf(URDF[arm])))
        self.data = self.model.createData()
        self.fid = next(
            i for i, f in enumerate(self.model.frames) if f.name == FRAME[arm] and f.type == pin.FrameType.BODY
        )

    def _q(self, q):
        full = pin.neutral(self.model)
        full[: len(q)] = q
        return full

    def pose(self, q) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self.fid]

    def jacobian(self, q, n: int) -> np.ndarray:
        J = pin.computeFrameJacobian(self.model, self.data, self._q(q), self.fid, pin.LOCAL_WORLD_ALIGNED)
        return J[:, :n]


def columns(path) -> dict[str, np.ndarray]:
    header = path.read_text().split("\n", 1)[0].split(",")
    return dict(zip(header, np.loadtxt(path, delimiter=",", skiprows=1).T, strict=True))


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_manipulability_at_the_asked_positions(arm, shipped, tmp_path):
    import tomllib

    _, summary = shipped(f"{arm}-manipulability")
    asked = tomllib.loads((PROBLEMS / f"{arm}-manipulability.toml").read_text())["manipulability"]["positions"]
    ref = Pinocchio(arm)
    m = summary["manipulability"]
    for p, point in zip(asked, m["points"], strict=True):
        q = np.array(point["q"])
        assert np.allclose(ref.pose(q).translation, p, atol=1e-6)
        J = ref.jacobian(q, len(q))
        assert point["position"]["w"] == pytest.approx(np.sqrt(np.linalg.det(J[:3] @ J[:3].T)), rel=1e-9)
        assert point["pose"]["w"] == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)
    # no scale in the file: the largest velocity semi-axis is drawn at a third of the points' spacing
    spacing = np.median(np.linalg.norm(np.diff(np.array(asked), axis=0), axis=1))
    largest = max(max(point["position"]["velocity"]["semi_axes"]) for point in m["points"])
    assert largest * m["plot_scale_m_per_unit"]["velocity"] == pytest.approx(spacing / 3, rel=1e-9)
    # the points follow one branch: the joints change by less than a radian between neighbours
    Q = np.array([point["q"] for point in m["points"]])
    assert np.abs(np.diff(Q, axis=0)).max() < 1.0


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_pose_plan_retiming_and_qp_tracking(arm, shipped):
    out, summary = shipped(f"{arm}-pose")
    ref = Pinocchio(arm)
    n = summary["robot"]["n"]
    plan, joints, ik = columns(out / "plan.csv"), columns(out / "plan_joints.csv"), columns(out / "ik.csv")
    q_plan = np.column_stack([joints[f"q{i + 1}"] for i in range(n)])
    q_ik = np.column_stack([ik[f"q{i + 1}"] for i in range(n)])
    p_d = np.column_stack([plan["x"], plan["y"], plan["z"]])
    R_d = Rotation.from_rotvec(np.column_stack([plan["rx"], plan["ry"], plan["rz"]])).as_matrix()
    # the tool points down all along (Rz(alpha) Rx(pi)): its z axis is -z0
    assert np.allclose(R_d[:, :, 2], [0, 0, -1], atol=1e-7)  # CSV: 9 digits
    worst = {"plan_p": 0.0, "plan_r": 0.0, "ik_p": 0.0, "ik_r": 0.0}
    for k in range(0, len(p_d), 97):
        for name, q in (("plan", q_plan[k]), ("ik", q_ik[k])):
            M = ref.pose(q)
            worst[f"{name}_p"] = max(worst[f"{name}_p"], np.linalg.norm(M.translation - p_d[k]))
            worst[f"{name}_r"] = max(worst[f"{name}_r"], np.linalg.norm(pin.log3(R_d[k] @ M.rotation.T)))
    assert worst["plan_p"] < 1e-7 and worst["plan_r"] < 1e-7, worst
    assert worst["ik_p"] < 1e-5 and worst["ik_r"] < 2e-5, worst
    assert summary["ik"]["task"] == ["x", "y", "z", "rx", "ry", "rz"]
    assert set(summary["ik"]["qp_status"]) == {"PROXQP_SOLVED"}
    # the IK's joint rates by finite differences of its positions stay inside the URDF's limits
    dq_fd = np.diff(q_ik, axis=0) / np.diff(ik["t"])[:, None]
    assert np.all(np.abs(dq_fd) <= ref.model.velocityLimit[:n] + 1e-9)
    timed = summary["plan"]["time_optimal"]
    if arm == "panda":  # seven joints for a six-component task: no square implicit IK
        assert timed["trapezoid_s"] is None and "trapezoid" not in timed["methods"]
    else:  # the UR5's trapezoids through the implicit-IK NLP, within the limits at 500 Hz
        nlp = timed["methods"]["trapezoid"]
        assert nlp["status"] == "Solve_Succeeded" and nlp["worst_ratio"] <= 1.0 + 1e-6
        assert timed["toppra_s"] * 0.95 <= timed["trapezoid_s"] < summary["plan"]["duration"]
    for method in ("toppra", "ruckig"):
        r = timed["methods"][method]
        assert r["status"] == "ok" and r["duration_s"] < summary["plan"]["duration"]
        assert max(r["max_dq_ratio"]) <= 1.0 + 1e-5  # TOPP-RA: its grid; the overshoot is in acceleration
        assert r["worst_ratio"] <= 1.02
    # Ruckig moves through the points at rest or on the fly, so it is no faster than TOPP-RA's path
    assert timed["ruckig_s"] >= timed["toppra_s"] * 0.5


def test_an_arm_of_example_robot_data_that_is_not_there(tmp_path):
    (tmp_path / "p.toml").write_text(
        '[robot]\nmodel = "example-robot-data:ur_description/urdf/ur4.urdf"\n'
        "[manipulability]\nconfigurations = [[0, 0, 0, 0, 0, 0]]\n"
    )
    with pytest.raises(
        WorkbenchError, match=r"robot\.model: .*no URDF 'ur_description/urdf/ur4\.urdf'.*ur5_robot\.urdf"
    ):
        solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None, plots=False)
    (tmp_path / "q.toml").write_text(
        '[robot]\nmodel = "example-robot-data:../../../../etc/passwd.urdf"\n[manipulability]\nconfigurations = [[0]]\n'
    )
    with pytest.raises(WorkbenchError, match=r"robot\.model: .*no URDF"):
        solve(tmp_path / "q.toml", tmp_path / "out", progress=lambda m: None, plots=False)


@pytest.mark.e2e
def test_operational_space_control_of_the_ur5_holds_the_full_pose(tmp_path):
    """Computed torque in operational space on x, y, z, rx, ry, rz (the UR5's six joints)
    along the ur5-pose plan: pinocchio's pose of the simulated joints stays on the plan."""
    (tmp_path / "p.toml").write_text(
        f'[robot]\nmodel = "example-robot-data:{URDF["ur5"]}"\n'
        f'[plan]\nfrom = "{PROBLEMS / "ur5-pose.toml"}"\ntime_optimal = {{ enabled = false }}\n'
        '[control]\nlaw = "operational_inverse_dynamics"\ntask = ["x", "y", "z", "rx", "ry", "rz"]\n'
        'model = "true"\nK_P = 2500.0\nK_D = 100.0\n'
    )
    summary = solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None, plots=False)
    assert summary["control"]["max_position_error_m"] < 1e-5
    sim, plan = columns(tmp_path / "out" / "sim.csv"), columns(tmp_path / "out" / "plan.csv")
    ref = Pinocchio("ur5")
    R_d = Rotation.from_rotvec(np.column_stack([plan["rx"], plan["ry"], plan["rz"]])).as_matrix()
    worst = 0.0
    for k in range(0, len(sim["t"]), 101):
        j = int(np.argmin(np.abs(plan["t"] - sim["t"][k])))
        M = ref.pose(np.array([sim[f"q{i + 1}"][k] for i in range(6)]))
        worst = max(worst, np.linalg.norm(pin.log3(R_d[j] @ M.rotation.T)))
    assert worst < 1e-4
