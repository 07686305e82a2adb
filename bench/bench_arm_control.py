"""Benchmark: 30 s of computed torque at 1 kHz (RK4 x 4) on the UR5 and the Panda of
example-robot-data: workbench's default path (no flag: compiled where it pays, first run on
a fresh cache and cached), interpreted (``compiled=False``), against the same loop in numpy
over pinocchio (``rnea`` for the law, ``aba`` for the plant). CPU times (gcc included).

    python bench/bench_arm_control.py
"""

from __future__ import annotations

import os
import resource
import tempfile
import time

import numpy as np
import pinocchio as pin

from workbench.controllers.laws import InverseDynamics
from workbench.controllers.plant import Plant
from workbench.controllers.sim import Controller, Reference, simulate
from workbench.robots import load
from workbench.robots.urdf import reduced_model
from workbench.trajectory import JointTrajectory

ARMS = {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}
K_P, K_D, DT, SUB = 2500.0, 100.0, 1e-3, 4


def cpu() -> float:
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


def reference(robot, duration: float = 30.0) -> Reference:
    t = np.arange(int(round(duration / DT)) + 1) * DT
    q0 = 0.5 * (np.clip(robot.limits.q_min, -2, 2) + np.clip(robot.limits.q_max, -2, 2))
    w, a = 2 * np.pi * 0.2, np.full(robot.n, 0.3)
    s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
    return Reference.from_joints(robot, JointTrajectory(t=t, q=q0 + a * s, dq=a * w * c, ddq=-a * w**2 * s))


def pin_loop(model, ref: Reference) -> np.ndarray:
    data = model.createData()
    j = ref.joints
    ddq_d = np.vstack([np.diff(j.dq, axis=0) / DT, j.ddq[-1:]])
    q, dq = j.q[0].copy(), np.zeros(model.nv)
    h = DT / SUB
    out = np.empty_like(j.q)
    for k in range(len(j.t)):
        out[k] = q
        y = ddq_d[k] + K_D * (j.dq[k] - dq) + K_P * (j.q[k] - q)
        tau = pin.rnea(model, data, q, dq, y)
        for _ in range(SUB):
            k1q, k1v = dq, pin.aba(model, data, q, dq, tau)
            k2q, k2v = dq + h / 2 * k1v, pin.aba(model, data, q + h / 2 * k1q, dq + h / 2 * k1v, tau)
            k3q, k3v = dq + h / 2 * k2v, pin.aba(model, data, q + h / 2 * k2q, dq + h / 2 * k2v, tau)
            k4q, k4v = dq + h * k3v, pin.aba(model, data, q + h * k3q, dq + h * k3v, tau)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            dq = dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return out


def main() -> None:
    os.environ["WORKBENCH_CACHE"] = tempfile.mkdtemp(prefix="bench-cache-")
    for arm, rel in ARMS.items():
        robot = load(f"example-robot-data:{rel}")
        ref = reference(robot)
        plant = Plant(robot, substeps=SUB)
        ct = Controller(robot, InverseDynamics(K_P=K_P, K_D=K_D))
        times = {}
        for what, flag in (("default, fresh cache", None), ("default, cached", None), ("interpreted", False)):
            t0 = cpu()
            log = simulate(plant, ct, ref, compiled=flag)
            times[what] = cpu() - t0
        model = reduced_model(robot.info["urdf"], robot.info["locked_joints"], robot.info.get("locked_at"))
        t0 = cpu()
        q_pin = pin_loop(model, ref)
        peer = cpu() - t0
        diff = np.abs(log.q - q_pin).max()
        row = ", ".join(f"{k} {v:.2f} s ({peer / v:.1f}x)" for k, v in times.items())
        print(f"{arm}: {len(ref.joints.t)} steps; {row}; numpy+pinocchio {peer:.2f} s; max |q - q_pin| {diff:.1e}")


if __name__ == "__main__":
    main()
