"""The potentials stage (report Section 9): the end effector moves as a point mass in a field.

``[potentials]`` holds the field (``[[potentials.terms]]``, ``field``, ``damping``,
``mass``), the goal's motion (its term's centre, or ``goal_csv``), the start, the run's
length and rate, and the kinematic runs: the main one (``resolver`` and its options, as
in ``[ik]``) and ``[[potentials.compare]]``, each any second-order IK resolver. The
optional ``[potentials.control]`` runs the same field on the simulated plant through
operational-space inverse dynamics (keys as in ``[control]``).

The stage writes ik.csv (and sim.csv) with U and the goal per sample, and the
``potentials`` summary: the field, and per run the final distance to the goal, the closest
approach to each repulsive centre, where the run came to rest (a local minimum when that
is away from the goal), the energy drift of an undamped run, min w and the largest joint
rates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..checks import Violation, check_run
from ..controllers.laws import MODELS, Model, PotentialField
from ..controllers.sim import Controller, Reference
from ..errors import SolverError, WorkbenchError
from ..ocp.ik import IKResult, Scheme
from ..ocp.numerical_ik import position_ik
from ..ocp.potentials import (
    COORDINATES,
    Field,
    GaussianTerm,
    goal_trajectory,
    potential_law,
    released_deviation,
    simulate_point,
)
from ..ocp.resolvers import RESOLVERS
from ..problem import Table
from ..robots import Limits, Robot
from ..tasks import ERRORS, ROWS, TaskSpace, yaw
from ..trajectory import TaskTrajectory, sample_count
from .base import Context, Plot, Reading, Series, StageResult, joint_columns
from .runs import (
    ControlRun,
    IKRun,
    read_ik_resolver,
    read_integrator,
    read_limits,
    read_plant,
    read_torque_resolver,
    read_variants,
    sim_series,
)


@dataclass(frozen=True)
class Rest:
    """Thresholds of coming to rest: speed [m/s] and field force [N] below them, and a
    distance to the goal [m] within which the rest is the goal (else a local minimum)."""

    speed: float = 1e-3
    force: float = 1e-3
    goal: float = 0.01


@dataclass(frozen=True)
class PotentialsSpec:
    field: Field
    goal: TaskTrajectory  # the goal's motion on the field's coordinates, the start pose elsewhere
    goal_source: str
    q0: np.ndarray
    runs: tuple[IKRun, ...]  # the main run first
    limits: Limits
    control: ControlRun | None
    plant: object
    rest: Rest
    horizon: float = 0.1  # [s] of the point mass released from each run's state


def read_terms(t: Table, coordinates: tuple[str, ...]) -> tuple[tuple[GaussianTerm, ...], int]:
    """``[[potentials.terms]]`` and the index of the goal: the term marked ``goal = true``,
    else the only attractive one."""
    terms, marked = [], []
    m = len(coordinates)
    for i, tt in enumerate(t.tables("terms")):
        center = tt.vector("center", m)
        raw = tt.data.get("width")
        width = tt.vector("width", m, min=0.0, strict_min=True) if isinstance(raw, list) else None
        if width is None:
            width = tt.number("width", min=0.0, strict_min=True)
        with tt.checking():
            terms.append(GaussianTerm(center, tt.number("amplitude"), width))
        if tt.boolean("goal", False):
            if terms[-1].amplitude >= 0:
                raise tt.error("goal", "goal = true only on an attractive term (amplitude < 0)", True)
            marked.append(i)
        tt.finish()
    if not terms:
        raise t.error("terms", "at least one [[potentials.terms]]")
    attractive = [i for i, term in enumerate(terms) if term.attracts]
    if len(marked) > 1:
        raise t.error(f"terms[{marked[1]}].goal", f"one goal (terms[{marked[0]}] is the goal already)")
    if marked:
        return tuple(terms), marked[0]
    if not attractive:
        raise t.error("terms", "an attractive term (amplitude < 0): the goal the field pulls the end effector to")
    if len(attractive) > 1:
        raise t.error("terms", f"goal = true on one of the attractive terms {attractive} (which is the goal?)")
    return tuple(terms), attractive[0]


def read_goal(t: Table, field: Field, rate: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Sample times (N,) and the goal (N, m): fixed at its term's centre for ``duration`` [s],
    or along ``goal_csv`` (columns t and the field's coordinates), held after its end."""
    dt = 1.0 / rate
    if t.has("goal_csv"):
        path = t.path("goal_csv", "a CSV file")
        from ..csvdata import read_columns

        with t.checking():
            cols = read_columns(path, ["t", *field.coordinates], key="goal_csv")
        tc = cols["t"]
        if tc.size < 2:
            raise t.error("goal_csv", f"at least two rows in {path}", f"{tc.size}")
        if tc[0] < 0:
            raise t.error("goal_csv", f"times from 0 s in {path}", f"t = {tc[0]:.6g} s")
        given = t.has("duration")
        duration = t.number("duration", float(tc[-1]), min=0.0, strict_min=True)
        with t.checking():  # the CSV's last time sets the run's length unless duration does
            count = sample_count(
                duration,
                rate,
                "duration" if given else "goal_csv",
                None if given else f"the times of goal_csv at {rate:.6g} Hz",
            )
        times = np.arange(count) * dt
        goal = np.column_stack([np.interp(times, tc, cols[c]) for c in field.coordinates])
        return times, goal, str(path)
    duration = t.number("duration", min=0.0, strict_min=True)
    with t.checking():
        count = sample_count(duration, rate, "duration")
    times = np.arange(count) * dt
    return times, np.tile(field.goal_center, (times.size, 1)), "fixed"


