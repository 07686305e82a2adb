"""The identification stage: excite the robot, make the data, estimate pi, validate.

``[identify]`` reads the excitation (``[identify.excitation]``: a finite Fourier series),
the data (``[identify.data]``: simulated from the true robot, with payload and noise, or a
CSV) and the estimators; the estimate is validated on a second trajectory: the plan of
``[identify.validation]`` (the stairway) tracked under computed torque by the same true
robot, or, for a robot without a closed-form IK, a second random excitation; such a robot
with a CSV (no plan to turn into joint motion, no excitation to draw a second one from) is
validated on the last ``HOLD_OUT`` of its log, kept out of the fit.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers.plant import Payload, Plant
from ..errors import WorkbenchError
from ..identification.base import base_parameters
from ..identification.bodies import pseudo_inertia
from ..identification.data import TORQUES, IdentificationData, read_csv, simulate_data
from ..identification.estimate import METHODS, Identification, estimates_csv, identify, predicted
from ..identification.excitation import (
    CRITERIA,
    HESSIANS,
    Excitation,
    check_limits,
    optimal_excitation,
    random_excitation,
    regressor_cond,
)
from ..identification.uncertainty import bootstrap_std
from ..ocp.joints import task_to_joints
from ..problem import Table
from ..robots import Robot
from ..trajectory import sample_count
from .base import Context, Plot, Reading, Series, StageResult, joint_columns

STAIRWAY = Path(__file__).resolve().parent.parent / "problems" / "stairway.toml"
SIMULATED_ONLY = ("noise_q", "noise_tau", "quantization", "seed")  # [identify.data] keys that make simulated data
RESERVED_OUTPUTS = ("excitation.csv", "validation.csv", "parameters.csv", "summary.json")
HOLD_OUT = 0.2  # the share of a CSV log, its last samples, validated on when no plan can be simulated


@dataclass(frozen=True)
class IdentifySpec:
    methods: tuple[str, ...]
    excitation: Excitation | None  # None with data.csv
    rate: float
    periods: int
    plant: Plant
    noise_q: float
    noise_tau: np.ndarray
    quantization: float
    cutoff: float
    seed: int
    validation: Path
    design: ExcitationDesign
    csv: Path | None = None
    adaptive: Path | None = None
    data: IdentificationData | None = None  # the CSV's samples, read with the table
    validation_plan: Any = None  # the [plan] spec of validation, read with the table (robots with a closed-form IK)
    adaptive_runs: tuple | None = None  # the [plan] and [control] specs of adaptive, read with the table
    torque: str = "held"  # how the torques relate to the differentiated positions (data.TORQUES)
    bootstrap: int = 30  # draws of the bootstrap std of differentiated data (0: the least squares' own)


@dataclass(frozen=True)
class ExcitationDesign:
    """Whether to optimize the random start, and the NLP's options."""

    optimize: bool
    criterion: str
    samples: int
    margin: float
    max_iter: int
    hessian: str = "exact"
    export: str | None = None  # a CSV of the excitation's joint positions, in the result folder


