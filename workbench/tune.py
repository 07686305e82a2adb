"""Tuning on Dask: Optuna picks the values of a problem's keys to minimise a metric (or two,
for a Pareto front) subject to metric constraints; each trial is a sweep's run.

The ``[tune]`` table (or ``--set KEY=SPEC``) names each key's domain in the grammar of sweeps:
``range(a, b)`` / ``logrange(a, b)`` (an interval, sampled uniformly or in log; a third
argument, a sweep's n, is ignored here), and a list (the choices); integer bounds of ``range``
make an integer key. ``minimize`` (and ``maximize``) name summary numbers, ``constraints``
conditions on them (``"control.chattering <= 1000"``). The trials run on the same engines as
sweeps (:func:`workbench.sweep.connect`), as many at a time as the cluster has threads (the
sampler's constant liar keeps parallel trials apart); the study lives in the result folder
(Optuna's journal file), so a tune that was stopped resumes, and the best trial's problem is
written out whole (``best.toml``), ready for ``workbench solve``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import interrupt
from .errors import WorkbenchError
from .problem import ResolvedProblem, Table, key_parts, problem_file, resolve_problem, toml_value
from .schema import runs_schema
from .sweep import (
    FUNCTIONS,
    Engine,
    connect,
    describe_overrides,
    flatten_keys,
    literal,
    number_of,
    problem_digest,
    run_batch,
    run_id,
    split_top,
    write_atomic,
)

CONSTRAINT = re.compile(r"\s*(?P<metric>[^<>=\s]+)\s*(?P<op><=|>=)\s*(?P<bound>.+?)\s*")
STUDY = "study.log"
MARKER = "tune.json"


@dataclass(frozen=True)
class Domain:
    """A key's domain: ``low``, ``high`` (``log``: sampled in log; ``integer``), or ``choices``."""

    key: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple = ()

    def suggest(self, trial) -> Any:
        if self.choices:
            return self.choices[trial.suggest_categorical(self.key, list(range(len(self.choices))))]
        if self.integer:
            return trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.key, self.low, self.high, log=self.log)

    def value(self, params: dict) -> Any:
        """The key's value in a finished trial's ``params``."""
        x = params[self.key]
        return self.choices[x] if self.choices else x


def domain_of(spec: Any, key: str) -> Domain:
    """The domain of ``key`` from its spec: a list (choices), or ``range(a, b)``,
    ``logrange(a, b)`` (``random`` and ``lograndom`` alike)."""
    if isinstance(spec, list):
        if not spec:
            raise WorkbenchError("expected at least one choice", key)
        return Domain(key, choices=tuple(spec))
    if not isinstance(spec, str):
        raise WorkbenchError("expected a list of choices or 'range(a, b)' / 'logrange(a, b)'", key)
    m = re.fullmatch(r"\s*(?P<f>[a-z]+)\s*\((?P<args>.*)\)\s*", spec)
    if not m or m["f"] not in FUNCTIONS:
        return Domain(key, choices=tuple(literal(v) for v in split_top(spec) if v))
    args = split_top(m["args"])
    if len(args) not in (2, 3):
        raise WorkbenchError(f"expected {m['f']}(a, b), got {len(args)} arguments", key)
    low, high = number_of(args[0], key), number_of(args[1], key)
    log = m["f"].startswith("log")
    if not low < high:
        raise WorkbenchError(f"expected {m['f']}(a, b) with a < b, got {low:g} and {high:g}", key)
    if log and low <= 0:
        raise WorkbenchError(f"expected {m['f']} bounds > 0, got {low:g}", key)
    integer = all(isinstance(literal(a), int) for a in args[:2]) and not log
    return Domain(key, low, high, log, integer)


@dataclass(frozen=True)
class Constraint:
    metric: str
    op: str
    bound: float

    def violation(self, value: float) -> float:
        """<= 0 where it holds (Optuna's convention)."""
        return value - self.bound if self.op == "<=" else self.bound - value


def constraint_of(text: str) -> Constraint:
    m = CONSTRAINT.fullmatch(text)
    if not m:
        raise WorkbenchError(f"constraint {text!r}: expected METRIC <= BOUND or METRIC >= BOUND")
    key_parts(m["metric"])
    return Constraint(m["metric"], m["op"], number_of(m["bound"], m["metric"]))


@dataclass(frozen=True)
class TuneSpec:
    domains: tuple[Domain, ...]
    objectives: tuple[str, ...]
    directions: tuple[str, ...]
    constraints: tuple[Constraint, ...]
    trials: int
    seed: int

    @property
    def metrics(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.objectives + tuple(c.metric for c in self.constraints)))


