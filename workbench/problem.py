"""Problem files: TOML loading, table inclusion and validation with precise errors.

A problem file has a ``[problem]`` table (name, description), a ``[robot]`` table and
one table per stage (``[manipulability]``, ``[plan]``, ...). Any table may say
``from = "other.toml"`` to take that table from another file (relative paths are
relative to the including file); its own keys then override the included ones.

Values are read through :class:`Table`, whose accessors check types and shapes,
evaluate arithmetic strings with :mod:`workbench.expr`, and raise
:class:`~workbench.errors.ProblemError` naming the file, the dotted key and what was
expected. ``Table.finish()`` rejects keys that no accessor asked for.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ProblemError, WorkbenchError, one_line
from .expr import ExpressionError, evaluate

_MISSING = object()


MAX_MAGNITUDE = 1e12  # no length, gain, limit or weight of a problem comes near; beyond it solvers overflow


def _toml(value: Any) -> str:
    """A value as TOML writes it (``true``, ``"text"``, ``[1, 2]``, ``{ a = 1 }``), for messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }" if value else "{}"
    return repr(value)


toml_value = _toml  # what a TOML file holds for a value (workbench tune writes the best problem with it)


def changed_keys(data: dict, skip: tuple[str, ...] = ()) -> list[str]:
    """``key=value`` of each key a comparison run overrides, nested tables flattened
    (``dls.damping=0.02``, not a dict repr): the words that tell runs apart in legends."""
    out = []
    for k, v in data.items():
        if k in skip:
            continue
        if isinstance(v, dict) and v:
            out += [f"{k}.{item}" for item in changed_keys(v)]
        else:
            out.append(f"{k}={v if isinstance(v, str) else _toml(v)}")
    return out


