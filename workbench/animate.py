"""``workbench animate RESULT_DIR``: a result folder as a moving robot (GIF, or MP4 with
imageio-ffmpeg).

The robot is drawn from its model's skeleton (base, joint origins, end effector), so any
robot the workbench loads can be shown without meshes. The desired end-effector path (the
plan) is drawn dashed, the actual one as a trail. Where the result has torques (control),
each joint is coloured green to red by |tau| / tau_max, as in the report's videos.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .csvdata import read_columns
from .errors import WorkbenchError

SERIES = ("sim.csv", "ik.csv", "plan_joints.csv")  # the first one a result has is animated


@dataclass(frozen=True)
class Motion:
    """What an animation shows: joint positions q (N, n) at times t, the robot, and where
    they exist the torque ratio |tau| / tau_max (N, n) and the desired path (M, 3)."""

    robot: object
    t: np.ndarray
    q: np.ndarray
    load: np.ndarray | None
    desired: np.ndarray | None
    source: str


def load_motion(folder: str | Path) -> Motion:
    """The motion of a result folder; one clear error when it is not one or has none."""
    from . import robots

    folder = Path(folder)
    summary_path = folder / "summary.json"
    if not summary_path.is_file():
        raise WorkbenchError(f"{folder}: not a result folder (no summary.json)")
    try:
        summary = json.loads(summary_path.read_text())
        model = summary["robot"]["model"]
    except (ValueError, KeyError, TypeError):
        raise WorkbenchError(f"{summary_path}: no robot model recorded (a result of an older workbench?)") from None
    source = next((name for name in SERIES if (folder / name).is_file()), None)
    if source is None:
        raise WorkbenchError(f"{folder}: nothing to animate (no joint motion: {', '.join(SERIES)})")
    robot = robots.load(model, summary["robot"].get("ee_frame"))
    n = robot.n
    columns = read_columns(folder / source, ["t", *(f"q{i + 1}" for i in range(n))], "animate")
    t = np.asarray(columns["t"], dtype=float)
    q = np.column_stack([columns[f"q{i + 1}"] for i in range(n)])
    load = None
    if all(f"tau{i + 1}" in columns for i in range(n)):
        tau_max = np.asarray(summary.get("control", {}).get("tau_max") or robot.limits.tau_max, dtype=float)
        tau = np.column_stack([columns[f"tau{i + 1}"] for i in range(n)])
        load = np.clip(np.abs(tau) / tau_max, 0.0, 1.0)
    desired = None
    if (folder / "plan.csv").is_file():
        plan = read_columns(folder / "plan.csv", ["x", "y", "z"], "animate")
        desired = np.column_stack([plan["x"], plan["y"], plan["z"]])
    return Motion(robot=robot, t=t, q=q, load=load, desired=desired, source=source)


def frame_times(motion: Motion, fps: float, speed: float) -> np.ndarray:
    """The result's time of each frame: ``speed`` seconds of motion per second of video."""
    t0, t1 = float(motion.t[0]), float(motion.t[-1])
    count = int(np.floor((t1 - t0) * fps / speed)) + 1
    return t0 + np.arange(count) * speed / fps


class Scene:
    """One figure drawn once and updated per frame (only the moving artists change)."""

    def __init__(self, motion: Motion, size: tuple[float, float] = (6.4, 4.8), dpi: int = 100):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from .plots import equal_3d

        self.motion = motion
        robot = motion.robot
        self.fig = plt.figure(figsize=size, dpi=dpi)
        self.ax = self.fig.add_subplot(projection="3d")
        self.ax.computed_zorder = False  # drawn in the order added: the end effector on top
        every = max(1, len(motion.q) // 400)
        skeletons = robot.skeleton(motion.q[::every])
        self.trail = robot.fk(motion.q)[:, :3, 3]
        extent = [skeletons.reshape(-1, 3), self.trail]
        if motion.desired is not None:
            self.ax.plot(*motion.desired.T, color="0.5", ls="--", lw=1, label="desired")
            extent.append(motion.desired)
        equal_3d(self.ax, np.concatenate(extent))
        self.ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        (self.path,) = self.ax.plot([], [], [], color="tab:blue", lw=1.2, label="actual")
        (self.links,) = self.ax.plot([], [], [], color="0.25", lw=3)
        self.joints = self.ax.scatter([], [], [], s=40, depthshade=False)
        (self.tip,) = self.ax.plot([], [], [], "o", color="tab:red", ms=8, label="end effector")
        self.title = self.ax.set_title("")
        self.ax.legend(loc="upper left", fontsize=7)
        self.cmap = plt.get_cmap("RdYlGn_r")

    def index(self, t: float) -> int:
        return int(min(np.searchsorted(self.motion.t, t - 1e-9), len(self.motion.t) - 1))

    def draw(self, t: float) -> None:
        """The scene at the result's time ``t``."""
        m = self.motion
        k = self.index(t)
        sk = m.robot.skeleton(m.q[k])
        self.links.set_data_3d(sk[:, 0], sk[:, 1], sk[:, 2])
        origins = sk[2:-1:2]  # each joint's origin after its own motion
        self.joints._offsets3d = (origins[:, 0], origins[:, 1], origins[:, 2])
        colours = self.cmap(m.load[k]) if m.load is not None else np.tile([0.4, 0.4, 0.4, 1.0], (len(origins), 1))
        self.joints.set_facecolor(colours)
        self.joints.set_edgecolor("k")
        self.path.set_data_3d(*self.trail[: k + 1].T)
        self.tip.set_data_3d([self.trail[k, 0]], [self.trail[k, 1]], [self.trail[k, 2]])
        load = "" if m.load is None else f", joints green to red by |tau|/tau_max (max {m.load[k].max():.2f})"
        self.title.set_text(f"{m.robot.name}: t = {m.t[k]:.2f} s{load}")

    def pixel(self, point: np.ndarray) -> tuple[float, float]:
        """Where a 3-D point lands in the rendered frame (pixels from the top left)."""
        from mpl_toolkits.mplot3d import proj3d

        self.fig.canvas.draw()
        x, y, _ = proj3d.proj_transform(*point, self.ax.get_proj())
        px, py = self.ax.transData.transform((x, y))
        return float(px), float(self.fig.bbox.height - py)


def write(
    folder: str | Path,
    out: str | Path | None = None,
    fps: float = 20.0,
    speed: float = 1.0,
    progress: Callable[[str], None] = lambda message: None,
) -> Path:
    """Write the animation of a result folder (default ``FOLDER/animation.gif``): a GIF, or
    an MP4 when ``out`` ends in .mp4 (needs imageio-ffmpeg). Written whole or not at all."""
    if not fps > 0 or not speed > 0:
        raise WorkbenchError(f"expected fps and speed > 0, got fps {fps:g}, speed {speed:g}")
    folder = Path(folder)
    motion = load_motion(folder)
    out = Path(out) if out else folder / "animation.gif"
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise WorkbenchError(f"{out}: expected a .gif or .mp4 file name")
    import matplotlib.animation as animation

    if suffix == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            raise WorkbenchError("an MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or write a .gif") from None
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps)
    else:
        writer = animation.PillowWriter(fps=fps)
    times = frame_times(motion, fps, speed)
    scene = Scene(motion)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=suffix)
    os.close(fd)
    try:
        with writer.saving(scene.fig, tmp, dpi=scene.fig.dpi):
            for i, t in enumerate(times):
                scene.draw(t)
                writer.grab_frame()
                progress(f"frame {i + 1}/{len(times)}: t = {t:.2f} s")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