def read_tune(
    resolved: ResolvedProblem,
    sets: Iterable[str] = (),
    minimize: Iterable[str] = (),
    constraints: Iterable[str] = (),
    trials: int | None = None,
) -> TuneSpec:
    """The ``[tune]`` table (keys, minimize, maximize, constraints, trials, seed) with the
    command line's ``--set``, ``--minimize``, ``--constraint`` and ``--trials`` in front."""
    data, sources = resolved.tables.get("tune", ({}, {}))
    t = Table(data, resolved.path, "tune", sources, resolved.roots)
    mins = list(minimize) or (list(t.strings("minimize")) if t.has("minimize") else [])
    maxs = [] if minimize else (list(t.strings("maximize")) if t.has("maximize") else [])
    conds = list(constraints) or (list(t.strings("constraints")) if t.has("constraints") else [])
    n = trials or t.integer("trials", 20, min=1, max=100_000)
    seed = t.integer("seed", 0, min=0)
    keys = t.table("keys") if t.has("keys") else None
    t.finish()
    domains: dict[str, Domain] = {}
    if keys is not None:
        for key, spec in flatten_keys(keys.data):
            keys.used.add(key.split(".")[0])
            key_parts(key)
            try:
                domains[key] = domain_of(spec, key)
            except WorkbenchError as exc:
                raise WorkbenchError(exc.message, f"tune.keys.{key}", str(resolved.path)) from None
    for text in sets:
        key, sep, spec = text.partition("=")
        if not sep:
            raise WorkbenchError(f"--set {text}: expected KEY=DOMAIN, like control.K_P=logrange(100,1e4)")
        key_parts(key.strip())
        domains[key.strip()] = domain_of(
            spec.strip() if not spec.strip().startswith("[") else literal(spec), key.strip()
        )
    objectives = tuple(mins + maxs)
    if not domains:
        raise WorkbenchError(f"{resolved.path}: nothing to tune: give a [tune.keys] table or --set KEY=DOMAIN")
    if not 1 <= len(objectives) <= 2:
        raise WorkbenchError(
            f"{resolved.path}: expected one or two objectives ([tune] minimize / maximize or --minimize), got {len(objectives)}"
        )
    for m in objectives:
        key_parts(m)
    directions = tuple(["minimize"] * len(mins) + ["maximize"] * len(maxs))
    return TuneSpec(tuple(domains.values()), objectives, directions, tuple(map(constraint_of, conds)), n, seed)


# --- the best problem file -------------------------------------------------------------------


