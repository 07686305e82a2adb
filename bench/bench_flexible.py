"""Benchmark: the 30 s stairway at 1 kHz on the SCARA with two flexible links, compiled, beside the rigid plant.

The report's path ``problems/stairway.toml`` sampled at 1 kHz (30,001 control steps), its joints
by the closed-form IK, computed torque on the joint encoders (K_P = 2500, K_D = 100), RK4 with 4
substeps. The flexible plant: links 1 and 2 each as 4 Euler-Bernoulli elements with their first 2
clamped-free modes (E I = 4000 and 1190 N m^2, rho A = 24 and 16 kg/m, 1 % modal damping, bending
in the plane of motion): 8 generalized coordinates, the forward dynamics a solve of their 8 x 8
mass matrix. The rigid plant is the same run without the links' flexibility, timed in the same
process (the ratio is the figure that travels between machines).

Times are wall times (``time.perf_counter``), best of ``--repeats``: the whole ``simulate`` call
(building the Functions, compiling or loading the cached library, the loop) and its loop alone
(``step_us`` x steps). The first repeat compiles (a few seconds of gcc), the next ones load the
cached library.

    python bench/bench_flexible.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path as FsPath

import numpy as np

from workbench.controllers.flexible import flexible_link
from workbench.controllers.laws import InverseDynamics
from workbench.controllers.plant import Plant
from workbench.controllers.sim import Controller, Reference, simulate
from workbench.ocp.joints import task_to_joints
from workbench.problem import read_problem_file
from workbench.robots import load
from workbench.stages.plan import PlanStage

PROBLEM = FsPath(__file__).resolve().parent.parent / "workbench" / "problems" / "stairway.toml"


def reference(robot) -> Reference:
    problem = read_problem_file(PROBLEM)
    spec = PlanStage().read(problem.tables["plan"], robot, problem)
    task = spec.path.sample(1000.0)
    return Reference(task_to_joints(robot, spec.path, task, spec.elbow, spec.limits, singular_ok=True), task)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    robot = load("scara")
    ref = reference(robot)
    controller = Controller(robot, InverseDynamics(K_P=2500.0, K_D=100.0))
    links = [
        flexible_link(robot, 1, 4, 2, 4000.0, 1.0, 24.0, 0.01),
        flexible_link(robot, 2, 4, 2, 1190.0, 1.0, 16.0, 0.01),
    ]
    plants = {"rigid": Plant(robot), "two flexible links": Plant(robot).with_flexible(links)}
    print(f"{ref.joints.t.size} control steps at {1 / ref.dt:.0f} Hz, RK4 x 4")
    results = {}
    for name, plant in plants.items():
        walls, loops, log = [], [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            log = simulate(plant, controller, ref, compiled=True)
            walls.append(time.perf_counter() - t0)
            loops.append(log.step_us * log.t.size * 1e-6)
        results[name] = (min(walls), min(loops), log)
        extra = ""
        if log.tip is not None:
            extra = f"; largest tip deflection {np.abs(log.tip).max(axis=0).round(6).tolist()} m"
        print(
            f"{name:20s} simulate {min(walls):6.2f} s (first {walls[0]:.2f} s), loop {min(loops):6.2f} s "
            f"({log.step_us:.1f} us/step){extra}"
        )
    (w0, l0, rigid), (w1, l1, flex) = results.values()
    print(f"flexible / rigid: simulate {w1 / w0:.2f}x, loop {l1 / l0:.2f}x")
    err = np.linalg.norm(flex.x[:, :3] - rigid.x[:, :3], axis=1).max()
    print(f"end effector, flexible against rigid: largest difference {err * 1e3:.3f} mm")


if __name__ == "__main__":
    main()
