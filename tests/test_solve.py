"""A solve is read -> execute -> write: a read job pickles, runs in a fresh process and gives
the same summary bit for bit (measured times aside); bad problems fail in read, before any
stage runs; writing a result imports neither the animation nor the report."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import pytest

from tests.helpers import PROBLEMS, once_per_session
from workbench.cli import main
from workbench.solve import Result, execute, read

MEASURED = ("timings_s", "step_us", "solve_s")  # wall-clock times: never equal twice
# the closed loop with a comparison, the IK with a comparison, identification from a CSV (the
# torque QP's run once differed in its last bits inside a loaded suite: proxsuite is not held
# to bitwise repeatability here)
FRESH = ["ct-joint", "clik-inverse", "identify-csv"]
WORKER = """
import pickle, sys
from workbench.solve import execute, write
jobs = pickle.load(sys.stdin.buffer)  # every job unpickled before any runs: none leans on another's state
results = [execute(job) for job in jobs]
write(results[0], jobs[0], sys.argv[1], plots=False)  # --no-plots: matplotlib is not even imported
sys.stdout.buffer.write(pickle.dumps((results, "matplotlib" in sys.modules)))
"""


@pytest.fixture(scope="session")
def fresh_results(tmp_path_factory) -> dict:
    """The FRESH jobs, read here, pickled and run in one fresh process (its start-up and
    imports paid once, by one xdist worker for the session): name -> Result."""

    def make(folder):
        jobs = [read(PROBLEMS / f"{name}.toml") for name in FRESH]
        run = subprocess.run(
            [sys.executable, "-c", WORKER, str(folder / "out")],
            input=pickle.dumps(jobs),
            capture_output=True,
            check=True,
        )
        results, matplotlib = pickle.loads(run.stdout)
        return {**dict(zip(FRESH, results, strict=True)), "matplotlib imported": matplotlib}

    return once_per_session(tmp_path_factory, "fresh-process-jobs", make)


def _unmeasured(d):
    if isinstance(d, dict):
        return {k: _unmeasured(v) for k, v in d.items() if k not in MEASURED}
    if isinstance(d, list):
        return [_unmeasured(v) for v in d]
    return d


@pytest.mark.e2e
@pytest.mark.parametrize("name", FRESH)
def test_a_pickled_job_runs_in_a_fresh_process_and_gives_the_same_summary(name, fresh_results):
    """The closed loop, the IK with a comparison, identification from a CSV."""
    job = read(PROBLEMS / f"{name}.toml")
    here = execute(job)
    there = fresh_results[name]
    assert isinstance(there, Result) and set(there.stages) == set(here.stages)
    a, b = (json.dumps(_unmeasured(r.summary), sort_keys=True) for r in (here, there))  # floats as repr: every bit
    assert a == b
    assert all(json.loads(a)[stage] for stage in job.specs)  # every stage's metrics are there to compare
    assert fresh_results["matplotlib imported"] is False  # the worker's write without plots did not load it
    for stage in here.stages:
        for file, series in here.stages[stage].series.items():
            assert (series.data == there.stages[stage].series[file].data).all(), file
        assert set(here.stages[stage].plots) == set(there.stages[stage].plots)


@pytest.mark.e2e
def test_the_result_of_a_worker_draws_where_it_is_written(tmp_path):
    """A result that crossed a process boundary still has its plots (data and a function)."""
    job = read(PROBLEMS / "manipulability.toml")
    result = pickle.loads(pickle.dumps(execute(job)))
    from workbench.solve import write

    summary = write(result, job, tmp_path / "out")
    pngs = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert pngs == ["ellipsoids_3d.png", "ellipsoids_top.png"] and set(pngs) <= set(summary["files"])
    assert (tmp_path / "out" / "ellipsoids_top.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ("q0_offset = [0.0, 0.0, 0.0, 0.0]", "control.q0_offset"),  # a wrong length in [control]
        ("\n[identify]\nmethods = ['nosuch']\n", "identify.methods"),  # a later stage's table
    ],
)
def test_every_table_is_checked_before_any_stage_starts(tmp_path, capsys, change, key):
    text = (
        (PROBLEMS / "ct-joint.toml")
        .read_text()
        .replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    )
    if change.startswith("q0_offset"):
        text = text.replace("[control.plant]", "q0_offset = [0.0, 0.0]\n[control.plant]")
    else:
        text += change
    (tmp_path / "p.toml").write_text(text)
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out"), "--include", str(PROBLEMS)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "running" not in err[0], err  # no stage said "running"
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_writing_a_result_imports_neither_the_animation_nor_the_report():
    code = "import sys, workbench.results, workbench.solve; print(sorted(m for m in sys.modules if m in ('workbench.animate', 'workbench.report')))"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"
