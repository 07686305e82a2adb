"""Benchmark: planning the report's "stairway" path at 1 kHz, workbench vs roboticstoolbox-python.

On the shipped problem ``problems/stairway.toml`` (10 points, 9 segments, 30 s) it times

1. workbench: ``build_path`` (geometry + one symbolic trajectory) and ``Path.sample`` at
   1 kHz (30,001 instants of p, dp, ddp, R, omega, domega, phi, dphi, ddphi; the rates
   come from AD of the trajectory expression), best of ``--repeats``;
2. roboticstoolbox-python (rtb) on the same points and times: ``mstraj`` over the
   4-vector [x, y, z, phi] of the points (``tacc`` = mean acceleration time of the
   workbench segments) and a loop of ``ctraj`` between consecutive SE3 poses
   ``SE3(x, y, z) * SE3.Rz(phi)`` with one pose per 1 ms sample of each interval,
   separately and together, best of ``--rtb-repeats``;
3. the time-optimal retimings of the same path (trapezoid NLP, TOPP-RA, Ruckig) through
   ``retime_all``: duration, solver wall time and worst limit ratio of each (no peer).

The rtb calls plan something simpler (straight lines with blends, or straight lines
between poses) than the workbench path (lines, circles and splines with via-point
advances): the ratios compare the cost of producing a 1 kHz trajectory of this path.

Run from the repository root (needs the ``bench`` extra: roboticstoolbox-python, pin-pink)::

    pip install -e .[bench]
    python bench/bench_planner.py [--repeats 5] [--rtb-repeats 3]
"""

from __future__ import annotations

import argparse
import time
from importlib.metadata import version
from pathlib import Path as FsPath

import numpy as np
import roboticstoolbox as rtb
from roboticstoolbox.tools.trajectory import Trajectory
from spatialmath import SE3
from timing import best_of  # noqa: E402 (bench/ is on sys.path when a script runs)

from workbench.ocp.joints import task_to_joints
from workbench.ocp.planner import Path, PathPoint, SegmentSpec, build_path
from workbench.ocp.retime import retime_all
from workbench.problem import read_problem_file
from workbench.robots import load
from workbench.stages.plan import PlanStage
from workbench.trajectory import TaskTrajectory

PROBLEM = FsPath(__file__).resolve().parent.parent / "problems" / "stairway.toml"
RATE = 1000.0  # [Hz]
DT = 1.0 / RATE
N_SAMPLES = 30_001


# workbench ------------------------------------------------------------------------------


def wb_plan(points: list[PathPoint], segments: list[SegmentSpec]) -> tuple[Path, TaskTrajectory]:
    """Geometry + symbolic trajectory, then the 1 kHz samples with their rates."""
    path = build_path(points, segments)
    return path, path.sample(RATE)


# rtb ------------------------------------------------------------------------------------


def rtb_mstraj(via: np.ndarray, times: np.ndarray, tacc: float) -> Trajectory:
    """``mstraj`` through the [x, y, z, phi] rows of ``via`` with the given segment times."""
    return rtb.mstraj(via[1:], dt=DT, tacc=tacc, tsegment=np.diff(times), q0=via[0])


def rtb_ctraj(poses: list[SE3], counts: list[int]) -> list[SE3]:
    """``ctraj`` between consecutive poses, ``counts[k]`` poses on interval k."""
    return [rtb.ctraj(poses[k], poses[k + 1], counts[k]) for k in range(len(counts))]


def rtb_both(via: np.ndarray, times: np.ndarray, tacc: float, poses: list[SE3], counts: list[int]) -> tuple:
    """mstraj and the ctraj loop in one call."""
    return rtb_mstraj(via, times, tacc), rtb_ctraj(poses, counts)


# main -----------------------------------------------------------------------------------


