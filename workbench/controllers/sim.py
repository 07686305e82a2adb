r"""The closed loop: a controller drives the plant along a reference, in one CasADi graph.

At each control instant (the reference's rate, zero-order hold) the controller reads the
measured state (the true one plus seeded noise), its law makes a
:class:`~workbench.controllers.laws.Command` and its torque resolver a torque; the plant
applies it (saturated where it saturates) for one period, integrated by RK4 with
``plant.substeps`` steps (or by CVODES for a reference run). A closed-form resolver makes
the whole loop one expression, run as chained ``mapaccum`` chunks; a QP resolver runs
through :mod:`workbench.ocp.stepping` (proxsuite kept warm, a qpsolvers backend, or a
CasADi conic plugin inside the graph).

Each log row holds the state at the start of the period and what acts during it: the
plant's acceleration ``ddq`` under the applied torque ``tau`` and the contact force ``f``,
so that ``B ddq + C dq + g = tau + J_p^T f`` holds on every row for the plant's
parameters (friction off).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..errors import SolverError, WorkbenchError
from ..ocp.stepping import DIVERGED, QPStep, blocking_bound, run_loop, runaway
from ..robots import Robot
from ..tasks import REFERENCE, Layout, wrap, yaw
from ..trajectory import JointTrajectory, TaskTrajectory
from .parameters import Parameters
from .parameters import of as of_loop
from .plant import Plant
from .step import Controller, ControllerStep, reference_row, step_outputs

INTEGRATORS = ("rk4", "cvodes")


@dataclass(frozen=True)
class Reference:
    """The motion to track, sampled at the control rate: the joint trajectory and the task
    trajectory it comes from (same times)."""

    joints: JointTrajectory
    task: TaskTrajectory

    def __post_init__(self) -> None:
        t = self.joints.t
        if t.size < 2 or self.task.t.shape != t.shape or not np.allclose(self.task.t, t):
            raise WorkbenchError("the joint and task references need the same times (at least two)", "control")
        dt = np.diff(t)
        if not np.allclose(dt, dt[0], rtol=1e-6, atol=1e-12):
            raise WorkbenchError("the reference must be sampled at a fixed rate", "control")
        j = self.joints
        bad = ~np.isfinite(np.column_stack([j.q, j.dq, j.ddq])).all(axis=1)
        if bad.any():
            raise WorkbenchError(
                f"the joint reference is not finite at t = {t[int(np.argmax(bad))]:.3f} s "
                "(the path passes a kinematic singularity there)",
                "control",
            )

    @classmethod
    def from_joints(cls, robot: Robot, joints: JointTrajectory) -> Reference:
        """A joint trajectory with the task trajectory it makes (forward kinematics: velocity
        ``J dq``, acceleration ``J ddq + dJ dq``), for tracking joint motion without a plan."""
        T, J = robot.kinematics(joints.q)
        v = np.einsum("nij,nj->ni", J, joints.dq)
        a = np.einsum("nij,nj->ni", J, joints.ddq) + robot.jdot_dq(joints.q, joints.dq)
        task = TaskTrajectory(
            t=joints.t,
            p=T[:, :3, 3],
            dp=v[:, :3],
            ddp=a[:, :3],
            R=T[:, :3, :3],
            omega=v[:, 3:],
            domega=a[:, 3:],
            phi=np.unwrap(yaw(T[:, :3, :3])),
            dphi=v[:, 5],
            ddphi=a[:, 5],
        )
        return cls(joints, task)

    @property
    def dt(self) -> float:
        return float(np.mean(np.diff(self.joints.t)))

    def rows(self) -> np.ndarray:
        """(N, 3n + REFERENCE.size) input rows. The accelerations are the mean over the hold
        period that starts at each sample, the change of velocity over it divided by dt
        (exact through the jumps of trapezoidal profiles): the torque computed at t_k acts
        until t_k+1, and feeding ddq_d(t_k) alone lags the reference by half a period (an
        error of jerk dt / (2 K_P))."""
        j, dt = self.joints, self.dt
        task = self.task.reference().copy()  # changed below; the trajectory keeps its own

        def mean(rate: np.ndarray, accel: np.ndarray) -> np.ndarray:
            return np.vstack([np.diff(rate, axis=0) / dt, accel[-1:]])

        for acc, vel in (("ddp", "dp"), ("domega", "omega"), ("ddphi", "dphi")):
            task[:, REFERENCE[acc]] = mean(task[:, REFERENCE[vel]], task[:, REFERENCE[acc]])
        return np.column_stack([j.q, j.dq, mean(j.dq, j.ddq), task])


def input_layout(n: int, window: int = 1) -> Layout:
    """One input row: joint reference, task reference, the ``window - 1`` reference rows that
    follow (for a resolver that looks ahead), measurement noise on [q, dq, f]."""
    ahead = (window - 1) * reference_row(n).size
    return Layout(q_d=n, dq_d=n, ddq_d=n, ref=REFERENCE.size, ahead=ahead, noise=2 * n + 3)


def windows(rows: np.ndarray, window: int) -> np.ndarray:
    """(N, window * m): each row followed by the ``window - 1`` next ones (the last held)."""
    if window == 1:
        return rows
    N = len(rows)
    return np.concatenate([rows[np.minimum(np.arange(N) + w, N - 1)] for w in range(window)], axis=1)


def log_layout(n: int, k: int, extra: dict[str, int] | None = None) -> Layout:
    """One log row (a law state of k entries; the plant's state past [q; dq] last, ``extra``:
    :attr:`~workbench.controllers.plant.Plant.extra`)."""
    return Layout(q=n, dq=n, ddq=n, tau=n, u=n, q_d=n, x=4, x_d=4, f=3, f_d=3, depth=1, xc=k, **(extra or {}))


@dataclass(frozen=True)
class SimLog:
    """A closed-loop run, sampled at the control instants t (N,) [s]: the state ``q, dq``,
    the plant's ``ddq`` under the applied torque ``tau`` (N, n), the commanded torque ``u``
    before saturation, the reference ``q_d``, the end-effector ``x`` and ``x_d`` (N, 4: x,
    y, z [m], phi [rad]), the contact force ``f`` (N, 3) [N] in the base frame, the desired
    force ``f_d`` (N, 3, zeros for laws without one), the penetration ``depth`` (N,) [m] into
    the first plane (0 in free space), the
    law's state ``xc`` (N, k) named ``xc_names`` (adaptive: pi_hat), the time per step [us]
    and the QP status counts."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    q_d: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    f: np.ndarray
    f_d: np.ndarray
    depth: np.ndarray
    xc: np.ndarray
    xc_names: tuple[str, ...]
    step_us: float
    qp_status: dict[str, int]
    solve_times: np.ndarray | None = None  # (N,) [s] per control step (MPC)
    iterations: np.ndarray | None = None  # (N,) SQP iterations (RTI) or NLP iterations per step (MPC)
    horizon: dict | None = None  # the MPC's shape, solver and mode
    predictions: dict | None = None  # {step k: (H, n) planned torques} at a few instants (MPC)
    theta: np.ndarray | None = None  # (N, m) motor positions of the elastic joints (link units)
    dtheta: np.ndarray | None = None  # (N, m) their rates
    elastic_joints: tuple[int, ...] = ()  # the joints theta's columns belong to
    compiled: bool = False  # the loop ran as compiled C (the file's choice, or where it pays)
    eta: np.ndarray | None = None  # (N, m) the flexible links' modal coordinates
    deta: np.ndarray | None = None  # (N, m) their rates
    tip: np.ndarray | None = None  # (N, k) each flexible link's tip deflection [m]
    flexible_links: tuple[int, ...] = ()  # the joints that move the flexible links (tip's columns)
    modal_energy: np.ndarray | None = None  # (N, k) each flexible link's modal energy [J]


