r"""Offline inverse kinematics: one CasADi NLP over the whole sampled trajectory (Section 4).

.. math::
    \min_{q_1..q_N} \sum_k |e_k(q_k)|^2 + \mu \sum_k |q_{k+1} - q_k|^2
    \quad \text{s.t.} \quad q_{min} \le q_k \le q_{max},

with ``e_k`` the task error at sample k (the components of the task, orientation wrapped)
and ``mu`` a smoothness weight. IPOPT solves it with exact second derivatives; joint
rates and accelerations follow from central differences of the solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..errors import SolverError, WorkbenchError
from ..robots import Limits, Robot
from ..tasks import REFERENCE, TaskSpace, task_state
from ..trajectory import JointTrajectory, TaskTrajectory
from .ik import IKResult, Scheme, solve_clik
from .resolvers import Pinv


@dataclass(frozen=True)
class OfflineIK:
    """The whole-trajectory NLP as a solver of a scheme's task: ``stride`` keeps every k-th
    sample, ``smoothness`` weighs |q_k+1 - q_k|^2. The initial guess is the scheme's own
    online CLIK (with the J^+ resolver, which fits any task), which keeps IPOPT on its
    IK branch."""

    stride: int = 10
    smoothness: float = 1e-10
    max_iter: int = 200

    def solve(
        self, robot: Robot, task: TaskTrajectory, scheme: Scheme, q0: np.ndarray, limits: Limits | None = None
    ) -> IKResult:
        if len(range(0, task.t.size, self.stride)) < 3:
            raise WorkbenchError(f"{self.stride} leaves fewer than 3 of the {task.t.size} samples", "offline.stride")
        warm = replace(scheme, resolver=Pinv())
        online = solve_clik(robot, task, warm, q0, limits)
        k = self.stride
        return solve_offline_ik(
            robot, task.every(k), scheme, q0, limits, self.smoothness, self.max_iter, online.joints.q[::k]
        )


def solve_offline_ik(
    robot: Robot,
    task: TaskTrajectory,
    scheme: Scheme,
    q0: np.ndarray,
    limits: Limits | None = None,
    smoothness: float = 1e-10,
    max_iter: int = 200,
    q_init: np.ndarray | None = None,
) -> IKResult:
    """Solve the NLP over the samples of ``task`` for the components of ``scheme.task``. The
    initial guess is ``q_init`` (N, n) when given, else q0 at every sample."""
    space: TaskSpace = scheme.task
    if space.m > robot.n:
        raise WorkbenchError(f"{space.m} components for {robot.n} joints", "task")
    limits = limits or robot.limits
    n, N = robot.n, task.t.size
    err = ca.Function("err", *err_parts(robot, space))
    nlp, derivatives = offline_nlp(err, task, smoothness)
    opts = {
        "print_time": False,
        "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-14, "acceptable_tol": 1e-12},
        **derivatives,
    }
    solver = ca.nlpsol("offline_ik", "ipopt", nlp, opts)
    lbx = np.tile(limits.q_min, N)
    ubx = np.tile(limits.q_max, N)
    guess = np.tile(q0, (N, 1)) if q_init is None else np.asarray(q_init, dtype=float)
    x0 = np.clip(guess, limits.q_min, limits.q_max).ravel()
    t0 = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx)
    solve_s = time.perf_counter() - t0
    status = solver.stats()["return_status"]
    if not solver.stats()["success"] and status not in ("Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded"):
        raise SolverError("ik (offline NLP)", status, "the whole-trajectory IK did not converge")
    Qv = np.array(sol["x"]).reshape(N, n)
    dq = np.gradient(Qv, task.t, axis=0)
    ddq = np.gradient(dq, task.t, axis=0)
    _, extra = err.map(N)(Qv.T, ca.DM(task.reference().T))
    extra = np.array(extra).T
    joints = JointTrajectory(t=task.t, q=Qv, dq=dq, ddq=ddq)
    return IKResult(scheme, joints, extra[:, :-1], extra[:, -1], solve_s / N * 1e6, {status: 1})


def err_parts(robot: Robot, space: TaskSpace) -> tuple[list, list]:
    """Inputs (q, the reference row u) and outputs (the task error e; the errors and w) of a sample."""
    q, u = ca.SX.sym("q", robot.n), ca.SX.sym("u", REFERENCE.size)
    s = task_state(robot, space, q, ca.SX.zeros(robot.n), REFERENCE.split(u))
    return [q, u], [s.e, ca.vertcat(s.errors, s.w)]


def offline_nlp(err: ca.Function, task: TaskTrajectory, smoothness: float) -> tuple[dict, dict]:
    """The NLP over the samples of ``task`` ({x, f}) and IPOPT's derivative Functions for it
    (``grad_f``, ``hess_lag``): each sample's |e_k|^2 with its gradient and Hessian, mapped
    over the samples, and the smoothness term's constant Hessian, instead of CasADi's AD of
    the whole NLP expanded (4.4 s to build on the stairway's 3,001 samples; the solve the same)."""
    q, u = ca.SX.sym("q", err.size1_in(0)), ca.SX.sym("u", err.size1_in(1))
    n, N = q.numel(), task.t.size
    cost = ca.sumsqr(err(q, u)[0])
    H_k, g_k = ca.hessian(cost, q)
    Q = ca.MX.sym("Q", n, N)
    U = ca.DM(task.reference().T)
    costs, grads = ca.Function("gradient", [q, u], [cost, g_k]).map(N)(Q, U)  # each Function computes
    hessians = ca.Function("hessian", [q, u], [H_k]).map(N)(Q, U)  # only what its caller asks for
    x = ca.vec(Q)
    step = ca.sumsqr(Q[:, 1:] - Q[:, :-1])
    f = ca.sum2(ca.Function("cost", [q, u], [cost]).map(N)(Q, U)) + smoothness * step
    smooth = ca.evalf(ca.hessian(smoothness * step, x)[0])  # constant, banded
    blocks = ca.MX(ca.diagcat(*[ca.Sparsity.dense(n, n)] * N), ca.vec(hessians))
    p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
    derivatives = {
        "grad_f": ca.Function("grad_f", [x, p], [ca.sum2(costs) + smoothness * step, ca.vec(grads) + smooth @ x]),
        "hess_lag": ca.Function("hess_lag", [x, p, lam_f, lam_g], [ca.triu(lam_f * (blocks + smooth))]),
    }
    return {"x": x, "f": f}, derivatives
