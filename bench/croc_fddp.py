"""The Crocoddyl side of bench_mpc.py's comparison, run in Crocoddyl's own environment (see
bench/README.md): reads the OCP as JSON on stdin, writes JSON on stdout.

The OCP: the URDF arm, semi-implicit Euler nodes of ``dt`` (IntegratedActionModelEuler), a
running cost ``dt * (w_x/2 |x - x_ref|^2 + w_u/2 |u|^2)`` and a terminal ``w_T/2 |x_T -
x_ref|^2`` (quadratic activations). Without inequality constraints, by Crocoddyl's FDDP:
Crocoddyl's cost of the trajectory it is given (workbench's optimum: the two OCPs are
checked to be one), the cost FDDP converges to, its iterations, the time of one FDDP
iteration from the next state ``x0_next`` warm-started at the optimum (``solve(xs, us,
1)``). With the torque box ``|u| <= tau_box`` on the running nodes (a ConstraintModelResidual
of the control), by mim_solvers' CSQP (the `box` cases): the same, CSQP converged with tight
QP tolerances, then one CSQP iteration with its default QP settings and with an MPC's (``MPC_SETTINGS``),
its QP (ADMM) iterations and the torques after it. And pinocchio's and Crocoddyl's forward dynamics at given states (the models
checked to be one).
"""

from __future__ import annotations

import json
import sys
import time

import crocoddyl
import numpy as np
import pinocchio

MPC_SETTINGS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_qp_iters": 100}  # as mim_solvers' MPC examples set it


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

    def running_model(box=None) -> crocoddyl.IntegratedActionModelEuler:
        if box is None:
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(job["w_x"], job["w_u"]))
        else:
            constraints = crocoddyl.ConstraintModelManager(state, nu)
            residual = crocoddyl.ResidualModelControl(state, nu)
            constraints.addConstraint("tau", crocoddyl.ConstraintModelResidual(state, residual, -box, box))
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(
                state, actuation, costs(job["w_x"], job["w_u"]), constraints
            )
        return crocoddyl.IntegratedActionModelEuler(dam, dt)

    running = running_model()
    terminal = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(job["w_T"], 0.0)), 0.0
    )
    out = {"crocoddyl": crocoddyl.__version__, "pinocchio": pinocchio.__version__, "cases": []}
    out["mpc_settings"] = MPC_SETTINGS
    for case in job["cases"]:
        T, box = case["T"], case.get("tau_box")
        node = running if box is None else running_model(np.array(box))
        problem = crocoddyl.ShootingProblem(np.array(job["x0"]), [node] * T, terminal)
        problem.nthreads = 1  # its default (2 here) spun on the shared 2-core machine: 0.4 to 24 ms an iteration
        xs = [np.array(x) for x in case["xs"]]
        us = [np.array(u) for u in case["us"]]
        cost_of_ours = problem.calc(xs, us)
        if box is None:
            solver = crocoddyl.SolverFDDP(problem)
            solver.th_stop = 1e-16
        else:
            import mim_solvers

            solver = mim_solvers.SolverCSQP(problem)
            solver.termination_tolerance, solver.eps_abs, solver.eps_rel = 1e-10, 1e-12, 0.0
            solver.max_qp_iters = 100000
        u_init = [np.zeros(nu)] * T
        x_init = problem.rollout(u_init)  # a feasible start, as workbench's held guess is not
        converged = solver.solve(x_init, u_init, 500, True) if box is None else solver.solve(x_init, u_init, 200)
        cost, iterations = solver.cost, solver.iter
        xs_opt, us_opt = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]  # copies: views change
        # one iteration as in an MPC: the next measured state, warm from the last optimum (at
        # the optimum itself the line search rejects every step: ten rollouts, not one)
        problem.x0 = np.array(job["x0_next"])
        settings = {"": {}} if box is None else {"": {}, "mpc": MPC_SETTINGS}  # CSQP: its defaults, then an MPC's
        timing = {}
        for name, values in settings.items():
            if box is not None:
                solver = mim_solvers.SolverCSQP(problem)
                for key, value in values.items():
                    setattr(solver, key, value)
            times, walls, qp_iters = [], [], []
            for _ in range(job["repeats"]):
                t0, w0 = time.process_time(), time.perf_counter()
                solver.solve(xs_opt, us_opt, 1, False) if box is None else solver.solve(xs_opt, us_opt, 1)
                times.append(time.process_time() - t0)
                walls.append(time.perf_counter() - w0)
                qp_iters.append(getattr(solver, "qp_iters", 0))
            timing[name] = {
                "iteration_ms": float(np.median(times) * 1e3),
                "iteration_wall_ms": float(np.median(walls) * 1e3),
                "qp_iters": int(np.median(qp_iters)),
                "us_step": [np.array(u).tolist() for u in solver.us],  # after one iteration
            }
        out["cases"].append(
            {
                "T": T,
                "box": box is not None,
                "cost_of_ours": cost_of_ours,
                "cost": cost,
                "iterations": iterations,
                **timing[""],
                "mpc": timing.get("mpc"),
                "converged": bool(converged),
                "stop": float(solver.stop),
                "xs": [x.tolist() for x in xs_opt],
                "us": [u.tolist() for u in us_opt],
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
