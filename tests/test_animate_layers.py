"""The animation's layers on result folders written by hand (fast, no solve): torque
colours, the plane and the force, the field and its goal, the ellipsoids' scales, the tour
of manipulability points, the camera, frame counts and the files written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from workbench import robots
from workbench.animate import DWELL_S, MOVE_S, Scene, _azimuth, frame_times, load_motion, plane_square, write
from workbench.cli import main
from workbench.errors import WorkbenchError

N = 21
TAU_MAX = [120.0, 60.0, 150.0, 10.0]
PLANE = {"point": [0.0, 0.0, 0.45], "normal": [0.0, 0.0, 2.0]}  # not unit: the loader normalizes it
TERMS = [
    {"center": [0.5, 0.2], "amplitude": -2.0, "width": [0.3, 0.3], "kind": "goal"},
    {"center": [0.6, -0.1], "amplitude": 1.0, "width": [0.1, 0.2], "kind": "repulsive"},
]


def write_csv(path: Path, columns: dict) -> None:
    names = list(columns)
    rows = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(f"{v:.12g}" for v in r) for r in rows) + "\n")


def result(
    folder: Path, contact: bool = False, field: bool = False, goal_moves: bool = False, seconds: float = 2.0
) -> dict:
    """A SCARA result: 2 s (or ``seconds``) of joint motion at 10 Hz, its torques, and what the flags add."""
    folder.mkdir()
    n = int(round(10 * seconds)) + 1  # N (21) for the default 2 s
    t = np.linspace(0.0, seconds, n)
    q = np.column_stack([-0.6 + 0.6 * t, 1.0 - 0.2 * t, 0.5 + 0.02 * t, 0.1 * t])  # y < 0 at first
    columns = {"t": t} | {f"q{i + 1}": q[:, i] for i in range(4)}
    tau = np.column_stack([60.0 * t, -30.0 * np.ones(n), 300.0 * np.ones(n), np.zeros(n)])  # tau3 over its limit
    columns |= {f"tau{i + 1}": tau[:, i] for i in range(4)}
    summary = {"robot": {"model": "scara", "ee_frame": None}, "control": {"tau_max": TAU_MAX}}
    if contact:
        columns |= {"fx": np.zeros(n), "fy": 1.0 * t, "fz": 20.0 * t, "fx_ref": np.zeros(n), "fy_ref": np.zeros(n)}
        columns |= {"fz_ref": np.full(n, 40.0)}
        summary["control"]["environment"] = {"kind": "planes", "planes": [PLANE]}
    if field:
        goal = np.column_stack([0.5 + (0.1 * t if goal_moves else 0.0 * t), np.full(n, 0.2)])
        columns |= {"U": -t, "goal_x": goal[:, 0], "goal_y": goal[:, 1]}
        summary["potentials"] = {"field": {"coordinates": ["x", "y"], "damping": 1.0, "mass": 1.0, "goal_term": 0}}
        summary["potentials"]["field"]["terms"] = TERMS
    write_csv(folder / "sim.csv", columns)
    (folder / "summary.json").write_text(json.dumps(summary))
    return {"t": t, "q": q, "tau": tau, **columns}


@pytest.fixture(scope="module")
def scara():
    return robots.load("scara")


@pytest.fixture(autouse=True)
def _close_figures():
    """Each test's scenes are let go (pyplot keeps every figure until it is closed)."""
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def test_torque_colours_are_the_ratio_to_tau_max_clipped_at_one(tmp_path, scara):
    data = result(tmp_path / "r")
    motion = load_motion(tmp_path / "r")
    assert motion.source == "sim.csv" and motion.contact is None and motion.potential is None
    expected = np.minimum(np.abs(data["tau"]) / TAU_MAX, 1.0)
    assert np.allclose(motion.load, expected) and motion.load[:, 2].min() == 1.0
    scene = Scene(motion)
    assert scene.fig.get_size_inches().tolist() == [6.4, 4.8] and not scene.series  # no panel beside
    box = scene.ax.get_position(original=True)  # the box given, before the equal aspect shrinks it
    assert 0 <= box.x0 < box.x1 <= 1 and 0 <= box.y0 < box.y1 <= 1 and box.width > 0.9  # the whole figure
    tip = scara.fk(data["q"])[:, :3, 3]
    points = np.concatenate([scara.skeleton(data["q"]).reshape(-1, 3), tip])
    assert scene.size == pytest.approx(float(np.ptp(points, axis=0).max()))
    assert scene.ax.elev == 30 and scene.ax.azim == pytest.approx(_azimuth(tip))
    for lim, axis in zip((scene.ax.get_xlim(), scene.ax.get_ylim(), scene.ax.get_zlim()), range(3), strict=True):
        assert lim[0] <= points[:, axis].min() and points[:, axis].max() <= lim[1]  # the whole motion in view
    assert scene.index(99.0) == N - 1 and scene.index(-1.0) == 0
    scene.draw(1.0)
    k = scene.index(1.0)
    assert k == 10 and motion.t[k] == pytest.approx(1.0)
    assert np.allclose(np.array(scene.links.get_data_3d()).T, scara.skeleton(data["q"][k]))
    assert len(scene.joints._offsets3d[0]) == 4  # one marker per joint
    assert np.allclose(scene.joints.get_facecolor(), scene.cmap(expected[k][: len(scene.joints.get_facecolor())]))
    assert "max 1.00" in scene.title.get_text() and "t = 1.00 s" in scene.title.get_text()
    assert np.allclose(np.ravel(scene.tip.get_data_3d()), scara.fk(data["q"][k])[:3, 3])
    assert np.array(scene.path.get_data_3d()).shape == (3, k + 1)  # the trail up to now


