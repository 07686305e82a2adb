"""The step contract: a torque resolver is one registered class that problem files pick by
name and that sim, compare and codegen run; sim, codegen and the live page apply the same
controller Function."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np
import pytest

from tests.helpers import PROBLEMS, needs_compiler
from workbench.cli import main
from workbench.controllers.resolvers import TORQUE_RESOLVERS, ClosedForm, TorqueResolver
from workbench.controllers.sim import Reference, log_layout, simulate, state_layout
from workbench.controllers.step import reference_row
from workbench.ocp.resolution import ResolverContext
from workbench.problem import read_problem_file
from workbench.solve import read_specs

TAU_MAX = [3.0, 2.0, 150.0, 0.02]  # below the stairway's peaks (4.1, 3.5, 79, 0.025 N m, N) but on d3 (gravity)


@dataclass(frozen=True)
class Clipped(TorqueResolver):
    """Test only: the closed-form torque clipped at the torque limit the context passes in."""

    name: ClassVar[str] = "clipped_test"

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        (limit,) = [lim for lim in ctx.limits if lim.quantity == "torque"]
        t = ca.DM(limit.tau_max)
        return ca.fmin(ca.fmax(ctx.command.torque(), -t), t)


@pytest.fixture
def clipped():
    TORQUE_RESOLVERS.register(Clipped)
    yield Clipped
    TORQUE_RESOLVERS.pop(Clipped.name)


def _problem(tmp_path, resolver: str):
    text = (PROBLEMS / "ct-joint.toml").read_text().replace('resolver = "closed_form"', f'resolver = "{resolver}"')
    text = text.replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"\nrate = 250.0')  # 7.5k steps
    text = text.replace("[control.plant]\n", f"[control.plant]\ntau_max = {TAU_MAX}\n")
    path = tmp_path / "p.toml"
    path.write_text('[output]\nlimits = "report"\n' + text)
    return path


def test_a_resolver_registered_from_a_test_is_picked_by_name_and_run_by_sim(clipped, tmp_path):
    """The sim's commanded torque is the closed form's at the same states, clipped by numpy."""
    path = _problem(tmp_path, "clipped_test")
    robot, specs = read_specs(read_problem_file(path, (PROBLEMS,)))
    spec = specs["control"]
    run = spec.main
    assert isinstance(run.controller.resolver, Clipped) and run.label == "inverse_dynamics/clipped_test"
    joints = specs["plan"].path.sample(specs["plan"].rate)
    from workbench.ocp.joints import task_to_joints

    plan = specs["plan"]
    reference = Reference(task_to_joints(robot, plan.path, joints, plan.elbow, plan.limits), joints)
    log = simulate(spec.plant, run.controller, reference)
    free = run.controller.__class__(robot, run.controller.law, ClosedForm(), run.controller.limits)
    f = free.step(reference.dt, spec.plant).function
    x = np.column_stack([log.q, log.dq, log.xc, log.f])
    r = reference.rows()
    tau, _ = f.map(len(x))(x.T, r.T)
    expected = np.clip(np.array(tau).T, -np.array(TAU_MAX), TAU_MAX)
    assert np.abs(log.u - expected).max() <= 1e-12 * np.abs(expected).max()
    clipped_rows = np.isclose(np.abs(log.u), TAU_MAX, rtol=0, atol=1e-12).any(axis=1)
    assert clipped_rows.sum() > 10  # the clip is active, so the test tells the two resolvers apart


@pytest.mark.e2e
def test_the_registered_resolver_runs_in_compare_and_codegen_and_an_unknown_name_lists_them(clipped, tmp_path, capsys):
    path = _problem(tmp_path, "clipped_test")
    out = tmp_path / "cmp"
    assert main(["compare", str(path), "--out", str(out), "--no-plots", "--include", str(PROBLEMS)]) == 0
    runs = json.loads((out / "compare.json").read_text())
    assert list(runs)[:2] == ["inverse_dynamics/clipped_test", "inverse_dynamics/qp"]
    assert max(runs["inverse_dynamics/clipped_test"]["max_abs_tau"][i] - TAU_MAX[i] for i in range(4)) <= 1e-9
    bad = _problem(tmp_path, "nosuch")
    capsys.readouterr()
    assert main(["solve", str(bad), "--out", str(tmp_path / "x"), "--include", str(PROBLEMS)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "control.resolver: expected one of 'closed_form', 'qp', 'mpc', 'clipped_test'" in err[0], (
        err
    )


@pytest.mark.e2e
@needs_compiler
def test_codegen_exports_the_registered_resolver(clipped, tmp_path):
    path = _problem(tmp_path, "clipped_test")
    out = tmp_path / "gen"
    assert main(["codegen", str(path), "--out", str(out), "--include", str(PROBLEMS)]) == 0
    layout = json.loads((out / "layout.json").read_text())
    rng = np.random.default_rng(3)
    K = 40
    x = np.column_stack([rng.uniform(-1, 1, (K, 8)), np.zeros((K, len(layout["x"]) - 8))])
    u = rng.normal(scale=3.0, size=(K, len(layout["u"])))
    text = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([x, u])) + "\n"
    run = subprocess.run([str(out / "driver")], input=text, capture_output=True, text=True, check=True)
    got = np.loadtxt(run.stdout.splitlines(), delimiter=",").reshape(K, -1)[:, :4]
    robot, specs = read_specs(read_problem_file(path, (PROBLEMS,)))
    c = specs["control"].main.controller
    free = c.__class__(robot, c.law, ClosedForm(), c.limits).step(1e-3, specs["control"].plant).function
    expected = np.clip(np.array(free.map(K)(x.T, u.T)[0]).T, -np.array(TAU_MAX), TAU_MAX)
    assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()
    assert np.isclose(np.abs(got), TAU_MAX).any()


@pytest.mark.e2e
@needs_compiler
def test_sim_codegen_and_the_live_page_apply_the_same_controller_function(tmp_path):
    """impedance-plane: the simulator's commanded torque on its own states, the generated
    C on those rows and the live page's loop all equal the controller's step Function."""
    from workbench.app import ImpedanceSim

    problem = PROBLEMS / "impedance-plane.toml"
    robot, specs = read_specs(read_problem_file(problem))
    spec, plan = specs["control"], specs["plan"]
    controller, dt = spec.main.controller, 1.0 / plan.rate
    f = controller.step(dt, spec.plant).function
    from workbench.ocp.joints import task_to_joints

    task = plan.path.sample(plan.rate)
    reference = Reference(task_to_joints(robot, plan.path, task, plan.elbow, plan.limits), task)
    log = simulate(spec.plant, controller, reference)
    rows = np.arange(0, log.t.size, 97)
    x = np.column_stack([log.q, log.dq, log.xc, log.f])[rows]
    r = reference.rows()[rows]
    tau = np.array(f.map(rows.size)(x.T, r.T)[0]).T
    scale = np.abs(tau).max()
    assert np.abs(log.u[rows] - tau).max() <= 1e-12 * scale  # sim
    assert (log.f[rows] != 0).any(axis=1).sum() > 5  # rows in contact: the force reading matters
    out = tmp_path / "gen"
    assert main(["codegen", str(problem), "--out", str(out)]) == 0
    text = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([x, r])) + "\n"
    run = subprocess.run([str(out / "driver")], input=text, capture_output=True, text=True, check=True)
    got = np.loadtxt(run.stdout.splitlines(), delimiter=",").reshape(rows.size, -1)[:, : robot.n]
    assert np.abs(got - tau).max() <= 1e-12 * scale  # codegen
    sim = ImpedanceSim(problem)  # the live page's loop, from the plan's start
    for _ in range(20):
        sim.advance()
    state = sim.x.copy()
    F = sim._step_function(sim.gains)
    _, logs = F(state, np.tile(sim._row(state[: robot.n], sim.target), (sim.steps, 1)).T)
    nc = controller.law.state_size(robot)
    xs = state_layout(robot.n, nc).split(state)
    parts = log_layout(robot.n, nc).split(np.asarray(logs)[:, 0])  # the frame's first period
    assert (parts["f"] != 0).any()  # pressed into the plane after 20 frames
    x_app = np.concatenate([xs["q"], xs["dq"], xs["xc"], parts["f"]])
    r_app = sim._row(state[: robot.n], sim.target)[: reference_row(robot.n).size]
    tau_app = np.array(f(x_app, r_app)[0]).ravel()
    assert np.abs(parts["u"] - tau_app).max() <= 1e-12 * max(1.0, np.abs(tau_app).max())  # the live page


def test_the_step_names_each_input_by_what_it_feeds(scara):
    """layout.json's names, checked on computed torque ``u = B (ddq_d + K_D (dq_d - dq) +
    K_P (q_d - q)) + n``: a unit change of the entry named ``ddq_d_j``, ``dq_d_j``, ``q_d_j``
    moves u by B e_j, K_D_j B e_j, K_P_j B e_j (the law is linear in them), and u is the law
    in numpy reading x and r by those names; a window of two rows names each row's ``@w``."""
    from workbench.controllers.laws import InverseDynamics
    from workbench.controllers.plant import Plant
    from workbench.controllers.step import Controller

    K_P, K_D = np.array([100.0, 200.0, 300.0, 400.0]), np.array([10.0, 20.0, 30.0, 40.0])
    controller = Controller(scara, InverseDynamics(K_P=K_P, K_D=K_D))
    step = controller.step(1e-3, Plant(scara))
    joints = tuple(scara.joint_names)
    names = step.names(joints, ())
    assert len(names["x"]) == step.x.size and len(names["r"]) == step.r.size * step.window
    assert len(set(names["x"])) == len(names["x"]) and len(set(names["r"])) == len(names["r"])
    assert names["tau"] == [f"tau_{j}" for j in joints] and names["xc_next"] == []
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
    x = np.concatenate([q, dq, np.zeros(3)])
    r = rng.uniform(-1, 1, step.r.size)
    B = scara.mass_matrix(q)
    u0 = np.array(step.function(x, r)[0]).ravel()

    def law(x, r):  # computed torque in numpy, reading x and r by name
        at = lambda v, keys, k: np.array([v[keys.index(f"{k}_{j}")] for j in joints])  # noqa: E731
        qm, dqm = at(x, names["x"], "q"), at(x, names["x"], "dq")
        y = at(r, names["r"], "ddq_d") + K_D * (at(r, names["r"], "dq_d") - dqm) + K_P * (at(r, names["r"], "q_d") - qm)
        return scara.inverse_dynamics(qm, dqm, y)

    assert np.allclose(u0, law(x, r), rtol=1e-9)
    for j, joint in enumerate(joints):
        for name, gain in ((f"ddq_d_{joint}", 1.0), (f"dq_d_{joint}", K_D[j]), (f"q_d_{joint}", K_P[j])):
            moved = r.copy()
            moved[names["r"].index(name)] += 1.0
            du = np.array(step.function(x, moved)[0]).ravel() - u0
            assert np.allclose(du, gain * B[:, j], rtol=1e-9, atol=1e-9 * np.abs(B).max()), name
        moved = x.copy()  # the entries named q_j and dq_j are the measured joints
        moved[names["x"].index(f"q_{joint}")] += 0.1
        moved[names["x"].index(f"dq_{joint}")] -= 0.2
        assert np.allclose(np.array(step.function(moved, r)[0]).ravel(), law(moved, r), rtol=1e-9)
    assert names["x"][-3:] == ["f_x", "f_y", "f_z"]
    task = names["r"][3 * len(joints) :]  # the task reference: vectors indexed, scalars bare (plan.csv's phi)
    assert task[:3] == ["p[0]", "p[1]", "p[2]"] and task[-3:] == ["phi", "dphi", "ddphi"] and "R[2,2]" in task
    assert task.index("R[1,0]") == task.index("R[0,0]") + 1  # R column-major, as CasADi stores it
    from dataclasses import replace

    two = replace(step, window=2).names(joints, ())["r"]
    assert two == [f"{n}@{w}" for w in (0, 1) for n in names["r"]]