def state_layout(n: int, nc: int, extra: dict[str, int] | None = None) -> Layout:
    """The loop's state: the plant's [q, dq] (and the rest of its state, ``extra``: the
    motors' [theta, dtheta] of elastic joints, the modes' [eta, deta] of flexible links),
    the law's state, the force sensor's filter."""
    return Layout(q=n, dq=n, **(extra or {}), xc=nc, f_s=3)


def measured(plant: Plant, q, dq, theta, dtheta, noise):
    """What the controller's encoders read: (q, dq, motor part) with the noise on the first
    two. A rigid plant: the joints. Elastic joints: their motors' theta, dtheta in place of
    q, dq ("motor" encoders), the links' ("link"), or the links' with the motors' as a part
    of their own ("both"). Flexible links: the joints; with a tip sensor, the part is the
    links' tip deflections and rates (theta, dtheta: the modal coordinates and rates)."""
    n = plant.robot.n
    q_m, dq_m, motor = q, dq, ca.SX.zeros(0)
    if plant.tips:  # the tip sensor: each flexible link's tip deflection and its rate
        T = ca.DM(plant.flexible.tip_matrix())
        motor = ca.vertcat(T @ theta, T @ dtheta)
    if plant.m:
        e = plant.elastic
        S = ca.DM(e.select())
        if e.encoders == "motor":
            q_m, dq_m = q + S.T @ (theta - S @ q), dq + S.T @ (dtheta - S @ dq)
        elif e.encoders == "both":
            motor = ca.vertcat(theta, dtheta)
    return q_m + noise[:n], dq_m + noise[n : 2 * n], motor


