"""All shipped problems from the command line (sweeps and tunes aside: they are bench_sweep's),
side by side in one run: one ``workbench solve NAME`` process after another, as a shell loop
runs them, against one ``workbench solve`` of them all (one process: the robot and its
compiled Functions found once, a shared plan computed once). Wall and CPU time (the
processes and their children: the forked plot drawer), with plots and with ``--no-plots``.

    python bench/bench_cli.py [--no-plots-too] [--problems NAME ...]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from workbench.cli import PROBLEMS

WORKBENCH = [sys.executable, "-m", "workbench.cli"]


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(commands: list[list[str]]) -> tuple[float, float]:
    """Wall and CPU time of running ``commands`` one after another (each must succeed)."""
    wall, cpu = time.perf_counter(), children_cpu()
    for command in commands:
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed: {done.stderr.strip().splitlines()[-1:]}")
    return time.perf_counter() - wall, children_cpu() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", help="shipped problems (default: all but sweeps and tunes)")
    ap.add_argument("--no-plots-too", action="store_true", help="time --no-plots as well")
    args = ap.parse_args()
    names = args.problems or sorted(
        p.stem for p in PROBLEMS.glob("*.toml") if not p.stem.startswith(("sweep-", "tune-"))
    )
    print(f"{len(names)} shipped problems")
    for flags in [[], ["--no-plots"]] if args.no_plots_too else [[]]:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            # warm the compile cache and the OS's file cache, so that both columns find them the same
            timed([[*WORKBENCH, "solve", *names, "--out", str(out / "warm"), "--no-plots"]])
            each = timed([[*WORKBENCH, "solve", n, "--out", str(out / "each" / n), *flags] for n in names])
            once = timed([[*WORKBENCH, "solve", *names, "--out", str(out / "once"), *flags]])
        label = " ".join(flags) or "with plots"
        print(
            f"{label:>12}: one process each {each[0]:6.1f} s wall, {each[1]:6.1f} s CPU | "
            f"one command {once[0]:6.1f} s wall, {once[1]:6.1f} s CPU | {each[0] / once[0]:.2f}x wall"
        )


if __name__ == "__main__":
    main()