def main() -> None:
    """Time the planners and the retimings and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="best of this many workbench plans")
    ap.add_argument("--rtb-repeats", type=int, default=3, help="best of this many rtb runs (1 if slow)")
    args = ap.parse_args()

    problem = read_problem_file(str(PROBLEM))
    robot = load("scara")
    spec = PlanStage().read(problem.tables["plan"], robot, problem)
    points = list(spec.path.points)
    segments = [s.spec for s in spec.path.segments]
    print(
        f"stairway: {len(points)} points, {len(segments)} segments, {spec.path.duration:g} s at {RATE:g} Hz; "
        f"versions: workbench {version('workbench')}, casadi {version('casadi')}, "
        f"roboticstoolbox {version('roboticstoolbox-python')}, spatialmath {version('spatialmath-python')}"
    )

    # 1. workbench
    wb_s, wb_all, (path, task) = best_of(args.repeats, lambda: wb_plan(points, segments))
    if task.t.size != N_SAMPLES:
        raise SystemExit(f"workbench sampled {task.t.size} instants, expected {N_SAMPLES}")
    print(
        f"workbench build_path + sample: {task.t.size:,} instants; runs [s]: " + ", ".join(f"{t:.4f}" for t in wb_all)
    )

    # 2. rtb on the same points and times
    times = np.array([p.t for p in points])
    via = np.array([[*p.p, p.angle] for p in points])
    tacc = float(np.mean([s.profile.t_accel for s in spec.path.segments]))
    poses = [SE3(*v[:3]) * SE3.Rz(v[3]) for v in via]
    counts = [int(round(d * RATE)) + 1 for d in np.diff(times)]  # both ends of each interval
    print(f"rtb mstraj tacc = mean workbench acceleration time = {tacc:.4f} s")

    t0 = time.perf_counter()
    rtb_both(via, times, tacc, poses, counts)
    first = time.perf_counter() - t0
    R = args.rtb_repeats if first < 10.0 else 1
    print(f"rtb warm-up (one untimed call of mstraj + ctraj loop): {first:.3f} s")
    ms_s, _, traj = best_of(R, lambda: rtb_mstraj(via, times, tacc))
    ct_s, _, cart = best_of(R, lambda: rtb_ctraj(poses, counts))
    rtb_s, _, _ = best_of(R, lambda: rtb_both(via, times, tacc, poses, counts))
    fields = [name for name in ("q", "qd", "qdd") if getattr(traj, name, None) is not None]
    n_poses = sum(len(c) for c in cart)
    print(
        f"rtb mstraj: {traj.q.shape[0]:,} samples over {traj.t[-1]:.3f} s, returns {', '.join(fields)}; "
        f"ctraj loop: {n_poses:,} SE3 poses in {len(cart)} calls (poses only)"
    )

    # 3. table
    print(f"\nseconds, best of {args.repeats} (workbench) / {R} (rtb)")
    rows = [
        ("workbench plan (build_path + sample)", wb_s),
        ("rtb mstraj", ms_s),
        ("rtb ctraj loop", ct_s),
        ("rtb total (mstraj + ctraj in one call)", rtb_s),
    ]
    for name, s in rows:
        print(f"  {name:<40}{s:>9.4f}")
    print(f"  (sum of the separate rtb bests: {ms_s + ct_s:.4f} s)")
    print(f"  ratio rtb total / workbench: {rtb_s / wb_s:.1f}; mstraj / workbench: {ms_s / wb_s:.1f}")
    print(
        "note: workbench's sample holds p, R, phi and their velocities and accelerations (dp, ddp, omega, domega,\n"
        f"      dphi, ddphi) from AD of one trajectory expression; rtb mstraj returns {', '.join(fields)} of its\n"
        "      [x, y, z, phi] axes (straight lines with polynomial blends, no stop at path points) and ctraj\n"
        "      returns SE3 poses only (no twist or acceleration)."
    )

    # 4. time-optimal retimings of the same path
    joints = task_to_joints(robot, path, task, spec.elbow, spec.limits)
    t0 = time.perf_counter()
    retimings = retime_all(robot, path, joints, spec.limits, spec.elbow, spec.rate, spec.time_optimal)
    total = time.perf_counter() - t0
    print(f"\ntime-optimal retimings of the same path (nominal {path.duration:g} s), retime_all {total:.3f} s")
    print(f"  {'method':<11}{'duration [s]':>13}{'solve_s':>11}{'worst ratio':>13}  status")
    for name, r in retimings.items():
        print(f"  {name:<11}{r.duration:>13.4f}{r.solve_s:>11.4f}{r.check.worst:>13.4f}  {r.status}")
    print("  worst ratio: largest |dq|, |ddq| or |tau| over its limit on 1 kHz resampling (1 = at the limit)")


if __name__ == "__main__":
    main()
