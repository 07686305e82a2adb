r"""Manipulability ellipsoids and measures (report Section 2).

For a task Jacobian J (rows of the geometric Jacobian picked by a task subspace):

* velocity ellipsoid, the image of the unit joint-velocity ball: ``v^T (J J^T)^{-1} v <= 1``;
  semi-axes ``sigma_i`` along the left singular vectors ``u_i`` of J;
* force ellipsoid, the forces balanced by unit joint torques: ``f^T (J J^T) f <= 1``;
  semi-axes ``1 / sigma_i`` along the same ``u_i`` (Theorem 1 of the report);
* dynamic ellipsoid, the accelerations reachable from rest with unit joint torques,
  ``ddx = J B^{-1} (tau - g)``: ``(ddx - c)^T (J B^{-1} B^{-T} J^T)^{-1} (ddx - c) <= 1``,
  centred at ``c = -J B^{-1} g``; semi-axes are the singular values of ``J B^{-1}``.
  (The report prints its matrix as ``J^T B^T B J``: for a square J the quadratic form
  is ``J^{-T} B^T B J^{-1}``, which the tests check.)

Measures: ``w = sqrt(det(J J^T))`` and the ratio ``sigma_min / sigma_max``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tasks import NAMED, TaskSpace

TASKS = tuple(NAMED)  # planar (x, y), position (x, y, z), position_yaw (x, y, z, phi), pose
DEFAULT_TASKS = ("planar", "position", "position_yaw")


@dataclass(frozen=True)
class Ellipsoid:
    """``center`` (m,), ``semi_axes`` (m,) in decreasing order of sigma, ``axes`` (m, m) unit
    directions as columns. A semi-axis may be ``inf`` (force ellipsoid at a singularity)."""

    center: np.ndarray
    semi_axes: np.ndarray
    axes: np.ndarray


@dataclass(frozen=True)
class Manipulability:
    """The three ellipsoids and the two measures at one configuration, for one task."""

    task: str
    q: np.ndarray
    velocity: Ellipsoid
    force: Ellipsoid
    dynamic: Ellipsoid
    w: float
    ratio: float
    singular: bool


def task_jacobian(J: np.ndarray, task: str) -> np.ndarray:
    """Rows of a (6, n) geometric Jacobian for a named task (``workbench.tasks.NAMED``)."""
    return TaskSpace.named(task).jacobian(J)


def sigma_ratio(robot, space: TaskSpace, q: np.ndarray) -> np.ndarray:
    """sigma_min / sigma_max (N,) of the task Jacobian along ``q`` (N, n) (Fig. 10)."""
    J = space.jacobian(robot.jacobian(q))
    lam = np.linalg.eigvalsh(J @ J.transpose(0, 2, 1))  # sigma^2, ascending
    return np.sqrt(np.maximum(lam[:, 0], 0.0) / lam[:, -1])


def manipulability(robot, q: np.ndarray, task: str = "position", tol: float = 1e-10) -> Manipulability:
    """Ellipsoids and measures of ``robot`` at ``q`` (n,) for ``task``."""
    q = np.asarray(q, dtype=float)
    J = task_jacobian(robot.jacobian(q), task)
    U, s, _ = np.linalg.svd(J)
    m = J.shape[0]
    sigma = np.zeros(m)
    sigma[: s.size] = s
    singular = bool(sigma[-1] <= tol * max(1.0, sigma[0]))
    with np.errstate(divide="ignore"):
        force = np.where(sigma > tol * max(1.0, sigma[0]), 1.0 / np.where(sigma > 0, sigma, 1.0), np.inf)
    B = robot.mass_matrix(q)
    JBinv = np.linalg.solve(B.T, J.T).T  # J B^{-1}
    Ud, sd, _ = np.linalg.svd(JBinv)
    sd_full = np.zeros(m)
    sd_full[: sd.size] = sd
    w = float(np.prod(sigma))  # = sqrt(det(J J^T)), without the cancellation near singularities
    return Manipulability(
        task=task,
        q=q,
        velocity=Ellipsoid(np.zeros(m), sigma, U),
        force=Ellipsoid(np.zeros(m), force, U),
        dynamic=Ellipsoid(-JBinv @ robot.gravity(q), sd_full, Ud),
        w=w,
        ratio=float(sigma[-1] / sigma[0]) if sigma[0] > 0 else 0.0,
        singular=singular,
    )


def ellipsoid_surface(e: Ellipsoid, scale: float = 1.0, clip: float = np.inf, n: int = 24) -> np.ndarray:
    """Points of a 2D or 3D ellipsoid's shape about the origin, for plotting: (n, 2) or
    (n/2, n, 3). Semi-axes are scaled by ``scale`` and clipped at ``clip``; the centre is
    left out so that every ellipsoid can be drawn at the end effector."""
    r = np.minimum(e.semi_axes * scale, clip)
    if r.size == 2:
        t = np.linspace(0, 2 * np.pi, n)
        pts = np.stack([np.cos(t), np.sin(t)], axis=1) * r
        return pts @ e.axes.T
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    return (sphere * r[:3]) @ e.axes[:3, :3].T
