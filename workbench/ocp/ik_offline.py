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
    q, u = ca.SX.sym("q", n), ca.SX.sym("u", REFERENCE.size)
    s = task_state(robot, space, q, ca.SX.zeros(n), REFERENCE.split(u))
    err = ca.Function("err", [q, u], [s.e, ca.vertcat(s.errors, s.w)])
    Q = ca.MX.sym("Q", n, N)
    U = ca.DM(task.reference().T)
    E, _ = err.map(N)(Q, U)
    dQ = Q[:, 1:] - Q[:, :-1]
    f = ca.sumsqr(E) + smoothness * ca.sumsqr(dQ)
    nlp = {"x": ca.vec(Q), "f": f}
    opts = {
        "expand": True,
        "print_time": False,
        "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-14, "acceptable_tol": 1e-12},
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
    _, extra = err.map(N)(Qv.T, U)
    extra = np.array(extra).T
    joints = JointTrajectory(t=task.t, q=Qv, dq=dq, ddq=ddq)
    return IKResult(scheme, joints, extra[:, :-1], extra[:, -1], solve_s / N * 1e6, {status: 1})
