"""The joint motion of a planned task trajectory by the robot's closed-form IK, and the
checks that a joint path can meet its limits at all."""

from __future__ import annotations

import numpy as np

from ..errors import WorkbenchError
from ..robots import Limits, Robot
from ..tasks import TaskSpace
from ..trajectory import JointTrajectory, TaskTrajectory
from .planner import Path


def closed_form_ik(robot: Robot):
    """The robot's closed-form IK, or a WorkbenchError saying that it has none."""
    if robot.analytic_ik is None:
        raise WorkbenchError(f"{robot.name} has no closed-form inverse kinematics", "robot")
    return robot.analytic_ik


def task_to_joints(
    robot: Robot, path: Path, task: TaskTrajectory, elbow: int, limits: Limits, singular_ok: bool = False
) -> JointTrajectory:
    """Closed-form IK of every sample, joint rates through the task Jacobian; raises naming the
    time and segment where the trajectory leaves the workspace or a joint range (or passes a
    singularity, unless ``singular_ok``: rates there are then NaN)."""
    ik = closed_form_ik(robot)
    q, ok = ik.solve(task.p, task.phi, elbow)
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
    det = np.linalg.det(J)
    if not singular_ok and np.min(np.abs(det)) < 1e-9:
        i = int(np.argmin(np.abs(det)))
        raise WorkbenchError(f"the trajectory passes a kinematic singularity at {where(i)}", "plan")
    singular = np.abs(det) < 1e-12
    J[singular] = np.eye(robot.n)  # a stand-in: the rates of singular samples are set to NaN
    dx, ddx = task.rates(space.components)
    dq = np.linalg.solve(J, dx[:, :, None])[:, :, 0]
    dq[singular] = np.nan
    Jdot_dq = space.jacobian(robot.jdot_dq(q, np.nan_to_num(dq))[:, :, None])[:, :, 0]
    ddq = np.linalg.solve(J, (ddx - Jdot_dq)[:, :, None])[:, :, 0]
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
