"""The Riccati solve of the MPC's Gauss-Newton QP against the same QP solved another way: the
KKT system of the sparse multiple-shooting QP (``rti_qp``, numpy) without bounds, proxsuite on
it with the input bounds active."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from workbench.ocp import mpc as ocp
from workbench.ocp.qp import ProxsuiteSolver
from workbench.ocp.riccati import RiccatiQP
from workbench.robots.scara import scara

N_NODES = 8


@pytest.fixture(scope="module")
def problem():
    """The SCARA tracking a state 0.3 rad off with a torque cost, RK4 nodes of 10 ms; a guess
    w_bar off the dynamics (defects) and its sparse QP's data."""
    robot = scara()
    n = robot.n
    ref = ca.DM(np.r_[0.3, -0.3, 0.05, 0.3, np.zeros(n)])

    def acceleration(q, dq, u, row, p):
        return ca.solve(robot.fn.mass_matrix(q), u - robot.fn.nonlinear_effects(q, dq))

    def residual(q, dq, u, ddq, row, p):
        return ca.vertcat(3.0 * (ca.vertcat(q, dq) - ref), 0.05 * u, 0.01 * ddq)

    def terminal(q, dq, row, p):
        return 10.0 * (ca.vertcat(q, dq) - ref)

    model = ocp.NodeModel(n, 1, 1, acceleration, residual, terminal)
    shape = ocp.Shape(N_NODES, 0.01, 1, "rk4")
    rng = np.random.default_rng(3)
    w = rng.uniform(-0.5, 0.5, ocp.size(n, N_NODES))
    x_hat = rng.uniform(-0.2, 0.2, 2 * n)
    data = [np.asarray(ca.densify(v)) for v in ocp.rti_qp(model, shape)(x_hat, 0.0, 0.0, w)]
    return model, shape, w, x_hat, data


def test_without_bounds_it_is_the_kkt_solution(problem):
    model, shape, w, x_hat, (H, g, A, b, _, _) = problem
    N, nx = H.shape[0], 2 * model.n
    E0 = np.eye(N)[:nx]  # x_0 = x_hat
    Aeq, beq = np.vstack([A, E0]), np.concatenate([b.ravel(), x_hat])
    K = np.block([[H, Aeq.T], [Aeq, np.zeros((Aeq.shape[0], Aeq.shape[0]))]])
    z_ref = np.linalg.solve(K, np.concatenate([-g.ravel(), beq]))[:N]
    inf = np.full(N, np.inf)
    z, status = RiccatiQP(model, shape, -inf, inf, compile=False)(x_hat, np.zeros((1, shape.window())), np.zeros(1), w)
    assert status == "optimal"
    np.testing.assert_allclose(z, z_ref, atol=1e-9 * np.abs(z_ref).max())


def test_with_input_bounds_active_it_is_proxsuites_solution(problem):
    model, shape, w, x_hat, (H, g, A, b, _, _) = problem
    n, N = model.n, H.shape[0]
    _, Ui = ocp.layout(n, N_NODES)
    lb, ub = np.full(N, -np.inf), np.full(N, np.inf)
    tau_max = np.array([2.0, 1.0, 10.8, 0.1])  # the unbounded torques: up to 3.5, 2.3, 11.2, 0.2
    lb[Ui], ub[Ui] = -tau_max, tau_max
    lo, up = lb.copy(), ub.copy()
    lo[: 2 * n] = up[: 2 * n] = x_hat
    z_ref, status = ProxsuiteSolver(N, A.shape[0], 1e-12)(H, g.ravel(), A, b.ravel(), lo, up)
    assert status == "PROXQP_SOLVED"
    qp = RiccatiQP(model, shape, lb, ub, compile=False)
    z, status = qp(x_hat, np.zeros((1, shape.window())), np.zeros(1), w)
    active = np.isclose(np.abs(z_ref[Ui]), ub[Ui], atol=1e-9)
    assert status == "optimal" and 3 <= active.sum() < active.size  # some held, some free
    assert qp.sets > 1  # the guess's active set was not the answer's
    np.testing.assert_allclose(z, z_ref, atol=1e-7 * np.abs(z_ref).max())
