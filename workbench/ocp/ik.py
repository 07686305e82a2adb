r"""Closed-loop inverse kinematics (report Sections 4 and 5): a scheme run along a task trajectory.

A :class:`Scheme` is a task (:class:`~workbench.tasks.TaskSpace`), a task law
(:mod:`workbench.ocp.laws`), a resolver (:mod:`workbench.ocp.resolvers`) and a null-space
preference; any law runs with any resolver that has a form of its order. An integrator
(:class:`Euler`, the report's discrete loop at the trajectory's rate) turns the resolver's
joint motion into the next state; it is separate so that a plant with dynamics of its own
can take its place. With ``K dt`` beyond the stability bound the discrete scheme rings or
diverges, as in the report's Fig. 5.

* Closed-form resolvers: the whole loop is one chained CasADi ``mapaccum``.
* QP resolvers: the step's QP (resolver terms plus :mod:`workbench.ocp.limits`) is written
  once (:func:`qp_step`, a :class:`~workbench.ocp.stepping.QPStep`); the loop evaluates it
  through pinned numpy buffers and solves it with a warm proxsuite problem or a qpsolvers backend, or, with
  ``solver = "casadi:<plugin>"``, solves it inside the ``mapaccum`` graph.
  :func:`build_ik` returns the same problem at one state as a ``qpsolvers.Problem``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..batch import PinnedFunction
from ..errors import SolverError, WorkbenchError
from ..robots import Limits, Robot
from ..tasks import ERRORS, REFERENCE, Layout, TaskSpace, task_state
from ..trajectory import JointTrajectory, TaskTrajectory
from . import qp as qpmod
from .laws import FirstOrder, NullSpace, TaskLaw
from .limits import PositionLimit, joint_limits
from .resolution import Resolver, ResolverContext, qp_terms
from .resolvers import RESOLVERS, Inverse
from .stepping import DIVERGED, QPStep, blocking_bound, run_loop, runaway


@dataclass(frozen=True)
class Scheme:
    """One IK scheme, checked where it is built: the law's order must be one the resolver
    serves and every gain must have one value or one per task component."""

    task: TaskSpace = field(default_factory=lambda: TaskSpace(("x", "y", "z", "phi")))
    law: TaskLaw = field(default_factory=FirstOrder)
    resolver: Resolver = field(default_factory=Inverse)
    null_space: NullSpace = field(default_factory=NullSpace)

    def __post_init__(self) -> None:
        if self.law.order not in self.resolver.orders:
            fits = [name for name, cls in RESOLVERS.items() if self.law.order in cls.orders]
            raise WorkbenchError(
                f"{self.resolver.name!r} has no {self.law.name} form; use one of {', '.join(fits)}", "resolver"
            )
        self.law.check(self.task.m)

    def check(self, robot: Robot) -> None:
        """Raise where the task does not fit the robot's joints."""
        m, n = self.task.m, robot.n
        if self.resolver.square and m != n:
            others = [name for name, cls in RESOLVERS.items() if not cls.square]
            raise WorkbenchError(
                f"{self.resolver.name!r} needs as many task components as joints ({n}), got {m}; "
                f"use one of {', '.join(others)}",
                "resolver",
            )
        if m > n:
            raise WorkbenchError(f"{m} components for {n} joints", "task")

    @property
    def order(self) -> int:
        return self.law.order


@dataclass(frozen=True)
class Euler:
    """Semi-implicit Euler at the trajectory's rate: z is the joint rate (order 1), which is
    applied for the step, or the joint acceleration (order 2). Works on numpy and CasADi."""

    def step(self, q, dq, z, order: int, dt: float):
        """(q_next, dq_next)."""
        dq_next = z if order == 1 else dq + dt * z
        return q + dt * dq_next, dq_next


@dataclass(frozen=True)
class IKResult:
    """Joint trajectory, the error of every task component (N, 7) as ``workbench.tasks.ERRORS``
    (desired minus actual, controlled or not), w (N,) of the task Jacobian, the time per
    step [us] and the QP status counts."""

    scheme: Scheme
    joints: JointTrajectory
    errors: np.ndarray
    w: np.ndarray
    step_us: float
    qp_status: dict[str, int]
    compiled: bool = False  # the loop ran as compiled C (the file's choice, or where it pays)


def log_layout(n: int) -> Layout:
    """One row of an IK log: the state before the step, the applied motion, errors and w."""
    return Layout(q=n, dq=n, ddq=n, e=len(ERRORS), w=1)


def _step_context(
    robot: Robot, scheme: Scheme, dt: float, limits: Sequence = ()
) -> tuple[ca.SX, ca.SX, ResolverContext]:
    """Symbols of one step, the state [q; dq] and the reference, and what the resolver sees
    of them: (x, u, context with the task state, the law's command and the limits)."""
    n = robot.n
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", REFERENCE.size)
    s = task_state(robot, scheme.task, x[:n], x[n:], REFERENCE.split(u))
    ff, fb = scheme.law.command(s)
    z0 = scheme.null_space.preferred(s, scheme.order)
    ctx = ResolverContext(
        q=s.q, dq=s.dq, dt=dt, model=robot, order=scheme.order, limits=tuple(limits), reference=u.T,
        task=s, ff=ff, fb=fb, z0=z0,
    )  # fmt: skip
    return x, u, ctx


