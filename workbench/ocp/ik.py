r"""Closed-loop inverse kinematics: task laws x resolvers (report Sections 4 and 5).

A *task law* makes the operational-space command from the error ``e = x_d - x(q)``:

* ``first_order``:  ``v = dx_d + K e``  (feed-forward ``dx_d``, feedback ``K e``);
* ``second_order``: ``a = ddx_d + K_D de + K_P e - dJ dq``.

A *resolver* turns the command into joint motion:

* ``inverse``: ``J^{-1} v`` (square task Jacobian);
* ``transpose``: ``J^T K e`` (first order; the feed-forward is not used);
* ``pinv``: ``J^+ v + (I - J^+ J) dq_0`` with ``dq_0 = k_0 (dw/dq)^T``, ``w = sqrt(det(J J^T))``
  (second order: ``ddq_0 = k_0 (dw/dq)^T - d_0 dq``);
* ``dls``: ``J^T (J J^T + lambda^2 I)^{-1} v`` with a fixed damping, or a variable one
  ``lambda^2 = lambda_max^2 (1 - (w / w_0)^2)`` that rises only where ``w < w_0``;
* ``qp``: a QP (proxsuite) with the task as an equality (``min |dq - dq_0|^2 s.t. J dq = v``,
  which is the ``pinv`` law when no bound is active) or as a weighted objective, and
  joint position limits (as velocity bounds) and velocity limits as bounds.

The loop is discrete at the trajectory's rate, as the report integrated it, so that the
gain effects of the report appear (with ``K dt`` beyond the stability bound the scheme
oscillates or diverges). Closed-form resolvers run the whole loop in one CasADi
``mapaccum`` call; the QP runs a Python loop around a persistent, warm-started proxsuite
problem fed by one CasADi evaluation per step.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..batch import BatchFunction, PinnedFunction
from ..errors import SolverError, WorkbenchError
from ..robots import Limits, Robot
from ..trajectory import JointTrajectory, TaskTrajectory

TASK_COMPONENTS = {"x": 0, "y": 1, "z": 2, "phi": 5}  # rows of the geometric Jacobian


@dataclass(frozen=True)
class Damping:
    """Damped least squares: fixed ``lam`` [-], or variable up to ``lam_max`` below ``w0``."""

    lam: float = 0.0
    lam_max: float = 0.0
    w0: float = 0.0


@dataclass(frozen=True)
class QPOptions:
    """``mode``: "equality" (task as a constraint) or "weighted"; ``position_gain`` scales the
    velocity bounds that keep joints inside their ranges; ``weight`` of the task and
    ``regularization`` of |dq - dq_0|^2 in the weighted mode; ``solver``: "proxsuite"
    (direct, warm-started) or the name of any qpsolvers backend."""

    mode: str = "equality"
    position_gain: float = 0.5
    weight: float = 1e4
    regularization: float = 1.0
    solver: str = "proxsuite"
    eps_abs: float = 1e-9


@dataclass(frozen=True)
class IKConfig:
    """One IK scheme: law, resolver, task components and gains (each (m,))."""

    law: str = "first_order"
    resolver: str = "inverse"
    task: tuple[str, ...] = ("x", "y", "z", "phi")
    K: np.ndarray = field(default_factory=lambda: np.full(4, 50.0))
    K_P: np.ndarray = field(default_factory=lambda: np.full(4, 2500.0))
    K_D: np.ndarray = field(default_factory=lambda: np.full(4, 100.0))
    k0: float = 0.0
    null_damping: float = 0.0
    damping: Damping = field(default_factory=Damping)
    qp: QPOptions = field(default_factory=QPOptions)

    @property
    def rows(self) -> list[int]:
        return [TASK_COMPONENTS[c] for c in self.task]

    @property
    def order(self) -> int:
        return LAWS[self.law]


@dataclass(frozen=True)
class IKResult:
    """Joint trajectory, task errors (N, 4) as [ex, ey, ez, ephi] (desired minus actual, every
    component, controlled or not), w (N,) of the task Jacobian, the time per step [us] and
    the QP status counts."""

    config: IKConfig
    joints: JointTrajectory
    errors: np.ndarray
    w: np.ndarray
    step_us: float
    qp_status: dict[str, int]


LAWS = {"first_order": 1, "second_order": 2}
RESOLVERS = {"inverse": (1, 2), "transpose": (1,), "pinv": (1, 2), "dls": (1, 2), "qp": (1, 2)}


def check_config(cfg: IKConfig, robot: Robot) -> None:
    """Raise WorkbenchError for a law, resolver, task or gain that does not fit."""
    if cfg.law not in LAWS:
        raise WorkbenchError(f"law: expected one of {', '.join(LAWS)}, got {cfg.law!r}")
    if cfg.resolver not in RESOLVERS:
        raise WorkbenchError(f"resolver: expected one of {', '.join(RESOLVERS)}, got {cfg.resolver!r}")
    if cfg.order not in RESOLVERS[cfg.resolver]:
        raise WorkbenchError(f"resolver: {cfg.resolver!r} has no {cfg.law} form; use one of inverse, pinv, dls, qp")
    unknown = [c for c in cfg.task if c not in TASK_COMPONENTS]
    if unknown or not cfg.task or len(set(cfg.task)) != len(cfg.task):
        raise WorkbenchError(
            f"task: expected distinct components from {', '.join(TASK_COMPONENTS)}, got {list(cfg.task)}"
        )
    m = len(cfg.task)
    if cfg.resolver == "inverse" and m != robot.n:
        raise WorkbenchError(
            f"resolver: 'inverse' needs as many task components as joints ({robot.n}), got {m}; use pinv, dls or qp"
        )
    if m > robot.n:
        raise WorkbenchError(f"task: {m} components for {robot.n} joints")


def _wrap(a):
    return ca.atan2(ca.sin(a), ca.cos(a))


def task_terms(robot: Robot, cfg: IKConfig, q: ca.SX, dq: ca.SX, u: ca.SX) -> dict:
    """Symbolic quantities of one step; ``u`` = [x_d (4), dx_d (4), ddx_d (4)] with x = [p, phi]."""
    rows = cfg.rows
    comp = [list(TASK_COMPONENTS).index(c) for c in cfg.task]  # indices into [x, y, z, phi]
    T = robot.fn.fk(q)
    phi = ca.atan2(T[1, 0], T[0, 0])
    e_full = ca.vertcat(u[0:3] - T[:3, 3], _wrap(u[3] - phi))
    Jg = robot.fn.jacobian(q)
    J = Jg[rows, :]
    w = ca.sqrt(ca.det(J @ J.T))
    return {
        "J": J,
        "e": e_full[comp],
        "e_full": e_full,
        "dxd": u[4:8][comp],
        "ddxd": u[8:12][comp],
        "de": u[4:8][comp] - J @ dq,
        "Jdot_dq": robot.fn.jdot_dq(q, dq)[rows],
        "w": w,
        "grad_w": ca.gradient(w, q),
    }


def _command(cfg: IKConfig, t: dict) -> tuple[ca.SX, ca.SX]:
    """(feed-forward, feedback) of the law."""
    if cfg.order == 1:
        return t["dxd"], ca.DM(cfg.K) * t["e"]
    return t["ddxd"] - t["Jdot_dq"], ca.DM(cfg.K_D) * t["de"] + ca.DM(cfg.K_P) * t["e"]


def _null(cfg: IKConfig, t: dict, dq: ca.SX) -> ca.SX:
    return cfg.k0 * t["grad_w"] - (cfg.null_damping * dq if cfg.order == 2 else 0)


def _resolve(cfg: IKConfig, t: dict, dq: ca.SX) -> ca.SX:
    J = t["J"]
    ff, fb = _command(cfg, t)
    cmd = ff + fb
    m, n = J.shape
    if cfg.resolver == "inverse":
        return ca.solve(J, cmd)
    if cfg.resolver == "transpose":
        return J.T @ fb
    if cfg.resolver == "pinv":
        Jp = J.T @ ca.inv(J @ J.T)
        return Jp @ cmd + (ca.DM.eye(n) - Jp @ J) @ _null(cfg, t, dq)
    if cfg.resolver == "dls":
        d = cfg.damping
        lam2 = d.lam**2
        if d.w0 > 0:
            lam2 = lam2 + ca.if_else(t["w"] < d.w0, d.lam_max**2 * (1 - (t["w"] / d.w0) ** 2), 0)
        return J.T @ ca.solve(J @ J.T + lam2 * ca.DM.eye(m), cmd)
    raise WorkbenchError(f"resolver {cfg.resolver!r} has no closed form")


def closed_form_step(robot: Robot, cfg: IKConfig, dt: float) -> ca.Function:
    """(state [q; dq], u) -> (next state, log [q, dq, ddq, e_full (4), w])."""
    n = robot.n
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", 12)
    q, dq = x[:n], x[n:]
    t = task_terms(robot, cfg, q, dq, u)
    if cfg.order == 1:
        dq_new = _resolve(cfg, t, dq)
        ddq = (dq_new - dq) / dt
        nxt = ca.vertcat(q + dt * dq_new, dq_new)
        log = ca.vertcat(q, dq_new, ddq, t["e_full"], t["w"])
    else:
        ddq = _resolve(cfg, t, dq)
        dq_new = dq + dt * ddq
        nxt = ca.vertcat(q + dt * dq_new, dq_new)
        log = ca.vertcat(q, dq, ddq, t["e_full"], t["w"])
    return ca.Function("clik_step", [x, u], [nxt, log])


def _inputs(task: TaskTrajectory) -> np.ndarray:
    """(N, 12) rows [x_d, dx_d, ddx_d] of the task trajectory."""
    return np.ascontiguousarray(np.column_stack([task.x, task.dx, task.ddx]))


def sigma_ratio(robot: Robot, cfg: IKConfig, q: np.ndarray) -> np.ndarray:
    """sigma_min / sigma_max (N,) of the task Jacobian along ``q`` (N, n) (Fig. 10)."""
    J = robot.jacobian(q)[:, cfg.rows, :]
    lam = np.linalg.eigvalsh(J @ J.transpose(0, 2, 1))  # sigma^2, ascending
    return np.sqrt(np.maximum(lam[:, 0], 0.0) / lam[:, -1])


def _result(robot, cfg, task, log, step_us, status) -> IKResult:
    n = robot.n
    q, dq, ddq = log[:, :n], log[:, n : 2 * n], log[:, 2 * n : 3 * n]
    if cfg.order == 1:  # the velocity applied from step k: acceleration by differences
        ddq = np.vstack([np.zeros((1, n)), np.diff(dq, axis=0) / np.diff(task.t)[:, None]])
    joints = JointTrajectory(t=task.t, q=q, dq=dq, ddq=ddq)
    return IKResult(cfg, joints, log[:, 3 * n : 3 * n + 4], log[:, 3 * n + 4], step_us, status)


def solve_clik(
    robot: Robot, task: TaskTrajectory, cfg: IKConfig, q0: np.ndarray, limits: Limits | None = None
) -> IKResult:
    """Run the scheme along ``task`` from ``q0`` (n,), one step per sample."""
    check_config(cfg, robot)
    dt = float(np.mean(np.diff(task.t)))
    if not np.allclose(np.diff(task.t), dt, rtol=1e-6, atol=1e-12):
        raise WorkbenchError("ik: the trajectory must be sampled at a fixed rate")
    if cfg.resolver == "qp" and cfg.qp.solver.startswith("casadi:"):
        return _solve_qp_in_graph(robot, task, cfg, q0, dt, limits or robot.limits)
    if cfg.resolver == "qp":
        return _solve_qp_loop(robot, task, cfg, q0, dt, limits or robot.limits)
    N = task.t.size
    step = closed_form_step(robot, cfg, dt)
    t0 = time.perf_counter()
    log = run_chunked(step, np.concatenate([q0, np.zeros(robot.n)]), _inputs(task))
    step_us = (time.perf_counter() - t0) / N * 1e6
    runaway = ~np.all(np.isfinite(log), axis=1) | (np.abs(log[:, : robot.n]).max(axis=1) > 1e6)
    if runaway.any():
        k = int(np.argmax(runaway))
        raise SolverError(
            "ik",
            "diverged",
            f"the {cfg.resolver} scheme ran away at t = {task.t[k]:.3f} s (|q| > 1e6); is the gain beyond the stability bound?",
        )
    return _result(robot, cfg, task, log, step_us, {})


CHUNK = 2048


def run_chunked(step: ca.Function, x0: np.ndarray, U: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """Run ``step(x, u) -> (x_next, log)`` over the rows of ``U`` (N, nu) from ``x0``: (N, nlog).

    One ``mapaccum`` of ``chunk`` steps is built and chained (building one over all N
    steps costs more than running it: its construction grows faster than linearly);
    the last chunk is padded with the last input and its extra steps dropped.
    """
    run = BatchFunction(step.mapaccum(min(chunk, len(U))))
    size = min(chunk, len(U))
    logs, x = [], np.asarray(x0, dtype=float)
    for start in range(0, len(U), size):
        part = U[start : start + size]
        if len(part) < size:
            part = np.vstack([part, np.repeat(part[-1:], size - len(part), axis=0)])
        X, log = run(x, np.ascontiguousarray(part), batch=False)
        keep = min(size, len(U) - start)
        logs.append(np.asarray(log)[:, :keep].T)
        x = np.asarray(X)[:, keep - 1]
    return np.vstack(logs)


@functools.lru_cache
def _eye(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def qp_matrices(J: np.ndarray, cmd: np.ndarray, preferred: np.ndarray, opts: QPOptions):
    """(P, q, A, b) of one step's QP in the joint rate (or acceleration) z:

    equality: ``min 1/2 |z - z_0|^2  s.t.  J z = cmd``;
    weighted: ``min 1/2 w |J z - cmd|^2 + 1/2 r |z - z_0|^2``; both with ``lb <= z <= ub``.
    """
    n = J.shape[1]
    if opts.mode == "equality":
        return _eye(n), -preferred, J, cmd
    P = opts.weight * J.T @ J + opts.regularization * np.eye(n)
    return P, -(opts.weight * J.T @ cmd + opts.regularization * preferred), None, None


def build_ik_qp(J: np.ndarray, cmd: np.ndarray, preferred: np.ndarray, lb: np.ndarray, ub: np.ndarray, opts: QPOptions):
    """The QP of one step as a ``qpsolvers.Problem`` (see :func:`qp_matrices`)."""
    import qpsolvers

    P, q, A, b = qp_matrices(J, cmd, preferred, opts)
    return qpsolvers.Problem(P, q, None, None, A, b, lb, ub)


def joint_bounds(
    q: np.ndarray, dq: np.ndarray, dt: float, limits: Limits, order: int, gain: float
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on dq (order 1) or ddq (order 2) that keep q, dq (and ddq) inside the limits."""
    lb, ub, _, _ = _bounds(q, dq, dt, limits, order, gain)
    return lb, ub


