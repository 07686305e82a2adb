"""The plots of a sweep: each metric over one axis, a heat map per metric over two axes of a
grid, and the Pareto front of the first two metrics (matplotlib, imported here only)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from .plots import save

FAILED_COLOR = "#bbbbbb"


def _name(metric: str) -> str:
    return re.sub(r"[^\w.-]+", "_", metric)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _spans_decades(values) -> bool:
    """Positive numbers over about one and a half decades or more: drawn on a log scale."""
    v = [x for x in values if isinstance(x, (int, float)) and math.isfinite(x)]
    return bool(v) and min(v) > 0 and max(v) / min(v) >= 30


def _value(r: dict, metric: str) -> float:
    """A row's metric, NaN where the run has none (not drawn)."""
    v = r["metrics"].get(metric)
    return float("nan") if v is None else v


def _label(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def draw(out: Path, rows: list[dict], spec, info: dict) -> list[str]:
    """Write the sweep's plots into ``out``; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    axes = [a for a in spec.axes if len(a.values) > 1]
    files = []
    if len(axes) >= 1:
        files.append(_over_axis(out, rows, spec, axes))
    if spec.mode == "grid" and len(axes) == 2:
        files += [_heat_map(out, rows, spec, axes, m) for m in spec.metrics]
    if len(spec.metrics) >= 2 and "pareto" in info:
        files.append(_pareto(out, rows, spec, info["pareto"]["runs"]))
    return files


def _over_axis(out: Path, rows: list[dict], spec, axes) -> str:
    """Each metric over the first axis, a line per value of the second (ok runs only)."""
    import matplotlib.pyplot as plt

    x_axis = axes[0]
    group = axes[1] if len(axes) > 1 and spec.mode == "grid" else None
    n = len(spec.metrics)
    fig, subplots = plt.subplots(n, 1, figsize=(7, 2.6 * n + 0.6), squeeze=False, sharex=True)
    numeric = _numeric(x_axis.values)
    ticks = list(x_axis.values)
    for ax, metric in zip(subplots[:, 0], spec.metrics):  # noqa: B905
        for g in group.values if group else [None]:
            pts = [
                (r["overrides"][x_axis.key], _value(r, metric))
                for r in rows
                if r["status"] == "ok" and (g is None or r["overrides"][group.key] == g)
            ]
            if not pts:
                continue
            xs = [p[0] if numeric else ticks.index(p[0]) for p in pts]
            ax.plot(xs, [p[1] for p in pts], "o-", ms=3, label=None if g is None else f"{group.key} = {_label(g)}")
        bad = [r["overrides"][x_axis.key] for r in rows if r["status"] != "ok"]
        if bad:
            ax.plot(
                bad if numeric else [ticks.index(b) for b in bad],
                [ax.get_ylim()[0]] * len(bad),
                "x",
                color="red",
                label="failed or diverged",
            )
        ax.set_ylabel(metric, fontsize=8)
        values = [_value(r, metric) for r in rows if r["status"] == "ok"]
        if _spans_decades(values):
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if group or bad:
            ax.legend(fontsize=7)
    ax = subplots[-1, 0]
    if numeric and _spans_decades(x_axis.values):
        ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(range(len(ticks)), [_label(t) for t in ticks])
    ax.set_xlabel(x_axis.key)
    fig.suptitle(f"sweep over {x_axis.key}", fontsize=10)
    fig.tight_layout()
    save(fig, out / "sweep-metrics.png")
    return "sweep-metrics.png"


def _heat_map(out: Path, rows: list[dict], spec, axes, metric: str) -> str:
    """``metric`` over the grid of two axes: a cell per run, grey where it failed."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    a, b = axes
    grid = np.full((len(b.values), len(a.values)), np.nan)
    failed = np.zeros_like(grid, dtype=bool)
    for r in rows:
        i, j = b.values.index(r["overrides"][b.key]), a.values.index(r["overrides"][a.key])
        if r["status"] == "ok":
            grid[i, j] = _value(r, metric)
        else:
            failed[i, j] = True
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(a.values) + 1.6, 1.2 + 0.5 * len(b.values) + 0.6))
    finite = grid[np.isfinite(grid)]
    norm = LogNorm(finite.min(), finite.max()) if finite.size and _spans_decades(finite.tolist()) else None
    ax.set_facecolor(FAILED_COLOR)
    image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap="viridis", norm=norm)
    fig.colorbar(image, ax=ax, label=metric)
    if grid.size <= 120:
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                x = grid[i, j]
                text = "failed" if failed[i, j] else (f"{x:.3g}" if np.isfinite(x) else "")
                bright = failed[i, j] or (np.isfinite(x) and image.norm(x) > 0.6)  # viridis is light at the top
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="black" if bright else "white")
    ax.set_xticks(range(len(a.values)), [_label(v) for v in a.values], fontsize=8)
    ax.set_yticks(range(len(b.values)), [_label(v) for v in b.values], fontsize=8)
    ax.set_xlabel(a.key)
    ax.set_ylabel(b.key)
    ax.set_title(f"{metric} (grey: failed, diverged or none)", fontsize=9)
    fig.tight_layout()
    name = f"sweep-heatmap-{_name(metric)}.png"
    save(fig, out / name)
    return name


def _pareto(out: Path, rows: list[dict], spec, front: list[dict]) -> str:
    """Every ok run on the first two metrics, the Pareto front joined and labelled."""
    import matplotlib.pyplot as plt

    m1, m2 = spec.metrics[:2]
    ok = [r for r in rows if r["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    ax.plot([_value(r, m1) for r in ok], [_value(r, m2) for r in ok], "o", ms=4, alpha=0.5, label="runs")
    ax.plot([p[m1] for p in front], [p[m2] for p in front], "o-", color="C3", ms=5, label="Pareto front")
    for p in front[:12]:
        text = ", ".join(_label(v) for v in p["overrides"].values())
        ax.annotate(text, (p[m1], p[m2]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    if _spans_decades([_value(r, m1) for r in ok]):
        ax.set_xscale("log")
    if _spans_decades([_value(r, m2) for r in ok]):
        ax.set_yscale("log")
    ax.set_xlabel(m1 + (" (maximised)" if m1 in spec.maximize else ""))
    ax.set_ylabel(m2 + (" (maximised)" if m2 in spec.maximize else ""))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Pareto front (labels: " + ", ".join(a.key for a in spec.axes) + ")", fontsize=8)
    fig.tight_layout()
    save(fig, out / "sweep-pareto.png")
    return "sweep-pareto.png"
