r"""The task-space vocabulary: components of an end-effector task, their rows, their errors.

One definition, shared by manipulability, planning, IK, retiming and control. A task is a
tuple of components:

* ``x, y, z``: the position of the end effector in the base frame (linear rows 0-2 of the
  geometric Jacobian);
* ``phi``: the rotation about z0, the report's yaw (angular row 5); its error is the
  wrapped difference of yaws, exact for arms whose rotations are all about z0;
* ``rx, ry, rz``: the full 3-D orientation (angular rows 3-5); the error is the rotation
  vector of ``R_d R^T`` (the SO(3) logarithm, in the base frame), whose rate is
  ``omega_d - omega`` to first order, so every law written for ``x`` holds for it. For a
  rotation about z0 it equals ``(0, 0, wrap(phi_d - phi))``.

``phi`` and ``rx, ry, rz`` are two vocabularies for the angular part and do not mix.
Every stage logs the error of all components, ``ERRORS``, controlled or not.

Sampled and symbolic vectors are packed by :class:`Layout`, named slices instead of
offsets: :data:`REFERENCE` is the planner's output and the IK's input.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .errors import WorkbenchError

ROWS: dict[str, int] = {"x": 0, "y": 1, "z": 2, "phi": 5, "rx": 3, "ry": 4, "rz": 5}
ERRORS: tuple[str, ...] = tuple(ROWS)  # the logged error vector [ex, ey, ez, ephi, erx, ery, erz]
ROTATION = ("rx", "ry", "rz")

NAMED: dict[str, tuple[str, ...]] = {
    "planar": ("x", "y"),
    "position": ("x", "y", "z"),
    "position_yaw": ("x", "y", "z", "phi"),
    "pose": ("x", "y", "z", "rx", "ry", "rz"),
}


class Layout:
    """Named consecutive slices of a flat vector: ``Layout(q=4, dq=4)``.

    ``split`` cuts a vector (numpy ``(size,)`` or ``(N, size)``, or CasADi) into a dict of
    parts; ``pack`` joins parts given by name into ``(N, size)`` rows.
    """

    def __init__(self, **sizes: int) -> None:
        self.sizes = dict(sizes)
        self.slices: dict[str, slice] = {}
        start = 0
        for name, k in sizes.items():
            self.slices[name] = slice(start, start + k)
            start += k
        self.size = start

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def split(self, v: Any) -> dict[str, Any]:
        if isinstance(v, (ca.SX, ca.MX, ca.DM)):
            return {name: v[s.start : s.stop] for name, s in self.slices.items()}
        return {name: v[..., s] for name, s in self.slices.items()}

    def pack(self, **parts: np.ndarray) -> np.ndarray:
        if set(parts) != set(self.sizes):
            raise ValueError(f"pack needs exactly {list(self.sizes)}, got {list(parts)}")
        N = len(next(iter(parts.values())))
        return np.ascontiguousarray(
            np.column_stack([np.asarray(parts[name], dtype=float).reshape(N, k) for name, k in self.sizes.items()])
        )


# The reference of a task at one instant: position, velocity, acceleration [m, m/s, m/s^2],
# orientation R (column-major), angular velocity and acceleration (base frame), and the yaw.
REFERENCE = Layout(p=3, dp=3, ddp=3, R=9, omega=3, domega=3, phi=1, dphi=1, ddphi=1)


def reference_names() -> list[str]:
    """The name of every entry of a :data:`REFERENCE` vector: vectors indexed, scalars bare
    (plan.csv's phi), R's entries ``R[row,col]`` in its column-major storage order."""
    names = []
    for name, size in REFERENCE.sizes.items():
        if name == "R":
            names += [f"R[{i},{j}]" for j in range(3) for i in range(3)]
        else:
            names += [f"{name}[{i}]" for i in range(size)] if size > 1 else [name]
    return names


@dataclass(frozen=True)
class TaskSpace:
    """The controlled components of a task, checked: known, distinct, one angular vocabulary."""

    components: tuple[str, ...]

    def __post_init__(self) -> None:
        c = tuple(self.components)
        object.__setattr__(self, "components", c)
        unknown = [x for x in c if x not in ROWS]
        if unknown or not c or len(set(c)) != len(c):
            raise WorkbenchError(f"expected distinct components from {', '.join(ROWS)}, got {list(c)}", "task")
        if "phi" in c and any(r in c for r in ROTATION):
            raise WorkbenchError(
                "expected either 'phi' (yaw of a planar arm) or components of 'rx', 'ry', 'rz' (full orientation), "
                f"not both, got {list(c)}",
                "task",
            )

    @classmethod
    def named(cls, name: str) -> TaskSpace:
        if name not in NAMED:
            raise WorkbenchError(f"expected one of {', '.join(NAMED)}, got {name!r}", "task")
        return cls(NAMED[name])

    @property
    def m(self) -> int:
        return len(self.components)

    @property
    def rows(self) -> list[int]:
        """Rows of the geometric Jacobian (6, n) for these components."""
        return [ROWS[c] for c in self.components]

    @property
    def index(self) -> list[int]:
        """Positions of these components in the error vector ``ERRORS``."""
        return [ERRORS.index(c) for c in self.components]

    @property
    def has_rotation(self) -> bool:
        return any(c in ROTATION for c in self.components)

    @property
    def has_position(self) -> bool:
        return any(c in "xyz" for c in self.components)

    def jacobian(self, J: np.ndarray) -> np.ndarray:
        """The task rows of geometric Jacobians (6, n) or (N, 6, n)."""
        return J[..., self.rows, :]


def wrap(a):
    """An angle wrapped into (-pi, pi] (numpy or CasADi)."""
    if isinstance(a, (ca.SX, ca.MX)):
        return ca.atan2(ca.sin(a), ca.cos(a))
    return np.arctan2(np.sin(a), np.cos(a))


def so3_log(R: ca.SX) -> ca.SX:
    r"""Rotation vector of a rotation matrix (3x3 SX): ``theta * axis``, smooth for AD.

    ``theta / (2 sin theta) * vee(R - R^T)``, with the series ``1/2 + (1 - cos theta)/6``
    where theta < 1.4e-3 (relative error < 1e-13), so neither the value nor its derivative
    is NaN at the identity. Accurate for theta up to pi - 1e-6; an orientation error that
    large is a planning error, not a tracking one.
    """
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1) / 2
    v = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    s = ca.sqrt(ca.fmax(1 - c * c, 1e-24))
    factor = ca.if_else(1 - c < 1e-6, 0.5 + (1 - c) / 6, ca.atan2(s, c) / (2 * s))
    return factor * v


def rotation_error(R_d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vectors of ``R_d R^T`` for (N, 3, 3) stacks (scipy, independent of :func:`so3_log`)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R_d @ np.swapaxes(R, -1, -2)).as_rotvec()


def yaw(R):
    """Rotation about z0 of a rotation matrix (exact for rotations about z0)."""
    if isinstance(R, (ca.SX, ca.MX)):
        return ca.atan2(R[1, 0], R[0, 0])
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def pose_error(T: ca.SX, ref: dict[str, ca.SX]) -> ca.SX:
    """The error of every component, desired minus actual (7,), from the pose ``T`` (4x4)
    and a :data:`REFERENCE` split: ``[p_d - p, wrap(phi_d - phi), log(R_d R^T)]``."""
    R = T[:3, :3]
    R_d = ca.reshape(ref["R"], 3, 3)
    return ca.vertcat(ref["p"] - T[:3, 3], wrap(ref["phi"] - yaw(R)), so3_log(R_d @ R.T))


def reference_rates(ref: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """Velocity and acceleration references of every component (7,) each, as ``ERRORS``."""
    dx = ca.vertcat(ref["dp"], ref["dphi"], ref["omega"])
    ddx = ca.vertcat(ref["ddp"], ref["ddphi"], ref["domega"])
    return dx, ddx


@dataclass(frozen=True)
class TaskState:
    r"""Symbolic quantities of a task at one state, for laws and resolvers (SX).

    ``J`` (m, n) task Jacobian, ``e`` (m,) error desired minus actual, ``de = dx_d - J dq``,
    ``dx_d, ddx_d`` (m,) references, ``Jdot_dq`` (m,), ``w = sqrt(det(J J^T))`` and its
    gradient ``grad_w`` (n,), ``errors`` (7,) every component's error (``ERRORS``).
    """

    q: ca.SX
    dq: ca.SX
    J: ca.SX
    e: ca.SX
    de: ca.SX
    dx_d: ca.SX
    ddx_d: ca.SX
    Jdot_dq: ca.SX
    w: ca.SX
    grad_w: ca.SX
    errors: ca.SX
    x_d: ca.SX = None  # the reference of each component: position, yaw (zero for rx, ry, rz)


def task_state(robot, space: TaskSpace, q: ca.SX, dq: ca.SX, ref: dict[str, ca.SX]) -> TaskState:
    """The :class:`TaskState` of ``space`` for ``robot`` at (q, dq) against a REFERENCE split."""
    rows, idx = space.rows, space.index
    T, Jg = robot.fn.kinematics(q)
    J = Jg[rows, :]
    errors = pose_error(T, ref)
    dx, ddx = reference_rates(ref)
    w = ca.sqrt(ca.det(J @ J.T))
    return TaskState(
        q=q,
        dq=dq,
        J=J,
        e=errors[idx],
        de=dx[idx] - J @ dq,
        dx_d=dx[idx],
        ddx_d=ddx[idx],
        Jdot_dq=robot.fn.jdot_dq(q, dq)[rows],
        w=w,
        grad_w=ca.gradient(w, q),
        errors=errors,
        x_d=ca.vertcat(ref["p"], ref["phi"], ca.SX.zeros(3))[idx],
    )
