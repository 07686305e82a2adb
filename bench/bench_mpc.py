"""Time per real-time-iteration step of the MPC torque resolver, each QP candidate side by
side in one run:

- ``riccati`` (the default): the Gauss-Newton QP solved in its structure, a compiled Riccati
  sweep over the nodes with the torque bounds by an active set (workbench/ocp/riccati.py),
  the condensed QP where a state bound is active;
- ``proxsuite``: the QP condensed onto the inputs (nH variables, dense; the state bounds as
  rows), proxsuite kept warm;
- ``hpipm``: the sparse multiple-shooting QP through CasADi's structured hpipm plugin (SCARA).

Cases: the SCARA at H = 20 (nodes of 8 ms, RK4), the UR5 and the Panda at H = 40 (nodes of 4
ms, semi-implicit Euler: the UR5's RK4 node is 217k SX instructions against 21k), each arm
free, with its base motor limited to half the torque it plans and (riccati) with every joint's
rate limited to 0.2 rad/s (a state bound active: the condensed QP), on a held state and window
(one step repeated from its own shifted solution; each line counts the steps each path
solved), then the SCARA's closed loop on problems/mpc-torque-limits.toml (every step's solve
time from the run) and the one-step QP's on the same problem. Times are wall clock and
process CPU time: the machine is shared, so the wall clock's tail shows other people's work;
the CPU time is this process's.

Then Crocoddyl and mim_solvers (``--crocoddyl PYTHON``: the interpreter of their own
environment, see bench/README.md; default bench/.venv-croc/bin/python where it exists): the
same OCP (the UR5 of example-robot-data, semi-implicit Euler nodes of 10 ms, state and torque
costs, a terminal state cost) solved to convergence by workbench's RTI iterated (the Riccati
solve) and, without constraints, by Crocoddyl's FDDP (T = 20, 40), with a torque box by
mim_solvers' CSQP (T = 40): the two models' forward dynamics, each side's cost of
workbench's optimum and the two optima compared, then workbench's RTI step against one
FDDP / CSQP iteration, both from a state 0.01 rad off warm-started at the optimum, as in an
MPC (CPU time). ``--only crocoddyl`` runs that part alone. Last, a summary of the figures
issue 22 asks for.

Run: ``.venv/bin/python bench/bench_mpc.py`` (the first run compiles each case's QP data
Functions, cached afterwards).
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

SOLVERS = ("riccati", "proxsuite", "hpipm")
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
    wall, cpu, paths = [], [], {}
    for _ in range(steps):
        x = np.concatenate([q, dq, xc, f])
        t0, c0 = time.perf_counter(), time.process_time()
        _, xc = step(x, r)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        paths[step.info["status"]] = paths.get(step.info["status"], 0) + 1
    return {"wall": np.array(wall) * 1e3, "cpu": np.array(cpu) * 1e3, "paths": paths, "u": step.planned_torques()}


def closed_loop(solver: str, resolver: str = "mpc") -> dict:
    """The SCARA's closed loop on mpc-torque-limits (``resolver`` "qp": the one-step QP in
    its place): per-step solve times [ms], rms error, steps commanding over tau_max."""
    import json
    import re
    import tempfile

    from workbench.cli import main

    text = (ROOT / "problems" / "mpc-torque-limits.toml").read_text()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.toml"
        text = re.sub(r'^solver = ".*"$', f'solver = "{solver}"', text, flags=re.M)
        if resolver != "mpc":  # the [control.mpc] table goes with the MPC
            text = re.sub(r"^\[control\.mpc\]\n(?:[^\[\n].*\n|\n)*", "", text, flags=re.M)
        path.write_text(re.sub(r'^resolver = ".*"$', f'resolver = "{resolver}"', text, flags=re.M))
        cpu0 = time.process_time()
        main(["solve", str(path), "--out", str(Path(tmp) / "out")])
        cpu = time.process_time() - cpu0
        summary = json.loads((Path(tmp) / "out" / "summary.json").read_text())
    control = summary["stages"]["control"] if "stages" in summary else summary["control"]
    out = {"rms_mm": control["rms_position_error_m"] * 1e3, "cpu_s": cpu, "over": control["saturation_count"]}
    return out | ({"solve_ms": control["mpc"]["solve_ms"]} if "mpc" in control else {})


def line(name: str, t: dict) -> str:
    w, c = t["wall"], t["cpu"]
    paths = ", ".join(f"{v} {k.split('(')[-1].rstrip(')')}" for k, v in t["paths"].items())
    return (
        f"  {name:10s} wall median {np.median(w):6.3f} p99 {np.percentile(w, 99):6.3f} | "
        f"CPU median {np.median(c):6.3f} p99 {np.percentile(c, 99):6.3f} ms ({paths})"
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
    """workbench's RTI step on the comparison's OCP: the Riccati solve of the Gauss-Newton QP
    (compiled; the torque box ``tau_box`` by its active set), the solver the MPC runs."""

    def __init__(self, robot, x_ref: np.ndarray, T: int, tau_box: np.ndarray | None = None) -> None:
        from workbench.ocp import mpc as ocp
        from workbench.ocp.riccati import RiccatiQP

        model, shape = unconstrained_ocp(robot, x_ref, T)
        self.n, self.T = robot.n, T
        self.Xi, self.Ui = (i.ravel() for i in ocp.layout(robot.n, T))
        lb, ub = np.full(ocp.size(robot.n, T), -np.inf), np.full(ocp.size(robot.n, T), np.inf)
        if tau_box is not None:
            lb[self.Ui], ub[self.Ui] = -np.tile(tau_box, T), np.tile(tau_box, T)
        self.qp = RiccatiQP(model, shape, lb, ub)
        self.cost = ocp.cost_of(model, shape)
        self.R, self.p = np.zeros((1, T + 1)), np.zeros(1)

    def __call__(self, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
        z, status = self.qp(x0, self.R, self.p, w)
        if status != "optimal":
            raise RuntimeError(f"Riccati: {status}")
        return z

    def converge(self, x0: np.ndarray) -> tuple[np.ndarray, int]:
        """RTI iterated on the held state from the held guess: Gauss-Newton to convergence."""
        n = self.n
        w = np.concatenate([np.tile(np.concatenate([x0, np.zeros(n)]), self.T), x0])
        for its in range(1, 201):  # noqa: B007 (its: how many)
            z = self(x0, w)
            step, w = np.abs(z - w).max(), z
            if step < 1e-11:
                break
        return w, its

    def step_ms(self, x0_next: np.ndarray, w: np.ndarray, repeats: int) -> float:
        """CPU median of one step as in an MPC: the next measured state, warm from the optimum."""
        times = []
        for _ in range(repeats):
            c0 = time.process_time()
            self(x0_next, w)
            times.append(time.process_time() - c0)
        return float(np.median(times) * 1e3)


def crocoddyl_comparison(python: str, repeats: int = 300) -> dict:
    """FDDP on the unconstrained OCP at T = 20, 40 and CSQP with the torque box at T = 40
    against workbench's RTI; the ratios, for the summary."""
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
    ours, box = [], None
    job["cases"] = []
    for T, boxed in ((20, False), (40, False), (40, True)):
        tau_box = box if boxed else None
        rti = RTI(ur5, x_ref, T, tau_box)
        w, its = rti.converge(x0)
        if not boxed and T == 40:  # the box: 60 % of the unconstrained optimum's largest torque, per joint
            box = 0.6 * np.abs(w[rti.Ui].reshape(T, n)).max(axis=0)
        J = float(rti.cost(w, x0, np.zeros((1, T + 1)), 0.0))
        held = int(np.sum(np.isclose(np.abs(w[rti.Ui]), np.tile(box, T), rtol=1e-9))) if boxed else 0
        step_ms = rti.step_ms(x0_next, w, repeats)
        u_step = rti(x0_next, w)[rti.Ui].reshape(T, -1)  # the torques after one step
        ours.append(
            {"T": T, "cost": J, "iterations": its, "step_ms": step_ms, "held": held, "u_step": u_step}
            | {"xs": w[rti.Xi].reshape(T + 1, -1), "us": w[rti.Ui].reshape(T, -1), "sets": rti.qp.sets}
        )
        case = {"T": T, "xs": w[rti.Xi].reshape(T + 1, -1).tolist(), "us": w[rti.Ui].reshape(T, -1).tolist()}
        job["cases"].append(case | ({"tau_box": box.tolist()} if boxed else {}))
    import os

    env = os.environ | {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # one thread each side
    script = str(Path(__file__).with_name("croc_fddp.py"))
    run = subprocess.run([python, script], input=json.dumps(job), capture_output=True, text=True, env=env)
    if run.returncode:
        print(f"  Crocoddyl's side failed: {(run.stderr.strip().splitlines() or ['no output'])[-1]}")
        return {}
    croc = json.loads(run.stdout)
    aba, theirs = np.array(croc["aba"]), np.array(croc["crocoddyl_ddq"])
    mine = np.array([ur5.forward_dynamics(*s) for s in states])
    print(
        f"Crocoddyl {croc['crocoddyl']} (pinocchio {croc['pinocchio']}), UR5, dt = {CROC['dt']} s; "
        f"forward dynamics at 5 random states, workbench vs pinocchio's aba: max |diff| "
        f"{np.abs(aba - mine).max():.1e}, vs Crocoddyl's: {np.abs(theirs - mine).max():.1e} rad/s^2"
    )
    ratios = {}
    for c, o in zip(croc["cases"], ours, strict=True):
        T = c["T"]
        same = abs(c["cost_of_ours"] - o["cost"]) / o["cost"]
        rel = abs(c["cost"] - o["cost"]) / o["cost"]
        who = "mim_solvers CSQP" if c["box"] else "Crocoddyl FDDP"
        what = f"torque box {np.array2string(box, precision=2)} N m" if c["box"] else "no constraints"
        print(
            f"  T = {T}, {what}: cost workbench {o['cost']:.12g} ({o['iterations']} RTI iterations"
            + (f", {o['held']} torques held at the box" if c["box"] else "")
            + f"), {who} {c['cost']:.12g} ({c['iterations']} iterations, converged {c['converged']}): relative "
            f"difference {rel:.1e}, states max |diff| {np.abs(np.array(c['xs']) - o['xs']).max():.1e}, torques "
            f"{np.abs(np.array(c['us']) - o['us']).max():.1e} (Crocoddyl's cost of workbench's optimum: {same:.1e} off)"
        )
        name = who.split()[-1]
        for setting, t in (("", c), ("MPC settings " + json.dumps(croc["mpc_settings"]), c["mpc"])):
            if t is None:
                continue
            ratio = o["step_ms"] / t["iteration_ms"]
            qp = f", {t['qp_iters']} ADMM iterations in its QP" if c["box"] else ""
            du = np.abs(np.array(t["us_step"]) - o["u_step"]).max()
            print(
                f"         one RTI step {o['step_ms']:.3f} ms CPU ({o['sets']} active sets), one {name} iteration"
                f"{' with ' + setting if setting else ''} {t['iteration_ms']:.3f} ms{qp} (wall "
                f"{t['iteration_wall_ms']:.3f}): ratio {ratio:.2f}; torques after the step max |diff| {du:.1e} N m"
            )
            ratios[f"{name}{' (MPC settings)' if setting else ''} T={T}"] = (
                o["step_ms"],
                t["iteration_ms"],
                ratio,
                rel,
            )
    return ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).with_name(".venv-croc") / "bin" / "python"
    parser.add_argument("--crocoddyl", default=str(default) if default.exists() else None)
    parser.add_argument("--only", choices=("crocoddyl",))
    args = parser.parse_args()
    ours = solvers_and_loops() if args.only != "crocoddyl" else {}
    if args.crocoddyl:
        theirs = crocoddyl_comparison(args.crocoddyl)
    else:
        theirs = {}
        print("Crocoddyl: not measured (no --crocoddyl PYTHON, no bench/.venv-croc; see bench/README.md)")
    summary(ours, theirs)