class IdentifyStage:
    name = "identify"
    needs: tuple[str, ...] = ()

    def read(self, t: Table, robot: Robot, reading: Reading) -> IdentifySpec:
        n = robot.n
        ten = robot.pi.size == 10 * robot.n and robot.name != "scara"
        dt = t.table("data")  # a table, or one line naming identify.data
        if not dt.has("files"):
            methods = t.strings("methods", [m for m in METHODS if m != "pseudo_inertia"], choices=METHODS)
        else:
            methods = t.strings("methods", ["ols", "wls", *(["pseudo_inertia"] if ten else [])], choices=METHODS)
        if "pseudo_inertia" in methods and not ten:
            raise t.error(
                "methods",
                f"methods that fit {robot.name}: pseudo_inertia needs the ten standard parameters of each body (URDF robots)",
                list(methods),
            )
        if t.has("joints") or t.has("locked"):
            if not dt.has("files"):
                raise t.error(
                    "joints" if t.has("joints") else "locked",
                    "joints and locked beside [identify.data] files only (the joints a robot's logs hold)",
                )
            robot = self._active_robot(t, robot)
        if dt.has("files"):  # a real robot's logs
            from .identify_log import read_log_table

            if t.has("excitation"):
                raise t.error("excitation", "no excitation table with data.files (the logs are the excitation)")
            spec = read_log_table(t, dt, robot, methods)
            t.finish()
            return spec
        csv = None
        if dt.has("csv"):
            csv = dt.path("csv", "a CSV file")
            if t.has("excitation"):
                raise t.error("excitation", "no excitation table with data.csv (the data are the excitation)")
            for key in SIMULATED_ONLY:  # refused rather than ignored: a CSV's samples are used as they are
                if dt.has(key):
                    raise dt.error(
                        key, f"no {key} beside csv ({key} is for simulated data; a CSV's samples are used as they are)"
                    )
        excitation, design, rate, periods = None, ExcitationDesign(False, "cond", 60, 0.05, 150), 1000.0, 1
        if csv is None:
            excitation, design, rate, periods = self._excitation(t, robot)
        pay = dt.table("payload")
        with dt.checking():
            payload = Payload(mass=pay.number("mass", 0.0, min=0.0), offset=pay.vector("offset", 3, [0.0, 0.0, 0.0]))
        pay.finish()
        noise_q = dt.number("noise_q", 0.0, min=0.0)
        noise_tau = dt.vector_or_scalar("noise_tau", n, 0.0, min=0.0)
        quantization = dt.number("quantization", 0.0, min=0.0)
        cutoff = dt.number("cutoff", 20.0, min=0.0, strict_min=True)
        data_seed = dt.integer("seed", 0, min=0)
        torque = dt.string("torque", "held", choices=TORQUES)
        dt.finish()
        bootstrap = t.integer("bootstrap", 30, min=0)
        if csv is None and cutoff >= rate / 2:  # a CSV's own rate is checked where it is differentiated
            raise dt.error("cutoff", f"a cut-off below the Nyquist frequency ({rate / 2:g} Hz)", cutoff)
        vt = t.table("validation")
        validation = vt.path("plan", "a problem file with a [plan] table", str(STAIRWAY))
        adaptive, adaptive_runs, validation_plan = None, None, None
        if vt.has("adaptive"):
            adaptive = vt.path("adaptive", "a problem file with an adaptive [control] table")
        vt.finish()
        t.finish()
        if robot.analytic_ik is not None:  # the plan becomes joint motion: read it now, with its errors
            with vt.checking():
                validation_plan = reading.other(validation, "plan")
        if adaptive is not None:
            from ..controllers.laws import Adaptive

            with vt.checking():
                adaptive_runs = (reading.other(adaptive, "plan"), reading.other(adaptive, "control"))
            if not isinstance(adaptive_runs[1].main.controller.law, Adaptive):
                raise vt.error("adaptive", "a problem file whose [control] law is adaptive", str(adaptive))
        with t.checking():
            plant = Plant.with_payload(robot, payload)
        data = None if csv is None else self._read_csv(dt, csv, robot, cutoff, torque)
        return IdentifySpec(
            methods,
            excitation,
            rate,
            periods,
            plant,
            noise_q,
            noise_tau,
            quantization,
            cutoff,
            data_seed,
            validation,
            design,
            csv,
            adaptive,
            data,
            validation_plan,
            adaptive_runs,
            torque,
            bootstrap,
        )

    def _active_robot(self, t: Table, robot: Robot) -> Robot:
        """``[identify] joints`` of the URDF, every other locked at ``locked = { joint = value }``
        (pinocchio's reduced model; a mimic joint follows its leader, other joints default to 0
        within their limits)."""
        if "urdf" not in robot.info:
            raise t.error("joints", f"a URDF robot to choose joints of ({robot.name} has no URDF)")
        joints = t.strings("joints")
        lt = t.table("locked")
        values = {name: lt.number(name) for name in list(lt.data)}
        lt.finish()
        from ..robots.urdf import load_urdf

        with t.checking():
            return load_urdf(robot.info["urdf"], None, joints, values)

    def _read_csv(self, dt: Table, csv: Path, robot: Robot, cutoff: float, torque: str) -> IdentificationData:
        """The samples of ``[identify.data] csv``, checked now: a bad file fails before any
        stage runs (errors under ``identify.data.csv``, never quoting the file)."""
        with dt.checking():
            data = read_csv(csv, robot.n, cutoff, torque)
        if robot.analytic_ik is None:  # validated on its held-out end (see _identify)
            try:
                data.split(HOLD_OUT)
            except WorkbenchError:
                raise dt.located(
                    WorkbenchError(
                        f"{csv}: {data.t.size} samples are too few to fit on some and hold the last "
                        f"{100 * HOLD_OUT:g} % out for validation",
                        "csv",
                    )
                ) from None
        return data

    def _excitation(self, t: Table, robot: Robot):
        """The ``[identify.excitation]`` table: (random start, design options, rate, periods)."""
        n = robot.n
        ex = t.table("excitation")
        kind = ex.string("kind", "random", choices=("random", "optimized"))
        criterion = ex.string("criterion", "cond", choices=CRITERIA)
        samples = ex.integer("samples", 60, min=10, max=10_000)
        margin = ex.number("margin", 0.05, min=0.0, max=0.5)
        max_iter = ex.integer("max_iter", 150, min=1, max=100_000)
        hessian = ex.string("hessian", "exact" if robot.name == "scara" else "limited-memory", choices=HESSIANS)
        export = ex.string("export", None) if ex.has("export") else None
        if export is not None and (
            not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*\.csv", export) or export in RESERVED_OUTPUTS
        ):
            raise ex.error(
                "export",
                "a CSV file name for the result folder (letters, digits, _ . -; ending in .csv; not "
                + ", ".join(RESERVED_OUTPUTS)
                + ")",
                export,
            )
        q0 = ex.vector("q0", n, (robot.limits.q_min + robot.limits.q_max) / 2)
        half = (
            np.where(
                np.isfinite(robot.limits.q_max - robot.limits.q_min), robot.limits.q_max - robot.limits.q_min, 2 * np.pi
            )
            / 2
        )
        amplitude = ex.vector_or_scalar("amplitude", n, (0.15 * half).tolist(), min=0.0, strict_min=True)
        frequency = ex.number("base_frequency", 0.2, min=0.0, strict_min=True)
        harmonics = ex.integer("harmonics", 5, min=1, max=100)
        periods = ex.integer("periods", 1, min=1, max=1000)
        rate = ex.number("rate", 1000.0, min=10.0, max=1e5)
        seed = ex.integer("seed", 0, min=0)
        ex.finish()
        with ex.checking():  # the data's samples: periods x rate / base_frequency
            text = f"{periods} period{'s' if periods != 1 else ''} of {frequency:.6g} Hz at {rate:.6g} Hz"
            sample_count(periods / frequency, rate, "base_frequency", text)
        excitation = random_excitation(q0, amplitude, 2 * np.pi * frequency, harmonics, seed)
        design = ExcitationDesign(kind == "optimized", criterion, samples, margin, max_iter, hessian, export)
        q = excitation.sample(rate).q
        outside = (q < robot.limits.q_min - 1e-9) | (q > robot.limits.q_max + 1e-9)
        if outside.any():
            k, j = np.argwhere(outside)[0]
            raise ex.error(
                "amplitude",
                f"an excitation inside the joint limits: joint {robot.joint_names[j]} leaves "
                f"[{robot.limits.q_min[j]:.4g}, {robot.limits.q_max[j]:.4g}] at t = {k / rate:.3f} s",
            )
        return excitation, design, rate, periods

    def check(self, spec: IdentifySpec, robot: Robot, specs: dict) -> None:
        """No rule spans this stage and another."""

    def run(self, spec: IdentifySpec, ctx: Context) -> StageResult:
        robot = ctx.robot
        from .identify_log import LogIdentifySpec, run_log

        if isinstance(spec, LogIdentifySpec):
            return run_log(spec, spec.robot, ctx.progress)
        base = base_parameters(robot)
        excitation, design_metrics = spec.excitation, {"kind": "random"}
        if spec.data is not None:  # read with the table
            return self._identify(ctx, spec, base, spec.data, {"kind": "csv", "file": str(spec.csv)}, None)
        if spec.design.optimize:
            ctx.progress("identify: optimizing the excitation (IPOPT)")
            d = spec.design
            design = optimal_excitation(
                robot,
                base,
                spec.excitation,
                robot.limits,
                d.criterion,
                d.samples,
                d.margin,
                d.max_iter,
                spec.rate,
                hessian=d.hessian,
            )
            excitation = design.excitation
            design_metrics = {
                "kind": "optimized",
                "criterion": design.criterion,
                "hessian": spec.design.hessian,
                "status": design.status,
                "solve_s": design.solve_s,
                "cond_random": design.cond_random,
            }
        else:
            check_limits(robot, excitation.sample(spec.rate), robot.limits, "identify.excitation")
        joints = excitation.sample(spec.rate, spec.periods)
        ctx.progress("identify: simulating the excitation")
        data = simulate_data(
            spec.plant,
            robot,
            joints,
            spec.noise_q,
            spec.noise_tau,
            spec.quantization,
            spec.cutoff,
            spec.seed,
            spec.torque,
        )
        return self._identify(ctx, spec, base, data, design_metrics, excitation)

    def _identify(self, ctx: Context, spec, base, data, design_metrics: dict, excitation) -> StageResult:
        robot = ctx.robot
        held_out = spec.data is not None and robot.analytic_ik is None
        if held_out:  # no plan to simulate that a user's log compares with: validate on its own end
            data, validation = data.split(HOLD_OUT)
            validated_on = f"the last {100 * HOLD_OUT:g} % of the log (held out)"
            ctx.progress(f"identify: estimating on the first {100 - 100 * HOLD_OUT:g} % of the log")
        else:
            ctx.progress("identify: estimating")
        try:
            result = identify(robot, data, spec.methods, base)
        except WorkbenchError as exc:  # too few samples, unexcited parameters: the CSV's fault
            if spec.csv is None or exc.key != "data" or exc.file is not None:
                raise
            part = f" (its first {100 - 100 * HOLD_OUT:g} %, {data.t.size} samples)" if held_out else ""
            raise WorkbenchError(f"{spec.csv}{part}: {exc.message}", "identify.data.csv", str(ctx.problem)) from None
        residual_std = {m: e.std for m, e in result.estimates.items()}
        std_method = "least squares (residuals)"
        if data.differentiation is not None and spec.bootstrap > 0:
            ctx.progress(f"identify: bootstrap std ({spec.bootstrap} draws)")
            std = bootstrap_std(robot, data, result, spec.bootstrap, spec.seed)
            result = replace(result, estimates={m: replace(e, std=std[m]) for m, e in result.estimates.items()})
            std_method = f"bootstrap ({spec.bootstrap} draws of re-noised, re-differentiated positions and torques)"
        if not held_out:
            validation, validated_on = self._simulated_validation(ctx, spec, data)
        metrics = identification_metrics(robot, spec.plant, result, validation)
        for m, e in metrics["methods"].items():
            e["std_residual"] = residual_std[m].tolist()
        metrics |= {
            "std_method": std_method,
            "validated_on": validated_on,
            "fit_samples": int(data.t.size),
            "validation_samples": int(validation.t.size),
        }
        metrics["excitation"] = design_metrics | {"cond_data": result.cond}
        online = None
        if spec.adaptive is not None:
            ctx.progress(f"identify: the adaptive run of {spec.adaptive.name}")
            online = adaptive_estimate(robot, *spec.adaptive_runs)
            truth = base.of(spec.plant.robot.pi)
            metrics["adaptive"] = {
                "problem": str(spec.adaptive),
                "adapted": list(online[1]),
                "beta": base.of(online[0]).tolist(),
                "relative_error": ((base.of(online[0]) - truth) / truth).tolist(),
            }
        if excitation is not None:
            metrics["excitation"]["cond"] = regressor_cond(robot, base, excitation.sample(spec.rate))
        n = robot.n
        series = {
            "excitation.csv": Series(
                ("t", *joint_columns(n, ("q", "dq", "ddq", "tau"))),
                np.column_stack([data.t, data.q, data.dq, data.ddq, data.tau]),
            ),
            "validation.csv": validation_series(robot, result, validation),
        }
        from . import identify_plots as ip

        plots = {
            "identify_excitation.png": Plot(ip.excitation, (robot, data)),
            "identify_validation.png": Plot(ip.validation, (robot, result, validation, validated_on)),
            "identify_parameters.png": Plot(ip.parameters, (result, spec.plant), {"online": online}),
        }
        texts = {"parameters.csv": parameter_table(robot, result, spec.plant)}
        if excitation is not None and spec.design.export is not None:
            texts[spec.design.export] = excitation_csv(robot, excitation.sample(spec.rate, spec.periods))
            metrics["excitation"]["export"] = spec.design.export
        return StageResult(metrics=metrics, series=series, plots=plots, value=result, texts=texts)

    def _simulated_validation(self, ctx: Context, spec: IdentifySpec, data: IdentificationData):
        """(validation data, what they are): the true plant on the plan of
        ``[identify.validation]``, or, with no closed-form IK to turn a plan into joint
        motion, on a second random excitation of the same reach."""
        robot = ctx.robot
        if robot.analytic_ik is not None:
            ctx.progress(f"identify: validating on the plan of {spec.validation.name}")
            return validation_data(robot, spec.plant, spec.validation_plan), f"the plan of {spec.validation.stem}"
        ctx.progress("identify: validating on a second excitation")
        e = spec.excitation
        other = random_excitation(e.q0, np.abs(data.q - e.q0).max(axis=0), e.omega_f, e.a.shape[1], 1000)
        return simulate_data(spec.plant, robot, other.sample(spec.rate)), "a second excitation"


