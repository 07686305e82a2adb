"""The IK problem files end to end: summaries recomputed from the CSV series, bad input refused."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.helpers import PROBLEMS, needs_compiler
from workbench.cli import main


def solved(tmp_path_factory, name: str, plots: bool = False, text: str | None = None):
    out = tmp_path_factory.mktemp("ik") / name
    path = PROBLEMS / f"{name}.toml"
    if text is not None:
        path = out.parent / f"{name}.toml"
        path.write_text(text)
    argv = ["solve", str(path), "--out", str(out)] + ([] if plots else ["--no-plots"])
    assert main(argv) == 0
    return out, json.loads((out / "summary.json").read_text())


def read_csv(path):
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, i] for i, name in enumerate(header)}, header


@pytest.fixture(scope="module")
def clik_inverse(shipped):
    return shipped("clik-inverse", plots=True)


def test_summary_errors_equal_the_errors_recomputed_from_ik_csv(clik_inverse, scara):
    out, summary = clik_inverse
    s = summary["ik"]
    ik, header = read_csv(out / "ik.csv")
    plan, _ = read_csv(out / "plan.csv")
    assert header == [
        "t",
        *(f"{k}{i}" for k in ("q", "dq", "ddq") for i in range(1, 5)),
        "ex",
        "ey",
        "ez",
        "ephi",
        "erx",
        "ery",
        "erz",
        "w",
    ]
    assert np.array_equal(ik["t"], plan["t"])
    q = np.column_stack([ik[f"q{i}"] for i in range(1, 5)])
    T = scara.fk(q)
    e = np.column_stack([plan[c] for c in "xyz"]) - T[:, :3, 3]
    assert np.allclose(e, np.column_stack([ik["ex"], ik["ey"], ik["ez"]]), atol=2e-8)
    norm = np.linalg.norm(e, axis=1)
    assert norm.max() == pytest.approx(s["max_position_error_m"], abs=2e-8)
    assert np.sqrt(np.mean(norm**2)) == pytest.approx(s["rms_position_error_m"], abs=2e-8)
    assert norm[-1] == pytest.approx(s["final_position_error_m"], abs=2e-8)
    # the window starts 1 s after the first sample, not earlier or later
    assert norm[ik["t"] >= 1.0].max() == pytest.approx(s["max_position_error_after_1s_m"], abs=2e-8)
    # orientation: the yaw error from the joints, wrapped, and its largest magnitude
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    e_phi = np.angle(np.exp(1j * (plan["phi"] - yaw)))
    assert np.allclose(e_phi, ik["ephi"], atol=5e-8)  # 9 digits of q (up to 6 rad) in the CSV
    assert np.abs(e_phi).max() == pytest.approx(s["max_orientation_error_rad"], abs=2e-8)
    assert np.allclose(np.abs(ik["erz"]), np.abs(e_phi), atol=5e-8)  # a rotation about z0
    # w of the 4x4 task, and sigma_min/sigma_max from an SVD of the task Jacobian
    assert np.allclose(ik["w"], 0.25 * np.abs(np.sin(ik["q2"])), atol=2e-8)
    assert s["min_w"] == pytest.approx(ik["w"].min(), abs=2e-8)
    J = scara.jacobian(q)[:, [0, 1, 2, 5], :]
    sv = np.linalg.svd(J, compute_uv=False)
    assert s["min_sigma_ratio"] == pytest.approx((sv[:, -1] / sv[:, 0]).min(), rel=1e-9)
    dq = np.column_stack([ik[f"dq{i}"] for i in range(1, 5)])
    assert np.allclose(s["max_joint_rate"], np.abs(dq).max(axis=0), rtol=1e-8)
    assert s["joint_limit_excess"] == [0.0] * 4 and s["qp_status"] == {}
    tra = s["compare"]["first_order/transpose"]
    assert tra["max_position_error_after_1s_m"] > 100 * s["max_position_error_after_1s_m"]
    assert set(summary["timings_s"]) >= {"plan", "ik", "write", "total"}
    assert sorted(p.name for p in out.iterdir()) == summary["files"]
    for png in ("ik_errors.png", "ik_joints.png", "ik_manipulability.png", "ik_path_3d.png"):
        assert (out / png).stat().st_size > 10_000


def test_metrics_of_a_synthetic_run_are_the_closed_forms(scara):
    """A joint path whose position error is exp(-t) along x and whose yaw error is 0.1 sin t:
    the metrics are the closed forms of those, window from 1 s included."""
    from workbench.ocp.ik import IKResult, Scheme
    from workbench.ocp.resolvers import Pinv
    from workbench.stages.ik import ik_metrics
    from workbench.stages.runs import IKRun as Run
    from workbench.tasks import TaskSpace
    from workbench.trajectory import JointTrajectory, TaskTrajectory

    t = np.linspace(0.0, 3.0, 3001)
    q = np.column_stack([0.2 + 0.1 * t, 1.0 + 0.05 * t, 0.3 + 0 * t, -0.4 + 0 * t])
    T = scara.fk(q)
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    p = T[:, :3, 3] + np.column_stack([np.exp(-t), 0 * t, 0 * t])
    phi = yaw + 0.1 * np.sin(t)
    z = np.zeros_like(p)
    Rz = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]] for a in phi])
    task = TaskTrajectory(t=t, p=p, dp=z, ddp=z, R=Rz, omega=z, domega=z, phi=phi, dphi=0 * t, ddphi=0 * t)
    dq = np.gradient(q, t, axis=0)
    joints = JointTrajectory(t=t, q=q, dq=dq, ddq=0 * q)
    result = IKResult(Scheme(), joints, np.zeros((t.size, 7)), 0.25 * np.abs(np.sin(q[:, 1])), 1.0, {})
    limits = replace(scara.limits, q_max=np.array([0.4, 3.0, 1.0, 3.0]), q_min=np.array([-3.0, 1.02, 0.0, -3.0]))
    m = ik_metrics(scara, Run("synthetic", Scheme()), result, limits, task)
    assert set(m) == {
        "method", "law", "resolver", "task", "n_steps", "max_position_error_m", "rms_position_error_m",
        "max_position_error_after_1s_m", "final_position_error_m", "max_orientation_error_rad",
        "orientation_controlled", "min_w", "min_sigma_ratio", "max_joint_rate", "joint_limit_excess", "qp_status",
        "step_us", "solve_s", "compiled", "gain_K",
    }  # fmt: skip
    assert m["compiled"] is False  # the result says it ran interpreted
    assert (m["method"], m["law"], m["resolver"], m["task"]) == (
        "synthetic",
        "first_order",
        "inverse",
        ["x", "y", "z", "phi"],
    )
    assert m["orientation_controlled"] and m["n_steps"] == 3001
    assert m["max_position_error_m"] == pytest.approx(1.0, abs=1e-12)
    assert m["max_position_error_after_1s_m"] == pytest.approx(np.exp(-1.0), abs=1e-12)
    assert m["final_position_error_m"] == pytest.approx(np.exp(-3.0), abs=1e-12)
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt(np.mean(np.exp(-2 * t))), abs=1e-12)
    assert m["max_orientation_error_rad"] == pytest.approx(0.1, abs=1e-6)
    assert m["min_w"] == pytest.approx(0.25 * np.sin(1.0), abs=1e-12)
    assert m["joint_limit_excess"] == pytest.approx([0.1, 0.02, 0.0, 0.0], abs=1e-12)
    assert m["max_joint_rate"] == pytest.approx([0.1, 0.05, 0.0, 0.0], abs=1e-9)
    assert m["gain_K"] == 50.0 and m["solve_s"] == pytest.approx(3001e-6)
    J = scara.jacobian(q)[:, [0, 1, 2, 5], :]
    sv = np.linalg.svd(J, compute_uv=False)
    assert m["min_sigma_ratio"] == pytest.approx((sv[:, -1] / sv[:, 0]).min(), rel=1e-12)
    # a planar task leaves z out of the position error, and the yaw out of the controlled ones
    p[:, 2] += 0.5
    task = replace(task, p=p)
    xy = ik_metrics(scara, Run("xy", Scheme(TaskSpace(("x", "y")), resolver=Pinv())), result, limits, task)
    assert xy["max_position_error_m"] == pytest.approx(1.0, abs=1e-12) and not xy["orientation_controlled"]
    assert xy["resolver"] == "pinv" and xy["task"] == ["x", "y"]
    rz = ik_metrics(scara, Run("rz", Scheme(TaskSpace(("x", "y", "z", "rz")), resolver=Pinv())), result, limits, task)
    assert rz["orientation_controlled"] and rz["max_position_error_m"] == pytest.approx(np.hypot(1.0, 0.5))
    assert rz["max_orientation_error_rad"] == pytest.approx(0.1, abs=1e-6)


@pytest.mark.e2e
def test_joint_limit_excess_is_how_far_the_closed_form_leaves_the_range(tmp_path_factory):
    text = (PROBLEMS / "qp-limits.toml").read_text()
    text = text.replace('resolver = "qp"', 'resolver = "pinv"', 1).replace('[[ik.compare]]\nresolver = "pinv"', "")
    text = text.replace('from = "planar3r-path.toml"', f'from = "{PROBLEMS / "planar3r-path.toml"}"')
    text = text.replace('qp = { mode = "equality", position_gain = 0.5, solver = "proxsuite" }\n', "")
    out, summary = solved(tmp_path_factory, "pinv-over", text=text)
    ik, _ = read_csv(out / "ik.csv")
    excess = summary["ik"]["joint_limit_excess"]
    assert excess[2] == pytest.approx(ik["q3"].max() - 1.1, abs=2e-8) and excess[2] > 0.2
    assert excess[0] == excess[1] == 0.0


def test_max_orientation_error_of_a_position_task_is_the_largest_yaw_error(shipped, scara):
    """A task without phi leaves the yaw free: its error is reported, the largest one."""
    out, summary = shipped("redundancy-manipulability")
    ik, _ = read_csv(out / "ik.csv")
    plan, _ = read_csv(out / "plan.csv")
    T = scara.fk(np.column_stack([ik[f"q{i}"] for i in range(1, 5)]))
    e = np.angle(np.exp(1j * (plan["phi"] - np.arctan2(T[:, 1, 0], T[:, 0, 0]))))
    s = summary["ik"]
    assert not s["orientation_controlled"] and s["task"] == ["x", "y", "z"]
    assert s["max_orientation_error_rad"] == pytest.approx(np.abs(e).max(), abs=2e-8) and np.abs(e).max() > 0.05


def test_the_offline_nlp_summary_of_its_own_samples(shipped):
    out, summary = shipped("ik-offline")
    s = summary["ik"]
    assert s["resolver"] == "offline" and s["n_steps"] == 3001  # every 10th of 30,001 samples
    assert s["max_position_error_m"] < 1e-9
    online = s["compare"]["online CLIK (inverse, K = 50)"]
    assert online["n_steps"] == 30001 and online["max_position_error_m"] > 0.01


EXPECTED = {  # problem: (largest position error after 1 s [m] at most, at least)
    "clik-inverse": (1e-5, 1e-7),
    "clik-transpose": (0.1, 0.01),
    "clik-gain-too-large": (0.01, 1e-4),
    "clik2-overshoot": (1e-3, 1e-6),
    "clik2-critical": (1e-3, 1e-7),
    "redundancy-manipulability": (1e-5, 1e-7),
    "redundancy-planar3r": (1e-5, 1e-8),
    "qp-limits": (1e-5, 1e-8),
    "dls-singularity": (5e-3, 2e-4),
}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_shipped_ik_problems_track_to_their_expected_magnitude(name, shipped):
    _, summary = shipped(name)
    hi, lo = EXPECTED[name]
    assert lo < summary["ik"]["max_position_error_after_1s_m"] < hi


@pytest.mark.e2e
def test_the_pose_task_of_a_6_joint_urdf_arm_from_a_problem_file(tmp_path_factory, ur5):
    """A problem file on the UR5: plan with a tilted rotation axis, IK with x..rz; the summary's
    orientation error is the angle of R_d R^T recomputed with scipy from the joints."""
    from tests.helpers import example_robot_urdf

    q0 = np.array([0.3, -1.2, 1.5, -1.9, -1.5, 0.4])
    T0 = ur5.fk(q0)
    v0 = Rotation.from_matrix(T0[:3, :3]).as_rotvec()
    v1 = (Rotation.from_rotvec([0.2, -0.3, 0.4]) * Rotation.from_matrix(T0[:3, :3])).as_rotvec()
    p0, p1 = T0[:3, 3], T0[:3, 3] + [0.1, -0.05, 0.08]
    text = f"""
