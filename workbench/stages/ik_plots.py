"""Plots of the IK stage: task errors (Fig. 5-9), joints, manipulability along the path (Fig. 10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..manipulability import sigma_ratio
from ..ocp.ik import IKResult
from ..plots import envelope, figure_ref, grid, joint_unit, save, thin
from ..robots import Limits, Robot
from ..tasks import ERRORS


def errors(runs: dict[str, IKResult], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(11, 11))
    for label, r in runs.items():
        t, e = r.joints.t, r.errors
        norm = np.linalg.norm(e[:, :3], axis=1)
        line = axes[0].plot(*envelope(t, norm), lw=1, label=label)[0]
        axes[1].semilogy(*envelope(t, np.maximum(norm, 1e-16)), lw=1, color=line.get_color())
        rot = [ERRORS.index(c) for c in ("rx", "ry", "rz")] if r.scheme.task.has_rotation else [ERRORS.index("phi")]
        axes[2].plot(*envelope(t, np.linalg.norm(e[:, rot], axis=1)), lw=1, color=line.get_color())
        first = t <= t[0] + 0.5  # the transient, where gains show (Fig. 5, 8, 9)
        axes[3].plot(t[first], e[first, 0], lw=1, color=line.get_color())
    axes[0].set_ylabel("|position error| [m]")
    axes[1].set_ylabel("|position error| [m] (log)")
    axes[2].set_ylabel("|orientation error| [rad]")
    axes[3].set_ylabel("x error, first 0.5 s [m]")
    axes[0].legend(fontsize=8)
    grid(axes, "t [s]")
    fig.suptitle("Task errors (desired minus actual)")
    save(fig, out, tight=True)


def joints(robot: Robot, runs: dict[str, IKResult], limits: Limits, out: Path) -> None:
    """Joint positions and rates of every run (the main one first), over the limits."""
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.2 * n + 1), sharex=True)
    axes = np.atleast_2d(axes)
    for label, r in runs.items():
        for i in range(n):
            line = axes[i, 0].plot(*envelope(r.joints.t, r.joints.q[:, i]), lw=1, label=label)[0]
            axes[i, 1].plot(*envelope(r.joints.t, r.joints.dq[:, i]), lw=1, color=line.get_color())
    q_all = np.concatenate([r.joints.q for r in runs.values()])
    dq_peak = np.abs(np.concatenate([r.joints.dq for r in runs.values()])).max(axis=0)
    for i in range(n):
        for b in (limits.q_min[i], limits.q_max[i]):
            if np.isfinite(b) and abs(b) < 10 * max(1.0, np.abs(q_all[:, i]).max()):
                axes[i, 0].axhline(b, color="tab:red", lw=0.6, ls="--")
        for b in (-limits.dq_max[i], limits.dq_max[i]):
            if np.isfinite(b) and abs(b) < 3 * dq_peak[i]:  # a limit far above the rates would flatten them
                axes[i, 1].axhline(b, color="tab:red", lw=0.6, ls=":")
        axes[i, 0].set_ylabel(f"{robot.joint_names[i]} {joint_unit(robot, 'q', i)}")
        axes[i, 1].set_ylabel(f"d {robot.joint_names[i]} {joint_unit(robot, 'dq', i)}")
    if len(runs) > 1:
        axes[0, 0].legend(fontsize=8)
    grid(axes)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("Joint positions (limits dashed) and rates (limits dotted)")
    save(fig, out, tight=True)


def manipulability(robot: Robot, runs: dict[str, IKResult], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for label, r in runs.items():
        k = thin(r.joints.t.size)
        axes[0].plot(r.joints.t[k], sigma_ratio(robot, r.scheme.task, r.joints.q[k]), lw=1, label=label)
        axes[1].plot(*envelope(r.joints.t, r.w), lw=1, label=label)
    axes[0].set_ylabel("sigma_min / sigma_max")
    axes[1].set_ylabel("w = sqrt(det(J J^T))")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    grid(axes)
    fig.suptitle("Manipulability along the trajectory" + figure_ref(robot, "Fig. 10"))
    save(fig, out, tight=True)


def path_3d(robot: Robot, task, runs: dict[str, IKResult], out: Path) -> None:
    """The actual end-effector path of each run (forward kinematics of its joints) over the
    desired one, in 3-D."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    k = thin(task.t.size, 2000)
    ax.plot(*task.p[k].T, color="k", lw=2.5, alpha=0.35, label="desired")
    for label, r in runs.items():
        kr = thin(r.joints.t.size, 2000)
        ax.plot(*robot.fk(r.joints.q[kr])[:, :3, 3].T, lw=1, label=f"actual: {label}")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.set_title("Desired and actual end-effector path" + figure_ref(robot, "Fig. 5"))
    ax.legend(loc="upper left", fontsize=8)
    save(fig, out)
