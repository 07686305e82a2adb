"""Plots of the potentials stage: the field from above with the paths, the paths in 3-D,
U and the distance to the goal over time, the joint rates of each resolver."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..ocp.potentials import Field
from ..plots import envelope, grid, joint_unit, save, thin
from ..robots import Limits, Robot


def _centres(ax, field: Field, ix: int, iy: int) -> None:
    for i, term in enumerate(field.terms):
        c = term.center
        if i == field.goal:
            ax.plot(c[ix], c[iy], "*", color="gold", mec="k", ms=16, zorder=5, label="goal term")
        elif term.attracts:
            ax.plot(c[ix], c[iy], "o", color="tab:green", mec="k", ms=9, zorder=5)
        else:
            ax.plot(c[ix], c[iy], "X", color="tab:red", mec="k", ms=10, zorder=5)


def field_map(robot: Robot, field: Field, paths: dict, goal: np.ndarray, metrics: dict, out: Path) -> None:
    """Contours of U over the field's first two coordinates (the others at the goal's start),
    the workspace's bounds for the SCARA, each run's path, the terms' centres, the goal's
    motion and where a run came to rest."""
    import matplotlib.pyplot as plt

    ix, iy = 0, 1 if field.m > 1 else 0
    names = field.coordinates
    xs = np.concatenate([p.x for p in paths.values()] + [goal, np.array([t.center for t in field.terms])])
    lo, hi = xs.min(axis=0), xs.max(axis=0)
    span = max(hi[ix] - lo[ix], hi[iy] - lo[iy], 0.2)
    mid = (lo + hi) / 2
    gx = np.linspace(mid[ix] - 0.65 * span, mid[ix] + 0.65 * span, 161)
    gy = np.linspace(mid[iy] - 0.65 * span, mid[iy] + 0.65 * span, 161)
    X, Y = np.meshgrid(gx, gy)
    pts = np.tile(goal[0], (X.size, 1))
    pts[:, ix], pts[:, iy] = X.ravel(), Y.ravel()
    U, _ = field.functions()
    Z = np.array(U.map(X.size)(pts.T, np.tile(goal[0], (X.size, 1)).T)).reshape(X.shape)
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    cs = ax.contourf(X, Y, Z, levels=30, cmap="RdBu_r")
    ax.contour(X, Y, Z, levels=30, colors="k", linewidths=0.3, alpha=0.4)
    fig.colorbar(cs, ax=ax, label="U [J]")
    links = robot.link_lengths
    if robot.analytic_ik is not None and links and names[ix] == "x" and names[iy] == "y":
        a1, a2 = links[:2]
        theta = np.linspace(0, 2 * np.pi, 400)
        r_in = np.sqrt(a1**2 + a2**2 + 2 * a1 * a2 * np.cos(robot.limits.q_max[1]))
        for r, label in ((a1 + a2, "outstretched arm (singular)"), (r_in, "innermost reach")):
            ax.plot(r * np.cos(theta), r * np.sin(theta), "k--", lw=1, label=label)
    if np.ptp(goal, axis=0).max() > 0:
        ax.plot(goal[:, ix], goal[:, iy], color="gold", lw=1.5, ls=":", label="goal's motion")
    for label, p in paths.items():
        k = thin(p.t.size)
        line = ax.plot(p.x[k, ix], p.x[k, iy], lw=1.6, label=label)[0]
        ax.plot(p.x[0, ix], p.x[0, iy], "o", color=line.get_color(), mfc="w")
        if "diverged" in metrics["runs"][label]:
            ax.plot(p.x[-1, ix], p.x[-1, iy], "x", color=line.get_color(), mew=3, ms=12, label=f"{label}: ran away")
        rest = metrics["runs"][label]["rest"]
        if rest["local_minimum"]:
            ax.plot(
                rest["point"][ix],
                rest["point"][iy],
                "s",
                color=line.get_color(),
                mec="k",
                ms=9,
                label=f"{label}: local minimum",
            )
    _centres(ax, field, ix, iy)
    ax.set(xlabel=f"{names[ix]} [m]", ylabel=f"{names[iy]} [m]", xlim=(gx[0], gx[-1]), ylim=(gy[0], gy[-1]))
    ax.set_title("the field from above: goal (star), repulsive centres (X), paths from their start (o)")
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="upper right")
    save(fig, out, tight=True)


def path3d(field: Field, paths: dict, goal: np.ndarray, out: Path) -> None:
    """The paths in 3-D: over x, y, z for a field in space; for a field over two
    coordinates, riding on the surface of U (the landscape the point mass rolls on)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7.5))
    ax = fig.add_subplot(projection="3d", computed_zorder=False)  # paths drawn over the surface
    names = field.coordinates
    c = np.array([t.center for t in field.terms])
    colours = [
        "gold" if i == field.goal else ("tab:green" if t.attracts else "tab:red") for i, t in enumerate(field.terms)
    ]
    if field.m >= 3:
        for label, p in paths.items():
            k = thin(p.t.size)
            ax.plot(p.x[k, 0], p.x[k, 1], p.x[k, 2], lw=1.4, label=label)
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=colours, s=80, edgecolors="k", depthshade=False)
        if np.ptp(goal, axis=0).max() > 0:
            ax.plot(goal[:, 0], goal[:, 1], goal[:, 2], color="gold", ls=":", lw=1.2, label="goal's motion")
        ax.set(xlabel=f"{names[0]} [m]", ylabel=f"{names[1]} [m]", zlabel=f"{names[2]} [m]")
        ax.set_title("end-effector paths; terms: goal gold, attractive green, repulsive red")
    else:
        U, _ = field.functions()
        xs = np.concatenate([p.x for p in paths.values()] + [c])
        lo, hi = xs.min(axis=0) - 0.1, xs.max(axis=0) + 0.1
        X, Y = np.meshgrid(np.linspace(lo[0], hi[0], 90), np.linspace(lo[-1], hi[-1], 90))
        pts = np.column_stack([X.ravel(), Y.ravel()])[:, : field.m]
        Z = np.array(U.map(X.size)(pts.T, np.tile(goal[0], (X.size, 1)).T)).reshape(X.shape)
        ax.plot_surface(X, Y, Z, cmap="RdBu_r", alpha=0.45, linewidth=0, antialiased=True, zorder=1)
        for label, p in paths.items():
            k = thin(p.t.size)
            ax.plot(p.x[k, 0], p.x[k, -1], p.U[k], lw=2, label=label, zorder=5)
        ax.view_init(elev=50, azim=-70)
        ax.set(xlabel=f"{names[0]} [m]", ylabel=f"{names[-1]} [m]", zlabel="U [J]")
        ax.set_title("the paths on the potential's surface (goal's well at its start)")
    ax.legend(fontsize=8)
    save(fig, out, tight=True)


