r"""The end effector's surroundings: free space, or compliant planes it can press into.

A :class:`CompliantPlane` has a point, a unit normal pointing to the free side, a stiffness
``K_e`` [N/m] and a damping ``D_e`` [N s/m]. With the penetration ``delta = n . (p0 - p)``
of the end effector at p, the plane pushes along its normal while ``delta > 0``,

.. math::
    f_n = \max(0, K_e \delta + D_e \dot\delta), \qquad f = f_n n - \mu f_n \frac{v_t}{\sqrt{|v_t|^2 + v_c^2}},

never pulling (the damping is cut where it would make the force negative), with optional
Coulomb friction ``mu`` on the tangential velocity ``v_t`` (smoothed over ``v_c``). ``f`` is
the force the environment exerts on the end effector, in the base frame; the force the
end effector exerts on the environment, the report's ``h_e``, is ``-f``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import WorkbenchError


class NoContact:
    """Free space: no force on the end effector."""

    name = "none"
    planes: tuple = ()

    def force(self, p, v):
        return ca.DM.zeros(3)

    def penetration(self, p):
        return ca.DM.zeros(1)

    def describe(self) -> dict:
        return {"kind": "none"}


@dataclass(frozen=True)
class CompliantPlane:
    """``point`` (3,) [m] on the plane, ``normal`` (3,) towards free space (normalized here),
    ``stiffness`` K_e [N/m] > 0, ``damping`` D_e [N s/m] >= 0, ``friction`` mu >= 0."""

    point: np.ndarray
    normal: np.ndarray
    stiffness: float
    damping: float = 0.0
    friction: float = 0.0
    smoothing: float = 1e-3

    def __post_init__(self) -> None:
        point, normal = np.asarray(self.point, dtype=float), np.asarray(self.normal, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise WorkbenchError(f"expected 3 numbers, got {point.tolist()}", "point")
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) < 1e-12:
            raise WorkbenchError(f"expected a nonzero normal of 3 numbers, got {normal.tolist()}", "normal")
        for key in ("stiffness", "damping", "friction"):
            value = getattr(self, key)
            if not (np.isfinite(value) and (value > 0 if key == "stiffness" else value >= 0)):
                bound = "> 0" if key == "stiffness" else ">= 0"
                raise WorkbenchError(f"expected a number {bound}, got {value}", key)
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "normal", normal / np.linalg.norm(normal))

    def penetration(self, p):
        """delta = n . (p0 - p): positive inside the plane [m]."""
        return ca.dot(ca.DM(self.normal), ca.DM(self.point) - p)

    def normal_force(self, p, v):
        """f_n >= 0 [N] at position p and velocity v."""
        delta = self.penetration(p)
        rate = -ca.dot(ca.DM(self.normal), v)
        return ca.if_else(delta > 0, ca.fmax(0, self.stiffness * delta + self.damping * rate), 0)

    def force(self, p, v):
        n = ca.DM(self.normal)
        fn = self.normal_force(p, v)
        f = fn * n
        if self.friction:
            vt = v - ca.dot(n, v) * n
            f = f - self.friction * fn * vt / ca.sqrt(ca.dot(vt, vt) + self.smoothing**2)
        return f

    def describe(self) -> dict:
        return {
            "kind": "plane",
            "point": self.point.tolist(),
            "normal": self.normal.tolist(),
            "stiffness_N_per_m": self.stiffness,
            "damping_Ns_per_m": self.damping,
            "friction": self.friction,
        }


@dataclass(frozen=True)
class Planes:
    """One or more compliant planes: their forces add up; the penetration is the first's."""

    planes: tuple[CompliantPlane, ...] = field(default_factory=tuple)
    name = "planes"

    def force(self, p, v):
        return sum((plane.force(p, v) for plane in self.planes[1:]), self.planes[0].force(p, v))

    def penetration(self, p):
        return self.planes[0].penetration(p)

    def describe(self) -> dict:
        return {"kind": "planes", "planes": [plane.describe() for plane in self.planes]}


def planes_of(described: dict) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(point, unit normal) of each plane an environment's :meth:`describe` wrote (none for
    free space): what a result folder tells of its environment."""
    planes = described.get("planes", ()) if isinstance(described, dict) else ()
    return tuple(
        (np.asarray(p["point"], dtype=float), np.asarray(p["normal"], dtype=float) / np.linalg.norm(p["normal"]))
        for p in planes
    )