def test_without_torques_the_joints_are_grey_and_the_title_says_no_load(tmp_path):
    folder = tmp_path / "r"
    folder.mkdir()
    t = np.linspace(0.0, 1.0, 11)
    write_csv(folder / "plan_joints.csv", {"t": t, "q1": t, "q2": 1 + 0 * t, "q3": 0.5 + 0 * t, "q4": 0 * t})
    write_csv(folder / "plan.csv", {"t": t, "x": 0.5 + 0 * t, "y": t, "z": 0.5 + 0 * t})
    (folder / "summary.json").write_text(json.dumps({"robot": {"model": "scara"}}))
    motion = load_motion(folder)
    assert motion.source == "plan_joints.csv" and motion.load is None and motion.desired.shape == (11, 3)
    scene = Scene(motion)
    scene.draw(0.5)
    assert np.allclose(scene.joints.get_facecolor()[:, :3], 0.4) and "tau" not in scene.title.get_text()


def test_the_plane_and_the_contact_force_are_drawn_from_the_result(tmp_path, scara):
    data = result(tmp_path / "r", contact=True)
    motion = load_motion(tmp_path / "r")
    contact = motion.contact
    assert np.allclose(contact.planes[0][1], [0.0, 0.0, 1.0])  # normalized
    assert np.allclose(contact.desired[:, 2], 40.0)
    scene = Scene(motion)
    assert scene.fig.get_size_inches().tolist() == [10.4, 4.8]
    corners = scene.planes[0]
    assert np.allclose(corners[:, 2], 0.45)  # in the plane
    for lim, axis in zip((scene.ax.get_xlim(), scene.ax.get_ylim()), range(2), strict=True):
        assert lim[0] <= corners[:, axis].min() and corners[:, axis].max() <= lim[1]  # the plane in view too
    arm = np.concatenate([scara.skeleton(data["q"]).reshape(-1, 3), scara.fk(data["q"])[:, :3, 3]])
    for lim, axis in zip((scene.ax.get_xlim(), scene.ax.get_ylim(), scene.ax.get_zlim()), range(3), strict=True):
        assert lim[0] <= arm[:, axis].min() and arm[:, axis].max() <= lim[1]  # and the arm
    tip = scara.fk(data["q"])[:, :3, 3]
    assert np.allclose(corners[:, :2].mean(axis=0), tip[:, :2].mean(axis=0))  # under the path
    side = np.linalg.norm(corners[1] - corners[0])
    reach = float(np.ptp(np.concatenate([scara.skeleton(data["q"]).reshape(-1, 3), tip]), axis=0).max())
    assert side == pytest.approx(2 * 0.35 * reach)  # the square spans 0.7 of the arm's reach
    peak = np.hypot(1.0 * 2.0, 20.0 * 2.0)
    assert scene.force_scale == pytest.approx(0.25 * scene.size / peak)
    assert f"({peak:.3g} N = {0.25 * scene.size:.3g} m)" in scene.arrow.get_label()
    scene.draw(1.5)
    k = scene.index(1.5)
    start, end = np.array(scene.arrow.get_data_3d()).T
    f = np.array([0.0, data["fy"][k], data["fz"][k]])
    assert np.allclose(start, tip[k]) and np.allclose(end, tip[k] + scene.force_scale * f)
    assert np.allclose(np.ravel(scene.arrow_head.get_data_3d()), end)
    (label, lines) = scene.series[0]
    assert label == "normal force [N]" and [name for name, _ in lines] == ["f . n (contact)", "f_d . n"]
    assert np.allclose(lines[0][1], data["fz"]) and np.allclose(lines[1][1], 40.0)
    cursor, dot, _ = scene.cursors[0]
    assert np.ravel(cursor.get_xdata()).tolist() == [data["t"][k]] * 2
    assert np.ravel(dot.get_data()).tolist() == pytest.approx([data["t"][k], data["fz"][k]])


