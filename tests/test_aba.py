"""Forward dynamics by the articulated-body algorithm against pinocchio's ``aba`` and against
``ca.solve(B, tau - h)`` (the mass matrix from Newton-Euler), motors included."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from tests.helpers import PLANAR3R_URDF, random_states
from workbench import robots
from workbench.robots.chain import Rotor, articulated_body_dynamics, newton_euler

ARMS = {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def solve_forward_dynamics(robot) -> ca.Function:
    """ddq = B^-1 (tau - h), B = d tau / d ddq of Newton-Euler: the O(n^3) reference."""
    n = robot.n
    q, dq, ddq, tau = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "tau"))
    tau_ne = newton_euler(robot.chain, q, dq, ddq, robot.pi)
    B = ca.jacobian(tau_ne, ddq)
    h = ca.substitute(tau_ne, ddq, ca.DM.zeros(n))
    return ca.Function("fd_solve", [q, dq, tau], [ca.solve(B, tau - h)])


def one_joint_arm():
    """A one-joint arm: PLANAR3R's first link, the others locked."""
    robot = robots.load(PLANAR3R_URDF, "link1")
    assert robot.n == 1
    return robot


def pinocchio_model(robot):
    """pinocchio's model of a URDF robot, the joints the robot locks locked where it locks them."""
    from workbench.robots.urdf import reduced_model

    return reduced_model(robot.info["urdf"], robot.info["locked_joints"], robot.info.get("locked_at"))


@pytest.fixture(scope="module")
def panda():
    return robots.load(f"example-robot-data:{ARMS['panda']}")


@pytest.mark.parametrize("make", ["ur5", "panda", "one", "spatial3"])
def test_aba_equals_pinocchio_aba_and_the_solve(make, request):
    robot = one_joint_arm() if make == "one" else request.getfixturevalue(make)
    model = pinocchio_model(robot)
    assert model.nq == robot.n
    data = model.createData()
    solve = solve_forward_dynamics(robot)
    q, dq, tau = random_states(robot, 10, seed=7)
    tau = 5 * tau
    ddq = robot.forward_dynamics(q, dq, tau)
    for k in range(len(q)):
        want = pin.aba(model, data, q[k], dq[k], tau[k])
        assert rel(ddq[k], want) <= 1e-12
        assert rel(ddq[k], np.array(solve(q[k], dq[k], tau[k])).ravel()) <= 1e-12


@pytest.mark.parametrize("make", ["scara", "scara_motorless"])
def test_the_scara_with_its_rotor_coupling_equals_the_solve(make, request):
    """The SCARA's motors: armature k_r^2 I_m, and the gyroscopic coupling off the diagonal
    of B that pinocchio's armature cannot hold; ABA carries it exactly."""
    robot = request.getfixturevalue(make)
    solve = solve_forward_dynamics(robot)
    q, dq, tau = random_states(robot, 20, seed=8)
    ddq = robot.forward_dynamics(q, dq, 10 * tau)
    for k in range(len(q)):
        assert rel(ddq[k], np.array(solve(q[k], dq[k], 10 * tau[k])).ravel()) <= 1e-12
    # and ABA inverts Newton-Euler
    assert rel(robot.inverse_dynamics(q, dq, ddq), 10 * tau) <= 1e-12


def with_rotors(robot, joints, kr, I_m):
    """``robot`` with rotors (gear ratios kr, inertias I_m appended to pi) on ``joints``."""
    chain = robot.chain
    p = robot.pi.size
    A = np.concatenate([chain.body_params, np.zeros((chain.n, 10, len(joints)))], axis=2)
    rotors = tuple(Rotor(j, k, p + i) for i, (j, k) in enumerate(zip(joints, kr, strict=True)))
    chain = dataclasses.replace(chain, body_params=A, rotors=rotors)
    return dataclasses.replace(robot, chain=chain, pi=np.concatenate([robot.pi, I_m]), pi_names=(), kr=np.ones(robot.n))


def test_rotors_on_a_real_arm_equal_pinocchio_armature_where_it_is_exact_and_the_solve_everywhere(ur5):
    """A rotor on the first joint sits on the fixed base, so it adds k_r^2 I_m to that joint
    only: pinocchio's armature is then exact. Rotors on every joint couple through their
    carriers' rotation (off-diagonal B): the solve is the reference."""
    model = pinocchio_model(ur5)
    model.armature[0] = 100.0**2 * 2e-4
    data = model.createData()
    first = with_rotors(ur5, [0], [100.0], [2e-4])
    every = with_rotors(ur5, list(range(6)), [100.0, -80.0, 60.0, 50.0, -40.0, 30.0], np.linspace(1e-4, 3e-4, 6))
    solve = solve_forward_dynamics(every)
    q, dq, tau = random_states(ur5, 10, seed=9)
    for k in range(len(q)):
        assert rel(first.forward_dynamics(q[k], dq[k], tau[k]), pin.aba(model, data, q[k], dq[k], tau[k])) <= 1e-12
        assert rel(every.forward_dynamics(q[k], dq[k], tau[k]), np.array(solve(q[k], dq[k], tau[k])).ravel()) <= 1e-12
    # the coupling is there: without it (armature on the diagonal only) the answer differs
    model.armature[:] = np.array([100.0, 80.0, 60.0, 50.0, 40.0, 30.0]) ** 2 * np.linspace(1e-4, 3e-4, 6)
    diag = pin.aba(model, data, q[0], dq[0], tau[0])
    assert rel(every.forward_dynamics(q[0], dq[0], tau[0]), diag) > 1e-6


def test_aba_is_o_n_fewer_instructions_than_the_solve(ur5, panda):
    """The instruction counts the README quotes: ABA below the solve, and the gap grows with n."""
    counts = {}
    for name, robot in (("ur5", ur5), ("panda", panda)):
        fn = robot.fn
        aba = ca.Function(
            "aba",
            [fn.q, fn.dq, fn.tau],
            [ca.cse(articulated_body_dynamics(robot.chain, fn.q, fn.dq, fn.tau, robot.pi))],
        )
        counts[name] = (aba.n_instructions(), solve_forward_dynamics(robot).n_instructions())
    # 1,271 / 1,740 and 1,903 / 3,555 with Newton-Euler in joint frames (2,165 and 4,201 for
    # the solve before, in base-frame coordinates)
    assert counts["ur5"][0] < 0.75 * counts["ur5"][1] and counts["panda"][0] < 0.6 * counts["panda"][1]