def read_start(t: Table, robot: Robot) -> np.ndarray:
    """q0 (n,): ``q0``, or ``start`` (x, y, z[, phi]) through the closed-form IK."""
    if t.has("q0") and t.has("start"):
        raise t.error("start", "either start or q0, not both")
    if t.has("q0"):
        return t.vector("q0", robot.n)
    raw = t.data.get("start")
    start = t.vector("start", 4 if isinstance(raw, list) and len(raw) == 4 else 3)
    elbow = 1 if t.string("elbow", "up", choices=("up", "down")) == "up" else -1
    phi = float(start[3]) if start.size == 4 else 0.0
    with t.checking():
        return position_ik(robot).point(start[:3], phi, elbow, key="start")


def check_inside(t: Table, robot: Robot, field: Field, rest_pose: np.ndarray, goal: TaskTrajectory) -> None:
    """``inside_workspace = true``: every term's centre (the start pose on the other
    coordinates) and the goal's whole motion must lie in the robot's workspace."""
    ik = position_ik(robot)
    for i, term in enumerate(field.terms):
        pose = rest_pose.copy()
        for k, c in enumerate(field.coordinates):
            pose[COORDINATES.index(c)] = term.center[k]
        with t.checking():
            ik.point(pose[:3], pose[3], key=f"terms[{i}].center")
    if robot.analytic_ik is not None:
        _, inside = ik.solve(goal.p, goal.phi)
    else:  # the numerical IK point by point: at most 50 of the goal's samples
        picks = np.unique(np.linspace(0, goal.t.size - 1, 50).astype(int))
        inside = np.ones(goal.t.size, dtype=bool)
        for k in picks:
            try:
                ik.point(goal.p[k], goal.phi[k])
            except WorkbenchError:
                inside[k] = False
    if not inside.all():
        k = int(np.argmin(inside))
        raise t.error(
            "goal_csv",
            "a goal inside the workspace (inside_workspace = true)",
            f"{np.round(goal.p[k], 4).tolist()} at t = {goal.t[k]:.3f} s",
        )


def read_ik_run(t: Table, robot: Robot, field: Field, base: IKRun | None, label: str | None) -> IKRun:
    """A kinematic run: ``resolver`` (a second-order one) and its options, the ``task``
    (default: the field's coordinates) and ``K_P, K_D`` holding the task's other components."""
    b = base.scheme if base else None
    second = tuple(name for name, cls in RESOLVERS.items() if 2 in cls.orders)
    name = t.string("resolver", b.resolver.name if b else "pinv", choices=second)
    task = t.strings("task", list(b.task.components) if b else list(field.coordinates), choices=tuple(ROWS))
    with t.checking():
        space = TaskSpace(task)
        m = space.m
        gains = {
            k: t.vector_or_scalar(k, m, getattr(b.law, k) if b else d, min=0.0, strict_min=True)
            for k, d in (("K_P", 2500.0), ("K_D", 100.0))
        }
        law = potential_law(field, space.components, **gains)
    resolver = read_ik_resolver(t, name, b.resolver if b else None)
    with t.checking():
        scheme = Scheme(task=space, law=law, resolver=resolver)
        scheme.check(robot)
    return IKRun(label=label or name, scheme=scheme)


