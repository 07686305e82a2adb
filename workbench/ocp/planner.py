r"""The report's operational-space planner: path and via points, advance, trapezoids, angle/axis.

A path is a list of points (time, position, ``path`` or ``via``, orientation as an angle
about an axis) joined by segments (line, circle, spline), each with a trapezoidal
profile of its normalized coordinate ``sigma_k``. The trajectory is the superposition

.. math::
    p(t) = p_1 + \sum_k \big(g_k(\sigma_k(t)) - g_k(0)\big), \qquad
    R(t) = R_1 \prod_k \mathrm{Rot}(r_k, \sigma_k(t)\,\vartheta_k),

where ``g_k`` is segment k's geometry and ``(r_k, theta_k)`` the angle/axis of the
rotation from point k to point k+1. Segment k runs from ``t_k - a_k T_k`` to ``t_{k+1}``:
the advance ``a_k`` of a via point starts the next profile early by that share of the
segment's nominal duration ``T_k = t_{k+1} - t_k``, so its profile overlaps the end of the
previous one and the trajectory passes near the via point without stopping, while every
path point is still reached at its time with zero velocity.

The trajectory is one CasADi expression of time: velocities and accelerations come from
AD, and sampling maps the Function over all instants at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import casadi as ca
import numpy as np

from ..batch import BatchFunction, FieldsOnly
from ..errors import WorkbenchError
from ..tasks import REFERENCE
from ..trajectory import TaskTrajectory, sample_count
from .segments import BUILDERS, Geometry, GlobalSpline, PlanError, SegmentContext
from .timing import Trapezoid, trapezoid

Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class PathPoint:
    """``t`` [s], ``p`` (3,) [m], ``kind`` "path" or "via", ``advance`` (fraction of the next
    segment's duration, via points only), orientation ``angle`` [rad] about ``axis``."""

    t: float
    p: np.ndarray
    kind: str = "path"
    advance: float = 0.0
    angle: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: Z.copy())

    @property
    def R(self) -> np.ndarray:
        """The orientation (3, 3): ``angle`` about ``axis`` (Rodrigues)."""
        return rotation(self.axis, self.angle)

    @property
    def yaw(self) -> float:
        """The rotation about +z0 [rad] (exact when the axis is +-z0, the SCARA's case)."""
        return self.angle * float(self.axis @ Z) / float(np.linalg.norm(self.axis))


@dataclass(frozen=True)
class SegmentSpec:
    """``kind`` (line, circle, spline), phase fractions ``accel`` and ``decel`` of the
    trapezoid, and for circles the ``radius`` [m] and optional ``plane`` normal (3,)."""

    kind: str
    accel: float = 0.25
    decel: float = 0.25
    radius: float | None = None
    plane: np.ndarray | None = None


@dataclass(frozen=True)
class Segment:
    """A planned segment: geometry, time window [start, end] [s], profile and rotation."""

    index: int
    spec: SegmentSpec
    geometry: Geometry
    start: float
    end: float
    profile: Trapezoid
    rot_axis: np.ndarray
    rot_angle: float

    def describe(self) -> dict:
        prof = self.profile
        out = {
            "index": self.index + 1,
            "kind": self.geometry.kind,
            "start_s": self.start,
            "end_s": self.end,
            "duration_s": prof.D,
            "accel_percent": 100 * prof.pa,
            "decel_percent": 100 * prof.pd,
            "t_accel_s": prof.t_accel,
            "t_decel_s": prof.t_decel,
            "cruise_rate_per_s": prof.cruise_rate,
            "sigma_acceleration_per_s2": prof.acceleration,
            "sigma_deceleration_per_s2": prof.deceleration,
            "rotation_axis": self.rot_axis.tolist(),
            "rotation_angle_rad": self.rot_angle,
        }
        geo = self.geometry.describe()
        out.update(geo)
        if self.geometry.kind != "spline":  # uniform parametrization: path speed = L * sigma rate
            out["cruise_speed_m_per_s"] = geo["length_m"] * prof.cruise_rate
            out["acceleration_m_per_s2"] = geo["length_m"] * prof.acceleration
            out["deceleration_m_per_s2"] = geo["length_m"] * prof.deceleration
        return out


