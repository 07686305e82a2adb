"""Sweeps on Dask: one problem run over a grid (or a zip) of values of its keys, one row per run.

A sweep is a problem file and *axes*: a dotted key of the problem (``control.epsilon``,
``control.plant.payload.mass``, ``control.planes[0].stiffness``) and its values, written in
the ``[sweep]`` table or with ``--set KEY=VALUES`` in one grammar: a list (``0.01, 0.1, 1``,
any TOML values), ``range(a, b, n)`` (n values from a to b), ``logrange(a, b, n)``, or seeded
samples ``random(a, b, n)`` / ``lograndom(a, b, n)``. Each run is the problem with its
overrides applied to the TOML data (:func:`workbench.problem.problem_file`), read, executed
(:func:`workbench.solve.execute`) and reduced to the summary numbers the sweep collects.

Runs go to Dask workers (a ``distributed.LocalCluster`` by default, a scheduler's address,
a scheduler file, ``DASK_SCHEDULER_ADDRESS``) or run in this process (``--cluster none``).
What crosses the wire is plain data: the resolved problem (its tables as dicts, so a worker
needs none of the included files) and each run's overrides; what comes back is a row. The
first run is made in this process while the cluster starts, and the stages the runs share
(the plan of a control sweep) go to each worker from it (:func:`shared_stages`). The
folder is resumable: every finished batch is appended to ``runs.jsonl`` (one line per run,
synced to the disk at most every second, keyed by a hash of the problem's data and the run's
overrides), and ``sweep.csv``,
``summary.json`` and the plots are written from it, each file atomically.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import statistics
import tempfile
import time
import tomllib
import warnings
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import interrupt
from .errors import WorkbenchError, one_line
from .expr import ExpressionError, evaluate
from .problem import ResolvedProblem, Table, key_parts, resolve_problem

MODES = ("grid", "zip")
FUNCTIONS = ("range", "logrange", "random", "lograndom")
MAX_RUNS = 100_000  # a typo of a few digits in n fails here instead of queueing a million runs
MAX_VALIDATED = 8  # distinct values of an axis all read before the sweep; beyond, its extremes
TASK_SECONDS = 0.1  # a task runs at least this long (Dask's overhead is about 1 ms per task)
STATUSES = ("ok", "failed", "diverged", "lost")  # lost: the worker or the scheduler lost it (rerun on resume)
JOURNAL = "runs.jsonl"
MARKER = "sweep.json"


# --- the values grammar ------------------------------------------------------------------


def split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets, parentheses and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, c in enumerate(text):
        if quote:
            quote = "" if c == quote else quote
        elif c in "\"'":
            quote = c
        elif c in "([{":
            depth += 1
        elif c in ")]}":
            depth -= 1
        elif c == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def literal(item: str) -> Any:
    """One value as TOML reads it (``0.1``, ``true``, ``"robust"``, ``[1, 2]``), else the bare text."""
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item


def number_of(text: str, key: str) -> float:
    """A bound of the grammar: a number or an arithmetic string (``pi/4``)."""
    try:
        return evaluate(text) if not isinstance(literal(text), (int, float)) else float(literal(text))
    except (ExpressionError, TypeError) as exc:
        raise WorkbenchError(f"expected a number or an arithmetic string, got {text!r} ({exc})", key) from None


def values_of(spec: Any, key: str, seed: int = 0) -> tuple:
    """The values of axis ``key`` from its spec: a TOML list, or a string of the grammar
    (``"0.01, 0.1"``, ``"range(0, 10, 5)"``, ``"logrange(0.01, 10, 7)"``, ``"random(0, 1, 20)"``,
    ``"lograndom(1e-3, 1, 20)"``); random samples are drawn from a generator seeded by
    ``seed`` and the key, so the same sweep draws the same values."""
    if isinstance(spec, list):
        values = tuple(spec)
    elif isinstance(spec, (int, float)) and not isinstance(spec, bool):
        values = (spec,)
    elif isinstance(spec, str):
        m = re.fullmatch(r"\s*(?P<f>[a-z]+)\s*\((?P<args>.*)\)\s*", spec)
        if m and m["f"] in FUNCTIONS:
            values = _function(m["f"], split_top(m["args"]), key, seed)
        else:
            values = tuple(literal(item) for item in split_top(spec) if item)
    else:
        raise WorkbenchError("expected a list of values or a string like 'range(a, b, n)'", key)
    if not values:
        raise WorkbenchError("expected at least one value", key)
    return values


def _function(name: str, args: list[str], key: str, seed: int) -> tuple:
    usage = f"{name}(a, b, n) with n an integer >= 1"
    if len(args) != 3:
        raise WorkbenchError(f"expected {usage}, got {len(args)} arguments", key)
    a, b = number_of(args[0], key), number_of(args[1], key)
    n = literal(args[2])
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_RUNS:
        raise WorkbenchError(f"expected {usage}, got n = {args[2]}", key)
    logarithmic = name.startswith("log")
    if logarithmic and (a <= 0 or b <= 0):
        raise WorkbenchError(f"expected {name} bounds > 0, got {a:g} and {b:g}", key)
    if name.endswith("range"):
        x = np.geomspace(a, b, n) if logarithmic else np.linspace(a, b, n)
        integral = all(isinstance(literal(s), int) for s in args[:2]) and np.all(x == np.round(x))
        return tuple(int(v) for v in np.round(x)) if integral and not logarithmic else tuple(float(v) for v in x)
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
    u = rng.random(n)
    x = np.exp(np.log(a) + (np.log(b) - np.log(a)) * u) if logarithmic else a + (b - a) * u
    return tuple(float(v) for v in x)


def parse_set(text: str, seed: int = 0) -> tuple[str, tuple]:
    """``--set KEY=VALUES``: the key and its values."""
    key, sep, spec = text.partition("=")
    if not sep or not key.strip() or not spec.strip():
        raise WorkbenchError(f"--set {text}: expected KEY=VALUES, like control.epsilon=0.01,0.1,1")
    key = key.strip()
    key_parts(key)  # a key that is no dotted path fails now
    return key, values_of(spec, key, seed)


# --- the sweep and its runs --------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One varied key and its values (TOML values: what the key holds in each run)."""

    key: str
    values: tuple


