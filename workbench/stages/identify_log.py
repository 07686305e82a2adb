"""The identification stage on a real robot's logs (``[identify.data] files``).

Read with the table (a bad file, column or unit fails before any stage runs): the log
(:mod:`workbench.identification.logs`) and the joint terms of ``[identify.model]``. Run: the
base parameters of the :class:`~workbench.identification.drive.DriveModel`, its regressor
and the torques through the same low-pass (parallel filtering), each estimate with its
standard deviations, the poorly excited base parameters and the physical constraints it
breaks, validated on the held-out end of the log (or on other files) against the URDF's own
parameters, and the identified URDF (the consistent estimate's bodies).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError
from ..identification.drive import DriveModel, DriveTerms, body_consistent, physical_violations
from ..identification.estimate import estimates_csv
from ..identification.logs import (
    EFFORT_UNITS,
    POSITION_UNITS,
    QUANTITIES,
    TIME_UNITS,
    VELOCITY_UNITS,
    ColumnMap,
    LogData,
    LogSpec,
    filter_columns,
    read_log,
)
from ..problem import Table
from ..robots import Robot
from .base import Plot, Series, StageResult, joint_columns

LOG_KEYS = ("files", "validation_files", "payload_files")


@dataclass(frozen=True)
class LogIdentifySpec:
    """What the log identification reads: the spec, the data (and validation data, or the
    held-out fraction), the joint terms, the options."""

    log: LogSpec
    data: LogData
    validation: LogData | None
    hold_out: float
    terms: DriveTerms
    prior_weight: float
    poorly_excited_percent: float
    filter_regressor: bool
    methods: tuple[str, ...]
    robot: Robot  # the problem's, or its [identify] joints with the others locked
    compiled: bool | None = None  # the base regressor as compiled C; None: where it pays (many samples)
    drive_gain: bool = False  # the efforts are in driver units: k_j u_j = tau_j, k identified
    payload: LogData | None = None  # a log with a known payload on (payload_files), for the gains
    payload_spec: object = None  # its Payload


def _files(dt: Table, key: str) -> tuple[Path, ...]:
    value = dt.data.get(key)
    dt.used.add(key)
    dt.asked.add(key)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise dt.error(key, "a CSV file or a non-empty list of them", value)
    out = []
    for i, v in enumerate(value):
        one = Table({f"{key}[{i}]": v}, dt.sources.get(key, dt.file), dt.prefix, roots=dt.roots)
        out.append(one.path(f"{key}[{i}]", "a CSV file"))
    return tuple(out)


def _column(ct: Table, name: str, n: int, required: bool):
    if not ct.has(name):
        if required:
            raise ct.error(name, 'a pattern with {joint} or {index} ("{joint}_position") or a list of n names')
        ct.used.add(name)
        return None
    value = ct.data[name]
    ct.used.add(name)
    if isinstance(value, str):
        if "{joint}" not in value and "{index}" not in value:
            raise ct.error(name, "a pattern with {joint} or {index}, or a list of column names", value)
        try:
            value.format(joint="j", index=1)
        except (KeyError, IndexError, ValueError):
            raise ct.error(name, "a pattern whose only fields are {joint} and {index}", value) from None
        return value
    if isinstance(value, list) and len(value) == n and all(isinstance(v, str) for v in value):
        return tuple(value)
    raise ct.error(name, f"a pattern with {{joint}} or a list of {n} column names (joint order)", value)


def _units(ut: Table, n: int) -> dict:
    tables = {"q": POSITION_UNITS, "dq": VELOCITY_UNITS, "tau": EFFORT_UNITS}
    out = {}
    for name in QUANTITIES:
        if not ut.has(name):
            continue
        value = ut.data[name]
        ut.used.add(name)
        values = [value] * n if isinstance(value, str) else value
        if not isinstance(values, list) or len(values) != n or not all(v in tables[name] for v in values):
            raise ut.error(name, f"one of {', '.join(map(repr, tables[name]))}, or a list of {n} of them", value)
        out[name] = value
    ut.finish()
    return out


def read_log_table(t: Table, dt: Table, robot: Robot, methods: tuple[str, ...]) -> LogIdentifySpec:
    """The ``[identify.data]`` of a log and ``[identify.model]``, the files read and checked."""
    n = robot.n
    files = _files(dt, "files")
    validation = _files(dt, "validation_files") if dt.has("validation_files") else None
    ct = dt.table("columns")
    columns = ColumnMap(q=_column(ct, "q", n, True), tau=_column(ct, "tau", n, True), dq=_column(ct, "dq", n, False))
    ct.finish()
    units = _units(dt.table("units"), n)
    time = dt.string("time", "t")
    time_unit = dt.string("time_unit", "s", choices=tuple(TIME_UNITS))
    kt = dt.vector("torque_constant", n, None, min=0.0, strict_min=True) if dt.has("torque_constant") else None
    kr = dt.vector("gear_ratio", n, None, min=0.0, strict_min=True) if dt.has("gear_ratio") else None
    tolerance = dt.number("tolerance", None, min=0.0)
    window = None
    if dt.has("window"):
        w = dt.vector("window", 2)
        if not w[1] > w[0] >= 0:
            raise dt.error("window", "[t0, t1] with 0 <= t0 < t1 [s from the first sample]", w.tolist())
        window = (float(w[0]), float(w[1]))
    max_gap = dt.number("max_gap", None, min=0.0, strict_min=True)
    resample = dt.boolean("resample", True)
    cutoff = dt.number("cutoff", 20.0, min=0.0, strict_min=True)
    decimate = dt.integer("decimate", 1, min=1, max=1000)
    logged_velocity = dt.boolean("use_logged_velocity", False)
    if logged_velocity and columns.dq is None:
        raise dt.error("use_logged_velocity", "columns.dq (there are no logged velocities to use)", True)
    hold_out = dt.number("hold_out", 0.2, min=0.0, max=0.9)
    filter_regressor = dt.boolean("filter_regressor", True)
    compiled = t.boolean("compiled") if t.has("compiled") else None
    threshold = dt.number("poorly_excited_percent", 10.0, min=0.0, strict_min=True)
    payload_files = _files(dt, "payload_files") if dt.has("payload_files") else None
    payload = None
    if dt.has("payload"):
        from ..controllers.plant import Payload

        pay = dt.table("payload")
        with dt.checking():
            payload = Payload(
                mass=pay.number("mass", min=0.0, strict_min=True), offset=pay.vector("offset", 3, [0.0] * 3)
            )
        pay.finish()
    dt.finish()
    mt = t.table("model")
    drive_gain = mt.boolean("drive_gain", False)
    terms = DriveTerms(
        viscous=mt.boolean("viscous", False),
        coulomb=mt.boolean("coulomb", False),
        offset=mt.boolean("offset", False),
        armature=mt.boolean("armature", False),
        smoothing=mt.number("smoothing", 0.01, min=0.0, strict_min=True),
    )
    prior_weight = mt.number("prior_weight", 0.0, min=0.0)
    if (payload_files is None) != (payload is None):
        key = "payload" if payload_files is not None else "payload_files"
        raise dt.error(key, "payload_files and payload together (a log with a known payload on, and that payload)")
    if payload_files is not None and not drive_gain:
        raise dt.error(
            "payload_files", "payload_files with [identify.model] drive_gain = true only (they fix the gains)"
        )
    if drive_gain and payload_files is None and not prior_weight > 0:
        raise mt.error(
            "drive_gain",
            "a drive gain only with a known payload or a prior: the log's efforts fix the gains and the parameters up "
            "to one common scale (give [identify.data] payload_files and payload, or prior_weight > 0)",
            True,
        )
    if drive_gain and kt is None and units.get("tau") == "A":  # currents as they come: k is the whole gain
        kt = np.ones(n)
    mt.finish()
    if validation is None and hold_out == 0:
        raise dt.error("hold_out", "a fraction in (0, 0.9] of the log to validate on, or validation_files", 0)
    spec = LogSpec(
        files=files,
        columns=columns,
        time=time,
        time_unit=time_unit,
        units=units,
        torque_constant=kt,
        gear_ratio=kr,
        tolerance=tolerance,
        window=window,
        max_gap=max_gap,
        resample=resample,
        cutoff=cutoff,
        decimate=decimate,
        use_logged_velocity=logged_velocity,
    )
    with dt.checking():
        data = read_log(spec, robot.joint_names)
        held = (
            read_log(LogSpec(**{**spec.__dict__, "files": validation, "window": None}), robot.joint_names)
            if validation
            else None
        )
        if held is None:
            data.split(hold_out)
        loaded = (
            read_log(LogSpec(**{**spec.__dict__, "files": payload_files, "window": None}), robot.joint_names)
            if payload_files
            else None
        )
    return LogIdentifySpec(
        spec,
        data,
        held,
        hold_out,
        terms,
        prior_weight,
        threshold,
        filter_regressor,
        methods,
        robot,
        compiled,
        drive_gain,
        loaded,
        payload,
    )


def _drive_gains(spec: LogIdentifySpec, model: DriveModel, base, W: np.ndarray, u: np.ndarray, step: float):
    """k (n,) of :func:`~workbench.identification.drive.drive_gains` from the (filtered)
    regressor and efforts of the fit, with the payload log's (filtered alike) when given."""
    from ..controllers.plant import payload_pi
    from ..identification.drive import drive_gains

    N, n = u.shape
    payload = None
    if spec.payload is not None:
        p = spec.payload.data
        M = p.t.size
        Wp = base.stacked(model, p.q, p.dq, p.ddq, spec.compiled).reshape(M, n, base.rank)
        robot = model.robot
        delta = payload_pi(robot, spec.payload_spec) - robot.pi
        tau_L, up = robot.with_pi(delta).inverse_dynamics(p.q, p.dq, p.ddq), p.tau
        if spec.filter_regressor:
            Wp = filter_columns(Wp, spec.payload.segment, spec.log.cutoff, step)
            tau_L = filter_columns(tau_L[:, :, None], spec.payload.segment, spec.log.cutoff, step)[:, :, 0]
            up = filter_columns(up[:, :, None], spec.payload.segment, spec.log.cutoff, step)[:, :, 0]
        payload = (Wp.reshape(-1, base.rank), up, tau_L)
    return drive_gains(W.reshape(-1, base.rank), u, base.of(model.pi), spec.prior_weight, payload)


