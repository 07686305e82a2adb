"""Benchmark: the time-optimal plans of problems/stairway.toml and problems/ur5-pose.toml, the trapezoid
NLP's derivatives three ways in one run: CasADi's AD of the whole NLP, the samples' derivatives chained
through the sigmas interpreted (``compiled = false``), and the same with the robot's and the
trapezoid's parts compiled (workbench's default), from a fresh compile cache and from a warm one.

For each problem it reads the plan stage of the shipped file and

1. runs the whole plan stage (``execute`` of the plan alone: sampling, the joint motion, the
   trapezoid NLP, TOPP-RA, Ruckig, limit checks) once with the compiled default and an empty
   cache folder (``XDG_CACHE_HOME`` a new temporary folder: what a fresh clone pays, gcc
   included: its CPU time is the compiler's children's too);
2. then ``ad``, ``interpreted`` and ``compiled`` (warm cache) in turn, best of ``--repeats`` wall
   times (and CPU times, steadier on a busy machine), after one untimed run of each (which
   imports TOPP-RA and matplotlib), and checks that the three agree: the sum of the durations to
   1e-6 relative, every duration to 1e-6 s, the same IPOPT status and the same worst limit ratio;
   and prints the NLP's optimum against TOPP-RA's;
3. solves the NLP once more each way (``build_trapezoid_nlp`` and ``Opti.solve``) and prints
   IPOPT's accounting: iterations, the building of the NLP, and the calls and seconds of the
   constraints, their Jacobian and the Lagrangian's Hessian (the closed form's; the UR5's
   implicit IK runs L-BFGS, so it has none), and what IPOPT itself took.

The stairway runs the closed-form IK of the SCARA (exact Hessian); ur5-pose holds the UR5's joints
on the path by equalities (an implicit IK, L-BFGS). Ratios are ad / compiled and interpreted /
compiled.

Run from the repository root (ur5-pose needs the ``arms`` extra: example-robot-data)::

    pip install -e .[arms]
    python bench/bench_retime.py [--repeats 3] [--problems stairway ur5-pose]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path as FsPath

import numpy as np
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.ocp import retime
from workbench.ocp.joints import task_to_joints
from workbench.ocp.retime import build_trapezoid_nlp
from workbench.solve import execute, read

PROBLEMS = FsPath(__file__).resolve().parent.parent / "problems"
MODES = {"ad": ("ad", False), "interpreted": ("windows", False), "compiled": ("windows", True)}


def plan_job(name: str, mode: str):
    """The shipped problem ``name`` with its plan stage alone, the NLP's derivatives as ``mode`` has them
    ("before": the default of an earlier source tree, see ``--before``)."""
    job = read(PROBLEMS / f"{name}.toml")
    spec = job.specs["plan"]
    if mode != "before":
        derivatives, compiled = MODES[mode]
        spec = replace(spec, time_optimal=replace(spec.time_optimal, derivatives=derivatives, compiled=compiled))
    return replace(job, specs={"plan": spec})


def before_child(name: str, repeats: int) -> None:
    """In a process whose ``workbench`` is an earlier tree's: its default plan stage of ``name``, best of
    ``repeats`` after one untimed run, and one more NLP solve, as one JSON line."""
    job = plan_job(name, "before")
    execute(job)
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        result = execute(job)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    nlp = result.summary["plan"]["time_optimal"]["methods"]["trapezoid"]
    acc = accounting(job)
    print(
        json.dumps(
            {"wall": min(walls), "cpu": min(cpus), "solve_s": nlp["solve_s"], "duration_s": nlp["duration_s"]} | acc
        )
    )


def run_before(tree: str, name: str, repeats: int) -> dict:
    """:func:`before_child` of ``name`` with ``tree``'s ``workbench`` (first on PYTHONPATH)."""
    env = os.environ | {"PYTHONPATH": tree}
    out = subprocess.run(
        [sys.executable, __file__, "--child-before", name, "--repeats", str(repeats)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def cpu_with_children() -> float:
    """CPU seconds of this process and of its finished children (gcc)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def accounting(job) -> dict:
    """One more solve of the job's trapezoid NLP, with IPOPT's own timings."""
    spec, robot = job.specs["plan"], job.robot
    path, to = spec.path, spec.time_optimal
    analytic = robot.analytic_ik is not None
    joints = task_to_joints(robot, path, path.sample(spec.rate), spec.elbow, spec.limits, ik=spec.ik)

    def q_guess(t: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t, joints.t, joints.q[:, j]) for j in range(robot.n)])

    t0 = time.perf_counter()
    nlp = build_trapezoid_nlp(
        robot,
        path,
        (lambda p, phi: spec.ik.expression(p, phi, spec.elbow)) if analytic else None,
        spec.limits,
        to.samples_per_phase,
        to.optimize_phases,
        to.margin,
        {"max_iter": to.max_iter},
        space=None if analytic else spec.ik.space,
        q_guess=q_guess,
        derivatives=to.derivatives,
        **({"compiled": to.compiled} if hasattr(to, "compiled") else {}),
    )
    build = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    nlp.opti.solve()
    solve, solve_cpu = time.perf_counter() - t0, time.process_time() - c0
    stats = nlp.opti.stats()
    calls = {k: (stats.get(f"n_call_nlp_{k}", 0), stats.get(f"t_wall_nlp_{k}", 0.0)) for k in ("g", "jac_g", "hess_l")}
    evaluations = sum(stats[k] for k in stats if k.startswith("t_wall_nlp"))
    return {
        "build": build,
        "solve": solve,
        "solve_cpu": solve_cpu,
        "iterations": stats["iter_count"],
        "calls": calls,
        "ipopt": solve - evaluations,
    }


def row(label: str, values: list[float], note: str = "") -> None:
    ad, interpreted, compiled = values
    print(
        f"  {label:<30}{ad:>9.3f}{interpreted:>13.3f}{compiled:>10.3f}"
        f"{ad / compiled:>8.2f}{interpreted / compiled:>8.2f}  {note}".rstrip()
    )


def main() -> None:
    """Time the plan stages three ways and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="best of this many plan stages each way")
    ap.add_argument("--problems", nargs="+", default=["stairway", "ur5-pose"], help="shipped problems to time")
    ap.add_argument(
        "--before", help="an earlier source tree (git archive of a commit) whose default is timed first, as before"
    )
    ap.add_argument("--child-before", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_before:
        before_child(args.child_before, args.repeats)
        return
    print(f"versions: workbench {version('workbench')}, casadi {version('casadi')}; best of {args.repeats}")
    os.environ.pop("WORKBENCH_CACHE", None)

    summary = []
    for name in args.problems:
        jobs = {mode: plan_job(name, mode) for mode in MODES}
        before = run_before(args.before, name, args.repeats) if args.before else None
        # 1. a fresh cache: the compiled default pays its compiles (the robot's, the trapezoid's)
        os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="bench-retime-cache-")
        retime.trapezoid_samples.cache_clear()
        c0, t0 = cpu_with_children(), time.perf_counter()
        result = execute(jobs["compiled"])
        cold = (time.perf_counter() - t0, cpu_with_children() - c0)
        cold_nlp = result.summary["plan"]["time_optimal"]["methods"]["trapezoid"]["solve_s"]
        # 2. warm: the three in turn
        for mode in MODES:  # warm-up: imports, the robot's own Functions
            execute(jobs[mode])
        runs, cpu, nlp = {m: [] for m in MODES}, {m: [] for m in MODES}, {}
        for _ in range(args.repeats):  # in turn, so that a change in the machine's load hits all
            for mode in MODES:
                c0 = time.process_time()
                wall, _, result = best_of(1, lambda job=jobs[mode]: execute(job))
                runs[mode].append(wall)
                cpu[mode].append(time.process_time() - c0)
                nlp[mode] = result.summary["plan"]["time_optimal"]["methods"]
        first = nlp["ad"]["trapezoid"]
        for mode in MODES:
            other = nlp[mode]["trapezoid"]
            rel = abs(other["duration_s"] - first["duration_s"]) / first["duration_s"]
            dT = float(np.max(np.abs(np.subtract(other["durations_s"], first["durations_s"]))))
            dw = abs(other["worst_ratio"] - first["worst_ratio"])
            if rel > 1e-6 or dT > 1e-6 or dw > 1e-6 or other["status"] != first["status"]:
                raise SystemExit(f"{name}: ad and {mode} found different timings: {first} vs {other}")
        after, toppra = nlp["compiled"]["trapezoid"], nlp["compiled"]["toppra"]
        path = jobs["ad"].specs["plan"].path
        print(
            f"\n{name}: {jobs['ad'].robot.name}, {len(path.segments)} segments, {after['samples']} constraint samples"
        )
        print(
            f"  optimum: sum of durations {first['duration_s']:.10f} s (ad), {after['duration_s']:.10f} s (compiled); "
            f"worst limit ratio {after['worst_ratio']:.6f}; {after['status']}; TOPP-RA {toppra['duration_s']:.4f} s: "
            f"the NLP {100 * (after['duration_s'] / toppra['duration_s'] - 1):+.1f} %"
        )
        print(
            f"  fresh cache (compiled, gcc included): plan stage {cold[0]:.3f} s wall, {cold[1]:.3f} s CPU; "
            f"its NLP solve {cold_nlp:.3f} s"
        )
        print("  plan stage runs [s]: " + "; ".join(f"{m} " + ", ".join(f"{t:.3f}" for t in runs[m]) for m in MODES))
        print(f"  {'seconds':<30}{'ad':>9}{'interpreted':>13}{'compiled':>10}{'ad/c':>8}{'int/c':>8}")
        best = {m: min(runs[m]) for m in MODES}
        row("plan stage (best)", [best[m] for m in MODES])
        row("  its CPU time (best)", [min(cpu[m]) for m in MODES])
        row("  NLP solve (its last run)", [nlp[m]["trapezoid"]["solve_s"] for m in MODES])
        acc = {mode: accounting(jobs[mode]) for mode in MODES}
        print(
            "  one more solve each way, IPOPT's accounting ("
            + ", ".join(str(acc[m]["iterations"]) for m in MODES)
            + " iterations)"
        )
        row("  build the NLP", [acc[m]["build"] for m in MODES])
        for key, label in (("g", "constraints"), ("jac_g", "constraint Jacobian"), ("hess_l", "Lagrangian's Hessian")):
            counts = [acc[m]["calls"][key] for m in MODES]
            if all(n for n, _ in counts):
                per = ", ".join(f"{1e3 * s / n:.1f}" for n, s in counts)
                row(
                    f"  {label}",
                    [s for _, s in counts],
                    f"{'/'.join(str(n) for n, _ in counts)} calls: {per} ms a call",
                )
        row("  IPOPT itself (and set-up)", [acc[m]["ipopt"] for m in MODES])
        row("  solve", [acc[m]["solve"] for m in MODES])
        row("  its CPU time", [acc[m]["solve_cpu"] for m in MODES])
        if before:
            c = acc["compiled"]
            print(
                f"  before ({args.before}, its default, in a process of its own just before): plan stage "
                f"{before['wall']:.3f} s (CPU {before['cpu']:.3f}), its NLP solve {before['solve_s']:.3f} s; one more: "
                f"build {before['build']:.3f} + solve {before['solve']:.3f} s (CPU {before['solve_cpu']:.3f}), "
                f"{before['iterations']} iterations, optimum {before['duration_s']:.10f} s\n"
                f"  before / compiled: plan stage {before['wall'] / best['compiled']:.2f}x (CPU "
                f"{before['cpu'] / min(cpu['compiled']):.2f}x), NLP solve {before['solve'] / c['solve']:.2f}x "
                f"(CPU {before['solve_cpu'] / c['solve_cpu']:.2f}x), build + solve "
                f"{(before['build'] + before['solve']) / (c['build'] + c['solve']):.2f}x"
            )
        summary.append((name, best, cold, nlp["compiled"]["trapezoid"]["solve_s"], acc["compiled"]))

    print("\nplan stage, best [s]:")
    for name, best, cold, solve, acc in summary:
        print(
            f"  {name}: ad {best['ad']:.3f}, interpreted {best['interpreted']:.3f}, compiled {best['compiled']:.3f} "
            f"(fresh cache {cold[0]:.3f}); the compiled NLP: build {acc['build']:.3f} + solve {solve:.3f} "
            f"(accounting run: {acc['solve']:.3f}, CPU {acc['solve_cpu']:.3f})"
        )


if __name__ == "__main__":
    main()
