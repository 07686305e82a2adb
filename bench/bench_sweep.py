"""Benchmark: the overhead and the throughput of ``workbench sweep`` on the robust sweep, serially
and on a Dask LocalCluster of 1 and 2 (or ``--workers``) single-threaded processes, against
the hardware's own ceiling for that many processes.

The sweep is problems/sweep-robust-epsilon.toml cut to ``--epsilons`` boundary layers x the
``--payloads`` (100 runs of the 30 s stairway by default: enough that each worker's first run,
the plan and the loop loaded, weighs on the overhead as in a sweep of hundreds, not of a
dozen). Compiled code goes to a fresh cache folder, as for a sweep of new values.

* **The simulation's own time** t_sim: the median time of a run of the serial sweep (its runs
  after the first: the loop built, the plan made, nothing built again; what one more
  simulation costs). Beside it, a run solved alone (``execute(read(...))`` in a warm process,
  which plans again) and the serial sweep's first run.
* **The ceiling**: the same runs (``run_batch``, a run at a time, no Dask, no journal) in one
  plain OS process, then split among w processes at once (``multiprocessing``, spawned; each
  warmed by a run of its own first, then all start at a barrier; one clock,
  ``time.perf_counter``, CLOCK_MONOTONIC, shared by the processes): the speedup the machine
  gives w processes of this work (on a shared VM's vCPUs, less than w).
* **Efficiency**: a sweep's throughput over the serial sweep's, over w (the ideal) and over
  the ceiling's speedup.
* **Overhead per simulation**: the sweep's wall time (the cluster's start-up apart) times the
  workers, minus the runs x t_sim, over the runs x t_sim; split into (a) outside the runs:
  wall time x workers not inside a run (Dask's scheduling, the journal, a worker idle at the
  end), (b) the first runs: the w longest runs' excess over the sweep's median run (each
  worker's first: the plan, the loop loaded), (c) slower runs: the rest (the median run
  inside the workers against t_sim, and the spread).
* **Throughput**: runs over the sweep's wall time.
* **CPU a run**: the CPU seconds (psutil, user + system) of the workers and of this process
  (a local cluster's scheduler, nannies and client live here) from the runs' start to the
  last row, over the runs, against a run's CPU in the plain process: on a machine other
  sessions load, the wall-time ratios drift with their load, the CPU much less.
* ``before``: each cluster size first as before this change: each worker planning in its first
  run (no run in the main process while the cluster starts, nothing sent to the workers) and
  Dask's default intervals (``workbench.sweep.QUIET`` empty).
* ``--folded``: the serial sweep again with the loop's numbers folded in as constants (as before
  :mod:`workbench.controllers.parameters`): each run builds and compiles a loop of its own.

Run from the repository root::

    python bench/bench_sweep.py               # ~3 min on 2 idle cores (4-5 at load 4); --epsilons 6 --workers 1 2
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import multiprocessing
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBLEM = ROOT / "workbench" / "problems" / "sweep-robust-epsilon.toml"


def sweep_times(out: Path, sets: list[str], cluster: str | None, workers: int | None, before: bool = False) -> dict:
    """The wall time of the runs [s] (the cluster's start-up apart), the runs' times [s] in
    their order and how many (the run the main process makes while the cluster starts left
    out: it is not in the wall time), the start-up [s]. ``before``: as before the sweep's
    first run in the main process and sweep.QUIET: each worker plans (and loads the loop) in
    its first run, the local cluster keeps Dask's default intervals."""
    import workbench.sweep as sweep_module

    first_run, quiet = sweep_module._FirstRun, sweep_module.QUIET
    if before:
        sweep_module._FirstRun, sweep_module.QUIET = (lambda *args: None), {}
    marks = {}
    # CPU times from the runs' start (on a cluster as now: the main process's first run
    # recorded, its row left out as it is of the wall time) to the last row recorded
    start = " runs on " if before or cluster == "none" else "sweep "

    def progress(message: str) -> None:
        if start in message:
            marks.setdefault("start", cpu_times())
        if "start" in marks:
            marks["end"] = cpu_times()

    try:
        t0 = time.perf_counter()
        summary = sweep_module.sweep(
            PROBLEM, out, sets=sets, cluster=cluster, workers=workers, force=True, plots=False, progress=progress
        )
    finally:
        sweep_module._FirstRun, sweep_module.QUIET = first_run, quiet
    info = summary["sweep"]
    assert info["ok"] == info["runs"], info
    here = info.get("runs_while_starting", 0)  # the first (force: the runs all run, in their order)
    times = [r["time_s"] for r in sorted(sweep_module.read_journal(out).values(), key=lambda r: r["index"])][here:]
    return {
        "wall": info["elapsed_s"],
        "times": times,
        "n": info["runs"] - here,
        "startup": time.perf_counter() - t0 - info["elapsed_s"],
        "cpu": {k: marks["end"].get(k, 0.0) - marks["start"].get(k, 0.0) for k in marks["end"]},
    }


def cpu_times() -> dict[str, float]:
    """CPU seconds (user + system) of this process (with a local cluster's scheduler, nannies
    and client) and of its child processes (the workers)."""
    import psutil

    me = psutil.Process()
    out = {"main": sum(me.cpu_times()[:2]), "workers": 0.0}
    for child in me.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            out["workers"] += sum(child.cpu_times()[:2])
    return out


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
    for run in runs[:6]:
        t0 = time.perf_counter()
        execute(read(resolved, overrides=run.overrides))
        out.append(time.perf_counter() - t0)
    return first, out


def plain_runs(sets: list[str], share: list[int], barrier, results) -> None:
    """One plain process of the ceiling: warmed by a run, then (after ``barrier``) the runs
    ``share`` one at a time as the serial sweep runs them; puts (start, end, run times)."""
    from workbench.problem import resolve_problem
    from workbench.sweep import read_sweep, run_batch, runs_of, warm_up

    warm_up()
    resolved = resolve_problem(PROBLEM)
    spec = read_sweep(resolved, sets)
    runs = runs_of(spec, resolved)
    run_batch(resolved, spec.metrics, [(runs[share[0]].index, "warm", runs[share[0]].overrides)])
    barrier.wait()
    start, cpu, times = time.perf_counter(), time.process_time(), []
    for i in share:
        (row,) = run_batch(resolved, spec.metrics, [(runs[i].index, runs[i].id, runs[i].overrides)])
        assert row["status"] == "ok", row
        times.append(row["time_s"])
    results.put((start, time.perf_counter(), times, time.process_time() - cpu))


def ceiling(sets: list[str], n: int, processes: int) -> dict:
    """The n runs split among ``processes`` plain processes at once: their wall time [s]
    (the first start to the last end) and the runs' times."""
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(processes), ctx.Queue()
    shares = [list(range(n))[k::processes] for k in range(processes)]
    procs = [ctx.Process(target=plain_runs, args=(sets, s, barrier, results)) for s in shares]
    for p in procs:
        p.start()
    got = [results.get() for _ in procs]
    for p in procs:
        p.join()
    return {
        "wall": max(g[1] for g in got) - min(g[0] for g in got),
        "times": [t for g in got for t in g[2]],
        "n": n,
        "cpu": sum(g[3] for g in got),
    }


def split(r: dict, w: int, t_sim: float) -> tuple[float, float, float, float]:
    """The overhead per simulation over t_sim: its total and (a) outside the runs, (b) the
    first runs, (c) slower runs (see the module's docstring)."""
    ideal = r["n"] * t_sim
    inside = sum(r["times"])
    median = statistics.median(r["times"])
    first = sum(sorted((max(0.0, t - median) for t in r["times"]), reverse=True)[:w])
    total = r["wall"] * w - ideal
    outside = r["wall"] * w - inside
    return total / ideal, outside / ideal, first / ideal, (inside - ideal - first) / ideal


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epsilons", type=int, default=50, help="boundary layers from 1e-3 to 100 (x the payloads)")
    parser.add_argument("--payloads", default="0,4", help="payload masses [kg]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local cluster sizes")
    parser.add_argument("--folded", action="store_true", help="the serial sweep with the numbers folded in too")
    args = parser.parse_args()
    sets = [f"control.epsilon=logrange(0.001, 100, {args.epsilons})", f"control.plant.payload.mass={args.payloads}"]
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WORKBENCH_CACHE"] = str(Path(tmp) / "cache")  # a fresh cache, inherited by the workers
        first, own = own_times(sets)
        rows = [("serial", 1, sweep_times(Path(tmp) / "serial", sets, "none", None))]
        n = rows[0][2]["n"]
        t_sim = statistics.median(rows[0][2]["times"][1:])
        print(f"{n} runs; the simulation's own time t_sim (median run of the serial sweep): {t_sim:.3f} s")
        print(f"the serial sweep's first run (plans, finds the loop compiled): {rows[0][2]['times'][0]:.3f} s")
        print(f"a run solved alone in a warm process (plans again): {statistics.median(own):.3f} s")
        print(f"the first run solved alone (its loop compiled into the fresh cache): {first:.3f} s")
        if args.folded:
            import workbench.stages.runs as runs_module

            simulate = runs_module.simulate
            runs_module.simulate = functools.partial(simulate, parametric=False)
            try:
                rows.append(("folded", 1, sweep_times(Path(tmp) / "folded", sets, "none", None)))
            finally:
                runs_module.simulate = simulate
        ceilings = {1: ceiling(sets, n, 1)}
        for w in sorted(set(args.workers) - {1}):
            ceilings[w] = ceiling(sets, n, w)
        for w in args.workers:  # as before, then as now, one after the other
            rows.append((f"{w} before", w, sweep_times(Path(tmp) / f"b{w}", sets, None, w, before=True)))
            rows.append((f"{w} worker{'s' if w > 1 else ''}", w, sweep_times(Path(tmp) / f"w{w}", sets, None, w)))
        one = ceilings[1]["wall"]
        print("the ceiling (the same runs in plain processes at once, no Dask):")
        for w, c in ceilings.items():
            print(
                f"  {w} process{'es' if w > 1 else ''}: {c['wall']:.2f} s, {n / c['wall']:.3f} sims/s,"
                f" speedup {one / c['wall']:.2f} ({one / c['wall'] / w:.1%} of ideal), median run"
                f" {statistics.median(c['times']):.3f} s, {c['cpu'] / n * 1e3:.0f} ms CPU a run"
            )
        serial_rate = n / rows[0][2]["wall"]
        print("(a sweep on the cluster: its first run in the main process while the cluster starts, left out)")
        print(
            f"{'engine':>10} {'runs':>5} {'wall s':>7} {'sims/s':>7} {'speedup':>8} {'vs ideal':>8} {'vs ceil':>8}"
            f" {'overhead':>9} {'(a) out':>8} {'(b) 1st':>8} {'(c) slow':>8} {'run s':>6} {'start-up s':>10}"
        )
        for name, w, r in rows:
            rate = r["n"] / r["wall"]
            speedup = rate / serial_rate
            ceil = one / ceilings[w]["wall"] if w in ceilings else float("nan")
            total, a, b, c = split(r, w, t_sim)
            print(
                f"{name:>10} {r['n']:>5} {r['wall']:>7.2f} {rate:>7.3f} {speedup:>8.2f} {speedup / w:>8.1%}"
                f" {speedup / ceil:>8.1%} {total:>9.1%} {a:>8.1%} {b:>8.1%} {c:>8.1%}"
                f" {statistics.median(r['times']):>6.3f} {r['startup']:>10.1f}"
            )
        print(
            "CPU a run [ms] (user + system; what other sessions' load changes least): the workers'"
            " (this process's in a serial sweep), this process's (scheduler, nannies, client) and"
            " the total over the plain process's"
        )
        plain = ceilings[1]["cpu"] / n
        for name, w, r in rows:
            workers, main = r["cpu"].get("workers", 0.0) / r["n"], r["cpu"]["main"] / r["n"]
            if w == 1 and name == "serial":
                workers, main = main, 0.0
            print(
                f"{name:>10}  workers {workers * 1e3:6.1f}  main {main * 1e3:6.1f}"
                f"  total {(workers + main) / plain:7.1%} of a plain run's {plain * 1e3:.1f}"
            )
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
