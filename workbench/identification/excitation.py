r"""Excitation trajectories: finite Fourier series per joint (Swevers et al. 1997),

.. math::
    q_j(t) = q_{0,j} + \sum_{l=1}^{L} \frac{a_{jl}}{\omega_f l} \sin(\omega_f l t)
             - \frac{b_{jl}}{\omega_f l} (\cos(\omega_f l t) - 1),

periodic in ``2 pi / omega_f`` and starting at q_0; at rest at the start (and so at the end
of each period) when ``sum_l a_jl = 0`` and ``sum_l b_jl l = 0``.

:func:`optimal_excitation` chooses the coefficients by a CasADi/IPOPT NLP over samples of
one period: it minimizes the condition number of the stacked base regressor (its
Frobenius form ``|M|_F |M^-1|_F`` for ``M = W^T W``, smooth where the 2-norm one is not), or
maximizes ``log det M``, under the joint position, velocity, acceleration and torque limits
at the samples (tightened by a margin, and checked again at the data's rate).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import SolverError, WorkbenchError
from ..robots import Limits, Robot
from ..trajectory import JointTrajectory, sample_count
from .base import BaseParameters, column_scale

CRITERIA = ("cond", "logdet")
HESSIANS = ("exact", "limited-memory")
REACH_SAMPLES = 100_000  # at most, over the period that scales a random excitation (>= 200 a highest harmonic)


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

    def samples_text(self, rate: float, periods: int = 1) -> str:
        """The product that counts the samples of :meth:`sample`, in words for an error."""
        f = self.omega_f / (2 * np.pi)
        return f"{periods} period{'s' if periods != 1 else ''} of a {f:.6g} Hz base frequency at {rate:.6g} Hz"

    def sample(self, rate: float, periods: int = 1) -> JointTrajectory:
        """q, dq, ddq over ``periods`` periods at ``rate`` [Hz] (at most
        :data:`~workbench.trajectory.MAX_SAMPLES` samples)."""
        t = np.arange(sample_count(periods * self.period, rate, "excitation", self.samples_text(rate, periods))) / rate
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
    rate = 200.0 * L / (2 * np.pi) * omega_f + 50.0  # 200 samples a period of the highest harmonic, and more
    rate = min(rate, REACH_SAMPLES * omega_f / (2 * np.pi))  # no more samples than it takes (a slow excitation)
    traj = Excitation(a, b, q0, omega_f).sample(rate)
    reach = np.abs(traj.q - q0).max(axis=0)
    scale = amplitude / np.maximum(reach, 1e-12)
    return Excitation(a * scale[:, None], b * scale[:, None], q0, omega_f)


def _series(a, b, q0, omega_f: float, t: np.ndarray):
    """q, dq, ddq (n, M) at times t (M,) of coefficients a, b (n, L) (numpy or CasADi)."""
    L = a.shape[1]
    w = omega_f * np.arange(1, L + 1)
    S, C = np.sin(np.outer(w, t)), np.cos(np.outer(w, t))  # (L, M)
    inv_w, wd = np.diag(1 / w), np.diag(w)
    ones = np.ones((1, t.size))
    q0 = ca.reshape(q0, -1, 1) if isinstance(q0, (ca.DM, ca.MX, ca.SX)) else np.reshape(q0, (-1, 1))
    q = q0 @ ones + a @ (inv_w @ S) - b @ (inv_w @ (C - 1))
    dq = a @ C + b @ S
    ddq = -a @ (wd @ S) + b @ (wd @ C)
    return q, dq, ddq


@dataclass(frozen=True)
class Design:
    """The optimized excitation, its criterion, the condition numbers (sampled at the data's
    rate) of it and of the random start, the NLP's status and time."""

    excitation: Excitation
    criterion: str
    cond: float
    cond_random: float
    status: str
    solve_s: float


