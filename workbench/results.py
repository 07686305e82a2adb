"""Writing results: summary.json, CSV series and PNG plots, into a folder that appears whole.

Everything is written into a temporary sibling folder which is renamed into place only
when all files exist, so an interrupted or failed run leaves no partial result, and an
existing result is replaced only when the caller allows it.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from importlib import metadata
from pathlib import Path

import numpy as np

from . import interrupt
from .errors import WorkbenchError
from .stages.base import Series, StageResult

LOCK_ATTEMPTS = 20  # tries at a destination's lock whose folder another run removes as it ends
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


def is_result(folder: Path) -> bool:
    """Whether ``folder`` holds a result this workbench wrote: a summary.json that names the
    workbench's version (a user's own summary.json is not taken for one)."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return (
        isinstance(summary, dict) and isinstance(summary.get("versions"), dict) and "workbench" in summary["versions"]
    )


def dangling_link(path: Path) -> Path | None:
    """The folder above ``path`` (or ``path``) that is a symbolic link to nothing, if any:
    making ``path`` through it would make the link's target, somewhere the user did not name."""
    p = Path(os.path.abspath(path))
    for q in (p, *p.parents):
        if q.is_symlink():
            try:
                os.stat(q)
            except FileNotFoundError:
                return q
            except OSError:  # a loop of links: resolving it says so
                return None
    return None


def check_destination(
    out: Path, force: bool, mine: Callable[[Path], bool] = is_result, what: str = "a workbench result"
) -> None:
    """Fail before solving where the result could not be written, or would replace what it
    must not: an existing result without ``force``, a folder that ``mine`` does not
    recognise as one this workbench wrote, the current folder or one of its parents, a
    symbolic link, a folder under a symbolic link to nothing (its target would be made), a
    parent that is a file or not writable."""
    try:
        if out.is_symlink():
            raise WorkbenchError(f"{out}: is a symbolic link; give the folder itself as --out")
        link = dangling_link(out.parent)
        if link is not None:
            raise WorkbenchError(
                f"{out}: {link} is a symbolic link to nothing; make its target first or name another --out"
            )
        resolved = out.resolve()
        cwd = Path.cwd().resolve()
        if resolved == cwd or resolved in cwd.parents:
            raise WorkbenchError(f"{out}: is the current folder or one of its parents; name a new folder")
        if out.exists():
            if not out.is_dir():
                raise WorkbenchError(f"{out}: exists and is not a folder")
            if not mine(out) and any(out.iterdir()):
                raise WorkbenchError(f"{out}: is not {what}; only a folder the workbench wrote is replaced")
            if not force:
                raise WorkbenchError(f"{out}: already exists; pass --force to replace it")
        parent = resolved.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
    except (OSError, RuntimeError) as exc:  # a name too long, a symlink loop, a folder without access
        raise WorkbenchError(
            f"{out}: cannot be used as a destination ({getattr(exc, 'strerror', None) or exc})"
        ) from None
    if not parent.is_dir():
        raise WorkbenchError(f"{out}: cannot be made, {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise WorkbenchError(f"{out}: cannot be made, {parent} is not writable")


def _temp_prefix(out: Path) -> str:
    """Name prefix of the temporary folders of one destination (``a`` and ``a.b`` never share one)."""
    return f".{out.name}.tmp-"


@contextlib.contextmanager
def destination_lock(
    out: Path, force: bool, mine: Callable[[Path], bool] = is_result, what: str = "a workbench result"
) -> Iterator[None]:
    """Hold an exclusive lock on the destination from the stages to the rename: a second run
    writing the same folder fails at once, and the destination is checked again under the
    lock. Temporaries a killed run left behind are removed here, where no other run owns them."""
    import fcntl

    try:
        parent = out.resolve().parent
    except (OSError, RuntimeError) as exc:  # a symlink loop, a name too long
        raise WorkbenchError(
            f"{out}: cannot be used as a destination ({getattr(exc, 'strerror', None) or exc})"
        ) from None
    path = parent / f".{out.name}.lock"
    made: list[Path] = []  # the folders this run made: removed again (if empty) as it ends
    for _attempt in range(LOCK_ATTEMPTS):
        try:
            fd = _open_lock(parent, path, made)
        except OSError as exc:  # a file where a folder should be, a read-only or pseudo file system
            _remove_empty(made)
            raise WorkbenchError(f"{out}: cannot be made ({exc.strerror or exc})") from None
        if fd is None:  # a run that made the folder removed it as it ended: make it again
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise WorkbenchError(
                f"{out}: another workbench run is writing it; wait for it or choose another --out"
            ) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the run before unlinked it as it ended: lock the file that is there now
    else:
        _remove_empty(made)
        raise WorkbenchError(
            f"{out}: its folder or lock file vanished {LOCK_ATTEMPTS} times as it was locked (another run removing "
            "them?); try again"
        )
    try:
        old = out.with_name(_temp_prefix(out) + "old")
        if old.is_dir() and not out.exists():  # a run killed between its two renames: its result comes back
            os.replace(old, out)
        check_destination(out, force, mine, what)
        for stale in parent.glob(_temp_prefix(out) + "*"):
            shutil.rmtree(stale, ignore_errors=True)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)
        _remove_empty(made)


