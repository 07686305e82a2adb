"""Plots of the control stage: the path close up (Fig. 11, 14), joint torques (Fig. 12),
parameter adaptation (Fig. 13) and error norms, overlaid for comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..controllers.laws import Adaptive
from ..controllers.sim import SimLog
from ..plots import envelope, grid, joint_unit, save, thin
from ..robots import Robot


def path(logs: dict[str, SimLog], out: Path) -> None:
    """Desired and actual end-effector paths: the whole path from above, z over time, and a
    close-up of the error components (desired minus actual) around the largest error of
    the first run."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    first = next(iter(logs.values()))
    k = thin(first.t.size)
    axes[0].plot(first.x_d[k, 0], first.x_d[k, 1], "k--", lw=1.5, label="desired")
    axes[1].plot(*envelope(first.t, first.x_d[:, 2]), "k--", lw=1.5, label="desired")
    err = np.linalg.norm(first.x_d[:, :3] - first.x[:, :3], axis=1)
    i = int(np.argmax(err))
    t0 = max(first.t[0], first.t[i] - 0.5)
    window = (first.t >= t0) & (first.t <= t0 + 1.0)
    styles = ("-", "--", ":")
    for label, log in logs.items():
        line = axes[0].plot(log.x[k, 0], log.x[k, 1], lw=1, label=label)[0]
        axes[1].plot(*envelope(log.t, log.x[:, 2]), lw=1, color=line.get_color())
        e = (log.x_d - log.x)[window] * 1e3
        for c, style in zip(range(3), styles, strict=True):
            axes[2].plot(log.t[window], e[:, c], style, lw=1, color=line.get_color())
    axes[0].set(xlabel="x [m]", ylabel="y [m]", title="path from above")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set(xlabel="t [s]", ylabel="z [m]", title="height")
    axes[2].set(
        xlabel="t [s]",
        ylabel="error [mm]: x solid, y dashed, z dotted",
        title=f"close-up: largest error {err[i] * 1e3:.3g} mm at t = {first.t[i]:.2f} s",
    )
    axes[0].legend(fontsize=8)
    grid(axes)
    save(fig, out, tight=True)


def torques(robot: Robot, log: SimLog, tau_max: np.ndarray, out: Path) -> None:
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(*envelope(log.t, log.tau[:, j]), lw=0.6, label="applied")
        for i, (step, plan) in enumerate(sorted((log.predictions or {}).items())):
            h = log.horizon["node_interval_s"]  # u held over each node: a staircase from t_k
            t_nodes = log.t[step] + h * np.arange(plan.shape[0] + 1)
            ax.step(
                t_nodes,
                np.append(plan[:, j], plan[-1, j]),
                where="post",
                color="C1",
                lw=1.2,
                alpha=0.9,
                label="MPC's planned horizon" if i == 0 else None,
            )
        for sign in (-1, 1):
            ax.axhline(sign * tau_max[j], color="r", lw=0.8, ls=":")
        unit = "N" if robot.joint_kinds[j] == "prismatic" else "N m"
        ax.set_ylabel(f"tau {robot.joint_names[j]} [{unit}]")
        planned = [plan[:, j] for plan in (log.predictions or {}).values()]
        lo, hi = (f(np.concatenate([log.tau[:, j], *planned])) for f in (np.min, np.max))
        pad = 0.1 * (hi - lo) + 1e-9
        ax.set_ylim(lo - pad, hi + pad)
        if tau_max[j] > hi + pad or -tau_max[j] < lo - pad:  # the limit beyond this scale: said, not lost
            ax.text(
                0.995, 0.96, f"tau_max = {tau_max[j]:.4g} {unit}, off this scale", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color="r",
            )  # fmt: skip
    grid(np.atleast_1d(axes))
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    if log.predictions:
        np.atleast_1d(axes)[0].legend(fontsize=8, loc="upper right")
    title = "Applied joint torques (dotted: tau_max)"
    if log.predictions:
        title += (
            f"; orange: the MPC's planned torques over its {log.horizon['preview_s']:g} s horizon at a few instants"
        )
    fig.suptitle(title)
    save(fig, out, tight=True)


def errors(robot: Robot, logs: dict[str, SimLog], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for label, log in logs.items():
        e_q = np.linalg.norm(log.q_d - log.q, axis=1)
        e_p = np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1)
        axes[0].semilogy(*envelope(log.t, np.maximum(e_q, 1e-16)), lw=1, label=label)
        axes[1].semilogy(*envelope(log.t, np.maximum(e_p, 1e-16)), lw=1, label=label)
    axes[0].set_ylabel(f"|q_d - q| {joint_unit(robot, 'q')}")
    axes[1].set_ylabel("|p_d - p| [m]")
    axes[0].legend(fontsize=8)
    grid(axes, "t [s]")
    axes[0].set_xlabel("")
    fig.suptitle("Tracking errors")
    save(fig, out, tight=True)