def _describe(value: Any) -> str:
    text = _toml(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Table:
    """A validated view of one TOML table: typed accessors plus an unknown-key check."""

    def __init__(
        self,
        data: dict,
        file: Path | str,
        prefix: str,
        sources: dict[str, Path] | None = None,
        roots: tuple[Path, ...] | None = None,
    ) -> None:
        self.data, self.file, self.prefix = data, str(file), prefix
        self.sources = sources or {}  # key -> file it came from (inclusion)
        # the folders whose files this table may name (see read_problem_file); by default its file's own
        self.roots = roots if roots is not None else (Path(file).resolve().parent, SHIPPED)
        self.used: set[str] = set()
        self.asked: set[str] = set()  # names looked up, read or not
        self.children: list[Table] = []

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, expected: str, got: Any = _MISSING) -> ProblemError:
        file = str(self.sources.get(name.split("[")[0], self.file))
        return ProblemError(file, self.key(name), expected, None if got is _MISSING else _describe(got))

    def has(self, name: str) -> bool:
        self.asked.add(name)
        return name in self.data

    def _get(self, name: str, default: Any) -> Any:
        self.used.add(name)
        self.asked.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise self.error(name, "a value (this key is required)")
        return default

    def _number(self, value: Any, name: str, expected: str) -> float:
        if isinstance(value, bool):
            raise self.error(name, expected, value)
        if isinstance(value, (int, float)):
            if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:  # also ints too large for a float
                raise self.error(name, f"a number of magnitude at most {MAX_MAGNITUDE:g}", value)
            if not math.isfinite(value):
                raise self.error(name, expected, value)
            x = float(value)
        elif isinstance(value, str):
            try:
                x = evaluate(value)
            except ExpressionError as exc:
                raise self.error(name, str(exc), value) from None
        else:
            raise self.error(name, expected, value)
        if abs(x) > MAX_MAGNITUDE:
            raise self.error(name, f"a number of magnitude at most {MAX_MAGNITUDE:g}", value)
        return x

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        max: float | None = None,
        strict_min: bool = False,
    ) -> float:
        """A real number (or arithmetic string) within [min, max] (or (min, max] when strict)."""
        value = self._get(name, default)
        if value is None:
            return None  # type: ignore[return-value]
        x = self._number(value, name, "a number or an arithmetic string")
        self._check_range(x, name, min, max, strict_min, value)
        return x

    def _check_range(self, x: float, name: str, lo: float | None, hi: float | None, strict: bool, got: Any) -> None:
        if lo is not None and (x < lo or (strict and x <= lo)):
            bound = f"> {lo:g}" if strict else f">= {lo:g}"
            raise self.error(name, f"a number {bound}", got)
        if hi is not None and x > hi:
            raise self.error(name, f"a number <= {hi:g}", got)

    def integer(self, name: str, default: Any = _MISSING, *, min: int | None = None, max: int = 2**31 - 1) -> int:
        """An integer in [min, max]: counts that size arrays and loops are bounded, so a
        typo of a few digits fails here instead of filling the memory or never ending."""
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, "an integer", value)
        if (min is not None and value < min) or value > max:
            low = f">= {min} and " if min is not None else ""
            raise self.error(name, f"an integer {low}<= {max}", value)
        return value

    def string(self, name: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        value = self._get(name, default)
        if not isinstance(value, str):
            raise self.error(name, "a string", value)
        if choices is not None and value not in choices:
            raise self.error(name, "one of " + ", ".join(repr(c) for c in choices), value)
        return value

    def strings(self, name: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> tuple[str, ...]:
        """A non-empty list of strings, each one of ``choices`` when given."""
        value = self._get(name, default)
        what = "a non-empty list of strings" + (" from " + ", ".join(repr(c) for c in choices) if choices else "")
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise self.error(name, what, value)
        for i, v in enumerate(value):
            if choices is not None and v not in choices:
                raise self.error(f"{name}[{i}]", "one of " + ", ".join(repr(c) for c in choices), v)
        return tuple(value)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, "true or false", value)
        return value

    def vector(
        self,
        name: str,
        size: int | None = None,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        strict_min: bool = False,
    ) -> np.ndarray:
        """A list of numbers (of length ``size`` when given); a scalar is not accepted."""
        value = self._get(name, default)
        return self._vector(value, name, size, min, strict_min)

    def _vector(
        self, value: Any, name: str, size: int | None, lo: float | None = None, strict: bool = False
    ) -> np.ndarray:
        what = f"a list of {size} numbers" if size else "a list of numbers"
        if isinstance(value, np.ndarray):
            return value
        if not isinstance(value, list) or (size is not None and len(value) != size) or not value:
            raise self.error(name, what, value)
        out = np.array(
            [self._number(v, f"{name}[{i}]", "a number or an arithmetic string") for i, v in enumerate(value)]
        )
        for i, x in enumerate(out):
            self._check_range(x, f"{name}[{i}]", lo, None, strict, value[i])
        return out

    def vector_or_scalar(
        self, name: str, size: int, default: Any = _MISSING, *, min: float | None = None, strict_min: bool = False
    ) -> np.ndarray:
        """A list of ``size`` numbers, or one number used for all."""
        value = self._get(name, default)
        if isinstance(value, (list, np.ndarray)):
            return self._vector(value, name, size, min, strict_min)
        x = self._number(value, name, f"a number or a list of {size} numbers")
        self._check_range(x, name, min, None, strict_min, value)
        return np.full(size, x)

    def vector_or_scalar_inf(self, name: str, size: int, default: Any = _MISSING) -> np.ndarray:
        """A list of ``size`` numbers or one number used for all, where ``inf`` (TOML's inf, or
        the string "inf") is allowed: a value without a finite bound (a rigid joint's stiffness)."""
        value = self._get(name, default)
        values = value if isinstance(value, (list, np.ndarray)) else [value] * size
        if isinstance(value, list) and len(value) != size:
            raise self.error(name, f"a number or a list of {size} numbers", value)
        out = np.empty(size)
        for i, v in enumerate(values):
            key = f"{name}[{i}]" if isinstance(value, list) else name
            if (isinstance(v, float) and v == math.inf) or (isinstance(v, str) and v.strip() in ("inf", "+inf")):
                out[i] = math.inf
            else:
                out[i] = self._number(v, key, f"a number, inf, or a list of {size} of them")
        return out

    def matrix(self, name: str, cols: int | None = None, default: Any = _MISSING) -> np.ndarray:
        """A non-empty list of rows of numbers, each of length ``cols``: shape (rows, cols)."""
        value = self._get(name, default)
        what = f"a list of lists of {cols} numbers" if cols else "a list of lists of numbers"
        if not isinstance(value, list) or not value:
            raise self.error(name, what, value)
        rows = [self._vector(row, f"{name}[{i}]", cols) for i, row in enumerate(value)]
        if len({len(r) for r in rows}) != 1:
            raise self.error(name, what + " (rows of equal length)", value)
        return np.array(rows)

    def tables(self, name: str, default: Any = _MISSING) -> list[Table]:
        """An array of tables ([[name]] in TOML)."""
        value = self._get(name, default)
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "an array of tables ([[...]])", value)
        tables = [
            Table(v, self.sources.get(name, self.file), self.key(f"{name}[{i}]"), roots=self.roots)
            for i, v in enumerate(value)
        ]
        self.children.extend(tables)
        return tables

    def table(self, name: str, default: Any = _MISSING) -> Table:
        value = self._get(name, {} if default is _MISSING else default)
        if not isinstance(value, dict):
            raise self.error(name, "a table", value)
        child = Table(value, self.sources.get(name, self.file), self.key(name), roots=self.roots)
        self.children.append(child)
        return child

    def path(self, name: str, expected: str, default: Any = _MISSING) -> Path:
        """An existing file named by a string relative to the file the key came from, and
        confined like ``from``: under the problem's folder, the shipped problems or a folder
        of ``--include`` (a problem file does not make the workbench read any file of the disk)."""
        value = self._get(name, default)
        if not isinstance(value, str) or not value or "\0" in value or len(value) > 4096:
            raise self.error(name, f"the path of {expected}", value)
        try:
            path = (Path(self.sources.get(name, self.file)).parent / value).resolve()
            found = path.is_file()
        except (OSError, RuntimeError, ValueError):  # a symlink loop, a name too long
            found = False
        else:
            if not any(path == r or r in path.parents for r in self.roots):
                where = ", ".join(str(r) for r in self.roots)
                raise self.error(
                    name, f"{expected} under {where} (workbench solve --include DIR allows another)", value
                )
        if not found:
            raise self.error(name, f"an existing {expected.removeprefix('a ').removeprefix('an ')}", value)
        return path

    def misspelled(self) -> ProblemError | None:
        """The first key, here or in a table read from here, that nothing asked for and
        that looks like a name that was asked for and is not there (``resolvr`` for
        ``resolver``; ``ddq_max`` beside ``dq_max`` is no typo of it): an error
        raised while reading is reported as that typo instead, its likely cause."""
        import difflib

        for name in self.data:
            if name in self.asked or isinstance(self.data[name], dict):
                continue
            missing = sorted(a for a in self.asked if a not in self.data)  # a typo's intended key is absent
            close = difflib.get_close_matches(name, missing, n=1, cutoff=0.75)
            if close:
                return self.error(name, f"a known key (did you mean {close[0]!r}?)", name)
        for child in self.children:
            found = child.misspelled()
            if found is not None:
                return found
        return None

    def located(self, exc: WorkbenchError) -> WorkbenchError:
        """``exc`` (raised by library code with a key relative to this table) with this
        table's file and key prefix; an error that names its file already is kept."""
        head = (exc.key or "").split(".")[0].split("[")[0]
        return exc.located(str(self.sources.get(head, self.file)), self.prefix)

    @contextmanager
    def checking(self) -> Iterator[None]:
        """Locate every unlocated WorkbenchError raised inside the block in this table."""
        try:
            yield
        except WorkbenchError as exc:
            if exc.file is not None:
                raise
            raise self.located(exc) from None

    def finish(self) -> None:
        """Raise on the first key that nothing read (a typo or an unsupported option)."""
        for name in self.data:
            if name not in self.used:
                known = ", ".join(sorted(self.used)) or "none"
                raise self.error(name, f"a known key ({known})", name)