def read_control(t: Table, robot: Robot, field: Field) -> tuple[ControlRun, object]:
    """``[potentials.control]``: the field through operational-space inverse dynamics."""
    plant, tau_max = read_plant(t, robot)
    default_task = list(COORDINATES[: robot.n]) if robot.n <= 4 else None
    task = t.strings("task", default_task, choices=tuple(ROWS)) if default_task or t.has("task") else t.strings("task")
    model = Model(t.string("model", "true", choices=MODELS), t.number("model_scale", 1.0))
    K_P = t.vector_or_scalar("K_P", len(task), 400.0, min=0.0, strict_min=True)
    K_D = t.vector_or_scalar("K_D", len(task), 40.0, min=0.0, strict_min=True)
    resolver = read_torque_resolver(t, None)
    integrator = read_integrator(t, resolver)
    compiled = t.boolean("compiled") if t.has("compiled") else None
    label = t.string("label", f"control: potential/{resolver.name}")
    t.finish()
    with t.checking():
        law = PotentialField(model=model, field=field, task=tuple(task), K_P=K_P, K_D=K_D)
        limits = replace(robot.limits, tau_max=tau_max)
        controller = Controller(robot, law, resolver, limits)
    return ControlRun(label, controller, integrator, compiled), plant


class PotentialsStage:
    name = "potentials"
    needs = ()

    def read(self, t: Table, robot: Robot, reading: Reading) -> PotentialsSpec:
        coordinates = t.strings("field", ["x", "y", "z"], choices=COORDINATES)
        if len(set(coordinates)) != len(coordinates):
            raise t.error("field", "distinct coordinates", list(coordinates))
        terms, goal = read_terms(t, coordinates)
        with t.checking():
            field = Field(
                terms,
                goal=goal,
                damping=t.number("damping", 0.0, min=0.0),
                mass=t.number("mass", 1.0, min=0.0, strict_min=True),
                coordinates=coordinates,
            )
        rate = t.number("rate", 1000.0, min=0.0, strict_min=True)
        times, goal_xyz, source = read_goal(t, field, rate)
        q0 = read_start(t, robot)
        T0 = robot.fk(q0[None])[0]
        rest_pose = np.array([*T0[:3, 3], yaw(T0[None, :3, :3])[0]])
        with t.checking():
            goal_task = goal_trajectory(times, goal_xyz, rest_pose, coordinates)
        if t.boolean("inside_workspace", False):
            check_inside(t, robot, field, rest_pose, goal_task)
        main = read_ik_run(t, robot, field, None, t.string("label", None) if t.has("label") else None)
        runs = [main, *read_variants(t, main, lambda c, label: read_ik_run(c, robot, field, main, label))]
        limits = read_limits(t, robot)
        rt = t.table("rest")
        horizon = t.number("deviation_horizon", 0.1, min=0.0, strict_min=True)
        rest = Rest(
            speed=rt.number("speed", Rest.speed, min=0.0, strict_min=True),
            force=rt.number("force", Rest.force, min=0.0, strict_min=True),
            goal=rt.number("goal", Rest.goal, min=0.0, strict_min=True),
        )
        rt.finish()
        control, plant = (None, None)
        if t.has("control"):
            control, plant = read_control(t.table("control"), robot, field)
        t.finish()
        out = (q0 < limits.q_min) | (q0 > limits.q_max)
        if out.any():
            j = int(np.argmax(out))
            raise t.error(
                "q0" if t.has("q0") else "start",
                f"a start inside the joint limits (joint {robot.joint_names[j]} is at {q0[j]:.4g})",
            )
        return PotentialsSpec(field, goal_task, source, q0, tuple(runs), limits, control, plant, rest, horizon)

    def check(self, spec: PotentialsSpec, robot: Robot, specs: dict) -> None:
        """No rule spans this stage and another."""

    def run(self, spec: PotentialsSpec, ctx: Context) -> StageResult:
        robot, field = ctx.robot, spec.field
        paths: dict[str, FieldPath] = {}
        results: dict[str, IKResult] = {}
        failed: dict[str, dict] = {}
        for i, run in enumerate(spec.runs):
            ctx.progress(f"potentials: {run.label}")
            try:
                results[run.label] = run.solve(robot, spec.goal, spec.q0, spec.limits)
            except SolverError as exc:
                if i == 0 or exc.partial is None:  # the main run must finish
                    raise rekeyed(exc, "potentials" if i == 0 else f"potentials.compare[{i - 1}]") from None
                paths[run.label], failed[run.label] = diverged(robot, field, exc, spec.limits)
                continue
            j = results[run.label].joints
            paths[run.label] = FieldPath.along(robot, field, j.t, j.q, j.dq)
        sim = None
        if spec.control is not None:
            ctx.progress(f"potentials: {spec.control.label}")
            main_joints = results[spec.runs[0].label].joints
            try:
                sim = spec.control.solve(spec.plant, Reference(main_joints, spec.goal), spec.q0)
            except SolverError as exc:
                raise rekeyed(exc, "potentials.control") from None
            paths[spec.control.label] = FieldPath.along(robot, field, sim.t, sim.q, sim.dq)
        goal = goal_coordinates(spec.goal, field)
        metrics = {
            "field": field.to_json(),
            "goal": {"motion": spec.goal_source, "start": goal[0].tolist(), "end": goal[-1].tolist()},
            "duration_s": float(spec.goal.t[-1]),
            "rate_hz": float(1.0 / np.mean(np.diff(spec.goal.t))),
            "q0": spec.q0.tolist(),
            "main": spec.runs[0].label,
            "runs": {},
        }
        _, xs, vs = simulate_point(
            field, paths[spec.runs[0].label].x[0], spec.goal.t[1] - spec.goal.t[0], spec.goal.t.size - 1, goal=goal
        )
        minimum = field.minimum(goal[-1], goal[-1])
        metrics["goal"]["minimum"] = minimum.tolist()
        for label, path in paths.items():
            metrics["runs"][label] = run_metrics(field, path, goal, spec.rest, (xs, vs), minimum, spec.horizon)
            metrics["runs"][label] |= failed.get(label, {})
            if label in results:
                r = results[label]
                over = np.maximum(r.joints.q - spec.limits.q_max, spec.limits.q_min - r.joints.q).max(axis=0)
                metrics["runs"][label] |= {
                    "resolver": r.scheme.resolver.name,
                    "joint_limit_excess": np.maximum(over, 0.0).tolist(),
                    "step_us": r.step_us,
                }
        violations = [
            Violation(
                "diverged", label, "potentials", f"run {label!r}: {info['diverged']}", info["first_rate_spike_s"] or 0.0
            )
            for label, info in failed.items()
        ]
        for label, r in results.items():
            j = r.joints
            violations += check_run("potentials", label, robot.joint_names, j.t, j.q, j.dq, spec.limits, j.ddq)
        if sim is not None:
            lim = spec.control.controller.limits
            violations += check_run(
                "potentials", spec.control.label, robot.joint_names, sim.t, sim.q, sim.dq, lim, u=sim.u
            )
        main = results[spec.runs[0].label]
        series = {"ik.csv": ik_series(robot, field, main, paths[spec.runs[0].label], goal)}
        if sim is not None:
            cpath = paths[spec.control.label]
            base = sim_series(robot, spec.control, sim)
            extra = np.column_stack([cpath.U, goal, cpath.distance])
            names = (*base.columns, "U", *(f"goal_{c}" for c in field.coordinates), "distance")
            series["sim.csv"] = Series(names, np.column_stack([base.data, extra]))
        from . import potentials_plots as pp

        plots = {
            "potentials_field.png": Plot(pp.field_map, (robot, field, paths, goal, metrics)),
            "potentials_path3d.png": Plot(pp.path3d, (field, paths, goal)),
            "potentials_energy.png": Plot(pp.energy, (field, paths)),
            "potentials_joint_rates.png": Plot(pp.joint_rates, (robot, paths, spec.limits)),
        }
        return StageResult(metrics=metrics, series=series, plots=plots, value=main, violations=violations)