def test_a_force_law_without_a_desired_force_has_one_line_in_the_panel(tmp_path):
    result(tmp_path / "r", contact=True)
    sim = (tmp_path / "r" / "sim.csv").read_text().splitlines()
    head = sim[0].split(",")
    keep = [i for i, name in enumerate(head) if name not in ("fz_ref",)]
    rows = [",".join(line.split(",")[i] for i in keep) for line in sim]
    (tmp_path / "r" / "sim.csv").write_text("\n".join(rows) + "\n")
    motion = load_motion(tmp_path / "r")
    assert motion.contact.desired is None and len(Scene(motion).series[0][1]) == 1
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    summary["control"]["environment"] = {"kind": "none"}
    (tmp_path / "r" / "summary.json").write_text(json.dumps(summary))
    assert load_motion(tmp_path / "r").contact is None  # no plane, no contact drawn


def test_the_field_is_the_gaussian_sum_and_follows_a_moving_goal(tmp_path):
    data = result(tmp_path / "r", field=True, goal_moves=True)
    motion = load_motion(tmp_path / "r")
    p = motion.potential
    assert np.allclose(p.goal, np.column_stack([data["goal_x"], data["goal_y"]]))
    assert np.allclose(p.U, -data["t"])
    scene = Scene(motion)
    assert [label for label, _ in scene.series] == ["U [J]"]
    scene.draw(0.0)
    first = scene.field_artists[0]
    grid = scene.grid

    def gauss(x, c, a, w):  # the field's formula, written again
        z = (x - np.asarray(c)) / np.asarray(w)
        return a * np.exp(-0.5 * (z**2).sum(axis=1))

    goal = p.goal[0]
    expected = gauss(grid, goal, -2.0, [0.3, 0.3]) + gauss(grid, TERMS[1]["center"], 1.0, [0.1, 0.2])
    values = np.asarray(scene.U(grid.T, np.tile(goal, (grid.shape[0], 1)).T)).ravel()
    assert np.allclose(values, expected)
    assert np.allclose(np.ravel(scene.goal_marker.get_data_3d())[:2], goal)
    scene.draw(2.0)  # the goal moved 0.2 m: the field is drawn again around it
    assert scene.field_artists[0] is not first and np.allclose(scene.drawn_goal, p.goal[-1])
    again = scene.field_artists[0]
    scene.draw(2.0)
    assert scene.field_artists[0] is again  # the same goal: not drawn again
    lo = scene.X.min(), scene.Y.min()
    assert lo[0] <= min(0.5, 0.6) and lo[1] <= -0.1  # the hills are inside the drawn field


def test_a_fixed_goal_comes_from_the_goal_term_when_the_series_has_none(tmp_path):
    result(tmp_path / "r", field=True)
    sim = (tmp_path / "r" / "sim.csv").read_text().splitlines()
    head = sim[0].split(",")
    keep = [i for i, name in enumerate(head) if not name.startswith("goal_") and name != "U"]
    (tmp_path / "r" / "sim.csv").write_text("\n".join(",".join(r.split(",")[i] for i in keep) for r in sim) + "\n")
    motion = load_motion(tmp_path / "r")
    assert np.allclose(motion.potential.goal, [0.5, 0.2]) and motion.potential.U is None
    assert Scene(motion).series == []  # no U logged: no panel


