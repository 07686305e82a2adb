"""workbench sweep: the values grammar, the runs, best runs and the Pareto front (against
hand-made tables), and, end to end, the same rows serially, on a real Dask cluster of two
worker processes (one of them killed mid-sweep) and after an interrupt."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import ROOT
from workbench.errors import WorkbenchError
from workbench.problem import resolve_problem
from workbench.sweep import (
    JOURNAL,
    best_runs,
    metric_value,
    pareto_front,
    read_journal,
    read_sweep,
    runs_of,
    sweep,
    values_of,
)

TINY = ROOT / "tests" / "data" / "sweep-tiny.toml"
AXES = ("control.epsilon=0.01,0.1,1", "control.plant.payload.mass=0,2,4")  # 9 runs of about 0.15 s
AXES_KEYS = ("control.epsilon", "control.plant.payload.mass")
BUILT: dict[str, int] = {}
KEPT: dict = {}  # the serial sweep's StageResults
DASK = Path(sys.executable).parent / "dask"


# --- the grammar and the runs -----------------------------------------------------------------


def read_csv(path):
    """sweep.csv's rows as dicts of text, by the standard library's reader."""
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_values_grammar_against_closed_forms():
    assert values_of("range(0, 1, 5)", "k") == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert values_of("range(0, 8, 5)", "k") == (0, 2, 4, 6, 8)  # integral bounds and steps: integers
    np.testing.assert_allclose(values_of("logrange(0.01, 10, 4)", "k"), [0.01, 0.1, 1.0, 10.0], rtol=1e-12)
    assert values_of('0.1, true, "robust", [1, 2], pi/4', "k") == (0.1, True, "robust", [1, 2], "pi/4")
    assert values_of([1, 2.5], "k") == (1, 2.5)
    a = values_of("random(2, 3, 50)", "k", seed=1)
    assert a == values_of("random(2, 3, 50)", "k", seed=1)  # seeded: the same draws again
    assert a != values_of("random(2, 3, 50)", "other", seed=1)  # and another key draws others
    assert all(2 <= x < 3 for x in a) and len(set(a)) == 50
    b = values_of("lograndom(1e-3, 1, 200)", "k")
    assert all(1e-3 <= x < 1 for x in b) and min(b) < 1e-2 and max(b) > 1e-1  # log-uniform reaches both decades
    for bad in ("range(0, 1)", "logrange(0, 1, 3)", "range(0, 1, 2.5)", "range(0, x, 3)"):
        with pytest.raises(WorkbenchError):
            values_of(bad, "k")


def test_grid_and_zip_runs():
    resolved = resolve_problem(TINY)
    grid = runs_of(read_sweep(resolved, AXES), resolved)
    assert len(grid) == 9 and [r.index for r in grid] == list(range(9))
    assert grid[1].overrides == {"control.epsilon": 0.01, "control.plant.payload.mass": 2}  # first axis outermost
    assert len({r.id for r in grid}) == 9
    z = runs_of(read_sweep(resolved, AXES, mode="zip"), resolved)
    assert [tuple(r.overrides.values()) for r in z] == [(0.01, 0), (0.1, 2), (1, 4)]
    assert z[0].id == grid[0].id  # the same problem and overrides: the same run
    table = runs_of(read_sweep(resolved), resolved)  # the [sweep] table of the file: 2 x 2
    assert len(table) == 4
    with pytest.raises(WorkbenchError, match="one length"):
        read_sweep(resolved, ("control.epsilon=1,2", "control.K_P=1,2,3"), mode="zip")


def test_batches_last_at_least_100_ms_and_leave_no_worker_idle():
    from workbench.sweep import SweepSpec, batch_size

    spec = SweepSpec(axes=())
    assert batch_size(spec, [], left=1000, threads=2) == 1  # no run timed yet
    assert batch_size(spec, [0.01, 0.012, 0.5], left=1000, threads=2) == 9  # median 12 ms: 9 runs >= 100 ms
    assert batch_size(spec, [0.01] * 3, left=20, threads=2) == 5  # 20 runs left: 4 tasks for 2 workers
    assert batch_size(spec, [2.0], left=1000, threads=2) == 1  # a long run is a task
    assert batch_size(SweepSpec(axes=(), batch=3), [0.01], left=1000, threads=2) == 3  # [sweep] batch


def test_the_elapsed_time_ends_with_the_last_run():
    """Closing the cluster after the last row is no part of the sweep's elapsed time."""
    from workbench.sweep import Tally

    tally = Tally(3, started=10.0)
    tally.ended = 12.5
    assert tally.elapsed() == 2.5
    assert Tally(3, started=time.perf_counter() - 1.0).elapsed() >= 1.0  # still running: until now