def adaptation(robot: Robot, law: Adaptive, log: SimLog, out: Path) -> None:
    """Each adapted parameter's estimate minus its nominal value over time (Fig. 13): a
    payload shows as the mass it adds, shared among the parameters that carry it."""
    import matplotlib.pyplot as plt

    from ..schema import parameter_unit

    names = law.logged(robot)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [3, 1]})
    first = log.t <= log.t[0] + 2.0
    # a colour a parameter (tab20 has 20; the default cycle repeats after 10), dashed past 20
    colours = plt.get_cmap("tab20" if len(names) > 10 else "tab10").colors
    for k, name in enumerate(names):
        i = log.xc_names.index(name)
        change = log.xc[:, i] - robot.pi[i]
        style = {"color": colours[k % len(colours)], "ls": "-" if k < len(colours) else "--", "lw": 1}
        label = f"{name} [{parameter_unit(name)}] ({change[-1]:+.4g})"
        axes[0].plot(*envelope(log.t, change), label=label, **style)
        axes[1].plot(log.t[first], change[first], **style)
    axes[0].set(
        xlabel="t [s]",
        ylabel="pi_hat - nominal [each parameter's unit]",
        title="Adapted dynamic parameters (final change)",
    )
    axes[1].set(xlabel="t [s]", title="the first 2 s")
    if len(names) <= 16:
        axes[0].legend(fontsize=7, ncol=2)
    grid(axes)
    save(fig, out, tight=True)


def compare_torques(robot: Robot, logs: dict[str, SimLog], out: Path) -> None:
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n), sharex=True)
    for label, log in logs.items():
        for j, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(*envelope(log.t, log.tau[:, j]), lw=0.7, label=label)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.set_ylabel(f"tau {robot.joint_names[j]} {joint_unit(robot, 'tau', j)}")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    grid(np.atleast_1d(axes))
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle("Joint torques of each run")
    save(fig, out, tight=True)


def force(logs: dict[str, SimLog], plane, out: Path) -> None:
    """The normal contact force over the run and over the first seconds after contact, with
    the desired force dashed (Fig. 15-18)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(15, 5))
    first = next(iter(logs.values()))
    touching = first.f @ plane.normal > 0
    t0 = first.t[int(np.argmax(touching))] if touching.any() else first.t[0]
    window = (first.t >= t0 - 0.1) & (first.t <= t0 + 1.0)
    desired = False
    for label, log in logs.items():
        f_n = log.f @ plane.normal
        line = axes[0].plot(*envelope(log.t, f_n), lw=1, label=label)[0]
        axes[1].plot(log.t[window], f_n[window], lw=1, color=line.get_color())
        f_d = log.f_d @ plane.normal
        if np.any(f_d):
            desired = True
            axes[0].plot(*envelope(log.t, f_d), "--", lw=1, color=line.get_color())
            axes[1].plot(log.t[window], f_d[window], "--", lw=1, color=line.get_color())
    for ax in axes:
        ax.axvline(t0, color="0.5", lw=0.8, ls=":")
    title = (
        "contact force (dashed: desired)" if desired else "contact force (no force reference: the interaction sets it)"
    )
    axes[0].set(xlabel="t [s]", ylabel="normal force on the end effector [N]", title=title)
    axes[1].set(xlabel="t [s]", title=f"from 0.1 s before contact (dotted, t = {t0:.2f} s) to 1 s after")
    axes[0].legend(fontsize=8)
    grid(axes)
    save(fig, out, tight=True)


def deflection(robot: Robot, logs: dict[str, SimLog], out: Path) -> None:
    """The elastic joints' deflection theta - q [mrad or mm] of each run (the joints' spring
    at work: the torque it carries divided by K, and the ringing of the elastic mode)."""
    import matplotlib.pyplot as plt

    first = next(iter(logs.values()))
    joints = first.elastic_joints
    fig, axes = plt.subplots(len(joints), 1, figsize=(11, 2.4 * len(joints)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (c, j) in zip(axes, enumerate(joints), strict=True):
        for label, log in logs.items():
            if log.theta is None:
                continue
            ax.plot(*envelope(log.t, (log.theta[:, c] - log.q[:, j]) * 1e3), lw=0.7, label=label)
        unit = "mm" if robot.joint_kinds[j] == "prismatic" else "mrad"
        ax.set_ylabel(f"{robot.joint_names[j]} [{unit}]")
    axes[0].set_title("joint deflection theta - q")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    grid(axes)
    save(fig, out, tight=True)


def flexible(robot: Robot, logs: dict[str, SimLog], out: Path) -> None:
    """The flexible links' tip deflection [mm] and modal energy [J, log scale] of each run."""
    import matplotlib.pyplot as plt

    first = next(iter(logs.values()))
    links = first.flexible_links
    fig, axes = plt.subplots(len(links), 2, figsize=(13, 2.8 * len(links)), sharex=True, squeeze=False)
    for row, (c, j) in zip(axes, enumerate(links), strict=True):
        for label, log in logs.items():
            if log.tip is None:
                continue
            row[0].plot(*envelope(log.t, log.tip[:, c] * 1e3), lw=0.7, label=label)
            row[1].semilogy(log.t, np.maximum(log.modal_energy[:, c], 1e-15), lw=0.7, label=label)
        row[0].set_ylabel(f"link {robot.joint_names[j]} tip [mm]")
        row[1].set_ylabel("modal energy [J]")
    axes[0, 0].set_title("tip deflection")
    axes[0, 1].set_title("modal energy (kinetic + strain)")
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    grid(axes.ravel())
    save(fig, out, tight=True)