def summary(ours: dict, theirs: dict) -> None:
    """The figures the issue asks for, side by side, from this run (CPU time)."""
    print("Summary (this run, CPU time of this process; targets in brackets):")
    if "scara" in ours:
        c = ours["scara"]["cpu"]
        print(f"  SCARA H = 20 RTI: median {np.median(c):.3f} ms, p99 {np.percentile(c, 99):.3f} ms  [<= 1, <= 3]")
        for arm in ("UR5", "Panda"):
            free, boxed, rate = (np.median(ours[f"{arm} {k}"]["cpu"]) for k in ("free", "box", "rate"))
            print(
                f"  {arm} H = 40 RTI: median {free:.3f} ms, {boxed:.3f} ms with its base torque bound active  [<= 2]; "
                f"{rate:.3f} ms with a joint rate limit active (the condensed QP)"
            )
        loop = ours["loop"]
        print(
            f"  mpc-torque-limits: {loop['over']} steps over tau_max, rms {loop['rms_mm']:.3f} mm against the one-step "
            f"QP's {loop['qp_rms_mm']:.3f} mm ({100 * (1 - loop['rms_mm'] / loop['qp_rms_mm']):.0f} % lower)  [0, >= 30 %]"
        )
    for key, (mine, other, ratio, rel) in theirs.items():
        print(
            f"  RTI step / {key} iteration: {mine:.3f} / {other:.3f} ms = {ratio:.2f}"
            f"{'  [<= 2]' if key.startswith('FDDP') else ''}; converged costs equal to {rel:.0e} relative"
        )


