"""The joint motion of a planned task trajectory by the robot's IK (the closed form where
it has one, else the numerical one), and the checks that a joint path can meet its limits."""

from __future__ import annotations

import numpy as np

from ..errors import WorkbenchError
from ..robots import Limits, Robot
from ..tasks import TaskSpace
from ..trajectory import JointTrajectory, TaskTrajectory
from .numerical_ik import inverse_kinematics
from .planner import Path


def task_to_joints(
    robot: Robot,
    path: Path,
    task: TaskTrajectory,
    elbow: int,
    limits: Limits,
    singular_ok: bool = False,
    ik=None,
) -> JointTrajectory:
    """Closed-form IK of every sample, joint rates through the task Jacobian; raises naming the
    time and segment where the trajectory leaves the workspace or a joint range (or passes a
    singularity, unless ``singular_ok``: rates there are then NaN). ``ik``: default the
    robot's (a numerical IK seeded elsewhere picks another branch)."""
    ik = ik or inverse_kinematics(robot)
    q, ok = ik.solve(task.p, task.phi, elbow, R=task.R)
    where = lambda i: f"t = {task.t[i]:.3f} s (segment {path.segment_at(task.t[i]) + 1})"  # noqa: E731
    if not ok.all():
        i = int(np.argmin(ok))
        raise WorkbenchError(
            f"the trajectory leaves the workspace at {where(i)}, position {np.round(task.p[i], 4).tolist()}", "plan"
        )
    for j, name in enumerate(robot.joint_names):
        bad = (q[:, j] < limits.q_min[j] - 1e-9) | (q[:, j] > limits.q_max[j] + 1e-9)
        if bad.any():
            i = int(np.argmax(bad))
            raise WorkbenchError(
                f"joint {name} = {q[i, j]:.4g} leaves its range [{limits.q_min[j]:.4g}, {limits.q_max[j]:.4g}] at "
                f"{where(i)}" + ("; try elbow = 'down'" if elbow > 0 else "; try elbow = 'up'"),
                "plan",
            )
    space = TaskSpace(ik.task)
    J = space.jacobian(robot.jacobian(q))
    w = np.sqrt(np.abs(np.linalg.det(J @ np.swapaxes(J, 1, 2))))  # |det J| for a square task
    if not singular_ok and np.min(w) < 1e-9:
        i = int(np.argmin(w))
        raise WorkbenchError(f"the trajectory passes a kinematic singularity at {where(i)}", "plan")
    singular = w < 1e-12
    J[singular] = np.eye(space.m, robot.n)  # a stand-in: the rates of singular samples are set to NaN
    # the least-norm rates of a redundant arm (the numerical IK's Newton steps are least-norm too)
    J_inv = np.linalg.inv(J) if space.m == robot.n else np.linalg.pinv(J)
    dx, ddx = task.rates(space.components)
    dq = np.einsum("kij,kj->ki", J_inv, dx)
    dq[singular] = np.nan
    Jdot_dq = space.jacobian(robot.jdot_dq(q, np.nan_to_num(dq))[:, :, None])[:, :, 0]
    ddq = np.einsum("kij,kj->ki", J_inv, ddx - Jdot_dq)
    ddq[singular] = np.nan
    return JointTrajectory(t=task.t, q=q, dq=dq, ddq=ddq)


def static_check(robot: Robot, path: Path, joints: JointTrajectory, limits: Limits) -> None:
    """At rest a path point needs its gravity torque: if that exceeds a limit, no timing helps."""
    for i, pt in enumerate(path.points):
        if pt.kind != "path":
            continue
        k = int(np.argmin(np.abs(joints.t - pt.t)))
        g = robot.gravity(joints.q[k])
        over = np.abs(g) > limits.tau_max
        if over.any():
            j = int(np.argmax(over))
            raise WorkbenchError(
                f"joint {robot.joint_names[j]} needs {abs(g[j]):.4g} to hold point {i + 1} against gravity, "
                f"more than its limit {limits.tau_max[j]:.4g}: no timing can meet these limits",
                "plan.limits.tau_max",
            )
