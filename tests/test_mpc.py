"""The MPC torque resolver against the rest: H = 1 is the one-step QP, an unconstrained
horizon is the closed form, RTI iterated on a held state is the converged NLP (ipopt), the
torque bound holds in closed loop, and bad input is one line."""

from __future__ import annotations

import re
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from tests.helpers import PROBLEMS, sine_joints
from workbench.cli import main
from workbench.controllers.laws import InverseDynamics, Model
from workbench.controllers.mpc import TorqueMPC
from workbench.controllers.plant import Payload, Plant
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import Reference, simulate
from workbench.controllers.step import Controller, reference_row
from workbench.errors import WorkbenchError
from workbench.ocp.qp import ProxsuiteSolver
from workbench.robots.scara import scara

DT = 2e-3
Q = np.array([0.3, 0.8, 0.1, 0.2])
DQ = np.array([1.0, -1.5, 0.1, 0.5])


@pytest.fixture(scope="module")
def setup():
    robot = scara()
    limits = replace(robot.limits, tau_max=np.array([3.0, 2.5, 150.0, 10.0]))
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    return robot, limits, law, Plant.with_payload(robot, Payload(mass=4.0))


def window(W: int, acc: np.ndarray, q=Q, dq=DQ) -> np.ndarray:
    """W reference rows a period apart: constant acceleration from (q, dq) plus a small offset."""
    R = reference_row(4)
    rows = []
    for k in range(W):
        t = k * DT
        qd = q + dq * t + 0.5 * acc * t * t + np.array([0.01, -0.02, 0.003, 0.0])
        rows.append(np.concatenate([qd, dq + acc * t, acc, np.zeros(R.size - 12)]))
    return np.concatenate(rows)


def mpc_torque(setup, acc, **options):
    robot, limits, law, plant = setup
    c = Controller(robot, law, TorqueMPC(**options), limits)
    step = c.step(DT, plant).mpc
    x = np.concatenate([Q, DQ, np.zeros(c.memory()), np.zeros(3)])
    tau, _ = step(x, window(c.window(DT), acc))
    return tau, step


@pytest.mark.parametrize(("weight", "regularization"), [(1.0, 1e-4), (3.0, 1e-2)])
def test_horizon_one_is_the_one_step_qp_with_its_bound_active(setup, weight, regularization):
    """H = 1, Euler, h = dt and the QP's weights: the same torques, the bound on joints 1 and 2
    active (where the weights decide; they are inputs of the one compiled QP)."""
    robot, limits, law, plant = setup
    acc = np.array([5.0, -8.0, 1.0, 0.0])
    one_step = TorqueQP(weight=weight, regularization=regularization, position_gain=1.0)
    qp = Controller(robot, law, one_step, limits).step(DT, plant).qp
    terms = [np.asarray(v) for v in qp.terms(np.concatenate([Q, DQ, np.zeros(3)]), window(1, acc))[:6]]
    H, g, A, b, lb, ub = terms
    z, _ = ProxsuiteSolver(8, 4, 1e-12)(H, g.ravel(), A, b.ravel(), lb.ravel(), ub.ravel())
    options = dict(weight=weight, regularization=regularization)
    tau, _ = mpc_torque(setup, acc, horizon=1, integrator="euler", eps_abs=1e-10, **options)
    assert np.allclose(np.abs(z[4:6]), [3.0, 2.5])  # the bound is what decides
    np.testing.assert_allclose(tau, z[4:], atol=1e-7 * np.abs(z[4:]).max())