def _controller_inputs(plant: Plant, controller: Controller, x: ca.SX, u: ca.SX, dt: float):
    """What the controller step reads in the loop: (its x: the true state plus the seeded
    noise, the law's state and the force sensor's reading; its r: the reference row), and
    (q, dq, xc, parts of u, next force-filter state) of the loop."""
    n, nc = plant.robot.n, controller.state_size()
    xs = state_layout(n, nc, plant.extra).split(x)
    q, dq, xc = xs["q"], xs["dq"], xs["xc"]
    parts = input_layout(n, controller.window(dt)).split(u)
    noise = parts["noise"]
    f, _ = plant.contact(q, dq)
    reading, f_s_next = plant.force_sensor(f + noise[2 * n :], xs["f_s"], dt)
    extra = ("eta", "deta") if plant.modes else ("theta", "dtheta")
    q_m, dq_m, motor = measured(plant, q, dq, xs.get(extra[0]), xs.get(extra[1]), noise)
    x_c = ca.vertcat(q_m, dq_m, xc, reading, motor)
    r = ca.vertcat(parts["q_d"], parts["dq_d"], parts["ddq_d"], parts["ref"], parts["ahead"])
    return x_c, r, (x[: plant.state_size], xc, parts, f_s_next)


def _log_row(controller: Controller, plant: Plant, xp, xc, parts, u_cmd, tau) -> ca.SX:
    n = plant.robot.n
    q, dq = xp[:n], xp[n : 2 * n]
    _, ddq, f = plant.dynamics(xp, tau)
    if plant.modes:  # the true end effector: at the deflected chain's end
        T = plant.flexible.functions["fk"](ca.vertcat(q, xp[2 * n : 2 * n + plant.modes]))
    else:
        T = controller.robot.fn.fk(q)
    ref = REFERENCE.split(parts["ref"])
    phi_d = ref["phi"]
    phi = phi_d - wrap(phi_d - yaw(T[:3, :3]))  # the actual yaw, unwrapped like the reference
    f_d = ca.DM(controller.law.desired_force())
    depth = plant.environment.penetration(T[:3, 3])
    return ca.vertcat(
        q, dq, ddq, tau, u_cmd, parts["q_d"], T[:3, 3], phi, ref["p"], phi_d, f, f_d, depth, xc, xp[2 * n :]
    )


def _loop_symbols(plant: Plant, ctrl: ControllerStep, x: ca.SX) -> tuple[Plant, ca.SX, ca.SX]:
    """(the plant the loop integrates, the symbol p of the step's parameters, the loop's state
    [x; p]): where the step reads parameters, they ride at the end of the loop's state,
    unchanged from step to step, and the plant reads its own among them."""
    if ctrl.parameters is None:
        return plant, ca.SX(0, 1), x
    p = ctrl.parameters.symbol()
    return ctrl.parameters.plant(plant, p), p, ca.vertcat(x, p)


