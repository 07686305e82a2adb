"""Faults of the disk and of other runs, injected (issue 21): a read-only or full file system
under report, animate, solve and codegen; a disk that fills while the forked plot child
draws; a run that removes the new folder of a destination while another run locks it. The
suite runs as root, where chmod does not stop a write, so the faults are monkeypatched in.
Each ends in one error line and exit status 2 with nothing written, or in a whole result."""

from __future__ import annotations

import errno
import os
import tempfile
import time
from pathlib import Path

import pytest

from tests.helpers import PROBLEMS, needs_compiler
from tests.test_bad_input import PLAN, refused
from workbench.cli import main

GOOD = '[robot]\nmodel = "scara"\n[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n'  # two plots


def failing(code: int):
    """A stand-in for a file-system call that fails with ``code`` (EROFS, ENOSPC)."""

    def fail(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    return fail


@pytest.fixture
def result(tmp_path):
    """A fresh result folder of a 0.5 s plan (what animate moves and report shows)."""
    (tmp_path / "p.toml").write_text(PLAN)
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "r"), "--no-plots"]) == 0
    return tmp_path / "r"


def one_error(rc: int, capsys, expected: str) -> None:
    """Exit status 2; progress lines, then one error line holding ``expected``; no traceback."""
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and all(line.startswith("workbench: ") for line in err), err
    assert sum(line.startswith("workbench: error:") for line in err) == 1 and expected in err[-1], err


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --- 6. report and animate on a read-only or full file system ----------------------------------


def test_report_on_a_read_only_file_system_is_one_line(result, capsys, monkeypatch):
    before = listing(result)
    capsys.readouterr()
    monkeypatch.setattr(tempfile, "mkstemp", failing(errno.EROFS))  # where the page is written first
    rc = main(["report", str(result)])
    refused(rc, capsys, "index.html: could not write the report (Read-only file system); nothing was replaced")
    assert listing(result) == before


def test_report_on_a_full_file_system_keeps_the_page_that_was_there(result, capsys, monkeypatch):
    assert main(["report", str(result)]) == 0
    page = (result / "index.html").read_text()
    before = listing(result)
    capsys.readouterr()
    monkeypatch.setattr(os, "replace", failing(errno.ENOSPC))
    rc = main(["report", str(result)])
    refused(rc, capsys, "could not write the report (No space left on device)")
    assert listing(result) == before and (result / "index.html").read_text() == page  # no temporary left


@pytest.mark.parametrize(
    ("target", "call", "code"),
    [
        (tempfile, "mkstemp", errno.EROFS),  # before the first frame
        (os, "replace", errno.ENOSPC),  # after the last
        ("workbench.animate.GifStream", "_flush", errno.ENOSPC),  # as a frame is streamed into the GIF
    ],
    ids=["read-only", "full-at-rename", "full-as-the-gif-streams"],
)
def test_animate_on_a_read_only_or_full_file_system_is_one_line(result, capsys, monkeypatch, target, call, code):
    before = listing(result)
    capsys.readouterr()
    out = result.parent / "new" / "deeper" / "a.gif"
    if target == "workbench.animate.GifStream":
        from workbench.animate import GifStream

        target = GifStream
    monkeypatch.setattr(target, call, failing(code))
    rc = main(["animate", str(result), "--out", str(out), "--fps", "4"])
    one_error(rc, capsys, f"{out}: could not write the animation ({os.strerror(code)}); nothing was replaced")
    assert not (result.parent / "new").exists()  # the folders it made for the file went with it
    rc = main(["animate", str(result), "--fps", "4"])  # the default, into the result folder
    one_error(rc, capsys, "animation.gif: could not write the animation (")
    assert listing(result) == before


def test_solve_on_a_full_file_system_is_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "p.toml").write_text(PLAN)
    monkeypatch.setattr(tempfile, "mkdtemp", failing(errno.ENOSPC))  # the results' temporary folder
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "new" / "out"), "--no-plots"])
    one_error(rc, capsys, "new/out: could not write the results (No space left on device); nothing was replaced")
    assert listing(tmp_path) == ["p.toml"]


@needs_compiler
def test_codegen_on_a_read_only_file_system_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(tempfile, "mkdtemp", failing(errno.EROFS))
    rc = main(["codegen", str(PROBLEMS / "clik-inverse.toml"), "--out", str(tmp_path / "code")])
    refused(rc, capsys, "code: could not write the code (Read-only file system); nothing was replaced")
    assert listing(tmp_path) == []


