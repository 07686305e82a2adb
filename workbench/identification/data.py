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


TORQUES = ("held", "sampled")  # how a row's torque relates to the positions around it


@dataclass(frozen=True)
class Differentiation:
    """How measured positions became the states of the regressor: the measured ``t`` (N,)
    and ``q`` (N, n), the filter's ``cutoff`` [Hz] and ``torque``: ``held`` (row k's torque
    acts from t[k] to t[k+1], as a digital controller's zero-order hold: the states are
    taken at the middle of that period, N - 1 rows) or ``sampled`` (the torque at the
    instant t[k]: the states at t[k], N rows). Kept with the data so that the
    uncertainty can re-noise and re-differentiate them (:mod:`.uncertainty`)."""

    t: np.ndarray
    q: np.ndarray
    cutoff: float
    torque: str = "held"

    def states(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, q, dq, ddq) of the rows from measured positions ``q`` (N, n) at this
        differentiation's times (:func:`derivatives`, :func:`held_states`)."""
        if self.torque == "held":
            return held_states(self.t, q, self.cutoff)
        return (self.t, *derivatives(self.t, q, self.cutoff))

    def rows(self, tau: np.ndarray) -> np.ndarray:
        """The measured torques (N, n) that go with :meth:`states`' rows."""
        return tau[:-1] if self.torque == "held" else tau

    def smooth(self) -> np.ndarray:
        """The measured positions through the zero-phase low-pass alone (N, n)."""
        return lowpass(self.t, self.q, self.cutoff)


@dataclass(frozen=True)
class IdentificationData:
    """t (N,) [s]; q, dq, ddq, tau (N, n); ``differentiation``: how q, dq, ddq were made
    from measured positions (None: given or exact)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    differentiation: Differentiation | None = None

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
        )  # the parts keep no differentiation: their rows are no longer the whole measurement's
        return part(slice(0, k)), part(slice(k, None))


def derivatives(t: np.ndarray, q: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, ddq) of sampled positions at their own times: zero-phase 4th-order
    Butterworth low-pass at ``cutoff`` [Hz] (scipy's filtfilt), then central differences.
    For torques sampled at the same instants; a torque held over the sample period goes
    with :func:`held_states`."""
    qf = lowpass(t, q, cutoff)
    dq = np.gradient(qf, t, axis=0)
    ddq = np.gradient(dq, t, axis=0)
    return qf, dq, ddq


def held_states(t: np.ndarray, q: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, dq, ddq) (N - 1 rows) at the middle of each sample period, for a torque held
    from t[k] to t[k+1]: the low-passed positions averaged over the period, their
    difference over it, and the change of the central-difference velocity over it (the
    mean acceleration the held torque made). Central differences at t[k] instead mix the
    accelerations of the periods before and after: half a period late, which on the
    SCARA's joint 4 (28 rad/s^2 at up to 1 Hz, 1 kHz samples) is 0.1 rad/s^2 and moved I_l4
    by -170 % and I_m4 by +6 % on noise-free data."""
    qf = lowpass(t, q, cutoff)
    step = np.diff(t)[:, None]
    dq = np.gradient(qf, t, axis=0)
    return 0.5 * (t[1:] + t[:-1]), 0.5 * (qf[1:] + qf[:-1]), np.diff(qf, axis=0) / step, np.diff(dq, axis=0) / step


def lowpass(t: np.ndarray, q: np.ndarray, cutoff: float) -> np.ndarray:
    """Positions (N, n) through a zero-phase 4th-order Butterworth low-pass at ``cutoff``
    [Hz] (scipy's filtfilt), the cut-off checked against the samples' rate."""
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
    return filtfilt(b, a, q, axis=0)


def simulate_data(
    plant,
    robot,
    joints: JointTrajectory,
    noise_q: float = 0.0,
    noise_tau: np.ndarray | float = 0.0,
    quantization: float = 0.0,
    cutoff: float = 20.0,
    seed: int = 0,
    torque: str = "held",
) -> IdentificationData:
    """The plant following ``joints`` under computed torque with its own parameters (so it
    tracks closely), then measured: q with seeded noise and encoder steps of
    ``quantization`` [rad, m], tau with seeded noise (a number or one per joint). Noise-free
    data keep the plant's exact dq, ddq; noisy q is differentiated (:class:`Differentiation`:
    the controller holds its torque over each period, ``torque`` = "held", unless
    "sampled" is asked for)."""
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
        return differentiated(log.t, q, tau, cutoff, torque)
    return IdentificationData(t=log.t, q=q, dq=log.dq, ddq=log.ddq, tau=tau)


def differentiated(t: np.ndarray, q: np.ndarray, tau: np.ndarray, cutoff: float, torque: str) -> IdentificationData:
    """Data from measured positions and torques (N rows each), q differentiated as
    ``torque`` says (:class:`Differentiation`)."""
    if torque not in TORQUES:
        raise WorkbenchError(f"expected one of {', '.join(TORQUES)}, got {torque!r}", "torque")
    how = Differentiation(t, q, cutoff, torque)
    ts, qs, dq, ddq = how.states(q)
    return IdentificationData(t=ts, q=qs, dq=dq, ddq=ddq, tau=how.rows(tau), differentiation=how)


def read_csv(path, n: int, cutoff: float, torque: str = "held") -> IdentificationData:
    """Data from a CSV file with a header line: ``t, q1..qn, tau1..taun`` and optionally
    ``dq1..dqn, ddq1..ddqn`` (used as they are; else q is differentiated at ``cutoff`` [Hz]
    as ``torque`` says, :class:`Differentiation`).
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
    how = None
    if all(name in columns for name in rates):
        dq, ddq = stack("dq"), stack("ddq")
    else:
        if t.size < 16:
            raise WorkbenchError(f"{path}: {t.size} samples are too few to differentiate (at least 16)", "csv")
        how = Differentiation(t, q, cutoff, torque)
        with np.errstate(all="ignore"):
            t, q, dq, ddq = how.states(q)
        tau = how.rows(tau)
        for name, values in (("q", q), ("dq", dq), ("ddq", ddq)):
            bad = ~(np.abs(values) <= MAX_MAGNITUDE)  # also NaN
            if bad.any():
                k, j = np.argwhere(bad)[0]
                raise WorkbenchError(
                    f"{path}: {name}{j + 1}, filtered and differentiated from q{j + 1}, is not a number of "
                    f"magnitude at most {MAX_MAGNITUDE:g} at row {k + 2} (time steps too short for its changes?)",
                    "csv",
                )
    return IdentificationData(t=t, q=q, dq=dq, ddq=ddq, tau=tau, differentiation=how)
