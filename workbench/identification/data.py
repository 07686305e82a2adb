r"""Identification data: joint positions, velocities, accelerations and torques over time.

Simulated data (:func:`simulate_data`): the true robot (optionally with a payload) follows
an excitation under computed torque with its own model, every log row satisfying
``tau = Y(q, dq, ddq) pi_true`` exactly; seeded noise on q and tau and encoder quantization
are added afterwards, and a noisy q is then differentiated as a user's measured q would be
(:func:`derivatives`: zero-phase Butterworth filtering and central differences).

An excitation is a finite Fourier series per joint (Swevers et al.),

.. math::
    q_j(t) = q_{0,j} + \sum_{l=1}^{L} \frac{a_{jl}}{\omega_f l} \sin(\omega_f l t)
             - \frac{b_{jl}}{\omega_f l} (\cos(\omega_f l t) - 1),

periodic in ``2 pi / omega_f``, starting at q_0; it starts (and ends) at rest when
``sum_l a_jl = 0`` and ``sum_l b_jl l = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError
from ..trajectory import JointTrajectory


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


@dataclass(frozen=True)
class Excitation:
    """Fourier coefficients a, b (n, L), offsets q0 (n,), base frequency omega_f [rad/s]."""

    a: np.ndarray
    b: np.ndarray
    q0: np.ndarray
    omega_f: float

    @property
    def period(self) -> float:
        return 2 * np.pi / self.omega_f

    def sample(self, rate: float, periods: int = 1) -> JointTrajectory:
        """q, dq, ddq over ``periods`` periods at ``rate`` [Hz]."""
        t = np.arange(int(round(periods * self.period * rate)) + 1) / rate
        L = self.a.shape[1]
        w = self.omega_f * np.arange(1, L + 1)  # (L,)
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))  # (N, L)
        q = self.q0 + s @ (self.a / w).T - (c - 1) @ (self.b / w).T
        dq = c @ self.a.T + s @ self.b.T
        ddq = -s @ (self.a * w).T + c @ (self.b * w).T
        return JointTrajectory(t=t, q=q, dq=dq, ddq=ddq)


def random_excitation(q0, amplitude, omega_f: float, harmonics: int, seed: int = 0) -> Excitation:
    """Random coefficients at rest at the start, scaled so that each joint moves at most
    ``amplitude`` (n,) from q0 (n,)."""
    q0, amplitude = np.asarray(q0, dtype=float), np.asarray(amplitude, dtype=float)
    n, L = q0.size, harmonics
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, L)), rng.normal(size=(n, L))
    a -= a.mean(axis=1, keepdims=True)  # sum_l a_jl = 0
    ell = np.arange(1, L + 1)
    b -= np.outer(b @ ell, ell) / (ell @ ell)  # sum_l b_jl l = 0
    traj = Excitation(a, b, q0, omega_f).sample(200.0 * L / (2 * np.pi) * omega_f + 50.0)
    reach = np.abs(traj.q - q0).max(axis=0)
    scale = amplitude / np.maximum(reach, 1e-12)
    return Excitation(a * scale[:, None], b * scale[:, None], q0, omega_f)


def derivatives(t: np.ndarray, q: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, ddq) of sampled positions: zero-phase 4th-order Butterworth low-pass at
    ``cutoff`` [Hz] (scipy's filtfilt), then central differences."""
    from scipy.signal import butter, filtfilt

    dt = float(np.mean(np.diff(t)))
    nyquist = 0.5 / dt
    if not 0 < cutoff < nyquist:
        raise WorkbenchError(f"the cut-off must lie in (0, {nyquist:.4g}) Hz (the Nyquist frequency)", "cutoff")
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
    from ..control.laws import InverseDynamics, Model
    from ..control.sim import Controller, Reference, simulate

    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    log = simulate(plant, Controller(robot, law), Reference.from_joints(robot, joints))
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