def _closed_form_step(
    plant: Plant, controller: Controller, dt: float, integrator: str, ctrl: ControllerStep, split: bool = False
) -> ca.Function:
    n, nc = plant.robot.n, controller.state_size()
    u = ca.SX.sym("u", input_layout(n, controller.window(dt)).size)
    x = ca.SX.sym("x", state_layout(n, nc, plant.extra).size)
    plant, p, x_loop = _loop_symbols(plant, ctrl, x)
    x_c, r, (xp, xc, parts, f_s_next) = _controller_inputs(plant, controller, x, u, dt)
    u_cmd, xc_next = ctrl.function(x_c, r) if ctrl.parameters is None else ctrl.function(x_c, r, p)
    xc_next = ca.vertcat(xc_next, f_s_next)
    tau = plant.applied(u_cmd)
    log = _log_row(controller, plant, xp, xc, parts, u_cmd, tau)
    if integrator == "rk4":
        x_next = ca.vertcat(plant.rk4(xp, tau, dt, split), xc_next, p)
        return ca.Function("control_step", [x_loop, u], [x_next, log])
    loop = ca.Function("controller", [x, u], [tau, xc_next, log])
    F = plant.cvodes(dt)
    X, U = ca.MX.sym("x", x.shape[0]), ca.MX.sym("u", u.shape[0])
    tau_m, xc_m, log_m = loop(X, U)
    xf = F(x0=X[: plant.state_size], p=tau_m)["xf"]
    return ca.Function("control_step_cvodes", [X, U], [ca.vertcat(xf, xc_m), log_m])


def _qp_step(plant: Plant, controller: Controller, dt: float, ctrl: ControllerStep, split: bool = False) -> QPStep:
    n, nc = plant.robot.n, controller.state_size()
    u = ca.SX.sym("u", input_layout(n, controller.window(dt)).size)
    x = ca.SX.sym("x", state_layout(n, nc, plant.extra).size)
    plant, p, x_loop = _loop_symbols(plant, ctrl, x)
    x_c, r, (xp, xc, parts, f_s_next) = _controller_inputs(plant, controller, x, u, dt)
    x_cp = ca.vertcat(x_c, p)  # the QP step's x: the controller's inputs and the parameters
    terms = ca.Function("qp_terms", [x_loop, u], ctrl.qp.terms(x_cp, r), ["x", "u"], ctrl.qp.terms.name_out())
    z = ca.SX.sym("z", ctrl.decision.size)
    y, _ = ctrl.qp.advance(x_cp, r, z)
    out = step_outputs(n, nc).split(y)
    u_cmd = out["tau"]
    tau = plant.applied(u_cmd)
    x_next = ca.vertcat(plant.rk4(xp, tau, dt, split), out["xc_next"], f_s_next, p)
    log = _log_row(controller, plant, xp, xc, parts, u_cmd, tau)
    advance = ca.Function("advance", [x_loop, u, z], [x_next, ca.densify(log)], ["x", "u", "z"], ["x_next", "log"])
    return QPStep.of(terms, advance)


@dataclass
class MPCLoop:
    """The closed loop of a stateful resolver, one control period a Python iteration (each
    step timed): ``inputs(x, u) -> (x_c, r)`` the controller's inputs from the loop's state
    and input row, ``step`` the controller's step, ``advance(x, u, tau, xc_next) -> (x_next,
    log)`` the plant over one period."""

    inputs: ca.Function
    step: object
    advance: ca.Function
    n: int

    def run(self, x0: np.ndarray, U: np.ndarray, instants: int = 5) -> tuple[np.ndarray, dict]:
        from ..batch import PinnedFunction

        pre, post = PinnedFunction(self.inputs), PinnedFunction(self.advance)
        x_c, r = pre.outputs
        x_next, row = post.outputs
        N = len(U)
        logs, times, its = np.empty((N, row.size)), np.empty(N), np.empty(N, dtype=int)
        keep = set(np.linspace(0, N - 1, instants).round().astype(int).tolist())
        predictions, status = {}, {}
        x = np.array(x0, dtype=float)
        t0 = time.perf_counter()
        for k in range(N):
            pre.inputs[0][:], pre.inputs[1][:] = x, U[k]
            pre()
            tau, xc_next = self.step(x_c, r, k)
            times[k], its[k] = self.step.info["solve_s"], self.step.info["iterations"]
            status[self.step.info["status"]] = status.get(self.step.info["status"], 0) + 1
            if k in keep:
                predictions[k] = self.step.planned_torques()
            post.inputs[0][:], post.inputs[1][:], post.inputs[2][:], post.inputs[3][:] = x, U[k], tau, xc_next
            post()
            logs[k] = row
            x = x_next.copy()
            if not np.all(np.isfinite(x)) or np.abs(x[: 2 * self.n]).max() > DIVERGED:
                logs[k + 1 :] = np.nan
                break
        step_us = (time.perf_counter() - t0) / N * 1e6
        mpc = {"solve_times": times, "iterations": its, "horizon": self.step.describe(), "predictions": predictions}
        return logs, {"step_us": step_us, "status": status, "mpc": mpc}