@dataclass(frozen=True)
class SweepSpec:
    """The axes, how they combine (``grid``: every combination, the first axis outermost;
    ``zip``: the i-th value of each), the summary numbers collected (``metrics``, dotted
    paths with list indices, ``control.max_abs_tau[2]``), those to maximise (the others are
    minimised) and the runs per task (0: chosen from the runs' times)."""

    axes: tuple[Axis, ...]
    mode: str = "grid"
    metrics: tuple[str, ...] = ()
    maximize: frozenset[str] = frozenset()
    seed: int = 0
    batch: int = 0


@dataclass(frozen=True)
class Run:
    index: int
    overrides: dict
    id: str


def flatten_keys(data: dict, prefix: str = "") -> Iterable[tuple[str, Any]]:
    """``{control = {epsilon = [..]}}`` and ``"control.epsilon" = [..]`` alike: (dotted key, spec)."""
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from flatten_keys(v, key)
        else:
            yield key, v


def read_sweep(
    resolved: ResolvedProblem,
    sets: Iterable[str] = (),
    metrics: Iterable[str] = (),
    mode: str | None = None,
    table: str = "sweep",
) -> SweepSpec:
    """The sweep of a problem: its ``[sweep]`` table (keys, mode, metrics, maximize, seed,
    batch), with the axes of ``--set`` added (or replacing an axis of the same key) and
    ``--metric`` / ``--mode`` of the command line in place of the table's."""
    data, sources = resolved.tables.get(table, ({}, {}))
    t = Table(data, resolved.path, table, sources, resolved.roots)
    seed = t.integer("seed", 0, min=0)
    table_mode = t.string("mode", "grid", choices=MODES)
    table_metrics = t.strings("metrics") if t.has("metrics") else ()
    maximize = t.strings("maximize") if t.has("maximize") else ()
    batch = t.integer("batch", 0, min=0, max=100_000)
    keys = t.table("keys") if t.has("keys") else None
    t.finish()
    axes: dict[str, Axis] = {}
    if keys is not None:
        for key, spec in flatten_keys(keys.data):
            keys.used.add(key.split(".")[0])
            try:
                key_parts(key)
                axes[key] = Axis(key, values_of(spec, key, seed))
            except WorkbenchError as exc:
                raise WorkbenchError(f"{exc.message}", f"{table}.keys.{key}", str(resolved.path)) from None
    for text in sets:
        key, values = parse_set(text, seed)
        axes[key] = Axis(key, values)
    metrics = tuple(metrics) or table_metrics
    if not axes:
        raise WorkbenchError(
            f"{resolved.path}: nothing to sweep: give a [{table}.keys] table or --set KEY=VALUES (like control.epsilon=0.01,0.1,1)"
        )
    if not metrics:
        raise WorkbenchError(
            f"{resolved.path}: no metric to collect: give [{table}] metrics or --metric PATH (like control.rms_joint_error)"
        )
    for m in metrics:
        key_parts(m)
    unknown = [m for m in maximize if m not in metrics]
    if unknown:
        raise WorkbenchError(f"expected metrics of the sweep in maximize, got {unknown[0]!r}", f"{table}.maximize")
    spec = SweepSpec(tuple(axes.values()), mode or table_mode, tuple(metrics), frozenset(maximize), seed, batch)
    if spec.mode not in MODES:
        raise WorkbenchError(f"--mode {spec.mode}: expected one of {', '.join(MODES)}")
    if spec.mode == "zip" and len({len(a.values) for a in spec.axes}) > 1:
        lengths = ", ".join(f"{a.key}: {len(a.values)}" for a in spec.axes)
        raise WorkbenchError(f"{resolved.path}: a zip sweep needs axes of one length, got {lengths}")
    count = math.prod(len(a.values) for a in spec.axes) if spec.mode == "grid" else len(spec.axes[0].values)
    if count > MAX_RUNS:
        raise WorkbenchError(f"{resolved.path}: the sweep has {count} runs, more than {MAX_RUNS}")
    return spec


