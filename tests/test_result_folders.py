"""The result folder: destinations that cannot or must not be written, one run at a time for a
destination, nothing partial left by a failed or killed run, folder names that need escaping
in the progress lines, the series thinned by [output] rate and the folder's mode, plots drawn
by two processes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main

GOOD = '[robot]\nmodel = "scara"\n[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n'
STAIRWAY = (PROBLEMS / "stairway.toml").read_text()


def test_destinations_that_cannot_or_must_not_be_written(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.toml").write_text(GOOD)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "mine.txt").write_text("keep")
    (tmp_path / "link").symlink_to(tmp_path / "notes")
    cases = {
        ".": "is the current folder",
        "..": "is the current folder or one of its parents",
        "afile/x": "afile is not a folder",
        "notes": "is not a workbench result",
        "link": "is a symbolic link",
    }
    for out, expected in cases.items():
        rc = main(["solve", "p.toml", "--out", out, "--force", "--no-plots"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and expected in err[0], (out, err)
    assert (tmp_path / "notes" / "mine.txt").read_text() == "keep"


@pytest.mark.e2e
def test_a_second_run_to_the_same_folder_fails_at_once_and_stale_temporaries_go(tmp_path, capsys):
    from workbench.results import destination_lock

    (tmp_path / "p.toml").write_text(GOOD)
    out = tmp_path / "out"
    stale = tmp_path / ".out.tmp-abandoned"
    stale.mkdir()
    (stale / "summary.json").write_text("{}")
    with destination_lock(out, force=False):  # another run holds the destination
        assert not stale.exists()  # the lock's holder removed what a killed run left
        stale.mkdir()
        rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and "another workbench run is writing it" in err[-1] and not out.exists()
    assert stale.exists()  # the refused run did not touch them
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 0
    assert not stale.exists() and not (tmp_path / ".out.lock").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.toml"]


@pytest.mark.e2e
def test_progress_escapes_a_folder_name_with_a_newline(tmp_path, capsys):
    (tmp_path / "p.toml").write_text(GOOD)
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "a\nb"), "--no-plots"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("workbench: ") for line in lines), lines
    assert Path(tmp_path / "a\nb" / "summary.json").is_file()


@pytest.mark.e2e
def test_a_failed_run_leaves_no_folder_it_made(tmp_path, capsys):
    """The destination's parents are made for the lock; a run that fails in a stage removes
    them again (nothing partial), a run that succeeds keeps them."""
    text = STAIRWAY.replace("samples_per_phase = 12", "samples_per_phase = 12\nmax_iter = 1")  # IPOPT stops
    (tmp_path / "p.toml").write_text(text.replace("position = [", "position = [", 1))
    out = tmp_path / "a" / "b" / "out"
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"])
    capsys.readouterr()
    assert rc == 2 and not (tmp_path / "a").exists()
    (tmp_path / "q.toml").write_text(GOOD)
    assert main(["solve", str(tmp_path / "q.toml"), "--out", str(out), "--no-plots"]) == 0
    assert (out / "summary.json").is_file()


@pytest.mark.e2e
def test_a_result_left_between_the_two_renames_comes_back(tmp_path, capsys):
    """A run killed after moving the old result aside (.out.tmp-old) and before moving the
    new one in: the next run of that destination puts the old result back first, so
    without --force it is refused as existing and with --force it is replaced."""
    (tmp_path / "p.toml").write_text(GOOD)
    out = tmp_path / "out"
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 0
    first = (out / "summary.json").read_text()
    os.replace(out, tmp_path / ".out.tmp-old")
    (tmp_path / ".out.tmp-new").mkdir()  # the new one, half written
    capsys.readouterr()
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 2
    assert "already exists; pass --force" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.tmp-new", "out", "p.toml"]
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots", "--force"]) == 0
    assert (out / "summary.json").read_text() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.toml"]  # the half-written one went


@pytest.mark.e2e
def test_output_rate_thins_the_series_and_folders_follow_the_umask(tmp_path):
    """[output] rate = 100 keeps every 10th row of the 1 kHz series (and the summary's
    full-rate numbers); CSV rows carry 9 significant digits; the folder's mode is what the
    umask gives (mkdtemp alone would make it 0700)."""
    import os
    import stat

    from workbench.solve import solve

    text = (
        (PROBLEMS / "clik-inverse.toml")
        .read_text()
        .replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    )
    path = tmp_path / "p.toml"
    path.write_text(text.replace("[output]\n", "[output]\nrate = 100.0\n"))  # the file reports its limits
    old = os.umask(0o022)
    try:
        summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
    ik = np.loadtxt(tmp_path / "out" / "ik.csv", delimiter=",", skiprows=1)
    assert summary["ik"]["n_steps"] == 30001 and ik.shape[0] == 3001
    assert np.diff(ik[:, 0]) == pytest.approx(0.01) and summary["output"] == {"series_rate_hz": 100.0}
    row = (tmp_path / "out" / "ik.csv").read_text().splitlines()[5].split(",")
    assert max(len(v.lstrip("-").replace(".", "").split("e")[0].lstrip("0")) for v in row) <= 9


def test_plots_drawn_by_two_processes_are_all_there_and_a_failure_is_not_hidden(tmp_path):
    from workbench.results import draw_all

    def writer(text):
        return lambda path: path.write_text(text)

    drawings = [(f"p{i}.txt", writer(str(i))) for i in range(5)]
    seen = []
    draw_all(drawings, tmp_path, seen.append)
    assert [(tmp_path / f"p{i}.txt").read_text() for i in range(5)] == [str(i) for i in range(5)]
    # one report per plot, the child's too, counted up in the order they finished
    assert [m.split(": ")[0] for m in seen] == [f"plot {k}/5" for k in range(1, 6)]
    assert sorted(m.split(": ")[1] for m in seen) == [f"p{i}.txt" for i in range(5)]
    # the CSV files beside them: written by either process, and not counted as plots
    seen.clear()
    tables = [(f"t{i}.csv", writer(f"t{i}")) for i in range(3)]
    draw_all(drawings[:2], tmp_path, seen.append, tables)
    assert [(tmp_path / f"t{i}.csv").read_text() for i in range(3)] == ["t0", "t1", "t2"]
    assert [m.split(": ")[0] for m in seen] == ["plot 1/2", "plot 2/2"]
    assert sorted(m.split(": ")[1] for m in seen) == ["p0.txt", "p1.txt"]
    for f in tmp_path.glob("t*.csv"):
        f.unlink()
    draw_all([], tmp_path, seen.append, tables)  # no plots (--no-plots): the tables still written
    assert sorted(p.name for p in tmp_path.glob("t*.csv")) == ["t0.csv", "t1.csv", "t2.csv"]

    def broken(path):
        raise ValueError("no")

    with pytest.raises((RuntimeError, ValueError)):
        draw_all([("a.txt", writer("a")), ("b.txt", broken)], tmp_path, lambda m: None)  # b: the child's share
    with pytest.raises((RuntimeError, ValueError)):  # whichever process claimed c
        draw_all([("c.txt", broken), ("d.txt", writer("d"))], tmp_path, lambda m: None)


def test_work_is_shared_with_one_child_only_where_there_is_a_core_and_more_than_one_job(tmp_path, monkeypatch):
    """share(): one job, one core or no fork run here (os.fork is not called); two jobs on
    two cores fork once, and a job that shares work of its own runs it in its process
    (no fork in a fork: the parent's os.fork is called once)."""
    from workbench import shared

    forks = []
    real_fork = os.fork

    def counted():
        forks.append(os.getpid())
        return real_fork()

    monkeypatch.setattr(os, "fork", counted)
    said = []
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    shared.share([lambda say: "a", lambda say: "b"], said.append)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    shared.share([lambda say: "c"], said.append)
    assert forks == [] and said == ["a", "b", "c"]

    def nested(say):
        shared.share([lambda s: (tmp_path / "x").write_text("x") and "x", lambda s: "y"], lambda name: None)
        return "nested"

    done = []
    shared.share([nested, nested], done.append)
    assert forks == [os.getpid()] and sorted(done) == ["nested", "nested"]