def adaptive_estimate(robot: Robot, plan, control) -> tuple[np.ndarray, tuple[str, ...]]:
    """(final pi_hat, adapted parameter names) of an adaptive control problem's ``plan`` and
    ``control`` specs, tracked by its plant."""
    from ..controllers.sim import Reference

    task = plan.path.sample(plan.rate)
    joints = task_to_joints(robot, plan.path, task, plan.elbow, plan.limits, singular_ok=True)
    log = control.main.solve(control.plant, Reference(joints, task), joints.q[0])
    return log.xc[-1], control.main.controller.law.adapt


def validation_data(robot: Robot, plant: Plant, plan) -> IdentificationData:
    """A ``plan`` spec tracked by the true robot under computed torque (exact data)."""
    from ..controllers.laws import InverseDynamics, Model
    from ..controllers.sim import Reference, simulate
    from ..controllers.step import Controller

    task = plan.path.sample(plan.rate)
    joints = task_to_joints(robot, plan.path, task, plan.elbow, plan.limits, singular_ok=True)
    law = InverseDynamics(model=Model("true"), K_P=2500.0, K_D=100.0)
    log = simulate(plant, Controller(robot, law), Reference(joints, task))
    return IdentificationData(t=log.t, q=log.q, dq=log.dq, ddq=log.ddq, tau=log.tau)


