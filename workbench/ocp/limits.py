r"""Joint and actuator limits as QP contributions: bounds on one quantity of a step's decision.

The joint limits bound the joint motion z (``quantity = "motion"``): the joint rate (order 1)
or acceleration (order 2) applied for one step ``dt``, after which ``q+ = q + dt dq+``. Each
turns its range into bounds on z:

* :class:`PositionLimit`: ``gain (q_min - q) / dt <= dq <= gain (q_max - q) / dt`` (order 1),
  ``gain (q_min - q - dt dq) / dt^2 <= ddq <= gain (q_max - q - dt dq) / dt^2`` (order 2);
  a gain in (0, 1] approaches a limit over about 1/gain steps instead of in one;
* :class:`VelocityLimit`: ``|dq| <= dq_max``, or ``(-dq_max - dq) / dt <= ddq <= (dq_max - dq) / dt``;
* :class:`AccelerationLimit`: ``|ddq| <= ddq_max`` (order 2 only);

and :class:`TorqueLimit` bounds the motor torques (``quantity = "torque"``): ``|u| <= tau_max``.

Adding a limit is one class here with a ``quantity`` and ``bounds``; a resolver's decision
takes the bounds on its part of that name (:func:`workbench.ocp.resolution.qp_terms`).
:func:`joint_limits` makes the three joint limits of a :class:`~workbench.robots.Limits`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..robots import Limits
from .qp import Bounds


@dataclass(frozen=True)
class PositionLimit:
    q_min: np.ndarray
    q_max: np.ndarray
    gain: float = 0.5
    name = "position"
    quantity = "motion"

    def bounds(self, q: ca.SX, dq: ca.SX, dt: float, order: int) -> Bounds | None:
        lo, hi = ca.DM(self.q_min), ca.DM(self.q_max)
        if order == 1:
            return Bounds(self.gain * (lo - q) / dt, self.gain * (hi - q) / dt, self.name)
        return Bounds(self.gain * (lo - q - dt * dq) / dt**2, self.gain * (hi - q - dt * dq) / dt**2, self.name)


@dataclass(frozen=True)
class VelocityLimit:
    dq_max: np.ndarray
    name = "velocity"
    quantity = "motion"

    def bounds(self, q: ca.SX, dq: ca.SX, dt: float, order: int) -> Bounds | None:
        v = ca.DM(self.dq_max)
        if order == 1:
            return Bounds(-v, v, self.name)
        return Bounds((-v - dq) / dt, (v - dq) / dt, self.name)


@dataclass(frozen=True)
class AccelerationLimit:
    ddq_max: np.ndarray
    name = "acceleration"
    quantity = "motion"

    def bounds(self, q: ca.SX, dq: ca.SX, dt: float, order: int) -> Bounds | None:
        if order == 1:
            return None
        a = ca.DM(self.ddq_max)
        return Bounds(-a, a, self.name)


@dataclass(frozen=True)
class TorqueLimit:
    tau_max: np.ndarray
    name = "torque"
    quantity = "torque"

    def bounds(self, q: ca.SX, dq: ca.SX, dt: float, order: int) -> Bounds:
        t = ca.DM(self.tau_max)
        return Bounds(-t, t, self.name)


def joint_limits(limits: Limits, position_gain: float = 0.5) -> tuple:
    """The position, velocity and acceleration limits of ``limits`` as contributions."""
    return (
        AccelerationLimit(limits.ddq_max),
        VelocityLimit(limits.dq_max),
        PositionLimit(limits.q_min, limits.q_max, position_gain),
    )
