"""Every shipped problem solves and returns the summary it wrote; the wheel ships the problems,
the data they name and the URDFs (package data, for a non-editable install)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from tests.helpers import PROBLEMS

pytestmark = pytest.mark.e2e  # every test here runs the command or a whole solve

# a sweep's or a tune's file solves as the problem it sweeps (tested there): its runs are test_sweep's
SHIPPED = sorted(p.name for p in PROBLEMS.glob("*.toml") if not p.name.startswith(("sweep-", "tune-")))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_problem_solves_and_its_summary_is_the_file(name, shipped):
    """Each problem file solves; the returned summary is summary.json, files and timings included."""
    out, summary = shipped(name[: -len(".toml")])
    assert json.loads((out / "summary.json").read_text()) == summary
    assert summary["files"] == sorted(p.name for p in out.iterdir())
    assert set(summary["timings_s"]) >= {"write", "total"} and summary["timings_s"]["total"] > 0
    assert (out / "plan.csv").exists() or "plan" not in summary


def test_the_wheel_ships_the_problems_and_the_urdfs(tmp_path):
    """After a non-editable install, `workbench list` and `from =` need the problems as package data."""
    import zipfile

    from tests.helpers import ROOT

    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("workbench-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"workbench/problems/{p.name}" for p in PROBLEMS.glob("*.toml")}
    assert shipped <= names and "workbench/robots/planar3r.urdf" in names and len(shipped) >= 13
    csv = {f"workbench/problems/{p.name}" for p in PROBLEMS.glob("*.csv")}
    assert csv and csv <= names  # the goal series and identification data that problems name


MEASURED = re.compile(
    r"^# measured: (?P<key>[\w.\[\]]+) = (?P<value>[-+0-9.e]+) ± (?P<tol>[0-9.e+-]+)( (?P<pct>%))?\s*$"
)


def measured_lines(path) -> list[tuple[str, float, float, bool]]:
    """The header's ``# measured: KEY = VALUE ± TOL [%]`` lines: what a run of the file gives."""
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("# measured:"):
            m = MEASURED.match(line)
            assert m, f"{path.name}: a measured line reads '# measured: KEY = VALUE ± TOL [%]', got {line!r}"
            out.append((m["key"], float(m["value"]), float(m["tol"]), bool(m["pct"])))
    return out


WITH_MEASURED = [name for name in SHIPPED if measured_lines(PROBLEMS / name)]


@pytest.mark.parametrize("name", WITH_MEASURED)
def test_the_numbers_a_header_says_it_measured_are_what_the_run_gives(name, shipped):
    """Each ``# measured:`` line of a header against the summary of a fresh solve of the file."""
    from workbench.sweep import metric_value

    _, summary = shipped(name[: -len(".toml")])
    for key, value, tol, percent in measured_lines(PROBLEMS / name):
        got = metric_value(summary, key)
        bound = tol * abs(value) / 100 if percent else tol
        assert abs(got - value) <= bound, (
            f"{name}: {key} = {got:.6g}, the header says {value:g} ± {tol:g}{' %' if percent else ''}"
        )


def test_headers_say_what_they_measured():
    assert len(WITH_MEASURED) >= 8


@pytest.mark.parametrize("name", SHIPPED[::-1])  # the other end of the list: no xdist worker waits on another's solve
def test_every_csv_has_a_schema_that_describes_each_of_its_columns(name, shipped):
    """Beside each CSV of a result its NAME.schema.json: the header's names in order, each
    with a unit and a meaning (none left undescribed); joint units by the joint's kind (the
    SCARA's d3 in m, m/s, N) and desired quantities named _ref."""
    import csv

    out, summary = shipped(name[: -len(".toml")])
    kinds = summary["robot"]["joint_kinds"]
    for path in sorted(out.glob("*.csv")):
        schema = json.loads((out / (path.stem + ".schema.json")).read_text())
        with path.open() as fh:
            header = next(csv.reader(fh))
        assert schema["file"] == path.name and [c["name"] for c in schema["columns"]] == header
        for column in schema["columns"]:
            assert column["meaning"] != "(not described)" and "unit" in column, (path.name, column)
            m = re.fullmatch(r"(q|dq|tau|q_ref)(\d+)", column["name"])
            if m:
                prismatic = kinds[int(m[2]) - 1] == "prismatic"
                unit = {"q": "m", "q_ref": "m", "dq": "m/s", "tau": "N"} if prismatic else {}
                assert column["unit"] == unit.get(m[1], column["unit"]), column
                assert ("reference" in column["meaning"]) == m[1].endswith("_ref")
        assert not {"qd1", "xd", "fdx"} & set(header)
