r"""Standard deviations of the base parameters that count the noise of differentiated positions.

The least-squares covariance ``s^2 (W^T W)^-1`` of :mod:`.estimate` assumes the regressor
``W`` exact and the residuals white. With positions measured with noise and then filtered
and differentiated, neither holds: the noise reaches dq and ddq, so it sits inside ``W``
(errors in variables: it biases the estimate towards zero where a column is barely
excited, as ddq of the SCARA's d3 with its rotor I_m3) and, low-passed, it is correlated
over tens of samples. The residual-based std then understates the error (identify-scara:
I_m3 at about 1.5 of its std on average over seeds, where a std means 1).

:func:`bootstrap_std` measures instead (a parametric bootstrap): the world is the low-passed
positions and the WLS estimate, its torques ``W(q_s) beta_wls``; every draw adds noise of
the level the data show (positions: the rms of what the low-pass removed; torques: the WLS
residual rms of each joint), differentiates as the data were, and estimates again. The std
is the rms of each method's draws about the world's beta: spread and bias together.
"""

from __future__ import annotations

import numpy as np

from ..robots import Robot
from .data import IdentificationData
from .estimate import Identification, identify

BOOTSTRAPPED = ("ols", "wls")  # the estimators drawn again; the others keep the WLS covariance, as they did


def bootstrap_std(
    robot: Robot, data: IdentificationData, result: Identification, draws: int = 30, seed: int = 0
) -> dict[str, np.ndarray]:
    """Per estimate of ``result`` (fitted on ``data``, whose q were differentiated: its
    ``differentiation``) the bootstrap std (r,) of its base parameters over ``draws``
    seeded draws; methods other than ols and wls take the wls one (they share its
    covariance in :func:`.estimate.identify`)."""
    how = data.differentiation
    if how is None:
        raise ValueError("bootstrap_std needs data differentiated from measured positions")
    base = result.base
    world = result.estimates["wls"] if "wls" in result.estimates else next(iter(result.estimates.values()))
    smooth = how.smooth()
    sigma_q = np.sqrt(np.mean((how.q - smooth) ** 2, axis=0))
    t, q, dq, ddq = how.states(smooth)
    clean = (base.stacked(robot, q, dq, ddq) @ world.beta).reshape(t.size, robot.n)
    sigma_tau = world.residual_rms
    rng = np.random.default_rng([seed, 0xB0075])  # a stream apart from the data's own noise of the same seed
    methods = tuple(m for m in BOOTSTRAPPED if m in result.estimates) or ("wls",)
    draws_of: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    for _ in range(draws):
        tb, qb, dqb, ddqb = how.states(smooth + rng.normal(size=smooth.shape) * sigma_q)
        tau = clean + rng.normal(size=clean.shape) * sigma_tau
        again = identify(robot, IdentificationData(tb, qb, dqb, ddqb, tau), methods, base)
        for m in methods:
            draws_of[m].append(again.estimates[m].beta)
    std = {m: np.sqrt(np.mean((np.array(b) - world.beta) ** 2, axis=0)) for m, b in draws_of.items()}
    fallback = std.get("wls", next(iter(std.values())))
    return {m: std.get(m, fallback) for m in result.estimates}
