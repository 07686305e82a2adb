r"""Estimators of the base parameters, with their uncertainties and a full pi_hat.

With the stacked base regressor ``W`` (N n x r) and torques ``tau`` (N n):

* ``ols``: ``beta = argmin |W beta - tau|^2``, ``cov = s^2 (W^T W)^-1`` with
  ``s^2 = |r|^2 / (N n - r)``;
* ``wls``: each joint's rows weighted by ``1 / sigma_j``, the noise levels estimated from
  the OLS residuals of that joint, ``cov = (W^T S^-1 W)^-1``;
* ``consistent``: the WLS objective over the full pi with masses and inertias >= 0 (and
  the file's bounds), a QP solved by proxsuite through qpsolvers; pi moves from the prior
  only as the data require (a small regularization towards it picks one pi among those of
  equal fit);
* ``pseudo_inertia`` (robots whose pi holds the ten standard parameters of each body, URDF
  robots): every body physically consistent, its pseudo-inertia
  ``J = [[tr(I)/2 1 - I, h], [h^T, m]]`` positive definite, through the log-Cholesky
  parametrization ``J = U U^T`` (Rucker and Wensing 2022) in a CasADi/IPOPT NLP of the
  same weighted fit.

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
from .base import BaseParameters, base_parameters, column_scale
from .bodies import pseudo_inertia
from .data import IdentificationData

METHODS = ("ols", "wls", "consistent", "pseudo_inertia")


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
    return np.array([n.endswith((".m", ".I_xx", ".I_yy", ".I_zz", ".viscous", ".coulomb", ".armature")) for n in names])


def identify(
    robot: Robot,
    data: IdentificationData,
    methods: tuple[str, ...] | None = None,
    base: BaseParameters | None = None,
    prior: np.ndarray | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    W: np.ndarray | None = None,
    tau: np.ndarray | None = None,
    prior_weight: float = 0.0,
) -> Identification:
    """Estimate the base parameters of ``robot`` from ``data`` with each method of ``methods``
    (default: ols, wls, consistent, and pseudo_inertia for robots with ten parameters a body).
    ``prior`` (p,): the pi whose split of each combination pi_hat keeps (default: the
    robot's); ``bounds`` (lb, ub) (p,) for the consistent estimate (default: masses and
    inertias >= 0); ``W`` (N n, r) and ``tau`` (N, n): a stacked base regressor and torques
    to fit instead of those of ``data`` (both filtered alike, :func:`.logs.filter_columns`);
    ``prior_weight``: the pseudo-inertia estimate's pull towards the prior (0: none)."""
    if methods is None:
        ten = robot.pi.size == 10 * robot.n and robot.name != "scara"
        methods = tuple(m for m in METHODS if ten or m != "pseudo_inertia")
    for m in methods:
        if m not in METHODS:
            raise WorkbenchError(f"expected one of {', '.join(METHODS)}, got {m!r}", "methods")
    base = base or base_parameters(robot)
    prior = robot.pi if prior is None else np.asarray(prior, dtype=float)
    tau = np.asarray(data.tau if tau is None else tau)
    N, n = tau.shape
    W = base.stacked(robot, data.q, data.dq, data.ddq) if W is None else W
    y = tau.reshape(-1)
    if N * n <= base.rank:
        raise WorkbenchError(f"{N} samples give {N * n} equations for {base.rank} base parameters", "data")
    scaled = W * column_scale(W, base.of(prior))  # columns in units of the prior's torques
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
            if method == "consistent":
                pi_hat = _consistent(robot, base, W, y, relative, prior, bounds)
            else:
                pi_hat = _pseudo_inertia(robot, base, W, y, relative, prior, prior_weight)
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
    if not sol.found:  # M is invertible: bounds with lb <= ub always hold somewhere; what fails is the solve
        info = sol.extras.get("info")
        status = str(getattr(info, "status", "not found")).rsplit(".", 1)[-1]
        ev = np.linalg.eigvalsh(H[:r, :r])
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
        raise SolverError(
            "identification",
            f"consistent: {status}" + (f" after {info.iter} iterations" if hasattr(info, "iter") else ""),
            f"the bounded fit did not converge; the condition number of its {r} base parameters' fit is {cond:.3g} "
            f"with {A.shape[0]} equations: a longer or richer log conditions it, or leave 'consistent' out of methods",
        )
    return M @ sol.x + c


def _log_cholesky_pi(theta):
    """The ten standard parameters (pinocchio's order) of a body from its log-Cholesky
    parameters (10,): J = U U^T, U = e^alpha [[e^d1, s12, s13, t1], [0, e^d2, s23, t2],
    [0, 0, e^d3, t3], [0, 0, 0, 1]]."""
    import casadi as ca

    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = (theta[i] for i in range(10))
    U = ca.exp(alpha) * ca.vertcat(
        ca.horzcat(ca.exp(d1), s12, s13, t1),
        ca.horzcat(0, ca.exp(d2), s23, t2),
        ca.horzcat(0, 0, ca.exp(d3), t3),
        ca.horzcat(0, 0, 0, 1),
    )
    J = U @ U.T
    S, h, m = J[:3, :3], J[:3, 3], J[3, 3]
    I = ca.trace(S) * ca.DM.eye(3) - S
    return ca.vertcat(m, h, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2])


