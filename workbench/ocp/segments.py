r"""Segment geometries of the path language: line, circle, spline (report Tables 2-3, Appendix B).

Each geometry maps the normalized coordinate ``s`` in [0, 1] (SX or number) to a point
``g(s)`` (3,) with ``g(0)`` and ``g(1)`` the segment's end points. They are built from
the segment's end points and a context holding the global cubic spline through all
points (C2, clamped: zero velocity at both ends), which splines follow and which
places an unspecified circle's plane and side (Appendix B).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import WorkbenchError


def _const(v: np.ndarray, s):
    """``v`` as a CasADi column when ``s`` is symbolic (numpy * SX makes object arrays)."""
    return ca.DM(v) if isinstance(s, (ca.SX, ca.MX)) else v


class PlanError(WorkbenchError):
    """A point or a segment of a path cannot be planned as given.

    ``what``: ``"point"`` or ``"segment"``; ``index``: 0-based index in its list.
    """

    def __init__(self, what: str, index: int, message: str) -> None:
        self.what, self.index = what, index
        key = f"{'points' if what == 'point' else 'segments'}[{index}] ({what} {index + 1})"
        super().__init__(message, key)


@dataclass(frozen=True)
class GlobalSpline:
    """Cubic spline through all points against time: piece k is
    ``c[k, 0] + c[k, 1] tau + c[k, 2] tau^2 + c[k, 3] tau^3``, tau in [0, T_k]."""

    times: np.ndarray
    coeffs: np.ndarray  # (K, 4, 3)

    @classmethod
    def through(cls, times: np.ndarray, points: np.ndarray) -> GlobalSpline:
        from scipy.interpolate import CubicSpline

        cs = CubicSpline(times, points, bc_type="clamped")
        # scipy stores highest power first: c[m, k, :] multiplies (t - t_k)^(3 - m)
        return cls(times=np.array(times, dtype=float), coeffs=np.transpose(cs.c[::-1], (1, 0, 2)))

    def piece(self, k: int, tau):
        c = [_const(row, tau) for row in self.coeffs[k]]
        return c[0] + c[1] * tau + c[2] * tau**2 + c[3] * tau**3

    def midpoint(self, k: int) -> np.ndarray:
        return np.asarray(self.piece(k, 0.5 * (self.times[k + 1] - self.times[k])), dtype=float)


@dataclass(frozen=True)
class Line:
    p0: np.ndarray
    p1: np.ndarray
    kind: str = "line"

    def position(self, s):
        return _const(self.p0, s) + s * _const(self.p1 - self.p0, s)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def describe(self) -> dict:
        return {"length_m": self.length}


@dataclass(frozen=True)
class Circle:
    """Arc of ``angle`` [rad] about ``center`` from ``center + radius e1`` towards ``e2``;
    ``normal = e1 x e2`` is the plane's unit normal."""

    center: np.ndarray
    radius: float
    e1: np.ndarray
    e2: np.ndarray
    angle: float
    kind: str = "circle"

    def position(self, s):
        a = s * self.angle
        cos, sin = (ca.cos, ca.sin) if isinstance(a, (ca.SX, ca.MX)) else (np.cos, np.sin)
        c, e1, e2 = (_const(v, s) for v in (self.center, self.e1, self.e2))
        return c + self.radius * (cos(a) * e1 + sin(a) * e2)

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.e1, self.e2)

    @property
    def length(self) -> float:
        return self.radius * self.angle

    def describe(self) -> dict:
        return {
            "length_m": self.length,
            "radius_m": self.radius,
            "center": self.center.tolist(),
            "normal": self.normal.tolist(),
            "angle_rad": self.angle,
        }