def problem_digest(resolved: ResolvedProblem) -> str:
    """A hash of the problem's data (included tables too; the [sweep] and [tune] tables,
    which only say what to vary and collect, left out): a run's identity with its overrides."""
    data = {name: d for name, (d, _) in resolved.tables.items() if name not in ("sweep", "tune")}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def run_id(digest: str, overrides: dict) -> str:
    text = json.dumps({"problem": digest, "overrides": overrides}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def runs_of(spec: SweepSpec, resolved: ResolvedProblem) -> list[Run]:
    """The runs in their order (the row order of sweep.csv)."""
    keys = [a.key for a in spec.axes]
    combos = (
        itertools.product(*(a.values for a in spec.axes))
        if spec.mode == "grid"
        else zip(*(a.values for a in spec.axes))  # noqa: B905 (lengths checked)
    )
    digest = problem_digest(resolved)
    runs = []
    for i, values in enumerate(combos):
        overrides = dict(zip(keys, values))  # noqa: B905
        runs.append(Run(i, overrides, run_id(digest, overrides)))
    return runs


def describe_overrides(overrides: dict) -> str:
    return ", ".join(f"{k}={json.dumps(v) if isinstance(v, str) else v}" for k, v in overrides.items())


def validation_runs(spec: SweepSpec, runs: list[Run]) -> list[Run]:
    """The runs read before anything runs: for each axis, one run per distinct value (its
    smallest and largest numbers and every other value when it has more than
    MAX_VALIDATED), so a key the problem does not have, or a value it refuses, fails first."""
    chosen: dict[int, Run] = {runs[0].index: runs[0], runs[-1].index: runs[-1]}
    for axis in spec.axes:
        wanted = list(dict.fromkeys(json.dumps(v, sort_keys=True) for v in axis.values))
        if len(wanted) > MAX_VALIDATED:
            numbers = [v for v in axis.values if isinstance(v, (int, float)) and not isinstance(v, bool)]
            others = [json.dumps(v) for v in axis.values if v not in numbers]
            wanted = [json.dumps(min(numbers)), json.dumps(max(numbers))] if numbers else []
            wanted += list(dict.fromkeys(others))[:MAX_VALIDATED]
        for w in wanted:
            run = next(r for r in runs if json.dumps(r.overrides[axis.key], sort_keys=True) == w)
            chosen.setdefault(run.index, run)
    return [chosen[i] for i in sorted(chosen)]


class NoValue(WorkbenchError):
    """A metric the run's summary holds as null (a payload never found): an empty cell of an
    ok row, not a failure."""


def metric_value(summary: dict, path: str) -> float:
    """A summary number by its dotted path with list indices; WorkbenchError naming what is there."""
    value: Any = summary
    for part in key_parts(path):
        if isinstance(part, int):
            if not isinstance(value, list) or part >= len(value):
                raise WorkbenchError(f"metric {path}: no index {part} here")
            value = value[part]
        else:
            if not isinstance(value, dict) or part not in value:
                there = (
                    ", ".join(k for k, v in value.items() if not isinstance(v, (str,)))
                    if isinstance(value, dict)
                    else ""
                )
                raise WorkbenchError(f"metric {path}: not in the summary (there: {there[:300]})")
            value = value[part]
    if isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value):
        raise WorkbenchError(f"metric {path}: a list of {len(value)} numbers; name one, like {path}[0]")
    if value is None:
        raise NoValue(f"metric {path}: none in this run (null in the summary)")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorkbenchError(f"metric {path}: not a number ({type(value).__name__})")
    return float(value)


# --- one batch of runs: what a worker executes ---------------------------------------------

_STAGES: dict = {}  # this process's StageResults, across the batches it runs


@dataclass(frozen=True)
class Shared:
    """Stage results the runs of a sweep share (the plan of a control sweep), computed once
    in the main process from the run of ``overrides`` and sent to the workers, which take
    them instead of running those stages (:func:`install`). Their series and plots are left
    out: a row needs a stage's metrics and the value later stages read."""

    overrides: dict
    results: dict  # stage name -> workbench.stages.base.StageResult
    token: str  # one per sweep: installed once per process


def shared_stages(job, others: Iterable, reuse, overrides: dict) -> Shared | None:
    """The stages of ``job`` (its last apart) that its run took or put in ``reuse``, in their
    order, as long as each of the jobs ``others`` (the sweep's runs read before anything
    ran: every value of each axis) runs it from the same inputs; None where there is none."""
    from dataclasses import replace

    from .solve import stage_key

    results = {}
    for name in list(job.specs)[:-1]:
        key = stage_key(job, name)
        kept = reuse.get(key)
        if kept is None or any(stage_key(o, name) != key for o in others):
            break
        results[name] = replace(kept, series={}, plots={})
    if not results:
        return None
    return Shared(
        overrides, results, hashlib.sha256(f"{time.time_ns()} {os.getpid()} {id(results)}".encode()).hexdigest()
    )


def install(resolved: ResolvedProblem, shared: Shared, reuse) -> None:
    """Put ``shared``'s results in ``reuse`` under this process's own keys of them (the run
    they came from read here: a key hashes pickled specs, which need not be the same bytes
    in another process), once per process."""
    from .solve import read, stage_key

    if _STAGES.get("installed") == shared.token:
        return
    job = read(resolved, overrides=shared.overrides)
    for name, result in shared.results.items():
        reuse.put(stage_key(job, name), result)
    _STAGES["installed"] = shared.token


FIRST_RUN = "workbench-sweep-first-run"  # the thread of the main process that runs a sweep's first run


@contextlib.contextmanager
def _quiet():
    """No RuntimeWarning of a run printed: ``warnings``' filters, or NumPy's (kept per
    thread) in the main process's thread of the first run (:data:`FIRST_RUN`), where changing
    the process's filters would race with the main thread's."""
    import threading

    if threading.current_thread().name == FIRST_RUN:
        with np.errstate(all="ignore"):
            yield
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def take_shared(resolved: ResolvedProblem, shared: Shared) -> bool:
    """On a worker: keep ``shared`` for the runs of this process (:func:`install`); whether
    it was kept (not where the run it came from does not read here)."""
    from .solve import StageResults

    try:
        install(resolved, shared, _STAGES.setdefault("results", StageResults()))
    except WorkbenchError:
        return False
    return True


