"""Benchmark: the overhead and the throughput of ``workbench sweep`` on the robust sweep, serially
and on a Dask LocalCluster of 1 and 2 (or ``--workers``) single-threaded processes.

The sweep is problems/sweep-robust-epsilon.toml cut to ``--epsilons`` boundary layers x the
``--payloads`` (12 runs of the 30 s stairway by default). Compiled code goes to a fresh cache
folder, as for a sweep of new values.

* **The simulation's own time** t_sim: the median time of a run of the serial sweep (its runs
  after the first: the loop built, the plan made, nothing built again; what one more
  simulation costs). Beside it, a run solved alone (``execute(read(...))`` in a warm process,
  which plans again) and the serial sweep's first run.
* **Overhead per simulation**: the sweep's wall time per run (its wall time, the cluster's
  start-up apart, times the workers, over the runs) minus t_sim, over t_sim. It holds what each
  worker does once (its first run: the plan, the loop loaded), Dask's cost per task, the
  journal; ``busy``: the workers' time inside runs over wall time x workers (1 - busy is what
  Dask and the journal take).
* **Throughput**: runs over the sweep's wall time.
* ``folded``: the serial sweep again with the loop's numbers folded in as constants (as before
  :mod:`workbench.controllers.parameters`): each run builds and compiles a loop of its own.

Run from the repository root::

    python bench/bench_sweep.py               # ~2 min on 2 idle cores; --epsilons 6 --payloads 0,4 --workers 1 2
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBLEM = ROOT / "workbench" / "problems" / "sweep-robust-epsilon.toml"


def sweep_times(out: Path, sets: list[str], cluster: str | None, workers: int | None) -> dict:
    """The wall time of the runs [s] (the cluster's start-up apart), the runs' times [s] in
    their order, the start-up [s]."""
    from workbench.sweep import read_journal, sweep

    t0 = time.perf_counter()
    summary = sweep(
        PROBLEM, out, sets=sets, cluster=cluster, workers=workers, force=True, plots=False, progress=lambda m: None
    )
    info = summary["sweep"]
    assert info["ok"] == info["runs"], info
    times = [r["time_s"] for r in sorted(read_journal(out).values(), key=lambda r: r["index"])]
    return {
        "wall": info["elapsed_s"],
        "times": times,
        "n": info["runs"],
        "startup": time.perf_counter() - t0 - info["elapsed_s"],
    }


def own_times(sets: list[str]) -> tuple[float, list[float]]:
    """(the first run's time, after the imports a worker makes as it starts; each run's time
    solved alone in this process, once a run has warmed it)."""
    from workbench.problem import resolve_problem
    from workbench.solve import execute, read
    from workbench.sweep import read_sweep, runs_of, warm_up

    warm_up()
    resolved = resolve_problem(PROBLEM)
    runs = runs_of(read_sweep(resolved, sets), resolved)
    t0 = time.perf_counter()
    execute(read(resolved, overrides=runs[0].overrides))  # the first: the loop built (compiled) and loaded
    first = time.perf_counter() - t0
    out = []
    for run in runs:
        t0 = time.perf_counter()
        execute(read(resolved, overrides=run.overrides))
        out.append(time.perf_counter() - t0)
    return first, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epsilons", type=int, default=6, help="boundary layers from 1e-3 to 100 (x 2 payloads)")
    parser.add_argument("--payloads", default="0,4", help="payload masses [kg]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local cluster sizes")
    parser.add_argument("--no-folded", action="store_true", help="skip the serial sweep with the numbers folded in")
    args = parser.parse_args()
    sets = [f"control.epsilon=logrange(0.001, 100, {args.epsilons})", f"control.plant.payload.mass={args.payloads}"]
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WORKBENCH_CACHE"] = str(Path(tmp) / "cache")  # a fresh cache, inherited by the workers
        first, own = own_times(sets)
        rows = [("serial", 1, sweep_times(Path(tmp) / "serial", sets, "none", None))]
        t_sim = statistics.median(rows[0][2]["times"][1:])
        print(f"the simulation's own time t_sim (median run of the serial sweep, its first apart): {t_sim:.3f} s")
        print(f"the serial sweep's first run (plans, finds the loop compiled): {rows[0][2]['times'][0]:.3f} s")
        print(f"a run solved alone in a warm process (plans again): {statistics.median(own):.3f} s")
        print(f"the first run solved alone (its loop compiled into the fresh cache): {first:.3f} s")
        if not args.no_folded:
            import workbench.stages.runs as runs_module

            simulate = runs_module.simulate
            runs_module.simulate = functools.partial(simulate, parametric=False)
            try:
                rows.append(("folded", 1, sweep_times(Path(tmp) / "folded", sets, "none", None)))
            finally:
                runs_module.simulate = simulate
        for w in args.workers:
            rows.append((f"{w} worker{'s' if w > 1 else ''}", w, sweep_times(Path(tmp) / f"w{w}", sets, None, w)))
        serial_rate = rows[0][2]["n"] / rows[0][2]["wall"]
        print(
            f"{'engine':>10} {'runs':>5} {'wall s':>7} {'sims/s':>7} {'speedup':>8} {'per run s':>10} {'overhead':>9}"
            f" {'busy':>6} {'run s':>6} {'start-up s':>10}"
        )
        for name, w, r in rows:
            per_run = r["wall"] * w / r["n"]  # worker-seconds per run
            rate = r["n"] / r["wall"]
            print(
                f"{name:>10} {r['n']:>5} {r['wall']:>7.2f} {rate:>7.3f} {rate / serial_rate:>8.2f} {per_run:>10.3f}"
                f" {(per_run - t_sim) / t_sim:>9.1%} {sum(r['times']) / (r['wall'] * w):>6.1%}"
                f" {statistics.median(r['times']):>6.3f} {r['startup']:>10.1f}"
            )
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
