"""The Crocoddyl side of bench_mpc.py's comparison, run in Crocoddyl's own environment (see
bench/README.md): reads the OCP as JSON on stdin, writes JSON on stdout.

The OCP: the URDF arm, semi-implicit Euler nodes of ``dt`` (IntegratedActionModelEuler), a
running cost ``dt * (w_x/2 |x - x_ref|^2 + w_u/2 |u|^2)`` and a terminal ``w_T/2 |x_T -
x_ref|^2`` (quadratic activations), no inequality constraints. Returned: Crocoddyl's cost of
the trajectory it is given (workbench's optimum: the two OCPs are checked to be one), the
cost FDDP converges to, its iterations, the time of one FDDP iteration from the next state
``x0_next`` warm-started at the optimum (``solve(xs, us, 1)``), and pinocchio's and Crocoddyl's forward dynamics at given
states (the models checked to be one).
"""

from __future__ import annotations

import json
import sys
import time

import crocoddyl
import numpy as np
import pinocchio


def main() -> None:
    job = json.load(sys.stdin)
    model = pinocchio.buildModelFromUrdf(job["urdf"])
    data = model.createData()
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu = actuation.nu
    x_ref = np.array(job["x_ref"])

    def costs(w_x: float, w_u: float) -> crocoddyl.CostModelSum:
        c = crocoddyl.CostModelSum(state, nu)
        c.addCost("x", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, x_ref, nu)), w_x)
        if w_u:
            c.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), w_u)
        return c

    dt = job["dt"]
    running = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(job["w_x"], job["w_u"])), dt
    )
    terminal = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(job["w_T"], 0.0)), 0.0
    )
    out = {"crocoddyl": crocoddyl.__version__, "pinocchio": pinocchio.__version__, "cases": []}
    for case in job["cases"]:
        T = case["T"]
        problem = crocoddyl.ShootingProblem(np.array(job["x0"]), [running] * T, terminal)
        problem.nthreads = 1  # its default (2 here) spun on the shared 2-core machine: 0.4 to 24 ms an iteration
        xs = [np.array(x) for x in case["xs"]]
        us = [np.array(u) for u in case["us"]]
        cost_of_ours = problem.calc(xs, us)
        solver = crocoddyl.SolverFDDP(problem)
        solver.th_stop = 1e-16
        u_init = [np.zeros(nu)] * T
        x_init = problem.rollout(u_init)  # a feasible start, as workbench's held guess is not
        converged = solver.solve(x_init, u_init, 500, True)
        cost, iterations = solver.cost, solver.iter
        xs_opt, us_opt = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]  # copies: views change
        # one iteration as in an MPC: the next measured state, warm from the last optimum (at
        # the optimum itself the line search rejects every step: ten rollouts, not one)
        problem.x0 = np.array(job["x0_next"])
        times, walls = [], []
        for _ in range(job["repeats"]):
            t0, w0 = time.process_time(), time.perf_counter()
            solver.solve(xs_opt, us_opt, 1, False)
            times.append(time.process_time() - t0)
            walls.append(time.perf_counter() - w0)
        out["cases"].append(
            {
                "T": T,
                "cost_of_ours": cost_of_ours,
                "cost": cost,
                "iterations": iterations,
                "iteration_ms": float(np.median(times) * 1e3),
                "iteration_wall_ms": float(np.median(walls) * 1e3),
                "converged": bool(converged),
                "stop": float(solver.stop),
                "xs": [x.tolist() for x in xs_opt],
            }
        )
    out["aba"] = [
        pinocchio.aba(model, data, np.array(q), np.array(v), np.array(tau)).tolist() for q, v, tau in job["states"]
    ]
    dam = running.differential  # Crocoddyl's own ddq (with pin 4.1.0 under crocoddyl 3.2.1 it was wrong)
    dd = dam.createData()
    out["crocoddyl_ddq"] = []
    for q, v, tau in job["states"]:
        dam.calc(dd, np.concatenate([q, v]), np.array(tau))
        out["crocoddyl_ddq"].append(dd.xout.tolist())
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