[robot]
model = "{example_robot_urdf("ur_description/urdf/ur5_robot.urdf")}"
ee_frame = "tool0"
[plan]
time_optimal = {{ enabled = false }}
[[plan.points]]
t = 0
position = {p0.tolist()}
angle = {np.linalg.norm(v0)}
axis = {v0.tolist()}
[[plan.points]]
t = 2
position = {p1.tolist()}
angle = {np.linalg.norm(v1)}
axis = {v1.tolist()}
[[plan.segments]]
kind = "line"
[ik]
task = ["x", "y", "z", "rx", "ry", "rz"]
K = 500
q0 = {q0.tolist()}
"""
    out, summary = solved(tmp_path_factory, "ur5-pose", text=text)
    s = summary["ik"]
    assert s["orientation_controlled"] and s["max_position_error_m"] < 1e-6
    ik, _ = read_csv(out / "ik.csv")
    q = np.column_stack([ik[f"q{i}"] for i in range(1, 7)])
    R = ur5.fk(q)[:, :3, :3]
    from workbench.ocp.planner import PathPoint, SegmentSpec, build_path

    task = build_path(
        [
            PathPoint(0.0, p0, angle=float(np.linalg.norm(v0)), axis=v0),
            PathPoint(2.0, p1, angle=float(np.linalg.norm(v1)), axis=v1),
        ],
        [SegmentSpec("line")],
    ).sample(1000.0)
    angle = np.linalg.norm((Rotation.from_matrix(task.R) * Rotation.from_matrix(R).inv()).as_rotvec(), axis=1)
    assert s["max_orientation_error_rad"] == pytest.approx(angle.max(), abs=1e-8) and angle.max() < 1e-6


IK_BAD = {
    "unknown-law": (
        ('law = "first_order"', 'law = "zeroth_order"'),
        "ik.law: expected one of 'first_order', 'second_order'",
    ),
    "unknown-resolver": (('resolver = "inverse"', 'resolver = "oracle"'), "ik.resolver: expected one of"),
    "bad-gain-sign": (("K = 50.0 ", "K = -50.0 "), "ik.K: expected a number > 0"),
    "bad-gain-shape": (("K = 50.0 ", "K = [50, 50] "), "ik.K: expected a list of 4 numbers"),
    "unknown-task": (
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "y", "yaw"]'),
        "ik.task[2]: expected one of 'x', 'y', 'z', 'phi', 'rx', 'ry', 'rz'",
    ),
    "mixed-orientation": (
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "y", "phi", "rz"]'),
        "ik.task: expected either 'phi'",
    ),
    "non-square-inverse": (
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "y", "z"]'),
        "ik.resolver: 'inverse' needs as many task components as joints",
    ),
    "options-of-another-resolver": (
        ("K = 50.0 ", "K = 50.0\ndls = { damping = 0.1 } "),
        "ik.dls: expected no dls options unless resolver = 'dls'",
    ),
}


def write_variant(tmp_path, base: str, replacements: dict[str, str]) -> str:
    text = (PROBLEMS / base).read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    for ref in ("stairway.toml", "planar3r-path.toml"):
        text = text.replace(f'from = "{ref}"', f'from = "{PROBLEMS / ref}"')
    path = tmp_path / "p.toml"
    path.write_text(text)
    return str(path)


def one_error_line(argv, capsys) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("case", list(IK_BAD))
def test_bad_ik_input_gives_one_line_and_exit_2(case, tmp_path, capsys):
    (old, new), message = IK_BAD[case]
    path = write_variant(tmp_path, "clik-inverse.toml", {old: new})
    line = one_error_line(["solve", path, "--out", str(tmp_path / "out")], capsys)
    assert message in line and path in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "base, replacements, message",
    [
        (
            "clik-inverse.toml",
            {'resolver = "transpose"': 'resolver = "transpose"\nlabel = "first_order/inverse"'},
            "ik.compare[0].label: expected a label that no other run has",
        ),
        (
            "qp-limits.toml",
            {'solver = "proxsuite"': 'solver = "casadi:nosuch"'},
            "ik.qp.solver: expected 'proxsuite', 'casadi:<conic plugin>' or an installed qpsolvers backend",
        ),
        (
            "qp-limits.toml",
            {
                "q_min = [-3.0, -2.8, -2.8]": "q_min = [-3.0, -0.1, -2.8]",
                "q_max = [3.0, 2.8, 1.1]": "q_max = [3.0, 0.1, 1.1]",
            },
            "ik.q0: joint q2 starts at 0.78, outside ik.limits [-0.1, 0.1]",
        ),
        (
            "redundancy-planar3r.toml",
            {'task = ["x", "y"]': 'task = ["x", "y", "z"]'},
            "ik.task: planar3r cannot move its end effector along 'z'",
        ),
        ("ik-offline.toml", {"stride = 10": "stride = 100000"}, "ik.offline.stride: 100000 leaves fewer than 3"),
        pytest.param(
            "qp-limits.toml",
            {
                "limits = { q_min = [-3.0, -2.8, -2.8], q_max = [3.0, 2.8, 1.1] }": "limits = { dq_max = [0.3, 0.3, 0.3] }"
            },
            "ik: solver failed (PROXQP_PRIMAL_INFEASIBLE); the QP is infeasible at t = ",
            marks=pytest.mark.e2e,  # the IK stage runs
        ),
    ],
)
def test_ik_setups_that_cannot_run_are_refused_before_any_output(base, replacements, message, tmp_path, capsys):
    path = write_variant(tmp_path, base, replacements)
    line = one_error_line(["solve", path, "--out", str(tmp_path / "out")], capsys)
    assert message in line and path in line, line
    assert not (tmp_path / "out").exists()


def test_a_comparison_inherits_the_options_of_its_resolver_and_overrides_what_it_sets(scara):
    from workbench.ocp.resolvers import DLS, QP, Inverse
    from workbench.problem import Table
    from workbench.stages.ik import read_run

    main_table = Table(
        {"resolver": "dls", "K": 20.0, "dls": {"damping": 0.01, "damping_max": 0.1, "w_threshold": 0.02}},
        "p.toml",
        "ik",
    )
    main = read_run(main_table, scara)
    assert main.scheme.resolver == DLS(damping=0.01, damping_max=0.1, w_threshold=0.02)
    same = read_run(Table({"dls": {"damping_max": 0.3}}, "p.toml", "ik.compare[0]"), scara, main)
    assert same.scheme.resolver == DLS(damping=0.01, damping_max=0.3, w_threshold=0.02)
    assert np.allclose(same.scheme.law.K, 20.0)
    other = read_run(Table({"resolver": "inverse"}, "p.toml", "ik.compare[1]"), scara, main)
    assert other.scheme.resolver == Inverse()
    qp = read_run(Table({"resolver": "qp", "qp": {"mode": "weighted"}}, "p.toml", "ik.compare[2]"), scara, main)
    assert qp.scheme.resolver == QP(mode="weighted")


@pytest.mark.parametrize(
    "options, message",
    [
        ({"damping": -0.1}, "ik.dls.damping: expected a number >= 0"),
        ({"damping_max": -1}, "ik.dls.damping_max: expected a number >= 0"),
        ({"w_threshold": -1}, "ik.dls.w_threshold: expected a number >= 0"),
        ({"lambda": 1}, "ik.dls.lambda: expected a known key"),
    ],
)
def test_bad_dls_options_name_their_key(options, message, scara):
    from workbench.errors import WorkbenchError
    from workbench.problem import Table
    from workbench.stages.ik import read_run

    with pytest.raises(WorkbenchError, match=message.replace(".", r"\.")) as exc:
        read_run(Table({"resolver": "dls", "dls": options}, "p.toml", "ik"), scara)
    assert exc.value.file == "p.toml"


def test_the_start_is_the_closed_form_ik_of_the_first_sample_plus_the_offset(shipped, scara):
    out, summary = shipped("clik-inverse")
    q0 = np.array(summary["ik"]["q0"])
    offset = np.array([0.05, -0.05, 0.02, 0.1])  # q0_offset of clik-inverse.toml
    plan, _ = read_csv(out / "plan.csv")
    T = scara.fk(q0 - offset)
    assert np.allclose(T[:3, 3], [plan["x"][0], plan["y"][0], plan["z"][0]], atol=2e-8)
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(plan["phi"][0], abs=1e-9) and q0[1] - offset[1] > 0
    ik, _ = read_csv(out / "ik.csv")
    assert np.allclose([ik[f"q{i}"][0] for i in range(1, 5)], q0, atol=1e-9)


def test_a_given_start_plus_its_offset_and_the_options_in_the_summary(shipped):
    _, summary = shipped("qp-limits")
    s = summary["ik"]
    assert s["q0"] == pytest.approx([-0.32, 0.78, 0.90])  # q0 of qp-limits.toml, no offset
    assert (
        s["k0"] == 5.0 and s["resolver_options"]["position_gain"] == 0.5 and s["resolver_options"]["mode"] == "equality"
    )
    assert set(s["compare"]) == {"first_order/pinv"} and "k0" in s["compare"]["first_order/pinv"]
    assert "resolver_options" not in s["compare"]["first_order/pinv"]
    _, dls = shipped("dls-singularity")
    assert dls["ik"]["resolver_options"] == {"damping": 0.0, "damping_max": 0.1, "w_threshold": 0.02}
    _, off = shipped("ik-offline")
    assert off["ik"]["resolver_options"] == {"stride": 10, "smoothness": 1e-10, "max_iter": 200}


@pytest.mark.e2e
def test_an_offset_adds_to_a_given_start(tmp_path_factory):
    text = (PROBLEMS / "qp-limits.toml").read_text()
    text = text.replace('from = "planar3r-path.toml"', f'from = "{PROBLEMS / "planar3r-path.toml"}"')
    text = text.replace("q0 = [-0.32, 0.78, 0.90]", "q0 = [-0.32, 0.78, 0.90]\nq0_offset = [0.01, 0.0, -0.02]")
    _, summary = solved(tmp_path_factory, "offset", text=text)
    assert summary["ik"]["q0"] == pytest.approx([-0.31, 0.78, 0.88])


def test_each_run_reports_its_progress(shipped):
    lines = shipped.progress("clik-inverse")  # the lines its solve gave (the solve other tests read)
    assert "ik: first_order/inverse" in lines and "ik: first_order/transpose" in lines
    assert lines[-1].startswith("wrote ") and any(line.startswith("ik: done in ") for line in lines)


@pytest.mark.parametrize(
    "extra, message",
    [
        ("limits = { dq_max = [1, 1, 0, 1] }", "ik.limits.dq_max[2]: expected a number > 0, got 0"),
        ("limits = { ddq_max = [1, 1, -1, 1] }", "ik.limits.ddq_max[2]: expected a number > 0, got -1"),
        ("limits = { q_min = [0, 0, 0, 0], q_max = [0, 1, 1, 1] }", "ik.limits.q_min: expected values below q_max"),
        ("limits = { q_min = [0, 0, 0] }", "ik.limits.q_min: expected a list of 4 numbers"),
        ("limits = { tau_max = [1, 1, 1, 1] }", "ik.limits.tau_max: expected a known key"),
        ("k0 = -1", "ik.k0: expected a number >= 0, got -1"),
        ("null_damping = -1", "ik.null_damping: expected a number >= 0, got -1"),
        ("q0 = [0, 0]", "ik.q0: expected a list of 4 numbers"),
        ("q0_offset = [0]", "ik.q0_offset: expected a list of 4 numbers"),
    ],
)
def test_bad_ik_tables_name_their_key(extra, message, scara):
    import tomllib

    from workbench.errors import WorkbenchError
    from workbench.problem import Table
    from workbench.stages.ik import IKStage

    data = tomllib.loads(f'task = ["x", "y", "z", "phi"]\n{extra}\n')
    with pytest.raises(WorkbenchError, match=message.replace("[", r"\[").replace("]", r"\]")):
        IKStage().read(Table(data, "p.toml", "ik"), scara, None)


@pytest.mark.parametrize(
    "offline, message",
    [
        ({"stride": 0}, "ik.offline.stride: expected an integer >= 1 and <= 100000, got 0"),
        ({"smoothness": -1}, "ik.offline.smoothness: expected a number >= 0, got -1"),
        ({"stride": 2.5}, "ik.offline.stride: expected an integer, got 2.5"),
    ],
)
def test_bad_offline_options_name_their_key(offline, message, scara):
    from workbench.errors import WorkbenchError
    from workbench.problem import Table
    from workbench.stages.ik import read_run

    with pytest.raises(WorkbenchError, match=message.replace("[", r"\[")):
        read_run(Table({"resolver": "offline", "offline": offline}, "p.toml", "ik"), scara)


def test_runs_read_from_tables_inherit_and_label_themselves(scara, planar3r):
    from workbench.errors import WorkbenchError
    from workbench.problem import Table
    from workbench.stages.ik import IKStage, read_run

    main = read_run(Table({"resolver": "offline", "offline": {"stride": 7, "smoothness": 1e-6}}, "p.toml", "ik"), scara)
    assert main.offline.stride == 7 and main.label == "offline NLP" and main.resolver == "offline"
    again = read_run(Table({}, "p.toml", "ik.compare[0]"), scara, main)
    assert again.offline == main.offline  # an offline comparison keeps the main run's options
    spec = IKStage().read(
        Table(
            {
                "resolver": "inverse",
                "K": 20.0,
                "compare": [{"resolver": "dls", "K": 10.0}, {"label": "mine", "k0": 1.0, "resolver": "pinv"}],
            },
            "p.toml",
            "ik",
        ),
        scara,
        None,
    )
    assert [r.label for r in spec.compare] == ["first_order/dls K=10.0", "mine"]
    assert np.allclose(spec.compare[0].scheme.law.K, 10.0) and spec.compare[1].scheme.null_space.k0 == 1.0
    assert spec.q0 is None and np.array_equal(spec.q0_offset, np.zeros(4))
    # an arm without a closed form starts from the plan's first joints (its numerical IK)
    spec = IKStage().read(Table({"task": ["x", "y"], "resolver": "pinv"}, "p.toml", "ik"), planar3r, None)
    assert spec.q0 is None
    with pytest.raises(WorkbenchError, match=r"ik.q0: expected a list of 3 numbers"):
        IKStage().read(
            Table({"task": ["x", "y"], "resolver": "pinv", "q0": [0.0, 1.0]}, "p.toml", "ik"), planar3r, None
        )


def test_a_start_on_a_limit_is_inside_it_and_one_past_it_is_not(scara, stairway_task):
    from workbench.errors import WorkbenchError
    from workbench.problem import Table
    from workbench.stages.ik import IKStage, check_start

    q0 = np.array([0.3, 1.0, 0.5, 0.2])
    spec = IKStage().read(
        Table({"q0": q0.tolist(), "limits": {"q_min": [0.3, -2.0, 0.0, -3.0]}}, "p.toml", "ik"), scara, None
    )
    check_start(scara, spec, q0, stairway_task.t.size)
    with pytest.raises(WorkbenchError, match=r"joint theta1 starts at 0.3, outside ik.limits \[0.3001, "):
        check_start(
            scara,
            replace(spec, limits=replace(spec.limits, q_min=np.array([0.3001, -2.0, 0.0, -3.0]))),
            q0,
            stairway_task.t.size,
        )


def test_the_numbers_the_problem_comments_state(scara, stairway_path, stairway_task, shipped):
    """Comments that state a number are checked against a recomputation: the tilt of the
    stairway's segment 9 plane, and dt K sigma_max^2 along the too-large-gain run."""
    import re

    stairway = (PROBLEMS / "stairway.toml").read_text()
    tilt = float(re.search(r"tilted ([\d.]+) deg from\n#\s+horizontal", stairway)[1])
    normal = stairway_path.segments[8].geometry.normal
    assert np.degrees(np.arccos(abs(normal[2]))) == pytest.approx(tilt, abs=0.05)

    text = (PROBLEMS / "clik-gain-too-large.toml").read_text()
    lo, hi = (float(x) for x in re.search(r"here ([\d.]+) to\n# ([\d.]+) along the run", text).groups())
    out, summary = shipped("clik-gain-too-large")
    ik, _ = read_csv(out / "ik.csv")
    q = np.column_stack([ik[f"q{i + 1}"] for i in range(4)])
    K, dt = summary["ik"]["gain_K"][0], float(np.diff(ik["t"][:2])[0])
    rows = [0, 1, 2, 5]  # x, y, z and the rotation about z0 of the geometric Jacobian
    sigma = np.linalg.svd(scara.jacobian(q[::10])[:, rows, :], compute_uv=False)[:, 0]
    product = dt * K * sigma**2
    assert product.min() == pytest.approx(lo, abs=0.01) and product.max() == pytest.approx(hi, abs=0.01)


