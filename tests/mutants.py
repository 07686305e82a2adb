"""Mutants of the shipped problems' control, IK, potentials and compare tables and of a goal
CSV, for the fuzzers: the test's hypothesis draws (tests/test_fuzz_tables.py) and the
campaign's seeded random draws (tests/fuzz_campaign.py) go through the same mutations.

A mutation picks a table of a shipped problem (``[control]``, ``[control.plant]``,
``[[control.compare]]``, ``[ik]``, ``[[ik.compare]]``, ``[potentials]``, its terms, ...) and
changes a value (its type, an extreme number, a list's length), removes a key, adds an
unknown one, or breaks the compare list; a potentials problem may get a goal CSV of bad
bytes (empty, header only, binary, truncated, wrong column counts, NaN, inf, huge, unsorted
or repeated times, BOM, CRLF, NUL, 100k rows). :func:`outcome` says what reading (and, when
asked, running) the mutant gave: solved, refused with one keyed line, or a crash."""

from __future__ import annotations

import copy
import math
import tomllib
import traceback
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from tests.helpers import PROBLEMS, toml_key, toml_value

TABLES = ("control", "ik", "potentials")  # the top tables whose subtables are mutated
SHIPPED = tuple(
    sorted(
        p.name
        for p in PROBLEMS.glob("*.toml")
        if any(f"[{t}]" in p.read_text() or f"[{t}." in p.read_text() for t in TABLES)
    )
)
SHORT_PLAN = {  # a 0.3 s plan at 200 Hz in place of the shipped one when a mutant runs
    "rate": 200,
    "time_optimal": {"enabled": False},
    "points": [
        {"t": 0, "position": [0.7, 0.1, 0.5]},
        {"t": 0.3, "position": [0.68, 0.14, 0.48], "angle": 0.2},
    ],
    "segments": [{"kind": "line"}],
}
NAMES = (  # key names and string values that belong elsewhere in the problems
    "law",
    "resolver",
    "model",
    "K_P",
    "K_D",
    "label",
    "compare",
    "from",
    "duration",
    "rate",
    "goal_csv",
    "plant",
    "planes",
    "qp",
    "dls",
    "limits",
    "task",
    "terms",
    "control",
    "adapt",
    "bogus",
    "",
    "with space",
    "x.y",
)
STRINGS = (
    "inverse_dynamics",
    "adaptive",
    "impedance",
    "closed_form",
    "qp",
    "inverse",
    "dls",
    "offline",
    "nominal",
    "true",
    "1/0",
    "pi*1e300",
    "sqrt(-1)",
    "nan",
    "",
    "x" * 300,
    "../../etc/passwd",
    "goal.csv",
    "\x00",
    "a\nb",
)
NUMBERS = (0, -1, 1, 2, 2**63, -(10**30), 0.0, -0.0, 5e-324, 1e-300, 1e-12, 1e12, 1e13, 1e300, -1e300)
NUMBERS += (math.nan, math.inf, -math.inf)


class Chooser(Protocol):
    """Where a mutation's choices come from: hypothesis' draws, or a seeded ``random.Random``."""

    def choice(self, options: Sequence) -> Any: ...

    def randint(self, a: int, b: int) -> int: ...


class Draws:
    """A :class:`Chooser` over hypothesis' ``st.data()`` (so that a failure shrinks)."""

    def __init__(self, data) -> None:
        from hypothesis import strategies as st

        self.data, self.st = data, st

    def choice(self, options: Sequence) -> Any:
        return self.data.draw(self.st.sampled_from(list(options)))

    def randint(self, a: int, b: int) -> int:
        return self.data.draw(self.st.integers(a, b))


def tables_of(data: dict) -> list[tuple[str, dict]]:
    """(dotted name, table) of every table under the mutated top tables, those of lists
    (``control.compare[1]``) too."""
    out = []

    def walk(name: str, table: dict) -> None:
        out.append((name, table))
        for k, v in table.items():
            if isinstance(v, dict):
                walk(f"{name}.{k}", v)
            elif isinstance(v, list):
                for i, x in enumerate(v):
                    if isinstance(x, dict):
                        walk(f"{name}.{k}[{i}]", x)

    for top in TABLES:
        if isinstance(data.get(top), dict):
            walk(top, data[top])
    return out


def wild(c: Chooser, old: Any) -> Any:
    """A value in place of ``old``: another type, an extreme number, ``old`` scaled or negated,
    a list one longer or shorter, a name of something else."""
    kind = c.choice(("number", "string", "scaled", "scaled", "element", "element", "list", "other"))
    if kind == "element" and isinstance(old, list) and old and all(isinstance(x, (int, float)) for x in old):
        k = c.randint(0, len(old) - 1)
        return old[:k] + [wild(c, old[k])] + old[k + 1 :]
    if kind == "number":
        return c.choice(NUMBERS)
    if kind == "string":
        return c.choice(STRINGS)
    if kind == "scaled" and isinstance(old, (int, float)) and not isinstance(old, bool):
        return c.choice((-1, 10.0**-9, 10.0**-3, 10.0**3, 10.0**9, 0)) * old
    if kind == "list" and isinstance(old, list):
        if old and c.randint(0, 1):
            return old[:-1]
        return old + [old[-1] if old else c.choice(NUMBERS)]
    return c.choice((True, [], [1.0, 2.0], [[1.0]], {}, {"bogus": 1}, [1.0] * 100, ["x"]))


