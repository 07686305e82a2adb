"""Plots of the plan stage: the path (Fig. 4), time series, speed profiles, circles (Fig. 20)."""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from ..ocp.planner import Path
from ..ocp.retime import Retiming
from ..plots import envelope, figure_ref, save, thin
from ..robots import Limits, Robot
from ..trajectory import TaskTrajectory

KIND_COLORS = {"spline": "tab:blue", "line": "tab:green", "circle": "tab:orange"}


def path_3d(robot: Robot, path: Path, task: TaskTrajectory, out: FilePath) -> None:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    for seg in path.segments:
        m = (task.t >= path.points[seg.index].t) & (task.t <= path.points[seg.index + 1].t)
        ax.plot(*task.p[m][thin(m.sum(), 500)].T, color=KIND_COLORS[seg.geometry.kind], lw=2)
    for kind, color in KIND_COLORS.items():
        ax.plot([], [], color=color, label=kind)
    for i, pt in enumerate(path.points):
        marker = "o" if pt.kind == "path" else "^"
        ax.scatter(*pt.p, color="k" if pt.kind == "path" else "tab:red", marker=marker, s=30)
        ax.text(*pt.p, f" {i + 1}", fontsize=8)
    ax.scatter([], [], color="k", marker="o", label="path point")
    ax.scatter([], [], color="tab:red", marker="^", label="via point")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.set_title("Planned path" + figure_ref(robot, "Fig. 4"))
    ax.legend(loc="upper left", fontsize=8)
    save(fig, out)


def timeseries(task: TaskTrajectory, out: FilePath) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for row, (lin, ang, name, unit) in enumerate(
        (
            (task.p, task.phi, "position", "m"),
            (task.dp, task.dphi, "velocity", "m/s"),
            (task.ddp, task.ddphi, "acceleration", "m/s^2"),
        )
    ):
        for c, label in enumerate("xyz"):
            axes[row, 0].plot(*envelope(task.t, lin[:, c]), label=label)
        axes[row, 0].set_ylabel(f"{name} [{unit}]")
        axes[row, 0].legend(loc="upper right", fontsize=8)
        axes[row, 1].plot(*envelope(task.t, ang), color="tab:purple")
        axes[row, 1].set_ylabel(f"phi {name} [rad{unit[1:]}]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("Operational-space trajectory")
    save(fig, out, tight=True)


def speed_profiles(path: Path, t: np.ndarray, rates: np.ndarray, out: FilePath) -> None:
    """Each segment's d sigma/dt; segments started early by a via point's advance dashed red."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 4))
    for k, seg in enumerate(path.segments):
        advanced = path.points[k].advance > 0
        ax.plot(
            *envelope(t, rates[:, k]),
            color="tab:red" if advanced else KIND_COLORS[seg.geometry.kind],
            ls="--" if advanced else "-",
            lw=1.5,
        )
        ax.text(0.5 * (seg.start + seg.end), rates[:, k].max() * 1.02, str(k + 1), ha="center", fontsize=8)
    for p in path.points:
        ax.axvline(p.t, color="0.8", lw=0.8, zorder=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("d sigma / dt [1/s]")
    ax.set_title("Trapezoidal speed profiles per segment (dashed red: started early by the via point's advance)")
    ax.grid(alpha=0.3)
    save(fig, out)


def circle_substitution(robot: Robot, path: Path, out: FilePath) -> None:
    """Fig. 20: each circle against the spline it replaces, with centre, radius and normal."""
    import matplotlib.pyplot as plt

    circles = [s for s in path.segments if s.geometry.kind == "circle"]
    fig = plt.figure(figsize=(5 * len(circles), 5))
    s = np.linspace(0, 1, 200)
    for i, seg in enumerate(circles):
        g = seg.geometry
        ax = fig.add_subplot(1, len(circles), i + 1, projection="3d")
        T = path.spline.times[seg.index + 1] - path.spline.times[seg.index]
        spline = np.array([path.spline.piece(seg.index, x * T) for x in s])
        arc = np.array([g.position(x) for x in s])
        ax.plot(*spline.T, color="tab:blue", ls="--", label="spline")
        ax.plot(*arc.T, color="tab:orange", lw=2, label="circle")
        ax.scatter(*g.center, color="tab:red", label="centre")
        ax.plot(*np.array([g.center, arc[len(s) // 2]]).T, color="orange", lw=1, label=f"radius {g.radius:g} m")
        tip = g.center + 0.5 * g.radius * g.normal
        ax.plot(*np.array([g.center, tip]).T, color="gold", lw=2, label="plane normal")
        ax.set_title(f"segment {seg.index + 1}")
        ax.legend(fontsize=7)
        ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    fig.suptitle("Circular paths in place of the spline" + figure_ref(robot, "Fig. 20"))
    save(fig, out)


def retimings(results: dict[str, Retiming], limits: Limits, robot: Robot, out: FilePath) -> None:
    """Joint velocity, acceleration and torque over their limits for each timing."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(results), figsize=(5 * len(results), 8), sharey="row")
    for c, (name, r) in enumerate(results.items()):
        tr = r.trajectory
        tau = robot.inverse_dynamics(tr.q, tr.dq, tr.ddq)
        for row, (val, lim, label) in enumerate(
            ((tr.dq, limits.dq_max, "dq"), (tr.ddq, limits.ddq_max, "ddq"), (tau, limits.tau_max, "tau"))
        ):
            ax = axes[row, c]
            for j in range(robot.n):
                ax.plot(*envelope(tr.t, val[:, j] / lim[j]), lw=0.8, label=robot.joint_names[j])
            ax.axhline(1, color="k", lw=0.6)
            ax.axhline(-1, color="k", lw=0.6)
            ax.set_ylabel(f"{label} / limit")
            ax.grid(alpha=0.3)
        axes[0, c].set_title(f"{name}: {r.duration:.3f} s")
        axes[-1, c].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    save(fig, out, tight=True)
