"""Closed-loop control: the plant against pinocchio and CVODES, each law against its closed
form or its textbook property, the torque QP against the closed form."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.helpers import PROBLEMS, needs_compiler, random_states, sine_joints
from workbench.controllers.laws import Adaptive, InverseDynamics, Model, OperationalInverseDynamics, Robust
from workbench.controllers.plant import Payload, Plant, payload_pi
from workbench.controllers.resolvers import TorqueQP
from workbench.controllers.sim import Controller, Reference, control_step, simulate
from workbench.errors import SolverError, WorkbenchError
from workbench.robots.scara import URDF_PATH

PAYLOAD = Payload(4.0, [0.0, 0.0, -0.05], [0.01, 0.015, 0.02])


def pinocchio_with_payload(payload: Payload):
    """The SCARA's URDF in pinocchio with the payload added to the last body (its frame is the
    end effector's)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(URDF_PATH))
    extra = pin.Inertia(payload.mass, np.asarray(payload.offset), np.diag(payload.inertia))
    model.inertias[model.njoints - 1] = model.inertias[model.njoints - 1] + extra
    return model, model.createData()


def test_reference_regressor_is_the_slotine_li_regressor(scara, planar3r):
    """Y_r(q, dq, dq_r, ddq_r) pi = B ddq_r + C(q, dq) dq_r + g, and with dq_r = dq,
    ddq_r = ddq it is the regressor of B ddq + C dq + g."""
    for robot in (scara, planar3r):
        q, dq, ddq = random_states(robot, 6, seed=3)
        _, dq_r, ddq_r = random_states(robot, 6, seed=4)
        for k in range(6):
            Y_r = np.array(robot.reference_regressor(q[k], dq[k], dq_r[k], ddq_r[k]))
            want = robot.mass_matrix(q[k]) @ ddq_r[k] + robot.coriolis(q[k], dq[k]) @ dq_r[k] + robot.gravity(q[k])
            assert Y_r @ robot.pi == pytest.approx(want, abs=1e-9 * max(1, np.abs(want).max()))
            Y = np.array(robot.reference_regressor(q[k], dq[k], dq[k], ddq[k]))
            assert Y == pytest.approx(robot.regressor(q[k], dq[k], ddq[k]), abs=1e-9)
            assert not np.allclose(Y_r, Y)  # dq_r enters C(q, dq) dq_r, not C(q, dq_r) dq_r


def test_payload_lumped_into_pi_matches_a_payload_body_in_pinocchio(scara_motorless):
    import pinocchio as pin

    pi = payload_pi(scara_motorless, PAYLOAD)
    changed = [scara_motorless.pi_names[i] for i in np.flatnonzero(pi != scara_motorless.pi)]
    assert changed == ["m_l4", "m_l4*l4", "I_l4"]  # link 4's entries of Eq. (23)
    model, data = pinocchio_with_payload(PAYLOAD)
    lumped = scara_motorless.with_pi(pi)
    q, dq, ddq = random_states(scara_motorless, 8, seed=5)
    for k in range(8):
        want = pin.rnea(model, data, q[k], dq[k], ddq[k])
        assert lumped.inverse_dynamics(q[k], dq[k], ddq[k]) == pytest.approx(want, abs=1e-10)


def test_a_payload_the_parameters_cannot_hold_is_refused(scara, planar3r):
    with pytest.raises(WorkbenchError, match="cannot hold this payload") as exc:
        payload_pi(scara, Payload(4.0, [0.1, 0.0, 0.0]))
    assert exc.value.key == "payload"
    # a URDF robot has all ten parameters of each body: any offset fits
    pi = payload_pi(planar3r, Payload(2.0, [0.1, 0.05, 0.0], [0.01, 0.02, 0.03]))
    assert np.count_nonzero(pi - planar3r.pi) > 3
    with pytest.raises(WorkbenchError, match="mass >= 0"):
        Payload(-1.0)