# --- 7. a disk that fills while the forked plot child draws ------------------------------------


def child_fails(parent: int, marker: Path):
    """A plot that the forked child cannot write (ENOSPC); the parent draws its own once the
    child has failed at one (``marker``), so that the child surely claims one."""

    def plot(*args, **kwargs):
        path = Path(args[-1])
        if os.getpid() != parent:
            marker.touch()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        deadline = time.monotonic() + 60
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        path.write_bytes(b"")

    return plot


def test_a_disk_that_fills_under_the_plot_child_is_one_line_through_the_parent(
    tmp_path, tmp_path_factory, capfd, monkeypatch
):
    from workbench.stages import manipulability_plots

    plot = child_fails(os.getpid(), tmp_path_factory.mktemp("marker") / "child-failed")
    monkeypatch.setattr(manipulability_plots, "plot_3d", plot)
    monkeypatch.setattr(manipulability_plots, "plot_top", plot)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)  # draw_all forks
    (tmp_path / "p.toml").write_text(GOOD)
    out = tmp_path / "out"
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(out)])
    err = capfd.readouterr().err  # the child's stderr too: no traceback of its own
    lines = err.strip().splitlines()
    assert rc == 2 and "Traceback" not in err and all(line.startswith("workbench: ") for line in lines), err
    assert (
        lines[-1]
        == f"workbench: error: {out}: could not write the results (No space left on device); nothing was replaced"
    )
    assert sum(line.startswith("workbench: error:") for line in lines) == 1
    assert listing(tmp_path) == ["p.toml"]


def test_draw_all_raises_the_child_s_os_error_in_the_parent(tmp_path, capfd):
    from workbench.results import draw_all

    plot = child_fails(os.getpid(), tmp_path / "child-failed")
    said = []
    with pytest.raises(OSError) as exc:
        draw_all([("a.png", plot), ("b.png", plot), ("c.png", plot)], tmp_path, said.append)
    assert exc.value.errno == errno.ENOSPC and exc.value.strerror == os.strerror(errno.ENOSPC)
    assert capfd.readouterr().err == ""


# --- 8. another run removes the new folder of a destination being locked -----------------------


@pytest.mark.parametrize("when", ["before-open", "after-open"])
def test_a_destination_folder_removed_by_another_run_is_made_again(tmp_path, capsys, monkeypatch, when):
    """Two runs of one --out whose folder does not exist: the other one fails right after
    its lock and removes the folders it made, (before) as this run opens its lock file or
    (after) once it has it open. This run makes them again and writes its result."""
    (tmp_path / "p.toml").write_text(PLAN)
    parent = tmp_path / "new" / "deeper"
    real_open = os.open
    raced = []

    def the_other_run_ends():
        for folder in (parent, tmp_path / "new"):
            folder.rmdir()

    def racing_open(path, flags, *args, **kwargs):
        if Path(path).name != ".out.lock" or raced:
            return real_open(path, flags, *args, **kwargs)
        raced.append(path)
        if when == "before-open":
            the_other_run_ends()
            return real_open(path, flags, *args, **kwargs)
        fd = real_open(path, flags, *args, **kwargs)
        os.unlink(path)
        the_other_run_ends()
        return fd

    monkeypatch.setattr(os, "open", racing_open)
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(parent / "out"), "--no-plots"])
    assert rc == 0 and raced and (parent / "out" / "summary.json").is_file()
    assert listing(parent) == ["out"]  # no lock file left


def test_a_destination_folder_that_keeps_vanishing_is_one_line_after_a_bounded_number_of_tries(
    tmp_path, capsys, monkeypatch
):
    from workbench.results import LOCK_ATTEMPTS

    (tmp_path / "p.toml").write_text(PLAN)
    parent = tmp_path / "new" / "deeper"
    real_open = os.open
    tries = []

    def vanishing_open(path, flags, *args, **kwargs):
        if Path(path).name == ".out.lock":
            tries.append(path)
            parent.rmdir()
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", vanishing_open)
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(parent / "out"), "--no-plots"])
    refused(rc, capsys, f"its folder or lock file vanished {LOCK_ATTEMPTS} times as it was locked")
    assert len(tries) == LOCK_ATTEMPTS and listing(tmp_path) == ["p.toml"]  # what it made went too