def test_theta4_of_the_redundant_scara_stays_where_the_comment_says(shipped, scara):
    """Frames 3 and 4 coincide: theta4 moves no position, so the position task and the
    null-space term leave it at its start (the value the problem's comment states)."""
    import re

    out, summary = shipped("redundancy-manipulability")
    ik, _ = read_csv(out / "ik.csv")
    stated = float(re.search(r"q0\[3\] = (-?[\d.]+) rad", (PROBLEMS / "redundancy-manipulability.toml").read_text())[1])
    assert np.ptp(ik["q4"]) == 0.0 and ik["q4"][0] == pytest.approx(stated, abs=5e-4)
    q = np.column_stack([ik[f"q{i}"] for i in range(1, 5)])[::1000]
    assert np.abs(scara.jacobian(q)[:, :3, 3]).max() < 1e-12  # its position column is zero
    assert summary["ik"]["q0"][3] == pytest.approx(stated, abs=5e-4)


def test_second_order_is_more_precise_only_with_K_P_over_K_D_above_K(shipped, scara):
    """The Euler step's error, derived in clik2-precision.toml: e1 = dt |J ddq_d| / (2 K)
    and e2 / e1 = K K_D / K_P, checked with |J ddq_d| from the plan's own joints."""
    out, summary = shipped("clik2-precision")
    s = summary["ik"]
    e1 = s["max_position_error_after_1s_m"]
    same, faster = (s["compare"][k]["max_position_error_after_1s_m"] for k in s["compare"])
    assert same / e1 == pytest.approx(100.0 * 50 / 2500, rel=0.03)  # 2: less precise at equal bandwidth
    assert faster / e1 == pytest.approx(400.0 * 50 / 40000, rel=0.03)  # 0.5: more precise
    joints, _ = read_csv(out / "plan_joints.csv")
    late = joints["t"] >= 1.0
    q = np.column_stack([joints[f"q{i}"] for i in range(1, 5)])[late]
    ddq = np.column_stack([joints[f"ddq{i}"] for i in range(1, 5)])[late]
    a = np.linalg.norm(np.einsum("kij,kj->ki", scara.jacobian(q)[:, :3, :], ddq), axis=1).max()
    assert e1 == pytest.approx(1e-3 * a / (2 * 50.0), rel=0.03)