def test_logged_rows_satisfy_the_plant_dynamics(payload_plant, scara, stairway_reference):
    """B ddq + C dq + g = tau (f = 0) on every row, with the plant's B, C, g (Lagrangian,
    Christoffel C) while the simulation integrated Newton-Euler forward dynamics."""
    log = simulate(payload_plant, Controller(scara, InverseDynamics()), stairway_reference)
    plant = payload_plant.robot
    rows = np.arange(0, log.t.size, 97)
    for k in rows:
        lhs = plant.mass_matrix(log.q[k]) @ log.ddq[k] + plant.coriolis(log.q[k], log.dq[k]) @ log.dq[k]
        lhs += plant.gravity(log.q[k])
        assert lhs == pytest.approx(log.tau[k], abs=1e-9 * max(1.0, np.abs(log.tau[k]).max()))
    assert np.all(log.f == 0)
    # the payload's weight pulls d3 down: the controller that does not know it sags (about
    # 39 N / (K_P * B_33) with the nominal B_33 of 7 kg)
    assert np.mean(log.q_d[1000:, 2] - log.q[1000:, 2]) > 1e-3


def test_rk4_plant_agrees_with_cvodes(payload_plant, scara, stairway_reference):
    ref = Reference(*(_until(x, 1.0) for x in (stairway_reference.joints, stairway_reference.task)))
    controller = Controller(scara, InverseDynamics(K_P=2500.0, K_D=100.0))
    rk4 = simulate(payload_plant, controller, ref)
    cvodes = simulate(payload_plant, controller, ref, integrator="cvodes")
    assert np.abs(rk4.q - cvodes.q).max() < 1e-9  # CVODES at a tolerance of 1e-12
    assert np.abs(rk4.dq - cvodes.dq).max() < 1e-7


def _until(traj, t_end: float):
    from dataclasses import fields

    m = traj.t <= t_end + 1e-12
    return type(traj)(**{f.name: getattr(traj, f.name)[m] for f in fields(traj)})


def test_work_of_the_torques_is_the_change_of_energy(scara_motorless, stairway_reference):
    """Friction off: the work of the applied torques over each period (tau is held, so it is
    tau . (q_k+1 - q_k)) equals the change of kinetic plus potential energy, by pinocchio."""
    import pinocchio as pin

    plant = Plant.with_payload(scara_motorless, PAYLOAD)
    log = simulate(plant, Controller(scara_motorless, InverseDynamics()), stairway_reference)
    model, data = pinocchio_with_payload(PAYLOAD)
    energy = np.array(
        [
            pin.computeKineticEnergy(model, data, q, dq) + pin.computePotentialEnergy(model, data, q)
            for q, dq in zip(log.q, log.dq, strict=True)
        ]
    )
    work = np.einsum("ki,ki->k", log.tau[:-1], np.diff(log.q, axis=0))
    assert np.abs(np.diff(energy) - work).max() < 1e-9
    assert np.abs(np.diff(energy)).max() > 1e-3  # the motion does exchange energy


def held_pd(e0, de0, K_P: float, K_D: float, dt: float, N: int) -> np.ndarray:
    """(N, len(e0)) error of e'' = -K_D e' - K_P e with the right side held over each period."""
    e, de = np.array(e0, dtype=float), np.array(de0, dtype=float)
    out = []
    for _ in range(N):
        out.append(e.copy())
        a = -K_D * de - K_P * e
        e, de = e + dt * de + 0.5 * dt**2 * a, de + dt * a
    return np.array(out)


def test_computed_torque_with_the_true_model_has_the_linear_error_dynamics(scara, payload_plant):
    """From an offset start, e'' = -K_D e' - K_P e with y held over each period: the joint
    error follows that linear recursion (which tends to the critically damped
    e(t) = (e0 + (de0 + w e0) t) exp(-w t)); after the transient it is below 1e-6 m."""
    joints = sine_joints([0.2, 1.0, 0.4, 0.0], [0.3, 0.4, 0.1, 0.5], 0.5, 2.0)
    ref = Reference.from_joints(scara, joints)
    K_P, K_D, dt = 2500.0, 100.0, 1e-3
    e0 = np.array([0.01, -0.01, 0.005, 0.02])
    law = InverseDynamics(model=Model("true"), K_P=K_P, K_D=K_D)
    log = simulate(payload_plant, Controller(scara, law), ref, q0=joints.q[0] - e0)
    expected = held_pd(e0, joints.dq[0], K_P, K_D, dt, log.t.size)  # the plant starts at rest
    assert np.abs((log.q_d - log.q) - expected).max() < 1e-3 * np.abs(e0).max()
    w, t = np.sqrt(K_P), log.t[:, None]
    continuous = (e0 + (joints.dq[0] + w * e0) * t) * np.exp(-w * t)
    assert np.abs(np.array(expected) - continuous).max() < 0.05 * np.abs(e0).max()  # O(w dt)
    p_err = np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1)
    assert p_err[log.t >= 0.5].max() < 1e-6
    assert p_err[0] > 1e-3


