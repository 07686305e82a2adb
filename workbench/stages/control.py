"""The control stage: the plant tracks the planned joint trajectory under a control law.

``workbench solve`` runs the main controller; ``workbench compare`` runs it with each
torque resolver (closed form and QP) and every ``[[control.compare]]`` variant, and writes
the side-by-side table (compare.json, compare.csv) and overlay plots.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..checks import TOLERANCE, check_run
from ..controllers import interaction  # noqa: F401 (registers the interaction laws)
from ..controllers.environment import CompliantPlane
from ..controllers.laws import Adaptive, ControlLaw, Robust
from ..controllers.plant import Plant
from ..controllers.resolvers import ClosedForm, TorqueQP, TorqueResolver
from ..controllers.sim import Reference, SimLog
from ..errors import WorkbenchError
from ..problem import Table
from ..robots import Robot
from .base import Context, Plot, Reading, Series, StageResult
from .runs import ControlRun, read_control_run, read_plant, read_variants, sim_series


@dataclass(frozen=True)
class ControlSpec:
    main: ControlRun
    compare: tuple[ControlRun, ...]
    plant: Plant
    q0_offset: np.ndarray


def run_slug(label: str) -> str:
    """A file-name part of a run's label: lower case, runs of other characters as one '-'."""
    import re

    return re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")[:48] or "run"