def _bounds(q, dq, dt, limits, order, gain):
    """Bounds and, per joint, which limit sets each (index into ``_BOUND_NAMES[order]``)."""
    if order == 1:
        lo = np.stack([-limits.dq_max, gain * (limits.q_min - q) / dt])
        hi = np.stack([limits.dq_max, gain * (limits.q_max - q) / dt])
    else:
        lo = np.stack([-limits.ddq_max, (-limits.dq_max - dq) / dt, gain * (limits.q_min - q - dt * dq) / dt**2])
        hi = np.stack([limits.ddq_max, (limits.dq_max - dq) / dt, gain * (limits.q_max - q - dt * dq) / dt**2])
    return lo.max(axis=0), hi.min(axis=0), lo.argmax(axis=0), hi.argmin(axis=0)


_BOUND_NAMES = {1: ("velocity", "position"), 2: ("acceleration", "velocity", "position")}


def _step_solver(cfg: IKConfig, J: np.ndarray, cmd: np.ndarray, pref: np.ndarray, lb: np.ndarray, ub: np.ndarray):
    """A closure that solves the current step's QP from the pinned arrays: -> (z, status).

    ``z`` is None when the solver fails. With proxsuite the problem is created once and
    then updated (only what changes) and warm-started from the previous solution; bounds
    are rows of C (PITFALLS: proxsuite's box constraints misbehave on re-solves).
    """
    opts = cfg.qp
    if opts.solver != "proxsuite":
        import qpsolvers

        tol = {"eps_abs": opts.eps_abs, "eps_rel": 0.0} if opts.solver == "proxqp" else {}

        def solve_qpsolvers():
            P, g, A, b = qp_matrices(J, cmd, pref, opts)
            sol = qpsolvers.solve_problem(qpsolvers.Problem(P, g, None, None, A, b, lb, ub), solver=opts.solver, **tol)
            return (sol.x, "found") if sol.found else (None, "not found")

        return solve_qpsolvers
    import proxsuite

    px = proxsuite.proxqp
    n = J.shape[1]
    P, g, A, b = qp_matrices(J, cmd, pref, opts)
    qp = px.dense.QP(n, 0 if A is None else A.shape[0], n)
    qp.settings.eps_abs, qp.settings.eps_rel = opts.eps_abs, 0.0
    qp.settings.initial_guess = px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    qp.init(P, g, A, b, np.eye(n), lb, ub)
    update, solve, results, solved = qp.update, qp.solve, qp.results, px.PROXQP_SOLVED
    first = [True]

    def solve_proxsuite():
        if first[0]:
            first[0] = False
        elif opts.mode == "equality":
            update(g=-pref, A=J, b=cmd, l=lb, u=ub)
        else:
            P, g, _, _ = qp_matrices(J, cmd, pref, opts)
            update(H=P, g=g, l=lb, u=ub)
        solve()
        status = results.info.status
        return (results.x, "PROXQP_SOLVED") if status == solved else (None, status.name)

    return solve_proxsuite