def test_reading_a_run_samples_its_path_only_for_a_law_that_presses_on_a_plane(monkeypatch):
    """The control stage's read-time check needs the sampled path for a contact law on a
    plane alone: a free-space run's read (each run of a sweep reads one) does not sample it."""
    from workbench.ocp.planner import Path as PlanPath
    from workbench.solve import read

    sampled = []
    sample = PlanPath.sample
    monkeypatch.setattr(PlanPath, "sample", lambda self, *a, **k: sampled.append(1) or sample(self, *a, **k))
    read(resolve_problem(TINY))
    assert sampled == []
    read(ROOT / "workbench" / "problems" / "impedance-plane.toml")
    assert sampled  # impedance on a plane: checked against the path


def test_a_stage_runs_again_where_its_table_or_one_before_it_changes():
    """stage_key: a control key changes the control stage's inputs alone; a plan key both."""
    from workbench.solve import read, stage_key

    resolved = resolve_problem(TINY)
    keys = {
        name: {stage: stage_key(job, stage) for stage in job.specs}
        for name, job in (
            ("base", read(resolved)),
            ("same", read(resolved)),
            ("control", read(resolved, overrides={"control.epsilon": 0.3})),
            ("plan", read(resolved, overrides={"plan.points[1].angle": 0.2})),
        )
    }
    assert list(keys["base"]) == ["plan", "control"] and keys["same"] == keys["base"]
    assert keys["control"]["plan"] == keys["base"]["plan"] and keys["control"]["control"] != keys["base"]["control"]
    assert keys["plan"]["plan"] != keys["base"]["plan"] and keys["plan"]["control"] != keys["base"]["control"]


def test_metric_paths():
    summary = {"control": {"rms": 0.5, "tau": [1.0, 2.0], "name": "x"}}
    assert metric_value(summary, "control.rms") == 0.5
    assert metric_value(summary, "control.tau[1]") == 2.0
    for path, words in (("control.nope", "not in the summary"), ("control.tau", r"name one, like control.tau\[0\]")):
        with pytest.raises(WorkbenchError, match=words):
            metric_value(summary, path)


def _row(i, a, b, status="ok"):
    return {"index": i, "overrides": {"k": i}, "metrics": {"a": a, "b": b}, "status": status}


def test_best_runs_and_pareto_front_against_a_hand_made_table():
    rows = [
        _row(0, 3.0, 1.0),
        _row(1, 1.0, 3.0),
        _row(2, 2.0, 2.0),
        _row(3, 2.5, 2.5),  # dominated by run 2
        _row(4, 0.1, 0.1, status="failed"),  # failed runs are no candidates
        _row(5, 1.0, 3.5),  # dominated by run 1 (equal a, worse b)
        _row(6, float("nan"), 0.5, status="diverged"),
        _row(7, 1.0, 3.0),  # ties run 1: the lower index is kept
    ]
    best = best_runs(rows, ["a", "b"])
    assert (best["a"]["index"], best["a"]["value"]) == (1, 1.0)
    assert (best["b"]["index"], best["b"]["value"]) == (0, 1.0)
    assert best_runs(rows, ["a"], maximize=["a"])["a"]["index"] == 0
    assert [p["index"] for p in pareto_front(rows, ("a", "b"))] == [1, 2, 0]
    # maximising b: run 5 (b = 3.5) is best in b, run 1 next, and nothing else is undominated
    assert [p["index"] for p in pareto_front(rows, ("a", "b"), maximize=["b"])] == [5]