def test_operational_computed_torque_tracks_the_task(scara, payload_plant):
    joints = sine_joints([0.2, 1.0, 0.4, 0.0], [0.3, 0.4, 0.1, 0.5], 0.5, 1.0)
    ref = Reference.from_joints(scara, joints)
    law = OperationalInverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    log = simulate(payload_plant, Controller(scara, law), ref, q0=joints.q[0] + [0.0, 0.0, 0.01, 0.0])
    e = log.x_d - log.x
    assert np.abs(e[log.t >= 0.5]).max() < 5e-6  # J^-1 and dJ dq are held over the period too
    # each task component's error follows the held linear dynamics from its start (z: 1 cm)
    expected = held_pd(e[0], ref.task.rates(("x", "y", "z", "phi"))[0][0], 2500.0, 100.0, 1e-3, log.t.size)
    assert e[0, 2] == pytest.approx(-0.01, abs=1e-12)
    assert np.abs(e - expected).max() < 2e-3 * 0.01


LAWS = {
    "inverse_dynamics": InverseDynamics(),
    "operational": OperationalInverseDynamics(),
    "robust": Robust(epsilon=10.0),
    "adaptive": Adaptive(K_D=[200, 60, 200, 2], adapt=("m_l4",), K_pi=0.01),
}


@pytest.mark.parametrize("name", list(LAWS))
def test_torque_qp_equals_the_closed_form_when_no_bound_is_active(name, scara, payload_plant, stairway_reference):
    """At random states one step's QP, solved by proxsuite, gives the closed-form torque to
    1e-8; along the run, proxsuite in the loop and the CasADi proxqp plugin in the graph
    give the closed-form run."""
    import proxsuite

    law = LAWS[name]
    closed = Controller(scara, law)
    qp = Controller(scara, law, TorqueQP())
    step_cf = control_step(payload_plant, closed, 1e-3)
    step_qp = control_step(payload_plant, qp, 1e-3)
    ref = Reference(*(_until(x, 1.0) for x in (stairway_reference.joints, stairway_reference.task)))
    cf = simulate(payload_plant, closed, ref)
    U = np.column_stack([ref.rows(), np.zeros((ref.joints.t.size, 11))])  # no noise on q, dq, f
    n = scara.n
    for k in range(0, ref.joints.t.size, 211):  # states the closed-form run went through
        x = np.concatenate([cf.q[k], cf.dq[k], cf.xc[k], np.zeros(3)])  # no force filter
        log_cf = np.array(step_cf(x, U[k])[1]).ravel()
        H, g, A, b, lb, ub = (np.array(v) for v in step_qp.terms(x, U[k])[:6])
        sol = proxsuite.proxqp.dense.solve(
            H, g.ravel(), A, b.ravel(), np.eye(2 * n), lb.ravel(), ub.ravel(), eps_abs=1e-12, eps_rel=0
        )
        assert log_cf[4 * n : 5 * n] == pytest.approx(cf.u[k], abs=1e-12)
        assert sol.x[n:] == pytest.approx(cf.u[k], abs=1e-8)  # u = B y + n + tau
    for solver in ("proxsuite", "casadi:proxqp"):
        run = simulate(payload_plant, Controller(scara, law, TorqueQP(solver=solver)), ref)
        assert np.abs(run.u - cf.u).max() < 1e-7 * max(1.0, np.abs(cf.u).max())
        assert sum(run.qp_status.values()) == ref.joints.t.size