def _symbolic_bounds(q, dq, dt: float, limits: Limits, order: int, gain: float):
    """The bounds of :func:`joint_bounds` as CasADi expressions (computed inside the step)."""
    L = {k: ca.DM(getattr(limits, k)) for k in ("q_min", "q_max", "dq_max", "ddq_max")}
    if order == 1:
        return ca.fmax(-L["dq_max"], gain * (L["q_min"] - q) / dt), ca.fmin(L["dq_max"], gain * (L["q_max"] - q) / dt)
    lb = ca.fmax(ca.fmax(-L["ddq_max"], (-L["dq_max"] - dq) / dt), gain * (L["q_min"] - q - dt * dq) / dt**2)
    ub = ca.fmin(ca.fmin(L["ddq_max"], (L["dq_max"] - dq) / dt), gain * (L["q_max"] - q - dt * dq) / dt**2)
    return lb, ub


def _solve_qp_loop(
    robot: Robot, task: TaskTrajectory, cfg: IKConfig, q0: np.ndarray, dt: float, limits: Limits
) -> IKResult:
    """One QP per step around a CasADi evaluation of the step's terms (Jacobian, command,
    preferred motion, bounds, log), with all numpy arrays bound once (no conversions)."""
    n, N = robot.n, task.t.size
    step = PinnedFunction(_qp_terms_function(robot, cfg, dt, limits))
    xin, uin = step.inputs
    J, cmd, pref, lb, ub, extra = step.output_matrix(0), *step.outputs[1:]
    U = _inputs(task)
    log = np.empty((N, 3 * n + 5))
    xin[:n] = q0
    solve_step = None
    first = cfg.order == 1
    t0 = time.perf_counter()
    for k in range(N):
        uin[:] = U[k]
        step()
        solve_step = solve_step or _step_solver(cfg, J, cmd, pref, lb, ub)
        z, status = solve_step()
        if z is None:
            q, dq = xin[:n].copy(), xin[n:].copy()
            why = _blocking_limit(robot, cfg.order, J, cmd, pref, q, dq, dt, limits, cfg.qp.position_gain)
            raise SolverError("ik", status, f"the QP is infeasible at t = {task.t[k]:.3f} s: {why}")
        row = log[k]
        row[: 2 * n] = xin
        row[3 * n :] = extra
        if first:  # z is the joint rate
            row[n : 2 * n] = z
            xin[n:] = z
        else:  # z is the joint acceleration
            row[2 * n : 3 * n] = z
            xin[n:] += dt * z
        xin[:n] += dt * xin[n:]
    step_us = (time.perf_counter() - t0) / N * 1e6
    return _result(robot, cfg, task, log, step_us, {status: N})


