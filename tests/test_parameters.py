"""The loop's parameters as inputs (workbench.controllers.parameters): runs that differ in gains,
payload or plane springs build one step Function (the same serialization, so one mapaccum and
one compiled library), and each gives the numbers of the loop with those values folded in."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from tests.helpers import sine_joints
from workbench.controllers.elastic import ElasticJoints
from workbench.controllers.environment import CompliantPlane, Planes
from workbench.controllers.interaction import ForceInnerPosition, Impedance
from workbench.controllers.laws import Adaptive, Composite, InverseDynamics, Model, Robust
from workbench.controllers.parameters import Parameters, of
from workbench.controllers.plant import Payload, Plant
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import Controller, Reference, control_step, simulate
from workbench.tasks import Layout

PLANE = CompliantPlane(point=[0.0, 0.0, 0.5], normal=[0.0, 0.0, 1.0], stiffness=1e4, damping=20.0)


@pytest.fixture(scope="module")
def short(scara):
    """0.15 s of a smooth joint motion: 150 steps, interpreted."""
    return Reference.from_joints(scara, sine_joints([0.2, 1.0, 0.45, 0.1], [0.3, 0.4, 0.05, 0.5], 1.0, 0.15))


def _cases(scara):
    """(name, [(plant, controller)] with other numbers of the same structure)."""
    free = [Plant.with_payload(scara, Payload(m)) for m in (0.0, 4.0)]
    stiff = [5000.0, 1200.0, 5.0e4, np.inf]  # problems/flexible-joint-ct.toml's
    elastic = Plant(scara, elastic=ElasticJoints.of(scara, stiff, [1.0, 0.5, 20.0, 0.0], "both"))
    plane = [
        Plant(scara, environment=Planes((replace(PLANE, stiffness=k, damping=d),)))
        for k, d in ((1e4, 20.0), (3e3, 5.0))
    ]
    return [
        (
            "robust",
            [
                (free[0], Controller(scara, Robust(rho=10.0, epsilon=0.05))),
                (free[1], Controller(scara, Robust(rho=30.0, epsilon=2.0, K_P=900.0, K_D=70.0))),
            ],
        ),
        (
            "true model",
            [
                (p, Controller(scara, InverseDynamics(K_P=k, model=Model("true"))))
                for p, k in zip(free, (400.0, 900.0), strict=True)
            ],
        ),
        (
            "adaptive",
            [
                (p, Controller(scara, Adaptive(K_D=[200, 60, 200, 2], adapt=("m_l4",), K_pi=k)))
                for p, k in zip(free, (0.1, 0.02), strict=True)
            ],
        ),
        (
            "impedance",
            [
                (p, Controller(scara, Impedance(K_P=k, M_d=m)))
                for p, k, m in zip(plane, (2500.0, 800.0), (1.0, 2.0), strict=True)
            ],
        ),
        (
            "force",
            [
                (p, Controller(scara, ForceInnerPosition(K_F=kf, K_I=ki)))
                for p, kf, ki in zip(plane, (1e-4, 3e-4), (2e-3, 5e-3), strict=True)
            ],
        ),
        (
            "qp",
            [
                (p, Controller(scara, InverseDynamics(K_P=k), TorqueQP()))
                for p, k in zip(free, (400.0, 900.0), strict=True)
            ],
        ),
        (
            "composite",
            [
                (elastic, Controller(scara, Composite(K_v=k)))
                for k in ([150.0, 38.0, 580.0, 0.0], [50.0, 8.0, 80.0, 1.0])
            ],
        ),
    ]


def _serial(step) -> str:
    return step.serialize() if isinstance(step, ca.Function) else step.terms.serialize() + step.advance.serialize()


@pytest.mark.parametrize("name", ["robust", "true model", "adaptive", "impedance", "force", "qp", "composite"])
def test_one_step_serves_every_value_and_gives_the_folded_loops_numbers(name, scara, short):
    (_, runs) = next(c for c in _cases(scara) if c[0] == name)
    steps = [control_step(p, c, short.dt, split=True, parameters=of(c, p)) for p, c in runs]
    assert _serial(steps[0]) == _serial(steps[1])  # one Function: the numbers are inputs
    folded = [control_step(p, c, short.dt, split=True) for p, c in runs]
    assert _serial(folded[0]) != _serial(folded[1])  # (as constants, each run has its own)
    logs = []
    for plant, controller in runs:
        a = simulate(plant, controller, short, compiled=False, parametric=False)
        b = simulate(plant, controller, short, compiled=False)
        for key in ("q", "dq", "ddq", "tau", "f", "xc"):
            x, y = getattr(a, key), getattr(b, key)
            assert np.abs(x - y).max(initial=0.0) <= 1e-12 * max(1.0, np.abs(x).max(initial=0.0)), key
        logs.append(b)
    assert np.abs(logs[0].tau - logs[1].tau).max() > 1e-3  # and each run got its own values


def test_parameters_reach_their_symbols_in_their_shapes(scara):
    """Each part of p, read back through Parameters.parts, is the number the law, the models
    and the planes hold (a matrix in its own orientation)."""
    plant = Plant(
        Plant.with_payload(scara, Payload(2.0)).robot, environment=Planes((PLANE, replace(PLANE, stiffness=7.0)))
    )
    controller = Controller(
        scara, Impedance(K_P=[[900.0, 30.0, 0, 0], [30.0, 800.0, 0, 0], [0, 0, 700.0, 0], [0, 0, 0, 5.0]])
    )
    theta = of(controller, plant)
    parts = {k: np.array(ca.evalf(v)) for k, v in theta.parts(ca.SX(theta.values)).items()}
    law = controller.law
    np.testing.assert_array_equal(parts["law.K_P"], law.K_P)
    np.testing.assert_array_equal(parts["law.M_d_inv"], np.linalg.inv(law.M_d))
    np.testing.assert_array_equal(parts["model_pi"].ravel(), scara.pi)
    np.testing.assert_array_equal(parts["plant_pi"].ravel(), plant.robot.pi)
    assert parts["plane1.stiffness"].item() == 7.0 and parts["plane0.damping"].item() == 20.0
    # a matrix that is not symmetric comes back unturned
    M = np.arange(6.0).reshape(2, 3)
    p = Parameters(Layout(M=6), M.ravel(order="F"), {"M": (2, 3)})
    np.testing.assert_array_equal(np.array(ca.evalf(p.parts(ca.SX(p.values))["M"])), M)


def test_a_boundary_layer_of_zero_is_structure_not_a_parameter(scara, short):
    """epsilon = 0 (the discontinuous law) is another expression: its own step."""
    plant = Plant(scara)
    steps = [
        control_step(plant, c, short.dt, parameters=of(c, plant))
        for c in (Controller(scara, Robust(epsilon=e)) for e in (0.0, 0.1))
    ]
    assert _serial(steps[0]) != _serial(steps[1])


def test_copies_with_other_parameters_share_the_parametric_functions(scara_urdf):
    """The plant (the robot with its payload) and the controller's robot build one set of
    Functions with pi an input, whichever asks first; those with pi as numbers stay each one's."""
    heavy = scara_urdf.with_pi(scara_urdf.pi * 1.5)
    heavier = heavy.with_pi(scara_urdf.pi * 2.0)
    assert heavier.parametric_fn is scara_urdf.parametric_fn is heavy.parametric_fn
    assert heavy.fn is not scara_urdf.fn
    q, dq, tau = np.full(4, 0.3), np.full(4, 0.2), np.full(4, 1.0)
    for robot in (heavy, heavier):  # and they give each copy's dynamics at its own pi
        ddq = np.array(robot.parametric_fn.forward_dynamics(q, dq, tau, robot.pi)).ravel()
        np.testing.assert_allclose(ddq, robot.forward_dynamics(q, dq, tau), rtol=1e-12, atol=1e-12)


