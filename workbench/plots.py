"""Plot helpers shared by the stages (matplotlib is imported only when a figure is drawn)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def thin(n: int, points: int = 4000) -> slice:
    """Every k-th sample, so that a line has about ``points`` vertices (drawing 30,000 is slow).
    A stride drops what lies between its samples: for paths (x against y); a time series
    is decimated by :func:`envelope`, which keeps its extremes."""
    return slice(None, None, max(1, n // points))


COLUMNS = 2400  # two runs per pixel column of the widest time axis (11 in at 110 dpi): with one, a
# chattering band showed white columns where two runs' extremes met at the same side


def envelope(t: np.ndarray, y: np.ndarray, columns: int = COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """A time series (t (N,), y (N,) or (N, m)) cut into ``columns`` runs of samples, each
    kept as its minimum and its maximum in their order (and the first and last samples): a
    line through them covers the pixels the full series does, a spike or a chattering band
    included, with about 2 ``columns`` vertices (Agg drawing 30,000 per line was most of a
    run's plotting). For (N, m) each column of y has its own instants: t comes back
    (2 columns + 2, m), to plot as ``ax.plot(t, y)``. Short series come back as they are."""
    t, y = np.asarray(t), np.asarray(y)
    N = t.size
    if N <= 2 * columns + 2:
        return t, y
    Y = y.reshape(N, -1)
    k = -(-N // columns)  # samples per run
    runs = -(-N // k)
    padded = np.concatenate([Y, np.repeat(Y[-1:], runs * k - N, axis=0)]).reshape(runs, k, -1)
    lo, hi = padded.argmin(axis=1), padded.argmax(axis=1)  # (runs, m)
    start = (np.arange(runs) * k)[:, None]
    pairs = np.stack([start + np.minimum(lo, hi), start + np.maximum(lo, hi)], axis=1).reshape(2 * runs, -1)
    ends = np.array([[0], [N - 1]]).repeat(Y.shape[1], axis=1)
    index = np.minimum(np.vstack([ends[:1], pairs, ends[1:]]), N - 1)  # a padded sample is the last one
    tt, yy = t[index], np.take_along_axis(Y, index, axis=0)
    return (tt[:, 0], yy[:, 0]) if y.ndim == 1 else (tt, yy)


def save(fig, path: Path, tight: bool = False, dpi: int = 110) -> None:
    """Write a figure as PNG and free it."""
    import matplotlib.pyplot as plt

    fig.set_dpi(dpi)  # lay out at the saving resolution: the text extents are then measured once
    if tight:
        margins(fig)
    # zlib's fastest level: PNG compression was 40 % of a figure's saving at the default 6,
    # and level 1 makes the file about 15 % larger, not slower to read
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def margins(fig) -> None:
    """Fixed margins in inches for grids of time plots: room for tick labels and a y label
    on the left, a suptitle on top, titles and x labels between rows. Half the time of
    ``tight_layout``, which lays out every tick label once more before the figure is drawn."""
    w, h = fig.get_size_inches()
    axes = fig.get_axes()
    titled = any(ax.get_title() for ax in axes)
    labelled = any(ax.get_xlabel() for ax in axes[:-2]) if len(axes) > 2 else False
    rows = max(1, len({round(ax.get_position().y0, 3) for ax in axes}))
    gap = (0.35 if titled else 0.15) + (0.3 if labelled else 0.0)  # inches between rows
    top = 0.55 if fig._suptitle is not None else 0.3
    per_row = max((h - top - 0.55 - gap * (rows - 1)) / rows, 0.5)
    fig.subplots_adjust(
        left=0.95 / w, right=1 - 0.2 / w, bottom=0.55 / h, top=1 - top / h, hspace=gap / per_row, wspace=1.1 / (w / 2)
    )


def grid(axes, xlabel: str | None = None) -> None:
    """A light grid on every axis (and an x label)."""
    for ax in getattr(axes, "flat", axes):
        ax.grid(alpha=0.3)
        if xlabel:
            ax.set_xlabel(xlabel)


def figure_ref(robot, figure: str) -> str:
    """`` (Fig. N)`` for a title where the robot is the report's SCARA, else nothing: a UR5's
    path is not the report's Fig. 4."""
    return f" ({figure})" if robot.info.get("report_robot") else ""


def equal_3d(ax, points: np.ndarray) -> None:
    """Axes of one scale in x, y and z, a cube around ``points`` (K, 3): shapes drawn true
    (matplotlib's ``set_aspect("equal")`` keeps the data box, so a flat set squeezes an axis)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3) * 1.05
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1, 1, 1))


UNITS = {
    "revolute": {"q": "rad", "dq": "rad/s", "ddq": "rad/s^2", "tau": "N m"},
    "prismatic": {"q": "m", "dq": "m/s", "ddq": "m/s^2", "tau": "N"},
}


def joint_unit(robot, quantity: str, j: int | None = None) -> str:
    """``[unit]`` of a joint quantity (q, dq, ddq, tau) of joint ``j``, or of all joints
    drawn on one axis (``[rad, m]`` for the SCARA's positions)."""
    kinds = robot.joint_kinds if j is None else (robot.joint_kinds[j],)
    units = dict.fromkeys(UNITS[k][quantity] for k in kinds)
    return "[" + ", ".join(units) + "]"