def test_ellipsoids_are_scaled_to_a_fifth_of_the_scene_and_w_is_the_jacobians(tmp_path, scara):
    from workbench.manipulability import manipulability

    data = result(tmp_path / "r")
    motion = load_motion(tmp_path / "r", ellipsoids=("velocity", "dynamic"))
    scene = Scene(motion)
    top = {}
    for kind in ("velocity", "dynamic"):
        axes = np.concatenate([getattr(manipulability(scara, q, "position"), kind).semi_axes for q in data["q"][::1]])
        top[kind] = axes[np.isfinite(axes)].max()
    for kind in ("velocity", "dynamic"):
        assert scene.scales[kind] == pytest.approx(0.2 * scene.size / top[kind], rel=1e-9)
    label, lines = scene.series[0]
    J = scara.jacobian(data["q"])[:, :3]
    assert label == "w (position task)" and np.allclose(lines[0][1], np.sqrt(np.linalg.det(J @ J.transpose(0, 2, 1))))
    scene.draw(1.0)
    assert len(scene.wires) == 2
    scene.draw(1.5)
    assert len(scene.wires) == 2  # the previous frame's are removed
    with pytest.raises(WorkbenchError, match="unknown ellipsoid kind 'speed'"):
        load_motion(tmp_path / "r", ellipsoids=("velocity", "speed"))


def test_a_manipulability_result_rests_at_each_point_then_moves_smoothly(tmp_path, scara):
    folder = tmp_path / "m"
    folder.mkdir()
    qs = [[0.0, 0.5, 0.5, 0.0], [0.4, 1.0, 0.5, 0.2], [0.8, 1.5, 0.4, -0.2]]
    summary = {"robot": {"model": "scara"}, "manipulability": {"points": [{"q": q} for q in qs]}}
    summary["manipulability"]["plot_scale_m_per_unit"] = {"velocity": 0.1, "force": 0.2, "dynamic": 0.3}
    (folder / "summary.json").write_text(json.dumps(summary))
    motion = load_motion(folder)
    assert motion.source == "manipulability" and motion.ellipsoids == ("velocity", "force", "dynamic")
    assert motion.t[-1] == pytest.approx(3 * DWELL_S + 2 * MOVE_S - 0.02) and np.allclose(np.diff(motion.t), 0.02)
    for i, q in enumerate(qs):  # at rest over each dwell
        k0 = int(round(i * (DWELL_S + MOVE_S) / 0.02))
        assert np.allclose(motion.q[k0 : k0 + int(DWELL_S / 0.02)], q)
    halfway = int(round((DWELL_S + MOVE_S / 2) / 0.02)) - 1
    assert np.allclose(motion.q[halfway], (np.array(qs[0]) + qs[1]) / 2, atol=0.01)  # smoothstep: half at half time
    speeds = np.abs(np.diff(motion.q, axis=0)).max(axis=1)
    assert speeds.max() < 1.6 * (0.5 / MOVE_S) * 0.02  # 1.5x the mean rate at most, no jumps
    scene = Scene(motion)
    assert scene.scales == {"velocity": 0.1, "force": 0.2, "dynamic": 0.3}
    assert scene.path.get_label() == "tip path"
    only = load_motion(folder, ellipsoids=("force",))
    assert only.ellipsoids == ("force",)
    summary["manipulability"]["points"] = []
    (folder / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(WorkbenchError, match="nothing to animate"):
        load_motion(folder)


def test_the_camera_looks_sixty_degrees_off_the_paths_direction():
    line = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)])
    assert _azimuth(line) == pytest.approx(-60.0)
    diagonal = np.column_stack([np.linspace(0, 1, 5), np.linspace(0, 1, 5), np.zeros(5)])
    assert _azimuth(diagonal) == pytest.approx(-15.0)
    assert _azimuth(np.zeros((5, 3))) == -60.0  # no motion: matplotlib's default
    corners = plane_square(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([[0.3, 1.0, 2.0]]), 0.5)
    assert np.allclose(corners[:, 0], 0.0) and np.allclose(corners.mean(axis=0), [0.0, 1.0, 2.0])
    assert np.allclose(np.linalg.norm(corners[0] - corners[2]), np.sqrt(2.0))


@pytest.mark.e2e
def test_a_gif_has_one_frame_per_step_and_replaces_nothing_but_itself(tmp_path, capsys):
    result(tmp_path / "r", contact=True)
    motion = load_motion(tmp_path / "r")
    times = frame_times(motion, fps=4, speed=2)
    assert times.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    said = []
    out = write(tmp_path / "r", fps=4, speed=2, progress=said.append)
    assert out == tmp_path / "r" / "animation.gif"
    assert Image.open(out).n_frames == 5 and Image.open(out).size == (1040, 480)
    assert said == ["frame 4/5: t = 1.50 s", "frame 5/5: t = 2.00 s"]  # each second of video (4 frames), the last
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["animation.gif", "sim.csv", "summary.json"]
    assert main(["animate", str(tmp_path / "r"), "--ellipsoids", " velocity, ", "--fps", "2", "--speed", "4"]) == 0
    assert Image.open(out).n_frames == 2
    assert main(["animate", str(tmp_path / "r"), "--speed", "-1"]) == 2
    assert "expected fps and speed > 0, got fps 20, speed -1" in capsys.readouterr().err