def _log(q, dq, z, order: int, extra):
    """The log row [q, dq, ddq, extra]: for order 1 the applied rate is z and ddq follows by
    differences later."""
    return ca.vertcat(q, z, 0 * z, extra) if order == 1 else ca.vertcat(q, dq, z, extra)


def closed_form_step(robot: Robot, scheme: Scheme, dt: float, integrator: Euler | None = None) -> ca.Function:
    """(state [q; dq], reference) -> (next state, log row) of a closed-form resolver."""
    integrator = integrator or Euler()
    x, u, ctx = _step_context(robot, scheme, dt)
    z = scheme.resolver.closed_form(ctx)
    if z is None:
        raise WorkbenchError(f"{scheme.resolver.name!r} has no closed form", "resolver")
    s = ctx.task
    q_next, dq_next = integrator.step(s.q, s.dq, z, scheme.order, dt)
    log = _log(s.q, s.dq, z, scheme.order, ca.vertcat(s.errors, s.w))
    return ca.Function("clik_step", [x, u], [ca.vertcat(q_next, dq_next), log])


def qp_problem(robot: Robot, scheme: Scheme, dt: float, limits: Sequence) -> tuple[ca.SX, ca.SX, qpmod.QPTerms, ca.SX]:
    """The symbolic QP of one step: (x, u, assembled terms, extra log [errors, w])."""
    x, u, ctx = _step_context(robot, scheme, dt, limits)
    layout, terms = qp_terms(scheme.resolver, ctx)
    assert layout.size == robot.n, "an IK resolver's decision is the joint motion"
    return x, u, terms, ca.vertcat(ctx.task.errors, ctx.task.w)


def step(
    robot: Robot, scheme: Scheme, dt: float, limits: Sequence = (), integrator: Euler | None = None
) -> ca.Function | QPStep:
    """The IK step, the one builder: (state [q; dq], reference) -> (next state, log row), a
    Function for a closed-form resolver, a :class:`~workbench.ocp.stepping.QPStep` for a QP one."""
    if scheme.resolver.runs_as_qp:
        return qp_step(robot, scheme, dt, limits, integrator)
    return closed_form_step(robot, scheme, dt, integrator)


def qp_step(robot: Robot, scheme: Scheme, dt: float, limits: Sequence, integrator: Euler | None = None) -> QPStep:
    """The step of a QP resolver: its QP (resolver terms and limits) and, from the QP's
    solution z, the next state and the log row."""
    integrator = integrator or Euler()
    x, u, qp, extra = qp_problem(robot, scheme, dt, limits)
    n = robot.n
    z = ca.SX.sym("z", n)
    q, dq = x[:n], x[n:]
    q_next, dq_next = integrator.step(q, dq, z, scheme.order, dt)
    return QPStep.build(x, u, qp, z, ca.vertcat(q_next, dq_next), _log(q, dq, z, scheme.order, extra))


def _limits(scheme: Scheme, limits: Limits | Sequence | None, robot: Robot) -> tuple:
    if limits is None:
        limits = robot.limits
    if isinstance(limits, Limits):
        return joint_limits(limits, getattr(scheme.resolver, "position_gain", 0.5))
    return tuple(limits)


def build_ik(
    robot: Robot,
    scheme: Scheme,
    q: np.ndarray,
    dq: np.ndarray,
    reference: np.ndarray,
    dt: float,
    limits: Limits | Sequence | None = None,
):
    """The QP of one step at (q, dq) against a reference row (REFERENCE.size,), as a
    ``qpsolvers.Problem``: exactly the numbers the loop hands its solver."""
    f = qp_step(robot, scheme, dt, _limits(scheme, limits, robot)).terms
    out = f(np.concatenate([q, dq]), reference)
    H, g, A, b, lb, ub = (np.array(v) for v in out[:6])
    return qpmod.problem(H, g.ravel(), A, b.ravel(), lb.ravel(), ub.ravel())


