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
from dataclasses import replace

import casadi as ca
import numpy as np

from ..errors import SolverError
from ..robots import Limits, Robot
from ..trajectory import JointTrajectory, TaskTrajectory
from .ik import IKConfig, IKResult, _inputs, check_config, task_terms


def solve_offline_ik(
    robot: Robot,
    task: TaskTrajectory,
    cfg: IKConfig,
    q0: np.ndarray,
    limits: Limits | None = None,
    smoothness: float = 1e-10,
    max_iter: int = 200,
    q_init: np.ndarray | None = None,
) -> IKResult:
    """Solve the NLP; ``cfg`` gives the task components. The initial guess is ``q_init``
    (N, n) when given (a continuous joint path keeps IPOPT on one IK branch), else q0 at
    every sample."""
    check_config(replace(cfg, resolver="pinv"), robot)
    limits = limits or robot.limits
    n, N = robot.n, task.t.size
    q, u = ca.SX.sym("q", n), ca.SX.sym("u", 12)
    terms = task_terms(robot, cfg, q, ca.SX.zeros(n), u)
    err = ca.Function("err", [q, u], [terms["e"], ca.vertcat(terms["e_full"], terms["w"])])
    Q = ca.MX.sym("Q", n, N)
    U = ca.DM(_inputs(task).T)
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
    return IKResult(cfg, joints, extra[:, :4], extra[:, 4], solve_s / N * 1e6, {status: 1})