def rotation(axis: np.ndarray, angle):
    """Rodrigues' formula, numeric or symbolic angle."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    if isinstance(angle, (ca.SX, ca.MX)):
        return ca.DM.eye(3) + ca.sin(angle) * ca.DM(K) + (1 - ca.cos(angle)) * ca.DM(K @ K)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _angle_axis(R: np.ndarray) -> tuple[np.ndarray, float]:
    from scipy.spatial.transform import Rotation

    v = Rotation.from_matrix(R).as_rotvec()
    angle = float(np.linalg.norm(v))
    return (v / angle, angle) if angle > 1e-15 else (Z.copy(), 0.0)


@dataclass(frozen=True)
class Path(FieldsOnly):
    """Planned geometry and timing; ``planar`` when every rotation is about z0."""

    points: tuple[PathPoint, ...]
    segments: tuple[Segment, ...]
    spline: GlobalSpline
    planar: bool

    @property
    def duration(self) -> float:
        return self.points[-1].t - self.points[0].t

    def state(self, t, near: list[int] | None = None, windows=None, sigmas=None):
        """p (3,), phi and R (3x3) at time ``t`` (SX) from the consecutive segments ``near``.

        Segments before ``near`` are complete and those after it not started, so the sum
        starts from the first near segment's point. ``windows``: (start, D, pa, pd) per near
        segment, symbolic allowed (the timing NLP), default the plan's own; ``sigmas``: each
        near segment's sigma as an expression of ``t`` instead of its trapezoid.
        """
        near = list(range(len(self.segments))) if near is None else near
        if windows is None:
            windows = [(s.start, s.profile.D, s.profile.pa, s.profile.pd) for s in (self.segments[j] for j in near)]
        base = self.points[near[0]]
        p = ca.DM(base.p)
        phi = base.yaw
        R = ca.DM(rotation(base.axis, base.angle))
        if sigmas is None:
            sigmas = [trapezoid(t - start, D, pa, pd) for start, D, pa, pd in windows]
        for j, sigma in zip(near, sigmas, strict=True):
            seg = self.segments[j]
            p = p + seg.geometry.position(sigma) - ca.DM(self.points[j].p)
            phi = phi + sigma * seg.rot_angle * float(seg.rot_axis @ Z)
            R = R @ rotation(seg.rot_axis, sigma * seg.rot_angle)
        return p, phi, R

    def active(self, k: int) -> list[int]:
        """Segments that move between points k and k+1: k, and k+1 when its advance starts it early."""
        nxt = k + 1 < len(self.segments) and self.segments[k + 1].start < self.points[k + 1].t
        return [k, k + 1] if nxt else [k]

    def function(self, near: list[int] | None = None) -> ca.Function:
        """t -> the task reference at t, laid out as :data:`workbench.tasks.REFERENCE`."""
        t = ca.SX.sym("t")
        return ca.Function("trajectory", [t], [ca.densify(ca.cse(self.reference(t, near)))], ["t"], ["x"])

    def reference(self, t: ca.SX, near: list[int] | None = None, windows=None, sigmas=None) -> ca.SX:
        """The task reference (REFERENCE layout) at ``t`` as an expression of ``t`` and of
        the segments' ``windows`` or ``sigmas`` (see :meth:`state`; symbolic for the timing NLP)."""
        p, phi, R = self.state(t, near, windows, sigmas)
        dp = ca.jacobian(p, t)
        ddp = ca.jacobian(dp, t)
        if self.planar:
            dphi = ca.jacobian(phi, t)
            ddphi = ca.jacobian(dphi, t)
            R = ca.vertcat(
                ca.horzcat(ca.cos(phi), -ca.sin(phi), 0), ca.horzcat(ca.sin(phi), ca.cos(phi), 0), ca.horzcat(0, 0, 1)
            )
            omega = ca.vertcat(0, 0, dphi)
        else:
            W = ca.jacobian(ca.vec(R), t)
            W = ca.reshape(W, 3, 3) @ R.T
            omega = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
            phi, dphi = ca.atan2(R[1, 0], R[0, 0]), omega[2]
            ddphi = ca.jacobian(dphi, t)
        domega = ca.jacobian(omega, t)
        parts = {"p": p, "dp": dp, "ddp": ddp, "R": ca.vec(R), "omega": omega, "domega": domega}
        parts |= {"phi": phi, "dphi": dphi, "ddphi": ddphi}
        return ca.vertcat(*(parts[k] for k in REFERENCE.sizes))

    def sample(self, rate: float = 1000.0, t: np.ndarray | None = None) -> TaskTrajectory:
        """The trajectory at ``rate`` [Hz] from the first to the last point (or at times ``t``).

        Each interval between two points is evaluated with the one or two segments that move
        in it (one mapped call each), not with the whole sum.
        """
        if t is None:
            t0, t1 = self.points[0].t, self.points[-1].t
            t = t0 + np.arange(sample_count(t1 - t0, rate, "rate")) / rate
        t = np.asarray(t, dtype=float)
        X = np.empty((t.size, REFERENCE.size))
        interval = self._intervals(t)
        for k in range(len(self.segments)):
            m = interval == k
            if m.any():
                X[m] = self._interval_function(k)(t[m], batch=True)
        if not self.planar:
            X[:, REFERENCE["phi"]] = np.unwrap(X[:, REFERENCE["phi"]], axis=0)
        return TaskTrajectory.from_reference(t, X)

    @cached_property
    def _interval_functions(self) -> dict[int, BatchFunction]:
        return {}

    def _interval_function(self, k: int) -> BatchFunction:
        """The reference Function of interval ``k`` (its active segments), built once per path:
        the control stage's checks, the plan and the runs sample the same path."""
        if k not in self._interval_functions:
            self._interval_functions[k] = BatchFunction(self.function(self.active(k)))
        return self._interval_functions[k]

    def _intervals(self, t: np.ndarray) -> np.ndarray:
        times = np.array([p.t for p in self.points])
        return np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(self.segments) - 1)

    def retimed(self, T: np.ndarray, pa: np.ndarray, pd: np.ndarray) -> Path:
        """The same geometry with segment durations ``T`` (K,) and phase fractions ``pa, pd``."""
        times = self.points[0].t + np.concatenate([[0.0], np.cumsum(T)])
        points = tuple(replace(p, t=float(t)) for p, t in zip(self.points, times, strict=True))
        segments = []
        for k, seg in enumerate(self.segments):
            start = times[k] - points[k].advance * T[k]
            profile = Trapezoid(float(times[k + 1] - start), float(pa[k]), float(pd[k]))
            segments.append(replace(seg, start=float(start), end=float(times[k + 1]), profile=profile))
        return replace(self, points=points, segments=tuple(segments))

    def via_deviations(self, task: TaskTrajectory) -> list[dict]:
        """How far the sampled trajectory passes from each via point: at the point's time,
        and at its closest, over the two segments that blend there."""
        out = []
        for i, pt in enumerate(self.points):
            if pt.kind == "via":
                k = int(np.argmin(np.abs(task.t - pt.t)))
                lo, hi = self.segments[i - 1].start, self.segments[i].end
                m = (task.t >= lo) & (task.t <= hi)
                dist = np.linalg.norm(task.p[m] - pt.p, axis=1)
                out.append(
                    {
                        "point": i + 1,
                        "at_time_m": float(np.linalg.norm(task.p[k] - pt.p)),
                        "closest_m": float(dist.min()),
                    }
                )
        return out

    def segment_at(self, t: float) -> int:
        """0-based index of the segment whose nominal interval [t_k, t_k+1] holds ``t``."""
        return int(self._intervals(np.array([t]))[0])