def _log_cholesky_start(phi: np.ndarray) -> np.ndarray:
    """Log-Cholesky parameters of a body (its pseudo-inertia made definite where it is not)."""
    J = pseudo_inertia(phi)
    J = (J + J.T) / 2
    w, V = np.linalg.eigh(J)
    J = V @ np.diag(np.maximum(w, 1e-6 * max(w.max(), 1e-9))) @ V.T
    P = np.eye(4)[::-1]
    L = np.linalg.cholesky(P @ J @ P)  # J = U U^T with U upper triangular: reverse the order
    U = P @ L @ P
    alpha = np.log(U[3, 3])
    U = U / U[3, 3]
    return np.array(
        [alpha, np.log(U[0, 0]), np.log(U[1, 1]), np.log(U[2, 2]), U[0, 1], U[1, 2], U[0, 2], U[0, 3], U[1, 3], U[2, 3]]
    )


def _pseudo_inertia(robot, base: BaseParameters, W, y, w, prior, prior_weight: float = 0.0) -> np.ndarray:
    """min 1/2 |diag(w) (W T pi(theta, x) - y)|^2 / |diag(w) y|^2 + eps/2 |theta - theta_0|^2
    + prior_weight/2 mean(((pi - prior) / s)^2) (up to a common factor) over the log-Cholesky parameters theta of
    every body and the joint terms x of a :class:`~.drive.DriveModel` (friction and
    armature >= 0 as bounds, offsets free), by IPOPT: every body is physical by
    construction. ``s``: the prior's magnitudes, at least 1 % of its body's largest."""
    import casadi as ca

    from .drive import DriveModel

    rigid = robot.robot if isinstance(robot, DriveModel) else robot
    p, n = robot.pi.size, rigid.n
    if rigid.pi.size != 10 * n or rigid.name == "scara":
        raise WorkbenchError(
            f"the pseudo-inertia estimate needs the ten standard parameters of each body (URDF robots); "
            f"{rigid.name}'s pi is not that",
            "methods",
        )
    A = W * w[:, None]
    b = y * w
    d = np.linalg.norm(A, axis=0)
    d = np.where(d > 0, d, 1.0)
    G = (A.T @ A) / np.outer(d, d)
    c = (A.T @ b) / d
    bb = max(float(b @ b), 1e-300)
    theta = ca.MX.sym("theta", 10 * n)
    extra = ca.MX.sym("x", p - 10 * n)
    pi = ca.vertcat(*[_log_cholesky_pi(theta[10 * j : 10 * j + 10]) for j in range(n)], extra)
    beta = ca.mtimes(ca.DM(base.T * d[:, None]), pi)
    start = np.concatenate([_log_cholesky_start(prior[10 * j : 10 * j + 10]) for j in range(n)])
    scale = max(float(np.trace(G)), 1e-300)
    fit = 0.5 * ca.mtimes([beta.T, ca.DM(G), beta]) - ca.dot(ca.DM(c), beta)  # (|r|^2 - |b|^2) / 2
    objective = fit / scale + 1e-8 * 0.5 * ca.sumsqr(theta - start)
    if prior_weight:
        body = np.abs(prior[: 10 * n]).reshape(n, 10)
        s = np.maximum(body, 1e-2 * body.max(axis=1, keepdims=True)).ravel()
        s = np.where(s > 0, s, 1.0)
        pull = ca.sumsqr((pi[: 10 * n] - prior[: 10 * n]) / s) / (10 * n)
        objective += prior_weight * 0.5 * pull * bb / scale  # as heavy as a relative residual of its size
    lbx = np.full(p, -np.inf)
    if isinstance(robot, DriveModel):
        lbx[10 * n :] = np.where(physical(robot)[10 * n :], 0.0, -np.inf)
    x0 = np.concatenate([start, np.maximum(prior[10 * n :], np.where(np.isfinite(lbx[10 * n :]), 0.0, -np.inf))])
    solver = ca.nlpsol(
        "pseudo_inertia",
        "ipopt",
        {"x": ca.vertcat(theta, extra), "f": objective},
        {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 3000}},
    )
    sol = solver(x0=x0, lbx=lbx)
    status = solver.stats()["return_status"]
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise SolverError("identification", status, "the pseudo-inertia NLP did not converge")
    x = np.maximum(np.array(sol["x"]).ravel(), lbx)  # IPOPT relaxes bounds by 1e-8: friction >= 0 exactly
    return np.array(ca.Function("pi", [theta, extra], [pi])(x[: 10 * n], x[10 * n :])).ravel()


def predicted(robot, pi: np.ndarray, data) -> np.ndarray:
    """(N, n) torques the model with parameters ``pi`` predicts on the samples of ``data``."""
    return robot.with_pi(pi).inverse_dynamics(data.q, data.dq, data.ddq)


def estimates_csv(pi_names, result: Identification, reference: np.ndarray, column: str) -> str:
    """The rows of parameters.csv: each base parameter (``reference``'s combination, each
    estimate, std, relative std [%]) then each entry of pi (``reference``, each pi_hat);
    ``column`` names the reference (the truth of a simulated run, a log's URDF prior)."""
    methods = list(result.estimates)
    head = ["name", "kind", "combination", column]
    for m in methods:
        head += [m, f"{m}_std", f"{m}_rel_std_percent"]
    lines = [",".join(head)]
    quote = lambda text: '"' + text.replace('"', "'") + '"'  # noqa: E731
    beta0 = result.base.of(reference)
    for i, name in enumerate(result.base.names):
        cells = [f"beta{i + 1}", "base", quote(name), f"{beta0[i]:.10g}"]
        for m in methods:
            e = result.estimates[m]
            cells += [f"{e.beta[i]:.10g}", f"{e.std[i]:.10g}", f"{e.rel_std_percent[i]:.6g}"]
        lines.append(",".join(cells))
    for j, name in enumerate(pi_names):
        cells = [quote(name), "pi", quote(name), f"{reference[j]:.10g}"]
        for m in methods:
            cells += [f"{result.estimates[m].pi_hat[j]:.10g}", "", ""]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"