def _qp_terms_function(robot: Robot, cfg: IKConfig, dt: float, limits: Limits) -> ca.Function:
    n = robot.n
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", 12)
    q_s, dq_s = x[:n], x[n:]
    terms = task_terms(robot, cfg, q_s, dq_s, u)
    ff, fb = _command(cfg, terms)
    lb_s, ub_s = _symbolic_bounds(q_s, dq_s, dt, limits, cfg.order, cfg.qp.position_gain)
    out = [terms["J"], ff + fb, _null(cfg, terms, dq_s), lb_s, ub_s, ca.vertcat(terms["e_full"], terms["w"])]
    return ca.Function("qp_terms", [x, u], [ca.densify(ca.SX(o)) for o in out])


def _solve_qp_in_graph(
    robot: Robot, task: TaskTrajectory, cfg: IKConfig, q0: np.ndarray, dt: float, limits: Limits
) -> IKResult:
    """The whole loop in one CasADi ``mapaccum``, the QP solved by a CasADi conic plugin
    (``casadi:daqp``, ``casadi:qpoases``, ``casadi:proxqp``, ...) at every step. A step whose
    solution breaks the task equality or a bound is reported as infeasible afterwards."""
    plugin = cfg.qp.solver.split(":", 1)[1]
    if not ca.has_conic(plugin):
        raise WorkbenchError(f"ik.qp.solver: CasADi has no conic plugin {plugin!r}")
    n, m, N = robot.n, len(cfg.task), task.t.size
    terms = _qp_terms_function(robot, cfg, dt, limits)
    x, u = ca.MX.sym("x", 2 * n), ca.MX.sym("u", 12)
    J, cmd, pref, lb, ub, extra = terms(x, u)
    eq = cfg.qp.mode == "equality"
    if eq:
        H, g, A = ca.MX.eye(n), -pref, J
    else:
        H = cfg.qp.weight * J.T @ J + cfg.qp.regularization * ca.MX.eye(n)
        g, A = -(cfg.qp.weight * J.T @ cmd + cfg.qp.regularization * pref), ca.MX(0, n)
    opts = {"error_on_fail": False, "print_time": False}
    opts |= {"printLevel": "none"} if plugin == "qpoases" else {}
    opts |= {"print_iter": False, "print_header": False} if plugin == "qrqp" else {}
    opts |= {"proxqp": {"eps_abs": cfg.qp.eps_abs, "eps_rel": 0.0}} if plugin == "proxqp" else {}
    S = ca.conic("ik_qp", plugin, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(A.shape[0], n)}, opts)
    sol = S(h=H, g=g, a=A, lba=cmd if eq else ca.MX(0, 1), uba=cmd if eq else ca.MX(0, 1), lbx=lb, ubx=ub)
    z = sol["x"]
    q, dq = x[:n], x[n:]
    if cfg.order == 1:
        dq_new, log = z, ca.vertcat(q, z, ca.MX.zeros(n), extra)
    else:
        dq_new, log = dq + dt * z, ca.vertcat(q, dq, z, extra)
    slack = ca.vertcat(ca.mmax(ca.fabs(J @ z - cmd)) if eq else 0, ca.mmax(ca.fmax(lb - z, z - ub)))
    step = ca.Function("qp_step", [x, u], [ca.vertcat(q + dt * dq_new, dq_new), ca.vertcat(log, slack)])
    t0 = time.perf_counter()
    out = run_chunked(step, np.concatenate([q0, np.zeros(n)]), _inputs(task))
    step_us = (time.perf_counter() - t0) / N * 1e6
    bad = (
        ~np.isfinite(out).all(axis=1)
        | (out[:, -2] > 1e-6 * np.maximum(1.0, np.abs(out[:, 3 * n : 3 * n + m]).max(axis=1)))
        | (out[:, -1] > 1e-7)
    )
    if bad.any():
        k = int(np.argmax(bad))
        raise SolverError(
            "ik",
            f"{plugin} infeasible",
            f"the QP is infeasible at t = {task.t[k]:.3f} s (q = {np.round(out[k, :n], 4).tolist()})",
        )
    return _result(robot, cfg, task, out[:, :-2], step_us, {f"{plugin}": N})


def _blocking_limit(robot, order, J, cmd, pref, q, dq, dt, limits, gain) -> str:
    """Name the bound that the least-norm task solution breaks (what makes the QP infeasible)."""
    lb, ub, which_lo, which_hi = _bounds(q, dq, dt, limits, order, gain)
    Jp = np.linalg.pinv(J)
    z = Jp @ cmd + (np.eye(J.shape[1]) - Jp @ J) @ pref
    over = np.maximum(lb - z, z - ub)
    j = int(np.argmax(over))
    which = which_lo[j] if lb[j] - z[j] > z[j] - ub[j] else which_hi[j]
    kind = _BOUND_NAMES[order][which]
    unit = ("rate", "acceleration")[order - 1]
    return (
        f"joint {robot.joint_names[j]} needs the {unit} {z[j]:.4g} outside [{lb[j]:.4g}, {ub[j]:.4g}], "
        f"set by its {kind} limit (q = {q[j]:.4g} in [{limits.q_min[j]:.4g}, {limits.q_max[j]:.4g}])"
    )