class ControlStage:
    name = "control"
    needs = ("plan",)

    def read(self, t: Table, robot: Robot, reading: Reading) -> ControlSpec:
        plant, tau_max = read_plant(t, robot)
        limits = replace(robot.limits, tau_max=tau_max)
        main = read_control_run(t, robot)
        main = replace(main, controller=replace(main.controller, limits=limits))
        others = compared_resolvers(main)  # workbench compare runs the main run with them too: their labels are taken
        compare = read_variants(
            t,
            main,
            lambda c, label: read_control_run(c, robot, main, label),
            tuple(f"{main.controller.law.name}/{other.name}" for other in others),
        )
        compare = tuple(replace(run, controller=replace(run.controller, limits=limits)) for run in compare)
        q0_offset = t.vector("q0_offset", robot.n, [0.0] * robot.n)
        t.finish()
        with t.checking():
            for i, run in enumerate((main, *compare)):
                check_force(run.controller.law, plant, "" if i == 0 else f"compare[{i - 1}].")
                check_elastic(run, plant, "" if i == 0 else f"compare[{i - 1}].")
        return ControlSpec(main=main, compare=compare, plant=plant, q0_offset=q0_offset)

    def check(self, spec: ControlSpec, robot: Robot, specs: dict) -> None:
        """Contact laws against the plan's path (sampled as the plan stage samples it)."""
        plan = specs["plan"]
        runs = (spec.main, *spec.compare)
        for run in runs:
            run.controller.window(1.0 / plan.rate)  # a resolver's timing against the control period (MPC's nodes)
        shaped = any(run.shaper is not None for run in runs)
        if not any(needs_contact(run.controller.law, spec.plant) for run in runs) and not (
            spec.plant.m or spec.plant.modes or shaped
        ):
            return  # nothing to check against the path: not sampled (0.1-0.3 s of every read)
        task = plan.path.sample(plan.rate)
        for i, run in enumerate(runs):
            check_contact(run.controller.law, spec.plant, task)
            if run.shaper is not None:
                run.shaper.check_duration(
                    float(task.t[-1] - task.t[0]), f"control.{'' if i == 0 else f'compare[{i - 1}].'}shaper"
                )
        if spec.plant.m:
            spec.plant.elastic.check_period(robot, path_joints(robot, task, plan), 1.0 / plan.rate, spec.plant.substeps)
        if spec.plant.modes:
            spec.plant.flexible.check_period(path_joints(robot, task, plan), 1.0 / plan.rate, spec.plant.substeps)

    def notes(self, spec: ControlSpec, specs: dict) -> list[str]:
        """Warnings a read problem deserves before it runs: a robust law's boundary layer too
        thin for the control period (:meth:`~workbench.controllers.laws.Robust.layer_radius`)."""
        dt, out = 1.0 / specs["plan"].rate, []
        for i, run in enumerate((spec.main, *spec.compare)):
            law = run.controller.law
            if isinstance(law, Robust) and law.layer_radius(law.epsilon, dt) > 1:
                key = "epsilon" if i == 0 else f"compare[{i - 1}].epsilon"
                out.append(
                    f"{key} = {law.epsilon:g} is below {law.thinnest_layer(dt):.3g}, the thinnest boundary layer"
                    f" the {dt * 1e3:g} ms loop keeps stable with an exact model (gain rho/epsilon): the torques will chatter"
                )
        return out

    def run(self, spec: ControlSpec, ctx: Context) -> StageResult:
        robot = ctx.robot
        plan = ctx.results["plan"].value
        joints = plan.joints  # by the closed-form or the numerical IK
        reference = Reference(joints, plan.task)
        q0 = joints.q[0] + spec.q0_offset
        runs = {spec.main.label: spec.main}
        if ctx.compare:
            alts = []
            for other in compared_resolvers(spec.main):
                alt = replace(spec.main, controller=replace(spec.main.controller, resolver=other))
                alts.append(replace(alt, label=f"{alt.controller.law.name}/{other.name}"))
            runs = {r.label: r for r in (spec.main, *alts, *spec.compare)}
        logs: dict[str, SimLog] = {}
        for label, run in runs.items():
            ctx.progress(f"control: {label}")
            logs[label] = run.solve(spec.plant, reference, q0)
        violations = []
        for label, log in logs.items():  # the plant's joints against the limits, the path against the bound
            lim = runs[label].controller.limits or robot.limits
            error = np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1)
            bound = ctx.max_position_error
            violations += check_run(
                "control", label, robot.joint_names, log.t, log.q, log.dq, lim, None, error, bound, log.u
            )
        main = logs[spec.main.label]
        metrics = control_metrics(robot, spec.plant, spec.main, main)
        from . import control_plots as cp

        series = {"sim.csv": sim_series(robot, spec.main, main)}
        plots = {
            "control_path.png": Plot(cp.path, (logs,)),
            "control_torques.png": Plot(cp.torques, (robot, main, spec.main.controller.limits.tau_max)),
            "control_errors.png": Plot(cp.errors, (robot, logs)),
        }
        if getattr(spec.plant.environment, "planes", ()):
            plots["control_force.png"] = Plot(cp.force, (logs, spec.plant.environment.planes[0]))
        if spec.plant.m:
            metrics["elastic"] = elastic_metrics(robot, spec.plant, logs)
            plots["control_deflection.png"] = Plot(cp.deflection, (robot, logs))
        if spec.plant.modes:
            metrics["flexible"] = flexible_metrics(robot, spec.plant, logs, runs)
            plots["control_flexible.png"] = Plot(cp.flexible, (robot, logs))
        if isinstance(spec.main.controller.law, Adaptive):
            plots["control_adaptation.png"] = Plot(cp.adaptation, (robot, spec.main.controller.law, main))
        if ctx.compare:
            table = {label: control_metrics(robot, spec.plant, runs[label], log) for label, log in logs.items()}
            pair = [r.label for r in (spec.main, *alts) if r.controller.resolver.name in ("qp", "closed_form")]
            if len(pair) == 2:
                a, b = logs[pair[0]], logs[pair[1]]
                metrics["qp_vs_closed_form_max_torque_difference"] = float(np.abs(a.u - b.u).max())
            metrics["compare"] = table
            series["compare.csv"] = compare_series(table)
            for i, (label, log) in enumerate(logs.items()):  # every compared run's series, beside the main one's
                if label != spec.main.label:
                    name = f"sim-{i}-{run_slug(label)}.csv"
                    table[label]["series"] = name
                    series[name] = sim_series(robot, runs[label], log)
            plots["compare_torques.png"] = Plot(cp.compare_torques, (robot, logs))
        documents = {"compare.json": metrics["compare"]} if ctx.compare else {}
        return StageResult(
            metrics=metrics, series=series, plots=plots, value=main, documents=documents, violations=violations
        )