@dataclass
class FieldPath:
    """One run seen by the field: times (N,), the end effector on the field's coordinates
    x and dx (N, m), the joint rates (N, n), w (N,) of the field's rows of the Jacobian;
    :func:`run_metrics` adds U (N,), the field's force (N, m) and the distance to the goal
    over the field's position coordinates (N,)."""

    t: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    dq: np.ndarray
    w: np.ndarray
    U: np.ndarray | None = None
    force: np.ndarray | None = None
    distance: np.ndarray | None = None

    @classmethod
    def along(cls, robot: Robot, field: Field, t: np.ndarray, q: np.ndarray, dq: np.ndarray) -> FieldPath:
        """The path of joints q, dq (N, n) at times t."""
        T, Jg = robot.kinematics(q)
        pose = np.column_stack([T[:, :3, 3], np.unwrap(yaw(T[:, :3, :3]))])
        J = Jg[:, [ROWS[c] for c in field.coordinates], :]
        w = np.sqrt(np.abs(np.linalg.det(J @ J.transpose(0, 2, 1))))
        x = pose[:, [COORDINATES.index(c) for c in field.coordinates]]
        return cls(t, x, np.einsum("kij,kj->ki", J, dq), dq, w)


def rekeyed(exc: SolverError, key: str) -> SolverError:
    """``exc`` of an IK or control run (keyed ``ik``, ``control``: the loops' own stages)
    keyed by the table of this stage the run was read from."""
    if exc.file is None:
        exc.key = exc.stage = key
    return exc


