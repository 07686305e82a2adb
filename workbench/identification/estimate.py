r"""Estimators of the base parameters, with their uncertainties and a full pi_hat.

With the stacked base regressor ``W`` (N n x r) and torques ``tau`` (N n):

* ``ols``: ``beta = argmin |W beta - tau|^2``, ``cov = s^2 (W^T W)^-1`` with
  ``s^2 = |r|^2 / (N n - r)``;
* ``wls``: each joint's rows weighted by ``1 / sigma_j``, the noise levels estimated from
  the OLS residuals of that joint, ``cov = (W^T S^-1 W)^-1``;
* ``consistent``: the WLS objective over the full pi with masses and inertias >= 0 (and
  the file's bounds), a QP solved by proxsuite through qpsolvers; pi moves from the prior
  only as the data require (a small regularization towards it picks one pi among those of
  equal fit).

Each estimate carries ``pi_hat``: the prior with the base parameters set to the estimate
(the split of a combination among its members is the prior's), so
``robot.with_pi(pi_hat)`` reproduces the estimated torques.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import SolverError, WorkbenchError
from ..robots import Robot
from .base import BaseParameters, base_parameters
from .data import IdentificationData

METHODS = ("ols", "wls", "consistent")


@dataclass(frozen=True)
class Estimate:
    """One estimator's result: ``beta`` (r,), ``std`` (r,), ``pi_hat`` (p,), ``residual_rms``
    (n,) per joint [N m, N], ``solve_s``."""

    method: str
    beta: np.ndarray
    std: np.ndarray
    pi_hat: np.ndarray
    residual_rms: np.ndarray
    solve_s: float

    @property
    def rel_std_percent(self) -> np.ndarray:
        return 100 * self.std / np.maximum(np.abs(self.beta), 1e-300)


@dataclass(frozen=True)
class Identification:
    """The base parameters, the condition number of the base regressor (its columns scaled by
    the prior's base parameters, as :mod:`.excitation` designs it) and each estimate."""

    base: BaseParameters
    cond: float
    estimates: dict[str, Estimate] = field(default_factory=dict)


def physical(robot: Robot) -> np.ndarray:
    """(p,) True for the entries of pi that are masses or inertias (>= 0 in any body)."""
    names = robot.pi_names
    if robot.name == "scara":
        return np.array([(n.startswith("m_") and "*" not in n) or n.startswith("I_") for n in names])
    return np.array([n.endswith((".m", ".I_xx", ".I_yy", ".I_zz")) for n in names])


def stacked(robot: Robot, data: IdentificationData) -> tuple[np.ndarray, np.ndarray]:
    """(Y (N, n, p), tau (N, n)) over the data."""
    return robot.regressor(data.q, data.dq, data.ddq), np.asarray(data.tau)


def identify(
    robot: Robot,
    data: IdentificationData,
    methods: tuple[str, ...] = METHODS,
    base: BaseParameters | None = None,
    prior: np.ndarray | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> Identification:
    """Estimate the base parameters of ``robot`` from ``data`` with each method of ``methods``.
    ``prior`` (p,): the pi whose split of each combination pi_hat keeps (default: the
    robot's); ``bounds`` (lb, ub) (p,) for the consistent estimate (default: masses and
    inertias >= 0)."""
    for m in methods:
        if m not in METHODS:
            raise WorkbenchError(f"expected one of {', '.join(METHODS)}, got {m!r}", "methods")
    base = base or base_parameters(robot)
    prior = robot.pi if prior is None else np.asarray(prior, dtype=float)
    tau = np.asarray(data.tau)
    N, n = tau.shape
    W = base.stacked(robot, data.q, data.dq, data.ddq)
    y = tau.reshape(-1)
    if N * n <= base.rank:
        raise WorkbenchError(f"{N} samples give {N * n} equations for {base.rank} base parameters", "data")
    scaled = W * np.maximum(np.abs(base.of(prior)), 1e-12)  # columns in units of the prior's torques
    sv = np.linalg.svd(scaled, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    weak = sv[-1] <= 1e-10 * sv[0]
    if weak:
        _, _, Vt = np.linalg.svd(scaled, full_matrices=False)
        worst = [base.names[i] for i in np.argsort(-np.abs(Vt[-1]))[:2]]
        raise WorkbenchError(
            f"the data do not excite the base parameters {' and '.join(repr(w) for w in worst)} "
            f"(condition number {cond:.3g}): use an excitation that moves them",
            "data",
        )
    out: dict[str, Estimate] = {}
    ols = _least_squares(W, y, np.ones(N * n))
    r = (y - W @ ols).reshape(N, n)
    sigma = np.sqrt(np.sum(r**2, axis=0) / max(N - base.rank / n, 1))
    sigma = np.maximum(sigma, 1e-12 * np.maximum(np.sqrt(np.mean(tau**2, axis=0)), 1e-300))  # noise-free data
    for method in methods:
        t0 = time.perf_counter()
        if method == "ols":
            beta, cov = ols, np.sum(r**2) / (N * n - base.rank) * np.linalg.inv(W.T @ W)
            pi_hat = base.pi_from(beta, prior)
        elif method == "wls":
            w = np.tile(1 / sigma, N)
            beta = _least_squares(W, y, w)
            cov = np.linalg.inv((W * w[:, None] ** 2).T @ W)
            pi_hat = base.pi_from(beta, prior)
        else:
            w = np.tile(1 / sigma, N)
            relative = w / np.exp(np.mean(np.log(w)))  # the fit's scale stays that of tau
            pi_hat = _consistent(robot, base, W, y, relative, prior, bounds)
            beta = base.of(pi_hat)
            cov = np.linalg.inv((W * w[:, None] ** 2).T @ W)
        residual = (y - W @ beta).reshape(N, n)
        out[method] = Estimate(
            method=method,
            beta=beta,
            std=np.sqrt(np.diag(cov)),
            pi_hat=pi_hat,
            residual_rms=np.sqrt(np.mean(residual**2, axis=0)),
            solve_s=time.perf_counter() - t0,
        )
    return Identification(base=base, cond=cond, estimates=out)


def _least_squares(W: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """argmin |diag(w) (W beta - y)|: the normal equations of the column-equilibrated matrix
    (a Cholesky solve of an r x r system, much faster than a QR of the N n x r one) where
    their condition number leaves 1e-10 of precision, otherwise LAPACK's least squares."""
    from scipy.linalg import cho_factor, cho_solve

    unit = bool(np.all(w == 1.0))
    A, b = (W, y) if unit else (W * w[:, None], y * w)
    G0 = A.T @ A
    d = np.sqrt(np.diag(G0))
    d = np.where(d > 0, d, 1.0)
    G = G0 / np.outer(d, d)
    if np.linalg.cond(G) < 1e6:
        return cho_solve(cho_factor(G), (A.T @ b) / d) / d
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _consistent(robot, base: BaseParameters, W, y, w, prior, bounds) -> np.ndarray:
    """pi = prior + T^+ (beta - T prior) + N z, with N a basis of the null space of T: the
    weighted fit of beta, a small pull of z towards 0 (the prior's split), and
    lb <= pi <= ub as rows; a QP in (beta, z) by proxsuite through qpsolvers. The fit is
    in beta only, so with no bound active beta is the WLS estimate exactly; beta is scaled
    by the regressor's column norms (the rotor inertias' columns carry k_r^2)."""
    import qpsolvers
    from scipy.linalg import null_space

    p, r = prior.size, base.rank
    Tp, Nz = np.linalg.pinv(base.T), null_space(base.T)
    P = np.hstack([Tp, Nz])
    c = prior - Tp @ (base.T @ prior)
    A = W * w[:, None]
    d = np.linalg.norm(A, axis=0)
    d = np.where(d > 0, d, 1.0)
    As, b = A / d, y * w
    H = np.zeros((p, p))
    H[:r, :r] = As.T @ As
    H[r:, r:] = 1e-6 * np.eye(p - r)
    g = np.concatenate([-(As.T @ b), np.zeros(p - r)])
    S = np.diag(np.concatenate([1 / d, np.ones(p - r)]))  # x = (d beta, z): pi = P S x + c
    M = P @ S
    if bounds is None:
        lb, ub = np.where(physical(robot), 0.0, -np.inf), np.full(p, np.inf)
    else:
        lb, ub = (np.asarray(v, dtype=float) for v in bounds)
    if np.any(lb > ub):
        j = int(np.argmax(lb > ub))
        raise WorkbenchError(f"bounds exclude every value of {robot.pi_names[j]}: {lb[j]} > {ub[j]}", "bounds")
    rows = [(M[i], ub[i] - c[i]) for i in range(p) if np.isfinite(ub[i])]
    rows += [(-M[i], c[i] - lb[i]) for i in range(p) if np.isfinite(lb[i])]
    G = np.array([row for row, _ in rows]) if rows else None
    h = np.array([v for _, v in rows]) if rows else None
    sol = qpsolvers.solve_problem(qpsolvers.Problem(H, g, G, h), solver="proxqp", eps_abs=1e-10, eps_rel=0.0)
    if not sol.found:
        raise SolverError(
            "identification", "not found", "no parameters within the bounds fit the data (are the bounds consistent?)"
        )
    return M @ sol.x + c