def test_torque_qp_holds_tau_max_where_the_closed_form_exceeds_it(scara, stairway_reference):
    tau_max = np.array([0.5, 0.2, 150.0, 10.0])  # the first 3 s ask for up to 0.77 and 0.3 N m
    plant = Plant.with_payload(scara, Payload(4.0), tau_max=tau_max)
    limits = replace(scara.limits, tau_max=tau_max)
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    qp = simulate(plant, Controller(scara, law, TorqueQP(), limits), stairway_reference)
    cf = simulate(plant, Controller(scara, law, limits=limits), stairway_reference)
    assert np.all(np.abs(qp.u) <= tau_max * (1 + 1e-9))
    assert np.any(np.abs(cf.u) > tau_max * 1.05)  # the closed form asks for more than the motors give
    assert np.all(np.abs(cf.tau) <= tau_max * (1 + 1e-12))  # and the plant saturates
    e = lambda log: np.linalg.norm(log.q_d - log.q, axis=1).max()  # noqa: E731
    assert e(qp) < e(cf)


def test_adaptive_lyapunov_function_decreases_and_the_payload_is_found(scara, payload_plant, stairway_reference):
    """V = 1/2 sigma^T B sigma + e^T Lambda K_D e + 1/2 pi~^T K_pi pi~ (Siciliano et al. 2009,
    Eq. 8.100) never increases (beyond the 1 kHz hold) and m_l4 reaches 1 kg + 4 kg within 2 %."""
    controller = Controller(scara, Adaptive(Lambda=20.0, K_D=[200, 60, 200, 2], adapt=("m_l4",), K_pi=0.01))
    log = simulate(payload_plant, controller, stairway_reference)
    i = scara.pi_names.index("m_l4")
    e, de = log.q_d - log.q, stairway_reference.joints.dq - log.dq
    sigma = de + 20.0 * e
    B = payload_plant.robot.mass_matrix(log.q)
    pi_err = log.xc[:, i] - payload_plant.robot.pi[i]
    V = 0.5 * np.einsum("ki,kij,kj->k", sigma, B, sigma) + np.einsum("ki,i,ki->k", e, 20.0 * controller.law.K_D, e)
    V += 0.5 * 0.01 * pi_err**2
    # non-increasing up to the hold: for the first few periods pi_hat still lags sigma by one
    # step and V rises by O(dt^2) per step (0.09 % of V0 here), then it falls monotonically
    assert np.diff(V).max() < 1e-3 * V[0] and V.max() < 1.005 * V[0]
    assert np.all(np.diff(V[10:1000]) < 0)
    assert V[-1] < 1e-6 * V[0]
    assert log.xc[-1, i] == pytest.approx(5.0, rel=0.02)
    t_found = log.t[np.argmax(np.abs(pi_err) < 0.08)]
    assert t_found < 1.0


def test_robust_term_bounds_the_error_that_plain_computed_torque_leaves(scara, payload_plant, stairway_reference):
    diag = Model("diagonal")
    ct = simulate(
        payload_plant, Controller(scara, InverseDynamics(model=diag, K_P=2500.0, K_D=100.0)), stairway_reference
    )
    law = Robust(model=diag, K_P=2500.0, K_D=100.0, rho=10.0, epsilon=0.1)
    robust = simulate(payload_plant, Controller(scara, law), stairway_reference)
    e = lambda log: np.linalg.norm(log.q_d - log.q, axis=1)[log.t >= 1.0].max()  # noqa: E731
    assert e(robust) < 0.5 * e(ct)
    assert e(robust) < 1e-3


