r"""A real robot's logs as identification data: files merged on time, columns mapped to joints,
units converted, sampling checked, filtered and differentiated.

A controller's driver writes its own columns (``shoulder_pan_joint_position``), in its own
units (degrees, motor current), often to separate files (positions, velocities, efforts),
with timestamps that jitter and stop. :func:`read_log` makes :class:`LogData` of them:

1. every file is read (one header line, numbers; :mod:`workbench.csvdata` checks them) and
   the quantity columns are found by the :class:`ColumnMap`: a pattern with ``{joint}``
   (the URDF joint name) or ``{index}`` (1-based), or a list of names in joint order; a
   column that matches nothing, or that two files both hold, is refused by name;
2. the files are merged on the first file's times: the others are interpolated linearly
   onto them where one of their samples lies within ``tolerance`` [s] (default: one median
   step of the two), and rows without
   such a neighbour in every file are dropped (counted in the report);
3. units become SI (deg -> rad, mm -> m, ...; a motor current [A] times its torque constant
   [N m/A] and gear ratio gives the joint torque); the time ``window`` is kept;
4. steps longer than ``max_gap`` split the log into segments (the gaps are reported);
   within a segment, uneven steps are either resampled onto a uniform grid at the median
   step (linear interpolation) or carried with their real timestamps (``resample``);
5. per segment, positions and efforts go through the same zero-phase Butterworth low-pass
   (scipy's ``filtfilt``, padded by three periods of the cut-off), velocities and
   accelerations are the derivatives of the filtered positions (``np.gradient``); with the
   real, uneven timestamps carried, the derivatives are taken at those times first and then
   filtered (the filter works on sample indices); logged velocities, filtered alike, are
   compared with them (relative RMS per joint); then every ``decimate``-th sample is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError
from .data import IdentificationData

POSITION_UNITS = {"rad": 1.0, "deg": np.pi / 180, "m": 1.0, "mm": 1e-3}
VELOCITY_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180, "m/s": 1.0, "mm/s": 1e-3}
EFFORT_UNITS = {"N m": 1.0, "Nm": 1.0, "N": 1.0, "A": None}  # A: times torque constant and gear ratio
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
QUANTITIES = ("q", "dq", "tau")
FILTER_ORDER = 4
MIN_SEGMENT = 64  # samples a segment needs for a 4th-order filtfilt's padding and its edges
UNEVEN = 1e-3  # relative spread of the steps beyond which the sampling is uneven


@dataclass(frozen=True)
class ColumnMap:
    """Where each quantity's columns are: ``q``, ``tau`` (required) and ``dq`` (optional),
    each a pattern with ``{joint}`` or ``{index}``, or a tuple of n names in joint order."""

    q: str | tuple[str, ...]
    tau: str | tuple[str, ...]
    dq: str | tuple[str, ...] | None = None

    def names(self, quantity: str, joints: tuple[str, ...]) -> list[str] | None:
        spec = getattr(self, quantity)
        if spec is None:
            return None
        if isinstance(spec, str):
            return [spec.format(joint=j, index=i + 1) for i, j in enumerate(joints)]
        if len(spec) != len(joints):
            raise WorkbenchError(f"expected {len(joints)} column names (one per joint), got {len(spec)}", quantity)
        return list(spec)


@dataclass(frozen=True)
class LogSpec:
    """How to read a log: ``files`` (the first one's times are the reference), the ``time``
    column and its unit, the column map, ``units`` per quantity (a name, or one per joint),
    ``torque_constant`` and ``gear_ratio`` (n,) for efforts in A, ``tolerance`` [s] of the
    merge, ``window`` (t0, t1) [s] from the first sample, ``max_gap`` [s] (default 2.5
    median steps), ``resample``, ``cutoff`` [Hz] of the low-pass, ``decimate``."""

    files: tuple[Path, ...]
    columns: ColumnMap
    time: str = "t"
    time_unit: str = "s"
    units: dict = field(default_factory=dict)
    torque_constant: np.ndarray | None = None
    gear_ratio: np.ndarray | None = None
    tolerance: float | None = None
    window: tuple[float, float] | None = None
    max_gap: float | None = None
    resample: bool = True
    cutoff: float = 20.0
    decimate: int = 1
    use_logged_velocity: bool = False


@dataclass(frozen=True)
class LogData:
    """The identification data (``data``), the segment each sample belongs to (N,), and the
    report of what was done to the log (``report``: a dict for summary.json)."""

    data: IdentificationData
    segment: np.ndarray
    report: dict

    def split(self, fraction: float) -> tuple[LogData, LogData]:
        """The first samples and the last ``fraction`` of them (time-contiguous)."""
        fit, held = self.data.split(fraction)
        k = fit.t.size
        return LogData(fit, self.segment[:k], self.report), LogData(held, self.segment[k:], self.report)


def _unit(units: dict, quantity: str, table: dict, n: int, default: str) -> list[str]:
    value = units.get(quantity, default)
    values = [value] * n if isinstance(value, str) else list(value)
    if len(values) != n:
        raise WorkbenchError(f"expected a unit or {n} units (one per joint), got {len(values)}", f"units.{quantity}")
    for v in values:
        if v not in table:
            raise WorkbenchError(f"expected one of {', '.join(map(repr, table))}, got {v!r}", f"units.{quantity}")
    return values


def _headers(path: Path) -> list[str]:
    if not path.is_file():
        raise WorkbenchError(f"expected an existing CSV file, got {path}", "files")
    try:
        with path.open(encoding="utf-8-sig") as fh:
            return [c.strip() for c in fh.readline().strip().split(",")]
    except UnicodeDecodeError:
        raise WorkbenchError(f"{path}: not a CSV of numbers with a header line (not UTF-8 text)", "files") from None


def _locate(spec: LogSpec, joints: tuple[str, ...]) -> dict[str, list[tuple[int, str]]]:
    """{quantity: [(file index, column name) per joint]}: each column in exactly one file."""
    headers = [_headers(p) for p in spec.files]
    for k, h in enumerate(headers):
        if spec.time not in h:
            raise WorkbenchError(f"{spec.files[k]} has no time column {spec.time!r}", "time")
    found: dict[str, list[tuple[int, str]]] = {}
    for quantity in QUANTITIES:
        try:
            names = spec.columns.names(quantity, joints)
        except WorkbenchError as exc:
            raise WorkbenchError(exc.message, f"columns.{quantity}") from None
        if names is None:
            continue
        found[quantity] = []
        for joint, name in zip(joints, names, strict=True):
            where = [k for k, h in enumerate(headers) if name in h]
            if not where:
                raise WorkbenchError(
                    f"no file has the column {name!r} (joint {joint}); files: {', '.join(map(str, spec.files))}",
                    f"columns.{quantity}",
                )
            if len(where) > 1:
                raise WorkbenchError(
                    f"the column {name!r} (joint {joint}) is in {spec.files[where[0]]} and {spec.files[where[1]]}: "
                    "name the file's columns apart",
                    f"columns.{quantity}",
                )
            found[quantity].append((where[0], name))
    return found


def _merge(spec: LogSpec, located, n: int) -> tuple[np.ndarray, dict[str, np.ndarray], dict]:
    """(t (M,) [s], {quantity: (M, n) raw values}, report) on the first file's times."""
    from ..csvdata import read_columns

    wanted: dict[int, list[str]] = {k: [spec.time] for k in range(len(spec.files))}
    for cols in located.values():
        for k, name in cols:
            wanted[k].append(name)
    tables = {}
    scale = TIME_UNITS[spec.time_unit]
    for k, names in wanted.items():
        if len(names) == 1 and k > 0:
            continue  # a file none of whose columns is used
        cols = read_columns(spec.files[k], names, key="files", clock=spec.time)
        t = cols[spec.time] * scale
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise WorkbenchError(
                f"{spec.files[k]}: the time column {spec.time!r} does not increase at line {bad[0] + 3}", "files"
            )
        tables[k] = (t, cols)
    t_ref = tables[0][0]
    keep = np.ones(t_ref.size, dtype=bool)
    tol = spec.tolerance
    for k, (t, _) in tables.items():
        if k == 0:
            continue
        step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        tol_k = tol if tol is not None else max(step, float(np.median(np.diff(t_ref))))
        j = np.clip(np.searchsorted(t, t_ref), 1, t.size - 1)
        near = np.minimum(np.abs(t[j] - t_ref), np.abs(t[j - 1] - t_ref))
        inside = (t_ref >= t[0] - tol_k) & (t_ref <= t[-1] + tol_k)
        ok = inside & (near <= tol_k)
        if not ok.any():
            raise WorkbenchError(
                f"{spec.files[k]} and {spec.files[0]} have no samples within {tol_k:.3g} s of each other "
                f"(their times [{t[0]:.6g}, {t[-1]:.6g}] s and [{t_ref[0]:.6g}, {t_ref[-1]:.6g}] s)",
                "files",
            )
        keep &= ok
    if keep.sum() < 2:
        raise WorkbenchError("the files overlap in fewer than 2 samples", "files")
    t_out = t_ref[keep]
    values = {}
    for quantity, cols in located.items():
        out = np.empty((t_out.size, n))
        for j, (k, name) in enumerate(cols):
            t, c = tables[k]
            out[:, j] = c[name][keep] if k == 0 else np.interp(t_out, t, c[name])
        values[quantity] = out
    report = {"files": [str(p) for p in spec.files], "rows": int(t_ref.size), "merged_rows": int(t_out.size)}
    report["dropped_in_merge"] = int(t_ref.size - t_out.size)
    return t_out, values, report


def _to_si(spec: LogSpec, values: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    out = {}
    q_units = _unit(spec.units, "q", POSITION_UNITS, n, "rad")
    out["q"] = values["q"] * np.array([POSITION_UNITS[u] for u in q_units])
    if "dq" in values:
        dq_units = _unit(spec.units, "dq", VELOCITY_UNITS, n, "rad/s")
        out["dq"] = values["dq"] * np.array([VELOCITY_UNITS[u] for u in dq_units])
    tau_units = _unit(spec.units, "tau", EFFORT_UNITS, n, "N m")
    current = np.array([u == "A" for u in tau_units])
    if current.any() and spec.torque_constant is None:
        raise WorkbenchError(
            "efforts in A need a torque_constant [N m/A] per joint (and a gear_ratio, default 1)", "torque_constant"
        )
    if not current.any() and (spec.torque_constant is not None or spec.gear_ratio is not None):
        key = "torque_constant" if spec.torque_constant is not None else "gear_ratio"
        raise WorkbenchError(f"no {key} with efforts in N m or N (it converts motor currents, units.tau = 'A')", key)
    gain = np.ones(n)
    if current.any():
        kr = np.ones(n) if spec.gear_ratio is None else np.asarray(spec.gear_ratio, dtype=float)
        gain = np.where(current, np.asarray(spec.torque_constant, dtype=float) * kr, 1.0)
    out["tau"] = values["tau"] * gain
    return out


def _sampling(t: np.ndarray, max_gap: float | None) -> tuple[list[slice], dict]:
    """The segments between gaps and the sampling report."""
    dt = np.diff(t)
    step = float(np.median(dt))
    gap = 2.5 * step if max_gap is None else max_gap
    at = np.flatnonzero(dt > gap)
    bounds = [0, *(at + 1).tolist(), t.size]
    segments = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    inner = dt[dt <= gap]
    spread = float(np.max(np.abs(inner - step)) / step) if inner.size else 0.0
    report = {
        "median_step_s": step,
        "rate_hz": 1.0 / step,
        "step_spread": spread,
        "uneven": bool(spread > UNEVEN),
        "gaps": [{"t": float(t[i]), "length_s": float(dt[i])} for i in at[:20]],
        "gap_count": int(at.size),
        "max_gap_s": gap,
    }
    return segments, report


def _butter(cutoff: float, step: float, key: str = "cutoff"):
    from scipy.signal import butter

    nyquist = 0.5 / step
    if not 0 < cutoff < nyquist:
        raise WorkbenchError(f"the cut-off must lie in (0, {nyquist:.4g}) Hz (the Nyquist frequency)", key)
    return butter(FILTER_ORDER, cutoff / nyquist)


def read_log(spec: LogSpec, joints: tuple[str, ...]) -> LogData:
    """The identification data of a log (the module's steps 1-5), with the report."""
    from scipy.signal import filtfilt

    n = len(joints)
    if spec.time_unit not in TIME_UNITS:
        raise WorkbenchError(f"expected one of {', '.join(map(repr, TIME_UNITS))}, got {spec.time_unit!r}", "time_unit")
    if not isinstance(spec.decimate, int) or spec.decimate < 1:
        raise WorkbenchError(f"expected an integer >= 1, got {spec.decimate}", "decimate")
    located = _locate(spec, joints)
    t, raw, report = _merge(spec, located, n)
    values = _to_si(spec, raw, n)
    t = t - t[0]
    if spec.window is not None:
        t0, t1 = spec.window
        inside = (t >= t0) & (t <= t1)
        if inside.sum() < 2:
            raise WorkbenchError(f"the window [{t0:g}, {t1:g}] s keeps no samples of a log of {t[-1]:.6g} s", "window")
        t, values = t[inside], {k: v[inside] for k, v in values.items()}
        report["window_s"] = [t0, t1]
    segments, sampling = _sampling(t, spec.max_gap)
    report["sampling"] = sampling
    step = sampling["median_step_s"]
    b, a = _butter(spec.cutoff, step)
    if spec.cutoff >= 0.5 / (step * spec.decimate):
        raise WorkbenchError(
            f"a cut-off below the Nyquist frequency after decimation ({0.5 / (step * spec.decimate):.4g} Hz)", "cutoff"
        )
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "q", "dq", "ddq", "tau", "dq_logged", "segment")}
    dropped = 0
    resampled = sampling["uneven"] and spec.resample
    for s, seg in enumerate(segments):
        ts = t[seg]
        if ts.size < MIN_SEGMENT:
            dropped += ts.size
            continue
        vs = {k: v[seg] for k, v in values.items()}
        if resampled:
            m = int(np.floor((ts[-1] - ts[0]) / step + 1e-9)) + 1
            grid = ts[0] + step * np.arange(m)
            vs = {k: np.column_stack([np.interp(grid, ts, v[:, j]) for j in range(n)]) for k, v in vs.items()}
            ts = grid
        pad = min(ts.size - 1, int(np.ceil(3.0 / (spec.cutoff * step))))  # three cut-off periods of padding

        def low(x, pad=pad):
            return filtfilt(b, a, x, axis=0, padlen=pad)

        qf, tauf = low(vs["q"]), low(vs["tau"])
        if resampled or not sampling["uneven"]:
            dq = np.gradient(qf, ts, axis=0)
            ddq = np.gradient(dq, ts, axis=0)
        else:  # the filter runs on sample indices: differentiate at the real times first, then filter
            dq = low(np.gradient(vs["q"], ts, axis=0))
            ddq = low(np.gradient(dq, ts, axis=0))
        if "dq" in vs:
            dql = low(vs["dq"])
            parts["dq_logged"].append(dql[:: spec.decimate])
            if spec.use_logged_velocity:
                dq, ddq = dql, (np.gradient(dql, ts, axis=0) if resampled else low(np.gradient(dql, ts, axis=0)))
        k = slice(None, None, spec.decimate)
        for name, v in (("t", ts), ("q", qf), ("dq", dq), ("ddq", ddq), ("tau", tauf)):
            parts[name].append(v[k])
        parts["segment"].append(np.full(ts[k].size, s))
    if not parts["t"]:
        raise WorkbenchError(
            f"no segment between gaps holds {MIN_SEGMENT} samples (the log has {sampling['gap_count']} gaps)", "files"
        )
    cat = {k: np.concatenate(v) for k, v in parts.items() if v}
    report["segments"] = len(parts["t"])
    report["dropped_short_segments"] = int(dropped)
    report["sampling"]["handled"] = (
        f"resampled onto a uniform grid at {1 / step:.6g} Hz (linear interpolation)"
        if resampled
        else ("carried with the real timestamps" if sampling["uneven"] else "even")
    )
    report["filter"] = {"kind": f"Butterworth order {FILTER_ORDER}, zero-phase (filtfilt)", "cutoff_hz": spec.cutoff}
    report["decimate"] = spec.decimate
    report["samples"] = int(cat["t"].size)
    report["velocities"] = "logged (filtered)" if spec.use_logged_velocity else "differentiated from the filtered q"
    if "dq_logged" in cat:
        d, ref = cat["dq"] - cat["dq_logged"], cat["dq_logged"]
        rms = np.sqrt(np.mean(d**2, axis=0)) / np.maximum(np.sqrt(np.mean(ref**2, axis=0)), 1e-300)
        report["velocity_check_rel_rms"] = dict(zip(joints, rms.tolist(), strict=True))
    data = IdentificationData(t=cat["t"], q=cat["q"], dq=cat["dq"], ddq=cat["ddq"], tau=cat["tau"])
    return LogData(data=data, segment=cat["segment"], report=report)


def filter_columns(W: np.ndarray, segment: np.ndarray, cutoff: float, step: float) -> np.ndarray:
    """The stacked regressor (N, n, r) filtered along time, segment by segment, by the
    low-pass the torques went through (parallel filtering)."""
    from scipy.signal import filtfilt

    b, a = _butter(cutoff, step)
    out = np.empty_like(W)
    for s in np.unique(segment):
        k = segment == s
        out[k] = filtfilt(b, a, W[k], axis=0) if k.sum() > 3 * (FILTER_ORDER + 1) else W[k]
    return out