def run_batch(resolved: ResolvedProblem, metrics: tuple[str, ...], batch: list[tuple[int, str, dict]]) -> list[dict]:
    """Run each ``(index, id, overrides)`` of ``batch`` and return its row: the metrics, the
    status (``ok``, ``failed`` with the error's line, ``diverged`` when a metric is not
    finite) and the time [s]. A run's failure is its row, never the batch's: this is the
    function a Dask worker calls, with plain data in and out; the stage results a run would
    make from the same inputs as an earlier run's of this process (or those sent to it:
    :func:`take_shared`) are taken, not made again."""
    from .solve import StageResults, execute, read

    reuse = _STAGES.setdefault("results", StageResults())  # this worker's: the plan of a control sweep once
    rows = []
    for index, rid, overrides in batch:
        t0 = time.perf_counter()
        values: dict[str, float | None] = dict.fromkeys(metrics)
        status, error = "ok", ""
        try:
            with _quiet():
                result = execute(read(resolved, overrides=overrides), reuse=reuse)
            missing, empty = [], []
            for m in metrics:
                try:
                    values[m] = metric_value(result.summary, m)
                except NoValue as exc:
                    empty.append(exc.message)
                except WorkbenchError as exc:
                    missing.append(exc.message)
            error = "; ".join(empty)
            if missing:
                status, error = "failed", missing[0]
            elif not all(math.isfinite(v) for v in values.values() if v is not None):
                status, error = (
                    "diverged",
                    "a metric is not finite: " + ", ".join(m for m, v in values.items() if not math.isfinite(v)),
                )
        except WorkbenchError as exc:
            status, error = "failed", one_line(str(exc))
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:  # a bug of the workbench or a library: still a row, with its type
            status, error = "failed", one_line(f"{type(exc).__name__}: {exc}")
        rows.append(
            {
                "index": index,
                "id": rid,
                "overrides": overrides,
                "metrics": values,
                "status": status,
                "error": error,
                "time_s": time.perf_counter() - t0,
            }
        )
    return rows


# --- best runs and Pareto front ------------------------------------------------------------


def best_runs(rows: list[dict], metrics: Iterable[str], maximize: Iterable[str] = ()) -> dict[str, dict]:
    """Per metric, the ok run with the smallest value (the largest for those of
    ``maximize``); ties go to the lower index. Metrics no run has are left out."""
    out = {}
    for m in metrics:
        sign = -1.0 if m in set(maximize) else 1.0
        ok = [r for r in rows if r["status"] == "ok" and _finite(r["metrics"].get(m))]
        if ok:
            r = min(ok, key=lambda r: (sign * r["metrics"][m], r["index"]))
            out[m] = {"index": r["index"], "value": r["metrics"][m], "overrides": r["overrides"]}
    return out


def pareto_front(rows: list[dict], metrics: tuple[str, str], maximize: Iterable[str] = ()) -> list[dict]:
    """The ok runs no other run beats on both metrics (at least as good on both, better on
    one), sorted along the first metric: ``index``, the two values and the overrides."""
    a, b = metrics
    sa, sb = (-1.0 if m in set(maximize) else 1.0 for m in metrics)
    ok = [r for r in rows if r["status"] == "ok" and _finite(r["metrics"].get(a)) and _finite(r["metrics"].get(b))]
    pts = sorted(((sa * r["metrics"][a], sb * r["metrics"][b], r["index"], r) for r in ok), key=lambda p: p[:3])
    front, best_b = [], math.inf
    for _x, y, _, r in pts:  # sorted by the first metric: a run is on the front when it improves the second
        if y < best_b:
            front.append(r)
            best_b = y
    return [{"index": r["index"], a: r["metrics"][a], b: r["metrics"][b], "overrides": r["overrides"]} for r in front]


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


# --- the folder ------------------------------------------------------------------------------


def _uncut():
    """No signal cuts the block in two (raised as it ends); once a sweep is stopping (its rows
    are being written after a Ctrl-C), the signal already received is not raised again."""
    return interrupt.deferred() if interrupt.received() is None else contextlib.nullcontext()


def write_atomic(path: Path, text: str | bytes) -> None:
    """``path`` with ``text``, whole or not at all (a temporary beside it, renamed; no
    signal cuts the rename)."""
    data = text.encode() if isinstance(text, str) else text
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        with _uncut():
            os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def is_sweep(folder: Path) -> bool:
    """Whether ``folder`` is a sweep folder this workbench wrote (its sweep.json)."""
    try:
        return json.loads((folder / MARKER).read_text()).get("kind") == "workbench sweep"
    except (OSError, ValueError, AttributeError):
        return False


def read_journal(folder: Path) -> dict[str, dict]:
    """The rows of ``runs.jsonl`` by run id (the last row of an id wins); a line a kill cut
    short is skipped (its run is done again)."""
    rows: dict[str, dict] = {}
    try:
        text = (folder / JOURNAL).read_text()
    except FileNotFoundError:
        return rows
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and isinstance(row.get("id"), str) and row.get("status") in STATUSES:
            rows[row["id"]] = row
    return rows


def append_journal(folder: Path, rows: list[dict], sync: bool = True) -> None:
    """Append ``rows`` to runs.jsonl, one line each, written at once (in the file, a kill of
    the process loses none) and, with ``sync``, synced to the disk (a crash of the machine
    loses none); the caller keeps signals out of it and of what it records beside
    (:func:`_uncut`)."""
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    with open(folder / JOURNAL, "a") as f:
        f.write(text)
        f.flush()
        if sync:
            os.fsync(f.fileno())


JOURNAL_SYNC_S = 1.0  # [s] the journal synced at most this often (an fsync is 4-10 ms here: 1-2 % of a 0.4 s run)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # every bit: rows compare exactly across runs
    if isinstance(v, (list, dict, bool)):
        return json.dumps(v)
    return str(v)