@needs_compiler
def test_compiled_clik_from_a_problem_file_and_refused_for_a_qp(tmp_path, shipped, monkeypatch):
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))
    text = (PROBLEMS / "clik-inverse.toml").read_text().replace('"stairway.toml"', f'"{PROBLEMS / "stairway.toml"}"')
    (tmp_path / "c.toml").write_text(text.replace('resolver = "inverse"', 'resolver = "inverse"\ncompiled = true', 1))
    summary = solve(tmp_path / "c.toml", tmp_path / "out", progress=lambda m: None, plots=False)
    _, interpreted = shipped("clik-inverse")
    assert summary["ik"]["compiled"] is True and isinstance(interpreted["ik"]["compiled"], bool)  # what paid
    (tmp_path / "i.toml").write_text(text.replace('resolver = "inverse"', 'resolver = "inverse"\ncompiled = false', 1))
    off = solve(tmp_path / "i.toml", tmp_path / "out-i", progress=lambda m: None, plots=False)
    assert off["ik"]["compiled"] is False
    assert summary["ik"]["max_position_error_m"] == pytest.approx(interpreted["ik"]["max_position_error_m"], rel=1e-9)
    qp = (
        (PROBLEMS / "qp-limits.toml")
        .read_text()
        .replace('"planar3r-path.toml"', f'"{PROBLEMS / "planar3r-path.toml"}"')
    )
    (tmp_path / "q.toml").write_text(qp.replace('resolver = "qp"', 'resolver = "qp"\ncompiled = true', 1))
    with pytest.raises(
        WorkbenchError, match=r"ik\.compiled: expected compiled = true with a closed-form resolver only"
    ):
        solve(tmp_path / "q.toml", tmp_path / "out2", progress=lambda m: None, plots=False)