@dataclass(frozen=True)
class Spline:
    """Piece ``k`` of the global spline, ``g(s) = S_k(s T_k)``."""

    spline: GlobalSpline
    k: int
    kind: str = "spline"

    def position(self, s):
        T = self.spline.times[self.k + 1] - self.spline.times[self.k]
        return self.spline.piece(self.k, s * T)

    @property
    def length(self) -> float:
        T = self.spline.times[self.k + 1] - self.spline.times[self.k]
        tau = np.linspace(0, 1, 2001)[:, None] * T  # 2,000 chords, all pieces at once
        c = self.spline.coeffs[self.k]
        P = c[0] + c[1] * tau + c[2] * tau**2 + c[3] * tau**3
        return float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))

    def describe(self) -> dict:
        return {"length_m": self.length}


Geometry = Line | Circle | Spline


@dataclass(frozen=True)
class SegmentContext:
    """What a geometry builder may use: the segment's index, its end points and the spline."""

    index: int
    p0: np.ndarray
    p1: np.ndarray
    spline: GlobalSpline


def build_line(ctx: SegmentContext, radius: float | None, plane: np.ndarray | None) -> Line:
    if np.linalg.norm(ctx.p1 - ctx.p0) == 0.0:
        raise PlanError("segment", ctx.index, "a line needs distinct end points")
    return Line(ctx.p0, ctx.p1)


def build_spline(ctx: SegmentContext, radius: float | None, plane: np.ndarray | None) -> Spline:
    return Spline(ctx.spline, ctx.index)


def build_circle(ctx: SegmentContext, radius: float | None, plane: np.ndarray | None, tol: float = 1e-9) -> Circle:
    """The arc of the given radius joining the end points in the given plane (or, without a
    plane, in the plane through the end points and the spline's midpoint). Of the two
    centres, the one whose short arc bulges towards the spline's midpoint is taken."""
    i, p0, p1 = ctx.index, ctx.p0, ctx.p1
    a, b = i + 1, i + 2  # 1-based point numbers, as in the report's tables
    if radius is None or radius <= 0:
        raise PlanError("segment", i, "a circle needs a radius > 0")
    chord = p1 - p0
    d = float(np.linalg.norm(chord))
    if d == 0.0:
        raise PlanError("segment", i, f"a circle needs distinct end points (points {a} and {b} coincide)")
    m = ctx.spline.midpoint(i)
    if plane is None:
        n = np.cross(chord, m - p0)
        if np.linalg.norm(n) <= tol * d * d:
            raise PlanError("segment", i, "points and spline midpoint are collinear: give the circle a plane")
    else:
        n = np.asarray(plane, dtype=float)
        if np.linalg.norm(n) == 0.0:
            raise PlanError("segment", i, "the plane normal must not be zero")
    n = n / np.linalg.norm(n)
    off = float(chord @ n)
    if abs(off) > tol * max(1.0, d):
        raise PlanError(
            "segment",
            i,
            f"the plane with normal {np.round(n, 6).tolist()} through point {a} does not contain point {b} "
            f"(it is {abs(off):.4g} m off the plane)",
        )
    if d > 2 * radius * (1 + tol):
        raise PlanError(
            "segment", i, f"radius {radius:g} m cannot join points {a} and {b}: they are {d:.4g} m apart, more than 2 r"
        )
    u = chord / d
    w = np.cross(n, u)
    h = math.sqrt(max(0.0, radius**2 - 0.25 * d * d))
    side = -1.0 if (m - 0.5 * (p0 + p1)) @ w > 0 else 1.0  # centre opposite the bulge
    c = 0.5 * (p0 + p1) + side * h * w
    e1 = (p0 - c) / radius
    e2 = np.cross(n, e1)
    angle = math.atan2((p1 - c) @ e2, (p1 - c) @ e1)
    if angle < 0:
        e2, angle = -e2, -angle
    return Circle(center=c, radius=float(radius), e1=e1, e2=e2, angle=angle)


BUILDERS: dict[str, Callable[..., Geometry]] = {"line": build_line, "circle": build_circle, "spline": build_spline}
