"""Writing results: summary.json, CSV series and PNG plots, into a folder that appears whole.

Everything is written into a temporary sibling folder which is renamed into place only
when all files exist, so an interrupted or failed run leaves no partial result, and an
existing result is replaced only when the caller allows it.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from .errors import WorkbenchError
from .stages import Series, StageResult

PACKAGES = ("casadi", "numpy", "scipy", "pin", "proxsuite", "qpsolvers", "toppra", "ruckig", "matplotlib")


def versions() -> dict[str, str]:
    """Versions of Python, the workbench and the packages the results depend on."""
    from . import __version__

    out = {"python": platform.python_version(), "workbench": __version__}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_destination(out: Path, force: bool) -> None:
    """Refuse to overwrite an existing result unless ``force``; fail before solving."""
    if out.exists() and not force:
        raise WorkbenchError(f"{out}: already exists; pass --force to replace it")
    if out.exists() and not out.is_dir():
        raise WorkbenchError(f"{out}: exists and is not a folder")


def write_series(path: Path, series: Series) -> None:
    """A CSV file: a header of column names, then one row per sample with 9 significant
    digits (what a double's sensor-level data need; 17 would double the size for noise).

    One %-formatting of the whole table (numpy's savetxt formats row by row, 10x slower)."""
    data = np.asarray(series.data, dtype=float)
    rows, cols = data.shape
    row = ",".join(["%.9g"] * cols) + "\n"
    path.write_text(",".join(series.columns) + "\n" + (row * rows) % tuple(data.ravel().tolist()))


def draw_all(drawings: list, folder: Path, progress) -> None:
    """Draw the plots into ``folder``: half of them in a forked child where the machine has
    two cores or more (a figure is one core's work: matplotlib draws single-threaded).
    The parent reports each finished plot, its own and the child's (sent through a pipe),
    as ``plot k/N: name`` in the order they finish."""
    total = len(drawings)
    done = 0

    def finished(name: str) -> None:
        nonlocal done
        done += 1
        progress(f"plot {done}/{total}: {name}")

    if total < 2 or (os.cpu_count() or 1) < 2 or not hasattr(os, "fork"):
        for name, fn in drawings:
            fn(folder / name)
            finished(name)
        return
    child_items, own = drawings[1::2], drawings[0::2]
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child draws its share and leaves without running the parent's cleanup
        os.close(read_end)
        code = 0
        try:
            for name, fn in child_items:
                fn(folder / name)
                os.write(write_end, name.encode() + b"\n")
        except BaseException:
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            os._exit(code)
    os.close(write_end)
    pending = b""

    def from_child(block: bool) -> None:
        nonlocal pending
        os.set_blocking(read_end, block)
        while True:
            try:
                chunk = os.read(read_end, 4096)
            except BlockingIOError:
                return
            if not chunk:
                return
            pending += chunk
            *names, pending = pending.split(b"\n")
            for name in names:
                finished(name.decode())

    try:
        for name, fn in own:
            fn(folder / name)
            finished(name)
            from_child(block=False)
        from_child(block=True)  # until the child closes its end
    finally:
        os.close(read_end)
        _, status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"drawing the plots {[name for name, _ in child_items]} failed (see above)")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def thinned(series: Series, rate: float | None) -> Series:
    """Every k-th row of a time series (first column ``t``) so that it has about ``rate``
    rows per second; other tables, and series already that sparse, as they are."""
    if rate is None or not series.columns or series.columns[0] != "t" or len(series.data) < 3:
        return series
    dt = float(np.median(np.diff(series.data[:, 0])))
    k = int(round(1.0 / (rate * dt))) if dt > 0 else 1
    return series if k <= 1 else Series(series.columns, series.data[::k])


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def _plain(value):
    """``value`` with numpy arrays and scalars turned into JSON types."""
    return json.loads(json.dumps(value, default=_json_default))


def _finite(value):
    """Replace non-finite floats by None so the file stays valid JSON."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def write_results(
    out: Path,
    summary: dict,
    results: dict[str, StageResult],
    force: bool,
    plots: bool = True,
    started: float | None = None,
    progress=lambda message: None,
    output_rate: float | None = None,
) -> dict:
    """Write every stage's series and plots (unless ``plots`` is False) and summary.json.
    ``output_rate`` [Hz] thins the time series (their first column ``t``) to that rate; the
    summary keeps the full-rate numbers. ``progress`` hears of each plot.

    Returns the summary as written: with ``files`` and the timings of writing and in total
    (from ``started``, a ``time.perf_counter()`` value) added.
    """
    t0 = time.perf_counter()
    check_destination(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        files = []
        drawings = [(name, draw) for r in results.values() for name, draw in r.plots.items()] if plots else []
        for result in results.values():
            for name, series in result.series.items():
                write_series(tmp / name, thinned(series, output_rate))
                files.append(name)
            for name, text in result.texts.items():
                (tmp / name).write_text(text)
                files.append(name)
            for name, document in result.documents.items():
                (tmp / name).write_text(json.dumps(_finite(_plain(document)), indent=2) + "\n")
                files.append(name)
        draw_all(drawings, tmp, progress)
        files.extend(name for name, _ in drawings)
        files.append("summary.json")
        now = time.perf_counter()
        timings = dict(summary.get("timings_s", {}), write=now - t0)
        timings["total"] = now - (started if started is not None else t0)
        summary = _finite(_plain(dict(summary, timings_s=timings, files=sorted(files))))
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a result folder is the user's usual
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return summary
