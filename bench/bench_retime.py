"""Benchmark: the time-optimal plans of problems/stairway.toml and problems/ur5-pose.toml, the trapezoid
NLP's derivatives through the segments' windows (workbench's default) vs CasADi's AD of the whole NLP
(how IPOPT got them before), in one run.

For each problem it reads the plan stage of the shipped file and

1. runs the whole plan stage (``execute`` of the plan alone: sampling, the joint motion, the
   trapezoid NLP, TOPP-RA, Ruckig, limit checks), ``derivatives = "ad"`` and ``"windows"`` in
   turn, best of ``--repeats`` wall times (and CPU times, steadier on a busy machine), after one
   untimed run of each (which imports TOPP-RA and matplotlib), and checks that both timings
   agree: the sum of the durations to 1e-6 relative, every duration to 1e-6 s, the same IPOPT
   status and the same worst limit ratio;
2. solves the NLP once more each way (``build_trapezoid_nlp`` and ``Opti.solve``) and prints
   IPOPT's accounting: iterations, the building of the NLP, and the calls and seconds of the
   constraints, their Jacobian and the Lagrangian's Hessian (the closed form's; the UR5's
   implicit IK runs L-BFGS, so it has none), and what IPOPT itself took.

The stairway runs the closed-form IK of the SCARA (exact Hessian); ur5-pose holds the UR5's joints
on the path by equalities (an implicit IK, L-BFGS). Ratios are before / after.

Run from the repository root (ur5-pose needs the ``arms`` extra: example-robot-data)::

    pip install -e .[arms]
    python bench/bench_retime.py [--repeats 3] [--problems stairway ur5-pose]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path as FsPath

import numpy as np
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.ocp.joints import task_to_joints
from workbench.ocp.retime import build_trapezoid_nlp
from workbench.solve import execute, read

PROBLEMS = FsPath(__file__).resolve().parent.parent / "problems"
MODES = ("ad", "windows")  # before, after


def plan_job(name: str, derivatives: str):
    """The shipped problem ``name`` with its plan stage alone, the NLP's derivatives by ``derivatives``."""
    job = read(PROBLEMS / f"{name}.toml")
    spec = job.specs["plan"]
    spec = replace(spec, time_optimal=replace(spec.time_optimal, derivatives=derivatives))
    return replace(job, specs={"plan": spec})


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
    )
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    nlp.opti.solve()
    solve = time.perf_counter() - t0
    stats = nlp.opti.stats()
    calls = {k: (stats.get(f"n_call_nlp_{k}", 0), stats.get(f"t_wall_nlp_{k}", 0.0)) for k in ("g", "jac_g", "hess_l")}
    evaluations = sum(stats[k] for k in stats if k.startswith("t_wall_nlp"))
    return {
        "build": build,
        "solve": solve,
        "iterations": stats["iter_count"],
        "calls": calls,
        "ipopt": solve - evaluations,
    }


def row(label: str, before: float, after: float, note: str = "") -> None:
    print(f"  {label:<32}{before:>10.3f}{after:>10.3f}{before / after:>8.2f}  {note}".rstrip())


def main() -> None:
    """Time the plan stages both ways and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="best of this many plan stages each way")
    ap.add_argument("--problems", nargs="+", default=["stairway", "ur5-pose"], help="shipped problems to time")
    args = ap.parse_args()
    print(f"versions: workbench {version('workbench')}, casadi {version('casadi')}; best of {args.repeats}")

    summary = []
    for name in args.problems:
        jobs = {mode: plan_job(name, mode) for mode in MODES}
        for mode in MODES:  # warm-up: imports, the robot's own Functions
            execute(jobs[mode])
        runs, cpu, nlp = {m: [] for m in MODES}, {m: [] for m in MODES}, {}
        for _ in range(args.repeats):  # in turn, so that a change in the machine's load hits both
            for mode in MODES:
                c0 = time.process_time()
                wall, _, result = best_of(1, lambda job=jobs[mode]: execute(job))
                runs[mode].append(wall)
                cpu[mode].append(time.process_time() - c0)
                nlp[mode] = result.summary["plan"]["time_optimal"]["methods"]["trapezoid"]
        best = {m: min(runs[m]) for m in MODES}
        before, after = nlp["ad"], nlp["windows"]
        rel = abs(after["duration_s"] - before["duration_s"]) / before["duration_s"]
        dT = float(np.max(np.abs(np.subtract(after["durations_s"], before["durations_s"]))))
        dw = abs(after["worst_ratio"] - before["worst_ratio"])
        if rel > 1e-6 or dT > 1e-6 or dw > 1e-6 or after["status"] != before["status"]:
            raise SystemExit(f"{name}: the two ways found different timings: {before} vs {after}")
        path = jobs["ad"].specs["plan"].path
        print(
            f"\n{name}: {jobs['ad'].robot.name}, {len(path.segments)} segments, {after['samples']} constraint samples"
        )
        print(
            f"  optimum: sum of durations {before['duration_s']:.10f} s (ad), {after['duration_s']:.10f} s (windows): "
            f"relative difference {rel:.1e}, largest duration difference {dT:.1e} s; worst limit ratio "
            f"{after['worst_ratio']:.6f} / {before['worst_ratio']:.6f}; {after['status']}"
        )
        print("  plan stage runs [s]: " + "; ".join(f"{m} " + ", ".join(f"{t:.3f}" for t in runs[m]) for m in MODES))
        print(f"  {'seconds':<32}{'ad':>10}{'windows':>10}{'ratio':>8}")
        row("plan stage (best)", best["ad"], best["windows"])
        row("  its CPU time (best)", min(cpu["ad"]), min(cpu["windows"]))
        row("  NLP solve (its last run)", before["solve_s"], after["solve_s"])
        acc = {mode: accounting(jobs[mode]) for mode in MODES}
        print(
            f"  one more solve each way, IPOPT's accounting ({acc['ad']['iterations']}, {acc['windows']['iterations']} iterations)"
        )
        row("  build the NLP", acc["ad"]["build"], acc["windows"]["build"])
        for key, label in (("g", "constraints"), ("jac_g", "constraint Jacobian"), ("hess_l", "Lagrangian's Hessian")):
            (n0, s0), (n1, s1) = acc["ad"]["calls"][key], acc["windows"]["calls"][key]
            if n0 and n1:
                row(f"  {label}", s0, s1, f"{n0}, {n1} calls: {1e3 * s0 / n0:.1f}, {1e3 * s1 / n1:.1f} ms a call")
        row("  IPOPT itself (and set-up)", acc["ad"]["ipopt"], acc["windows"]["ipopt"])
        row("  solve", acc["ad"]["solve"], acc["windows"]["solve"])
        summary.append((name, best["ad"], best["windows"]))

    print("\nplan stage, best [s]: " + "; ".join(f"{n} {a:.3f} -> {w:.3f} ({a / w:.2f}x)" for n, a, w in summary))


if __name__ == "__main__":
    main()
