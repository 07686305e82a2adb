r"""Input shaping: the reference convolved with impulses that cancel a mode's residual vibration.

A ZV (zero vibration) shaper of a mode of frequency omega and damping ratio zeta is two
impulses, ``A_1 = 1 / (1 + K)`` at 0 and ``A_2 = K / (1 + K)`` at half the damped period
``pi / omega_d``, ``K = exp(-zeta pi / sqrt(1 - zeta^2))``, ``omega_d = omega sqrt(1 - zeta^2)``
(Singer and Seering 1990): the vibration the first impulse starts, the second one cancels
in a linear system, at the cost of a move longer by half a period. The joint reference is
shaped as ``q_s(t) = A_1 q(t) + A_2 q(t - t_2)`` (and so its rates, exactly), and the task
reference is the forward kinematics of the shaped joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError
from ..robots import Robot
from ..trajectory import JointTrajectory
from .sim import Reference


@dataclass(frozen=True)
class ZVShaper:
    """A ZV shaper tuned to ``frequency_hz`` [Hz] and ``damping_ratio`` (in [0, 1))."""

    frequency_hz: float
    damping_ratio: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise WorkbenchError(f"expected a frequency > 0 [Hz], got {self.frequency_hz}", "frequency_hz")
        if not (0 <= self.damping_ratio < 1):
            raise WorkbenchError(
                f"expected a damping ratio in [0, 1), got {self.damping_ratio}", "shaper.damping_ratio"
            )

    def impulses(self) -> tuple[np.ndarray, np.ndarray]:
        """(amplitudes (2,), times (2,) [s])."""
        z = self.damping_ratio
        K = np.exp(-z * np.pi / np.sqrt(1 - z**2))
        wd = 2 * np.pi * self.frequency_hz * np.sqrt(1 - z**2)
        return np.array([1.0, K]) / (1 + K), np.array([0.0, np.pi / wd])

    def shape(self, robot: Robot, reference: Reference) -> Reference:
        """The reference convolved with the impulses (held at its start before them), same times."""
        j = reference.joints
        A, T = self.impulses()
        self.check_duration(float(j.t[-1] - j.t[0]))

        def delayed(y: np.ndarray, tau: float) -> np.ndarray:
            return np.column_stack([np.interp(j.t - tau, j.t, y[:, c]) for c in range(y.shape[1])])

        def conv(y: np.ndarray, rate: bool) -> np.ndarray:
            out = A[0] * y
            late = delayed(y, T[1])
            if rate:  # a rate is zero before the reference starts
                late[j.t - T[1] < j.t[0]] = 0.0
            return out + A[1] * late

        shaped = JointTrajectory(t=j.t, q=conv(j.q, False), dq=conv(j.dq, True), ddq=conv(j.ddq, True))
        return Reference.from_joints(robot, shaped)

    def check_duration(self, duration: float, key: str = "shaper.frequency_hz") -> None:
        """Refuse a delay as long as the reference (``duration`` [s]): the shaped move would not end."""
        delay = float(self.impulses()[1][-1])
        if delay >= duration:
            raise WorkbenchError(
                f"the shaper's delay {delay:.4g} s (half the damped period of {self.frequency_hz:g} Hz) is not shorter "
                f"than the reference ({duration:.4g} s)",
                key,
            )

    def describe(self) -> dict:
        A, T = self.impulses()
        return {"kind": "zv", "frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio,
                "amplitudes": A.tolist(), "times_s": T.tolist()}  # fmt: skip