@dataclass(frozen=True)
class ProblemFile:
    """A parsed problem file: its path, its top-level tables (inclusions resolved) and the
    folders whose files it may name (``roots``: its own, the shipped problems, --include)."""

    path: Path
    tables: dict[str, Table]
    roots: tuple[Path, ...] = ()

    def table(self, name: str) -> Table | None:
        return self.tables.get(name)


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name too long, a NUL byte
        return False


def _read_toml(path: Path, key: str, referrer: Path | None) -> dict:
    if not _is_file(path):
        where = str(referrer) if referrer else str(path)
        raise ProblemError(where, key, "an existing problem file", str(path))
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(str(path), "", f"valid TOML ({one_line(exc, '; ')})") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise ProblemError(str(path), "", f"valid TOML with numbers Python can read ({one_line(exc, '; ')})") from None
    except RecursionError:
        raise ProblemError(str(path), "", "TOML with arrays and tables nested less deep (hundreds of levels)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(str(path), "", f"a readable UTF-8 file ({exc})") from None


SHIPPED = Path(__file__).resolve().parent / "problems"


def _resolve_table(
    name: str, data: Any, path: Path, stack: tuple[Path, ...], roots: tuple[Path, ...] = ()
) -> tuple[dict, dict[str, Path]]:
    """Follow ``from = "file"`` of one table; returns merged data and each key's file.
    The file must lie under one of ``roots`` (the problem's folder, the shipped problems,
    folders named with --include): a problem file does not pull in any file of the disk."""
    if not isinstance(data, dict):
        raise ProblemError(str(path), name, "a table", _describe(data))
    data = dict(data)
    source = data.pop("from", None)
    if source is None:
        return data, {k: path for k in data}
    if not isinstance(source, str):
        raise ProblemError(str(path), f"{name}.from", "the path of another problem file", _describe(source))
    if "\0" in source or len(source) > 4096:
        raise ProblemError(str(path), f"{name}.from", "the path of another problem file", _describe(source))
    try:
        other = (path.parent / source).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop, a name too long
        raise ProblemError(str(path), f"{name}.from", f"a path that resolves ({exc})", _describe(source)) from None
    if Path(source).name == source and source not in (".", "..") and not _is_file(other):
        shipped = SHIPPED / (source if source.endswith(".toml") else f"{source}.toml")
        other = shipped.resolve() if _is_file(shipped) else other  # a shipped problem by name, from any folder
    if roots and not any(other == r or r in other.parents for r in roots):
        where = ", ".join(str(r) for r in roots)
        raise ProblemError(
            str(path), f"{name}.from", f"a file under {where} (workbench solve --include DIR allows another)", source
        )
    if other in stack:
        raise ProblemError(str(path), f"{name}.from", "no circular inclusion", source)
    other_doc = _read_toml(other, f"{name}.from", path)
    if name not in other_doc:
        raise ProblemError(str(path), f"{name}.from", f"a file with a [{name}] table", source)
    base, sources = _resolve_table(name, other_doc[name], other, stack + (other,), roots)
    base.update(data)
    sources.update({k: path for k in data})
    return base, sources


@dataclass(frozen=True)
class ResolvedProblem:
    """A problem file parsed and its inclusions followed, as plain data: each table's merged
    keys and the file each key came from, the folders its files may lie under and the file's
    text. It pickles, so a worker process (another machine's too) reads the same problem
    again without the included files (see :func:`problem_file`)."""

    path: Path
    tables: dict[str, tuple[dict, dict[str, Path]]]
    roots: tuple[Path, ...]
    text: str


def resolve_problem(path: str | Path, include: tuple[Path, ...] = ()) -> ResolvedProblem:
    """Parse a problem file and resolve every table's ``from`` inclusion: files under the
    problem's folder, the shipped problems and the folders of ``include``."""
    path = Path(path)
    for folder in include:  # a folder that is not there allows nothing: a typo, said now
        try:
            found = Path(folder).is_dir()
        except (OSError, ValueError):  # a name too long, a NUL byte
            found = False
        if not found:
            raise WorkbenchError(f"--include {folder}: expected an existing folder (its problem files 'from' may name)")
    doc = _read_toml(path, "", None)
    roots = (path.resolve().parent, SHIPPED, *(Path(p).resolve() for p in include))
    tables = {name: _resolve_table(name, data, path, (path.resolve(),), roots) for name, data in doc.items()}
    return ResolvedProblem(path, tables, roots, path.read_text(errors="replace"))


KEY_PART = re.compile(r"(?P<name>[^.\[\]]+)(?P<index>(\[\d+\])*)")


def key_parts(key: str) -> list[str | int]:
    """``control.planes[0].stiffness`` as ``["control", "planes", 0, "stiffness"]``; a
    WorkbenchError for a key that is no dotted path of names and indices."""
    parts: list[str | int] = []
    for piece in key.split("."):
        m = KEY_PART.fullmatch(piece.strip())
        if m is None:
            raise WorkbenchError(
                "expected a dotted key of the problem, like control.epsilon or control.planes[0].stiffness", key
            )
        parts.append(m["name"])
        parts += [int(i) for i in re.findall(r"\d+", m["index"])]
    return parts


def _override(tables: dict[str, tuple[dict, dict]], key: str, value: Any, path: Path) -> None:
    """Set ``key`` (dotted, with list indices) to ``value`` in the merged tables, making the
    tables on its way that are missing; a key through a value that is no table or list, or
    an index past a list's end, is a ProblemError naming the key."""
    parts = key_parts(key)
    if len(parts) < 2 or not isinstance(parts[0], str):
        raise ProblemError(str(path), key, "a key inside a table (TABLE.KEY, like control.epsilon)")
    data, sources = tables.setdefault(parts[0], ({}, {}))
    sources[parts[1]] = path  # an overridden key is the problem's own (where its errors are told)
    node: Any = data
    for i, part in enumerate(parts[1:-1], 1):
        where = ".".join(str(p) for p in parts[:i])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise ProblemError(str(path), key, f"an index within the list {where}")
            child = node[part]
        elif not isinstance(node, dict):
            raise ProblemError(str(path), key, f"a key under a table ({where} is not one)")
        else:
            child = node.setdefault(part, {})  # a missing table on the way is made
        if not isinstance(child, (dict, list)):
            raise ProblemError(str(path), key, f"a key under a table ({where}.{part} is a value, not a table)")
        node = child
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ProblemError(str(path), key, "an index within its list")
        node[last] = value
    elif not isinstance(node, dict):
        raise ProblemError(str(path), key, "a key under a table")
    else:
        node[last] = value


def problem_file(resolved: ResolvedProblem, overrides: dict[str, Any] | None = None) -> ProblemFile:
    """The :class:`ProblemFile` of ``resolved`` with ``overrides`` (dotted key -> value, the
    TOML value the key then holds) applied to a copy of its data: a sweep's runs."""
    tables = {name: (copy.deepcopy(data), dict(sources)) for name, (data, sources) in resolved.tables.items()}
    for key, value in (overrides or {}).items():
        _override(tables, key, value, resolved.path)
    return ProblemFile(
        path=resolved.path,
        tables={
            name: Table(data, resolved.path, name, sources, resolved.roots) for name, (data, sources) in tables.items()
        },
        roots=resolved.roots,
    )


def read_problem_file(path: str | Path, include: tuple[Path, ...] = ()) -> ProblemFile:
    """Parse a problem file and resolve every table's ``from`` inclusion: files under the
    problem's folder, the shipped problems and the folders of ``include``."""
    return problem_file(resolve_problem(path, include))
