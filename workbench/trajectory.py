"""Sampled trajectories handed from stage to stage (frozen, numpy arrays)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import WorkbenchError

MAX_SAMPLES = 10_000_000  # of one time series: ten million rows of a few dozen columns are GiBs already


def sample_count(duration: float, rate: float, key: str | None = None, what: str | None = None) -> int:
    """The samples ``round(duration * rate) + 1`` of ``duration`` [s] at ``rate`` [Hz], each
    time series an array of that many rows: a WorkbenchError under ``key`` when they would be
    more than :data:`MAX_SAMPLES` (a typo of a few digits fails here instead of filling the
    memory). ``what``: the product's words in the message (default: the duration and the rate)."""
    product = float(duration) * float(rate)
    if not np.isfinite(product) or product > MAX_SAMPLES * (1 + 1e-9):  # the bound, not its rounding
        what = what or f"{float(duration):.6g} s at {float(rate):.6g} Hz"
        raise WorkbenchError(
            f"at most {MAX_SAMPLES:,} samples a series ({what} is {product:.3g}): a shorter time or a lower rate", key
        )
    return int(round(product)) + 1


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

    def reference(self) -> np.ndarray:
        """(N, REFERENCE.size) rows of :data:`workbench.tasks.REFERENCE` (R column-major),
        packed once (a 30 s plan at 1 kHz takes 10 ms) and read-only, as the fields are."""
        cached = self.__dict__.get("_reference")
        if cached is None:
            from .tasks import REFERENCE

            R = self.R.transpose(0, 2, 1).reshape(-1, 9)  # column-major vec
            fields = {k: getattr(self, k) for k in REFERENCE.sizes if k != "R"}
            cached = REFERENCE.pack(R=R, **fields)
            cached.setflags(write=False)
            object.__setattr__(self, "_reference", cached)  # frozen: a cache, not a field
        return cached

    @classmethod
    def from_reference(cls, t: np.ndarray, X: np.ndarray) -> TaskTrajectory:
        """The inverse of :meth:`reference` for rows ``X`` (N, REFERENCE.size) at times ``t``."""
        from .tasks import REFERENCE

        parts = REFERENCE.split(X)
        R = parts.pop("R").reshape(-1, 3, 3).transpose(0, 2, 1)
        scalars = {k: parts.pop(k)[:, 0] for k in ("phi", "dphi", "ddphi")}
        return cls(t=t, R=R, **parts, **scalars)

    def rates(self, components: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration references (N, m) of task components (``workbench.tasks``)."""
        from .tasks import ERRORS

        idx = [ERRORS.index(c) for c in components]
        dx = np.column_stack([self.dp, self.dphi, self.omega])[:, idx]
        ddx = np.column_stack([self.ddp, self.ddphi, self.domega])[:, idx]
        return dx, ddx

    def every(self, k: int) -> TaskTrajectory:
        """Every k-th sample."""
        return TaskTrajectory(**{f: getattr(self, f)[::k] for f in self.__dataclass_fields__})

    def until(self, t_end: float) -> TaskTrajectory:
        """The samples up to ``t_end`` [s]."""
        m = self.t <= t_end + 1e-12
        return TaskTrajectory(**{f: getattr(self, f)[m] for f in self.__dataclass_fields__})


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