def test_the_qp_resolvers_position_gain_reaches_the_limit_it_keeps_and_y_names_its_parts(scara):
    """A torque QP's ``position_gain`` is the gain of the position limit the controller hands
    it (the default 0.5 only without one); y's layout is the torque then the law's state, as
    large as the step's outputs (the adaptive law carries one entry per adapted parameter)."""
    from workbench.controllers.laws import Adaptive, InverseDynamics
    from workbench.controllers.plant import Plant
    from workbench.controllers.resolvers import TorqueQP
    from workbench.controllers.step import Controller

    for resolver, gain in ((TorqueQP(position_gain=0.2), 0.2), (ClosedForm(), 0.5)):
        limits = {lim.name: lim for lim in Controller(scara, InverseDynamics(), resolver).limit_objects()}
        assert limits["position"].gain == gain and set(limits) == {"torque", "position", "velocity"}
        assert np.array_equal(limits["torque"].tau_max, scara.limits.tau_max)
    adaptive = Controller(scara, Adaptive(adapt=("m_l4", "I_l4")))
    step = adaptive.step(1e-3, Plant(scara))
    assert step.y.sizes == {"tau": 4, "xc_next": scara.pi.size}  # the whole estimate, two entries of it adapting
    assert [step.function.numel_out(i) for i in range(2)] == [4, scara.pi.size]