def regressor_cond(
    robot: Robot, base: BaseParameters, joints: JointTrajectory, prior: np.ndarray | None = None
) -> float:
    """The condition number of the stacked base regressor, its columns scaled by the base
    parameters of ``prior`` (default: the robot's pi)."""
    prior = robot.pi if prior is None else prior
    W = base.regressor(robot.regressor(joints.q, joints.dq, joints.ddq)).reshape(-1, base.rank)
    W = W * column_scale(W, base.of(prior))
    s = np.linalg.svd(W, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def check_limits(robot: Robot, joints: JointTrajectory, limits: Limits, key: str) -> None:
    """Raise naming the joint, the quantity and the time where the excitation leaves a limit."""
    tau = robot.inverse_dynamics(joints.q, joints.dq, joints.ddq)
    checks = (
        ("position", joints.q < limits.q_min - 1e-9, joints.q > limits.q_max + 1e-9),
        ("velocity", np.abs(joints.dq) > limits.dq_max * (1 + 1e-6), None),
        ("acceleration", np.abs(joints.ddq) > limits.ddq_max * (1 + 1e-6), None),
        ("torque", np.abs(tau) > limits.tau_max * (1 + 1e-6), None),
    )
    for what, low, high in checks:
        bad = low if high is None else (low | high)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise WorkbenchError(
                f"the excitation breaks joint {robot.joint_names[j]}'s {what} limit at t = {joints.t[k]:.3f} s", key
            )


def optimal_excitation(
    robot: Robot,
    base: BaseParameters,
    start: Excitation,
    limits: Limits,
    criterion: str = "cond",
    samples: int = 60,
    margin: float = 0.05,
    max_iter: int = 150,
    rate: float = 1000.0,
    prior: np.ndarray | None = None,
    hessian: str = "exact",
) -> Design:
    """Coefficients a, b (q0 fixed) from ``start``: the NLP above over ``samples`` instants of
    one period, limits tightened by ``margin``; raises where IPOPT fails or the result
    breaks a limit at ``rate``. The regressor's columns are scaled by the base parameters of
    ``prior`` (default: the robot's pi), so that the criterion weighs each parameter by the
    torque it makes: unscaled, the rotor inertias' columns (k_r^2 ddq, up to 1e5 ddq) drive
    the design to accelerations so small that differentiated noisy positions bury them.
    ``hessian``: IPOPT's ``exact`` Hessian or its ``limited-memory`` (L-BFGS) one, which on
    a 6-joint arm costs a tenth of the time per iteration (measured on the UR5, 40 samples:
    60 iterations 81 s exact, 8.6 s limited-memory, condition numbers 740 and 844 from
    49,000). Joints without position bounds (continuous) get none."""
    prior = robot.pi if prior is None else prior
    if criterion not in CRITERIA:
        raise WorkbenchError(f"expected one of {', '.join(CRITERIA)}, got {criterion!r}", "criterion")
    n, L = start.a.shape
    opti = ca.Opti()
    a, b = opti.variable(n, L), opti.variable(n, L)
    t = np.arange(samples) * start.period / samples
    q, dq, ddq = _series(a, b, ca.DM(start.q0), start.omega_f, t)
    Y = robot.fn.regressor.map(samples)(q, dq, ddq)  # (n, p * samples)
    cols = list(base.columns)
    p = robot.pi.size
    W0 = base.regressor(robot.regressor(*(v.T for v in _series(start.a, start.b, start.q0, start.omega_f, t))))
    W0 = W0.reshape(-1, base.rank)
    columns = column_scale(W0, base.of(prior))  # columns in units of the prior's torques
    W0 = W0 * columns
    W = ca.vertcat(*[Y[:, k * p : (k + 1) * p][:, cols] for k in range(samples)]) @ ca.DM(np.diag(columns))
    M = W.T @ W
    scale = float(np.linalg.norm(W0.T @ W0))  # of the start: the criterion's numbers stay near 1
    if criterion == "cond":
        opti.minimize(ca.log(ca.norm_fro(M) * ca.norm_fro(ca.inv(M / scale)) / scale))
    else:
        opti.minimize(-ca.log(ca.det(M / scale)))
    ell = np.arange(1, L + 1)
    opti.subject_to(ca.sum2(a) == 0)
    opti.subject_to(b @ ell == 0)
    shrink = 1 - margin
    mid, half = (limits.q_min + limits.q_max) / 2, (limits.q_max - limits.q_min) / 2
    for j in range(n):
        if np.isfinite(half[j]):
            opti.subject_to(opti.bounded(mid[j] - shrink * half[j], q[j, :], mid[j] + shrink * half[j]))
        opti.subject_to(opti.bounded(-shrink * limits.dq_max[j], dq[j, :], shrink * limits.dq_max[j]))
        opti.subject_to(opti.bounded(-shrink * limits.ddq_max[j], ddq[j, :], shrink * limits.ddq_max[j]))
    tau = robot.fn.inverse_dynamics.map(samples)(q, dq, ddq)
    for j in range(n):
        opti.subject_to(opti.bounded(-shrink * limits.tau_max[j], tau[j, :], shrink * limits.tau_max[j]))
    opti.set_initial(a, start.a)
    opti.set_initial(b, start.b)
    if hessian not in HESSIANS:
        raise WorkbenchError(f"expected one of {', '.join(HESSIANS)}, got {hessian!r}", "hessian")
    options = {"print_level": 0, "max_iter": max_iter, "sb": "yes", "hessian_approximation": hessian}
    opti.solver("ipopt", {"print_time": False}, options)
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        status = "Solve_Succeeded"
        a_v, b_v = np.array(sol.value(a)).reshape(n, L), np.array(sol.value(b)).reshape(n, L)
    except RuntimeError:
        status = opti.stats().get("return_status", "failed")
        if status != "Maximum_Iterations_Exceeded":
            raise SolverError("identify.excitation", status, "the excitation NLP found no design") from None
        a_v, b_v = np.array(opti.debug.value(a)).reshape(n, L), np.array(opti.debug.value(b)).reshape(n, L)
    solve_s = time.perf_counter() - t0
    design = Excitation(a_v, b_v, start.q0, start.omega_f)
    dense = design.sample(rate)
    check_limits(robot, dense, limits, "identify.excitation")
    return Design(
        excitation=design,
        criterion=criterion,
        cond=regressor_cond(robot, base, dense),
        cond_random=regressor_cond(robot, base, start.sample(rate)),
        status=status,
        solve_s=solve_s,
    )
