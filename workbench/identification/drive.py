r"""The identification model of a robot's joints: the rigid bodies plus, per joint and each
optional, viscous and Coulomb friction, a torque offset and the rotor's armature,

.. math::
    \tau = Y(q, \dot q, \ddot q) \pi + F_v \dot q + F_c \tanh(\dot q / v_c) + \tau_0 + I_a \ddot q,

still linear in the parameters: the regressor gains the columns ``diag(dq)``,
``diag(tanh(dq / v_c))``, ``I`` and ``diag(ddq)``. :class:`DriveModel` carries that
regressor and the parameters with the few members of :class:`~workbench.robots.Robot` that
the base parameters and the estimators use (``n``, ``name``, ``limits``, ``pi``,
``pi_names``, ``fn.regressor``, ``regressor``, ``with_pi``, ``inverse_dynamics``), so they
serve it unchanged. Armature and the first body's inertia about its axis make one base
parameter, as they must: the QR of :mod:`.base` finds that.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import casadi as ca
import numpy as np

from ..batch import BatchFunction
from ..robots import Robot
from .bodies import pseudo_inertia

TERMS = ("viscous", "coulomb", "offset", "armature")


@dataclass(frozen=True)
class DriveTerms:
    """Which joint terms the model has; ``smoothing`` v_c [rad/s, m/s] of the Coulomb sign."""

    viscous: bool = False
    coulomb: bool = False
    offset: bool = False
    armature: bool = False
    smoothing: float = 0.01

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t for t in TERMS if getattr(self, t))


class _Fn:
    def __init__(self, model: DriveModel) -> None:
        self._model = model

    @cached_property
    def regressor(self) -> ca.Function:
        m = self._model
        n = m.n
        q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
        blocks = [m.robot.fn.regressor(q, dq, ddq)]
        for term in m.terms.names:
            if term == "viscous":
                blocks.append(ca.diag(dq))
            elif term == "coulomb":
                blocks.append(ca.diag(ca.tanh(dq / m.terms.smoothing)))
            elif term == "offset":
                blocks.append(ca.SX.eye(n))
            else:
                blocks.append(ca.diag(ddq))
        Y = ca.densify(ca.horzcat(*blocks))
        return ca.Function("regressor", [q, dq, ddq], [Y], ["q", "dq", "ddq"], ["Y"])


@dataclass(frozen=True)
class DriveModel:
    """``robot`` (its rigid-body pi first) with the joint ``terms``; ``pi`` (p,) holds the
    robot's pi then, term by term, one value per joint (the prior: zeros)."""

    robot: Robot
    terms: DriveTerms
    pi: np.ndarray

    @classmethod
    def of(cls, robot: Robot, terms: DriveTerms) -> DriveModel:
        extra = np.zeros(len(terms.names) * robot.n)
        return cls(robot, terms, np.concatenate([robot.pi, extra]))

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def name(self) -> str:
        return f"{self.robot.name}+drives" if self.terms.names else self.robot.name

    @property
    def limits(self):
        return self.robot.limits

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names

    @property
    def rigid(self) -> int:
        """The number of rigid-body parameters (the first entries of pi)."""
        return self.robot.pi.size

    @property
    def pi_names(self) -> tuple[str, ...]:
        return self.robot.pi_names + tuple(f"{j}.{t}" for t in self.terms.names for j in self.robot.joint_names)

    def term(self, pi: np.ndarray, name: str) -> np.ndarray:
        """(n,) the values of one joint term in ``pi`` (zeros when the model lacks it)."""
        if name not in self.terms.names:
            return np.zeros(self.n)
        k = self.rigid + self.n * self.terms.names.index(name)
        return np.asarray(pi)[k : k + self.n]

    @cached_property
    def fn(self) -> _Fn:
        return _Fn(self)

    def with_pi(self, pi: np.ndarray) -> DriveModel:
        pi = np.array(pi, dtype=float)
        if pi.shape != self.pi.shape:
            raise ValueError(f"pi must have shape {self.pi.shape}, got {pi.shape}")
        return replace(self, pi=pi)

    def regressor(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Y (n, p), or (N, n, p) for (N, n) inputs."""
        f = self.__dict__.get("_batch")
        if f is None:
            f = self.__dict__["_batch"] = BatchFunction(self.fn.regressor)
        q = np.asarray(q, dtype=float)
        return f(q, np.asarray(dq, dtype=float), np.asarray(ddq, dtype=float), batch=q.ndim == 2)

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """tau (n,) or (N, n) of the rigid bodies and the joint terms."""
        tau = self.robot.with_pi(self.pi[: self.rigid]).inverse_dynamics(q, dq, ddq)
        return tau + self.joint_torque(self.pi, dq, ddq)

    def joint_torque(self, pi: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """The joint terms' torque alone (friction, offset, armature)."""
        dq, ddq = np.asarray(dq, dtype=float), np.asarray(ddq, dtype=float)
        v_c = self.terms.smoothing
        return (
            self.term(pi, "viscous") * dq
            + self.term(pi, "coulomb") * np.tanh(dq / v_c)
            + self.term(pi, "offset")
            + self.term(pi, "armature") * ddq
        )


def physical_violations(model, pi: np.ndarray, tol: float = 0.0) -> list[str]:
    """The physical constraints ``pi`` breaks, one phrase each: a body's mass <= 0 or its
    pseudo-inertia not positive definite (ten standard parameters a body), friction or
    armature below zero. Empty: physically consistent."""
    robot = model.robot if isinstance(model, DriveModel) else model
    out = []
    rigid = robot.pi.size
    if rigid == 10 * robot.n and robot.name != "scara":
        for j, joint in enumerate(robot.joint_names):
            phi = pi[10 * j : 10 * j + 10]
            if phi[0] <= tol:
                out.append(f"{joint}: mass {phi[0]:.4g} kg <= 0")
            w = float(np.linalg.eigvalsh(pseudo_inertia(phi)).min())
            if w <= tol:
                out.append(f"{joint}: pseudo-inertia not positive definite (smallest eigenvalue {w:.3g})")
    if isinstance(model, DriveModel):
        for term in ("viscous", "coulomb", "armature"):
            for joint, v in zip(robot.joint_names, model.term(pi, term), strict=True):
                if v < -tol:
                    out.append(f"{joint}: {term} {v:.4g} < 0")
    return out


def body_consistent(robot: Robot, pi: np.ndarray) -> np.ndarray:
    """(n,) True for the bodies of ``pi`` that are physical (mass > 0, pseudo-inertia PD)."""
    return np.array(
        [
            pi[10 * j] > 0 and np.linalg.eigvalsh(pseudo_inertia(pi[10 * j : 10 * j + 10])).min() > 0
            for j in range(robot.n)
        ]
    )


def drive_gains(
    W: np.ndarray,
    u: np.ndarray,
    beta_prior: np.ndarray,
    prior_weight: float = 0.0,
    payload: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    r"""k (n,): the drive gains of efforts logged in driver units, ``k_j u_j = tau_j``.

    ``W beta = diag(u) k`` holds for every sample, and so does it for ``s beta, s k``: one
    log tells the gains and the parameters apart only up to one common scale. A known
    payload fixes it (``payload`` = (W_p (M n, r), u_p (M, n), tau_L (M, n)): a log with the
    payload on, and the torques the payload alone makes, ``W_p beta + tau_L = diag(u_p) k``),
    or the prior does (``prior_weight`` > 0). With a payload: the least squares over
    ``x = (beta, k)``, every block relative to the size of its torques (and ``beta`` pulled
    towards ``beta_prior`` by ``prior_weight``, each relative to its size), by LAPACK. With
    the prior alone: the data's direction (the least right singular vector of
    ``[W, -diag(u)]``), scaled so that its ``beta`` matches ``beta_prior`` best in least
    squares relative to each one's size (a penalty towards the prior would not do: the
    homogeneous fit shrinks every unknown towards 0, and the gains with it). Raises where
    neither fixes the scale."""
    from ..errors import WorkbenchError

    if payload is None and not prior_weight > 0:
        raise WorkbenchError(
            "a drive gain is identifiable only with a known payload or a prior: the log's efforts fix the gains and "
            "the parameters up to one common scale (give payload_files and payload, or [identify.model] "
            "prior_weight > 0)",
            "drive_gain",
        )
    u = np.asarray(u, dtype=float)
    N, n = u.shape
    r = W.shape[1]

    def block(Wb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        U = np.zeros((ub.size, n))
        U[np.arange(ub.size), np.tile(np.arange(n), ub.shape[0])] = ub.reshape(-1)
        return np.hstack([Wb, -U])

    scale = max(float(np.linalg.norm(u)), 1e-300)
    s = np.abs(beta_prior)
    s = np.maximum(s, 1e-2 * s.max()) if s.max() > 0 else np.ones(r)
    if payload is None:  # the data's fit, its scale pinned: the projection of beta on the prior's is the prior's
        A = block(W, u) / scale
        d = np.linalg.norm(A, axis=0)
        d = np.where(d > 0, d, 1.0)
        As = A / d
        c = np.concatenate([beta_prior / s**2, np.zeros(n)]) / d  # c^T x in the scaled unknowns
        K = np.block([[As.T @ As, c[:, None]], [c[None, :], np.zeros((1, 1))]])
        rhs = np.concatenate([np.zeros(r + n), [float(beta_prior @ (beta_prior / s**2))]])
        x = np.linalg.lstsq(K, rhs, rcond=None)[0][: r + n] / d
        return x[r:]
    rows, rhs = [block(W, u) / scale], [np.zeros(N * n)]
    Wp, up, tau_L = payload
    s_p = max(float(np.linalg.norm(up)), 1e-300)
    rows.append(block(Wp, up) / s_p)
    rhs.append(-np.asarray(tau_L, dtype=float).reshape(-1) / s_p)
    if prior_weight > 0:
        w = np.sqrt(prior_weight / r)
        rows.append(np.hstack([w * np.diag(1 / s), np.zeros((r, n))]))
        rhs.append(w * beta_prior / s)
    A, b = np.vstack(rows), np.concatenate(rhs)
    d = np.linalg.norm(A, axis=0)
    d = np.where(d > 0, d, 1.0)
    x = np.linalg.lstsq(A / d, b, rcond=None)[0] / d
    return x[r:]