@pytest.mark.e2e
def test_an_mp4_has_one_frame_per_step_of_video(tmp_path):
    """Read back with imageio-ffmpeg's own reader (ffmpeg counts the frames it decodes)."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is in the test and video extras")
    result(tmp_path / "r", contact=True)
    out = write(tmp_path / "r", tmp_path / "r" / "a.mp4", fps=4, speed=1)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    frames = sum(1 for _ in reader)
    assert frames == 9 and tuple(meta["size"]) == (1040, 480) and meta["fps"] == pytest.approx(4.0)
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["a.mp4", "sim.csv", "summary.json"]


def test_three_panels_stack_beside_the_robot_top_to_bottom(tmp_path):
    """A contact, a field and ellipsoids: three time plots, right of the 3-D axes, inside
    the figure, not overlapping, in that order; only the bottom one names the time axis."""
    result(tmp_path / "r", contact=True, field=True)
    scene = Scene(load_motion(tmp_path / "r", ellipsoids=("velocity",)))
    assert [label for label, _ in scene.series] == ["normal force [N]", "U [J]", "w (position task)"]
    panels = [cursor.axes for cursor, _, _ in scene.cursors]
    boxes = [ax.get_position() for ax in panels]
    robot = scene.ax.get_position()
    for box in boxes:
        assert box.x0 >= robot.x1 - 1e-9 and 0 <= box.x0 < box.x1 <= 1 and 0 <= box.y0 < box.y1 <= 1
    assert all(upper.y0 > lower.y1 for upper, lower in zip(boxes, boxes[1:], strict=False))  # in order, apart
    assert [ax.get_xlabel() for ax in panels] == ["", "", "t [s]"]
    assert [ax.get_ylabel() for ax in panels] == ["normal force [N]", "U [J]", "w (position task)"]
    for cursor, dot, _ in scene.cursors:
        assert np.ravel(cursor.get_xdata()).tolist() == [0.0, 0.0] and len(dot.get_xdata()) == 0  # before a frame


def test_frames_start_at_the_first_time_and_a_tilted_plane_is_a_true_square(tmp_path):
    folder = tmp_path / "r"
    folder.mkdir()
    t = 3.0 + np.linspace(0.0, 1.0, 11)
    write_csv(folder / "plan_joints.csv", {"t": t, "q1": t, "q2": 1 + 0 * t, "q3": 0.5 + 0 * t, "q4": 0 * t})
    (folder / "summary.json").write_text(json.dumps({"robot": {"model": "scara"}}))
    times = frame_times(load_motion(folder), fps=10, speed=1)
    assert times[0] == 3.0 and times[-1] == pytest.approx(4.0) and len(times) == 11
    normal = np.array([0.6, 0.0, 0.8])
    corners = plane_square(np.array([0.0, 0.0, 1.0]), normal, np.array([[1.0, 1.0, 1.0]]), 0.25)
    assert np.allclose((corners - [0.0, 0.0, 1.0]) @ normal, 0.0)
    sides = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1)
    assert np.allclose(sides, 0.5) and np.isclose(np.linalg.norm(corners[0] - corners[2]), 0.5 * np.sqrt(2))
    centre = np.array([1.0, 1.0, 1.0]) - ((np.array([1.0, 1.0, 1.0]) - [0, 0, 1]) @ normal) * normal
    assert np.allclose(corners.mean(axis=0), centre)


def test_the_field_covers_the_path_and_the_hills_and_marks_each_hill(tmp_path, scara):
    data = result(tmp_path / "r", field=True)
    scene = Scene(load_motion(tmp_path / "r"))
    tip = scara.fk(data["q"])[:, :3, 3]
    centres = np.array([term["center"] for term in TERMS])
    lo = np.minimum(tip[:, :2].min(axis=0), centres.min(axis=0))
    hi = np.maximum(tip[:, :2].max(axis=0), centres.max(axis=0))
    pad = 0.15 * max(float((hi - lo).max()), 0.1)
    assert scene.X.shape == (60, 60) and scene.Y.shape == (60, 60)
    assert [scene.X.min(), scene.X.max(), scene.Y.min(), scene.Y.max()] == pytest.approx(
        [lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad]
    )
    assert scene.field_z == pytest.approx(tip[:, 2].mean())
    hills = [line for line in scene.ax.lines if line.get_marker() == "x"]
    assert len(hills) == 1 and np.allclose(np.ravel(hills[0].get_data_3d()), [0.6, -0.1, scene.field_z])


def test_a_field_over_x_y_z_is_drawn_at_the_tips_first_height(tmp_path, scara):
    data = result(tmp_path / "r", field=True)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    field = summary["potentials"]["field"]
    field["coordinates"] = ["x", "y", "z"]
    field["terms"] = [
        {"center": [0.5, 0.2, 0.4], "amplitude": -2.0, "width": 0.3},
        {"center": [0.6, -0.1, 0.5], "amplitude": 1.0, "width": 0.1},
    ]
    (tmp_path / "r" / "summary.json").write_text(json.dumps(summary))
    sim = (tmp_path / "r" / "sim.csv").read_text().replace("goal_y", "goal_y,goal_z", 1).splitlines()
    sim = [sim[0]] + [row + ",0.4" for row in sim[1:]]
    (tmp_path / "r" / "sim.csv").write_text("\n".join(sim) + "\n")
    scene = Scene(load_motion(tmp_path / "r"))
    z0 = scara.fk(data["q"][0])[2, 3]
    assert np.allclose(scene.grid[:, 2], z0)  # the field's z at the tip's first height
    field["coordinates"] = ["z", "phi"]
    field["terms"] = [{"center": [0.4, 0.0], "amplitude": -1.0, "width": 0.3}]
    (tmp_path / "r" / "summary.json").write_text(json.dumps(summary))
    scene = Scene(load_motion(tmp_path / "r"))
    assert not hasattr(scene, "grid") and scene.series[0][0] == "U [J]"  # no x, y: the time plot only
    scene.draw(1.0)


def test_the_drawn_ellipsoid_reaches_scale_times_its_largest_semi_axis(tmp_path, scara):
    from workbench.manipulability import manipulability

    data = result(tmp_path / "r")
    scene = Scene(load_motion(tmp_path / "r", ellipsoids=("velocity", "force")))
    scene.draw(1.0)
    k = scene.index(1.0)
    m = manipulability(scara, data["q"][k], "position")
    tip = scara.fk(data["q"][k])[:3, 3]
    for wire, kind in zip(scene.wires, ("velocity", "force"), strict=True):
        reach = max(np.linalg.norm(np.asarray(s).reshape(-1, 3) - tip, axis=1).max() for s in wire._segments3d)
        expected = min(scene.scales[kind] * getattr(m, kind).semi_axes.max(), 0.3 * scene.size)
        assert expected * np.cos(np.pi / 14) * np.cos(np.pi / 15) <= reach <= expected * (1 + 1e-9)
        assert wire.get_color()[0][:3] == pytest.approx(
            __import__("matplotlib").colors.to_rgb({"velocity": "tab:cyan", "force": "tab:orange"}[kind])
        )


@pytest.mark.e2e
def test_the_defaults_write_animation_gif_at_20_fps_and_an_upper_case_suffix_is_a_suffix(tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is in the test and video extras")
    result(tmp_path / "r", seconds=0.5)  # 11 frames to render, not 41: the defaults' rate is what is checked
    import os

    said = []
    old = os.umask(0o022)
    try:
        out = write(tmp_path / "r", progress=said.append)
    finally:
        os.umask(old)
    assert out == tmp_path / "r" / "animation.gif" and said == ["frame 11/11: t = 0.50 s"]  # 0.5 s at 20 fps
    assert out.stat().st_mode & 0o777 == 0o644  # the user's usual, not mkstemp's 0600
    gif = Image.open(out)  # Pillow merges repeated frames (the data is at 10 Hz) and adds up their time
    total = 0
    for i in range(gif.n_frames):
        gif.seek(i)
        total += gif.info["duration"]
    assert total == 11 * 50
    mp4 = write(tmp_path / "r", tmp_path / "new" / "A.MP4", fps=5)
    assert mp4.is_file() and mp4.read_bytes()[4:8] == b"ftyp"  # an MP4, in a folder made for it
    for fps, speed in ((0, 1), (1, 0)):
        with pytest.raises(WorkbenchError, match=f"got fps {fps:g}, speed {speed:g}"):
            write(tmp_path / "r", fps=fps, speed=speed)
    with pytest.raises(WorkbenchError, match=r"x\.avi: expected a \.gif or \.mp4 file name"):
        write(tmp_path / "r", tmp_path / "x.avi")


def test_a_field_over_phi_takes_the_first_poses_yaw(tmp_path, scara):
    data = result(tmp_path / "r", field=True)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    field = summary["potentials"]["field"]
    field["coordinates"] = ["x", "y", "phi"]
    field["terms"] = [{"center": [0.5, 0.2, 0.0], "amplitude": -2.0, "width": 0.3}]
    (tmp_path / "r" / "summary.json").write_text(json.dumps(summary))
    sim = (tmp_path / "r" / "sim.csv").read_text().replace("goal_y", "goal_y,goal_phi", 1).splitlines()
    (tmp_path / "r" / "sim.csv").write_text("\n".join([sim[0]] + [row + ",0" for row in sim[1:]]) + "\n")
    scene = Scene(load_motion(tmp_path / "r"))
    T = scara.fk(data["q"][0])
    assert np.allclose(scene.grid[:, 2], np.arctan2(T[1, 0], T[0, 0]))  # the yaw of the first pose
    assert np.allclose(scene.grid[:, 2], data["q"][0, 0] + data["q"][0, 1] + data["q"][0, 3])  # theta1+2+4


def test_a_blitted_frame_is_the_figure_drawn_whole(tmp_path):
    """The background copied and the moving artists drawn over it give the pixels of a full
    redraw (matplotlib drawing every artist), but for the legend's box over moving lines."""
    result(tmp_path / "r", contact=True)
    scene = Scene(load_motion(tmp_path / "r"))
    scene.draw(0.2)
    scene.render()  # the background of this view
    scene.draw(1.5)
    blitted = scene.render().astype(int)
    boxes = [ax.get_legend().get_window_extent() for ax in scene.fig.axes]  # where the frame has them
    for artist in (*scene._moving(), scene.title, *(a for c in scene.cursors for a in c[:2])):
        artist.set_animated(False)
    scene.fig.canvas.draw()
    whole = np.asarray(scene.fig.canvas.buffer_rgba())[..., :3].astype(int)
    y, x = scene.fig.bbox.height - np.arange(whole.shape[0])[:, None], np.arange(whole.shape[1])[None, :]
    outside = np.ones(whole.shape[:2], dtype=bool)
    boxes += [ax.get_legend().get_window_extent() for ax in scene.fig.axes]  # a "best" place moves with the cursor
    for box in boxes:
        outside &= ~((y >= box.y0 - 2) & (y <= box.y1 + 2) & (x >= box.x0 - 2) & (x <= box.x1 + 2))
    differ = np.abs(blitted - whole).max(axis=2) > 8
    assert differ[~outside].any()  # the full redraw does differ there: the mask is where it should be
    assert (differ & outside).sum() <= 5 and blitted.shape == (480, 1040, 3)


