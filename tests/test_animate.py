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


def test_a_control_result_becomes_a_gif_with_one_frame_per_step_of_video(shipped, tmp_path, capsys):
    out, summary = shipped("ct-joint")
    gif = tmp_path / "ct.gif"
    assert main(["animate", str(out), "--out", str(gif), "--fps", "5", "--speed", "3"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {gif}"
    im = Image.open(gif)
    duration = summary["plan"]["duration"]
    assert im.n_frames == int(np.floor(duration * 5 / 3)) + 1 and im.size == (640, 480)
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


def test_a_result_without_joint_motion_has_nothing_to_animate(shipped, capsys):
    out, _ = shipped("manipulability")
    assert main(["animate", str(out)]) == 2
    assert "nothing to animate" in capsys.readouterr().err


def test_an_mp4_without_imageio_ffmpeg_is_one_line(shipped, tmp_path, capsys):
    pytest.importorskip("PIL")
    try:
        import imageio_ffmpeg  # noqa: F401

        pytest.skip("imageio-ffmpeg is installed here: the MP4 is written")
    except ImportError:
        pass
    out, _ = shipped("ct-joint")
    assert main(["animate", str(out), "--out", str(tmp_path / "a.mp4")]) == 2
    assert "an MP4 needs imageio-ffmpeg" in capsys.readouterr().err and not list(tmp_path.iterdir())


def test_output_animate_writes_the_gif_with_the_results(tmp_path, capsys):
    from tests.helpers import PROBLEMS
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    text = (PROBLEMS / "ct-joint.toml").read_text().replace('"stairway.toml"', f'"{PROBLEMS / "stairway.toml"}"')
    (tmp_path / "p.toml").write_text(text + "\n[output]\nanimate = { fps = 4, speed = 8 }\n")
    summary = solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None)
    assert "animation.gif" in summary["files"] and Image.open(tmp_path / "out" / "animation.gif").n_frames == 16
    quick = solve(tmp_path / "p.toml", tmp_path / "quick", progress=lambda m: None, plots=False)
    assert "animation.gif" not in quick["files"]  # --no-plots: no pictures, moving or not
    (tmp_path / "m.toml").write_text("[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n[output]\nanimate = true\n")
    with pytest.raises(WorkbenchError, match=r"output\.animate: expected a stage with joint motion"):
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
