"""The IK stage: track the planned trajectory with CLIK schemes (or the offline NLP)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..checks import check_run
from ..errors import WorkbenchError
from ..manipulability import sigma_ratio
from ..ocp.ik import IKResult, Scheme
from ..ocp.ik_offline import OfflineIK
from ..ocp.laws import LAWS, NullSpace
from ..ocp.resolvers import RESOLVERS, Pinv
from ..problem import Table
from ..robots import Limits, Robot
from ..tasks import ERRORS, ROWS, TaskSpace, rotation_error, wrap, yaw
from ..trajectory import TaskTrajectory
from .base import Context, Plot, Reading, Series, StageResult, joint_columns
from .runs import OFFLINE, IKRun, read_ik_resolver, read_limits, read_variants


@dataclass(frozen=True)
class IKSpec:
    main: IKRun
    compare: tuple[IKRun, ...]
    q0: np.ndarray | None
    q0_offset: np.ndarray
    limits: Limits


def read_run(t: Table, robot: Robot, base: IKRun | None = None, label: str | None = None) -> IKRun:
    """A run from a table; keys it does not set come from ``base`` (for comparisons)."""
    b = base.scheme if base else Scheme()
    law_cls = LAWS[t.string("law", b.law.name, choices=tuple(LAWS))]
    resolver = t.string("resolver", base.resolver if base else b.resolver.name, choices=(*RESOLVERS, OFFLINE))
    components = t.strings("task", list(b.task.components), choices=tuple(ROWS))
    with t.checking():
        task = TaskSpace(components)
        law = law_cls.read(t, b.law, task.m)
        null_space = NullSpace(
            k0=t.number("k0", b.null_space.k0, min=0.0), damping=t.number("null_damping", b.null_space.damping, min=0.0)
        )
    offline = None
    base_offline = base.offline if base and base.offline else OfflineIK()
    if resolver == OFFLINE:
        ot = t.table("offline")
        offline = OfflineIK(
            stride=ot.integer("stride", base_offline.stride, min=1, max=100_000),
            smoothness=ot.number("smoothness", base_offline.smoothness, min=0.0),
        )
        ot.finish()
    elif t.has("offline"):
        raise t.error("offline", "no offline options unless resolver = 'offline'")
    # the offline NLP starts from a J^+ CLIK
    chosen = read_ik_resolver(t, Pinv.name if offline else resolver, base.scheme.resolver if base else None)
    with t.checking():
        scheme = Scheme(task=task, law=law, resolver=chosen, null_space=null_space)
        scheme.check(robot)
    name = label or (f"{law.name}/{resolver}" if not offline else "offline NLP")
    fast = t.boolean("compiled") if t.has("compiled") else (base.compiled if base else None)
    if fast and (offline or chosen.runs_as_qp):
        raise t.error(
            "compiled", "compiled = true with a closed-form resolver only (inverse, transpose, pinv, dls)", fast
        )
    return IKRun(label=name, scheme=scheme, offline=offline, compiled=fast)


class IKStage:
    name = "ik"
    needs = ("plan",)

    def read(self, t: Table, robot: Robot, reading: Reading) -> IKSpec:
        main = read_run(t, robot)
        compare = read_variants(t, main, lambda c, label: read_run(c, robot, main, label))
        q0 = t.vector("q0", robot.n) if t.has("q0") else None  # default: the plan's first joint vector
        q0_offset = t.vector("q0_offset", robot.n, [0.0] * robot.n)
        limits = read_limits(t, robot)
        t.finish()
        return IKSpec(main=main, compare=tuple(compare), q0=q0, q0_offset=q0_offset, limits=limits)

    def check(self, spec: IKSpec, robot: Robot, specs: dict) -> None:
        """The start and the number of samples, known from the plan's spec."""
        plan = specs["plan"]
        start = spec.q0 if spec.q0 is not None else plan.q_start
        check_start(robot, spec, start + spec.q0_offset, int(round(plan.path.duration * plan.rate)) + 1)

    def run(self, spec: IKSpec, ctx: Context) -> StageResult:
        robot = ctx.robot
        plan = ctx.results["plan"].value
        task = plan.task
        if spec.q0 is not None:
            q0 = spec.q0 + spec.q0_offset
        else:  # the closed-form or numerical IK of the first sample
            q0 = plan.joints.q[0] + spec.q0_offset
        runs: dict[str, IKResult] = {}
        for run in (spec.main, *spec.compare):
            ctx.progress(f"ik: {run.label}")
            runs[run.label] = run.solve(robot, task, q0, spec.limits)
        violations = []
        for run in (spec.main, *spec.compare):
            j, r = runs[run.label].joints, runs[run.label]
            ddq = j.ddq if run.scheme.order == 2 else None  # a first-order run's ddq is differenced rates
            error = np.linalg.norm(r.errors[:, position_rows(run.scheme.task)], axis=1)
            bound = ctx.max_position_error
            violations += check_run("ik", run.label, robot.joint_names, j.t, j.q, j.dq, spec.limits, ddq, error, bound)
        main = runs[spec.main.label]
        metrics = ik_metrics(robot, spec.main, main, spec.limits, task)
        metrics["q0"] = q0.tolist()
        if spec.compare:
            metrics["compare"] = {r.label: ik_metrics(robot, r, runs[r.label], spec.limits, task) for r in spec.compare}
        j = main.joints
        columns = ("t", *joint_columns(robot.n), *(f"e{c}" for c in ERRORS), "w")
        series = {"ik.csv": Series(columns, np.column_stack([j.t, j.q, j.dq, j.ddq, main.errors, main.w]))}
        from . import ik_plots

        plots = {
            "ik_errors.png": Plot(ik_plots.errors, (runs,)),
            "ik_joints.png": Plot(ik_plots.joints, (robot, runs, spec.limits)),
            "ik_path_3d.png": Plot(ik_plots.path_3d, (robot, task, runs)),
            "ik_manipulability.png": Plot(ik_plots.manipulability, (robot, runs)),
        }
        return StageResult(metrics=metrics, series=series, plots=plots, value=main, violations=violations)