def identification_metrics(robot: Robot, plant: Plant, result: Identification, validation) -> dict:
    base = result.base
    truth = base.of(plant.robot.pi)
    out = {
        "rank": base.rank,
        "base_parameters": list(base.names),
        "unidentifiable": list(base.unidentifiable),
        "cond": result.cond,
        "true_base": truth.tolist(),
        "payload_kg": plant.payload.mass,
        "pi_names": list(robot.pi_names),
        "plant_pi": plant.robot.pi.tolist(),  # the truth the data were made with
        "model_pi": robot.pi.tolist(),  # the prior whose split of each combination pi_hat keeps
        "methods": {},
    }
    for name, e in result.estimates.items():
        err = predicted(robot, e.pi_hat, validation) - validation.tau
        out["methods"][name] = {
            "beta": e.beta.tolist(),
            "std": e.std.tolist(),
            "rel_std_percent": e.rel_std_percent.tolist(),
            "error_in_std": ((e.beta - truth) / np.maximum(e.std, 1e-300)).tolist(),
            # one number for a sweep: the base parameters' error, 100 |beta - beta_true| / |beta_true|
            "base_error_percent": float(100 * np.linalg.norm(e.beta - truth) / max(np.linalg.norm(truth), 1e-300)),
            "pi_hat": e.pi_hat.tolist(),
            "residual_rms": e.residual_rms.tolist(),
            "validation_rms": np.sqrt(np.mean(err**2, axis=0)).tolist(),
            "validation_max": np.abs(err).max(axis=0).tolist(),
            "solve_s": e.solve_s,
        }
        if robot.pi.size == 10 * robot.n and robot.name != "scara":  # ten standard parameters a body
            out["methods"][name]["min_pseudo_inertia_eigenvalue"] = [
                float(np.linalg.eigvalsh(pseudo_inertia(e.pi_hat[10 * j : 10 * j + 10])).min()) for j in range(robot.n)
            ]
    return out


def parameter_table(robot: Robot, result: Identification, plant: Plant) -> str:
    """parameters.csv: one row per base parameter (kind "base", its combination of pi) and
    per entry of pi (kind "pi": pi_hat, without std), with the true value and each method's
    estimate, std and relative std [%]."""
    return estimates_csv(robot.pi_names, result, plant.robot.pi, "true")


def validation_series(robot: Robot, result: Identification, validation: IdentificationData) -> Series:
    n = robot.n
    cols = ["t", *(f"tau{i + 1}" for i in range(n))]
    data = [validation.t, validation.tau]
    for name, e in result.estimates.items():
        cols += [f"tau{i + 1}_{name}" for i in range(n)]
        data.append(predicted(robot, e.pi_hat, validation))
    return Series(tuple(cols), np.column_stack(data))


def excitation_csv(robot: Robot, joints) -> str:
    """The excitation as a controller replays it: ``t`` [s] and each joint's position
    (named by the joint; rad, or m for prismatic joints), one row a sample."""
    head = ",".join(["t", *robot.joint_names])
    rows = np.column_stack([joints.t, joints.q])
    return head + "\n" + "\n".join(",".join(f"{v:.10g}" for v in row) for row in rows) + "\n"