def diverged(robot: Robot, field: Field, exc: SolverError, limits: Limits) -> tuple[FieldPath, dict]:
    """A comparison run that ran away: its path up to where its joint rates passed ten
    times their limits, and what the summary says of it."""
    j = exc.partial.joints
    spike = np.any(np.abs(j.dq) > 10 * limits.dq_max, axis=1)
    k = max(int(np.argmax(spike)) if spike.any() else j.t.size, 2)  # at least two samples to draw
    info = {
        "diverged": exc.message,
        "first_rate_spike_s": float(j.t[k]) if spike.any() else None,
        "rate_at_spike": np.abs(j.dq[k]).tolist() if spike.any() else None,
    }
    return FieldPath.along(robot, field, j.t[:k], j.q[:k], j.dq[:k]), info


def goal_coordinates(goal: TaskTrajectory, field: Field) -> np.ndarray:
    pose = np.column_stack([goal.p, goal.phi])
    return pose[:, [COORDINATES.index(c) for c in field.coordinates]]


def position_index(field: Field) -> list[int]:
    """Positions of the field's x, y, z coordinates (distances are taken over these)."""
    return [k for k, c in enumerate(field.coordinates) if c != "phi"]


CONSERVED = 0.01  # an undamped run conserves its energy if it drifts by less than 1 % of the kinetic energy it reaches


