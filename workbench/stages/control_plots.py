"""Plots of the control stage: the path close up (Fig. 11, 14), joint torques (Fig. 12),
parameter adaptation (Fig. 13) and error norms, overlaid for comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..control.laws import Adaptive
from ..control.sim import SimLog
from ..plots import grid, save, thin
from ..robots import Robot


def path(logs: dict[str, SimLog], out: Path) -> None:
    """Desired and actual end-effector paths: the whole path from above, z over time, and a
    close-up around the point of largest error of the first run."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    first = next(iter(logs.values()))
    k = thin(first.t.size)
    axes[0].plot(first.x_d[k, 0], first.x_d[k, 1], "k--", lw=1.5, label="desired")
    axes[1].plot(first.t[k], first.x_d[k, 2], "k--", lw=1.5, label="desired")
    err = np.linalg.norm(first.x_d[:, :3] - first.x[:, :3], axis=1)
    i = int(np.argmax(err))
    window = slice(max(0, i - 300), i + 300)
    axes[2].plot(first.x_d[window, 0], first.x_d[window, 2], "k--", lw=1.5, label="desired")
    for label, log in logs.items():
        axes[0].plot(log.x[k, 0], log.x[k, 1], lw=1, label=label)
        axes[1].plot(log.t[k], log.x[k, 2], lw=1, label=label)
        axes[2].plot(log.x[window, 0], log.x[window, 2], lw=1, label=label)
    axes[0].set(xlabel="x [m]", ylabel="y [m]", title="path from above")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set(xlabel="t [s]", ylabel="z [m]", title="height")
    axes[2].set(
        xlabel="x [m]", ylabel="z [m]", title=f"close-up at t = {first.t[i]:.2f} s (largest error {err[i]:.2g} m)"
    )
    axes[0].legend(fontsize=8)
    grid(axes)
    save(fig, out, tight=True)


def torques(robot: Robot, log: SimLog, tau_max: np.ndarray, out: Path) -> None:
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n), sharex=True)
    k = thin(log.t.size, 20000)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(log.t[k], log.tau[k, j], lw=0.6)
        for sign in (-1, 1):
            ax.axhline(sign * tau_max[j], color="r", lw=0.8, ls=":")
        unit = "N" if robot.joint_kinds[j] == "prismatic" else "N m"
        ax.set_ylabel(f"tau {robot.joint_names[j]} [{unit}]")
        lo, hi = log.tau[:, j].min(), log.tau[:, j].max()
        pad = 0.1 * (hi - lo) + 1e-9
        ax.set_ylim(lo - pad, hi + pad)
    grid(np.atleast_1d(axes))
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle("Applied joint torques (dotted: tau_max)")
    save(fig, out, tight=True)


def errors(logs: dict[str, SimLog], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for label, log in logs.items():
        k = thin(log.t.size)
        e_q = np.linalg.norm(log.q_d - log.q, axis=1)
        e_p = np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1)
        axes[0].semilogy(log.t[k], np.maximum(e_q[k], 1e-16), lw=1, label=label)
        axes[1].semilogy(log.t[k], np.maximum(e_p[k], 1e-16), lw=1, label=label)
    axes[0].set_ylabel("|q_d - q|")
    axes[1].set_ylabel("|p_d - p| [m]")
    axes[0].legend(fontsize=8)
    grid(axes, "t [s]")
    axes[0].set_xlabel("")
    fig.suptitle("Tracking errors")
    save(fig, out, tight=True)


def adaptation(robot: Robot, law: Adaptive, log: SimLog, out: Path) -> None:
    """Each adapted parameter's estimate over time, against its nominal value (Fig. 13)."""
    import matplotlib.pyplot as plt

    names = law.logged(robot)
    fig, ax = plt.subplots(figsize=(11, 5))
    k = thin(log.t.size)
    for name in names:
        i = log.xc_names.index(name)
        ax.plot(log.t[k], log.xc[k, i], lw=1, label=f"{name} (nominal {robot.pi[i]:.4g})")
    ax.set(xlabel="t [s]", ylabel="estimate", title="Adapted dynamic parameters pi_hat")
    if len(names) <= 12:
        ax.legend(fontsize=8)
    grid([ax])
    save(fig, out, tight=True)


def compare_torques(robot: Robot, logs: dict[str, SimLog], out: Path) -> None:
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n), sharex=True)
    for label, log in logs.items():
        k = thin(log.t.size, 8000)
        for j, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(log.t[k], log.tau[k, j], lw=0.7, label=label)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.set_ylabel(f"tau {robot.joint_names[j]}")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    grid(np.atleast_1d(axes))
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle("Joint torques of each run")
    save(fig, out, tight=True)