def _fit_quality(measured: np.ndarray, predicted: np.ndarray) -> dict:
    err = predicted - measured
    rms = np.sqrt(np.mean(err**2, axis=0))
    scale = np.maximum(np.sqrt(np.mean(measured**2, axis=0)), 1e-300)
    ss = np.maximum(np.sum((measured - measured.mean(axis=0)) ** 2, axis=0), 1e-300)
    return {
        "rms": rms.tolist(),
        "relative_rms": (rms / scale).tolist(),
        "r2": (1 - np.sum(err**2, axis=0) / ss).tolist(),
    }


def run_log(spec: LogIdentifySpec, robot: Robot, progress) -> StageResult:
    from ..identification.base import base_parameters
    from ..identification.estimate import identify
    from ..identification.urdf_out import identified_urdf

    model = DriveModel.of(robot, spec.terms)
    progress(f"identify: base parameters of {robot.name} with {', '.join(spec.terms.names) or 'no joint terms'}")
    base = base_parameters(model)
    if spec.validation is None:
        fit, held = spec.data.split(spec.hold_out)
        validated_on = f"the last {100 * spec.hold_out:g} % of the log (held out)"
    else:
        fit, held = spec.data, spec.validation
        validated_on = "the validation files: " + ", ".join(held.report["files"])
    d = fit.data
    N, n = d.tau.shape
    W = base.stacked(model, d.q, d.dq, d.ddq, spec.compiled).reshape(N, n, base.rank)
    tau = d.tau
    step = spec.data.report["sampling"]["median_step_s"] * spec.log.decimate
    if spec.filter_regressor:
        W = filter_columns(W, fit.segment, spec.log.cutoff, step)
        tau = filter_columns(tau[:, :, None], fit.segment, spec.log.cutoff, step)[:, :, 0]
    gains = None
    if spec.drive_gain:
        gains = _drive_gains(spec, model, base, W, tau, step)
        tau = tau * gains
        fit = LogData(replace(fit.data, tau=fit.data.tau * gains), fit.segment, fit.report)
        held = LogData(replace(held.data, tau=held.data.tau * gains), held.segment, held.report)
        d = fit.data
    progress(f"identify: estimating {base.rank} base parameters from {N} samples")
    try:
        result = identify(
            model, d, spec.methods, base, W=W.reshape(-1, base.rank), tau=tau, prior_weight=spec.prior_weight
        )
    except WorkbenchError as exc:
        if exc.key != "data" or exc.file is not None:
            raise
        raise WorkbenchError(f"{spec.log.files[0]}: {exc.message}", "identify.data.files") from None
    prior = model.pi
    hd = held.data
    metrics: dict = {
        "source": "log",
        "log": spec.data.report,
        "validated_on": validated_on,
        "fit_samples": int(N),
        "validation_samples": int(hd.t.size),
        "joint_terms": list(spec.terms.names),
        "joints": list(robot.joint_names),
        **({"locked_at": robot.info["locked_at"]} if "locked_at" in robot.info else {}),
        "rank": base.rank,
        "base_parameters": list(base.names),
        "unidentifiable": list(base.unidentifiable),
        "cond": result.cond,
        **(
            {"drive_gain": gains.tolist(), "drive_gain_from": "payload" if spec.payload else "prior"}
            if gains is not None
            else {}
        ),
        "prior_base": base.of(prior).tolist(),
        "prior": {"validation": _fit_quality(hd.tau, model.inverse_dynamics(hd.q, hd.dq, hd.ddq))},
        "methods": {},
    }
    predictions = {"urdf": model.inverse_dynamics(hd.q, hd.dq, hd.ddq)}
    for name, e in result.estimates.items():
        predictions[name] = model.with_pi(e.pi_hat).inverse_dynamics(hd.q, hd.dq, hd.ddq)
        violations = physical_violations(model, e.pi_hat)
        poor = [base.names[i] for i in np.flatnonzero(e.rel_std_percent > spec.poorly_excited_percent)]
        metrics["methods"][name] = {
            "beta": e.beta.tolist(),
            "std": e.std.tolist(),
            "rel_std_percent": e.rel_std_percent.tolist(),
            "poorly_excited": poor,
            "pi_hat": e.pi_hat.tolist(),
            "violations": violations,
            "physically_consistent": not violations,
            "joint_terms": {t: model.term(e.pi_hat, t).tolist() for t in spec.terms.names},
            "residual_rms": e.residual_rms.tolist(),
            "validation": _fit_quality(hd.tau, predictions[name]),
            "solve_s": e.solve_s,
        }
    texts = {"parameters.csv": estimates_csv(model.pi_names, result, prior, "prior")}
    if robot.pi.size == 10 * n and "urdf" in robot.info:
        order = ["pseudo_inertia", *(m for m in result.estimates if m != "pseudo_inertia")]
        best = next((m for m in order if m in result.estimates), None)
        pi_rb = result.estimates[best].pi_hat[: model.rigid]
        ok = body_consistent(robot, pi_rb)
        text, done = identified_urdf(robot, pi_rb, ok)
        texts["identified.urdf"] = text
        metrics["identified_urdf"] = {
            "from": best,
            "replaced": done,
            "kept_from_input": [j for j, o in zip(robot.joint_names, ok, strict=True) if not o],
        }
    cols = ["t", *(f"tau{i + 1}" for i in range(n))]
    values = [hd.t, hd.tau]
    for name, tau_p in predictions.items():
        cols += [f"tau{i + 1}_{name}" for i in range(n)]
        values.append(tau_p)
    series = {
        "excitation.csv": Series(
            ("t", *joint_columns(n, ("q", "dq", "ddq", "tau"))), np.column_stack([d.t, d.q, d.dq, d.ddq, d.tau])
        ),
        "validation.csv": Series(tuple(cols), np.column_stack(values)),
    }
    from . import identify_plots as ip

    quality = {"urdf": metrics["prior"]["validation"]} | {m: v["validation"] for m, v in metrics["methods"].items()}
    plots = {
        "identify_excitation.png": Plot(ip.excitation, (robot, d)),
        "identify_validation.png": Plot(ip.log_validation, (robot, hd, predictions, quality, validated_on)),
    }
    return StageResult(metrics=metrics, series=series, plots=plots, value=result, texts=texts)