def mutate_table(c: Chooser, table: dict) -> str:
    """One mutation of ``table`` in place; what it did, for the campaign's log."""
    keys = list(table)
    op = c.choice(("value", "value", "value", "remove", "unknown") if keys else ("unknown",))
    if op == "value":
        k = c.choice(keys)
        table[k] = wild(c, table[k])
        return f"{k}=<{type(table[k]).__name__}>"
    if op == "remove":
        k = c.choice(keys)
        del table[k]
        return f"-{k}"
    k = c.choice(NAMES)
    table[k] = wild(c, table.get(k, 1.0)) if c.randint(0, 2) else c.choice(STRINGS)
    return f"+{k}"


def mutate_compare(c: Chooser, data: dict) -> str:
    """A broken compare list of a table that has one: empty, not a list, a run twice, the
    main run's label, a compare inside a compare, or a new run of one wild key."""
    names = [t for t in TABLES if isinstance(data.get(t), dict)]
    top = data[c.choice(names)]
    runs = top.get("compare")
    op = c.choice(("empty", "table", "twice", "label", "nested", "new"))
    if op == "empty":
        top["compare"] = []
    elif op == "table":
        top["compare"] = {"label": "x"}
    elif op == "twice" and isinstance(runs, list) and runs:
        runs.append(copy.deepcopy(runs[0]))
    elif op == "label":
        top.setdefault("compare", [{}])
        if isinstance(top["compare"], list) and top["compare"] and isinstance(top["compare"][0], dict):
            top["compare"][0]["label"] = top.get("label", c.choice(STRINGS))
    elif op == "nested":
        top["compare"] = [{"compare": [{"label": "y"}]}]
    else:
        run = {}
        k = c.choice([k for k in top if k != "compare"] + ["bogus"])
        run[k] = wild(c, top.get(k, 1.0))
        top["compare"] = (runs if isinstance(runs, list) else []) + [run]
    return f"compare:{op}"


BAD_CSV = (
    "empty",
    "header",
    "binary",
    "truncated",
    "short_row",
    "long_row",
    "nan",
    "inf",
    "huge",
    "unsorted",
    "repeated",
    "bom",
    "crlf",
    "nul",
    "rows100k",
    "late",
    "columns",
    "names",
    "negative",
)


def goal_csv(c: Chooser, kinds: tuple[str, ...] = ()) -> tuple[bytes, str]:
    """A goal CSV (t, x, y) with one or two defects (or those ``kinds``), and their names."""
    rows = [[0.02 * k, 0.68 + 0.01 * k, 0.01 * k] for k in range(11)]
    kinds = kinds or tuple(c.choice(BAD_CSV) for _ in range(c.randint(1, 2)))
    header, prefix, newline, nul = "t,x,y", b"", "\n", False
    for kind in kinds:
        k = c.randint(0, len(rows) - 1) if rows else 0
        if kind == "empty":
            return b"", kind
        if kind == "binary":
            return bytes(c.randint(0, 255) for _ in range(64)), kind
        if kind == "header":
            rows = []
        elif kind in ("short_row", "long_row") and rows:
            rows[k] = rows[k][:-1] if kind == "short_row" else rows[k] + [1.0]
        elif kind in ("nan", "inf", "huge") and rows:
            rows[k][c.randint(0, len(rows[k]) - 1)] = {"nan": math.nan, "inf": -math.inf, "huge": 1e300}[kind]
        elif kind == "unsorted" and len(rows) > 2:
            rows[1], rows[2] = rows[2], rows[1]
        elif kind == "repeated" and rows:
            rows.insert(k, list(rows[k]))
        elif kind == "bom":
            prefix = b"\xef\xbb\xbf"
        elif kind == "crlf":
            newline = "\r\n"
        elif kind == "nul":
            nul = True
        elif kind == "rows100k":
            rows = [[1e-3 * k, 0.68, 0.01] for k in range(100_000)]
        elif kind == "late":
            late = c.choice((1e6, 1e5, 50.0))
            rows = [[r[0] + late, *r[1:]] for r in rows]
        elif kind == "columns":
            header = c.choice(("t,x", "x,y", "t,x,y,x", "t,x,y,z", "t;x;y", "T,X,Y"))
        elif kind == "names":
            header = c.choice((" t , x , y ", '"t","x","y"', "t,x,y,", "t,,y"))
        elif kind == "negative" and rows:
            rows = [[r[0] - 1.0, *r[1:]] for r in rows]
    text = newline.join([header, *(",".join(repr(v) for v in r) for r in rows)]) + newline
    raw = prefix + text.encode()
    if "truncated" in kinds:
        raw = raw[: c.randint(0, len(raw))]
    if nul:
        at = c.randint(0, len(raw))
        raw = raw[:at] + b"\x00" + raw[at:]
    return raw, "+".join(kinds)


