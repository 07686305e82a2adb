"""Sampled trajectories handed from stage to stage (frozen, numpy arrays)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaskTrajectory:
    """End-effector trajectory sampled at times ``t`` (N,) [s].

    ``p, dp, ddp``: (N, 3) position [m], velocity, acceleration in the base frame;
    ``R``: (N, 3, 3) orientation; ``omega, domega``: (N, 3) angular velocity and
    acceleration in the base frame; ``phi, dphi, ddphi``: (N,) rotation about z0 (the
    unwrapped yaw of R) and the z0 components of omega and domega. For rotations about
    z0, the SCARA's case, ``dphi`` and ``ddphi`` are exactly the derivatives of ``phi``.
    """

    t: np.ndarray
    p: np.ndarray
    dp: np.ndarray
    ddp: np.ndarray
    R: np.ndarray
    omega: np.ndarray
    domega: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """(N, 4) task vector [x, y, z, phi]."""
        return np.column_stack([self.p, self.phi])

    @property
    def dx(self) -> np.ndarray:
        return np.column_stack([self.dp, self.dphi])

    @property
    def ddx(self) -> np.ndarray:
        return np.column_stack([self.ddp, self.ddphi])


@dataclass(frozen=True)
class JointTrajectory:
    """Joint trajectory sampled at times ``t`` (N,): ``q, dq, ddq`` (N, n)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])
