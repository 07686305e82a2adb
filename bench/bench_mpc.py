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

Then Crocoddyl (``--crocoddyl PYTHON``: the interpreter of Crocoddyl's own environment, see
bench/README.md; default bench/.venv-croc/bin/python where it exists): the same
unconstrained OCP (the UR5 of example-robot-data, semi-implicit Euler nodes of 10 ms, state
and torque costs, a terminal state cost, T = 20 and 40 nodes) solved to convergence by
workbench's RTI iterated (the condensed Gauss-Newton QP, proxsuite) and by Crocoddyl's FDDP:
the two models' forward dynamics, each side's cost of workbench's optimum and the two optima
compared, then workbench's RTI step against one FDDP iteration, both from a state 0.01 rad
off warm-started at the optimum, as in an MPC (CPU time). ``--only crocoddyl`` runs that part alone.

Run: ``.venv/bin/python bench/bench_mpc.py`` (the first run compiles each case's QP data
Function, cached afterwards).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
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


CROC = {"dt": 0.01, "w_x": 10.0, "w_u": 1e-3, "w_T": 100.0}  # the unconstrained OCP of the comparison


def unconstrained_ocp(robot, x_ref: np.ndarray, T: int):
    """The OCP Crocoddyl solves too, as workbench's transcription: (NodeModel, Shape)."""
    from workbench.ocp import mpc as ocp

    dt, w_x, w_u, w_T = (CROC[k] for k in ("dt", "w_x", "w_u", "w_T"))
    ref = ca.DM(x_ref)

    def acceleration(q, dq, u, row, p):
        return ca.solve(robot.fn.mass_matrix(q), u - robot.fn.nonlinear_effects(q, dq))

    def residual(q, dq, u, ddq, row, p):  # Crocoddyl's running cost is dt times the differential one
        return ca.vertcat(np.sqrt(dt * w_x) * (ca.vertcat(q, dq) - ref), np.sqrt(dt * w_u) * u)

    def terminal(q, dq, row, p):
        return np.sqrt(w_T) * (ca.vertcat(q, dq) - ref)

    return ocp.NodeModel(robot.n, 1, 1, acceleration, residual, terminal), ocp.Shape(T, dt, 1, "euler")


class RTI:
    """workbench's RTI step on the unconstrained OCP: the condensed QP's data (compiled), its
    solve by proxsuite kept warm, the states back from the torques."""

    def __init__(self, robot, x_ref: np.ndarray, T: int) -> None:
        from workbench.batch import PinnedFunction
        from workbench.compiled import compiled
        from workbench.ocp import mpc as ocp
        from workbench.ocp.qp import ProxsuiteSolver

        model, shape = unconstrained_ocp(robot, x_ref, T)
        self.f = PinnedFunction(compiled(ocp.condensed_qp(model, shape), bodies="O1"))
        self.cost = ocp.cost_of(model, shape)
        self.n, self.T, self.nu = robot.n, T, robot.n * T
        self.Xi, self.Ui = (i.ravel() for i in ocp.layout(robot.n, T))
        self.solver = ProxsuiteSolver(self.nu, 0, 1e-12)
        self.free = np.full(self.nu, np.inf)
        self.size = ocp.size(robot.n, T)

    def __call__(self, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
        f = self.f
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:], f.inputs[3][:] = x0, 0.0, 0.0, w
        f()
        H, g = f.outputs[0].reshape(self.nu, self.nu), f.outputs[1]
        M, m = f.outputs[2].reshape(self.nu, -1).T, f.outputs[3]
        u, status = self.solver(H, g, None, None, -self.free, self.free)
        if u is None:
            raise RuntimeError(f"proxsuite: {status}")
        z = np.empty(self.size)
        z[self.Ui], z[self.Xi] = u, M @ u + m
        return z