@pytest.mark.parametrize("node_interval", [DT, 3 * DT])
def test_an_unconstrained_horizon_gives_the_closed_form(setup, node_interval):
    """No bound active, cost on y alone: every node can meet y exactly, so the first torque is
    u = B y + n of the law (numpy from the robot's own B, n), whatever h and H."""
    robot, _, law, plant = setup
    big = replace(
        robot.limits, tau_max=np.full(4, 1e4), dq_max=np.full(4, 1e3), q_min=np.full(4, -10.0), q_max=np.full(4, 10.0)
    )
    acc = np.array([5.0, -8.0, 1.0, 0.0])
    c = Controller(robot, law, TorqueMPC(horizon=4, node_interval=node_interval), big)
    step = c.step(DT, plant).mpc
    x = np.concatenate([Q, DQ, np.zeros(c.memory()), np.zeros(3)])
    r = window(c.window(DT), acc)
    tau, _ = step(x, r)
    model = plant.robot
    qd, dqd = r[:4], r[4:8]
    y = acc + 100.0 * (dqd - DQ) + 2500.0 * (qd - Q)
    u_cf = model.mass_matrix(Q) @ y + model.inverse_dynamics(Q, DQ, np.zeros(4))
    np.testing.assert_allclose(tau, u_cf, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("options", [{}, {"solver": "hpipm", "eps_abs": 1e-8}, {"mode": "converged"}])
def test_horizon_one_keeps_the_one_step_qps_force_barrier(setup, options):
    """The plane's force barrier on the nodes: with H = 1 it is the one-step QP's row, so the
    torques agree with the QP's (f_max 45 N, the tip 4.4 mm in the plane and moving in: active),
    through the condensed QP, the sparse one (hpipm) and the NLP (ipopt)."""
    from workbench.controllers.environment import CompliantPlane, Planes

    robot, limits, law, _ = setup
    q, dq, acc = np.array([0.3, 0.8, 0.3, 0.2]), np.array([0.5, -0.5, -0.02, 0.0]), np.array([0.0, 0.0, -40.0, 0.0])
    plane = CompliantPlane(point=[0.0, 0.0, q[2] + 0.0044], normal=[0.0, 0.0, 1.0], stiffness=1e4, damping=20.0)
    plant = Plant.with_payload(robot, Payload(mass=4.0), environment=Planes((plane,)))
    bound = dict(f_max=45.0, f_horizon=0.005)
    qp = Controller(robot, law, TorqueQP(position_gain=1.0, **bound), limits).step(DT, plant).qp
    H, g, A, b, lb, ub, C, lC, uC = (
        np.asarray(v) for v in qp.terms(np.concatenate([q, dq, np.zeros(3)]), window(1, acc, q, dq))[:9]
    )
    z, status = ProxsuiteSolver(8, 4, 1e-12, n_in=1)(
        H, g.ravel(), A, b.ravel(), lb.ravel(), ub.ravel(), C, lC.ravel(), uC.ravel()
    )
    assert z is not None, (status, C, lC, uC, lb, ub)
    assert C @ z == pytest.approx(uC.ravel(), abs=1e-8)  # the barrier decides
    mpc = TorqueMPC(horizon=1, integrator="euler", **({"eps_abs": 1e-10} | options | bound))
    c = Controller(robot, law, mpc, limits)
    step = c.step(DT, plant).mpc
    tau, _ = step(np.concatenate([q, dq, np.zeros(c.memory()), np.zeros(3)]), window(c.window(DT), acc, q, dq))
    np.testing.assert_allclose(tau, z[4:], atol=1e-6 * np.abs(z[4:]).max())


def test_one_compiled_qp_serves_every_payload_gain_and_weight(setup, monkeypatch):
    """pi, the law's gains and the weights are inputs of the QP's Functions (the nodes' data, the
    Riccati sweep, the condensed QP): the true and the nominal model with other gains and weights build the
    same Functions (one library each),
    and each gives the closed form of its own model (numpy B and n of that robot)."""
    import workbench.compiled

    seen = []
    monkeypatch.setattr(workbench.compiled, "compiled", lambda f, key=None, **_: seen.append(f.serialize()) or f)
    robot, _, law, plant = setup
    big = replace(
        robot.limits, tau_max=np.full(4, 1e4), dq_max=np.full(4, 1e3), q_min=np.full(4, -10.0), q_max=np.full(4, 10.0)
    )
    acc = np.array([5.0, -8.0, 1.0, 0.0])
    runs = [
        (law, dict()),
        (InverseDynamics(model=Model("nominal"), K_P=900.0, K_D=60.0), dict(weight=4.0, regularization=1e-3)),
    ]
    for law_i, options in runs:
        c = Controller(robot, law_i, TorqueMPC(horizon=3, node_interval=2 * DT, **options), big)
        step = c.step(DT, plant).mpc
        r = window(c.window(DT), acc)
        tau, _ = step(np.concatenate([Q, DQ, np.zeros(c.memory()), np.zeros(3)]), r)
        model = law_i.compensation(robot, plant.robot.pi)
        y = acc + law_i.K_D * (r[4:8] - DQ) + law_i.K_P * (r[:4] - Q)
        u_cf = model.mass_matrix(Q) @ y + model.inverse_dynamics(Q, DQ, np.zeros(4))
        np.testing.assert_allclose(tau, u_cf, rtol=1e-6, atol=1e-6)
    assert not np.allclose(runs[0][0].compensation(robot, plant.robot.pi).pi, robot.pi)  # two models
    assert len(seen) == 6 and seen[:3] == seen[3:]


def test_rti_iterated_on_a_held_state_is_the_converged_nlp(setup):
    """RTI (Gauss-Newton SQP) iterated on one state and window reaches ipopt's optimum, bounds active."""
    acc = np.array([40.0, -40.0, 0.0, 0.0])
    options = dict(horizon=3, node_interval=2 * DT, q_weight=1e6)
    tau_rti, _ = mpc_torque(setup, acc, iterations=30, **options)
    tau_nlp, _ = mpc_torque(setup, acc, mode="converged", **options)
    assert np.isclose(abs(tau_rti[0]), 3.0)
    np.testing.assert_allclose(tau_rti, tau_nlp, atol=1e-5)


def test_the_riccati_solve_and_its_fallback_give_the_condensed_qps_torques(setup):
    """The default solver against proxsuite on the condensed QP, the torque bound active, joint
    1's stop 12 mm ahead: moving away from it, by the Riccati sweep; moving towards it (its
    position bound active at the last node, braking at the torque bound), by the condensed QP
    it falls back to; the status says which."""
    robot, limits, law, plant = setup
    lim = replace(limits, q_max=Q + 0.012)
    steps = []
    for solver in ("riccati", "proxsuite"):
        c = Controller(robot, law, TorqueMPC(horizon=3, node_interval=2 * DT, q_weight=1e6, solver=solver), lim)
        steps.append((c, c.step(DT, plant).mpc))
    for sign, path in ((-1.0, "riccati"), (1.0, "condensed")):
        dq, acc = DQ * [sign, 1, 1, 1], np.array([40.0 * sign, -40.0, 0.0, 0.0])
        taus = []
        for c, step in steps:
            r = window(c.window(DT), acc, Q, dq)
            _, xc = step(np.concatenate([Q, dq, np.zeros(c.memory()), np.zeros(3)]), r)
            tau, _ = step(np.concatenate([Q, dq, xc, np.zeros(3)]), r)  # warm from its own shifted solution
            taus.append(tau)
            if step.resolver.solver == "riccati":
                assert step.info["status"] == f"RTI: QP solved ({path})"
                X = step.last[ocp_layout(step)[0][1:, 0]]
                assert np.isclose(X, lim.q_max[0], atol=1e-9).any() == (path == "condensed")
        assert np.isclose(abs(taus[1][0]), 3.0)  # the torque bound decides
        np.testing.assert_allclose(taus[0], taus[1], atol=1e-5)


def ocp_layout(step):
    from workbench.ocp import mpc as ocp

    return ocp.layout(step.n, step.shape.H)


def test_the_torque_bound_holds_in_closed_loop(setup):
    """A sine the motors cannot follow: |u| <= tau_max at every step (and the plant never clips)."""
    robot, limits, law, _ = setup
    plant = Plant.with_payload(robot, Payload(mass=4.0), tau_max=limits.tau_max)
    joints = sine_joints(Q, [0.4, 0.4, 0.0, 0.0], 2.0, 0.2, rate=1 / DT)
    log = simulate(plant, Controller(robot, law, TorqueMPC(horizon=5), limits), Reference.from_joints(robot, joints))
    assert np.abs(log.u).max(axis=0)[0] == pytest.approx(3.0, rel=1e-6)  # the bound is reached
    assert np.all(np.abs(log.u) <= limits.tau_max * (1 + 1e-7))
    assert log.solve_times.shape == log.t.shape and log.horizon["horizon"] == 5


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"horizon": 0}, "control.mpc.horizon: expected a whole number >= 1, got 0"),
        ({"horizon": 2.5}, "control.mpc.horizon: expected a whole number >= 1, got 2.5"),
        ({"node_interval": 0.001}, "node interval that is a multiple of the control period 0.002 s, got 0.001 s"),
        ({"node_interval": 0.005}, "node interval that is a multiple of the control period 0.002 s, got 0.005 s"),
        ({"solver": "gurobi"}, "control.mpc.solver: expected one of"),
    ],
)
def test_bad_mpc_options_are_one_line(tmp_path, capsys, options, message):
    text = (PROBLEMS / "mpc-torque-limits.toml").read_text()
    for key, value in options.items():
        line = f"{key} = {value!r}".replace("'", '"')
        text = (
            re.sub(rf"^{key} = .*$", line, text, flags=re.M)
            if f"\n{key} = " in text
            else text.replace("[control.mpc]\n", f"[control.mpc]\n{line}\n")
        )
    text = text.replace('from = "', f'from = "{PROBLEMS}/')
    path = tmp_path / "p.toml"
    path.write_text(text.replace("t = 2.75", "t = 0.1").replace("t = 1.75", "t = 0.06").replace("t = 1.0", "t = 0.03"))
    assert main(["solve", str(path), "--out", str(tmp_path / "out")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]  # progress lines aside
    assert len(errors) == 1 and message in errors[0]
    assert not (tmp_path / "out").exists()


def test_an_infeasible_start_is_one_line(setup):
    robot, limits, law, plant = setup
    joints = sine_joints(Q, [0.1, 0.0, 0.0, 0.0], 1.0, 0.02, rate=1 / DT)
    q0 = Q.copy()
    q0[1] = limits.q_max[1] + 0.1
    with pytest.raises(
        WorkbenchError, match=r"infeasible start for the MPC: joint \w+ starts at the position .* at t = 0"
    ):
        simulate(plant, Controller(robot, law, TorqueMPC(horizon=2), limits), Reference.from_joints(robot, joints), q0)


def test_codegen_refuses_an_mpc_problem_in_one_line(tmp_path, capsys):
    assert main(["codegen", str(PROBLEMS / "mpc-torque-limits.toml"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert "codegen exports closed-form steps; the MPC solves a QP" in err and "\n" not in err
    assert not (tmp_path / "c").exists()


def test_the_condensed_qp_is_the_sparse_qp_with_the_states_eliminated(setup):
    """condensed_qp's (H_c, g_c, M, m) against the sparse multiple-shooting QP of rti_qp: the
    states M u + m meet its dynamics rows, and T' H T, T' (H t + g) are H_c, g_c (T, t: the
    map u -> w), at a guess away from the optimum; and the two solvers give the same torque."""
    from workbench.ocp import mpc as ocp

    acc = np.array([40.0, -40.0, 0.0, 0.0])
    options = dict(horizon=3, node_interval=2 * DT, q_weight=1e6)
    tau_px, step = mpc_torque(setup, acc, solver="proxsuite", **options)
    tau_hp, _ = mpc_torque(setup, acc, solver="hpipm", eps_abs=1e-9, **options)
    tau_rc, _ = mpc_torque(setup, acc, solver="riccati", **options)
    assert np.isclose(abs(tau_px[0]), 3.0)  # the bound decides
    np.testing.assert_allclose(tau_px, tau_hp, atol=1e-5)
    np.testing.assert_allclose(tau_rc, tau_px, atol=1e-5)
    n, H = 4, 3
    x = np.concatenate([Q, DQ, np.zeros(step.memory), np.zeros(3)])
    x_hat, xc_law, _, f, R = step._split(x, window(step.shape.window(), acc))
    p = step.held(xc_law, f)
    w = np.random.default_rng(0).normal(size=step.memory)
    Hq, g, A, b, _, _ = (np.asarray(ca.densify(v)) for v in step.qp_data(x_hat, R, p, w))
    Hc, gc, M, m = (np.asarray(v) for v in step.condensed(x_hat, R, p, w))
    Xi, Ui = ocp.layout(n, H)
    T, t = np.zeros((w.size, n * H)), np.zeros(w.size)
    T[Xi.ravel()], t[Xi.ravel()] = M, m.ravel()
    T[Ui.ravel(), np.arange(n * H)] = 1.0
    np.testing.assert_allclose(t[: 2 * n], x_hat)
    assert np.abs(A @ T).max() <= 1e-12 and np.abs(A @ t - b.ravel()).max() <= 1e-9
    np.testing.assert_allclose(Hc, T.T @ Hq @ T, rtol=1e-10, atol=1e-8 * np.abs(Hc).max())
    np.testing.assert_allclose(gc.ravel(), T.T @ (Hq @ t + g.ravel()), rtol=1e-10, atol=1e-8 * np.abs(gc).max())


def test_an_infeasible_qp_names_the_time_and_the_node(setup):
    """Joint 1 at 2.5 rad/s 1 mm below its stop with 3 N m: no torque stops it, and the
    message names the step's time and the node whose bound breaks."""
    robot, limits, law, plant = setup
    c = Controller(robot, law, TorqueMPC(horizon=3), limits)
    step = c.step(DT, plant).mpc
    step.time_of = lambda k: 0.5
    q, dq = Q.copy(), np.zeros(4)
    q[0], dq[0] = limits.q_max[0] - 1e-3, 2.5
    x = np.concatenate([q, dq, np.zeros(c.memory()), np.zeros(3)])
    with pytest.raises(
        WorkbenchError, match=r"at t = 0\.500 s .*node \d \(t \+ \d+ ms\): joint theta1's position bound"
    ):
        step(x, window(c.window(DT), np.zeros(4), q, dq), 7)