def solve_clik(
    robot: Robot,
    task: TaskTrajectory,
    scheme: Scheme,
    q0: np.ndarray,
    limits: Limits | Sequence | None = None,
    integrator: Euler | None = None,
    compiled: bool | None = None,
) -> IKResult:
    """Run ``scheme`` along ``task`` from ``q0`` (n,) at rest, one step per sample.
    ``compiled``: a closed-form resolver's loop runs as C compiled once and cached; None
    (the default): where that pays (:func:`~workbench.ocp.stepping.worth_compiling`; a QP
    resolver's loop stays interpreted).

    ``limits``: the joint limits a QP resolver keeps (default: the robot's), as
    :class:`~workbench.robots.Limits` or as limit objects of :mod:`workbench.ocp.limits`.
    """
    scheme.check(robot)
    if task.t.size < 2:
        raise WorkbenchError(f"the trajectory needs at least two samples, got {task.t.size}", "ik")
    dt = float(np.mean(np.diff(task.t)))
    if not np.allclose(np.diff(task.t), dt, rtol=1e-6, atol=1e-12):
        raise WorkbenchError("the trajectory must be sampled at a fixed rate", "ik")
    U = task.reference()
    x0 = np.concatenate([np.asarray(q0, dtype=float), np.zeros(robot.n)])
    lims = _limits(scheme, limits, robot) if scheme.resolver.runs_as_qp else ()
    resolver = scheme.resolver

    def infeasible(k: int, status: str, terms) -> SolverError:
        why = _target_cause(robot, scheme, terms, U[k]) or _blocking_limit(robot, terms, lims, scheme.order)
        return SolverError("ik", status, f"the QP is infeasible at t = {task.t[k]:.3f} s: {why}")

    log, counts, step_us, ran_compiled = run_loop(
        step(robot, scheme, dt, lims, integrator),
        x0,
        U,
        solver=getattr(resolver, "solver", "proxsuite"),
        eps_abs=getattr(resolver, "eps_abs", 1e-9),
        on_fail=infeasible,
        state_of=lambda row: row[: 2 * robot.n],
        scale=lambda logs: np.maximum(1.0, np.abs(logs[:, log_layout(robot.n)["e"]]).max(axis=1)),
        compiled=False if compiled is None and resolver.runs_as_qp else compiled,
    )
    if resolver.runs_as_qp:  # a QP step is bounded by its limits
        return _result(robot, scheme, task, log, step_us, counts, ran_compiled)
    n = robot.n
    away = runaway(log, log[:, :n])
    if away.any():
        k = int(np.argmax(away))
        w = log[:k, log_layout(n)["w"]].ravel()
        w = w[np.isfinite(w)]
        near = w.size and w.min() < 1e-2 * max(w[0], 1e-12)  # w below 1 % of its start
        why = (
            f"it passed a singularity (w fell to {w.min():.3g}); a damped resolver (dls) stays bounded there"
            if near
            else "is the gain beyond the stability bound?"
        )
        err = SolverError(
            "ik",
            "diverged",
            f"the {scheme.resolver.name} scheme ran away at t = {task.t[k]:.3f} s (|q| > {DIVERGED:g}); {why}",
        )
        partial = task.until(task.t[k - 1])
        err.partial = _result(robot, scheme, partial, log[:k], step_us, {}, ran_compiled) if k > 1 else None
        raise err
    return _result(robot, scheme, task, log, step_us, {}, ran_compiled)


def _result(
    robot: Robot, scheme: Scheme, task: TaskTrajectory, log: np.ndarray, step_us: float, status, compiled: bool = False
) -> IKResult:
    parts = log_layout(robot.n).split(log)
    ddq = parts["ddq"]
    if scheme.order == 1:  # the rate applied from step k: accelerations by differences
        ddq = np.vstack([np.zeros((1, robot.n)), np.diff(parts["dq"], axis=0) / np.diff(task.t)[:, None]])
    joints = JointTrajectory(t=task.t, q=parts["q"], dq=parts["dq"], ddq=ddq)
    return IKResult(scheme, joints, parts["e"], parts["w"][:, 0], step_us, status, compiled)


def _target_cause(robot: Robot, scheme: Scheme, fn: PinnedFunction, reference: np.ndarray) -> str | None:
    """Where the target, not a limit, makes the step infeasible, say so: a task Jacobian
    that has lost rank (a singular configuration), or a target out of the arm's reach."""
    q = np.asarray(fn.inputs[0][: robot.n], dtype=float)
    J = scheme.task.jacobian(robot.jacobian(q))
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] < 1e-6 * max(sv[0], 1e-12):
        return (
            f"the task Jacobian has lost rank at q = {np.round(q, 4).tolist()} (a singular configuration: "
            f"sigma_min/sigma_max = {sv[-1] / max(sv[0], 1e-12):.2g}); a damped resolver (dls) passes it"
        )
    p = REFERENCE.split(reference)["p"]
    reach = robot.analytic_ik is not None and not robot.analytic_ik.solve(p[None], np.zeros(1))[1][0]
    if reach:
        return f"the target {np.round(p, 4).tolist()} is out of the arm's reach"
    return None


def _blocking_limit(robot: Robot, fn: PinnedFunction, limits: Sequence, order: int) -> str:
    """Name the bound that the QP's unbounded solution breaks (what makes it infeasible)."""
    blk = blocking_bound(fn)
    j = blk.index
    unit = ("rate", "acceleration")[order - 1]
    text = (
        f"joint {robot.joint_names[j]} needs the {unit} {blk.z[j]:.4g} outside [{blk.lb:.4g}, {blk.ub:.4g}], "
        f"set by its {blk.limit} limit"
    )
    position = [lim for lim in limits if isinstance(lim, PositionLimit)]
    if position:
        q = fn.inputs[0][j]
        text += f" (q = {q:.4g} in [{position[0].q_min[j]:.4g}, {position[0].q_max[j]:.4g}])"
    return text