def check_force(law: ControlLaw, plant: Plant, prefix: str) -> None:
    """A force law needs a plane, and a desired force that the planes can exert (they push
    along their normals, never pull)."""
    f_d = law.desired_force()
    if not np.any(f_d):
        return
    planes = getattr(plant.environment, "planes", ())
    if not planes:
        raise WorkbenchError(f"the {law.name} law needs a [[control.planes]] to press on", f"{prefix}f_d")
    normals = np.array([p.normal for p in planes])
    coef, *_ = np.linalg.lstsq(normals.T, f_d, rcond=None)
    if np.any(coef < -1e-12) or np.linalg.norm(normals.T @ coef - f_d) > 1e-9 * np.linalg.norm(f_d):
        raise WorkbenchError(
            f"the planes can only push along their normals ({normals.round(4).tolist()}): {f_d.tolist()} N "
            "would need a pull or a force along a plane",
            f"{prefix}f_d",
        )


def check_elastic(run: ControlRun, plant: Plant, prefix: str) -> None:
    """The law reads what the plant's encoders measure (the composite law: motors and links;
    K_tip: a tip sensor), and an MPC, which predicts with the rigid model from one set of
    encoders (motor or link), reads no motors beside the links."""
    law = run.controller.law
    try:
        law.check_measurement(plant.elastic)
        law.check_tip(plant.flexible)
    except WorkbenchError as exc:
        key = exc.key or "law"
        raise WorkbenchError(exc.message, key if key.startswith("plant.") else f"{prefix}{key}") from None
    if np.any(getattr(law, "K_tip", 0.0)) and getattr(run.controller.resolver, "stateful", False):
        raise WorkbenchError(
            "the MPC predicts with the rigid model, whose nodes have no tip deflection for K_tip: run it with "
            "resolver = 'closed_form' or 'qp'",
            f"{prefix}resolver",
        )
    if plant.m and plant.elastic.measured and getattr(run.controller.resolver, "stateful", False):
        raise WorkbenchError(
            "the MPC predicts with the rigid model from one set of encoders, whose nodes have no motor positions or "
            "rates (what encoders = 'both' adds for the composite law and the feedback linearization): run it with "
            "resolver = 'closed_form' or 'qp', or with motor or link encoders",
            f"{prefix}resolver",
        )


