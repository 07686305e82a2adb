"""Plots of the manipulability stage: ellipsoids in 3-D (Fig. 2) and seen from the top (Fig. 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..manipulability import Manipulability, ellipsoid_surface
from ..plots import equal_3d, grid, save
from ..robots import Robot

COLORS = {"velocity": "tab:red", "force": "tab:green", "dynamic": "tab:blue"}
UNITS = {"velocity": "m/s", "force": "N", "dynamic": "m/s^2"}  # per unit joint rate, torque, torque


def _label(kind: str, scale: dict[str, float]) -> str:
    """The legend entry of an ellipsoid kind with its scale: how long one unit is drawn."""
    return f"{kind} (1 {UNITS[kind]} = {scale[kind]:.3g} m)"


def plot_3d(
    robot: Robot, scale: dict[str, float], clip: float, ms: list[Manipulability], P: np.ndarray, path: Path
) -> None:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    drawn = []
    for k, m in enumerate(ms):
        sk = robot.skeleton(m.q)
        drawn.append(sk)
        ax.plot(sk[:, 0], sk[:, 1], sk[:, 2], color="0.35", lw=1.5, marker="o", ms=2)
        for kind in ("velocity", "force", "dynamic"):
            surf = ellipsoid_surface(getattr(m, kind), scale[kind], clip) + P[k]
            drawn.append(surf.reshape(-1, 3))
            ax.plot_wireframe(
                surf[..., 0],
                surf[..., 1],
                surf[..., 2],
                color=COLORS[kind],
                lw=0.4,
                alpha=0.6,
                label=_label(kind, scale) if k == 0 else None,
            )
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.set_title("Velocity (red), force (green) and dynamic (blue) manipulability ellipsoids")
    ax.legend(loc="upper left")
    equal_3d(ax, np.concatenate(drawn))  # ellipsoids drawn true to shape
    save(fig, path, dpi=120)


def plot_top(
    robot: Robot, scale: dict[str, float], clip: float, ms: list[Manipulability], P: np.ndarray, path: Path
) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 7))
    for k, m in enumerate(ms):
        sk = robot.skeleton(m.q)
        ax.plot(sk[:, 0], sk[:, 1], color="0.35", lw=1.5, marker="o", ms=3)
        for kind in ("velocity", "force", "dynamic"):
            curve = ellipsoid_surface(getattr(m, kind), scale[kind], clip, n=100) + P[k, :2]
            ax.plot(curve[:, 0], curve[:, 1], color=COLORS[kind], lw=1.0, label=_label(kind, scale) if k == 0 else None)
        ax.annotate(f"w={m.w:.3f}", P[k, :2], textcoords="offset points", xytext=(4, -12), fontsize=7)
    ax.set_aspect("equal")
    grid([ax])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Manipulability ellipsoids, top view (planar task x, y)")
    ax.legend()
    save(fig, path, dpi=120)
