"""workbench tune: domains and constraints, the best problem file read back by tomllib, and
end to end a short study that resumes and whose best.toml solves to the trial's own value."""

from __future__ import annotations

import json
import tomllib

import pytest

from tests.helpers import ROOT
from workbench.errors import WorkbenchError
from workbench.problem import problem_file, resolve_problem
from workbench.tune import best_problem, constraint_of, domain_of, read_tune, tune

TINY = ROOT / "tests" / "data" / "sweep-tiny.toml"
KEYS = ("control.epsilon=logrange(0.01, 10)", "control.K_P=logrange(500, 5000)")


def test_domains_and_constraints():
    d = domain_of("logrange(0.01, 10)", "k")
    assert (d.low, d.high, d.log, d.integer) == (0.01, 10.0, True, False)
    assert domain_of("range(1, 8)", "k").integer and not domain_of("range(1, 8.5)", "k").integer
    assert domain_of(["robust", "inverse_dynamics"], "k").choices == ("robust", "inverse_dynamics")
    c = constraint_of("control.chattering <= 2e3")
    assert (c.metric, c.op, c.bound, c.violation(1500.0), c.violation(2500.0)) == (
        "control.chattering",
        "<=",
        2000.0,
        -500.0,
        500.0,
    )
    assert constraint_of("control.x >= 1").violation(3.0) == -2.0
    for bad in ("range(2, 1)", "logrange(0, 1)", "range(1)"):
        with pytest.raises(WorkbenchError):
            domain_of(bad, "k")
    with pytest.raises(WorkbenchError, match="METRIC <= BOUND"):
        constraint_of("control.x < 1")
    with pytest.raises(WorkbenchError, match="one or two objectives"):
        read_tune(resolve_problem(TINY), KEYS)


def test_the_best_problem_reads_back_as_the_problem_with_its_overrides():
    resolved = resolve_problem(ROOT / "workbench" / "problems" / "robust-eps-small.toml")
    overrides = {"control.epsilon": 0.123456789012345, "control.plant.payload.mass": 2}
    text = best_problem(resolved, overrides, "a header\nof two lines")
    expected = {n: t.data for n, t in problem_file(resolved, overrides).tables.items()}
    assert tomllib.loads(text) == expected  # every table, the included plan's points too, every digit
    assert text.startswith("# a header\n# of two lines\n")


@pytest.mark.e2e
def test_a_short_study_resumes_and_its_best_problem_solves_to_its_value(tmp_path):
    from workbench.solve import execute, read

    out = tmp_path / "t"
    args = dict(
        sets=KEYS, minimize=["control.rms_joint_error"], constraints=["control.chattering <= 2000"], cluster="none"
    )
    first = tune(TINY, out, trials=3, progress=lambda m: None, **args)["tune"]
    assert first["trials"] == 3
    messages = []
    info = tune(TINY, out, trials=5, progress=messages.append, **args)["tune"]
    assert "resuming: 3 of 5 trials already in " + str(out) in messages and info["trials"] == 5
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 6
    schema = json.loads((out / "trials.schema.json").read_text())
    assert ",".join(c["name"] for c in schema["columns"]) == rows[0]
    assert all(c["meaning"] != "(not described)" for c in schema["columns"])
    feasible = [json.loads(r.split(",")[5].lower()) for r in rows[1:]]
    assert info["feasible"] == sum(feasible)
    best = info["best"][0]
    result = execute(read(out / "best.toml"))
    assert result.summary["control"]["rms_joint_error"] == pytest.approx(
        best["values"]["control.rms_joint_error"], rel=1e-12
    )
    assert result.summary["control"]["chattering"] <= 2000


def test_shipped_tunes_read():
    """Every shipped tune's keys and objectives are read, and its problem with the domains' corners."""
    from workbench.solve import read

    shipped = sorted((ROOT / "workbench" / "problems").glob("tune-*.toml"))
    assert shipped
    for path in shipped:
        resolved = resolve_problem(path)
        spec = read_tune(resolved)
        assert spec.objectives and spec.domains
        read(resolved, overrides={d.key: d.high for d in spec.domains})


def test_the_front_of_two_objectives_against_a_hand_made_table():
    from types import SimpleNamespace

    from workbench.tune import pareto_trials

    trials = [SimpleNamespace(number=i, values=v) for i, v in enumerate([(1, 5), (2, 2), (3, 3), (5, 1), (2, 4)])]
    assert sorted(t.number for t in pareto_trials(trials, ("minimize", "minimize"))) == [0, 1, 3]  # 2 and 4 beaten by 1
    assert sorted(t.number for t in pareto_trials(trials, ("minimize", "maximize"))) == [0]  # (1, 5) beats every other
