"""Benchmark: the throughput of ``workbench sweep`` on the robust sweep, serially and on a Dask
LocalCluster of 1 and 2 (or ``--workers``) single-threaded processes.

The sweep is problems/sweep-robust-epsilon.toml cut to ``--epsilons`` boundary layers x the
payloads 0 and 4 kg (12 runs of the 30 s stairway by default, about 1.5 s each). For each engine
it reports the wall time of the runs (the cluster's start-up apart), the simulations per
second, the median run time (it grows where other processes share the cores), the parallel efficiency (the throughput over n times the serial one) and the overhead
per simulation: the wall time not spent inside a run, per run, against a run's time, and the
workers' busy share (their time inside runs over wall time x workers: Dask's own efficiency,
which other processes on the cores do not change the way they change the speedup). Each
worker's first run also builds the robot's CasADi Functions (about 1 s): that is counted, as a
sweep pays it.

Run from the repository root::

    python bench/bench_sweep.py               # ~1 min on 2 idle cores; --epsilons 6 --workers 1 2
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from workbench.sweep import sweep

ROOT = Path(__file__).resolve().parent.parent
PROBLEM = ROOT / "workbench" / "problems" / "sweep-robust-epsilon.toml"


def run(out: Path, sets: list[str], cluster: str | None, workers: int | None) -> tuple[float, float, int, float, float]:
    """(wall time of the runs [s], their summed time [s], runs, start-up [s], median run [s]) of one sweep."""
    t0 = time.perf_counter()
    summary = sweep(
        PROBLEM, out, sets=sets, cluster=cluster, workers=workers, force=True, plots=False, progress=lambda m: None
    )
    total = time.perf_counter() - t0
    info = summary["sweep"]
    from workbench.sweep import read_journal

    times = sorted(r["time_s"] for r in read_journal(out).values())
    assert info["ok"] == info["runs"], info
    return info["elapsed_s"], sum(times), info["runs"], total - info["elapsed_s"], times[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epsilons", type=int, default=6, help="boundary layers from 1e-3 to 100 (x 2 payloads)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local cluster sizes")
    args = parser.parse_args()
    sets = [f"control.epsilon=logrange(0.001, 100, {args.epsilons})", "control.plant.payload.mass=0,4"]
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        wall, busy, n, _, median = run(Path(tmp) / "serial", sets, "none", None)
        serial_rate = n / wall
        print(
            f"serial (--cluster none): {n} runs in {wall:.1f} s, {serial_rate:.3f} simulations/s, run {busy / n:.2f} s"
        )
        print(
            f"{'workers':>8} {'wall s':>8} {'sims/s':>8} {'speedup':>8} {'efficiency':>10} {'overhead/sim':>13} {'start-up s':>10} {'run s':>6} {'busy':>6}"
        )
        for w in args.workers:
            wall, busy, n, startup, median = run(Path(tmp) / f"w{w}", sets, None, w)
            rate = n / wall
            overhead = max(0.0, wall * w - busy) / n  # worker-seconds not spent in a run, per run
            print(
                f"{w:>8} {wall:>8.1f} {rate:>8.3f} {rate / serial_rate:>8.2f} {rate / (w * serial_rate):>10.1%}"
                f" {overhead / (busy / n):>13.1%} {startup:>10.1f} {median:>6.2f} {busy / (wall * w):>6.1%}"
            )
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
