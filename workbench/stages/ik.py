"""The IK stage: track the planned trajectory with a CLIK scheme (or the offline NLP)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import ProblemError, WorkbenchError
from ..ocp.ik import (
    LAWS,
    RESOLVERS,
    TASK_COMPONENTS,
    Damping,
    IKConfig,
    IKResult,
    QPOptions,
    check_config,
    sigma_ratio,
    solve_clik,
)
from ..problem import ProblemFile, Table
from ..robots import Limits, Robot
from ..robots.scara import is_scara
from . import Context, Series, StageResult

OFFLINE = "offline"


@dataclass(frozen=True)
class Scheme:
    """One IK run: a label, the scheme and, for the offline NLP, its options."""

    label: str
    config: IKConfig
    offline: bool = False
    smoothness: float = 1e-10
    stride: int = 10


@dataclass(frozen=True)
class IKSpec:
    main: Scheme
    compare: tuple[Scheme, ...]
    q0: np.ndarray | None
    q0_offset: np.ndarray
    limits: Limits


def _gain(t: Table, name: str, m: int, default: np.ndarray) -> np.ndarray:
    """A gain: one number, or one per task component; all > 0."""
    return t.vector_or_scalar(name, m, default.tolist(), min=0.0, strict_min=True)


def read_scheme(t: Table, robot: Robot, base: IKConfig | None = None, label: str | None = None) -> Scheme:
    """A scheme from a table; keys it does not set come from ``base`` (for comparisons)."""
    b = base or IKConfig()
    law = t.string("law", b.law, choices=tuple(LAWS))
    resolver = t.string("resolver", b.resolver, choices=(*RESOLVERS, OFFLINE))
    task = t.strings("task", list(b.task), choices=tuple(TASK_COMPONENTS))
    m = len(task)
    fit = lambda g: g if g.size == m else np.full(m, float(g[0]))  # noqa: E731 (a base gain for another task size)
    K, K_P, K_D = (_gain(t, name, m, fit(g)) for name, g in (("K", b.K), ("K_P", b.K_P), ("K_D", b.K_D)))
    k0 = t.number("k0", b.k0, min=0.0)
    null_damping = t.number("null_damping", b.null_damping, min=0.0)
    d = t.table("dls")
    damping = Damping(
        lam=d.number("damping", b.damping.lam, min=0.0),
        lam_max=d.number("damping_max", b.damping.lam_max, min=0.0),
        w0=d.number("w_threshold", b.damping.w0, min=0.0),
    )
    d.finish()
    qt = t.table("qp")
    qp = QPOptions(
        mode=qt.string("mode", b.qp.mode, choices=("equality", "weighted")),
        position_gain=qt.number("position_gain", b.qp.position_gain, min=0.0, max=1.0, strict_min=True),
        weight=qt.number("weight", b.qp.weight, min=0.0, strict_min=True),
        regularization=qt.number("regularization", b.qp.regularization, min=0.0, strict_min=True),
        solver=qt.string("solver", b.qp.solver),
    )
    qt.finish()
    ot = t.table("offline")
    smoothness = ot.number("smoothness", 1e-10, min=0.0)
    stride = ot.integer("stride", 10, min=1)
    ot.finish()
    offline = resolver == OFFLINE
    cfg = IKConfig(
        law=law,
        resolver="pinv" if offline else resolver,
        task=task,
        K=K,
        K_P=K_P,
        K_D=K_D,
        k0=k0,
        null_damping=null_damping,
        damping=damping,
        qp=qp,
    )
    try:
        check_config(cfg, robot)
    except WorkbenchError as exc:
        key, _, message = str(exc).partition(": ")
        raise ProblemError(t.file, t.key(key), "", message=message) from None
    if resolver == "qp" and qp.solver.startswith("casadi:"):
        import casadi

        if not casadi.has_conic(qp.solver.split(":", 1)[1]):
            raise qt.error(
                "solver", "a CasADi conic plugin after 'casadi:' (daqp, qpoases, proxqp, qrqp, osqp, ...)", qp.solver
            )
    if resolver == "qp" and not (qp.solver == "proxsuite" or qp.solver.startswith("casadi:")):
        import qpsolvers

        if qp.solver not in qpsolvers.available_solvers:
            raise qt.error(
                "solver",
                "'proxsuite', 'casadi:<conic plugin>' or an installed qpsolvers backend ("
                + ", ".join(qpsolvers.available_solvers)
                + ")",
                qp.solver,
            )
    name = label or (f"{law}/{resolver}" if not offline else "offline NLP")
    return Scheme(label=name, config=cfg, offline=offline, smoothness=smoothness, stride=stride)


class IKStage:
    name = "ik"
    needs = ("plan",)

    def read(self, t: Table, robot: Robot, problem: ProblemFile) -> IKSpec:
        main = read_scheme(t, robot)
        compare = []
        for c in t.tables("compare", []):
            label = c.string("label", None) if c.has("label") else None
            scheme = read_scheme(c, robot, main.config, label)
            if label is None:  # law/resolver, and the other keys it changes
                changed = [f"{k}={c.data[k]}" for k in c.data if k not in ("label", "law", "resolver")]
                scheme = replace(scheme, label=" ".join([scheme.label, *changed]))
            c.finish()
            if scheme.label in {main.label, *(s.label for s in compare)}:
                raise c.error("label", f"a label that no other run has (two runs called {scheme.label!r})")
            compare.append(scheme)
        q0 = t.vector("q0", robot.n) if t.has("q0") else None
        if q0 is None and not is_scara(robot):
            raise t.error(
                "q0", f"the initial joint vector ({robot.n} numbers): closed-form IK exists for the SCARA only"
            )
        q0_offset = t.vector("q0_offset", robot.n, [0.0] * robot.n)
        lim = t.table("limits")
        limits = Limits(
            q_min=lim.vector("q_min", robot.n, robot.limits.q_min),
            q_max=lim.vector("q_max", robot.n, robot.limits.q_max),
            dq_max=lim.vector("dq_max", robot.n, robot.limits.dq_max, min=0.0, strict_min=True),
            ddq_max=lim.vector("ddq_max", robot.n, robot.limits.ddq_max, min=0.0, strict_min=True),
            tau_max=robot.limits.tau_max,
        )
        if np.any(limits.q_min >= limits.q_max):
            raise lim.error("q_min", "values below q_max")
        lim.finish()
        t.finish()
        return IKSpec(main=main, compare=tuple(compare), q0=q0, q0_offset=q0_offset, limits=limits)

    def run(self, spec: IKSpec, ctx: Context) -> StageResult:
        robot = ctx.robot
        plan = ctx.results["plan"].value
        task = plan.task
        if spec.q0 is not None:
            q0 = spec.q0 + spec.q0_offset
        else:
            from ..robots.scara import inverse_kinematics

            q0 = inverse_kinematics(robot, task.p[0], task.phi[0], plan.elbow) + spec.q0_offset
        check_start(robot, spec, q0, task)
        runs: dict[str, IKResult] = {}
        for scheme in (spec.main, *spec.compare):
            ctx.progress(f"ik: {scheme.label}")
            runs[scheme.label] = run_scheme(robot, task, scheme, q0, spec.limits)
        main = runs[spec.main.label]
        metrics = ik_metrics(robot, spec.main, main, spec.limits, task)
        metrics["q0"] = q0.tolist()
        if spec.compare:
            metrics["compare"] = {s.label: ik_metrics(robot, s, runs[s.label], spec.limits, task) for s in spec.compare}
        n = robot.n
        cols = (
            "t",
            *(f"q{i + 1}" for i in range(n)),
            *(f"dq{i + 1}" for i in range(n)),
            *(f"ddq{i + 1}" for i in range(n)),
            "ex",
            "ey",
            "ez",
            "ephi",
            "w",
        )
        j = main.joints
        series = {"ik.csv": Series(cols, np.column_stack([j.t, j.q, j.dq, j.ddq, main.errors, main.w]))}
        from . import ik_plots

        plots = {
            "ik_errors.png": lambda f: ik_plots.errors(runs, f),
            "ik_joints.png": lambda f: ik_plots.joints(robot, main, spec.limits, f),
            "ik_manipulability.png": lambda f: ik_plots.manipulability(robot, runs, f),
        }
        return StageResult(metrics=metrics, series=series, plots=plots, value=main)


def check_start(robot: Robot, spec: IKSpec, q0: np.ndarray, task) -> None:
    """The start must lie inside the IK's joint limits, every task component must be one the
    robot can move, and the offline NLP needs a few samples."""
    lim = spec.limits
    out = (q0 < lim.q_min) | (q0 > lim.q_max)
    if out.any():
        j = int(np.argmax(out))
        raise WorkbenchError(
            f"ik.q0: joint {robot.joint_names[j]} starts at {q0[j]:.4g}, outside ik.limits [{lim.q_min[j]:.4g}, {lim.q_max[j]:.4g}]"
        )
    J = robot.jacobian(q0)
    for scheme in (spec.main, *spec.compare):
        for comp, row in zip(scheme.config.task, scheme.config.rows, strict=True):
            if np.linalg.norm(J[row]) < 1e-12:
                raise WorkbenchError(
                    f"ik.task: {robot.name} cannot move its end effector along {comp!r} (a zero row of its Jacobian)"
                )
        if scheme.offline and len(range(0, task.t.size, scheme.stride)) < 3:
            raise WorkbenchError(f"ik.offline.stride: {scheme.stride} leaves fewer than 3 of the {task.t.size} samples")


def run_scheme(robot: Robot, task, scheme: Scheme, q0: np.ndarray, limits: Limits) -> IKResult:
    if not scheme.offline:
        return solve_clik(robot, task, scheme.config, q0, limits)
    from ..ocp.ik_offline import solve_offline_ik
    from ..trajectory import TaskTrajectory

    k = scheme.stride
    sub = TaskTrajectory(**{f: getattr(task, f)[::k] for f in task.__dataclass_fields__})
    online = solve_clik(robot, task, scheme.config, q0, limits)  # a continuous initial guess
    return solve_offline_ik(
        robot, sub, scheme.config, q0, limits, smoothness=scheme.smoothness, q_init=online.joints.q[::k]
    )


def ik_metrics(robot: Robot, scheme: Scheme, r: IKResult, limits: Limits, task) -> dict:
    """Errors recomputed from the joint trajectory through fk (not taken from the solver's log)."""
    T = robot.fk(r.joints.q)
    idx = np.searchsorted(task.t, r.joints.t - 1e-12)
    p_err = task.p[idx] - T[:, :3, 3]
    phi = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    e_phi = np.arctan2(np.sin(task.phi[idx] - phi), np.cos(task.phi[idx] - phi))
    pos = [i for i, c in enumerate("xyz") if c in scheme.config.task] or [0, 1, 2]
    norm = np.linalg.norm(p_err[:, pos], axis=1)
    after = r.joints.t >= r.joints.t[0] + 1.0
    over = np.maximum(np.max(r.joints.q - limits.q_max, axis=0), np.max(limits.q_min - r.joints.q, axis=0))
    out = {
        "method": scheme.label,
        "law": scheme.config.law,
        "resolver": OFFLINE if scheme.offline else scheme.config.resolver,
        "task": list(scheme.config.task),
        "n_steps": int(r.joints.t.size),
        "max_position_error_m": float(norm.max()),
        "rms_position_error_m": float(np.sqrt(np.mean(norm**2))),
        "max_position_error_after_1s_m": float(norm[after].max()) if after.any() else None,
        "final_position_error_m": float(norm[-1]),
        "max_orientation_error_rad": float(np.abs(e_phi).max()),
        "orientation_controlled": "phi" in scheme.config.task,
        "min_w": float(r.w.min()),
        "min_sigma_ratio": float(sigma_ratio(robot, scheme.config, r.joints.q).min()),
        "max_joint_rate": np.abs(r.joints.dq).max(axis=0).tolist(),
        "joint_limit_excess": np.maximum(over, 0.0).tolist(),
        "qp_status": r.qp_status,
        "step_us": r.step_us,
        "solve_s": r.step_us * r.joints.t.size * 1e-6,
    }
    if scheme.config.law == "first_order":
        out["gain_K"] = scheme.config.K.tolist()
    else:
        out["gain_K_P"], out["gain_K_D"] = scheme.config.K_P.tolist(), scheme.config.K_D.tolist()
    if scheme.config.k0:
        out["k0"] = scheme.config.k0
    return out
