"""The README's MPC picture (docs/mpc-torque-limits.png): mpc-torque-limits solved with each
torque resolver (closed form, one-step QP, MPC), its position error and joint 1's torque
from each run's sim.csv. Run from the repository: .venv/bin/python docs/mpc_figure.py"""

from __future__ import annotations

import csv
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from workbench.solve import solve  # noqa: E402

RUNS = {"closed_form": "closed form (clipped by the plant)", "qp": "one-step QP", "mpc": "MPC, H = 20 x 8 ms"}


def columns(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    text = (HERE.parent / "problems" / "mpc-torque-limits.toml").read_text()
    logs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for resolver in RUNS:
            path = Path(tmp) / f"{resolver}.toml"
            body = re.sub(r'^resolver = "mpc"$', f'resolver = "{resolver}"', text, flags=re.M)
            if resolver != "mpc":  # the [control.mpc] table goes with the MPC
                body = re.sub(r"^\[control\.mpc\]\n(?:[^\[\n][^\n]*\n|\n)*", "", body, flags=re.M)
            path.write_text(body)
            solve(path, Path(tmp) / resolver, progress=lambda m: None, plots=False)
            logs[resolver] = columns(Path(tmp) / resolver / "sim.csv")
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for (resolver, label), color in zip(RUNS.items(), ("C7", "C0", "C3"), strict=True):
        c = logs[resolver]
        e = np.sqrt((c["x_ref"] - c["x"]) ** 2 + (c["y_ref"] - c["y"]) ** 2 + (c["z_ref"] - c["z"]) ** 2)
        rms = np.sqrt(np.mean(e**2))
        axes[0].plot(c["t"], e * 1e3, color=color, lw=1.1, label=f"{label}: rms {rms * 1e3:.2f} mm")
        axes[1].plot(c["t"], c["tau1"], color=color, lw=1.1, label=label)
    for sign in (-1, 1):
        axes[1].axhline(sign * 45.0, color="k", ls=":", lw=0.9)
    axes[0].set_ylabel("|p_d - p| [mm]")
    axes[1].set_ylabel("applied tau_1 [N m] (dotted: 45 N m)")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("mpc-torque-limits: the SCARA's fast leg saturates joint 1")
    fig.tight_layout()
    fig.savefig(HERE / "mpc-torque-limits.png", dpi=90)
    print(f"wrote {HERE / 'mpc-torque-limits.png'}")


if __name__ == "__main__":
    main()
