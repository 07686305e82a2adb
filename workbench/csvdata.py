"""Time series read from CSV files that problem files name (identification data, goal motions)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .errors import WorkbenchError


def read_columns(path: str | Path, need: list[str], key: str = "csv") -> dict[str, np.ndarray]:
    """The columns (by header name) of a CSV of numbers with a header line, checked: the file
    exists, every row has one number per name, the columns ``need`` are there, and the time
    column ``t`` (when needed) increases. Errors name the file, the row and ``key``."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"expected an existing CSV file, got {path}", key)
    try:  # no message quotes the file: a file named by mistake may be a secret
        with path.open() as fh:
            header = [c.strip() for c in fh.readline().strip().split(",")]
        values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except UnicodeDecodeError:
        raise WorkbenchError(f"{path}: not a CSV of numbers with a header line (not UTF-8 text)", key) from None
    except (OSError, ValueError) as exc:
        where = re.search(r"at row (\d+), column (\d+)", str(exc))
        count = re.search(r"changed from (\d+) to (\d+) at row (\d+)", str(exc))
        if where:  # numpy counts data rows from 0 here and columns from 1
            at = f"line {int(where[1]) + 2}, column {where[2]} is not a number"
        elif count:  # and data rows from 1 here
            at = f"line {int(count[3]) + 1} has {count[2]} values, the lines before {count[1]}"
        else:
            at = "rows of numbers expected"
        raise WorkbenchError(f"{path}: not a CSV of numbers with a header line ({at})", key) from None
    if values.shape[1] != len(header):
        raise WorkbenchError(f"{path}: {len(header)} names in the header, {values.shape[1]} values a row", key)
    columns = {name: values[:, i] for i, name in enumerate(header)}
    missing = [c for c in need if c not in columns]
    if missing:
        raise WorkbenchError(f"{path} lacks the columns {', '.join(missing)} ({len(header)} columns are named)", key)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise WorkbenchError(f"{path}: row {int(np.argmax(bad)) + 2} holds a value that is not a number", key)
    if "t" in need:
        t = columns["t"]
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise WorkbenchError(f"{path}: time does not increase at row {k + 3} (t = {t[k + 1]:.6g} s)", key)
    return columns