def mpc_loop(plant: Plant, controller: Controller, dt: float) -> MPCLoop:
    """The :class:`MPCLoop` of a controller whose resolver is stateful (MPC)."""
    from ..compiled import compiled

    ctrl = controller.step(dt, plant)
    n, nc = plant.robot.n, controller.state_size()
    nc_law = controller.law.state_size(controller.robot)
    u = ca.SX.sym("u", input_layout(n, controller.window(dt)).size)
    x = ca.SX.sym("x", state_layout(n, nc, plant.extra).size)
    x_c, r, (xp, xc, parts, f_s_next) = _controller_inputs(plant, controller, x, u, dt)
    # the window r is u's first entries (thousands): copied as one MX slice, not as SX scalars,
    # whose C took gcc 9.5 s to compile (the SCARA at 81 rows)
    sensed = ca.Function("mpc_sensed", [x, u], [ca.densify(x_c)])
    X, U = ca.MX.sym("x", x.shape[0]), ca.MX.sym("u", u.shape[0])
    assert ca.is_equal(r, u[: r.shape[0]], 1)  # input_layout puts the window first
    inputs = ca.Function("mpc_inputs", [X, U], [sensed(X, U), U[: r.shape[0]]])
    u_cmd, xc_next = ca.SX.sym("tau", n), ca.SX.sym("xc_next", nc)
    tau = plant.applied(u_cmd)
    log = _log_row(controller, plant, xp, xc[:nc_law], parts, u_cmd, tau)
    rest = ca.Function("mpc_log", [x, u, u_cmd, xc_next], [ca.densify(tau), ca.vertcat(xc_next, f_s_next), log])
    # the plant's RK4 substeps as one SX Function called substeps times: its C once, not
    # unrolled (the UR5's 4 substeps: 16 forward dynamics, 7 s of gcc)
    ns = xp.shape[0]  # the plant's state: [q; dq], and the motors' with elastic joints
    s, t = ca.SX.sym("x", ns), ca.SX.sym("tau", n)
    one = replace(plant, substeps=1)
    substep = ca.Function("plant_substep", [s, t], [one.rk4(s, t, dt / plant.substeps)])
    Uc, XC = ca.MX.sym("tau", n), ca.MX.sym("xc_next", nc)
    tau_m, tail, log_m = rest(X, U, Uc, XC)
    state = X[:ns]
    for _ in range(plant.substeps):
        state = substep(state, tau_m)
    advance = ca.Function("mpc_advance", [X, U, Uc, XC], [ca.vertcat(state, tail), log_m])
    return MPCLoop(compiled(inputs), ctrl.mpc, compiled(advance, bodies="O1"), n)