def test_robust_law_is_the_textbook_unit_vector_law(scara):
    """Q solves the Lyapunov equation and gives z = (K_P e + K_D de)/2; w = rho z/|z| outside
    the boundary layer, rho z/epsilon inside."""
    import casadi as ca

    from workbench.controllers.laws import ControlState
    from workbench.tasks import REFERENCE

    law = Robust(K_P=[2500.0, 900.0, 400.0, 100.0], K_D=[100.0, 60.0, 40.0, 20.0], rho=10.0, epsilon=0.5).bind(scara)
    Q21, Q22 = law.lyapunov()
    assert Q21 == pytest.approx(np.diag(law.K_P) / 2, abs=1e-9)
    assert Q22 == pytest.approx(np.diag(law.K_D) / 2, abs=1e-9)
    e, de = ca.SX.sym("e", 4), ca.SX.sym("de", 4)
    zero = ca.SX.zeros(4)
    s = ControlState(zero, zero, e, de, zero, REFERENCE.split(ca.SX.zeros(REFERENCE.size)), ca.SX.zeros(3), zero)
    w_fn = ca.Function("w", [e, de], list(law.unit_vector(s)))
    for scale in (1e-4, 1e-1):
        e0, de0 = scale * np.array([1.0, -2.0, 0.5, 3.0]), scale * np.array([-1.0, 0.3, 2.0, 0.1])
        w, z = (np.array(v).ravel() for v in w_fn(e0, de0))
        z_want = (law.K_P * e0 + law.K_D * de0) / 2
        assert z == pytest.approx(z_want, rel=1e-12)
        norm = np.linalg.norm(z_want)
        want = 10.0 * z_want / (norm if norm >= 0.5 else 0.5)
        assert w == pytest.approx(want, rel=1e-12)


def test_simulation_errors_name_the_time_and_the_joint(scara, payload_plant, stairway_reference):
    with pytest.raises(SolverError, match=r"diverged at t = 0\.0\d\d s \(joint theta4\)"):
        simulate(payload_plant, Controller(scara, Adaptive(K_D=200.0, adapt=("m_l4",))), stairway_reference)
    with pytest.raises(WorkbenchError, match="K_pi must be positive definite") as exc:
        Controller(scara, Adaptive(K_pi=[1.0, -1.0], adapt=("m_l4", "m_l3")))
    assert exc.value.key == "K_pi"
    with pytest.raises(WorkbenchError, match="names of scara's parameters") as exc:
        Controller(scara, Adaptive(adapt=("m_l9",)))
    assert exc.value.key == "adapt[0]"
    with pytest.raises(WorkbenchError, match="a number or a list of 4 numbers"):
        Controller(scara, InverseDynamics(K_P=[1.0, 2.0]))
    with pytest.raises(WorkbenchError, match="numbers > 0"):
        Controller(scara, InverseDynamics(K_D=-1.0))
    with pytest.raises(WorkbenchError, match="integer >= 1"):
        Plant(scara, substeps=0)


def test_friction_enters_the_plant_as_viscous_and_smoothed_coulomb_torques(scara, stairway_reference):
    """With friction on, the logged rows satisfy B ddq + C dq + g = tau - F_v dq - F_c tanh(dq / v_c)."""
    from workbench.controllers.plant import Friction

    friction = Friction(viscous=np.array([2.0, 1.0, 5.0, 0.01]), coulomb=np.array([0.5, 0.3, 2.0, 0.005]))
    plant = Plant.with_payload(scara, Payload(4.0), friction=friction)
    log = simulate(plant, Controller(scara, InverseDynamics()), stairway_reference)
    robot = plant.robot
    for k in range(100, log.t.size, 331):
        q, dq = log.q[k], log.dq[k]
        lhs = robot.mass_matrix(q) @ log.ddq[k] + robot.coriolis(q, dq) @ dq + robot.gravity(q)
        rhs = log.tau[k] - friction.viscous * dq - friction.coulomb * np.tanh(dq / friction.smoothing)
        assert lhs == pytest.approx(rhs, abs=1e-9 * max(1.0, np.abs(rhs).max()))
    assert plant.effects == ["payload", "friction"]


def test_sensor_noise_is_seeded_and_reaches_the_controller_only(scara, payload_plant, stairway_reference):
    noisy = replace(payload_plant, noise_q=1e-4, noise_dq=1e-3, seed=7)
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    a = simulate(noisy, Controller(scara, law), stairway_reference)
    b = simulate(noisy, Controller(scara, law), stairway_reference)
    c = simulate(replace(noisy, seed=8), Controller(scara, law), stairway_reference)
    clean = simulate(payload_plant, Controller(scara, law), stairway_reference)
    assert np.array_equal(a.tau, b.tau) and not np.array_equal(a.tau, c.tau)
    # the noise enters the torque through the gains: u - u_clean ~ B (K_P n_q + K_D n_dq)
    assert 1e-3 < np.std(a.u[:, 2] - clean.u[:, 2]) < 10.0
    e = np.linalg.norm(a.q_d - a.q, axis=1)
    assert e.max() < 1e-3  # the plant's own state carries no noise: the error stays small
    assert noisy.effects == ["payload", "noise"]