def solvers_and_loops() -> dict:
    """The held-state steps and the closed loop; their times, for the summary."""
    from workbench.robots import load
    from workbench.robots.scara import scara

    out = {}
    robot = scara()
    limits = replace(robot.limits, tau_max=np.array([45.0, 30.0, 150.0, 10.0]))
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    plant = Plant.with_payload(robot, Payload(mass=4.0))
    q, acc = np.array([0.3, 0.8, 0.1, 0.2]), np.array([30.0, -30.0, 0.0, 0.0])
    print("SCARA, H = 20, nodes of 8 ms (RK4), held state (joint 1 saturated), RTI step [ms]:")
    for s in SOLVERS:
        res = TorqueMPC(horizon=20, node_interval=8e-3, q_weight=1e8, dq_weight=1e4, weight=1e-2, solver=s)
        t = held(robot, limits, law, plant, res, q, acc)
        out.setdefault("scara", t)
        print(line(s, t), flush=True)

    arms = {
        "UR5": ("ur_description/urdf/ur5_robot.urdf", [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]),
        "Panda": ("panda_description/urdf/panda.urdf", [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
    }
    for arm, (urdf, q0) in arms.items():
        robot_a = load(f"example-robot-data:{urdf}")
        n = robot_a.n
        law_a = InverseDynamics(model=Model("true"), K_P=400.0, K_D=40.0)
        plant_a = Plant.with_payload(robot_a, Payload(mass=0.0))
        qa, acc_a = np.array(q0), np.r_[2.0, -2.0, 2.0, np.zeros(n - 3)]
        print(f"{arm}, H = 40, nodes of 4 ms (semi-implicit Euler), held state, RTI step [ms]:")
        for s in SOLVERS[:2]:
            res = TorqueMPC(horizon=40, node_interval=4e-3, integrator="euler", q_weight=1e4, dq_weight=1e2, solver=s)
            t = held(robot_a, robot_a.limits, law_a, plant_a, res, qa, acc_a)
            out.setdefault(f"{arm} free", t)
            print(line(s, t), flush=True)
            # the base motor limited to half the torque it plans: the box active over the horizon
            base = 0.5 * np.abs(t["u"][:, 0]).max()
            boxed = replace(robot_a.limits, tau_max=np.r_[base, robot_a.limits.tau_max[1:]])
            t = held(robot_a, boxed, law_a, plant_a, res, qa, acc_a)
            held_at = int(np.isclose(np.abs(t["u"][:, 0]), base, rtol=1e-9).sum())
            out.setdefault(f"{arm} box", t)
            print(line(f"{s}, base torque <= {base:.3g} N m ({held_at} of 40 nodes at it)", t), flush=True)
            if s == SOLVERS[0]:  # a joint rate limit active on the nodes: the Riccati sweep's fallback
                slow = replace(robot_a.limits, dq_max=np.full(n, 0.2))
                t = held(robot_a, slow, law_a, plant_a, res, qa, acc_a)
                out[f"{arm} rate"] = t
                print(line(f"{s}, every joint's rate <= 0.2 rad/s", t), flush=True)

    print("SCARA closed loop on mpc-torque-limits (1376 steps; solve time per step from the summary):")
    for s in SOLVERS:
        r = closed_loop(s)
        out.setdefault("loop", r)
        ms = r["solve_ms"]
        print(
            f"  {s:10s} median {ms['median']:6.3f} p99 {ms['p99']:6.3f} max {ms['max']:6.3f} ms (wall), "
            f"rms |e_p| {r['rms_mm']:.3f} mm, {r['over']} steps over tau_max, whole solve {r['cpu_s']:.1f} s CPU",
            flush=True,
        )
    qp = closed_loop("", resolver="qp")
    out["loop"]["qp_rms_mm"] = qp["rms_mm"]
    print(f"  one-step QP rms |e_p| {qp['rms_mm']:.3f} mm, {qp['over']} steps over tau_max")
    return out


if __name__ == "__main__":
    main()
