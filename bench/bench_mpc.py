"""Time per real-time-iteration step of the MPC torque resolver, each QP candidate side by
side in one run:

- ``proxsuite``: the Gauss-Newton QP condensed onto the inputs (nH variables, dense; the
  state bounds as rows), proxsuite kept warm (the default);
- ``hpipm``: the sparse multiple-shooting QP through CasADi's structured hpipm plugin.

Cases: the SCARA at H = 20 (nodes of 8 ms, RK4) and the UR5 at H = 40 (nodes of 4 ms,
semi-implicit Euler: the UR5's RK4 node is 217k SX instructions against 21k) on a held
state and window (one step repeated from its own shifted solution), then the SCARA's closed
loop on problems/mpc-torque-limits.toml (every step's solve time from the run). Times are
wall clock and process CPU time: the machine is shared, so the wall clock's tail shows
other people's work; the CPU time is this process's.

Run: ``.venv/bin/python bench/bench_mpc.py`` (the first run compiles each case's QP data
Function, cached afterwards). Crocoddyl is not measured here (it needs its own environment
with pinocchio 4; see bench/README.md).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from workbench.controllers.laws import InverseDynamics, Model
from workbench.controllers.mpc import TorqueMPC
from workbench.controllers.plant import Payload, Plant
from workbench.controllers.step import Controller, reference_row

SOLVERS = ("proxsuite", "hpipm")
ROOT = Path(__file__).resolve().parents[1]


def held(robot, limits, law, plant, resolver, q, acc, dt=2e-3, steps=300) -> dict:
    """Median, p99 of one RTI step [ms] (wall, CPU) on a held state and window."""
    n = robot.n
    c = Controller(robot, law, resolver, limits)
    step = c.step(dt, plant).mpc
    R = reference_row(n)
    rows = [
        np.concatenate([q + 0.5 * acc * (k * dt) ** 2, acc * k * dt, acc, np.zeros(R.size - 3 * n)])
        for k in range(c.window(dt))
    ]
    r = np.concatenate(rows)
    dq, f = np.zeros(n), np.zeros(3)
    _, xc = step(np.concatenate([q, dq, np.zeros(c.memory()), f]), r)  # converges from the held guess
    wall, cpu = [], []
    for _ in range(steps):
        x = np.concatenate([q, dq, xc, f])
        t0, c0 = time.perf_counter(), time.process_time()
        _, xc = step(x, r)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"wall": np.array(wall) * 1e3, "cpu": np.array(cpu) * 1e3}


def closed_loop(solver: str) -> dict:
    """The SCARA's closed loop on mpc-torque-limits: per-step solve times [ms], rms error."""
    import json
    import re
    import tempfile

    from workbench.cli import main

    text = (ROOT / "problems" / "mpc-torque-limits.toml").read_text()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.toml"
        path.write_text(re.sub(r'^solver = ".*"$', f'solver = "{solver}"', text, flags=re.M))
        cpu0 = time.process_time()
        main(["solve", str(path), "--out", str(Path(tmp) / "out")])
        cpu = time.process_time() - cpu0
        summary = json.loads((Path(tmp) / "out" / "summary.json").read_text())
    control = summary["stages"]["control"] if "stages" in summary else summary["control"]
    return {"solve_ms": control["mpc"]["solve_ms"], "rms_mm": control["rms_position_error_m"] * 1e3, "cpu_s": cpu}


def line(name: str, t: dict) -> str:
    w, c = t["wall"], t["cpu"]
    return (
        f"  {name:10s} wall median {np.median(w):6.3f} p99 {np.percentile(w, 99):6.3f} | "
        f"CPU median {np.median(c):6.3f} p99 {np.percentile(c, 99):6.3f} ms"
    )


def main() -> None:
    from workbench.robots import load
    from workbench.robots.scara import scara

    robot = scara()
    limits = replace(robot.limits, tau_max=np.array([45.0, 30.0, 150.0, 10.0]))
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    plant = Plant.with_payload(robot, Payload(mass=4.0))
    q, acc = np.array([0.3, 0.8, 0.1, 0.2]), np.array([30.0, -30.0, 0.0, 0.0])
    print("SCARA, H = 20, nodes of 8 ms (RK4), held state (joint 1 saturated), RTI step [ms]:")
    scara_times = {}
    for s in SOLVERS:
        res = TorqueMPC(horizon=20, node_interval=8e-3, q_weight=1e8, dq_weight=1e4, weight=1e-2, solver=s)
        scara_times[s] = held(robot, limits, law, plant, res, q, acc)
        print(line(s, scara_times[s]), flush=True)

    ur5 = load("example-robot-data:ur_description/urdf/ur5_robot.urdf")
    law5 = InverseDynamics(model=Model("true"), K_P=400.0, K_D=40.0)
    plant5 = Plant.with_payload(ur5, Payload(mass=0.0))
    q5, acc5 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]), np.array([2.0, -2.0, 2.0, 0.0, 0.0, 0.0])
    print("UR5, H = 40, nodes of 4 ms (semi-implicit Euler), held state, RTI step [ms]:")
    for s in SOLVERS:
        res = TorqueMPC(horizon=40, node_interval=4e-3, integrator="euler", q_weight=1e4, dq_weight=1e2, solver=s)
        print(line(s, held(ur5, ur5.limits, law5, plant5, res, q5, acc5)), flush=True)

    print("SCARA closed loop on mpc-torque-limits (1376 steps; solve time per step from the summary):")
    for s in SOLVERS:
        r = closed_loop(s)
        ms = r["solve_ms"]
        print(
            f"  {s:10s} median {ms['median']:6.3f} p99 {ms['p99']:6.3f} max {ms['max']:6.3f} ms (wall), "
            f"rms |e_p| {r['rms_mm']:.3f} mm, whole solve {r['cpu_s']:.1f} s CPU",
            flush=True,
        )
    ratio = np.median(scara_times["hpipm"]["cpu"]) / np.median(scara_times["proxsuite"]["cpu"])
    print(f"SCARA held: hpipm / proxsuite (CPU medians) = {ratio:.2f}")


if __name__ == "__main__":
    main()
