r"""Trapezoidal speed profiles as CasADi expressions (report Section 3).

A segment's normalized path coordinate ``sigma`` goes from 0 to 1 in time ``D`` with an
acceleration phase of ``pa * D``, a cruise and a deceleration phase of ``pd * D``
(``pa, pd`` are fractions, ``pa + pd <= 1``). From the percentages follow

.. math::
    \dot\sigma_c = \frac{1}{D (1 - (p_a + p_d)/2)}, \quad
    \ddot\sigma_a = \frac{\dot\sigma_c}{p_a D}, \quad
    \ddot\sigma_d = \frac{\dot\sigma_c}{p_d D}.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class Trapezoid:
    """Profile numbers: duration ``D`` [s], phase fractions, cruise rate [1/s] and the
    acceleration and deceleration of sigma [1/s^2]."""

    D: float
    pa: float
    pd: float

    @property
    def cruise_rate(self) -> float:
        return 1.0 / (self.D * (1.0 - 0.5 * (self.pa + self.pd)))

    @property
    def acceleration(self) -> float:
        return self.cruise_rate / (self.pa * self.D)

    @property
    def deceleration(self) -> float:
        return self.cruise_rate / (self.pd * self.D)

    @property
    def t_accel(self) -> float:
        return self.pa * self.D

    @property
    def t_decel(self) -> float:
        return self.pd * self.D


def trapezoid(tau, D, pa, pd):
    """sigma(tau) for time ``tau`` since the start (SX or MX; D, pa, pd may be symbolic).

    0 before the start, 1 after the end; C1 (velocity continuous), with steps in the
    acceleration at the phase switches.
    """
    ta, td = pa * D, pd * D
    v = 1.0 / (D - 0.5 * (ta + td))
    rise = 0.5 * v / ta * tau**2
    cruise = v * (tau - 0.5 * ta)
    fall = 1.0 - 0.5 * v / td * (D - tau) ** 2
    return ca.if_else(
        tau <= 0,
        0.0,
        ca.if_else(tau < ta, rise, ca.if_else(tau <= D - td, cruise, ca.if_else(tau < D, fall, 1.0))),
    )