def _open_lock(parent: Path, path: Path, made: list[Path]) -> int | None:
    """The descriptor of the lock file ``path``, made with its folder ``parent`` and the
    folder's missing parents (added to ``made``); None where the folder vanished meanwhile
    (another run removed what it had made). OSError where it cannot be made."""
    before = None
    try:
        _make_folders(parent, made)
        before = os.stat(parent).st_ino
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~current_umask())
    except FileNotFoundError:
        try:
            still = before is not None and os.stat(parent).st_ino == before
        except OSError:
            still = False
        if still:  # the folder is there and the file cannot be made in it (/proc)
            raise
        return None


class _NotMade(OSError):
    """A folder that cannot be made where its parent is (not a FileNotFoundError: nothing vanished)."""


def _make_folders(folder: Path, made: list[Path]) -> None:
    """Make ``folder`` and its missing parents, adding each one this call makes to ``made``
    (a folder another run makes meanwhile is that run's). FileNotFoundError where another
    run removes a parent meanwhile."""
    for p in reversed((folder, *folder.parents)):
        if p.is_dir():
            continue
        try:
            p.mkdir()
        except FileExistsError:
            if not p.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(p)) from None
            continue
        except FileNotFoundError:
            if p.parent.is_dir():  # the folder above is there, and no folder can be made in it (/proc)
                raise _NotMade(errno.ENOENT, os.strerror(errno.ENOENT), str(p)) from None
            raise
        made.append(p)


