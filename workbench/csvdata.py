"""Time series read from CSV files that problem files name (identification data, goal motions)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from .errors import WorkbenchError
from .problem import MAX_MAGNITUDE

MAX_CLOCK = 1e20  # a time column's count: nanoseconds since 1970 are 1.7e18 today


def read_columns(
    path: str | Path, need: list[str], key: str = "csv", known: tuple[str, ...] = (), clock: str | None = None
) -> dict[str, np.ndarray]:
    """The columns (by header name) of a CSV of numbers with a header line, checked: the file
    exists, has a header and rows, every row has one number per name, no name is there
    twice, the columns ``need`` are there, every value is finite and of magnitude at most
    :data:`~workbench.problem.MAX_MAGNITUDE`, and the time column ``t`` (when needed)
    increases. ``clock``: a time column that may hold a clock's count (nanoseconds since
    1970 pass 1e18), up to :data:`MAX_CLOCK` in magnitude. Errors name the file, the row, the column and ``key``; a column by its name
    only when it is one the caller reads (``need`` and ``known``): no message quotes the
    file, which a problem may name by mistake and may be a secret. A UTF-8 byte-order mark
    and CRLF line ends are read as any CSV writer makes them."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"expected an existing CSV file, got {path}", key)
    what = f"{path}: not a CSV of numbers with a header line"
    try:
        with path.open(encoding="utf-8-sig") as fh:
            first = fh.readline()
            rows = any(line.strip() for line in fh)
        if not first.strip():
            raise WorkbenchError(f"{what} (the first line is empty)", key)
        if not rows:
            raise WorkbenchError(f"{path}: no rows of numbers after the header line", key)
        header = [c.strip().removeprefix('"').removesuffix('"') for c in first.strip().split(",")]  # "t","x"
        with warnings.catch_warnings():  # numpy warns of a file of comments alone: said below, as one line
            warnings.simplefilter("ignore")
            values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except UnicodeDecodeError:
        raise WorkbenchError(f"{what} (not UTF-8 text)", key) from None
    except (OSError, ValueError) as exc:
        where = re.search(r"at row (\d+), column (\d+)", str(exc))
        count = re.search(r"changed from (\d+) to (\d+) at row (\d+)", str(exc))
        if where:  # numpy counts data rows from 0 here and columns from 1
            at = f"line {int(where[1]) + 2}, column {where[2]} is not a number"
        elif count:  # and data rows from 1 here
            at = f"line {int(count[3]) + 1} has {count[2]} values, the lines before {count[1]}"
        else:
            at = "rows of numbers expected"
        raise WorkbenchError(f"{what} ({at})", key) from None
    if values.shape[0] == 0:
        raise WorkbenchError(f"{path}: no rows of numbers after the header line", key)
    if values.shape[1] != len(header):
        raise WorkbenchError(f"{path}: {len(header)} names in the header, {values.shape[1]} values a row", key)
    seen: dict[str, int] = {}
    for i, name in enumerate(header):
        if name in seen:
            raise WorkbenchError(f"{path}: columns {seen[name] + 1} and {i + 1} have the same name", key)
        seen[name] = i
    columns = {name: values[:, i] for i, name in enumerate(header)}
    missing = [c for c in need if c not in columns]
    if missing:
        raise WorkbenchError(f"{path} lacks the columns {', '.join(missing)} ({len(header)} columns are named)", key)

    def column(j: int) -> str:
        return f"column {j + 1} ({header[j]})" if header[j] in (*need, *known) else f"column {j + 1}"

    bad = ~np.isfinite(values)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise WorkbenchError(f"{path}: row {k + 2} holds a value that is not a number (in {column(j)})", key)
    cap = np.array([MAX_CLOCK if name == clock else MAX_MAGNITUDE for name in header])
    big = np.abs(values) > cap
    if big.any():
        k, j = np.argwhere(big)[0]
        raise WorkbenchError(
            f"{path}: row {k + 2} holds a number of magnitude beyond {cap[j]:g} (in {column(j)}; "
            "no time, position or torque comes near)",
            key,
        )
    if "t" in need:
        t = columns["t"]
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise WorkbenchError(f"{path}: time does not increase at row {k + 3} (t = {t[k + 1]:.6g} s)", key)
    return columns
