r"""Identification data: joint positions, velocities, accelerations and torques over time.

Simulated data (:func:`simulate_data`): the true robot (optionally with a payload) follows
an excitation under computed torque with its own model, every log row satisfying
``tau = Y(q, dq, ddq) pi_true`` exactly; seeded noise on q and tau and encoder quantization
are added afterwards, and a noisy q is then differentiated as a user's measured q would be
(:func:`derivatives`: zero-phase Butterworth filtering and central differences).

The excitations are in :mod:`.excitation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError
from ..trajectory import JointTrajectory

MIN_CUTOFF = 1e-3  # of the Nyquist frequency: a 4th-order Butterworth in (b, a) form keeps 1e-5 of a constant there


@dataclass(frozen=True)
class IdentificationData:
    """t (N,) [s]; q, dq, ddq, tau (N, n)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t)
        if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise WorkbenchError("the time column must be finite and increasing", "data.t")
        for name in ("q", "dq", "ddq", "tau"):
            a = np.asarray(getattr(self, name))
            if a.shape[0] != t.size or a.ndim != 2:
                raise WorkbenchError(f"{name} must have one row per time sample, got shape {a.shape}", f"data.{name}")
            if not np.all(np.isfinite(a)):
                k = int(np.argmax(~np.isfinite(a).all(axis=1)))
                raise WorkbenchError(f"{name} is not finite at t = {t[k]:.4g} s (row {k + 1})", f"data.{name}")

    def split(self, fraction: float) -> tuple[IdentificationData, IdentificationData]:
        """(the first samples, the last ``fraction`` (0, 1) of them, rounded up): two
        time-contiguous parts of at least 2 samples each, as a log's fit and held-out parts."""
        N = self.t.size
        k = N - int(np.ceil(fraction * N - 1e-9))
        if not 0 < fraction < 1 or k < 2 or N - k < 2:
            raise WorkbenchError(
                f"{N} samples do not split into two parts of at least 2 ({fraction:g} held out)", "data"
            )
        part = lambda s: IdentificationData(  # noqa: E731
            t=self.t[s], q=self.q[s], dq=self.dq[s], ddq=self.ddq[s], tau=self.tau[s]
        )
        return part(slice(0, k)), part(slice(k, None))


def derivatives(t: np.ndarray, q: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, ddq) of sampled positions: zero-phase 4th-order Butterworth low-pass at
    ``cutoff`` [Hz] (scipy's filtfilt), then central differences."""
    from scipy.signal import butter, filtfilt

    dt = float(np.mean(np.diff(t)))
    nyquist = 0.5 / dt
    if not 0 < cutoff < nyquist:
        raise WorkbenchError(f"the cut-off must lie in (0, {nyquist:.4g}) Hz (the Nyquist frequency)", "cutoff")
    if cutoff < MIN_CUTOFF * nyquist:  # the filter's polynomials lose their digits: it returns noise, or fails
        raise WorkbenchError(
            f"the cut-off must be at least {MIN_CUTOFF:g} of the Nyquist frequency, {MIN_CUTOFF * nyquist:.4g} Hz "
            "(below, a 4th-order Butterworth filter loses its precision): a higher cut-off, or fewer samples a second",
            "cutoff",
        )
    b, a = butter(4, cutoff / nyquist)
    qf = filtfilt(b, a, q, axis=0)
    dq = np.gradient(qf, t, axis=0)
    ddq = np.gradient(dq, t, axis=0)
    return qf, dq, ddq


def simulate_data(
    plant,
    robot,
    joints: JointTrajectory,
    noise_q: float = 0.0,
    noise_tau: np.ndarray | float = 0.0,
    quantization: float = 0.0,
    cutoff: float = 20.0,
    seed: int = 0,
) -> IdentificationData:
    """The plant following ``joints`` under computed torque with its own parameters (so it
    tracks closely), then measured: q with seeded noise and encoder steps of
    ``quantization`` [rad, m], tau with seeded noise (a number or one per joint). Noise-free
    data keep the plant's exact dq, ddq; noisy q is differentiated by :func:`derivatives`."""
    from ..controllers.laws import InverseDynamics, Model
    from ..controllers.sim import Controller, Reference, simulate

    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    # the loop's numbers folded in (its gains are fixed here): the least squares on these data
    # turn a loop's last-bit differences into 1e-9 of an estimate's error, and the data stay
    # bitwise those of the workbench before loops took their parameters as inputs
    log = simulate(plant, Controller(robot, law), Reference.from_joints(robot, joints), parametric=False)
    rng = np.random.default_rng(seed)
    q, tau = log.q.copy(), log.tau.copy()
    if noise_q:
        q = q + rng.normal(0.0, noise_q, q.shape)
    if quantization:
        q = np.round(q / quantization) * quantization
    sigma = np.broadcast_to(np.asarray(noise_tau, dtype=float), (robot.n,))
    if np.any(sigma):
        tau = tau + rng.normal(size=tau.shape) * sigma
    if noise_q or quantization:
        q, dq, ddq = derivatives(log.t, q, cutoff)
    else:
        dq, ddq = log.dq, log.ddq
    return IdentificationData(t=log.t, q=q, dq=dq, ddq=ddq, tau=tau)


def read_csv(path, n: int, cutoff: float) -> IdentificationData:
    """Data from a CSV file with a header line: ``t, q1..qn, tau1..taun`` and optionally
    ``dq1..dqn, ddq1..ddqn`` (else differentiated by :func:`derivatives` at ``cutoff`` [Hz]).
    Every value, read or differentiated, is of magnitude at most
    :data:`~workbench.problem.MAX_MAGNITUDE`: the regressor squares velocities, and beyond
    that its normal equations overflow (errors name the column, never its values)."""
    from ..csvdata import read_columns
    from ..problem import MAX_MAGNITUDE

    need = ["t", *(f"q{i + 1}" for i in range(n)), *(f"tau{i + 1}" for i in range(n))]
    rates = tuple(f"{p}{i + 1}" for p in ("dq", "ddq") for i in range(n))
    columns = read_columns(path, need, known=rates)
    t = columns["t"]
    stack = lambda prefix: np.column_stack([columns[f"{prefix}{i + 1}"] for i in range(n)])  # noqa: E731
    q, tau = stack("q"), stack("tau")
    if all(name in columns for name in rates):
        dq, ddq = stack("dq"), stack("ddq")
    else:
        if t.size < 16:
            raise WorkbenchError(f"{path}: {t.size} samples are too few to differentiate (at least 16)", "csv")
        with np.errstate(all="ignore"):
            q, dq, ddq = derivatives(t, q, cutoff)
        for name, values in (("q", q), ("dq", dq), ("ddq", ddq)):
            bad = ~(np.abs(values) <= MAX_MAGNITUDE)  # also NaN
            if bad.any():
                k, j = np.argwhere(bad)[0]
                raise WorkbenchError(
                    f"{path}: {name}{j + 1}, filtered and differentiated from q{j + 1}, is not a number of "
                    f"magnitude at most {MAX_MAGNITUDE:g} at row {k + 2} (time steps too short for its changes?)",
                    "csv",
                )
    return IdentificationData(t=t, q=q, dq=dq, ddq=ddq, tau=tau)