def toml_text(tables: dict[str, dict], header: str = "") -> str:
    """Problem data as a TOML file: a ``[table]`` per top-level table, nested tables and
    arrays of tables written inline (what ``tomllib`` reads back to the same data)."""
    lines = [f"# {line}" for line in header.splitlines()]
    for name, data in tables.items():
        lines += ["", f"[{_key(name)}]"]
        lines += [f"{_key(k)} = {toml_value(v)}" for k, v in data.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def _key(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def best_problem(resolved: ResolvedProblem, overrides: dict, header: str) -> str:
    """The text of the problem with ``overrides`` applied (inclusions resolved; [tune] and
    [sweep] left out): ``workbench solve`` runs the best trial with it."""
    pf = problem_file(resolved, overrides)
    tables = {name: t.data for name, t in pf.tables.items() if name not in ("tune", "sweep")}
    return toml_text(tables, header)


# --- the study -------------------------------------------------------------------------------


def _storage(path: Path):
    from optuna.storages import JournalStorage

    try:
        from optuna.storages.journal import JournalFileBackend
    except ImportError:  # Optuna 3
        from optuna.storages import JournalFileStorage as JournalFileBackend
    return JournalStorage(JournalFileBackend(str(path)))


def tune(
    path: str | Path,
    out: str | Path,
    sets: Iterable[str] = (),
    minimize: Iterable[str] = (),
    constraints: Iterable[str] = (),
    trials: int | None = None,
    cluster: str | None = None,
    workers: int | None = None,
    include: tuple[Path, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run (or resume) the study of the problem file ``path`` in the folder ``out`` until it
    has ``trials`` finished trials; returns its summary (summary.json)."""
    import optuna

    from .progress import Progress
    from .results import versions
    from .solve import read

    shown = progress or Progress()
    out = Path(out)
    resolved = resolve_problem(Path(path).absolute(), include)  # absolute: a worker elsewhere finds the files
    spec = read_tune(resolved, sets, minimize, constraints, trials)
    base = read(resolved)
    for corner in ("low", "high"):  # every key and its bounds are read into the problem before a trial runs
        overrides = {}
        for d in spec.domains:
            v = d.choices[0 if corner == "low" else -1] if d.choices else getattr(d, corner)
            overrides[d.key] = int(v) if d.integer else v
        try:
            read(resolved, overrides=overrides)
        except WorkbenchError as exc:
            raise WorkbenchError(f"{exc} (in the tune's {corner} corner: {describe_overrides(overrides)})") from None
    if out.exists() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise WorkbenchError(f"{out}: is not a workbench tune folder; name a new --out (nothing there is replaced)")
    engine = connect(cluster, workers)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    digest = problem_digest(resolved)
    with contextlib.ExitStack() as stack:
        stack.callback(engine.close)
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / MARKER, json.dumps({"kind": "workbench tune", "problem": str(resolved.path)}))
        write_atomic(out / "problem.toml", resolved.text)
        sampler = optuna.samplers.TPESampler(seed=spec.seed)  # constraints: each trial's set_constraint
        study = optuna.create_study(
            study_name="tune",
            storage=_storage(out / STUDY),
            directions=list(spec.directions),
            sampler=sampler,
            load_if_exists=True,
        )
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)  # a trial a stop cut short: run again
            study.enqueue_trial(t.params)
        finished = lambda: [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]  # noqa: E731
        already = len([t for t in finished() if t.state != optuna.trial.TrialState.FAIL or "error" in t.user_attrs])
        if already:
            shown(f"resuming: {already} of {spec.trials} trials already in {out}")
        shown(f"{max(0, spec.trials - already)} trials on {engine.where}")
        if engine.dashboard:
            shown(f"dashboard: {engine.dashboard}")
        started = time.perf_counter()
        outcome = "done"
        try:
            _optimize(study, spec, resolved, digest, engine, spec.trials - already, shown, started)
        except BaseException as exc:
            outcome = "interrupted" if isinstance(exc, (KeyboardInterrupt, interrupt.Terminated)) else "stopped"
            raise
        finally:
            summary = _write(
                out, study, spec, resolved, base, engine, outcome, time.perf_counter() - started, versions()
            )
            interrupt.wrote(out)
    return summary


def _optimize(study, spec: TuneSpec, resolved, digest, engine: Engine, count: int, shown, started) -> None:
    """Ask, run and tell ``count`` trials, as many at a time as the engine has threads."""
    import optuna

    def tell(trial, row: dict) -> None:
        trial.set_user_attr("time_s", row["time_s"])
        if row["status"] == "ok" and any(row["metrics"].get(m) is None for m in spec.metrics):
            row = dict(row, status="failed")  # an objective or a constraint the run has no value of
        if row["status"] != "ok":
            trial.set_user_attr("error", row["error"] or row["status"])
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            return
        trial.set_user_attr("metrics", row["metrics"])
        if spec.constraints:
            violations = [c.violation(row["metrics"][c.metric]) for c in spec.constraints]
            trial.set_user_attr("constraints", violations)
            for c, v in zip(spec.constraints, violations):  # noqa: B905
                trial.set_constraint(f"{c.metric} {c.op} {c.bound:g}", v)
        study.tell(trial, [row["metrics"][m] for m in spec.objectives])

    def overrides_of(trial) -> dict:
        return {d.key: d.suggest(trial) for d in spec.domains}

    done = 0

    def report() -> None:
        elapsed = time.perf_counter() - started
        eta = f"ETA {(count - done) * elapsed / done:.0f} s" if done else "ETA ?"
        shown(f"tune {done}/{count}: {elapsed:.0f} s elapsed, {eta}")

    if engine.client is None:
        for _ in range(max(0, count)):
            interrupt.check()
            trial = study.ask()
            overrides = overrides_of(trial)
            row = run_batch(resolved, spec.metrics, [(trial.number, run_id(digest, overrides), overrides)])[0]
            interrupt.check()
            tell(trial, row)
            done += 1
            report()
        return
    from distributed import as_completed

    client, threads = engine.client, engine.threads()
    in_flight: dict[Any, Any] = {}
    asked = 0

    def submit():
        nonlocal asked
        trial = study.ask()
        overrides = overrides_of(trial)
        fut = client.submit(
            run_batch, resolved, spec.metrics, [(trial.number, run_id(digest, overrides), overrides)], pure=False
        )
        in_flight[fut] = trial
        asked += 1
        return fut

    ac = as_completed([submit() for _ in range(min(count, threads))])
    try:
        for fut in ac:
            trial = in_flight.pop(fut)
            try:
                row = fut.result()[0]
            except Exception as exc:  # the cluster lost it
                row = {"status": "lost", "error": f"{type(exc).__name__}: {exc}"[:300], "time_s": 0.0, "metrics": {}}
            tell(trial, row)
            done += 1
            report()
            if asked < count:
                ac.add(submit())
    finally:
        if in_flight:
            with contextlib.suppress(Exception):
                client.cancel(list(in_flight))


def _write(out: Path, study, spec: TuneSpec, resolved, base, engine, outcome: str, elapsed: float, versions) -> dict:
    """trials.csv, best.toml (one objective) or best-<n>.toml (the Pareto front's), summary.json."""
    import optuna

    trials = [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]
    keys = [d.key for d in spec.domains]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial", *keys, *spec.metrics, "feasible", "state", "error", "time_s"])
    feasible = {}
    for t in trials:
        metrics = t.user_attrs.get("metrics", {})
        cons = t.user_attrs.get("constraints", [])
        feasible[t.number] = t.state == optuna.trial.TrialState.COMPLETE and all(c <= 0 for c in cons)
        params = {d.key: d.value(t.params) for d in spec.domains if d.key in t.params}
        w.writerow(
            [t.number]
            + [
                json.dumps(params.get(k)) if isinstance(params.get(k), (list, dict)) else params.get(k, "")
                for k in keys
            ]
            + [repr(metrics[m]) if m in metrics else "" for m in spec.metrics]
            + [
                feasible[t.number],
                t.state.name.lower(),
                t.user_attrs.get("error", ""),
                f"{t.user_attrs.get('time_s', 0):.4f}",
            ]
        )
    write_atomic(out / "trials.csv", buf.getvalue())
    columns = ["trial", *keys, *spec.metrics, "feasible", "state", "error", "time_s"]
    schema = runs_schema("trials.csv", columns, keys, tuple(spec.metrics))
    write_atomic(out / "trials.schema.json", json.dumps(schema, indent=2) + "\n")
    files = ["summary.json", "trials.csv", "trials.schema.json"]
    ok = [t for t in trials if feasible[t.number]]
    best: list[dict] = []
    if ok:
        if len(spec.objectives) == 1:
            sign = 1.0 if spec.directions[0] == "minimize" else -1.0
            chosen = [min(ok, key=lambda t: (sign * t.values[0], t.number))]
        else:
            chosen = sorted(pareto_trials(ok, spec.directions), key=lambda t: t.values[0])
        for i, t in enumerate(chosen):
            overrides = {d.key: d.value(t.params) for d in spec.domains}
            name = "best.toml" if len(chosen) == 1 else f"best-{i}.toml"
            values = dict(zip(spec.objectives, t.values))  # noqa: B905
            header = (
                f"The best trial ({t.number}) of workbench tune {resolved.path.name}: {describe_overrides(overrides)}\n"
                f"{', '.join(f'{k} = {v:.6g}' for k, v in values.items())}; workbench solve runs it."
            )
            write_atomic(out / name, best_problem(resolved, overrides, header))
            best.append({"trial": t.number, "overrides": overrides, "values": values, "file": name})
            files.append(name)
    info = {
        "keys": {
            d.key: (list(d.choices) if d.choices else [d.low, d.high] + (["log"] if d.log else []))
            for d in spec.domains
        },
        "objectives": dict(zip(spec.objectives, spec.directions)),  # noqa: B905
        "constraints": [f"{c.metric} {c.op} {c.bound:g}" for c in spec.constraints],
        "trials": len(trials),
        "complete": sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials),
        "feasible": len(ok),
        "failed": sum(t.state == optuna.trial.TrialState.FAIL for t in trials),
        "outcome": outcome,
        "where": engine.where,
        "elapsed_s": elapsed,
        "best": best,
    }
    files += ["problem.toml", MARKER, STUDY]
    summary = {
        "problem": {"name": base.name, "file": str(resolved.path), "description": base.description},
        "tune": info,
        "files": files,
        "versions": versions,
    }
    write_atomic(out / "summary.json", json.dumps(summary, indent=1, default=str))
    return summary


def pareto_trials(trials: list, directions: tuple[str, ...]) -> list:
    """The trials no other beats on every objective (at least as good on all, better on one)."""
    signs = [1.0 if d == "minimize" else -1.0 for d in directions]

    def key(t):
        return [s * v for s, v in zip(signs, t.values)]  # noqa: B905

    pts = [(key(t), t) for t in trials]
    return [t for k, t in pts if not any(all(a <= b for a, b in zip(o, k)) and o != k for o, _ in pts)]  # noqa: B905


def text_summary(summary: dict) -> str:
    info = summary["tune"]
    lines = [
        f"{info['trials']} trials: {info['feasible']} feasible, {info['failed']} failed ({info['elapsed_s']:.1f} s on {info['where']})"
    ]
    for b in info["best"]:
        values = ", ".join(f"{k} = {v:.6g}" for k, v in b["values"].items())
        lines.append(f"  best: trial {b['trial']}: {values} at {describe_overrides(b['overrides'])} ({b['file']})")
    if not info["best"]:
        lines.append("  no feasible trial: widen the keys' domains or loosen the constraints")
    return "\n".join(lines)