def csv_text(rows: list[dict], keys: list[str], metrics: tuple[str, ...]) -> str:
    """sweep.csv: index, id, the overrides, the metrics, status, error and time, a row per run."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "id", *keys, *metrics, "status", "error", "time_s"])
    for r in rows:
        w.writerow(
            [r["index"], r["id"]]
            + [_cell(r["overrides"].get(k)) for k in keys]
            + [_cell(r["metrics"].get(m)) for m in metrics]
            + [r["status"], r["error"], f"{r['time_s']:.4f}"]
        )
    return buf.getvalue()


# --- where the runs go -----------------------------------------------------------------------


@dataclass
class Engine:
    """Where the runs execute: a Dask client (and the local cluster it made), or this process."""

    client: Any = None
    cluster: Any = None
    where: str = "this process (serial)"
    dashboard: str | None = None
    _threads: tuple[float, int] = (-math.inf, 1)  # (when asked, the answer): one question a second at most

    def threads(self) -> int:
        """The worker threads of the cluster (1 in this process), asked of the scheduler at
        most once a second (a round trip to it; the sweep asks at every task it submits)."""
        if self.client is None:
            return 1
        now = time.monotonic()
        if now - self._threads[0] >= 1.0:
            self._threads = (now, max(1, sum(self.client.nthreads().values())))
        return self._threads[1]

    def close(self) -> None:
        import logging

        quiet = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
        levels = [q.level for q in quiet]
        for q in quiet:  # a worker's heartbeat cut by the shutdown is no news for the user
            q.setLevel(logging.CRITICAL + 1)
        try:
            self._close()
        finally:
            for q, level in zip(quiet, levels):  # noqa: B905
                q.setLevel(level)

    def _close(self) -> None:
        with contextlib.suppress(Exception):
            if self.client is not None:
                self.client.close(timeout=5)
        with contextlib.suppress(Exception):
            if self.cluster is not None:
                self.cluster.close(timeout=5)


CONNECT_TIMEOUT = 4.0  # [s] a scheduler that does not answer: one line, the command over well within 10 s


def connect_timeout() -> float:
    """How long a scheduler has to answer [s]: Dask's ``distributed.comm.timeouts.connect``
    (``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``) where shorter, else CONNECT_TIMEOUT."""
    import dask
    from dask.utils import parse_timedelta

    configured = dask.config.get("distributed.comm.timeouts.connect", None)
    return min(CONNECT_TIMEOUT, parse_timedelta(configured, "s")) if configured else CONNECT_TIMEOUT


def worker_environ() -> dict:
    """The environment Dask's nanny gives a local worker, without ``MALLOC_TRIM_THRESHOLD_``:
    any explicit malloc tunable turns off glibc's dynamic mmap threshold, so every array of a
    loop's log is mapped and unmapped afresh (measured on the robust sweep: a run 8 % slower
    in the worker than in this process). The thread counts (one BLAS thread) stay."""
    import dask
    import distributed  # noqa: F401  (its defaults join dask's configuration when it is imported)

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return environ


QUIET = {  # a local cluster's own periodic work, on the cores its workers run on
    "distributed.worker.profile.enabled": False,  # a stack sample of the running task every 10 ms
    "distributed.admin.tick.interval": "1s",  # each process's event-loop tick (20 ms), to warn of a blocked loop
    "distributed.worker.memory.monitor-interval": "1s",  # the nannies' look at their worker's memory (100 ms)
    "distributed.admin.system-monitor.interval": "2s",  # CPU, memory, disk and network counters (500 ms)
    "distributed.scheduler.work-stealing": False,  # the sweep keeps two tasks a worker thread queued: none to steal
}


def connect(cluster: str | None, workers: int | None = None) -> Engine:
    """The engine of ``--cluster``: ``none`` (this process), ``tcp://HOST:PORT`` (or another
    Dask address), a scheduler file, or, when not given, ``DASK_SCHEDULER_ADDRESS`` (Dask's
    own config, as ``Client()`` reads it) and else a LocalCluster of one single-threaded
    process per core (``workers`` to say how many)."""
    if cluster == "none":
        return Engine()
    import logging

    import dask
    from distributed import Client, LocalCluster

    address = cluster or dask.config.get("scheduler-address", None)
    try:
        if address is None:
            n = workers or os.cpu_count() or 1
            quiet = {"distributed.nanny.pre-spawn-environ": worker_environ(), **QUIET}
            with _workers_ignore_ctrl_c(), dask.config.set(quiet):
                local = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",
                    silence_logs=logging.ERROR,
                )
            client = Client(local)
            where = f"a local cluster of {n} process{'es' if n > 1 else ''}"
            return _warmed(Engine(client, local, where, _dashboard(client)))
        timeout = connect_timeout()
        if "://" in address or re.fullmatch(r"[\w.-]+:\d+", address):
            client = Client(address, timeout=timeout)
        elif Path(address).is_file():
            client = Client(scheduler_file=address, timeout=timeout)
        else:
            raise WorkbenchError(f"--cluster {address}: expected none, tcp://HOST:PORT or an existing scheduler file")
    except (OSError, TimeoutError) as exc:
        raise WorkbenchError(
            f"--cluster {address}: no Dask scheduler answered within {connect_timeout():g} s ({one_line(str(exc))[:200]})"
        ) from None
    except ValueError as exc:  # a malformed address or scheduler file
        raise WorkbenchError(f"--cluster {address}: {one_line(str(exc))[:200]}") from None
    return _warmed(Engine(client, None, f"the Dask scheduler at {client.scheduler.address}", _dashboard(client)))


WARM = ("workbench.solve", "workbench.controllers.sim", "scipy.linalg", "scipy.optimize", "scipy.interpolate")


def warm_up() -> list[str]:
    """Import what a run imports (the stages, CasADi, SciPy: about a second), on a worker as
    the engine starts rather than inside its first run; the modules imported."""
    import importlib

    from .stages import registry

    registry()
    return [importlib.import_module(name).__name__ for name in WARM]


def _warmed(engine: Engine) -> Engine:
    """``engine`` with :func:`warm_up` run on each of its workers (a worker that cannot, one
    without the workbench, fails its runs with their error lines instead)."""
    with contextlib.suppress(Exception):
        engine.client.run(warm_up)
    return engine


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Start the local cluster's processes with SIGINT ignored (inherited, and kept by Python
    and asyncio): a Ctrl-C at the terminal reaches the whole process group, and it is the
    sweep's to stop the workers (after keeping the rows), not theirs to die with tracebacks."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _dashboard(client) -> str | None:
    """The scheduler's dashboard address, None where it serves none (``--no-dashboard``)."""
    try:
        return client.dashboard_link if "dashboard" in client.scheduler_info().get("services", {}) else None
    except Exception:  # an old scheduler's reply without services
        return None


