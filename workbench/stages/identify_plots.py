"""Plots of the identification stage: the excitation, measured against predicted torques on
the validation trajectory, and the estimates with error bars against the true values."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import envelope, grid, joint_unit, save


def excitation(robot, data, out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for j, name in enumerate(robot.joint_names):
        for ax, values in zip(axes, (data.q, data.dq, data.tau), strict=True):
            ax.plot(*envelope(data.t, values[:, j]), lw=1, label=name)
    for ax, (label, quantity) in zip(axes, (("q", "q"), ("dq", "dq"), ("tau (measured)", "tau")), strict=True):
        ax.set_ylabel(f"{label} {joint_unit(robot, quantity)}")
    axes[0].legend(fontsize=8, ncol=robot.n)
    grid(axes)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Excitation (finite Fourier series) and the torques it takes")
    save(fig, out, tight=True)


def validation(robot, result, data, validated_on: str, out: Path) -> None:
    import matplotlib.pyplot as plt

    from ..identification.estimate import predicted

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.4 * n), sharex=True)
    tau_hat = {name: predicted(robot, e.pi_hat, data) for name, e in result.estimates.items()}  # once, not per joint
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(*envelope(data.t, data.tau[:, j]), "k", lw=1.5, label="measured")
        for name, tau in tau_hat.items():
            ax.plot(*envelope(data.t, tau[:, j]), "--", lw=1, label=name)
        ax.set_ylabel(f"tau {robot.joint_names[j]} {joint_unit(robot, 'tau', j)}")
    np.atleast_1d(axes)[0].legend(fontsize=8, ncol=4)
    grid(np.atleast_1d(axes))
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(f"Validation on {validated_on}: measured and predicted torques")
    save(fig, out, tight=True)


def parameters(result, plant, out: Path, online=None) -> None:
    """Each base parameter's relative error (estimate - true) / |true| +- 3 std (a true
    value of 0 scales by 1, so that parameter sits on the zero line when it is right); with ``online``
    (pi_hat, adapted names) the adaptive controller's final estimate beside them."""
    import matplotlib.pyplot as plt

    truth = result.base.of(plant.robot.pi)
    r = result.base.rank
    fig, ax = plt.subplots(figsize=(12, 5))
    width = 0.8 / max(len(result.estimates), 1)
    for i, (name, e) in enumerate(result.estimates.items()):
        x = np.arange(r) + (i - (len(result.estimates) - 1) / 2) * width
        scale = np.where(np.abs(truth) > 0, np.abs(truth), 1.0)
        ax.errorbar(x, (e.beta - truth) / scale, yerr=3 * e.std / scale, fmt="o", ms=4, capsize=3, label=name)
    if online is not None:
        scale = np.where(np.abs(truth) > 0, np.abs(truth), 1.0)
        ax.plot(np.arange(r), (result.base.of(online[0]) - truth) / scale, "kx", ms=8, label="adaptive control, final")
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    ax.set_xticks(np.arange(r))
    ax.set_xticklabels([f"beta{i + 1}" for i in range(r)])
    ax.set(
        ylabel="(estimate - true) / |true| (bars: 3 std)",
        title="Relative error of the base parameters (names in summary.json)",
    )
    ax.legend(fontsize=8)
    grid([ax])
    save(fig, out, tight=True)


def log_validation(robot, data, predictions: dict, quality: dict, validated_on: str, out: Path) -> None:
    """Measured against predicted torques on a log's validation samples, per joint: the URDF
    prior and each estimate, their R^2 in the legend."""
    import matplotlib.pyplot as plt

    n = robot.n
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.2 * n), sharex=True)
    axes = np.atleast_1d(axes)
    for j, ax in enumerate(axes):
        ax.plot(*envelope(data.t, data.tau[:, j]), "k", lw=1.5, label="measured")
        for name, tau in predictions.items():
            ax.plot(*envelope(data.t, tau[:, j]), "--", lw=1, label=f"{name} (R^2 {quality[name]['r2'][j]:.3f})")
        ax.set_ylabel(f"tau {robot.joint_names[j]} {joint_unit(robot, 'tau', j)}", fontsize=8)
        ax.legend(fontsize=7, ncol=len(predictions) + 1, loc="upper right")
    grid(axes)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Validation on {validated_on}: measured and predicted efforts")
    save(fig, out, tight=True)