def test_a_gif_streamed_frame_by_frame_reads_back_as_its_frames(tmp_path):
    """Pillow's reader (not the writer) gives back each frame within the palette's error,
    the changed rectangle pasted over the last, and a repeated frame as one of twice the time."""
    from workbench.animate import GifStream

    frames = [np.full((40, 60, 3), 250, np.uint8) for _ in range(4)]
    frames[1][10:20, 5:15] = (214, 39, 40)  # a red block appears
    frames[2] = frames[1].copy()  # the same again
    frames[3][30:35, 40:58] = (148, 103, 189)  # a purple one later, the red one gone
    with open(tmp_path / "s.gif", "wb") as fp:
        gif = GifStream(fp, fps=10, swatches=np.array([[214, 39, 40], [148, 103, 189]]))
        for f in frames:
            gif.append(f)
        gif.close()
    im = Image.open(tmp_path / "s.gif")
    assert im.n_frames == 3 and gif.frames == 3
    durations = []
    for i, k in enumerate((0, 1, 3)):
        im.seek(i)
        durations.append(im.info["duration"])
        error = np.abs(np.asarray(im.convert("RGB"), dtype=int) - frames[k]).max(axis=2)
        assert error.max() <= 3  # the palette holds the first frame's and the swatches' colours
    assert durations == [100, 200, 100]