def check_start(robot: Robot, spec: IKSpec, q0: np.ndarray, n_samples: int) -> None:
    """The start must lie inside the IK's joint limits, every task component must be one the
    robot can move, and the offline NLP needs a few samples."""
    lim = spec.limits
    out = (q0 < lim.q_min) | (q0 > lim.q_max)
    if out.any():
        j = int(np.argmax(out))
        raise WorkbenchError(
            f"joint {robot.joint_names[j]} starts at {q0[j]:.4g}, outside ik.limits [{lim.q_min[j]:.4g}, {lim.q_max[j]:.4g}]",
            "ik.q0",
        )
    J = robot.jacobian(q0)
    for run in (spec.main, *spec.compare):
        space = run.scheme.task
        for comp, row in zip(space.components, space.rows, strict=True):
            if np.linalg.norm(J[row]) < 1e-12:
                raise WorkbenchError(
                    f"{robot.name} cannot move its end effector along {comp!r} (a zero row of its Jacobian)", "ik.task"
                )
        if run.offline and len(range(0, n_samples, run.offline.stride)) < 3:
            raise WorkbenchError(
                f"{run.offline.stride} leaves fewer than 3 of the {n_samples} samples", "ik.offline.stride"
            )


def position_rows(space: TaskSpace) -> list[int]:
    """The controlled position components (0, 1, 2 for x, y, z), all three if none is."""
    return [i for i, c in enumerate("xyz") if c in space.components] or [0, 1, 2]


def ik_metrics(robot: Robot, run: IKRun, r: IKResult, limits: Limits, task: TaskTrajectory) -> dict:
    """Errors recomputed from the joint trajectory through fk (not taken from the solver's log):
    position over the controlled position components (all three if none is), orientation as
    the angle of R_d R^T for a full-orientation task, else as the yaw difference."""
    space = run.scheme.task
    T = robot.fk(r.joints.q)
    idx = np.searchsorted(task.t, r.joints.t - 1e-12)
    p_err = task.p[idx] - T[:, :3, 3]
    if space.has_rotation:
        e_rot = np.linalg.norm(rotation_error(task.R[idx], T[:, :3, :3]), axis=1)
    else:
        e_rot = np.abs(wrap(task.phi[idx] - yaw(T[:, :3, :3])))
    norm = np.linalg.norm(p_err[:, position_rows(space)], axis=1)
    after = r.joints.t >= r.joints.t[0] + 1.0
    over = np.maximum(np.max(r.joints.q - limits.q_max, axis=0), np.max(limits.q_min - r.joints.q, axis=0))
    out = {
        "method": run.label,
        "law": run.scheme.law.name,
        "resolver": run.resolver,
        "task": list(space.components),
        "n_steps": int(r.joints.t.size),
        "max_position_error_m": float(norm.max()),
        "rms_position_error_m": float(np.sqrt(np.mean(norm**2))),
        "max_position_error_after_1s_m": float(norm[after].max()) if after.any() else None,
        "final_position_error_m": float(norm[-1]),
        "max_orientation_error_rad": float(e_rot.max()),
        "orientation_controlled": any(c in ("phi", "rx", "ry", "rz") for c in space.components),
        "min_w": float(r.w.min()),
        "min_sigma_ratio": float(sigma_ratio(robot, space, r.joints.q).min()),
        "max_joint_rate": np.abs(r.joints.dq).max(axis=0).tolist(),
        "joint_limit_excess": np.maximum(over, 0.0).tolist(),
        "qp_status": r.qp_status,
        "step_us": r.step_us,
        "solve_s": r.step_us * r.joints.t.size * 1e-6,
    }
    out |= {f"gain_{k}": v for k, v in run.scheme.law.gains().items()}
    options = asdict(run.scheme.resolver) if not run.offline else asdict(run.offline)
    if options:
        out["resolver_options"] = options
    if run.scheme.null_space.k0:
        out["k0"] = run.scheme.null_space.k0
    out["compiled"] = r.compiled  # the loop as compiled C or interpreted: [ik] compiled, or where it pays
    return out
