"""The plan stage: the report's path language from a problem file, sampled, checked, retimed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ProblemError, WorkbenchError
from ..ocp.planner import Path, PathPoint, SegmentSpec, build_path
from ..ocp.retime import Retiming, check_limits, ruckig_retime, sigma_rates, time_optimal_trapezoids, toppra_retime
from ..ocp.segments import BUILDERS, PlanError
from ..problem import ProblemFile, Table
from ..robots import Limits, Robot
from ..robots.scara import is_scara
from ..trajectory import JointTrajectory, TaskTrajectory
from . import Context, Series, StageResult

MAX_SAMPLES = 1e7
PLAN_COLUMNS = ("t", "x", "y", "z", "phi", "dx", "dy", "dz", "dphi", "ddx", "ddy", "ddz", "ddphi")


@dataclass(frozen=True)
class TimeOptimalSpec:
    enabled: bool
    samples_per_phase: int
    optimize_phases: bool
    margin: float
    jerk_max: np.ndarray


@dataclass(frozen=True)
class PlanSpec:
    path: Path
    rate: float
    elbow: int
    limits: Limits
    time_optimal: TimeOptimalSpec
    file: str


@dataclass(frozen=True)
class Plan:
    """What later stages use: the path, the task trajectory and its joint trajectory."""

    path: Path
    task: TaskTrajectory
    joints: JointTrajectory
    elbow: int


def _plan_error(t: Table, exc: PlanError) -> ProblemError:
    key = t.key(f"{'points' if exc.what == 'point' else 'segments'}[{exc.index}]")
    return ProblemError(t.file, f"{key} ({exc.what} {exc.index + 1})", "", message=exc.message)


def read_points(t: Table) -> list[PathPoint]:
    points = []
    for pt in t.tables("points"):
        kind = pt.string("type", "path", choices=("path", "via"))
        advance = pt.number("advance", 0.0) / 100.0
        points.append(
            PathPoint(
                t=pt.number("t"),
                p=pt.vector("position", 3),
                kind=kind,
                advance=advance,
                angle=pt.number("angle", 0.0),
                axis=pt.vector("axis", 3, [0.0, 0.0, 1.0]),
            )
        )
        pt.finish()
    return points


def read_segments(t: Table) -> list[SegmentSpec]:
    specs = []
    for seg in t.tables("segments"):
        kind = seg.string("kind", choices=tuple(BUILDERS))
        specs.append(
            SegmentSpec(
                kind=kind,
                accel=seg.number("accel", 25.0) / 100.0,
                decel=seg.number("decel", 25.0) / 100.0,
                radius=seg.number("radius", None, min=0.0, strict_min=True) if kind == "circle" else None,
                plane=seg.vector("plane", 3) if kind == "circle" and seg.has("plane") else None,
            )
        )
        seg.finish()
    return specs


def read_limits(t: Table, robot: Robot) -> Limits:
    lim = t.table("limits")
    n = robot.n
    out = Limits(
        q_min=robot.limits.q_min,
        q_max=robot.limits.q_max,
        dq_max=lim.vector("dq_max", n, robot.limits.dq_max, min=0.0, strict_min=True),
        ddq_max=lim.vector("ddq_max", n, robot.limits.ddq_max, min=0.0, strict_min=True),
        tau_max=lim.vector("tau_max", n, robot.limits.tau_max, min=0.0, strict_min=True),
    )
    lim.finish()
    return out


class PlanStage:
    name = "plan"
    needs: tuple[str, ...] = ()

    def read(self, t: Table, robot: Robot, problem: ProblemFile) -> PlanSpec:
        rate = t.number("rate", 1000.0, min=1.0, max=1e5)
        elbow = 1 if t.string("elbow", "up", choices=("up", "down")) == "up" else -1
        points, specs = read_points(t), read_segments(t)
        limits = read_limits(t, robot)
        to = t.table("time_optimal")
        time_optimal = TimeOptimalSpec(
            enabled=to.boolean("enabled", True),
            samples_per_phase=to.integer("samples_per_phase", 12, min=1),
            optimize_phases=to.boolean("optimize_phases", True),
            margin=to.number("margin", 0.01, min=0.0, max=0.5),
            jerk_max=to.vector("jerk_max", robot.n, 10.0 * limits.ddq_max, min=0.0, strict_min=True),
        )
        to.finish()
        t.finish()
        if not is_scara(robot) and time_optimal.enabled:
            raise to.error(
                "enabled",
                "false for a robot other than the SCARA (the retimings map the path to the joints by its closed-form IK)",
                True,
            )
        try:
            path = build_path(points, specs)
        except PlanError as exc:
            raise _plan_error(t, exc) from None
        if path.duration * rate > MAX_SAMPLES:
            raise t.error("rate", f"at most {MAX_SAMPLES:.0e} samples over the {path.duration:g} s path", rate)
        if is_scara(robot):
            from ..robots.scara import inverse_kinematics

            for i, pt in enumerate(points):
                inverse_kinematics(robot, pt.p, pt.yaw, elbow, f"{t.file}: {t.key(f'points[{i}]')} (point {i + 1})")
        return PlanSpec(path=path, rate=rate, elbow=elbow, limits=limits, time_optimal=time_optimal, file=t.file)

    def run(self, spec: PlanSpec, ctx: Context) -> StageResult:
        robot, path = ctx.robot, spec.path
        task = path.sample(spec.rate)
        joints = None
        metrics = {}
        if is_scara(robot):  # the joint motion of the plan, by the closed-form IK
            joints = task_to_joints(
                robot, path, task, spec.elbow, spec.limits, spec.file, singular_ok=not spec.time_optimal.enabled
            )
            static_check(robot, path, joints, spec.limits, spec.file)
            metrics["nominal_limit_check"] = check_limits(robot, joints, spec.limits).as_dict()
        metrics |= {
            "duration": path.duration,
            "n_samples": int(task.t.size),
            "rate_hz": spec.rate,
            "elbow": "up" if spec.elbow > 0 else "down",
            "segments": [s.describe() for s in path.segments],
            "points": [
                {
                    "t": p.t,
                    "position": p.p.tolist(),
                    "type": p.kind,
                    "advance_percent": 100 * p.advance,
                    "angle": p.angle,
                }
                for p in path.points
            ],
            "via_deviation_m": via_deviations(path, task),
            "limits": {
                "dq_max": spec.limits.dq_max.tolist(),
                "ddq_max": spec.limits.ddq_max.tolist(),
                "tau_max": spec.limits.tau_max.tolist(),
            },
        }
        retimings: dict[str, Retiming] = {}
        if spec.time_optimal.enabled:
            retimings = retime_all(robot, spec, joints, ctx)
            tr, tp, rk = retimings["trapezoid"], retimings["toppra"], retimings["ruckig"]
            metrics["time_optimal"] = {
                "trapezoid_s": tr.duration,
                "toppra_s": tp.duration,
                "ruckig_s": rk.duration,
                "ratio": tr.duration / tp.duration,
                "methods": {
                    name: {
                        "duration_s": r.duration,
                        "status": r.status,
                        "solve_s": r.solve_s,
                        **r.check.as_dict(),
                        **r.detail,
                    }
                    for name, r in retimings.items()
                },
            }
        data = np.column_stack([task.t, task.p, task.phi, task.dp, task.dphi, task.ddp, task.ddphi])
        n = robot.n
        joint_cols = (
            "t",
            *(f"q{i + 1}" for i in range(n)),
            *(f"dq{i + 1}" for i in range(n)),
            *(f"ddq{i + 1}" for i in range(n)),
        )
        series = {"plan.csv": Series(PLAN_COLUMNS, data)}
        if joints is not None:
            series["plan_joints.csv"] = Series(joint_cols, np.column_stack([joints.t, joints.q, joints.dq, joints.ddq]))
        from . import plan_plots as pp

        plots = {
            "path_3d.png": lambda f: pp.path_3d(path, task, f),
            "plan_timeseries.png": lambda f: pp.timeseries(task, f),
            "speed_profiles.png": lambda f: pp.speed_profiles(path, task.t, sigma_rates(path, task.t), f),
        }
        if any(s.geometry.kind == "circle" for s in path.segments):
            plots["circle_substitution.png"] = lambda f: pp.circle_substitution(path, f)
        if retimings:
            plots["time_optimal.png"] = lambda f: pp.retimings(retimings, spec.limits, robot, f)
        value = Plan(path=path, task=task, joints=joints, elbow=spec.elbow)
        return StageResult(metrics=metrics, series=series, plots=plots, value=value)


def task_to_joints(
    robot: Robot, path: Path, task: TaskTrajectory, elbow: int, limits: Limits, file: str, singular_ok: bool = False
) -> JointTrajectory:
    """Closed-form IK of every sample, joint rates through the analytic Jacobian; raises
    naming the time and segment where the trajectory leaves the workspace or a joint range
    (or passes a singularity, unless ``singular_ok``: rates there are then NaN)."""
    from ..robots.scara import inverse_kinematics_batch

    q, ok = inverse_kinematics_batch(robot, task.p, task.phi, elbow)
    where = lambda i: f"t = {task.t[i]:.3f} s (segment {path.segment_at(task.t[i]) + 1})"  # noqa: E731
    if not ok.all():
        i = int(np.argmin(ok))
        raise WorkbenchError(
            f"{file}: plan: the trajectory leaves the workspace at {where(i)}, position {np.round(task.p[i], 4).tolist()}"
        )
    for j, name in enumerate(robot.joint_names):
        bad = (q[:, j] < limits.q_min[j] - 1e-9) | (q[:, j] > limits.q_max[j] + 1e-9)
        if bad.any():
            i = int(np.argmax(bad))
            raise WorkbenchError(
                f"{file}: plan: joint {name} = {q[i, j]:.4g} leaves its range [{limits.q_min[j]:.4g}, {limits.q_max[j]:.4g}] at {where(i)}"
                + ("; try elbow = 'down'" if elbow > 0 else "; try elbow = 'up'")
            )
    J = robot.jacobian(q)[:, [0, 1, 2, 5], :]
    det = np.linalg.det(J)
    if not singular_ok and np.min(np.abs(det)) < 1e-9:
        i = int(np.argmin(np.abs(det)))
        raise WorkbenchError(f"{file}: plan: the trajectory passes a kinematic singularity at {where(i)}")
    singular = np.abs(det) < 1e-12
    J[singular] = np.eye(robot.n)  # a stand-in: the rates of singular samples are set to NaN
    dq = np.linalg.solve(J, task.dx[:, :, None])[:, :, 0]
    dq[singular] = np.nan
    ddq = np.linalg.solve(J, (task.ddx - robot.jdot_dq(q, np.nan_to_num(dq))[:, [0, 1, 2, 5]])[:, :, None])[:, :, 0]
    ddq[singular] = np.nan
    return JointTrajectory(t=task.t, q=q, dq=dq, ddq=ddq)


def static_check(robot: Robot, path: Path, joints: JointTrajectory, limits: Limits, file: str) -> None:
    """At rest a path point needs its gravity torque: if that exceeds a limit, no timing helps."""
    for i, pt in enumerate(path.points):
        if pt.kind != "path":
            continue
        k = int(np.argmin(np.abs(joints.t - pt.t)))
        g = robot.gravity(joints.q[k])
        over = np.abs(g) > limits.tau_max
        if over.any():
            j = int(np.argmax(over))
            raise WorkbenchError(
                f"{file}: plan.limits.tau_max: joint {robot.joint_names[j]} needs {abs(g[j]):.4g} to hold point {i + 1} "
                f"against gravity, more than its limit {limits.tau_max[j]:.4g}: no timing can meet these limits"
            )


def via_deviations(path: Path, task: TaskTrajectory) -> list[dict]:
    """How far the blended trajectory passes from each via point."""
    out = []
    for i, pt in enumerate(path.points):
        if pt.kind == "via":
            k = int(np.argmin(np.abs(task.t - pt.t)))
            lo, hi = path.segments[i - 1].start, path.segments[i].end
            m = (task.t >= lo) & (task.t <= hi)
            dist = np.linalg.norm(task.p[m] - pt.p, axis=1)
            out.append(
                {"point": i + 1, "at_time_m": float(np.linalg.norm(task.p[k] - pt.p)), "closest_m": float(dist.min())}
            )
    return out


def retime_all(robot: Robot, spec: PlanSpec, joints: JointTrajectory, ctx: Context) -> dict[str, Retiming]:
    from ..robots.scara import inverse_kinematics, inverse_kinematics_sx

    path, to = spec.path, spec.time_optimal

    def sample(p: Path, T, pa, pd) -> JointTrajectory:
        retimed = p.retimed(T, pa, pd)
        return task_to_joints(robot, retimed, retimed.sample(spec.rate), spec.elbow, spec.limits, spec.file)

    ctx.progress("plan: time-optimal trapezoids (CasADi NLP, IPOPT)")
    trap = time_optimal_trapezoids(
        robot,
        path,
        lambda p, phi: inverse_kinematics_sx(robot, p, phi, spec.elbow),
        spec.limits,
        samples_per_phase=to.samples_per_phase,
        optimize_phases=to.optimize_phases,
        margin=to.margin,
        sample=sample,
    )
    ctx.progress(f"plan: trapezoids {trap.duration:.3f} s; TOPP-RA on the same path")
    stops = [p.t for p in path.points if p.kind == "path"]
    tp = toppra_retime(robot, joints, stops, spec.limits, spec.rate)
    ctx.progress(f"plan: TOPP-RA {tp.duration:.3f} s; Ruckig through the points")
    waypoints = np.array([inverse_kinematics(robot, p.p, p.yaw, spec.elbow) for p in path.points])
    waypoints[:, 0] = np.unwrap(waypoints[:, 0])
    waypoints[:, 3] = np.array([p.yaw for p in path.points]) - waypoints[:, 0] - waypoints[:, 1]
    vel = np.zeros_like(waypoints)
    for i, p in enumerate(path.points):
        if p.kind == "via":
            k = int(np.argmin(np.abs(joints.t - p.t)))
            vel[i] = np.clip(joints.dq[k], -0.99 * spec.limits.dq_max, 0.99 * spec.limits.dq_max)
    rk = ruckig_retime(robot, waypoints, vel, spec.limits, to.jerk_max, spec.rate)
    return {"trapezoid": trap, "toppra": tp, "ruckig": rk}