def build_path(points: list[PathPoint], specs: list[SegmentSpec]) -> Path:
    """Check the points and segments and build their geometry and timing."""
    if len(points) < 2:
        raise WorkbenchError(f"a path needs at least two points, got {len(points)}", "points")
    if len(specs) != len(points) - 1:
        raise WorkbenchError(f"{len(points)} points need {len(points) - 1} segments, got {len(specs)}", "segments")
    for i, pt in enumerate(points):
        if pt.kind not in ("path", "via"):
            raise PlanError("point", i, f"type must be 'path' or 'via', got {pt.kind!r}")
        if i and pt.t <= points[i - 1].t:
            raise PlanError(
                "point", i, f"time {pt.t:g} s must be later than the previous point's {points[i - 1].t:g} s"
            )
        if not 0.0 <= pt.advance <= 1.0:
            raise PlanError("point", i, f"advance must lie in [0, 100] %, got {100 * pt.advance:g} %")
        if pt.kind == "path" and pt.advance != 0.0:
            raise PlanError("point", i, "only via points have an advance")
        if np.linalg.norm(pt.axis) == 0.0:
            raise PlanError("point", i, "the orientation axis must not be zero")
    for i in (0, len(points) - 1):
        if points[i].kind != "path":
            raise PlanError(
                "point", i, "the first and the last point must be path points (the motion starts and ends at rest)"
            )
    times = np.array([p.t for p in points])
    spline = GlobalSpline.through(times, np.array([p.p for p in points]))
    planar = all(np.allclose(np.cross(p.axis, Z), 0.0) for p in points)
    segments = []
    for k, spec in enumerate(specs):
        if spec.kind not in BUILDERS:
            raise PlanError("segment", k, f"kind must be one of {', '.join(BUILDERS)}, got {spec.kind!r}")
        if not (0 < spec.accel and 0 < spec.decel and spec.accel + spec.decel <= 1.0 + 1e-12):
            raise PlanError(
                "segment",
                k,
                f"acceleration and deceleration phases must be > 0 % and add up to at most 100 %, got {100 * spec.accel:g} % + {100 * spec.decel:g} %",
            )
        ctx = SegmentContext(
            index=k, p0=np.asarray(points[k].p, float), p1=np.asarray(points[k + 1].p, float), spline=spline
        )
        geometry = BUILDERS[spec.kind](ctx, spec.radius, spec.plane)
        T = times[k + 1] - times[k]
        start = times[k] - points[k].advance * T
        if k and start < times[k - 1]:
            raise PlanError(
                "point",
                k,
                f"advance {100 * points[k].advance:g} % starts segment {k + 1} before segment {k} starts (at most two segments may overlap)",
            )
        if planar:
            axis, angle = Z.copy(), points[k + 1].yaw - points[k].yaw
        else:
            R0 = rotation(points[k].axis, points[k].angle)
            R1 = rotation(points[k + 1].axis, points[k + 1].angle)
            axis, angle = _angle_axis(R0.T @ R1)
        segments.append(
            Segment(
                k,
                spec,
                geometry,
                float(start),
                float(times[k + 1]),
                Trapezoid(float(times[k + 1] - start), spec.accel, spec.decel),
                axis,
                angle,
            )
        )
    return Path(points=tuple(points), segments=tuple(segments), spline=spline, planar=planar)


def plan(points: list[PathPoint], specs: list[SegmentSpec], rate: float = 1000.0) -> TaskTrajectory:
    """Plan the path and sample its trajectory at ``rate`` [Hz] (no Python loop over samples)."""
    return build_path(points, specs).sample(rate)