def control_step(
    plant: Plant,
    controller: Controller,
    dt: float,
    integrator: str = "rk4",
    split: bool = False,
    parameters: Parameters | None = None,
) -> ca.Function | QPStep:
    """One control period: a Function (x, u) -> (x_next, log) for a closed-form resolver, a
    :class:`~workbench.ocp.stepping.QPStep` for a QP resolver. ``split``: the plant's forward
    dynamics as calls (:meth:`~workbench.controllers.plant.Plant.rk4`), for a step that is
    compiled. ``parameters`` (:func:`workbench.controllers.parameters.of`; the rk4 plant):
    the gains, the models' pi and the planes' springs are read from the end of x (the
    state then is ``[x; p]``, p unchanged by a step), so that one step serves every value."""
    if integrator not in INTEGRATORS:
        raise WorkbenchError(f"expected one of {', '.join(INTEGRATORS)}, got {integrator!r}", "integrator")
    if controller.resolver.runs_as_qp and integrator != "rk4":
        raise WorkbenchError("the QP resolver runs with the rk4 plant only", "integrator")
    if parameters is not None and integrator != "rk4":
        raise WorkbenchError("the parameters of a loop are inputs with the rk4 plant only", "integrator")
    ctrl = controller.step(dt, plant, parameters)
    if ctrl.function is None:
        return _qp_step(plant, controller, dt, ctrl, split)
    return _closed_form_step(plant, controller, dt, integrator, ctrl, split)


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    q0: np.ndarray | None = None,
    integrator: str = "rk4",
    compiled: bool | None = None,
    parametric: bool = True,
) -> SimLog:
    """Run the closed loop along ``reference`` from ``q0`` (n,) at rest (default: the
    reference's start). ``compiled``: run the step as compiled C (:mod:`workbench.compiled`;
    the rk4 plant only); None (the default): where a C compiler is found and the loop is long
    enough to pay for compiling, or the library is cached
    (:func:`~workbench.ocp.stepping.worth_compiling`). ``parametric`` (the rk4 plant): the
    gains, pi and the planes' springs are inputs of the loop (:mod:`.parameters`), so a run
    with other values of them reuses the loop built (and compiled) before. Raises :class:`~workbench.errors.SolverError` naming the time and
    the joint where the simulation diverges or the time where the QP is infeasible."""
    n, robot = plant.robot.n, controller.robot
    if robot.n != n:
        raise WorkbenchError(f"the controller's robot has {robot.n} joints, the plant {n}", "control")
    dt = reference.dt
    t = reference.joints.t
    N = t.size
    law = controller.law
    model_pi = controller.model_pi(plant)
    q0 = reference.joints.q[0] if q0 is None else np.asarray(q0, dtype=float)
    xc0 = law.initial_state(robot, model_pi, q0)
    memory = np.zeros(controller.memory())  # a stateful resolver's warm start (zero: none yet)
    motors = np.zeros(0)
    if plant.m:  # the motors where they hold the links at rest at q0, against gravity
        Q = np.vstack([q0, reference.joints.q[:: max(1, N // 200)]])  # the configurations the run passes
        plant.elastic.check_period(plant.robot, Q, dt, plant.substeps)
        motors = np.concatenate([plant.elastic.equilibrium(plant.robot, q0), np.zeros(plant.m)])
    if plant.modes:  # the links at rest at q0, bent by gravity (the joints held)
        Q = np.vstack([q0, reference.joints.q[:: max(1, N // 200)]])
        plant.flexible.check_period(Q, dt, plant.substeps)
        motors = np.concatenate([plant.flexible.equilibrium(q0), np.zeros(plant.modes)])
    x0 = np.concatenate([q0, np.zeros(n), motors, xc0, memory, np.zeros(3)])
    rows = reference.rows()  # [q_d, dq_d, ddq_d, task reference] rows
    U = np.ascontiguousarray(np.column_stack([windows(rows, controller.window(dt)), plant.noise(N)]))
    layout = log_layout(n, xc0.size, plant.extra)
    joints = tuple(int(j) for j in plant.elastic.joints) if plant.m else ()
    if getattr(controller.resolver, "stateful", False):
        if integrator != "rk4":
            raise WorkbenchError("the MPC resolver runs with the rk4 plant only", "integrator")
        from .mpc import check_start

        check_start(controller, q0, np.zeros(n))
        mpc = mpc_loop(plant, controller, dt)
        mpc.step.time_of = lambda k: float(t[k])
        logs, extra = mpc.run(x0, U)
        _check_diverged(robot, t, logs)
        log = _sim_log(
            t, logs, layout, law.state_names(robot), extra["step_us"], extra["status"], joints, **extra["mpc"]
        )
        return _with_tips(plant, log)
    # one loop for all values of the parameters (a flexible plant's dynamics keep their numbers)
    theta = of_loop(controller, plant) if parametric and integrator == "rk4" and not plant.modes else None
    step = control_step(plant, controller, dt, integrator, split=integrator == "rk4", parameters=theta)
    if theta is not None:
        x0 = np.concatenate([x0, theta.values])
    fd = (plant.flexible.functions["forward"] if plant.modes else plant.robot.fn.forward_dynamics).n_instructions()
    body = step if not isinstance(step, QPStep) else step.advance
    expanded = (step.terms.n_instructions() if isinstance(step, QPStep) else 0) + body.n_instructions()
    expanded += (4 * plant.substeps + 1) * (fd - 1)  # the forward dynamics' calls, in full

    def infeasible(k: int, status: str, terms) -> SolverError:
        why = f"the torque QP is infeasible at t = {t[k]:.3f} s: {_blocking(robot, terms)}"
        return SolverError("control", status, why)

    def state_of(row: np.ndarray) -> np.ndarray:  # the loop's state x = [q, dq, xc, f_s] of a log row
        parts = layout.split(row)
        motors = [parts[k] for k in plant.extra]
        p = [theta.values] if theta is not None else []
        return np.concatenate([parts["q"], parts["dq"], *motors, parts["xc"], parts["f"], *p])

    logs, status, step_us, ran_compiled = run_loop(
        step,
        x0,
        U,
        solver=getattr(controller.resolver, "solver", "proxsuite"),
        eps_abs=getattr(controller.resolver, "eps_abs", 1e-9),
        on_fail=infeasible,
        state_of=state_of,
        scale=lambda logs: np.maximum(1.0, np.abs(logs[:, layout["u"]]).max(axis=1)),
        compiled=compiled if integrator == "rk4" else False,
        expanded=expanded,
    )
    _check_diverged(robot, t, logs)
    log = _sim_log(t, logs, layout, law.state_names(robot), step_us, status, joints, compiled=ran_compiled)
    return _with_tips(plant, log)


def _with_tips(plant: Plant, log: SimLog) -> SimLog:
    """The log with the flexible links' tip deflections and modal energies (none: as it is)."""
    if not plant.modes:
        return log
    arm = plant.flexible
    return replace(
        log,
        tip=arm.tip_deflection(log.eta),
        flexible_links=tuple(k.joint for k in arm.links),
        modal_energy=arm.modal_energy(log.eta, log.deta),
    )


def _sim_log(t, logs, layout, xc_names, step_us, status, joints=(), **mpc) -> SimLog:
    parts = layout.split(logs)
    if joints:
        mpc |= {"theta": parts["theta"], "dtheta": parts["dtheta"], "elastic_joints": joints}
    if "eta" in parts:
        mpc |= {"eta": parts["eta"], "deta": parts["deta"]}
    return SimLog(
        t=t,
        q=parts["q"],
        dq=parts["dq"],
        ddq=parts["ddq"],
        tau=parts["tau"],
        u=parts["u"],
        q_d=parts["q_d"],
        x=parts["x"],
        x_d=parts["x_d"],
        f=parts["f"],
        f_d=parts["f_d"],
        depth=parts["depth"][:, 0],
        xc=parts["xc"],
        xc_names=xc_names,
        step_us=step_us,
        qp_status=status,
        **mpc,
    )


def _check_diverged(robot: Robot, t: np.ndarray, logs: np.ndarray) -> None:
    n = robot.n
    state = logs[:, : 2 * n]
    bad = runaway(logs, state)
    if bad.any():
        k = int(np.argmax(bad))
        row = np.nan_to_num(state[k], nan=np.inf)
        j = int(np.argmax(np.abs(row[:n]) + np.abs(row[n:])))
        raise SolverError(
            "control",
            "diverged",
            f"the simulation diverged at t = {t[k]:.3f} s (joint {robot.joint_names[j]}); lower the gains or the "
            "time step",
        )


def _blocking(robot: Robot, fn) -> str:
    """Which bound the torque QP cannot meet: the largest excess of the solution without
    bounds (a contact-force row, or a joint's acceleration or torque bound)."""
    n = robot.n
    blk = blocking_bound(fn)
    i = blk.index
    if max(blk.excess, blk.row_excess) <= 1e-9 * max(1.0, np.abs(blk.z).max()):
        return "the solution without bounds breaks none of them: the solver's status says why (try eps_abs or another solver)"
    if blk.row_excess > blk.excess:
        return f"the contact force bound (f_max) would be exceeded: its row by {blk.row_excess:.4g}"
    what = "acceleration" if i < n else "torque"
    return (
        f"joint {robot.joint_names[i % n]} needs the {what} {blk.z[i]:.4g} outside [{blk.lb:.4g}, {blk.ub:.4g}] "
        f"({blk.limit} limit)"
    )