def test_a_reference_through_a_singularity_is_refused(scara):
    joints = sine_joints([0.2, 1.0, 0.4, 0.0], [0.3, 0.4, 0.1, 0.5], 0.5, 0.1)
    bad = replace(joints, dq=joints.dq.copy())
    bad.dq[40, 1] = np.nan  # what the closed-form IK gives at a singular sample
    ok = Reference.from_joints(scara, joints)
    with pytest.raises(WorkbenchError, match=r"not finite at t = 0\.040 s \(the path passes a kinematic singularity"):
        Reference(bad, ok.task)
    with pytest.raises(WorkbenchError, match="same times"):
        Reference(joints, _until(ok.task, 0.05))


@needs_compiler
def test_compiled_loop_gives_the_interpreted_numbers_and_is_cached(scara, payload_plant, monkeypatch, tmp_path, capsys):
    import workbench.compiled as comp

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    ref = Reference.from_joints(scara, sine_joints([0.2, 1.0, 0.4, 0.0], [0.3, 0.4, 0.1, 0.5], 0.5, 0.3))
    controller = Controller(scara, Adaptive(K_D=[200, 60, 200, 2], adapt=("m_l4",), K_pi=0.1))
    interpreted = simulate(payload_plant, controller, ref)
    compiled = simulate(payload_plant, controller, ref, compiled=True)
    for name in ("q", "dq", "ddq", "tau", "xc"):
        assert np.abs(getattr(compiled, name) - getattr(interpreted, name)).max() < 1e-12
    assert compiled.compiled is True and simulate(payload_plant, controller, ref, compiled=False).compiled is False
    libraries = sorted(tmp_path.glob("*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    simulate(payload_plant, controller, ref, compiled=True)  # loaded from the cache, not rebuilt
    assert sorted(tmp_path.glob("*.so")) == libraries and libraries[0].stat().st_mtime_ns == stamp
    # without a C compiler: interpreted, and one line says so
    monkeypatch.setattr(comp, "compiler", lambda: None)
    monkeypatch.setattr(comp, "_warned", [])
    again = simulate(payload_plant, controller, ref, compiled=True)
    assert np.array_equal(again.q, interpreted.q) and again.compiled is False  # the log says what ran
    assert capsys.readouterr().err.count("no C compiler found") == 1


def test_robust_and_operational_laws_check_their_values(scara):
    with pytest.raises(WorkbenchError, match="a number > 0") as exc:
        Robust(rho=0.0)
    assert exc.value.key == "rho"
    with pytest.raises(WorkbenchError, match="a number >= 0") as exc:
        Robust(epsilon=-0.1)
    assert exc.value.key == "epsilon"
    Robust(epsilon=0.0)  # the discontinuous law is allowed
    with pytest.raises(WorkbenchError, match=r"K_D\^2 > K_P") as exc:
        Controller(scara, Robust(K_P=2500.0, K_D=40.0))
    assert exc.value.key == "K_D"
    with pytest.raises(WorkbenchError, match="as many task components as joints") as exc:
        Controller(scara, OperationalInverseDynamics(task=("x", "y", "z")))
    assert exc.value.key == "task"
    law = Controller(scara, OperationalInverseDynamics(K_P=[1.0, 2.0, 3.0, 4.0])).law
    assert law.gains()["K_P"] == [1.0, 2.0, 3.0, 4.0] and law.gains()["task"] == ["x", "y", "z", "phi"]


def test_the_thinnest_stable_boundary_layer_divides_smooth_from_chattering_torques(scara, stairway_spec, stairway_task):
    """The robust law with an exact model on 1 s of the stairway at 1 kHz: a boundary layer
    10 % thicker than :meth:`Robust.thinnest_layer` gives smooth torques, 10 % thinner makes
    the discrete loop unstable inside the layer and the torques chatter (over 100x the total
    variation); a problem that asks for such a layer is warned at read, not refused."""
    from workbench.controllers.laws import Model, Robust
    from workbench.controllers.plant import Plant
    from workbench.controllers.sim import Reference, simulate
    from workbench.controllers.step import Controller
    from workbench.ocp.joints import task_to_joints
    from workbench.solve import read

    spec, task = stairway_spec, stairway_task.until(1.0)
    ref = Reference(task_to_joints(scara, spec.path, task, spec.elbow, spec.limits, singular_ok=True), task)
    law = lambda eps: Robust(model=Model("nominal"), K_P=2500.0, K_D=100.0, rho=10.0, epsilon=eps)  # noqa: E731
    thinnest = law(1.0).bind(scara).thinnest_layer(1e-3)
    assert thinnest == pytest.approx(0.2632, abs=1e-4)  # rho K_D dt / (2 (2 - K_D dt)): the velocity gain alone
    assert thinnest == pytest.approx(10.0 * 100.0 * 1e-3 / (2 * (2 - 100.0 * 1e-3)), rel=1e-11)  # found to 1e-12
    variation = {}
    for factor in (0.9, 1.1):
        log = simulate(Plant(scara), Controller(scara, law(factor * thinnest)), ref, q0=ref.joints.q[0] + 0.01)
        variation[factor] = np.abs(np.diff(log.u[:, 0])).sum()
    assert variation[0.9] > 100 * variation[1.1]
    job = read(PROBLEMS / "robust-eps-small.toml")  # epsilon = 0.1
    assert job.notes == (
        "control: epsilon = 0.1 is below 0.263, the thinnest boundary layer the 1 ms loop keeps stable"
        " with an exact model (gain rho/epsilon): the torques will chatter",
    )
    (note,) = read(PROBLEMS / "robust-eps-large.toml").notes  # epsilon = 10; its comparison asks for 0.1
    assert note.startswith("control: compare[0].epsilon = 0.1 is below 0.263")


def test_the_sampled_loops_radius_is_the_held_acceleration_maps_and_the_layer_scales_both_gains(scara):
    """Undamped, the held-acceleration map [[1 - k h^2/2, h], [-k h, 1]] has |lambda| =
    sqrt(det) = sqrt(1 + k h^2 / 2) (complex pair); the shipped PD at 1 ms is stable (< 1);
    inside a robust boundary layer the loop's gains are K + dw/d(e, de) of the law's own
    unit-vector term, which layer_radius's scaling must equal."""
    import casadi as ca

    from workbench.controllers.laws import ControlState, Robust, sampled_radius

    for k, h in ((2500.0, 1e-3), (400.0, 5e-3)):
        assert sampled_radius([k], [0.0], h) == pytest.approx(np.sqrt(1 + k * h**2 / 2), rel=1e-12)
    assert 0.9 < sampled_radius([2500.0] * 4, [100.0] * 4, 1e-3) < 1
    law = Robust(K_P=2500.0, K_D=100.0, rho=10.0, epsilon=0.5).bind(scara)
    e, de = ca.SX.sym("e", 4), ca.SX.sym("de", 4)
    zero = ca.SX.zeros(4)
    s = ControlState(q=zero, dq=zero, q_d=e, dq_d=de, ddq_d=zero, ref=None, f=ca.SX.zeros(3), xc=ca.SX.zeros(0))
    w, _ = law.unit_vector(s)
    small = [1e-5] * 4  # |z| inside the layer
    We = np.array(ca.Function("we", [e, de], [ca.jacobian(w, e)])(small, small))
    Wde = np.array(ca.Function("wde", [e, de], [ca.jacobian(w, de)])(small, small))
    assert np.allclose(We, np.diag(np.diag(We))) and np.allclose(Wde, np.diag(np.diag(Wde)))
    gains = sampled_radius(law.K_P + np.diag(We), law.K_D + np.diag(Wde), 1e-3)
    assert law.layer_radius(0.5, 1e-3) == pytest.approx(gains, rel=1e-12)