def _remove_empty(folders: list[Path]) -> None:
    """Remove each of ``folders`` that is empty, deepest first: what a run made and left so."""
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            folder.rmdir()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux's renameat2 with RENAME_EXCHANGE); False where the
    system or the file system cannot."""
    import ctypes

    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


def replace_folder(new: Path, out: Path) -> None:
    """Put the folder ``new`` at ``out`` so that, seen from outside, ``out`` is always the old
    folder or the new one, whole; no signal cuts it in two. The old folder is left at
    ``new``'s path for the caller to remove. Where paths cannot be swapped in one step, the
    old folder waits at ``.NAME.tmp-old`` between two renames, and the next run of that
    destination puts it back if the second rename never happened."""
    with interrupt.deferred():
        if not out.exists():
            os.replace(new, out)
        elif not _exchange(new, out):
            old = out.with_name(_temp_prefix(out) + "old")
            os.replace(out, old)
            try:
                os.replace(new, out)
            except OSError:
                os.replace(old, out)  # the previous result back where it was
                raise
            os.replace(old, new)
        interrupt.wrote(out)


def write_series(path: Path, series: Series) -> None:
    """A CSV file: a header of column names, then one row per sample with 9 significant
    digits (what a double's sensor-level data need; 17 would double the size for noise).

    One %-formatting of the whole table (numpy's savetxt formats row by row, 10x slower)."""
    data = np.asarray(series.data, dtype=float)
    rows, cols = data.shape
    row = ",".join(["%.9g"] * cols) + "\n"
    path.write_text(",".join(series.columns) + "\n" + (row * rows) % tuple(data.ravel().tolist()))


def write_schema(folder: Path, name: str, columns: list[str], robot: dict) -> str:
    """The sidecar schema of the CSV ``name`` in ``folder`` (:mod:`.schema`); its file name."""
    from .schema import csv_schema, schema_name

    target = schema_name(name)
    (folder / target).write_text(json.dumps(csv_schema(name, columns, robot), indent=2) + "\n")
    return target


def csv_header(text: str) -> list[str]:
    """The column names of a CSV text's first line (quoted names as the csv module reads them)."""
    import csv

    return next(csv.reader([text.split("\n", 1)[0]]), [])


def draw_all(drawings: list, folder: Path, progress, files: list = ()) -> None:
    """Draw the plots into ``folder``, shared with a forked child where the machine has two
    cores or more (:func:`workbench.shared.share`; a figure is one core's work: matplotlib
    draws single-threaded). The parent reports each finished plot, its own and the child's,
    as ``plot k/N: name`` in the order they finish. ``files``: (name, writer) of other files,
    written first and shared the same way, not reported (a 30,000-row CSV is about as much
    formatting work as a figure's drawing)."""
    from .shared import share

    total = len(drawings)
    quiet = {name for name, _ in files}
    done = 0

    def finished(name: str) -> None:
        nonlocal done
        if name in quiet:
            return
        done += 1
        progress(f"plot {done}/{total}: {name}")

    def job(name: str, fn: Callable[[Path], None]) -> Callable:
        def run(say) -> str:
            fn(folder / name)
            return name

        return run

    if total:
        import matplotlib

        matplotlib.use("Agg")  # files only; imported before a fork, so the child does not pay it again
        import matplotlib.pyplot  # noqa: F401
    share([job(name, fn) for name, fn in [*files, *drawings]], finished)


@dataclass(frozen=True)
class ResultFolder:
    """A result folder read back, the inverse of :func:`write_results`: its ``summary``
    (summary.json) and its series by file name (:meth:`series`), what animate, report and
    sweeps read instead of parsing paths and headers themselves."""

    folder: Path
    summary: dict

    @classmethod
    def from_folder(cls, folder: str | Path) -> ResultFolder:
        """The folder's summary, checked (one clear error when it is no result)."""
        return cls(Path(folder), read_summary(Path(folder)))

    def has(self, name: str) -> bool:
        return (self.folder / name).is_file()

    def series(self, name: str, need: tuple[str, ...] = (), key: str = "result") -> dict[str, np.ndarray]:
        """The columns of the CSV series ``name`` by header name, those of ``need`` checked;
        a result written before the ``_ref`` names reads with today's (``qd1`` as ``q_ref1``)."""
        from .csvdata import read_columns
        from .schema import legacy_name

        path = self.folder / name
        try:
            with path.open(encoding="utf-8-sig") as fh:
                header = fh.readline().strip().split(",")
        except (OSError, UnicodeDecodeError):  # read_columns says what is wrong with the file
            header = []
        old = {legacy_name(c): c for c in header if legacy_name(c) != c and legacy_name(c) not in header}
        columns = read_columns(path, [old.get(c, c) for c in need], key)
        return {legacy_name(c) if legacy_name(c) in old else c: v for c, v in columns.items()}

    def metric(self, path: str):
        """A summary value by its dotted path (``control.max_position_error_m``); KeyError names the path."""
        value = self.summary
        for part in path.split("."):
            if not isinstance(value, dict) or part not in value:
                raise KeyError(f"{self.folder / 'summary.json'} has no {path}")
            value = value[part]
        return value


def read_summary(folder: Path) -> dict:
    """summary.json of a result folder (what animate and report read back); one clear error
    when the folder is not a result or the file is not a summary."""
    path = Path(folder) / "summary.json"
    if not path.is_file():
        raise WorkbenchError(f"{folder}: not a result folder (no summary.json)")
    try:
        summary = json.loads(path.read_text())
    except (ValueError, OSError) as exc:
        raise WorkbenchError(f"{path}: not a workbench summary ({exc})") from None
    if not isinstance(summary, dict):
        raise WorkbenchError(f"{path}: not a workbench summary (not a JSON object)")
    return summary


def current_umask() -> int:
    """The process umask (read by setting and restoring it): folders made with mkdtemp follow it."""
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
    problem_text: str | None = None,
    extras: list[tuple[str, Callable[[Path], None]]] = (),
    drawn: dict[str, Path] | None = None,
) -> dict:
    """Write every stage's series and plots (unless ``plots`` is False) and summary.json.
    ``output_rate`` [Hz] thins the time series (their first column ``t``) to that rate; the
    summary keeps the full-rate numbers. ``progress`` hears of each plot. ``problem_text``:
    kept as problem.toml. ``extras``: (file name, writer) of files made from the folder's
    other files once they are written (the animation, the report), in order, before the
    folder is put in place. ``drawn``: plots already drawn from the same stage result (a
    plan several problems of one command share), by file name: copied, not drawn again.

    Returns the summary as written: with ``files`` and the timings of writing and in total
    (from ``started``, a ``time.perf_counter()`` value) added.
    """
    t0 = time.perf_counter()
    check_destination(out, force)
    tmp = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=_temp_prefix(out), dir=out.parent))
        files, tables = [], []  # tables: the CSV files, written beside the plots (draw_all)
        drawings = [(name, draw) for r in results.values() for name, draw in r.plots.items()] if plots else []
        drawings = [
            (name, partial(shutil.copyfile, drawn[name]) if name in (drawn or {}) else draw) for name, draw in drawings
        ]
        robot = summary.get("robot") or {}
        for result in results.values():
            for name, series in result.series.items():
                tables.append((name, partial(write_series, series=thinned(series, output_rate))))
                files += [name, write_schema(tmp, name, list(series.columns), robot)]
            for name, text in result.texts.items():
                (tmp / name).write_text(text)
                files.append(name)
                if name.endswith(".csv"):
                    files.append(write_schema(tmp, name, csv_header(text), robot))
            for name, document in result.documents.items():
                (tmp / name).write_text(json.dumps(_finite(_plain(document)), indent=2) + "\n")
                files.append(name)
        if problem_text is not None:
            (tmp / "problem.toml").write_text(problem_text)
            files.append("problem.toml")
        draw_all(drawings, tmp, progress, tables)
        files.extend(name for name, _ in drawings)
        files.append("summary.json")
        now = time.perf_counter()
        timings = dict(summary.get("timings_s", {}), write=now - t0)
        timings["total"] = now - (started if started is not None else t0)
        summary = _finite(_plain(dict(summary, timings_s=timings, files=sorted(files))))
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if extras:
            names = sorted([*files, *(name for name, _ in extras)])
            for _name, write_extra in extras:
                now = time.perf_counter()
                timings["write"] = now - t0
                timings["total"] = now - (started if started is not None else t0)
                summary = dict(summary, timings_s=timings, files=names)
                (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
                write_extra(tmp)
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700; a result folder is the user's usual
        interrupt.check()  # the last moment a Ctrl-C keeps the previous result
        replace_folder(tmp, out)
    except OSError as exc:  # a full disk, a folder made read-only meanwhile: the previous result stays
        raise WorkbenchError(
            f"{out}: could not write the results ({exc.strerror or exc}); nothing was replaced"
        ) from None
    finally:
        if tmp is not None and tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return summary