def crocoddyl_comparison(python: str, repeats: int = 300) -> None:
    from workbench.robots import load

    ur5 = load("example-robot-data:ur_description/urdf/ur5_robot.urdf")
    n = ur5.n
    q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    x0 = np.concatenate([q0, np.zeros(n)])
    x_ref = np.concatenate([q0 + np.array([0.4, -0.3, 0.3, 0.2, 0.2, 0.2]), np.zeros(n)])
    x0_next = x0 + np.concatenate([np.full(n, 1e-2), np.zeros(n)])
    job = {"urdf": ur5.info["urdf"], "x0": x0.tolist(), "x0_next": x0_next.tolist(), "x_ref": x_ref.tolist()}
    job |= {"repeats": repeats, **CROC}
    rng = np.random.default_rng(0)
    states = [(rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-20, 20, n)) for _ in range(5)]
    job["states"] = [[a.tolist() for a in s] for s in states]
    ours = {}
    job["cases"] = []
    for T in (20, 40):
        rti = RTI(ur5, x_ref, T)
        w = np.concatenate([np.tile(np.concatenate([x0, np.zeros(n)]), T), x0])
        for its in range(1, 201):  # noqa: B007 (its: how many)  RTI iterated on the held state: Gauss-Newton to convergence
            z = rti(x0, w)
            step, w = np.abs(z - w).max(), z
            if step < 1e-11:
                break
        J = float(rti.cost(w, x0, np.zeros((1, T + 1)), 0.0))
        times = []
        for _ in range(repeats):  # one step as in an MPC: the next measured state, warm from the optimum
            c0 = time.process_time()
            rti(x0_next, w)
            times.append(time.process_time() - c0)
        ours[T] = {"cost": J, "iterations": its, "step_ms": np.median(times) * 1e3, "xs": w[rti.Xi].reshape(T + 1, -1)}
        job["cases"].append(
            {"T": T, "xs": w[rti.Xi].reshape(T + 1, -1).tolist(), "us": w[rti.Ui].reshape(T, -1).tolist()}
        )
    import os

    env = os.environ | {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # one thread each side
    script = str(Path(__file__).with_name("croc_fddp.py"))
    run = subprocess.run([python, script], input=json.dumps(job), capture_output=True, text=True, env=env)
    if run.returncode:
        print(f"  Crocoddyl's side failed: {(run.stderr.strip().splitlines() or ['no output'])[-1]}")
        return
    croc = json.loads(run.stdout)
    aba, theirs = np.array(croc["aba"]), np.array(croc["crocoddyl_ddq"])
    mine = np.array([ur5.forward_dynamics(*s) for s in states])
    print(
        f"Crocoddyl {croc['crocoddyl']} (pinocchio {croc['pinocchio']}), UR5, dt = {CROC['dt']} s, no constraints; "
        f"forward dynamics at 5 random states, workbench vs pinocchio's aba: max |diff| "
        f"{np.abs(aba - mine).max():.1e}, vs Crocoddyl's: {np.abs(theirs - mine).max():.1e} rad/s^2"
    )
    for c in croc["cases"]:
        T, o = c["T"], ours[c["T"]]
        same = abs(c["cost_of_ours"] - o["cost"]) / o["cost"]
        rel = abs(c["cost"] - o["cost"]) / o["cost"]
        print(
            f"  T = {T}: cost workbench {o['cost']:.12g} ({o['iterations']} RTI iterations), Crocoddyl FDDP "
            f"{c['cost']:.12g} ({c['iterations']} iterations, converged {c['converged']}): relative difference "
            f"{rel:.1e}, states max |diff| {np.abs(np.array(c['xs']) - o['xs']).max():.1e} "
            f"(Crocoddyl's cost of workbench's optimum: {same:.1e} off)"
        )
        print(
            f"         one RTI step {o['step_ms']:.3f} ms CPU, one FDDP iteration {c['iteration_ms']:.3f} ms "
            f"(wall {c['iteration_wall_ms']:.3f}): "
            f"ratio {o['step_ms'] / c['iteration_ms']:.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).with_name(".venv-croc") / "bin" / "python"
    parser.add_argument("--crocoddyl", default=str(default) if default.exists() else None)
    parser.add_argument("--only", choices=("crocoddyl",))
    args = parser.parse_args()
    if args.only != "crocoddyl":
        solvers_and_loops()
    if args.crocoddyl:
        crocoddyl_comparison(args.crocoddyl)
    else:
        print("Crocoddyl: not measured (no --crocoddyl PYTHON, no bench/.venv-croc; see bench/README.md)")


def solvers_and_loops() -> None:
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