def test_size_and_dpi_set_the_pixels_and_bad_ones_are_one_line(tmp_path, capsys):
    result(tmp_path / "r", seconds=0.4)
    out = write(tmp_path / "r", fps=5, size="320x200", dpi=50)
    assert Image.open(out).size == (320, 200)
    assert main(["animate", str(tmp_path / "r"), "--fps", "5", "--dpi", "50"]) == 0
    assert Image.open(out).size == (320, 240)  # 6.4 x 4.8 inches at 50 dpi
    assert capsys.readouterr().err.strip() == "workbench: frame 3/3: t = 0.40 s"  # 3 frames: under a second
    for args, said in (
        (["--size", "320"], "expected a size as WIDTHxHEIGHT"),
        (["--size", "10x10"], "from 64 to 4096 pixels, got 10x10"),
        (["--dpi", "1"], "expected a dpi from 20 to 600"),
        (["--size", "321x200", "--out", str(tmp_path / "a.mp4")], "expected an even width and height"),
    ):
        assert main(["animate", str(tmp_path / "r"), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and said in err[0]


def test_a_result_written_with_the_old_column_names_reads_with_the_new_ones(tmp_path):
    """A sim.csv of before the _ref names (qd1, xd, fdz) reads back as q_ref1, x_ref, fz_ref."""
    from workbench.results import ResultFolder

    (tmp_path / "summary.json").write_text(json.dumps({"robot": {"model": "scara"}, "versions": {"workbench": "0"}}))
    (tmp_path / "sim.csv").write_text("t,q1,qd1,xd,fdz\n0,1,2,3,4\n1,5,6,7,8\n")
    columns = ResultFolder.from_folder(tmp_path).series("sim.csv", ("t", "q_ref1", "fz_ref"))
    assert set(columns) == {"t", "q1", "q_ref1", "x_ref", "fz_ref"}
    assert columns["q_ref1"].tolist() == [2.0, 6.0] and columns["fz_ref"].tolist() == [4.0, 8.0]


def test_flexible_links_are_drawn_bent_and_the_title_says_how_much(tmp_path, scara):
    """A result with link 2 flexible (its modal columns and the summary's link): the drawn
    skeleton is the rigid one up to link 2's root, link 2 runs through 4 points an element,
    its end moved by the tip deflection times the drawing's scale (the largest deflection a
    twentieth of the link: 1 mm on 0.5 m, x25), and the title says the scale."""
    from workbench.robots.beam import Beam

    folder = tmp_path / "flex"
    cols = result(folder)
    modal = Beam(0.5, 1190.0, 16.0, 4).modal(2)
    eta = np.column_stack([np.linspace(0.0, 1e-3, N), np.zeros(N)]) / modal.tip[0]  # the tip to 1 mm
    tip = eta @ modal.tip
    write_csv(
        folder / "sim.csv",
        {k: cols[k] for k in ("t", "q1", "q2", "q3", "q4")} | {"eta1": eta[:, 0], "eta2": eta[:, 1], "tip2": tip},
    )
    link = {
        "link": "theta2",
        "elements": 4,
        "modes": 2,
        "EI": 1190.0,
        "rho_A": 16.0,
        "damping_ratio": 0.0,
        "plane": "motion",
    }
    summary = json.loads((folder / "summary.json").read_text())
    summary["control"]["flexible"] = {"links": [link]}
    (folder / "summary.json").write_text(json.dumps(summary))
    motion = load_motion(folder)
    bent = motion.bent
    assert bent.scale == 25.0 and bent.points.shape == (N, 10 + 16, 3)
    rigid = scara.skeleton(motion.q)
    assert np.allclose(bent.points[:, :5], rigid[:, :5], atol=1e-12)  # base, joints 1 and 2
    assert np.linalg.norm(bent.points[-1, 21:] - rigid[-1, 5:], axis=1).min() > 0.02  # outboard: moved 25 mm
    end = bent.points[:, 20] - rigid[:, 5]  # link 2's last drawn point against the rigid end
    assert np.allclose(np.linalg.norm(end, axis=1), 25.0 * np.abs(tip), rtol=1e-9, atol=1e-15)
    assert np.allclose(bent.points[:, 20], bent.points[:, 21], atol=1e-15)  # the next joint hangs there
    assert np.array_equal(bent.origins, [2, 4, 22, 24])
    scene = Scene(motion)
    scene.draw(motion.t[-1])
    assert scene.title.get_text().endswith("deflection drawn x25")