# --- the sweep -------------------------------------------------------------------------------


@dataclass
class Tally:
    """The progress of a sweep: runs done (this time and before), failures, times."""

    total: int
    before: int = 0
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.perf_counter)
    times: list[float] = field(default_factory=list)
    last_shown: float = 0.0
    ended: float | None = None  # when the last run came back (closing the cluster is no run's time)
    synced: float = -math.inf  # when the journal was last synced to the disk
    here: int = 0  # runs of the main process while the cluster started (not in elapsed())

    def elapsed(self) -> float:
        return (self.ended or time.perf_counter()) - self.started

    def line(self, threads: int) -> str:
        elapsed = time.perf_counter() - self.started
        left = self.total - self.before - self.done
        rate = self.done / elapsed if self.done and elapsed > 0 else 0.0
        eta = f"ETA {left / rate:.0f} s" if rate else "ETA ?"
        return (
            f"sweep {self.before + self.done}/{self.total}: {self.failed} failed, {elapsed:.0f} s elapsed, {eta}"
            f" ({threads} worker{'s' if threads > 1 else ''})"
        )


def batch_size(spec: SweepSpec, times: list[float], left: int, threads: int) -> int:
    """Runs per task: ``spec.batch`` when set; else enough runs that a task takes at least
    TASK_SECONDS (the median run time so far), and never so many that a worker would sit
    idle at the end (at least two tasks per worker thread of what is left)."""
    if spec.batch:
        return spec.batch
    if not times:
        return 1
    want = math.ceil(TASK_SECONDS / max(statistics.median(times), 1e-6))
    return max(1, min(want, left // (2 * threads) or 1))


def execute_runs(
    engine: Engine,
    resolved: ResolvedProblem,
    spec: SweepSpec,
    todo: list[Run],
    record: Callable[[list[dict]], None],
) -> None:
    """Run ``todo`` on ``engine``, handing each finished batch's rows to ``record`` as they
    come (in any order). On Dask a batch the cluster loses (its workers all died, the
    scheduler went away) comes back as ``lost`` rows; Dask itself reruns the tasks of a
    worker that died elsewhere."""
    payload = lambda runs: [(r.index, r.id, r.overrides) for r in runs]  # noqa: E731
    if engine.client is None:
        for run in todo:  # in this process a batch saves nothing: a run at a time, recorded at once
            interrupt.check()
            rows = run_batch(resolved, spec.metrics, payload([run]))
            interrupt.check()  # a solver that swallowed the Ctrl-C made a failed row: it is not recorded
            record(rows)
        return
    from distributed import as_completed

    client = engine.client
    queue = list(todo)
    times = []
    in_flight: dict[Any, list[Run]] = {}

    def submit() -> Any:
        n = batch_size(spec, times, len(queue), engine.threads())
        batch, queue[:] = queue[:n], queue[n:]
        fut = client.submit(
            run_batch,
            resolved,
            spec.metrics,
            payload(batch),
            pure=False,
            key=f"workbench-run-{batch[0].id}-{len(batch)}",
        )
        in_flight[fut] = batch
        return fut

    first = [submit() for _ in range(min(len(queue), 2 * engine.threads()))]
    ac = as_completed(first)
    try:
        for fut in ac:
            batch = in_flight.pop(fut)
            try:
                rows = fut.result()
            except Exception as exc:  # KilledWorker, a scheduler gone: the runs are lost, not failed
                error = one_line(f"{type(exc).__name__}: {exc}")[:300]
                rows = [
                    {
                        "index": r.index,
                        "id": r.id,
                        "overrides": r.overrides,
                        "metrics": dict.fromkeys(spec.metrics),
                        "status": "lost",
                        "error": error,
                        "time_s": 0.0,
                    }
                    for r in batch
                ]
            times += [r["time_s"] for r in rows if r["status"] == "ok"]
            record(rows)
            while queue and len(in_flight) < 2 * engine.threads():
                ac.add(submit())
    finally:
        if in_flight:
            with contextlib.suppress(Exception):
                client.cancel(list(in_flight))


class _FirstRun:
    """The sweep's first run, in a thread of the main process while the cluster starts: it
    plans (the stages the runs share, then sent to the workers: :func:`shared_stages`) and
    compiles the loop once, instead of every worker's first run doing both; its row is the
    sweep's. A daemon thread: a cluster that does not answer ends the command at once."""

    def __init__(self, resolved: ResolvedProblem, spec: SweepSpec, run: Run) -> None:
        import threading

        from .solve import read

        self.run, self._rows, self._thread = run, None, None
        try:
            self.job = read(resolved, overrides=run.overrides)
        except WorkbenchError:  # a combination of values the problem refuses: a failed row, on a worker
            return
        args = (resolved, spec.metrics, [(run.index, run.id, run.overrides)])
        self._thread = threading.Thread(target=self._go, args=args, name=FIRST_RUN, daemon=True)
        self._thread.start()

    def _go(self, *args) -> None:
        with contextlib.suppress(BaseException):  # a failure is a row; anything else (a Ctrl-C): a worker runs it
            self._rows = run_batch(*args)

    def rows(self) -> list[dict] | None:
        """Its row (waiting for it), or None when it did not end with one."""
        if self._thread is not None:
            self._thread.join()
        return self._rows


def send_shared(engine: Engine, resolved: ResolvedProblem, shared: Shared) -> None:
    """``shared`` (:func:`shared_stages`) to every worker of ``engine`` now (:func:`take_shared`;
    not scattered: a broadcast to a worker dying meanwhile never returns); a worker that starts
    later, or that it does not reach, makes those stages in its first run."""
    with contextlib.suppress(Exception):
        engine.client.run(take_shared, resolved, shared, on_error="return")


def _prepare(out: Path, force: bool, marker: dict) -> None:
    """Make the sweep folder, or check the one there: a sweep folder (resumed; with
    ``force`` its rows are dropped and it starts over), an empty folder, or nothing."""
    if out.exists() and not out.is_dir():
        raise WorkbenchError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not is_sweep(out):
        raise WorkbenchError(f"{out}: is not a workbench sweep folder; name a new --out (nothing there is replaced)")
    out.mkdir(parents=True, exist_ok=True)
    if force:
        for name in (JOURNAL, "sweep.csv", "summary.json"):
            with contextlib.suppress(FileNotFoundError):
                (out / name).unlink()
    write_atomic(out / MARKER, json.dumps(marker, indent=1, sort_keys=True, default=str))


def sweep(
    path: str | Path,
    out: str | Path,
    sets: Iterable[str] = (),
    metrics: Iterable[str] = (),
    mode: str | None = None,
    cluster: str | None = None,
    workers: int | None = None,
    force: bool = False,
    plots: bool = True,
    include: tuple[Path, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run the sweep of the problem file ``path`` into the folder ``out`` and return its
    summary (summary.json). Nothing runs before every axis' values have been read into the
    problem (:func:`validation_runs`); the runs already in ``out`` (same problem data, same
    overrides) are not run again."""
    from .progress import Progress
    from .results import destination_lock, versions
    from .robots import describe
    from .solve import read

    shown = progress or Progress()
    out = Path(out)
    resolved = resolve_problem(Path(path).absolute(), include)  # absolute: a worker elsewhere finds the files
    spec = read_sweep(resolved, sets, metrics, mode)
    runs = runs_of(spec, resolved)
    base = read(resolved)  # the problem itself, then one run per value of each axis
    checked = []
    for run in validation_runs(spec, runs):
        try:
            checked.append(read(resolved, overrides=run.overrides))
        except WorkbenchError as exc:
            raise WorkbenchError(
                f"{exc} (in the sweep's run {run.index}: {describe_overrides(run.overrides)})"
            ) from None
    keys = [a.key for a in spec.axes]
    if out.exists() and not (out.is_dir() and (is_sweep(out) or not any(out.iterdir()))):
        raise WorkbenchError(f"{out}: is not a workbench sweep folder; name a new --out (nothing there is replaced)")
    done = {} if force else read_journal(out)
    wanted = set(spec.metrics)
    finished = {
        r.id: done[r.id]
        for r in runs
        if r.id in done
        and done[r.id]["status"] != "lost"
        and (done[r.id]["status"] != "ok" or wanted <= set(done[r.id]["metrics"]))
    }
    todo = [r for r in runs if r.id not in finished]
    first = _FirstRun(resolved, spec, todo[0]) if len(todo) > 1 and cluster != "none" else None
    engine = connect(cluster, workers) if todo else Engine(where="nothing (every run was done)")
    mine = lambda f: is_sweep(f) or not any(f.iterdir())  # noqa: E731
    with contextlib.ExitStack() as stack:
        stack.callback(engine.close)
        stack.enter_context(destination_lock(out, True, mine=mine, what="a workbench sweep"))
        marker = {
            "kind": "workbench sweep",
            "problem": str(resolved.path),
            "mode": spec.mode,
            "axes": {a.key: list(a.values) for a in spec.axes},
            "metrics": list(spec.metrics),
            "runs": len(runs),
        }
        _prepare(out, force, marker)
        write_atomic(out / "problem.toml", resolved.text)
        tally = Tally(len(runs), before=len(finished))
        tally.failed = sum(1 for r in finished.values() if r["status"] != "ok")
        rows: dict[str, dict] = dict(finished)
        if finished:
            shown(f"resuming: {len(finished)} of {len(runs)} runs already in {out}")
        outcome = "done"
        try:
            shown(f"{len(todo)} runs on {engine.where}")
            if engine.dashboard:
                shown(f"dashboard: {engine.dashboard}")
            terminal = getattr(shown, "terminal", False)

            def record(batch: list[dict]) -> None:
                now = time.perf_counter()
                sync = now - tally.synced >= JOURNAL_SYNC_S or tally.before + tally.done + len(batch) == tally.total
                with _uncut():  # a Ctrl-C finds the rows in the journal and in the table, or in neither
                    append_journal(out, batch, sync)
                    tally.synced = now if sync else tally.synced
                    for r in batch:
                        rows[r["id"]] = r
                        tally.done += 1
                        tally.failed += r["status"] != "ok"
                        tally.times.append(r["time_s"])
                now = time.perf_counter()
                last = tally.before + tally.done == tally.total
                if terminal or last or now - tally.last_shown > 2.0:
                    tally.last_shown = now
                    shown(tally.line(engine.threads()))

            if first is not None and engine.client is not None:
                rows0 = first.rows()
                if rows0 is not None:
                    record(rows0)
                    todo, tally.here = todo[1:], 1
                    shared = shared_stages(first.job, checked, _STAGES["results"], first.run.overrides)
                    if shared is not None:
                        send_shared(engine, resolved, shared)
                tally.started = time.perf_counter()  # the runs start now: what came before is the start-up's
            execute_runs(engine, resolved, spec, todo, record)
            tally.ended = time.perf_counter()
        except BaseException as exc:  # the rows so far are kept and written all the same
            outcome = "interrupted" if isinstance(exc, (KeyboardInterrupt, interrupt.Terminated)) else "stopped"
            raise
        finally:
            engine.close()
            append_journal(out, [])  # the rows of the last second synced too
            table = []
            for run in runs:  # the sweep's rows in its order, whatever order they finished in
                if run.id in rows:
                    r = dict(rows[run.id], index=run.index, overrides=run.overrides)
                    table.append(r)
            summary = _summary(resolved, base, spec, runs, table, engine, tally, outcome, versions())
            summary["robot"] = describe(base.robot)
            _write_outputs(out, summary, table, keys, spec, plots and outcome == "done", shown)
            interrupt.wrote(out)  # an interrupt says the rows so far are in place, not "nothing written"
            if outcome != "done":
                shown(f"kept {len(table)} of {len(runs)} rows in {out}; run the same command again to resume")
    return summary


def _summary(resolved, base, spec, runs, table, engine, tally, outcome, versions) -> dict:
    counts = {s: sum(1 for r in table if r["status"] == s) for s in STATUSES}
    info: dict[str, Any] = {
        "mode": spec.mode,
        "axes": {a.key: list(a.values) for a in spec.axes},
        "metrics": list(spec.metrics),
        "runs": len(runs),
        "rows": len(table),
        **counts,
        "outcome": outcome,
        "where": engine.where,
        "elapsed_s": tally.elapsed(),
        "runs_while_starting": tally.here,
        "run_s_median": statistics.median(tally.times) if tally.times else None,
        "best": best_runs(table, spec.metrics, spec.maximize),
    }
    if spec.maximize:
        info["maximize"] = sorted(spec.maximize)
    if len(spec.metrics) >= 2:
        info["pareto"] = {
            "metrics": list(spec.metrics[:2]),
            "runs": pareto_front(table, spec.metrics[:2], spec.maximize),
        }
    return {
        "problem": {"name": base.name, "file": str(resolved.path), "description": base.description},
        "sweep": info,
        "versions": versions,
    }


def _write_outputs(
    out: Path, summary: dict, table: list[dict], keys: list[str], spec: SweepSpec, plots: bool, shown
) -> list[str]:
    """sweep.csv (and sweep.parquet with pyarrow), the plots and summary.json, each whole."""
    from .schema import runs_schema

    files = ["sweep.csv", "sweep.schema.json"]
    write_atomic(out / "sweep.csv", csv_text(table, keys, spec.metrics))
    columns = ["index", "id", *keys, *spec.metrics, "status", "error", "time_s"]
    schema = runs_schema("sweep.csv", columns, keys, spec.metrics)
    write_atomic(out / "sweep.schema.json", json.dumps(schema, indent=2) + "\n")
    with contextlib.suppress(ImportError):
        files += _parquet(out, table, keys, spec.metrics)
    if plots and table:
        from .sweep_plots import draw

        files += draw(out, table, spec, summary["sweep"])
    files += ["problem.toml", MARKER, JOURNAL]
    summary["files"] = ["summary.json", *files]
    write_atomic(out / "summary.json", json.dumps(summary, indent=1, default=str))
    return files


def _parquet(out: Path, table: list[dict], keys: list[str], metrics: tuple[str, ...]) -> list[str]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, list] = {"index": [r["index"] for r in table], "id": [r["id"] for r in table]}
    for k in keys:  # a key of numbers is a column of numbers; else of sweep.csv's text
        values = [r["overrides"].get(k) for r in table]
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        columns[k] = [float(v) for v in values] if numbers else [_cell(v) for v in values]
    for m in metrics:
        columns[m] = [r["metrics"].get(m) for r in table]
    for c in ("status", "error", "time_s"):
        columns[c] = [r[c] for r in table]
    buf = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), buf)
    write_atomic(out / "sweep.parquet", buf.getvalue().to_pybytes())
    return ["sweep.parquet"]


def text_summary(summary: dict) -> str:
    """What the command prints at the end: counts, the best run per metric, the front."""
    info = summary["sweep"]
    lines = [
        f"{info['rows']}/{info['runs']} runs: {info['ok']} ok, {info['failed']} failed, {info['diverged']} diverged"
        + (f", {info['lost']} lost (a rerun retries them)" if info["lost"] else "")
        + f" ({info['elapsed_s']:.1f} s on {info['where']})"
    ]
    for m, best in info["best"].items():
        word = "largest" if m in info.get("maximize", ()) else "smallest"
        lines.append(
            f"  {word} {m} = {best['value']:.6g} at run {best['index']}: {describe_overrides(best['overrides'])}"
        )
    if "pareto" in info:
        lines.append(f"  Pareto front of {' and '.join(info['pareto']['metrics'])}: {len(info['pareto']['runs'])} runs")
    return "\n".join(lines)
