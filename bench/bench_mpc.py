"""Time per real-time-iteration step of the MPC torque resolver (one Gauss-Newton QP by
hpipm, the QP's data from compiled C), SCARA at H = 20 on a held state and window, against
the one-step torque QP's step (proxsuite kept warm) in the same run.

Run: ``.venv/bin/python bench/bench_mpc.py``. Crocoddyl and the UR5 at H = 40 are not
measured here yet (Crocoddyl needs its own environment with pinocchio 4).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from workbench.controllers.laws import InverseDynamics, Model
from workbench.controllers.mpc import TorqueMPC
from workbench.controllers.plant import Payload, Plant
from workbench.controllers.step import Controller, reference_row
from workbench.robots.scara import scara


def main(H: int = 20, steps: int = 300) -> None:
    robot = scara()
    limits = replace(robot.limits, tau_max=np.array([45.0, 30.0, 150.0, 10.0]))
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    plant = Plant.with_payload(robot, Payload(mass=4.0))
    dt, n = 2e-3, robot.n
    c = Controller(
        robot, law, TorqueMPC(horizon=H, node_interval=4 * dt, q_weight=1e8, dq_weight=1e4, weight=1e-2), limits
    )
    step = c.step(dt, plant).mpc
    q, dq, acc = np.array([0.3, 0.8, 0.1, 0.2]), np.zeros(n), np.array([30.0, -30.0, 0.0, 0.0])
    R = reference_row(n)
    rows = [
        np.concatenate([q + 0.5 * acc * (k * dt) ** 2, acc * k * dt, acc, np.zeros(R.size - 3 * n)])
        for k in range(c.window(dt))
    ]
    r = np.concatenate(rows)
    x = np.concatenate([q, dq, np.zeros(c.memory()), np.zeros(3)])
    _, xc = step(x, r)  # the first step converges from the held guess
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        _, xc = step(np.concatenate([q, dq, xc, np.zeros(3)]), r)
        times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    print(
        f"SCARA MPC RTI H={H} (hpipm): median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, max {ms.max():.3f} ms"
    )


if __name__ == "__main__":
    main()