def path_joints(robot: Robot, task, plan, points: int = 200) -> np.ndarray:
    """(N, n) configurations along the planned path, to check the elastic joints' frequency
    against the control period before anything runs: the closed-form IK where the robot has
    one, else samples of the joint ranges (seeded)."""
    k = slice(None, None, max(1, task.t.size // points))
    if robot.analytic_ik is not None:
        q, ok = robot.analytic_ik.solve(task.p[k], task.phi[k], getattr(plan, "elbow", 1))
        if ok.any():
            return q[ok]
    lim = robot.limits
    lo, hi = np.maximum(lim.q_min, -np.pi), np.minimum(lim.q_max, np.pi)
    return np.random.default_rng(0).uniform(lo, hi, (points, robot.n))


def elastic_metrics(robot: Robot, plant: Plant, logs: dict[str, SimLog]) -> dict:
    """The elastic joints (stiffness, damping, rotor inertias, encoders), their modes' natural
    frequency and critical damping at the start, and per run the largest deflection
    theta - q and the rms deflection rate (the ringing) of each elastic joint."""
    e = plant.elastic
    first = next(iter(logs.values()))
    q0 = first.q[0]
    names = [robot.joint_names[j] for j in e.joints]
    runs = {}
    for label, log in logs.items():
        if log.theta is None:
            continue
        d = log.theta - log.q[:, e.joints]
        rate = log.dtheta - log.dq[:, e.joints]
        runs[label] = {
            "max_deflection": dict(zip(names, np.abs(d).max(axis=0).tolist(), strict=True)),
            "rms_deflection_rate": dict(zip(names, np.sqrt(np.mean(rate**2, axis=0)).tolist(), strict=True)),
        }
    w = e.frequencies(robot, q0)
    return {
        **e.describe(),
        "natural_frequency_hz_at_start": dict(zip(names, (w / (2 * np.pi)).tolist(), strict=True)),
        "critical_damping_at_start": dict(zip(names, e.critical_damping(robot, q0).tolist(), strict=True)),
        "runs": runs,
    }


def moving_until(log: SimLog) -> float:
    """The time [s] the reference stops moving (its last step above 1e-6 of its largest), the
    run's start if it never moves."""
    step = np.abs(np.diff(log.q_d, axis=0)).max(axis=1)
    moving = np.flatnonzero(step > 1e-6 * step.max()) if step.size and step.max() > 0 else np.zeros(0, int)
    return float(log.t[min(moving[-1] + 1, log.t.size - 1)]) if moving.size else float(log.t[0])


def ringing_frequency(t: np.ndarray, y: np.ndarray) -> float | None:
    """[Hz] of a free vibration y(t) from its zero crossings about its mean (None: fewer than 3)."""
    y = y - y.mean()
    k = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    if k.size < 3:
        return None
    tz = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    return float(0.5 / np.mean(np.diff(tz)))


def closed_loop_modes(plant: Plant, controller, q: np.ndarray, dt: float) -> list[dict] | None:
    """The oscillatory poles of the closed loop (plant and ``controller`` at period ``dt``
    [s]) at rest at the configuration q (n,), the links bent by gravity: the eigenvalues z of
    the Jacobian of one control period, s = log(z) / dt, as natural frequency [Hz] and
    damping ratio (None for a QP or MPC resolver, or a law with a state)."""
    from ..controllers.sim import Reference, control_step, input_layout
    from ..trajectory import JointTrajectory

    c = controller
    if c.resolver.runs_as_qp or getattr(c.resolver, "stateful", False) or c.law.state_size(c.robot):
        return None
    import casadi as ca

    n = plant.robot.n
    step = control_step(plant, c, dt)
    rest = JointTrajectory(t=np.array([0.0, dt]), q=np.vstack([q, q]), dq=np.zeros((2, n)), ddq=np.zeros((2, n)))
    u = np.concatenate([Reference.from_joints(c.robot, rest).rows()[0], np.zeros(2 * n + 3)])
    assert u.size == input_layout(n, c.window(dt)).size
    x0 = np.concatenate([q, np.zeros(n), plant.flexible.equilibrium(q), np.zeros(plant.modes), np.zeros(3)])
    x = ca.SX.sym("x", x0.size)
    J = np.array(ca.Function("period_jacobian", [x], [ca.jacobian(step(x, u)[0], x)])(x0))
    s = np.log(np.linalg.eigvals(J).astype(complex)) / dt
    s = s[s.imag > 1e-6]
    return [{"hz": float(abs(p) / (2 * np.pi)), "damping_ratio": float(-p.real / abs(p))} for p in sorted(s, key=abs)]


SETTLED = 0.01  # of the largest tip deflection of the runs: within it for good, a tip has settled


def flexible_metrics(robot: Robot, plant: Plant, logs: dict[str, SimLog], runs: dict[str, ControlRun]) -> dict:
    """The flexible links (beam data, clamped-free frequencies, tip masses), the elastic
    frequencies at the start with the joints held and free, the main (first) run's closed
    loop modes at its end, and per run (by its label in lower case, runs of other characters
    as one '_') each link's largest tip deflection, its residual vibration after the
    reference stops (largest |tip| about its final value, the end effector's largest error,
    the ringing frequency, the settling time: until the tip stays within 1 % of the largest
    deflection of all runs of its final value), the largest modal energy, and the closed
    loop's modes (closed-form resolvers)."""
    arm = plant.flexible
    first = next(iter(logs.values()))
    q0 = first.q[0]
    names = [k.name for k in arm.links]
    band = SETTLED * max(float(np.abs(log.tip).max()) for log in logs.values() if log.tip is not None)
    out_runs = {}
    for label, log in logs.items():
        if log.tip is None:
            continue
        stop = moving_until(log)
        after = log.t >= stop
        tail, t_after = log.tip[after], log.t[after]
        p_err = np.linalg.norm(log.x_d[after, :3] - log.x[:, :3][after], axis=1)
        settle = {}
        for i, name in enumerate(names):
            out = np.flatnonzero(np.abs(tail[:, i] - tail[-1, i]) > band)
            settle[name] = (
                None
                if out.size and out[-1] == len(tail) - 1
                else float(t_after[out[-1] + 1] - stop if out.size else 0.0)
            )
        out_runs[run_slug(label).replace("-", "_")] = {
            "label": label,
            "max_tip_deflection_mm": dict(zip(names, (np.abs(log.tip).max(axis=0) * 1e3).tolist(), strict=True)),
            "reference_stops_s": stop,
            "residual_tip_vibration_mm": dict(
                zip(names, (np.abs(tail - tail[-1]).max(axis=0) * 1e3).tolist(), strict=True)
            ),
            "tip_settling_s": settle,
            "residual_position_error_mm": float(p_err.max() * 1e3),
            "residual_frequency_hz": {name: ringing_frequency(t_after, tail[:, i]) for i, name in enumerate(names)},
            "max_modal_energy_J": dict(zip(names, log.modal_energy.max(axis=0).tolist(), strict=True)),
            "closed_loop_modes": (
                closed_loop_modes(plant, runs[label].controller, log.q_d[-1], float(log.t[1] - log.t[0]))
                if label in runs
                else None
            ),
        }
    main = next(iter(out_runs.values()), {})
    return {
        "closed_loop_modes_at_end": main.get("closed_loop_modes"),
        "links": arm.describe(),
        "held_joints_hz_at_start": (arm.held_frequencies(q0) / (2 * np.pi)).tolist(),
        "free_joints_hz_at_start": (arm.free_frequencies(q0) / (2 * np.pi)).tolist(),
        "settled_band_mm": band * 1e3,
        "runs": out_runs,
    }


def compared_resolvers(run: ControlRun) -> tuple[TorqueResolver, ...]:
    """The torque resolvers ``workbench compare`` runs beside the main run's: the QP beside a
    closed form, the closed form beside a QP, both beside the MPC (the QP with the MPC's
    force bound, so that the one-step and the horizon version of it are compared)."""
    resolver = run.controller.resolver
    if resolver.name == "mpc":
        return (ClosedForm(), TorqueQP(f_max=resolver.f_max, f_horizon=resolver.f_horizon))
    return (TorqueQP(),) if not resolver.runs_as_qp else (ClosedForm(),)


def needs_contact(law: ControlLaw, plant: Plant) -> bool:
    """Whether :func:`check_contact` has something to check: a law that presses where the path
    meets a plane, and a plane."""
    return bool(getattr(plant.environment, "planes", ())) and law.name in ("impedance", "parallel_force_position")


def check_contact(law: ControlLaw, plant: Plant, task) -> None:
    """Impedance control presses only where the reference enters the plane, parallel control
    needs the reference to reach its surface: say so, with the gap, where it does not."""
    planes = getattr(plant.environment, "planes", ())
    if not needs_contact(law, plant):
        return
    plane = planes[0]
    depth = (plane.point - task.p) @ plane.normal
    enough = depth.max() > 0 if law.name == "impedance" else depth.max() > -1e-9
    if not enough:
        k = int(np.argmax(depth))
        what = "enter" if law.name == "impedance" else "reach"
        raise WorkbenchError(
            f"the reference does not {what} the plane: the closest it gets is {abs(depth[k]):.4g} m "
            f"{'from' if depth[k] < 0 else 'on'} it (t = {task.t[k]:.3f} s), and the {law.name} law "
            "presses only where the path does",
            "control",
        )


COMPARE_COLUMNS = (
    "max_joint_error",
    "rms_joint_error",
    "max_position_error_m",
    "rms_position_error_m",
    "max_position_error_last_s_m",
    "saturation_count",
    "chattering",
    "step_us",
)


def compare_series(table: dict[str, dict]) -> Series:
    """compare.csv: one row per run (index, then the numbers of COMPARE_COLUMNS and max |tau|)."""
    n = len(next(iter(table.values()))["max_abs_tau"])
    columns = ("run", *COMPARE_COLUMNS, *(f"max_abs_tau{i + 1}" for i in range(n)))
    rows = [[i, *(float(m[c]) for c in COMPARE_COLUMNS), *m["max_abs_tau"]] for i, m in enumerate(table.values())]
    return Series(columns, np.array(rows, dtype=float))


def control_metrics(robot: Robot, plant: Plant, run: ControlRun, log: SimLog) -> dict:
    """Tracking errors, torques, saturation, chattering, solver statuses and timing of a run."""
    c = run.controller
    e = log.q_d - log.q
    e_norm = np.linalg.norm(e, axis=1)
    p_err = np.linalg.norm(log.x_d[:, :3] - log.x[:, :3], axis=1)
    last = log.t >= log.t[-1] - 1.0
    duration = float(log.t[-1] - log.t[0])
    tau_max = c.limits.tau_max if c.limits is not None else robot.limits.tau_max
    out = {
        "label": run.label,
        "law": c.law.name,
        "resolver": c.resolver.name,
        "solver": getattr(c.resolver, "solver", None),
        "integrator": run.integrator,
        "gains": c.law.gains(),
        "plant": plant.effects,
        "payload_kg": plant.payload.mass,
        "substeps": plant.substeps,
        "plant_pi": plant.robot.pi.tolist(),
        "model_pi": c.model_pi(plant).tolist(),
        "pi_names": list(robot.pi_names),
        "n_steps": int(log.t.size),
        "max_joint_error": float(e_norm.max()),
        "rms_joint_error": float(np.sqrt(np.mean(e_norm**2))),
        "max_joint_error_per_joint": np.abs(e).max(axis=0).tolist(),
        "max_position_error_m": float(p_err.max()),
        "rms_position_error_m": float(np.sqrt(np.mean(p_err**2))),
        "max_joint_error_last_s": float(e_norm[last].max()),
        "rms_joint_error_last_s": float(np.sqrt(np.mean(e_norm[last] ** 2))),
        "max_position_error_last_s_m": float(p_err[last].max()),
        "rms_position_error_last_s_m": float(np.sqrt(np.mean(p_err[last] ** 2))),
        "max_abs_tau": np.abs(log.tau).max(axis=0).tolist(),
        "tau_max": np.asarray(tau_max).tolist(),
        "saturation_count": int(np.any(np.abs(log.u) > np.asarray(tau_max) * (1 + TOLERANCE), axis=1).sum()),
        "chattering": float(np.abs(np.diff(log.tau, axis=0)).sum() / max(duration, 1e-12)),
        "qp_status": log.qp_status,
        "step_us": log.step_us,
        "solve_s": log.step_us * log.t.size * 1e-6,
    }
    if log.solve_times is not None:
        out["mpc"] = mpc_metrics(log)
    else:  # the closed loop as compiled C or interpreted: [control] compiled, or where it pays
        out["compiled"] = log.compiled
    planes = getattr(plant.environment, "planes", ())
    if planes:
        out |= contact_metrics(planes[0], log, plant)
    if isinstance(c.law, Adaptive):
        final = log.xc[-1]
        out["pi_hat_final"] = {name: float(final[i]) for i, name in enumerate(log.xc_names)}
        out["payload_estimate_kg"] = payload_estimate(robot, final)
        out["payload_found_s"] = payload_found(robot, log.t, log.xc, plant.payload.mass)
    return out


def mpc_metrics(log: SimLog) -> dict:
    """The MPC's shape and solver, its solve time per control step [ms] (median, p99, max: the
    first step iterates from a held guess), iterations, and how long the reference is held
    at its end (the horizon looks past it over the last ``preview_s``)."""
    ms = log.solve_times * 1e3
    h = log.horizon
    its = log.iterations
    return {
        **h,
        "solve_ms": {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())},
        "iterations_per_step": {"median": float(np.median(its)), "max": int(its.max()), "first": int(its[0])},
        "reference_held_s": float(min(h["preview_s"], log.t[-1] - log.t[0])),
        "predicted_torques": {f"{log.t[k]:.3f}": v.tolist() for k, v in (log.predictions or {}).items()},
    }


def contact_metrics(plane: CompliantPlane, log: SimLog, plant: Plant) -> dict:
    """The normal force against its desired value: first contact, final value (mean of the
    last second), error after the transient (1 s after contact), overshoot and 2 % settling
    time; the position error along the plane."""
    n = plane.normal
    f_n = log.f @ n
    f_dn = log.f_d @ n
    touching = f_n > 0
    out = {"environment": plant.environment.describe(), "contact": bool(touching.any())}
    tangent = np.eye(3) - np.outer(n, n)
    e_t = np.linalg.norm((log.x_d[:, :3] - log.x[:, :3]) @ tangent, axis=1)
    last = log.t >= log.t[-1] - 1.0
    out |= {
        "max_tangential_error_m": float(e_t.max()),
        "rms_tangential_error_m": float(np.sqrt(np.mean(e_t**2))),
        "final_tangential_error_m": float(e_t[-1]),
        "max_normal_force_N": float(f_n.max()),
        "max_penetration_m": float(log.depth.max()),
    }
    if not touching.any():
        return out
    k0 = int(np.argmax(touching))
    final = float(np.mean(f_n[last]))
    settle_ref = final if not np.any(f_dn) else float(f_dn[-1])
    outside = np.abs(f_n - settle_ref) > 0.02 * abs(settle_ref) if settle_ref else np.zeros_like(f_n, dtype=bool)
    outside[:k0] = True
    settled = np.flatnonzero(outside)
    after = log.t >= log.t[k0] + 1.0
    out |= {
        "contact_time_s": float(log.t[k0]),
        "force_final_N": final,
        "overshoot_percent": float(100 * (f_n.max() - settle_ref) / abs(settle_ref)) if settle_ref else None,
        "settling_time_s": (
            float(log.t[settled[-1] + 1] - log.t[k0]) if settled.size and settled[-1] + 1 < log.t.size else None
        ),
    }
    if np.any(f_dn):
        err = np.abs(f_n - f_dn)[after]
        out |= {
            "desired_force_N": float(f_dn[-1]),
            "max_force_error_after_transient_N": float(err.max()) if err.size else None,
            "rms_force_error_after_transient_N": float(np.sqrt(np.mean(err**2))) if err.size else None,
        }
    return out


def payload_estimate(robot: Robot, pi_hat: np.ndarray) -> float:
    """The end-effector body's mass in ``pi_hat`` minus its nominal mass [kg]."""
    mass_row = robot.chain.body_params[robot.chain.ee_joint, 0]
    return float(mass_row @ (np.asarray(pi_hat) - robot.pi))


PAYLOAD_TOLERANCE = 0.02  # of the payload's mass (at least 0.02 kg): "found" once within it for good


def payload_found(robot: Robot, t: np.ndarray, pi_hat: np.ndarray, payload: float) -> float | None:
    """The time [s] from which the payload estimate (:func:`payload_estimate` of each row of
    ``pi_hat``, (N, p)) stays within 2 % of the true ``payload`` [kg]; None when it ends outside."""
    mass_row = robot.chain.body_params[robot.chain.ee_joint, 0]
    estimate = (np.asarray(pi_hat) - robot.pi) @ mass_row
    off = np.abs(estimate - payload) > PAYLOAD_TOLERANCE * max(abs(payload), 1.0)
    if off[-1]:
        return None
    return float(t[np.flatnonzero(off)[-1] + 1]) if off.any() else float(t[0])


def compare_table(control: dict) -> str:
    """The terminal table of ``workbench compare`` from the summary this stage wrote: one row per run."""
    forces = any("force_final_N" in m for m in control["compare"].values())
    head = ("run", "max |e_q|", "max |e_p| [m]", "last 1 s [m]", "max |tau|", "sat", "chatter", "step [us]")
    rows = [head + (("f final [N]", "f max [N]", "settle [s]") if forces else ())]
    for label, m in control["compare"].items():
        row = (
            label,
            f"{m['max_joint_error']:.3g}",
            f"{m['max_position_error_m']:.3g}",
            f"{m['max_position_error_last_s_m']:.3g}",
            " ".join(f"{v:.3g}" for v in m["max_abs_tau"]),
            str(m["saturation_count"]),
            f"{m['chattering']:.4g}",
            f"{m['step_us']:.1f}",
        )
        if forces:
            settle = m.get("settling_time_s")
            row += (
                f"{m.get('force_final_N', 0.0):.4g}",
                f"{m.get('max_normal_force_N', 0.0):.4g}",
                "-" if settle is None else f"{settle:.3g}",
            )
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        for r in rows
    ]
    lines.insert(1, "-" * len(lines[0]))
    if "qp_vs_closed_form_max_torque_difference" in control:
        lines.append(f"QP vs closed form: max |u_qp - u_cf| = {control['qp_vs_closed_form_max_torque_difference']:.3g}")
    return "\n".join(lines)