def run_metrics(
    field: Field,
    path: FieldPath,
    goal: np.ndarray,
    rest: Rest,
    point_mass: tuple[np.ndarray, np.ndarray],
    minimum: np.ndarray,
    horizon: float = 0.1,
) -> dict:
    """What the summary says of one run; fills ``path``'s U, force and distance.
    ``point_mass``: (x, dx) of the free point mass in the same field, at the same rate, from
    rest at the start (its energy drift). ``max_deviation_from_point_mass_m`` and
    ``max_acceleration_deficit_m_s2`` compare the run with point masses released from its
    own state ``horizon`` [s] earlier (:func:`~workbench.ocp.potentials.released_deviation`:
    why not with the one from the start).

    An undamped run's energy ``M |dx|^2 / 2 + U`` is conserved only if the goal holds still
    (a moving goal does work) and the integration keeps it: ``drift`` is the largest
    departure from the start, ``point_mass_drift`` the free point mass's (semi-implicit
    Euler, the same rate), ``conserved`` whether the drift stays under :data:`CONSERVED` of
    the largest kinetic energy. The arm's joint-space integration is not symplectic for the
    end effector's energy: its drift is first order in the period."""
    point_mass, point_mass_v = point_mass
    U, f = field.functions()
    N = path.t.size
    Uk = np.array(U.map(N)(path.x.T, goal[:N].T)).ravel()
    Fk = np.array(f.map(N)(path.x.T, np.zeros_like(path.x.T), goal[:N].T)).T
    pos = position_index(field)
    dist = np.linalg.norm(path.x[:, pos] - goal[:N, pos], axis=1)
    path.U, path.force, path.distance = Uk, Fk, dist
    speed = np.linalg.norm(path.dx, axis=1)
    at_rest = (speed < rest.speed) & (np.linalg.norm(Fk, axis=1) < rest.force)
    deviation, deficit = released_deviation(field, path.t, path.x, path.dx, goal, horizon)
    out: dict = {
        "n_steps": int(N),
        "final_distance_m": float(dist[-1]),
        "min_distance_m": float(dist.min()),
        "final_position": path.x[-1].tolist(),
        "min_w": float(path.w.min()),
        "max_joint_rate": np.abs(path.dq).max(axis=0).tolist(),
        "max_joint_rate_norm": float(np.linalg.norm(path.dq, axis=1).max()),
        "max_speed": float(speed.max()),
        "max_deviation_from_point_mass_m": deviation,
        "deviation_horizon_s": horizon,
        "max_acceleration_deficit_m_s2": deficit,
        "repulsive": [],
    }
    for i, term in enumerate(field.terms):
        if term.attracts:
            continue
        d = np.linalg.norm(path.x[:, pos] - term.center[pos], axis=1)
        k = int(np.argmin(d))
        out["repulsive"].append({"term": i, "min_distance_m": float(d[k]), "t_s": float(path.t[k])})
    stopped = bool(at_rest[-1])
    moving = np.flatnonzero(~at_rest)
    k_rest = int(moving[-1] + 1) if moving.size else 0
    off = float(np.linalg.norm(path.x[-1, pos] - minimum[pos]))
    curvature = np.linalg.eigvalsh(field.hessian(path.x[-1], goal[N - 1]))
    out["rest"] = {
        "stopped": stopped,
        "at_goal": bool(stopped and off < rest.goal),
        "local_minimum": bool(stopped and off >= rest.goal),
        "distance_to_goal_minimum_m": off,
        "hessian_eigenvalues": curvature.tolist(),  # all > 0: a minimum; one < 0: a saddle
        "point": path.x[-1].tolist() if stopped else None,
        "t_s": float(path.t[k_rest]) if stopped else None,
        "force_N": float(np.linalg.norm(Fk[-1])),
        "speed": float(speed[-1]),
        "U": float(Uk[-1]),
    }
    energy = 0.5 * field.mass * np.sum(path.dx**2, axis=1) + Uk
    out["energy_J"] = {"start": float(energy[0]), "end": float(energy[-1])}
    if field.damping == 0:
        drift, kinetic = float(np.abs(energy - energy[0]).max()), float(0.5 * field.mass * np.sum(path.dx**2, 1).max())
        M = min(N, point_mass.shape[0])
        U_point = np.array(U.map(M)(point_mass[:M].T, goal[:M].T)).ravel()
        point_energy = 0.5 * field.mass * np.sum(point_mass_v[:M] ** 2, axis=1) + U_point
        out["energy_J"] |= {
            "drift": drift,
            "drift_rate_J_per_s": float((energy[-1] - energy[0]) / max(path.t[-1] - path.t[0], 1e-12)),
            "point_mass_drift": float(np.abs(point_energy - point_energy[0]).max()),
            "max_kinetic": kinetic,
            "conserved": bool(np.ptp(goal, axis=0).max() == 0 and drift <= CONSERVED * kinetic),
        }
    return out


def ik_series(robot: Robot, field: Field, r: IKResult, path: FieldPath, goal: np.ndarray) -> Series:
    """ik.csv of the main run: the IK's columns, the end effector's pose, U, the goal, the distance."""
    j = r.joints
    T = robot.fk(j.q)
    pose = np.column_stack([T[:, :3, 3], np.unwrap(yaw(T[:, :3, :3]))])
    columns = (
        "t",
        *joint_columns(robot.n),
        *(f"e{c}" for c in ERRORS),
        "w",
        "x",
        "y",
        "z",
        "phi",
        "U",
        *(f"goal_{c}" for c in field.coordinates),
        "distance",
    )
    data = np.column_stack([j.t, j.q, j.dq, j.ddq, r.errors, r.w, pose, path.U, goal, path.distance])
    return Series(columns, data)