def test_identification_data_come_from_the_loop_with_its_numbers_folded_in(scara):
    """The identification's least squares would turn a loop's last-bit differences into 1e-9
    of an estimate's error: its data are those of the folded loop, bitwise."""
    from workbench.identification.data import simulate_data

    plant = Plant.with_payload(scara, Payload(2.0))
    joints = sine_joints([0.2, 1.0, 0.45, 0.1], [0.3, 0.4, 0.05, 0.5], 1.0, 0.1)
    data = simulate_data(plant, scara, joints)
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    log = simulate(plant, Controller(scara, law), Reference.from_joints(scara, joints), parametric=False)
    assert np.array_equal(data.q, log.q) and np.array_equal(data.tau, log.tau)


def test_parameters_as_inputs_need_the_rk4_plant(scara, short):
    """CVODES integrates the plant as numbers: its loop is folded, and asked with parameters it
    says so; simulate folds it itself."""
    from workbench.errors import WorkbenchError

    plant, controller = Plant(scara), Controller(scara, InverseDynamics())
    with pytest.raises(WorkbenchError, match="rk4 plant only"):
        control_step(plant, controller, short.dt, "cvodes", parameters=of(controller, plant))
    brief = Reference.from_joints(scara, sine_joints([0.2, 1.0, 0.45, 0.1], [0.3, 0.4, 0.05, 0.5], 1.0, 0.01))
    log = simulate(plant, controller, brief, integrator="cvodes")
    assert np.isfinite(log.q).all()
