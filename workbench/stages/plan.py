"""The plan stage: the report's path language from a problem file, sampled, checked, retimed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ocp.joints import static_check, task_to_joints
from ..ocp.numerical_ik import inverse_kinematics
from ..ocp.planner import Path, PathPoint, SegmentSpec, build_path
from ..ocp.retime import Retiming, TimeOptimal, check_limits, retime_all, sigma_rates
from ..ocp.segments import BUILDERS
from ..problem import Table
from ..robots import Limits, Robot
from ..trajectory import JointTrajectory, TaskTrajectory, sample_count
from .base import Context, Plot, Reading, Series, StageResult, joint_columns

PLAN_COLUMNS = (
    *("t", "x", "y", "z", "phi", "dx", "dy", "dz", "dphi", "ddx", "ddy", "ddz", "ddphi"),
    *("rx", "ry", "rz", "wx", "wy", "wz"),  # the orientation's rotation vector, the angular velocity
)


@dataclass(frozen=True)
class PlanSpec:
    path: Path
    rate: float
    elbow: int
    limits: Limits
    time_optimal: TimeOptimal
    ik: object  # the closed-form IK, or a numerical one seeded at q0
    q_start: np.ndarray  # the joints at the first point (the plan's first sample)


@dataclass(frozen=True)
class Plan:
    """What later stages use: the path, the task trajectory, its joint trajectory (by the
    closed-form or the numerical IK) and the elbow."""

    path: Path
    task: TaskTrajectory
    joints: JointTrajectory
    elbow: int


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

    def read(self, t: Table, robot: Robot, reading: Reading) -> PlanSpec:
        rate = t.number("rate", 1000.0, min=1.0, max=1e5)
        elbow = 1 if t.string("elbow", "up", choices=("up", "down")) == "up" else -1
        points, specs = read_points(t), read_segments(t)
        if t.has("q0") and robot.analytic_ik is not None:
            raise t.error("q0", f"no q0 for {robot.name}: its closed-form IK takes the branch from elbow")
        q_seed = t.vector("q0", robot.n) if t.has("q0") else None  # the numerical IK's branch
        limits = read_limits(t, robot)
        to = t.table("time_optimal")
        time_optimal = TimeOptimal(
            enabled=to.boolean("enabled", True),
            samples_per_phase=to.integer("samples_per_phase", 12, min=1, max=1000),
            optimize_phases=to.boolean("optimize_phases", True),
            margin=to.number("margin", 0.01, min=0.0, max=0.5),
            jerk_max=to.vector("jerk_max", robot.n, 10.0 * limits.ddq_max, min=0.0, strict_min=True),
            max_iter=to.integer("max_iter", 1000, min=1, max=100_000),
            compiled=to.boolean("compiled", True),
        )
        to.finish()
        t.finish()
        with t.checking():
            path = build_path(points, specs)
        with t.checking():
            sample_count(path.duration, rate, "rate", f"the {path.duration:.6g} s path at {rate:.6g} Hz")
        if round(path.duration * rate) < 1:
            raise t.error(
                "rate",
                f"at least 2 samples over the {path.duration:g} s path (a rate of {2 / path.duration:.4g} Hz or more)",
                rate,
            )
        ik = inverse_kinematics(robot)
        oriented = any("angle" in pt for pt in t.data["points"])  # read_points has checked the tables
        if robot.analytic_ik is None and (q_seed is not None or not oriented):
            from ..ocp.numerical_ik import NumericalIK, default_task
            from ..tasks import TaskSpace

            task = default_task(robot)  # points without an angle ask for positions only
            task = task if oriented else TaskSpace(tuple(c for c in task.components if c in "xyz"))
            ik = NumericalIK(robot, task, q_seed=q_seed)
        with t.checking():  # every point in reach (a numerical IK for URDF arms)
            q_points = [
                ik.point(pt.p, pt.yaw, elbow, key=f"points[{i}] (point {i + 1})", R=pt.R) for i, pt in enumerate(points)
            ]
        return PlanSpec(
            path=path, rate=rate, elbow=elbow, limits=limits, time_optimal=time_optimal, ik=ik, q_start=q_points[0]
        )

    def check(self, spec: PlanSpec, robot: Robot, specs: dict) -> None:
        """No rule spans this stage and another."""

    def run(self, spec: PlanSpec, ctx: Context) -> StageResult:
        robot, path = ctx.robot, spec.path
        task = path.sample(spec.rate)
        metrics = {}
        ctx.progress(f"plan: the joint motion by the {'closed-form' if robot.analytic_ik else 'numerical'} IK")
        joints = task_to_joints(
            robot, path, task, spec.elbow, spec.limits, singular_ok=not spec.time_optimal.enabled, ik=spec.ik
        )
        static_check(robot, path, joints, spec.limits)
        metrics["nominal_limit_check"] = check_limits(robot, joints, spec.limits).as_dict()
        metrics["ik"] = {"kind": "closed_form" if robot.analytic_ik else "numerical", "task": list(spec.ik.task)}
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
            "via_deviation_m": path.via_deviations(task),
            "limits": {
                "dq_max": spec.limits.dq_max.tolist(),
                "ddq_max": spec.limits.ddq_max.tolist(),
                "tau_max": spec.limits.tau_max.tolist(),
            },
        }
        retimings: dict[str, Retiming] = {}
        if spec.time_optimal.enabled:
            retimings = retime_all(
                robot, path, joints, spec.limits, spec.elbow, spec.rate, spec.time_optimal, ctx.progress, spec.ik
            )
            tr, tp, rk = retimings.get("trapezoid"), retimings["toppra"], retimings["ruckig"]
            metrics["time_optimal"] = {
                "trapezoid_s": tr.duration if tr else None,  # the NLP needs a closed form or a square task
                "toppra_s": tp.duration,
                "ruckig_s": rk.duration,
                "ratio": tr.duration / tp.duration if tr else None,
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
        from scipy.spatial.transform import Rotation

        rotvec = Rotation.from_matrix(task.R).as_rotvec()
        data = np.column_stack([task.t, task.p, task.phi, task.dp, task.dphi, task.ddp, task.ddphi, rotvec, task.omega])
        series = {"plan.csv": Series(PLAN_COLUMNS, data)}
        series["plan_joints.csv"] = Series(
            ("t", *joint_columns(robot.n)), np.column_stack([joints.t, joints.q, joints.dq, joints.ddq])
        )
        from . import plan_plots as pp

        plots = {
            "path_3d.png": Plot(pp.path_3d, (robot, path, task)),
            "plan_timeseries.png": Plot(pp.timeseries, (task,)),
            "speed_profiles.png": Plot(pp.speed_profiles, (path, task.t, sigma_rates(path, task.t))),
        }
        if any(s.geometry.kind == "circle" for s in path.segments):
            plots["circle_substitution.png"] = Plot(pp.circle_substitution, (robot, path))
        if retimings:
            plots["time_optimal.png"] = Plot(pp.retimings, (retimings, spec.limits, robot))
        value = Plan(path=path, task=task, joints=joints, elbow=spec.elbow)
        return StageResult(metrics=metrics, series=series, plots=plots, value=value)