def energy(field: Field, paths: dict, out: Path) -> None:
    """U, the distance to the goal and (undamped) kinetic plus potential energy over time."""
    import matplotlib.pyplot as plt

    rows = 3 if field.damping == 0 else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), sharex=True)
    for label, p in paths.items():
        axes[0].plot(*envelope(p.t, p.U), lw=1, label=label)
        axes[1].plot(*envelope(p.t, p.distance), lw=1)
        if rows == 3:
            E = 0.5 * field.mass * np.sum(p.dx**2, axis=1) + p.U
            axes[2].plot(*envelope(p.t, E - E[0]), lw=1)
    axes[0].set(ylabel="U [J]", title="potential at the end effector")
    axes[1].set(ylabel="distance [m]", title="distance to the goal")
    if rows == 3:
        axes[2].set(ylabel="E - E(0) [J]", title="kinetic plus potential energy (undamped)")
    axes[0].legend(fontsize=8)
    grid(axes)
    axes[-1].set_xlabel("t [s]")
    save(fig, out, tight=True)


def joint_rates(robot: Robot, paths: dict, limits: Limits, out: Path) -> None:
    """Joint rates of every run (one axis per joint), with the rate limits dotted."""
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.1 * n), sharex=True)
    axes = np.atleast_1d(axes)
    for label, p in paths.items():
        for j, ax in enumerate(axes):
            ax.plot(*envelope(p.t, p.dq[:, j]), lw=0.9, label=label if j == 0 else None)
    for j, ax in enumerate(axes):
        for sign in (-1, 1):
            ax.axhline(sign * limits.dq_max[j], color="r", lw=0.8, ls=":")
        ax.set_ylabel(f"dq {robot.joint_names[j]} {joint_unit(robot, 'dq', j)}")
    axes[0].set_title("joint rates per resolver (rate limits dotted)")
    axes[0].legend(fontsize=8)
    grid(axes)
    axes[-1].set_xlabel("t [s]")
    save(fig, out, tight=True)