def mutant(
    c: Chooser, name: str | None = None, run: bool = False, short: bool = False
) -> tuple[dict, bytes | None, str]:
    """A shipped problem (``name``, else drawn) with one to three mutations: its data, the
    goal CSV's bytes (None: none), and what was done. ``run``: the plan is the short one and
    potentials last at most 0.3 s (when their duration is a plain number); ``short``: the
    short plan only (reading the stairway's takes most of a read)."""
    name = name or c.choice(SHIPPED)
    data = tomllib.loads((PROBLEMS / name).read_text())
    done = [name]
    csv = None
    for _ in range(c.randint(1, 3)):
        op = c.choice(("table", "table", "table", "compare", "csv") if "potentials" in data else ("table", "compare"))
        if op == "table":
            where, table = c.choice(tables_of(data))
            done.append(f"{where}:{mutate_table(c, table)}")
        elif op == "compare":
            done.append(mutate_compare(c, data))
        elif isinstance(data.get("potentials"), dict):
            csv, kinds = goal_csv(c)
            data["potentials"]["goal_csv"] = "goal.csv"
            done.append(f"csv:{kinds}")
    if (run or short) and "plan" in data:
        data["plan"] = copy.deepcopy(SHORT_PLAN)
    if run:
        pot = data.get("potentials")
        if isinstance(pot, dict):  # a mutated duration (a string, below 0) stays, unless a CSV sets the length
            d = pot.get("duration")
            number = isinstance(d, (int, float)) and not isinstance(d, bool)
            if d is None or "goal_csv" in pot or (number and d > 0.3):
                pot["duration"] = 0.3
    return data, csv, " ".join(done)


def dump(data: dict) -> str:
    """``data`` as TOML: a header per top table, nested tables and lists of them inline."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{toml_key(k)}]")
            lines += [f"{toml_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Outcome:
    """``kind``: "solved" (read, and run when asked), "refused" (one WorkbenchError line
    naming a key), "crash" (anything else); ``detail``: the refusal's line, or the crash's
    class (exception type and innermost workbench frame) and message."""

    kind: str
    detail: str
    cls: str = ""


def crash_class(exc: BaseException) -> str:
    """An exception's class for counting: its type and the innermost frame in the workbench."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "/workbench/" in f.filename]
    where = f"{Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else "?"
    return f"{type(exc).__name__}@{where}"


def write_mutant(folder: Path, data: dict, csv: bytes | None) -> Path:
    """The mutant as ``folder/p.toml`` (the shipped problems' files beside it are reachable:
    the shipped folder is a root) and its goal CSV as ``folder/goal.csv``."""
    for top in data.values():  # shipped files named by the shipped problems
        if isinstance(top, dict) and isinstance(top.get("from"), str) and not top["from"].startswith("/"):
            top["from"] = str(PROBLEMS / top["from"])
        if isinstance(top, dict) and top.get("goal_csv") == "potentials-chase-goal.csv":
            top["goal_csv"] = str(PROBLEMS / top["goal_csv"])
    if csv is not None:
        (folder / "goal.csv").write_bytes(csv)
    path = folder / "p.toml"
    path.write_text(dump(data))
    return path


def _warned(w) -> Outcome:
    where = f"{Path(w.filename).name}:{w.lineno}"
    return Outcome("crash", f"{w.category.__name__}: {str(w.message)[:300]}", f"warning@{where}")


def outcome(path: Path, run: bool = False) -> Outcome:
    """Read the problem ``path`` (and with ``run``, execute it, writing nothing): what came
    of it. A warning is a crash too (a user sees it printed before the error line), but for
    numpy's RuntimeWarning of an overflow, which the CLI hides."""
    from workbench.errors import WorkbenchError
    from workbench.solve import execute, read

    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow notes, which the CLI hides too
            job = read(path)
            if run:
                execute(job)
        if caught:
            return _warned(caught[0])
    except WorkbenchError as exc:
        if caught:
            return _warned(caught[0])
        text = str(exc)
        if "\n" in text or "\r" in text:
            return Outcome("crash", text, "multi-line")
        if not (exc.key or "valid TOML" in text):
            return Outcome("crash", text, f"no key@{crash_class(exc)}")
        return Outcome("refused", text)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # noqa: BLE001 (what the fuzzer looks for)
        return Outcome("crash", f"{type(exc).__name__}: {str(exc)[:300]}", crash_class(exc))
    return Outcome("solved", "")