def test_a_torn_journal_line_is_skipped(tmp_path):
    good = {"id": "abc", "status": "ok", "metrics": {}, "index": 0}
    (tmp_path / JOURNAL).write_text(json.dumps(good) + "\n" + '{"id": "def", "sta')
    assert list(read_journal(tmp_path)) == ["abc"]


def test_an_unknown_key_fails_before_anything_runs(tmp_path):
    out = tmp_path / "s"
    with pytest.raises(WorkbenchError, match=r"control\.epsilonn: expected a known key") as info:
        sweep(TINY, out, sets=["control.epsilonn=1,2"], cluster="none")
    assert "\n" not in str(info.value)
    assert not out.exists()
    with pytest.raises(
        WorkbenchError, match=r"control.rho: expected a number > 0, got -1.*run 1: .*control.rho=-1"
    ):  # a value it refuses, too
        sweep(TINY, out, sets=["control.rho=1,-1"], cluster="none")
    assert not out.exists()


# --- end to end ----------------------------------------------------------------------------


def _plain(rows):
    """The rows without their times (what must be the same everywhere)."""
    return [{k: v for k, v in r.items() if k != "time_s"} for r in rows]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The tiny sweep run serially (BUILT: the loops its runs built, stepping's cache, and the
    plans they made)."""
    from workbench import sweep as sweep_module
    from workbench.ocp import stepping
    from workbench.stages.plan import PlanStage

    out = tmp_path_factory.mktemp("sweep") / "serial"
    plans, syncs = [], []
    run, fsync = PlanStage.run, os.fsync

    def counted_fsync(fd):
        syncs.append(os.readlink(f"/proc/self/fd/{fd}").endswith(JOURNAL))
        fsync(fd)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(os, "fsync", counted_fsync)
        m.setattr(sweep_module, "JOURNAL_SYNC_S", 1e9)  # so that no run is slow enough to sync twice
        m.setattr(stepping, "_LOOPS", {})
        m.setattr(sweep_module, "_STAGES", {})
        m.setattr(PlanStage, "run", lambda self, *a: plans.append(1) or run(self, *a))
        sweep(TINY, out, sets=AXES, cluster="none", plots=False, progress=lambda m: None)
        BUILT["loops"], BUILT["plans"] = len(stepping._LOOPS), len(plans)
        BUILT["kept"] = len(sweep_module._STAGES["results"].results)
        KEPT["results"] = sweep_module._STAGES["results"]
        BUILT["journal syncs"] = sum(syncs)
    return out


@pytest.mark.e2e
def test_a_sweeps_runs_share_one_loop_and_give_the_rows_of_solving_each_alone_with_its_numbers_folded_in(
    serial, monkeypatch
):
    """The 9 runs (3 epsilons x 3 payloads) built one loop and planned once; each row is what solving that
    run's problem alone gives with the loop of today's per-run build (the numbers folded in
    as constants), to 1e-12."""
    import functools

    import workbench.stages.runs as runs_module
    from workbench.solve import execute, read

    assert BUILT["loops"] == 1 and BUILT["plans"] == 1  # the plan too: the axes are the control table's
    assert BUILT["kept"] == 1  # the plan alone: the last stage's results feed no other
    monkeypatch.setattr(runs_module, "simulate", functools.partial(runs_module.simulate, parametric=False))
    resolved = resolve_problem(TINY)
    spec = read_sweep(resolved, AXES)
    rows = read_csv(serial / "sweep.csv")
    for run in runs_of(spec, resolved)[::4]:  # runs 0, 4, 8: every epsilon and every payload
        summary = execute(read(resolved, overrides=run.overrides)).summary
        for m in spec.metrics:
            alone, swept = metric_value(summary, m), float(rows[run.index][m])
            assert swept == pytest.approx(alone, rel=1e-12, abs=1e-300), (run.overrides, m)


def test_the_plan_sent_to_the_workers_is_the_first_runs_and_keyed_again_where_it_lands(serial, monkeypatch):
    """shared_stages: the plan of a control sweep's first run (its value that very object, its
    plots and series left out), none where a run read beforehand plans another path; install:
    under the keys of a read of its own, where a run of other control values finds it."""
    from workbench import sweep as sweep_module
    from workbench.solve import StageResults, read, stage_key

    resolved = resolve_problem(TINY)
    runs = runs_of(read_sweep(resolved, AXES), resolved)
    jobs = [read(resolved, overrides=r.overrides) for r in runs[::4]]
    shared = sweep_module.shared_stages(jobs[0], jobs, KEPT["results"], runs[0].overrides)
    plan = KEPT["results"].get(stage_key(jobs[0], "plan"))
    assert list(shared.results) == ["plan"] and shared.results["plan"].value is plan.value
    assert plan.plots and not shared.results["plan"].plots and not shared.results["plan"].series
    other = read(resolved, overrides={"plan.points[1].angle": 0.2})
    assert sweep_module.shared_stages(jobs[0], [*jobs, other], KEPT["results"], runs[0].overrides) is None
    monkeypatch.setattr(sweep_module, "_STAGES", {})
    reuse = StageResults()
    sweep_module.install(resolved, shared, reuse)
    assert reuse.get(stage_key(jobs[-1], "plan")) is shared.results["plan"]


def test_the_journal_is_synced_at_most_every_second_and_at_the_end(serial):
    """Synced with the first row, the last and at the end (no second went by: the fixture
    makes the interval endless), not once per row."""
    assert BUILT["journal syncs"] == 3
    assert len(read_journal(serial)) == 9


def test_sweep_parquet_holds_the_rows_of_sweep_csv(serial):
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(serial / "sweep.parquet").to_pylist()
    rows = read_csv(serial / "sweep.csv")
    assert len(table) == len(rows) == 9 and list(table[0]) == list(rows[0])  # the same columns, in order
    for got, want in zip(table, rows, strict=True):
        assert (got["index"], got["id"], got["status"], got["error"]) == (
            int(want["index"]),
            want["id"],
            want["status"],
            want["error"],
        )
        for key in (*AXES_KEYS, "control.rms_joint_error", "control.chattering"):
            assert got[key] == float(want[key])  # numbers as numbers, every bit
        assert got["time_s"] == pytest.approx(float(want["time_s"]), abs=5e-5)  # sweep.csv rounds to 0.1 ms


@pytest.mark.e2e
def test_serial_sweep_folder(serial):
    rows = read_csv(serial / "sweep.csv")
    assert [int(r["index"]) for r in rows] == list(range(9)) and {r["status"] for r in rows} == {"ok"}
    summary = json.loads((serial / "summary.json").read_text())
    info = summary["sweep"]
    assert (info["ok"], info["runs"], info["outcome"]) == (9, 9, "done")
    rms = [float(r["control.rms_joint_error"]) for r in rows]
    assert info["best"]["control.rms_joint_error"]["value"] == min(rms)
    schema = json.loads((serial / "sweep.schema.json").read_text())  # the columns in order, each described
    assert [c["name"] for c in schema["columns"]] == list(rows[0]) and "sweep.schema.json" in summary["files"]
    assert all(c["meaning"] != "(not described)" for c in schema["columns"])
    assert {c["name"]: c["unit"] for c in schema["columns"]}["time_s"] == "s"
    # a boundary layer wider than |z| (epsilon = 1) makes the unit-vector term linear: the torques
    # chatter over 100 times less than when it switches (epsilon = 0.01), whatever the payload
    chat = np.array([float(r["control.chattering"]) for r in rows]).reshape(3, 3)
    assert np.all(np.diff(chat, axis=0) <= 0) and np.all(chat[2] < chat[0] / 100)
    # a rerun has nothing left to do and leaves the rows as they were
    again = sweep(TINY, serial, sets=AXES, cluster="none", plots=False, progress=lambda m: None)
    assert again["sweep"]["where"].startswith("nothing")
    assert _plain(read_csv(serial / "sweep.csv")) == _plain(rows)


@pytest.mark.e2e
def test_a_failing_run_is_a_row(tmp_path):
    """On the default engine, a LocalCluster (of one process here): the failure comes back as a row."""
    out = tmp_path / "f"
    messages = []
    sets = ["control.epsilon=0.1", "control.plant.payload.mass=0,300"]
    summary = sweep(TINY, out, sets=sets, metrics=["control.rms_joint_error"], workers=1, progress=messages.append)
    assert summary["sweep"]["where"] == "a local cluster of 1 process"
    assert any(m.startswith("dashboard: http://127.0.0.1:") for m in messages)
    rows = read_csv(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "beyond its torque limit 150" in rows[1]["error"] and rows[1]["control.rms_joint_error"] == ""
    assert summary["sweep"]["failed"] == 1 and summary["sweep"]["best"]["control.rms_joint_error"]["index"] == 0
    assert {"sweep-metrics.png", "sweep.csv", "summary.json"} <= set(os.listdir(out))
    from workbench.report import write as report

    page = report(out).read_text()
    assert "id='sweep'" in page and 'src="sweep-metrics.png"' in page and "beyond its torque limit" in page


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    """A Dask scheduler and two single-threaded workers (no nanny: a killed worker stays dead)."""
    port = _free_port()
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    log = open(tmp_path / "dask.log", "w")  # noqa: SIM115
    procs = [
        subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=log,
            stderr=log,
            env=env,
        )
    ]
    address = f"tcp://127.0.0.1:{port}"
    for _ in range(2):
        procs.append(
            subprocess.Popen(
                [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                stdout=log,
                stderr=log,
                env=env,
                cwd=ROOT,
            )
        )
    from distributed import Client

    with Client(address, timeout=20) as client:
        client.wait_for_workers(2, timeout=30)
    yield address, procs[1:]
    for p in procs:
        p.kill()
        p.wait()
    log.close()


@pytest.mark.e2e
def test_remote_cluster_rows_match_serial_and_a_killed_worker_loses_nothing(cluster, serial, tmp_path):
    address, workers = cluster
    from workbench.sweep import connect

    engine = connect(address)  # each worker imported what a run needs as the engine started
    try:
        assert set(engine.client.run(lambda: "scipy.optimize" in sys.modules).values()) == {True}
    finally:
        engine.close()
    out = tmp_path / "remote"
    sweep(TINY, out, sets=AXES, cluster=address, plots=False, progress=lambda m: None)
    assert _plain(read_csv(out / "sweep.csv")) == _plain(read_csv(serial / "sweep.csv"))  # every digit
    from distributed import Client

    with Client(address, timeout=20) as client:  # the workers planned nothing: the plan they kept came without plots
        kept = client.run(
            lambda: [len(r.plots) for r in sys.modules["workbench.sweep"]._STAGES["results"].results.values()]
        )
    assert list(kept.values()) == [[0], [0]]
    from workbench.tune import tune

    keys = ("control.epsilon=logrange(0.01, 10)",)
    info = tune(
        TINY, tmp_path / "tune", keys, ["control.rms_joint_error"], trials=2, cluster=address, progress=lambda m: None
    )
    assert info["tune"]["complete"] == 2 and info["tune"]["where"].startswith("the Dask scheduler at tcp://127.0.0.1:")

    killed = tmp_path / "killed"

    def kill_when_started():
        for _ in range(600):
            if (killed / JOURNAL).is_file() and (killed / JOURNAL).read_text().count("\n") >= 2:  # a worker's row
                break
            time.sleep(0.01)
        workers[0].send_signal(signal.SIGKILL)

    watcher = threading.Thread(target=kill_when_started)
    watcher.start()
    summary = sweep(TINY, killed, sets=AXES, cluster=address, plots=False, progress=lambda m: None)
    watcher.join()
    assert workers[0].poll() is not None  # the worker died while the sweep ran
    assert summary["sweep"]["ok"] == 9
    assert _plain(read_csv(killed / "sweep.csv")) == _plain(read_csv(serial / "sweep.csv"))


@pytest.mark.e2e
def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(tmp_path):
    """DASK_SCHEDULER_ADDRESS names the scheduler (as for Dask's Client()), and nothing answers there:
    the command gives up after its connect timeout (the subprocess's 60 s bound catches a hang)."""
    p = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "sweep", str(TINY), "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(
            os.environ,
            DASK_SCHEDULER_ADDRESS=f"tcp://127.0.0.1:{_free_port()}",
            DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="1s",  # Dask's connect timeout, where below 4 s
        ),
    )
    assert p.returncode == 2
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "no Dask scheduler answered within 1 s" in lines[0], p.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.e2e
def test_interrupted_sweep_keeps_its_rows_and_resumes(serial, tmp_path):
    out = tmp_path / "int"
    cmd = [sys.executable, "-m", "workbench.cli", "sweep", str(TINY), "--out", str(out), "--cluster", "none"]
    cmd += [f"--set={a}" for a in AXES] + ["--no-plots"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(3000):
        if (out / JOURNAL).is_file() and (out / JOURNAL).read_text().count("\n") >= 2:
            break
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    kept = read_csv(out / "sweep.csv")
    assert 2 <= len(kept) < 9
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sweep"]["outcome"] == "interrupted" and summary["sweep"]["rows"] == len(kept)
    messages = []
    sweep(TINY, out, sets=AXES, cluster="none", plots=False, progress=messages.append)
    assert f"resuming: {len(kept)} of 9 runs already in {out}" in messages
    assert _plain(read_csv(out / "sweep.csv")) == _plain(read_csv(serial / "sweep.csv"))
    lines = (out / JOURNAL).read_text().splitlines()
    assert len(lines) == 9  # the runs done before the interrupt were not run again
    shutil.rmtree(out)


def test_shipped_sweeps_read(tmp_path):
    """Every shipped sweep's runs are read (axes, keys, metrics) without running one."""
    from workbench.solve import read
    from workbench.sweep import validation_runs

    shipped = sorted((ROOT / "workbench" / "problems").glob("sweep-*.toml"))
    assert shipped
    for path in shipped:
        resolved = resolve_problem(path)
        spec = read_sweep(resolved)
        runs = runs_of(spec, resolved)
        for run in validation_runs(spec, runs)[:2]:
            read(resolved, overrides=run.overrides)
        assert math.prod(len(a.values) for a in spec.axes) == len(runs) or spec.mode == "zip"


def test_local_workers_keep_glibc_s_dynamic_malloc_threshold_and_one_blas_thread():
    """Dask's default worker environment sets MALLOC_TRIM_THRESHOLD_ (it turns off glibc's
    dynamic mmap threshold: runs 8 % slower); the local cluster's drops it, keeps the rest."""
    import dask
    import distributed  # noqa: F401  (its defaults join dask's configuration when it is imported)

    from workbench.sweep import worker_environ

    default = dask.config.get("distributed.nanny.pre-spawn-environ")
    assert "MALLOC_TRIM_THRESHOLD_" in default  # what Dask does, and why this exists
    env = worker_environ()
    assert "MALLOC_TRIM_THRESHOLD_" not in env and env["OPENBLAS_NUM_THREADS"] == default["OPENBLAS_NUM_THREADS"] == 1
    assert {k: v for k, v in default.items() if k != "MALLOC_TRIM_THRESHOLD_"} == env
