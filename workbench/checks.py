"""Runs that go wrong say so: a joint trajectory checked against its limits after the run.

A stage hands its :class:`Violation` s to :func:`workbench.solve.solve`, which fails with the
first one (one line, exit 2, nothing written) unless the problem file says
``[output] limits = "report"``: then the results are written, the terminal gets one
warning line per kind and summary.json a ``warnings`` list. A run whose joints leave their
range, rates or accelerations, whose controller commands a motor beyond its torque limit
(the plant saturates it: the result is not the law's), or whose tracking error passes
``[output] max_position_error``, is not a result to hand on silently.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .robots import Limits

TOLERANCE = 1e-6  # relative: a QP keeps its bounds to its solver's precision


@dataclass(frozen=True)
class Violation:
    """``kind`` (joint range, joint rate, joint acceleration, tracking error), the ``run``'s
    label, the stage ``key``, and the one-line ``message`` (what, when, which joint, the
    limit)."""

    kind: str
    run: str
    key: str
    message: str
    t: float

    def as_dict(self) -> dict:
        return asdict(self)


def _first(over: np.ndarray) -> tuple[int, int] | None:
    """(sample, joint) of the earliest True of an (N, n) mask, None without one."""
    rows = np.flatnonzero(over.any(axis=1))
    if not rows.size:
        return None
    k = int(rows[0])
    return k, int(np.argmax(over[k]))


def joint_violations(
    key: str,
    run: str,
    joint_names: tuple[str, ...],
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    limits: Limits,
    ddq: np.ndarray | None = None,
) -> list[Violation]:
    """The earliest sample where a joint leaves its range, its rate limit and (``ddq``
    given) its acceleration limit, one Violation per kind."""
    out = []
    span = np.where(np.isfinite(limits.q_max - limits.q_min), limits.q_max - limits.q_min, 1.0)
    slack = TOLERANCE * span
    checks = [
        ("joint range", (q > limits.q_max + slack) | (q < limits.q_min - slack), q, None),
        ("joint rate", np.abs(dq) > limits.dq_max * (1 + TOLERANCE), dq, limits.dq_max),
    ]
    if ddq is not None:
        checks.append(("joint acceleration", np.abs(ddq) > limits.ddq_max * (1 + TOLERANCE), ddq, limits.ddq_max))
    for kind, over, values, bound in checks:
        over = over & np.isfinite(values)
        hit = _first(over)
        if hit is None:
            continue
        k, j = hit
        if bound is None:
            what = f"reaches {q[k, j]:.4g}, outside its range [{limits.q_min[j]:.4g}, {limits.q_max[j]:.4g}],"
        else:
            peak = np.nanmax(np.abs(values[:, j]))
            what = (
                f"reaches the {kind.split()[1]} {values[k, j]:.4g} (up to {peak:.4g}), beyond its limit {bound[j]:.4g},"
            )
        message = f"run {run!r}: joint {joint_names[j]} {what} at t = {t[k]:.3f} s"
        out.append(Violation(kind, run, key, message, float(t[k])))
    return out


def torque_violation(
    key: str, run: str, joint_names: tuple[str, ...], t: np.ndarray, u: np.ndarray, tau_max: np.ndarray
) -> list[Violation]:
    """The earliest sample where the commanded torque u (N, n) passes the motors' ``tau_max``
    (n,) [N m, N] (relative :data:`TOLERANCE`: a QP keeps the bound to its precision)."""
    tau_max = np.asarray(tau_max, dtype=float)
    hit = _first((np.abs(u) > tau_max * (1 + TOLERANCE)) & np.isfinite(u))
    if hit is None:
        return []
    k, j = hit
    over = np.flatnonzero(np.abs(u[:, j]) > tau_max[j] * (1 + TOLERANCE))
    message = (
        f"run {run!r}: joint {joint_names[j]} is commanded {u[k, j]:.4g} (up to {np.nanmax(np.abs(u[:, j])):.4g}),"
        f" beyond its torque limit {tau_max[j]:.4g}, at t = {t[k]:.3f} s ({over.size} steps; the plant saturates it)"
    )
    return [Violation("torque limit", run, key, message, float(t[k]))]


def tracking_violation(key: str, run: str, t: np.ndarray, error: np.ndarray, bound: float | None) -> list[Violation]:
    """The earliest sample where the position error norm (N,) [m] passes ``bound``."""
    if bound is None:
        return []
    over = np.flatnonzero(error > bound)
    if not over.size:
        return []
    k = int(over[0])
    message = (
        f"run {run!r}: the position error reaches {error[k]:.4g} m (up to {np.nanmax(error):.4g}) at "
        f"t = {t[k]:.3f} s, beyond [output] max_position_error = {bound:.4g} m"
    )
    return [Violation("tracking error", run, key, message, float(t[k]))]


def check_run(
    key: str,
    run: str,
    joint_names: tuple[str, ...],
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    limits: Limits,
    ddq: np.ndarray | None = None,
    error: np.ndarray | None = None,
    bound: float | None = None,
    u: np.ndarray | None = None,
) -> list[Violation]:
    """Every check of one run, the one call a stage makes: its joints against ``limits``
    (accelerations with ``ddq``), its commanded torques ``u`` (N, n) against the limits'
    ``tau_max``, its position error (N,) [m] against ``bound``."""
    out = joint_violations(key, run, joint_names, t, q, dq, limits, ddq)
    if u is not None:
        out += torque_violation(key, run, joint_names, t, u, limits.tau_max)
    if error is not None:
        out += tracking_violation(key, run, t, error, bound)
    return out
