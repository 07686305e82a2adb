"""``workbench animate RESULT_DIR``: a result folder as a moving robot (GIF, or MP4 with
imageio-ffmpeg).

The robot is drawn from its model's skeleton (base, joint origins, end effector), so any
robot the workbench loads can be shown without meshes. The desired end-effector path (the
plan) is drawn dashed, the actual one as a trail. Where the result has torques (control),
each joint is coloured green to red by |tau| / tau_max, as in the report's videos.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import WorkbenchError, one_line
from .results import current_umask, dangling_link
from .stages.base import joint_columns
from .tasks import yaw

SERIES = ("sim.csv", "ik.csv", "plan_joints.csv")  # the first one a result has is animated
ELLIPSOIDS = ("velocity", "force", "dynamic")
COLOURS = {"velocity": "tab:cyan", "force": "tab:orange", "dynamic": "tab:green"}  # the trail is tab:blue
DWELL_S, MOVE_S = 0.5, 1.5  # a manipulability result: rest at each point, then move to the next
MIN_FPS, MAX_FPS = 0.1, 120.0  # frames per second: a GIF holds a frame 655 s at most, and 1/100 s at least
MIN_SPEED, MAX_SPEED = 1e-3, 1e3  # seconds of motion per second of video
MAX_FRAMES = 10_000  # of one video: at 20 fps, 8 minutes (a frame takes about 10 ms to draw)
DPI = 100.0  # pixels per inch of the figure: 640 x 480 pixels, 1040 x 480 with the time plots
MIN_DPI, MAX_DPI = 20.0, 600.0
MIN_PIXELS, MAX_PIXELS = 64, 4096  # of a frame's width and height
# |tau| / tau_max from 0 to 1: green, amber, red, each dark enough to see on white (RdYlGn's
# middle is a pale yellow that vanished on the white background)
LOAD_COLOURS = ("#1a9641", "#e0a000", "#d7191c")


@dataclass(frozen=True)
class Contact:
    """The compliant planes (point, normal) and the contact force on the tip f (N, 3) [N]."""

    planes: tuple[tuple[np.ndarray, np.ndarray], ...]
    force: np.ndarray
    desired: np.ndarray | None  # f_d (N, 3), where a force law had one


@dataclass(frozen=True)
class Potential:
    """The field of a potentials result, its goal along the motion (N, m) and U (N,) [J]."""

    field: object
    goal: np.ndarray
    U: np.ndarray | None
    rest: np.ndarray  # the tip's first pose (x, y, z, phi): the field's other coordinates


@dataclass(frozen=True)
class Motion:
    """What an animation shows: joint positions q (N, n) at times t, the robot, and where
    they exist the torque ratio |tau| / tau_max (N, n), the desired path (M, 3), the contact,
    the potential field and the manipulability ellipsoids to draw at the tip."""

    robot: object
    t: np.ndarray
    q: np.ndarray
    load: np.ndarray | None
    desired: np.ndarray | None
    source: str
    contact: Contact | None = None
    potential: Potential | None = None
    ellipsoids: tuple[str, ...] = ()
    scale: dict | None = None  # [m] per unit of each ellipsoid kind; None: fitted to the scene
    bent: Bent | None = None  # the flexible links' shapes, where the result has them


@dataclass(frozen=True)
class Bent:
    """A robot with flexible links drawn bent: its skeletons (N, P, 3) with the deflection
    drawn ``scale`` times its size (so that millimetres show on a metre of arm), and which
    of the P points are joint origins."""

    points: np.ndarray
    origins: np.ndarray
    scale: float


def _bent(summary: dict, columns: dict, robot, q: np.ndarray, result, source: str) -> Bent | None:
    """The flexible links' skeletons of a control result with modal columns (eta1, ...): the
    deflection drawn so that the largest is a twentieth of the longest flexible link."""
    links = (
        (summary.get("control") or {}).get("flexible", {}).get("links")
        if isinstance(summary.get("control"), dict)
        else None
    )
    if not links:
        return None
    from .controllers.flexible import FlexibleArm

    arm = FlexibleArm.described(robot, links)
    names = [f"eta{i + 1}" for i in range(arm.m)] + [f"tip{k.joint + 1}" for k in arm.links]
    more = result.series(source, tuple(names), "animate")
    eta = np.column_stack([more[f"eta{i + 1}"] for i in range(arm.m)])
    tip = np.column_stack([more[f"tip{k.joint + 1}"] for k in arm.links])
    reach = max(k.beam.length for k in arm.links)
    peak = float(np.abs(tip).max())
    scale = float(max(1.0, np.floor(0.05 * reach / peak))) if peak > 0 else 1.0
    f = arm.skeleton.map(len(q))
    P, J = f(np.column_stack([q, scale * eta]).T)
    points = np.array(P).reshape(3, len(q), -1).transpose(1, 2, 0)
    return Bent(points, np.flatnonzero(np.array(J)[0, : points.shape[1]] > 0), scale)


def _result(folder: Path):
    from .results import ResultFolder

    result = ResultFolder.from_folder(folder)
    robot = result.summary.get("robot")
    if not isinstance(robot, dict) or not isinstance(robot.get("model"), str):
        raise WorkbenchError(f"{folder / 'summary.json'}: no robot model recorded (a result of an older workbench?)")
    return result


def _point_tour(points: list) -> tuple[np.ndarray, np.ndarray]:
    """Times and joints that rest at each configuration, then move to the next (smoothstep)."""
    qs = np.array([p["q"] for p in points], dtype=float)
    rate = 50.0
    q = [np.tile(qs[0], (int(DWELL_S * rate), 1))]
    for a, b in zip(qs[:-1], qs[1:], strict=True):
        s = np.arange(1, int(MOVE_S * rate) + 1) / (MOVE_S * rate)
        blend = s * s * (3 - 2 * s)
        q += [a + blend[:, None] * (b - a), np.tile(b, (int(DWELL_S * rate), 1))]
    q = np.concatenate(q)
    return np.arange(len(q)) / rate, q


def load_motion(folder: str | Path, ellipsoids: tuple[str, ...] | None = None) -> Motion:
    """The motion of a result folder; one clear error when it is not one or has none.
    ``ellipsoids``: the kinds to draw at the tip (default: all three for a manipulability
    result, none otherwise)."""
    from . import robots

    folder = Path(folder)
    result = _result(folder)
    summary = result.summary
    bad = sorted(set(ellipsoids or ()) - set(ELLIPSOIDS))
    if bad:
        raise WorkbenchError(f"unknown ellipsoid kind {bad[0]!r}: expected some of {', '.join(ELLIPSOIDS)}")
    source = next((name for name in SERIES if result.has(name)), None)
    tour = summary.get("manipulability", {}).get("points") if isinstance(summary.get("manipulability"), dict) else None
    if source is None and not tour:
        raise WorkbenchError(f"{folder}: nothing to animate (no joint motion: {', '.join(SERIES)})")
    robot = robots.load_described(summary["robot"])
    n = robot.n
    if source is None:
        t, q = _point_tour(tour)
        scale = summary["manipulability"].get("plot_scale_m_per_unit")
        return Motion(
            robot,
            t,
            q,
            None,
            None,
            "manipulability",
            ellipsoids=ELLIPSOIDS if ellipsoids is None else ellipsoids,
            scale=scale,
        )
    columns = result.series(source, ("t", *joint_columns(n, ("q",))), "animate")
    t = np.asarray(columns["t"], dtype=float)
    q = np.column_stack([columns[f"q{i + 1}"] for i in range(n)])
    load = None
    if all(f"tau{i + 1}" in columns for i in range(n)):
        tau_max = np.asarray(summary.get("control", {}).get("tau_max") or robot.limits.tau_max, dtype=float)
        tau = np.column_stack([columns[f"tau{i + 1}"] for i in range(n)])
        load = np.clip(np.abs(tau) / tau_max, 0.0, 1.0)
    desired = None
    if result.has("plan.csv"):
        plan = result.series("plan.csv", ("x", "y", "z"), "animate")
        desired = np.column_stack([plan["x"], plan["y"], plan["z"]])
    return Motion(
        robot=robot,
        t=t,
        q=q,
        load=load,
        desired=desired,
        source=source,
        contact=_contact(summary, columns),
        potential=_potential(summary, columns, robot, q[0]),
        ellipsoids=tuple(ellipsoids or ()),
        bent=_bent(summary, columns, robot, q, result, source) if source == "sim.csv" else None,
    )


def _contact(summary: dict, columns: dict) -> Contact | None:
    from .controllers.environment import planes_of

    planes = planes_of(summary.get("control", {}).get("environment") or {})
    if not planes or not all(k in columns for k in ("fx", "fy", "fz")):
        return None
    force = np.column_stack([columns["fx"], columns["fy"], columns["fz"]])
    desired = None
    if all(k in columns for k in ("fx_ref", "fy_ref", "fz_ref")):
        desired = np.column_stack([columns["fx_ref"], columns["fy_ref"], columns["fz_ref"]])
        desired = desired if np.any(desired) else None
    return Contact(planes, force, desired)


def _potential(summary: dict, columns: dict, robot, q0: np.ndarray) -> Potential | None:
    from .ocp.potentials import Field

    spec = summary.get("potentials", {}).get("field")
    if not spec:
        return None
    field = Field.from_json(spec)
    names = [f"goal_{c}" for c in field.coordinates]
    N = len(columns["t"])
    if all(k in columns for k in names):
        goal = np.column_stack([columns[k] for k in names])
    else:
        goal = np.tile(field.goal_center if field.goal >= 0 else np.zeros(field.m), (N, 1))
    T = robot.fk(q0)
    rest = np.array([*T[:3, 3], yaw(T[None, :3, :3])[0]])  # x, y, z, phi of the first pose
    U = np.asarray(columns["U"], dtype=float) if "U" in columns else None
    return Potential(field, goal, U, rest)


def check_rates(fps: float, speed: float) -> None:
    """Raise unless ``fps`` lies in [MIN_FPS, MAX_FPS] and ``speed`` in [MIN_SPEED, MAX_SPEED]."""
    if not fps > 0 or not speed > 0:
        raise WorkbenchError(f"expected fps and speed > 0, got fps {fps:g}, speed {speed:g}")
    if not MIN_FPS <= fps <= MAX_FPS:
        raise WorkbenchError(f"expected fps from {MIN_FPS:g} to {MAX_FPS:g} frames per second, got fps {fps:g}")
    if not MIN_SPEED <= speed <= MAX_SPEED:
        raise WorkbenchError(
            f"expected a speed from {MIN_SPEED:g} to {MAX_SPEED:g} seconds of motion per second of video, "
            f"got speed {speed:g}"
        )


def frame_times(motion: Motion, fps: float, speed: float) -> np.ndarray:
    """The result's time of each frame: ``speed`` seconds of motion per second of video. A
    motion is at least two frames and at most :data:`MAX_FRAMES` (a motion of one instant, one)."""
    check_rates(fps, speed)
    t0, t1 = float(motion.t[0]), float(motion.t[-1])
    frames = (t1 - t0) * fps / speed
    if frames >= MAX_FRAMES:
        raise WorkbenchError(
            f"expected at most {MAX_FRAMES:,} frames, got {frames:.4g} ({t1 - t0:.4g} s of motion at speed "
            f"{speed:g} and {fps:g} fps): a higher speed or a lower fps"
        )
    count = int(np.floor(frames)) + 1
    if count < 2 and t1 > t0:
        raise WorkbenchError(
            f"expected at least 2 frames, got 1 ({t1 - t0:.4g} s of motion at speed {speed:g} and {fps:g} fps): "
            "a lower speed or a higher fps"
        )
    return t0 + np.arange(count) * speed / fps


def plane_square(point: np.ndarray, normal: np.ndarray, around: np.ndarray, half: float) -> np.ndarray:
    """The corners (4, 3) of a square of the plane centred under ``around``'s mean."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    c = around.mean(axis=0)
    c = c - ((c - point) @ normal) * normal
    return np.array([c + half * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def _azimuth(trail: np.ndarray) -> float:
    """A camera azimuth [deg] 60 deg off the path's main horizontal direction, so that a path
    is never seen end on (matplotlib's default, -60, is this for a path along x)."""
    xy = trail[:, :2] - trail[:, :2].mean(axis=0)
    if not np.any(xy):
        return -60.0
    direction = np.linalg.svd(xy, full_matrices=False)[2][0]
    return float(np.degrees(np.arctan2(direction[1], direction[0]))) % 180.0 - 60.0


class Scene:
    """One figure drawn once and updated per frame (only the moving artists change). A
    contact, a field or ellipsoids add a time plot beside the robot, with a cursor."""

    def __init__(self, motion: Motion, dpi: float = DPI, size: tuple[int, int] | None = None):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from .plots import equal_3d

        self.motion = motion
        robot = motion.robot
        self.series = self._series()
        inches = (10.4, 4.8) if self.series else (6.4, 4.8)
        if size is not None:  # pixels: the layout is the same, the text dpi / 100 times its usual size
            inches = (size[0] / dpi, size[1] / dpi)
        self.fig = plt.figure(figsize=inches, dpi=dpi)
        self.background = None  # the frame without its moving artists, rendered once (blitting)
        # the cube a little smaller than its box, so that no axis label falls off the frame
        self.ax = self.fig.add_axes([0.0, 0.0, 0.58, 0.93] if self.series else [0.0, 0.0, 1.0, 0.93], projection="3d")
        self.ax.computed_zorder = False  # drawn in the order added: the end effector on top
        every = max(1, len(motion.q) // 400)
        skeletons = motion.bent.points[::every] if motion.bent is not None else robot.skeleton(motion.q[::every])
        self.trail = robot.fk(motion.q)[:, :3, 3]
        extent = [skeletons.reshape(-1, 3), self.trail]
        if motion.desired is not None:
            self.ax.plot(*motion.desired.T, color="0.5", ls="--", lw=1, label="desired")
            extent.append(motion.desired)
        self.planes = []
        if motion.contact is not None:
            reach = float(np.ptp(np.concatenate(extent), axis=0).max())
            self.planes = [plane_square(p, n, self.trail, 0.35 * reach) for p, n in motion.contact.planes]
            extent += self.planes
        points = np.concatenate(extent)
        self.size = float((points.max(axis=0) - points.min(axis=0)).max())
        equal_3d(self.ax, points)
        self.ax.set_box_aspect((1, 1, 1), zoom=0.88)
        self.ax.view_init(elev=30, azim=_azimuth(self.trail))
        self.ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        self.field_artists: list = []
        self.drawn_goal = None
        if motion.potential is not None:
            self._field_setup()
        if self.planes:
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            for corners in self.planes:
                self.ax.add_collection3d(
                    Poly3DCollection([corners], facecolor="tab:cyan", edgecolor="tab:cyan", alpha=0.2)
                )
        label = "tip path" if motion.source == "manipulability" else "actual"
        (self.path,) = self.ax.plot([], [], [], color="tab:blue", lw=1.2, label=label)
        (self.links,) = self.ax.plot([], [], [], color="0.25", lw=3)
        self.joints = self.ax.scatter([], [], [], s=55, depthshade=False, linewidths=0.8, zorder=3)  # over the links
        (self.tip,) = self.ax.plot([], [], [], "o", color="tab:red", ms=8, label="end effector", zorder=10)
        self.arrow = None
        if motion.contact is not None:
            peak = float(np.linalg.norm(motion.contact.force, axis=1).max())
            self.force_scale = 0.25 * self.size / peak if peak > 0 else 0.0
            label = f"contact force on the tip ({peak:.3g} N = {peak * self.force_scale:.3g} m)"
            (self.arrow,) = self.ax.plot([], [], [], "-", color="tab:purple", lw=2.5, label=label)
            (self.arrow_head,) = self.ax.plot([], [], [], "o", color="tab:purple", ms=4)
        self.wires: list = []
        if motion.ellipsoids:
            self._ellipsoid_setup()
        self.title = self.fig.suptitle("", fontsize=10)
        self.legend = self.ax.legend(loc="upper left", fontsize=7)
        from matplotlib.colors import LinearSegmentedColormap

        self.cmap = LinearSegmentedColormap.from_list("load", LOAD_COLOURS)
        self.cursors = []
        if self.series:
            self._panels(plt)
        for artist in (*self._moving(), self.title, *(a for cursor in self.cursors for a in cursor[:2])):
            artist.set_animated(True)  # left out of the background, drawn over it in each frame

    def _moving(self) -> list:
        """The robot axes' artists a frame changes, in the order the axes would draw them
        (by zorder, then as added)."""
        names = ("goal_marker", "path", "links", "joints", "tip", "arrow", "arrow_head")
        artists = [getattr(self, name) for name in names if getattr(self, name, None) is not None]
        return sorted([*artists, *self.wires], key=lambda a: a.get_zorder())

    # -- the time plots beside the robot ---------------------------------------------------
    def _series(self) -> list[tuple[str, list[tuple[str, np.ndarray]]]]:
        """(y label, [(label, values (N,))]) of each panel beside the robot."""
        m = self.motion
        panels = []
        if m.contact is not None:
            normal = m.contact.planes[0][1]
            lines = [("f . n (contact)", m.contact.force @ normal)]
            if m.contact.desired is not None:
                lines.append(("f_d . n", m.contact.desired @ normal))
            panels.append(("normal force [N]", lines))
        if m.potential is not None and m.potential.U is not None:
            panels.append(("U [J]", [("field potential at the tip", m.potential.U)]))
        if m.ellipsoids:
            from .manipulability import task_jacobian

            J = task_jacobian(m.robot.jacobian(m.q), "position")
            w = np.sqrt(np.maximum(np.linalg.det(J @ J.transpose(0, 2, 1)), 0.0))
            panels.append(("w (position task)", [("w = sqrt(det J J^T)", w)]))
        return panels

    def _panels(self, plt) -> None:
        count = len(self.series)
        height = 0.78 / count
        for i, (ylabel, lines) in enumerate(self.series):
            ax = self.fig.add_axes([0.64, 0.12 + (count - 1 - i) * height, 0.33, height - 0.08])
            for j, (label, y) in enumerate(lines):
                ax.plot(
                    self.motion.t, y, lw=1.2, color=("tab:purple", "0.4")[j % 2], ls=("-", "--")[j % 2], label=label
                )
            ax.set_ylabel(ylabel, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
            if i == count - 1:
                ax.set_xlabel("t [s]", fontsize=8)
            cursor = ax.axvline(self.motion.t[0], color="tab:red", lw=1)
            (dot,) = ax.plot([], [], "o", color="tab:red", ms=4)
            self.cursors.append((cursor, dot, lines[0][1]))

    # -- the potential field ---------------------------------------------------------------
    def _field_setup(self) -> None:
        p = self.motion.potential
        coords = p.field.coordinates
        if not {"x", "y"} <= set(coords):
            return  # a field over other coordinates is shown by its time plot only
        lo, hi = self.trail[:, :2].min(axis=0), self.trail[:, :2].max(axis=0)
        centres = np.array([t.center for t in p.field.terms])[:, [coords.index("x"), coords.index("y")]]
        lo, hi = np.minimum(lo, centres.min(axis=0)), np.maximum(hi, centres.max(axis=0))
        pad = 0.15 * max(float((hi - lo).max()), 0.1)
        X, Y = np.meshgrid(np.linspace(lo[0] - pad, hi[0] + pad, 60), np.linspace(lo[1] - pad, hi[1] + pad, 60))
        grid = np.tile(p.rest[[("x", "y", "z", "phi").index(c) for c in coords]], (X.size, 1))
        grid[:, coords.index("x")], grid[:, coords.index("y")] = X.ravel(), Y.ravel()
        self.grid, self.X, self.Y = grid, X, Y
        self.U = p.field.functions()[0].map(X.size)
        self.field_z = float(self.trail[:, 2].mean())
        for t in p.field.terms:
            if not t.attracts:
                c = t.center
                self.ax.plot([c[coords.index("x")]], [c[coords.index("y")]], [self.field_z], "x", color="k", ms=6)
        (self.goal_marker,) = self.ax.plot([], [], [], "*", color="gold", mec="k", ms=12, label="goal")

    def _draw_field(self, k: int) -> None:
        p = self.motion.potential
        if not hasattr(self, "U"):
            return
        goal = p.goal[k]
        if self.drawn_goal is None or np.any(np.abs(goal - self.drawn_goal) > 1e-3 * self.size):
            for artist in self.field_artists:
                artist.remove()
            values = np.asarray(self.U(self.grid.T, np.tile(goal, (self.X.size, 1)).T)).reshape(self.X.shape)
            self.field_artists = [
                self.ax.contourf(
                    self.X,
                    self.Y,
                    values,
                    levels=16,
                    zdir="z",
                    offset=self.field_z,
                    cmap="coolwarm",
                    alpha=0.45,
                    zorder=0,
                )
            ]
            self.drawn_goal = goal
            self.background = None  # the field is still: drawn into the background, again when it moves
        coords = p.field.coordinates
        self.goal_marker.set_data_3d([goal[coords.index("x")]], [goal[coords.index("y")]], [self.field_z])

    # -- manipulability ellipsoids at the tip ---------------------------------------------
    def _ellipsoid_setup(self) -> None:
        from .manipulability import manipulability

        m = self.motion
        if m.scale:
            self.scales = {k: float(m.scale[k]) for k in m.ellipsoids}
        else:  # fitted: the largest semi-axis along the motion drawn at a fifth of the scene
            every = max(1, len(m.q) // 40)
            samples = [manipulability(m.robot, q, "position") for q in m.q[::every]]
            self.scales = {}
            for kind in m.ellipsoids:
                axes = np.concatenate([getattr(s, kind).semi_axes for s in samples])
                top = float(axes[np.isfinite(axes)].max(initial=0.0))
                self.scales[kind] = 0.2 * self.size / top if top > 0 else 1.0
        for kind in m.ellipsoids:
            self.ax.plot([], [], [], color=COLOURS[kind], lw=1, label=f"{kind} (1 unit = {self.scales[kind]:.3g} m)")

    def _draw_ellipsoids(self, k: int) -> None:
        from .manipulability import ellipsoid_surface, manipulability

        for wire in self.wires:
            wire.remove()
        self.wires = []
        result = manipulability(self.motion.robot, self.motion.q[k], "position")
        tip = self.trail[k]
        for kind in self.motion.ellipsoids:
            s = ellipsoid_surface(getattr(result, kind), self.scales[kind], clip=0.3 * self.size, n=16) + tip
            wire = self.ax.plot_wireframe(s[..., 0], s[..., 1], s[..., 2], color=COLOURS[kind], lw=0.6, alpha=0.8)
            wire.set_animated(True)
            self.wires.append(wire)

    # -- one frame -------------------------------------------------------------------------
    def index(self, t: float) -> int:
        return int(min(np.searchsorted(self.motion.t, t - 1e-9), len(self.motion.t) - 1))

    def draw(self, t: float) -> None:
        """The scene at the result's time ``t``."""
        m = self.motion
        k = self.index(t)
        sk = m.bent.points[k] if m.bent is not None else m.robot.skeleton(m.q[k])
        self.links.set_data_3d(sk[:, 0], sk[:, 1], sk[:, 2])
        origins = sk[m.bent.origins] if m.bent is not None else sk[2:-1:2]  # each joint's origin after its motion
        self.joints._offsets3d = (origins[:, 0], origins[:, 1], origins[:, 2])
        colours = self.cmap(m.load[k]) if m.load is not None else np.tile([0.4, 0.4, 0.4, 1.0], (len(origins), 1))
        self.joints.set_facecolor(colours)
        self.joints.set_edgecolor("k")
        self.path.set_data_3d(*self.trail[: k + 1].T)
        self.tip.set_data_3d([self.trail[k, 0]], [self.trail[k, 1]], [self.trail[k, 2]])
        if self.arrow is not None:
            end = self.trail[k] + self.force_scale * m.contact.force[k]
            self.arrow.set_data_3d(*np.stack([self.trail[k], end]).T)
            self.arrow_head.set_data_3d([end[0]], [end[1]], [end[2]])
        if m.potential is not None:
            self._draw_field(k)
        if m.ellipsoids:
            self._draw_ellipsoids(k)
        for cursor, dot, y in self.cursors:
            cursor.set_xdata([m.t[k], m.t[k]])
            dot.set_data([m.t[k]], [y[k]])
        load = "" if m.load is None else f", joints green to red by |tau|/tau_max (max {m.load[k].max():.2f})"
        bent = f", deflection drawn x{m.bent.scale:g}" if m.bent is not None and m.bent.scale != 1 else ""
        self.title.set_text(f"{m.robot.name}: t = {m.t[k]:.2f} s{load}{bent}")

    def swatches(self) -> np.ndarray:
        """Colours (K, 3) a frame may show that the first may not: the joints' load colours and
        the moving artists', each also half blended into white (their antialiased edges)."""
        from matplotlib.colors import to_rgb

        names = ["tab:red", "tab:blue", "tab:purple", "gold", "0.25", *COLOURS.values()]
        solid = np.array([*self.cmap(np.linspace(0.0, 1.0, 12))[:, :3], *(to_rgb(c) for c in names)])
        return np.round(255 * np.concatenate([solid, 0.5 * (solid + 1.0)])).astype(np.uint8)

    def render(self) -> np.ndarray:
        """The frame :meth:`draw` set up, as RGB pixels (H, W, 3): the still background
        (axes, panes, ticks, the desired path, planes, field, time plots) is rendered once and
        copied, and only the moving artists are drawn over it (mplot3d's full redraw of the
        axes took about 70 ms a frame; this about 10)."""
        canvas = self.fig.canvas
        if self.background is None:
            canvas.draw()
            self.background = canvas.copy_from_bbox(self.fig.bbox)
            for ax in self.fig.axes[1:]:  # a time plot's legend stays where "best" put it first
                box = ax.get_legend().get_window_extent().transformed(ax.transAxes.inverted())
                ax.get_legend().set_loc((box.x0, box.y0))
            # the legend as the background has it, pasted back over what moves under it (a
            # legend drawn each frame cost 30 ms: its text is laid out again every time)
            self.legend_pixels = canvas.copy_from_bbox(self.legend.get_window_extent(canvas.get_renderer()))
        else:
            canvas.restore_region(self.background)
        renderer = canvas.get_renderer()
        pasted = False
        for artist in self._moving():
            if not pasted and artist.get_zorder() > self.legend.get_zorder():
                canvas.restore_region(self.legend_pixels)
                pasted = True
            if hasattr(artist, "do_3d_projection"):  # collections project in draw() only after this
                artist.do_3d_projection()
            artist.draw(renderer)
        if not pasted:
            canvas.restore_region(self.legend_pixels)
        for cursor, dot, _ in self.cursors:
            cursor.draw(renderer)
            dot.draw(renderer)
        self.title.draw(renderer)
        return np.asarray(canvas.buffer_rgba())[..., :3]

    def close(self) -> None:
        """Let the figure go (pyplot keeps every figure until it is closed)."""
        import matplotlib.pyplot as plt

        plt.close(self.fig)

    def pixel(self, point: np.ndarray) -> tuple[float, float]:
        """Where a 3-D point lands in the rendered frame (pixels from the top left)."""
        from mpl_toolkits.mplot3d import proj3d

        self.render()
        x, y, _ = proj3d.proj_transform(*point, self.ax.get_proj())
        px, py = self.ax.transData.transform((x, y))
        return float(px), float(self.fig.bbox.height - py)


class GifStream:
    """A GIF written frame by frame, so that memory holds two frames, not the video (Pillow's
    ``save_all`` keeps every frame until the end: 1 GB for 30 s at 20 fps). As Pillow writes
    one, only the rectangle that changed is stored and a frame equal to the one before adds
    its time to it. One palette for all frames: the first frame's 256 colours (median cut)
    with ``swatches`` (K, 3), colours that may appear later (a joint turning red), mapped to
    without dithering (0.6 ms a frame; a palette of each frame's own took 25 ms)."""

    def __init__(self, fp, fps: float, swatches: np.ndarray | None = None):
        self.fp, self.ms = fp, 1000.0 / fps
        self.swatches = np.zeros((0, 3), dtype=np.uint8) if swatches is None else np.asarray(swatches, np.uint8)
        self.palette = None  # a "P" image whose palette every frame is mapped to
        self.pending = None  # [RGB image, its palette image, duration [ms]]: written when the next differs
        self.previous = None  # the last RGB image written
        self.frames = 0

    def _make_palette(self, rgb: np.ndarray) -> None:
        from PIL import Image

        height, width = rgb.shape[:2]
        source = rgb
        if len(self.swatches):  # a band below the frame, each colour a block of it (median cut weighs by area)
            band = np.repeat(self.swatches[None, :, :], max(8, height // 8), axis=0)
            band = np.repeat(band, max(1, width // len(self.swatches)), axis=1)
            source = np.concatenate([rgb, np.pad(band, ((0, 0), (0, width - band.shape[1]), (0, 0)), mode="edge")])
        self.palette = Image.fromarray(np.ascontiguousarray(source)).convert("P", palette=Image.Palette.ADAPTIVE)

    def append(self, rgb: np.ndarray) -> None:
        from PIL import Image, ImageChops

        if self.palette is None:
            self._make_palette(rgb)
        image = Image.fromarray(np.ascontiguousarray(rgb))
        if self.pending is not None:
            if ImageChops.difference(image, self.pending[0]).getbbox() is None:
                self.pending[2] += self.ms
                return
            self._flush()
        self.pending = [image, image.quantize(palette=self.palette, dither=Image.Dither.NONE), self.ms]

    def _flush(self) -> None:
        from PIL import GifImagePlugin, ImageChops

        image, paletted, ms = self.pending
        duration = int(round(ms / 10)) * 10  # GIF counts hundredths of a second
        if self.previous is None:
            header, _ = GifImagePlugin.getheader(paletted, info={"loop": 0, "duration": duration})
            parts = [*header, *GifImagePlugin.getdata(paletted, (0, 0), duration=duration)]
        else:
            box = ImageChops.difference(image, self.previous).getbbox() or (0, 0, 1, 1)
            part = paletted.crop(box)
            parts = GifImagePlugin.getdata(part, box[:2], duration=duration)  # the global palette
        for data in parts:
            self.fp.write(data)
        self.previous, self.pending = image, None
        self.frames += 1

    def close(self) -> None:
        if self.pending is not None:
            self._flush()
        self.fp.write(b";")


def check_size(size: str | tuple[int, int] | None, dpi: float) -> tuple[int, int] | None:
    """``size`` as (width, height) pixels from "WxH" (None stays None); raise unless the
    pixels and ``dpi`` are in their ranges."""
    if not MIN_DPI <= dpi <= MAX_DPI:
        raise WorkbenchError(f"expected a dpi from {MIN_DPI:g} to {MAX_DPI:g}, got {dpi:g}")
    if size is None:
        return None
    if isinstance(size, str):
        parts = size.lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise WorkbenchError(f"expected a size as WIDTHxHEIGHT in pixels, e.g. 1280x720, got {size!r}")
        size = (int(parts[0]), int(parts[1]))
    if not all(MIN_PIXELS <= v <= MAX_PIXELS for v in size):
        raise WorkbenchError(
            f"expected a width and height from {MIN_PIXELS} to {MAX_PIXELS} pixels, got {size[0]}x{size[1]}"
        )
    return int(size[0]), int(size[1])


def check_file_destination(out: Path, folder: Path, force: bool) -> None:
    """Refuse an ``out`` that writing would lose or misplace: a symbolic link, a folder, an
    existing file outside the result ``folder`` without ``force`` (the animation a result
    folder holds is the workbench's own), a path under a symbolic link to nothing."""
    try:
        if out.is_symlink():
            raise WorkbenchError(f"{out}: is a symbolic link; give the file itself as --out")
        link = dangling_link(out.parent)
        if link is not None:
            raise WorkbenchError(
                f"{out}: {link} is a symbolic link to nothing; make its target first or name another --out"
            )
        if out.exists():
            if not out.is_file():
                raise WorkbenchError(f"{out}: exists and is not a file")
            own = out.resolve().parent == folder.resolve() and out.name in ("animation.gif", "animation.mp4")
            if not (own or force):
                raise WorkbenchError(f"{out}: already exists; pass --force to replace it")
    except OSError as exc:  # a name too long, a folder without access
        raise WorkbenchError(f"{out}: cannot be written ({exc.strerror or exc})") from None


def write(
    folder: str | Path,
    out: str | Path | None = None,
    fps: float = 20.0,
    speed: float = 1.0,
    progress: Callable[[str], None] = lambda message: None,
    ellipsoids: tuple[str, ...] | None = None,
    force: bool = False,
    size: str | tuple[int, int] | None = None,
    dpi: float = DPI,
) -> Path:
    """Write the animation of a result folder (default ``FOLDER/animation.gif``): a GIF, or
    an MP4 when ``out`` ends in .mp4 (needs imageio-ffmpeg). Written whole or not at all;
    an existing ``out`` outside the result folder is replaced only with ``force``. Frames
    go to the file as they are drawn (memory holds a frame or two); ``progress`` hears of
    each second of video and of the last frame. ``size``: (width, height) or "WxH" pixels
    (default 640x480, 1040x480 with time plots, times dpi / 100); ``dpi``: the text's scale."""
    check_rates(fps, speed)
    pixels = check_size(size, dpi)
    folder = Path(folder)
    motion = load_motion(folder, ellipsoids)
    out = Path(out) if out else folder / "animation.gif"
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise WorkbenchError(f"{out}: expected a .gif or .mp4 file name")
    check_file_destination(out, folder, force)
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            raise WorkbenchError("an MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or write a .gif") from None
        if pixels is not None and (pixels[0] % 2 or pixels[1] % 2):
            raise WorkbenchError(f"expected an even width and height for an MP4 (H.264), got {pixels[0]}x{pixels[1]}")
    times = frame_times(motion, fps, speed)
    scene = Scene(motion, dpi=dpi, size=pixels)
    width, height = (int(round(v)) for v in scene.fig.bbox.size)
    each = max(1, int(round(fps)))  # frames per second of video: one progress line each
    parent = out.parent
    made = [p for p in (parent, *parent.parents) if not p.exists()]  # removed again unless out is written
    tmp, written = None, False
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{out.name}.", suffix=suffix)
        os.close(fd)

        def frames():
            for i, t in enumerate(times):
                scene.draw(t)
                yield scene.render()
                if (i + 1) % each == 0 or i + 1 == len(times):
                    progress(f"frame {i + 1}/{len(times)}: t = {t:.2f} s")

        if suffix == ".mp4":
            video = imageio_ffmpeg.write_frames(
                tmp, (width, height), fps=fps, quality=7, macro_block_size=2, ffmpeg_log_level="error"
            )
            video.send(None)  # ffmpeg starts and waits for frames on its standard input
            for frame in frames():
                video.send(np.ascontiguousarray(frame))
            video.close()
        else:
            with open(tmp, "wb") as fp:
                gif = GifStream(fp, fps, scene.swatches())
                for frame in frames():
                    gif.append(frame)
                gif.close()
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; a picture is the user's usual
        os.replace(tmp, out)
        written = True
    except (OSError, RuntimeError, subprocess.CalledProcessError) as exc:  # a full disk, a read-only folder, ffmpeg
        if isinstance(exc, subprocess.CalledProcessError):
            why = f"ffmpeg exited with status {exc.returncode}"
        else:
            why = one_line(str(getattr(exc, "strerror", None) or exc))
        raise WorkbenchError(f"{out}: could not write the animation ({why}); nothing was replaced") from None
    finally:
        scene.close()
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if not written:
            for made_folder in made:  # deepest first: what this run made and left empty goes
                with contextlib.suppress(OSError):
                    made_folder.rmdir()
    return out
