"""``workbench animate``: a result folder as a GIF of the moving robot; the frame at a known
time shows the end effector where pinocchio puts it for the result's joints."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from workbench.animate import Scene, frame_times, load_motion
from workbench.cli import main
from workbench.robots.scara import URDF_PATH


@pytest.fixture(autouse=True)
def _close_figures():
    """Each test's scenes are let go (pyplot keeps every figure until it is closed)."""
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def test_a_control_result_becomes_a_gif_with_one_frame_per_step_of_video(shipped, tmp_path, capsys):
    out, summary = shipped("ct-joint")
    gif = tmp_path / "ct.gif"
    # 9 frames for the 30 s (a frame costs a render): 30 x 2 / 7 is no integer, so the count is floored
    assert main(["animate", str(out), "--out", str(gif), "--fps", "2", "--speed", "7"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {gif}"
    im = Image.open(gif)
    duration = summary["plan"]["duration"]
    assert im.n_frames == int(np.floor(duration * 2 / 7)) + 1 == 9 and im.size == (640, 480)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ct.gif"]  # no temporary left


def test_the_frame_shows_the_end_effector_where_the_joints_put_it(shipped):
    out, _ = shipped("ct-joint")
    motion = load_motion(out)
    assert motion.source == "sim.csv" and motion.load is not None and motion.load.max() <= 1.0
    scene = Scene(motion)
    t = 12.345
    scene.draw(t)
    k = scene.index(t)
    assert motion.t[k] == pytest.approx(t, abs=1e-3)
    model = pin.buildModelFromUrdf(str(URDF_PATH))  # the SCARA's links, as pinocchio reads them
    data = model.createData()
    pin.framesForwardKinematics(model, data, motion.q[k])
    ee = data.oMf[model.nframes - 1].translation
    assert np.allclose(np.ravel(scene.tip.get_data_3d()), ee, atol=1e-9)
    x, y = scene.pixel(ee)
    rgba = np.asarray(scene.fig.canvas.buffer_rgba())
    r, g, b = rgba[int(round(y)), int(round(x)), :3].astype(int)
    assert r > 150 and g < 100 and b < 100  # the red end-effector marker is at fk's point


def test_frame_times_cover_the_motion_at_the_asked_speed(shipped):
    out, _ = shipped("clik-inverse")
    motion = load_motion(out)
    assert motion.source == "ik.csv" and motion.load is None and motion.desired is not None
    times = frame_times(motion, fps=10, speed=2)
    assert times[0] == motion.t[0] and np.allclose(np.diff(times), 0.2) and times[-1] <= motion.t[-1]


@pytest.mark.parametrize(
    ("make", "args", "expected"),
    [
        (lambda p: p.mkdir(), [], "not a result folder (no summary.json)"),
        (None, ["--out", "x.png"], "expected a .gif or .mp4 file name"),
        (None, ["--fps", "0"], "expected fps and speed > 0"),
    ],
)
def test_bad_input_is_one_line(make, args, expected, shipped, tmp_path, capsys):
    if make:
        folder = tmp_path / "empty"
        make(folder)
    else:
        folder, _ = shipped("ct-joint")
    args = [a if a != "x.png" else str(tmp_path / "x.png") for a in args]
    assert main(["animate", str(folder), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]


def test_a_result_without_joint_motion_has_nothing_to_animate(shipped, tmp_path, capsys):
    import json
    import shutil

    out, _ = shipped("identify-noise-free")
    folder = tmp_path / "identified"
    shutil.copytree(out, folder)
    for name in ("sim.csv", "ik.csv", "plan_joints.csv"):
        (folder / name).unlink(missing_ok=True)
    assert json.loads((folder / "summary.json").read_text()).get("manipulability") is None
    assert main(["animate", str(folder)]) == 2
    assert "nothing to animate" in capsys.readouterr().err and not (folder / "animation.gif").exists()


def test_unknown_ellipsoid_kinds_are_one_line(shipped, capsys):
    out, _ = shipped("clik-inverse")
    assert main(["animate", str(out), "--ellipsoids", "velocity,speed"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown ellipsoid kind 'speed'" in err[0]
    assert not (out / "animation.gif").exists()


def test_the_contact_is_drawn_as_the_plane_and_the_force_the_result_logged(shipped):
    """impedance-plane: the plane patch lies in the plane, the arrow starts at the tip along
    the logged force, the panel's steady normal force is the springs in series (40 N)."""
    from workbench.csvdata import read_columns

    out, summary = shipped("impedance-plane")
    motion = load_motion(out)
    assert motion.contact is not None and motion.potential is None and not motion.ellipsoids
    plane = summary["control"]["environment"]["planes"][0]
    scene = Scene(motion)
    point, normal = np.array(plane["point"]), np.array(plane["normal"])
    assert np.allclose((scene.planes[0] - point) @ normal, 0.0, atol=1e-12)
    t = 3.0
    scene.draw(t)
    k = scene.index(t)
    log = read_columns(out / "sim.csv", ["fx", "fy", "fz"], "test")
    f = np.array([log["fx"][k], log["fy"][k], log["fz"][k]])
    start, end = np.array(scene.arrow.get_data_3d()).T
    assert np.allclose(start, scene.trail[k]) and np.allclose(end - start, scene.force_scale * f)
    assert f @ normal > 0  # the plane pushes the tip out of it
    label, lines = scene.series[0]
    assert label == "normal force [N]"
    K_e, K_P = plane["stiffness_N_per_m"], np.array(summary["control"]["gains"]["K_P"])[2, 2]  # z's stiffness
    series = K_e * K_P / (K_e + K_P) * 0.02  # the reference is 2 cm into the plane
    assert lines[0][1][-1] == pytest.approx(series, rel=0.01)
    cursor, dot, _ = scene.cursors[0]
    assert np.ravel(cursor.get_xdata())[0] == pytest.approx(motion.t[k])
    x, y = scene.pixel(end)
    rgba = np.asarray(scene.fig.canvas.buffer_rgba())
    r, g, b = rgba[int(round(y)), int(round(x)), :3].astype(int)
    assert b > 120 and g < 120  # the purple head of the arrow where the force puts it


def test_the_field_rebuilt_from_the_summary_gives_the_potential_the_run_logged(shipped):
    out, _ = shipped("potentials-slalom-1")
    motion = load_motion(out)
    p = motion.potential
    assert p is not None and p.U is not None
    U = p.field.functions()[0]
    tip = motion.robot.fk(motion.q)[:, :2, 3]
    for k in (0, len(motion.t) // 3, len(motion.t) - 1):
        assert float(U(tip[k], p.goal[k])) == pytest.approx(p.U[k], rel=1e-8)  # the CSV's 10 digits
    scene = Scene(motion)
    scene.draw(5.0)
    assert scene.field_artists and scene.series[0][0] == "U [J]"
    goal = np.ravel(scene.goal_marker.get_data_3d())
    assert np.allclose(goal[:2], p.field.goal_center)


def test_a_manipulability_result_tours_its_points_with_the_ellipsoids_of_the_summary(shipped):
    """Each point is visited at rest; there the tip is the summary's position, the panel's w
    is the summary's, and the drawn velocity ellipsoid reaches scale x sigma_max."""
    from workbench.animate import DWELL_S, MOVE_S

    out, summary = shipped("manipulability")
    motion = load_motion(out)
    assert motion.source == "manipulability" and motion.ellipsoids == ("velocity", "force", "dynamic")
    scene = Scene(motion)
    points = summary["manipulability"]["points"]
    scale = summary["manipulability"]["plot_scale_m_per_unit"]["velocity"]
    for i in (1, 3, 6):
        t = i * (DWELL_S + MOVE_S) + 0.1
        scene.draw(t)
        k = scene.index(t)
        assert np.allclose(scene.trail[k], points[i]["ee_position"], atol=1e-9)
        assert scene.series[0][1][0][1][k] == pytest.approx(points[i]["position"]["w"], rel=1e-9, abs=1e-12)
        sigma = max(points[i]["position"]["velocity"]["semi_axes"])
        reach = max(np.linalg.norm(np.asarray(s) - scene.trail[k], axis=1).max() for s in _segments3d(scene.wires[0]))
        expected = min(scale * sigma, 0.3 * scene.size)
        # the wire's samples come within cos(pi/14) of the largest semi-axis, never past it
        assert expected * np.cos(np.pi / 14) * np.cos(np.pi / 15) <= reach <= expected * (1 + 1e-9)


def _segments3d(wire):
    """The 3-D polylines of a wireframe (matplotlib keeps them as (K, 3) arrays)."""
    return [np.asarray(seg, dtype=float).reshape(-1, 3) for seg in wire._segments3d]


def test_an_mp4_without_imageio_ffmpeg_is_one_line(shipped, tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if it were not installed: import fails
    out, _ = shipped("ct-joint")
    assert main(["animate", str(out), "--out", str(tmp_path / "a.mp4")]) == 2
    assert "an MP4 needs imageio-ffmpeg" in capsys.readouterr().err and not list(tmp_path.iterdir())


@pytest.mark.e2e
def test_output_animate_writes_the_gif_with_the_results(tmp_path, capsys):
    from tests.helpers import PROBLEMS
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    # the plan at 250 Hz (7.5k steps, not 30k): the frames follow from the 30 s, fps and speed alone
    text = (PROBLEMS / "ct-joint.toml").read_text()
    text = text.replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"\nrate = 250.0')
    (tmp_path / "p.toml").write_text(text + "\n[output]\nanimate = { fps = 4, speed = 8 }\n")
    summary = solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None)
    assert "animation.gif" in summary["files"] and Image.open(tmp_path / "out" / "animation.gif").n_frames == 16
    quick = solve(tmp_path / "p.toml", tmp_path / "quick", progress=lambda m: None, plots=False)
    assert "animation.gif" not in quick["files"]  # --no-plots: no pictures, moving or not
    identify = (PROBLEMS / "identify-noise-free.toml").read_text()
    (tmp_path / "m.toml").write_text(identify + "\n[output]\nanimate = true\n")
    with pytest.raises(WorkbenchError, match=r"output\.animate: expected a stage with motion"):
        solve(tmp_path / "m.toml", tmp_path / "m", progress=lambda m: None)


def test_a_result_names_its_robot_and_frame_and_frames_start_at_its_first_time(tmp_path, capsys):
    """The robot comes back with the end-effector frame the result recorded; frames start
    at the series' first time, whatever it is; a summary without a model is one line."""
    import json

    from tests.helpers import PLANAR3R_URDF

    folder = tmp_path / "r"
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps({"robot": {"model": str(PLANAR3R_URDF), "ee_frame": "link2"}}))
    t = 2.0 + np.arange(11) * 0.1
    rows = np.column_stack([t, np.zeros((11, 3))])
    (folder / "plan_joints.csv").write_text("t,q1,q2,q3\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    motion = load_motion(folder)
    assert motion.robot.info["ee_frame"] == "link2" and motion.robot.n == 2  # the third joint is past link2
    times = frame_times(motion, fps=10, speed=1)
    assert times[0] == 2.0 and len(times) == 11
    (folder / "summary.json").write_text("{}")
    assert main(["animate", str(folder)]) == 2
    assert "no robot model recorded" in capsys.readouterr().err
