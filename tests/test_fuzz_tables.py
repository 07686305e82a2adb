"""Fuzzing the shipped problems' control, IK, potentials and compare tables (issue 21): a
mutant (tests/mutants.py: a value of another type or an extreme number, a key removed or
unknown, a broken [[*.compare]] list, a bad goal CSV) is read, or run for a short time,
and either succeeds or gives one WorkbenchError line naming a key; never another
exception, nor a warning. The suite draws a few mutants; tests/fuzz_campaign.py draws
20,000 (the counts are in the README)."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tests.mutants import BAD_CSV, Draws, goal_csv, mutant, outcome, write_mutant

FAST = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def check(folder, data, csv, run: bool = False) -> None:
    got = outcome(write_mutant(folder, data, csv), run)
    assert got.kind != "crash", f"{got.cls}: {got.detail}"
    event(got.kind if got.kind == "solved" else "refused: " + got.detail.split(": ")[1])


@FAST
@given(data=st.data())
def test_mutants_of_the_shipped_tables_are_read_or_refused_with_a_keyed_line(data, tmp_path_factory):
    problem, csv, what = mutant(Draws(data))
    event(what.split()[0])
    check(tmp_path_factory.mktemp("fuzz"), problem, csv)


@pytest.mark.e2e
@settings(FAST, max_examples=6)
@given(data=st.data())
def test_mutants_of_the_shipped_tables_run_briefly_or_are_refused(data, tmp_path_factory):
    """Run for 0.3 s (the short plan, potentials of at most 0.3 s)."""
    problem, csv, _ = mutant(Draws(data), run=True)
    check(tmp_path_factory.mktemp("fuzz"), problem, csv, run=True)


@pytest.mark.parametrize("kind", BAD_CSV)
def test_each_kind_of_bad_goal_csv_is_read_or_refused_with_the_goal_csv_key(kind, tmp_path):
    """potentials-dls's goal moved along a CSV of one defect (drawn by a seeded chooser)."""
    import random
    import tomllib

    from tests.helpers import PROBLEMS

    problem = tomllib.loads((PROBLEMS / "potentials-dls.toml").read_text())
    problem["potentials"]["goal_csv"] = "goal.csv"
    csv, _ = goal_csv(random.Random(0), (kind,))
    got = outcome(write_mutant(tmp_path, problem, csv))
    assert got.kind != "crash", f"{got.cls}: {got.detail}"
    if got.kind == "refused":  # bad bytes are the CSV's fault: the key is goal_csv, and no byte is quoted
        assert "potentials.goal_csv" in got.detail, got.detail
        assert "\x00" not in got.detail and "\\x00" not in got.detail
    else:  # what CSV writers make (a BOM, CRLF, spaces or quotes about names), and what is long or late
        assert kind in ("bom", "crlf", "names", "rows100k", "late"), got


@pytest.mark.e2e
def test_a_potentials_run_that_runs_away_is_keyed_by_its_potentials_table(tmp_path):
    """The class the mutants found: a potentials run's IK loop diverging (a point mass of
    1e-300 kg) was keyed "ik", a table the problem does not have."""
    import tomllib

    from tests.helpers import PROBLEMS
    from workbench.errors import SolverError
    from workbench.solve import execute, read

    problem = tomllib.loads((PROBLEMS / "potentials-dls.toml").read_text())
    problem["potentials"].update(mass=1e-300, duration=0.3)
    job = read(write_mutant(tmp_path, problem, None))
    with pytest.raises(SolverError, match="diverged") as caught:
        execute(job)
    assert caught.value.key == "potentials" and ": potentials: solver failed" in str(caught.value)
