"""The command: list, --version and --help, a shipped problem by name, the manipulability
problem end to end, and one clear line for each bad input (the file, its tables, the plan,
an NLP without a solution), with no traceback."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tests.helpers import PROBLEMS, cases
from workbench import __version__
from workbench.cli import main


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


GOOD = """
[robot]
model = "scara"
[manipulability]
positions = [[0.7, 0.1, 0.5]]
"""
BAD = {
    "invalid-toml": ("[manipulability\npositions = 1", "expected valid TOML"),
    "unknown-table": (GOOD + "\n[plann]\nx = 1\n", "plann: expected a known table"),
    "unknown-key": (
        GOOD.replace("[manipulability]", "[manipulability]\nelbo = 'up'"),
        "manipulability.elbo: expected a known key (did you mean 'elbow'?)",
    ),
    "wrong-type": (
        GOOD.replace("[[0.7, 0.1, 0.5]]", "[[0.7, 0.1]]"),
        "manipulability.positions[0]: expected a list of 3 numbers",
    ),
    "unsafe-expression": (
        GOOD.replace("0.7,", "\"__import__('os')\","),
        "manipulability.positions[0][0]: expected a call of one of",
    ),
    "bad-expression": (
        GOOD.replace("0.7,", '"0.7 +",'),
        "manipulability.positions[0][0]: expected an arithmetic expression",
    ),
    "division-by-zero": (
        GOOD.replace("0.7,", '"1/0",'),
        "manipulability.positions[0][0]: expected an expression without division by zero",
    ),
    "out-of-reach": (
        GOOD.replace("0.7,", "1.5,"),
        "manipulability.positions[0]: [1.5, 0.1, 0.5] is out of reach: horizontal distance 1.503 m",
    ),
    "missing-urdf": (GOOD.replace('"scara"', '"nowhere.urdf"'), "robot.model: expected an existing URDF file"),
    "bad-choice": (
        GOOD.replace("[manipulability]", "[manipulability]\ntasks = ['planar', 'roll']"),
        "manipulability.tasks[1]: expected one of",
    ),
    "no-stage": ("[robot]\nmodel = 'scara'\n", "expected at least one stage table"),
    "bad-include": (
        GOOD.replace("[robot]", "[robot]\nfrom = 'missing.toml'"),
        "robot.from: expected an existing problem file",
    ),
}
STAIRWAY = (PROBLEMS / "stairway.toml").read_text()
PLAN_BAD = {
    "non-increasing-time": (
        ("t = 5\n", "t = 0\n"),
        "plan.points[1] (point 2): time 0 s must be later than the previous point's 0 s",
    ),
    "radius-too-small": (
        ("radius = 0.08", "radius = 0.05"),
        "plan.segments[3] (segment 4): radius 0.05 m cannot join points 4 and 5",
    ),
    "plane-off-points": (
        ("plane = [0, 1, 0]", "plane = [0, 0, 1]"),
        "plan.segments[3] (segment 4): the plane with normal [0.0, 0.0, 1.0] through point 4 does not contain point 5",
    ),
    "advance-out-of-range": (
        ("advance = 20", "advance = 120"),
        "plan.points[8] (point 9): advance must lie in [0, 100] %",
    ),
    "point-out-of-reach": (
        ('position = ["7/10", 0, "1/2"]', 'position = ["17/10", 0, "1/2"]'),
        "plan.points[2] (point 3): [1.7, 0, 0.5] is out of reach",
    ),
    # (m_l3 + m_l4 + m_m4) g = 4 kg * 9.81 m/s^2 = 39.24 N
    "no-timing-meets-limits": (
        ("[plan.time_optimal]", "[plan.limits]\ntau_max = [120, 60, 10, 10]\n\n[plan.time_optimal]"),
        "plan.limits.tau_max: joint d3 needs 39.24 to hold point 1 against gravity, more than its limit 10",
    ),
    "unknown-point-key": (
        ('type = "via"\nadvance = 30\nangle = "pi/6"', 'type = "via"\nadvanse = 30\nangle = "pi/6"'),
        "plan.points[3].advanse: expected a known key",
    ),
    "bad-radius-type": (
        ("radius = 0.18", 'radius = "r"'),
        "plan.segments[7].radius: expected only the constants pi and e",
    ),
    "unknown-segment-kind": (
        ('kind = "line"', 'kind = "bezier"'),
        "plan.segments[2].kind: expected one of 'line', 'circle', 'spline'",
    ),
}


@pytest.mark.e2e
def test_manipulability_problem_writes_summary_csv_and_plots(tmp_path, capsys):
    out = tmp_path / "m"
    rc, _, err = run(["solve", PROBLEMS / "manipulability.toml", "--out", out], capsys)
    assert rc == 0, err
    assert {p.name for p in out.iterdir()} == {
        "summary.json",
        "problem.toml",
        "manipulability.csv",
        "manipulability.schema.json",
        "ellipsoids_3d.png",
        "ellipsoids_top.png",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"problem", "robot", "manipulability", "timings_s", "versions", "files"}
    points = summary["manipulability"]["points"]
    assert len(points) == 7
    # the first point is the outstretched arm, the last the retracted one: singular, force axis infinite (null)
    for k in (0, 6):
        assert points[k]["planar"]["singular"] and points[k]["planar"]["force"]["semi_axes"][-1] is None
    for p in points[1:6]:
        assert not p["planar"]["singular"]
        q = np.array(p["q"])
        assert p["planar"]["w"] == pytest.approx(0.25 * abs(np.sin(q[1])), rel=1e-9)
    csv = np.loadtxt(out / "manipulability.csv", delimiter=",", skiprows=1)
    assert csv.shape == (21, 9)
    assert (out / "ellipsoids_3d.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # an existing result is not overwritten without --force
    rc, _, err = run(["solve", PROBLEMS / "manipulability.toml", "--out", out], capsys)
    assert rc == 2 and "--force" in err
    rc, _, _ = run(["solve", PROBLEMS / "manipulability.toml", "--out", out, "--force"], capsys)
    assert rc == 0 and (out / "summary.json").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folders left


def test_list_and_version(capsys):
    from workbench.cli import KINDS

    rc, out, _ = run(["list"], capsys)
    lines = out.splitlines()
    assert rc == 0 and str(PROBLEMS) in lines[0]
    headings = [line[:-1] for line in lines[1:] if line and not line.startswith(" ")]
    assert headings == [k for k in KINDS if k in headings] and len(headings) >= 8  # grouped, in the report's order
    under, kind = {}, None
    for line in lines[1:]:
        if line and not line.startswith(" "):
            kind = line[:-1]
        elif line:
            under[line.split()[0]] = kind
    assert sorted(under) == sorted(p.stem for p in PROBLEMS.glob("*.toml"))  # each file once
    expected = {
        "manipulability": "manipulability",
        "stairway": "planning",
        "clik-inverse": "inverse kinematics",
        "ct-joint": "control",
        "impedance-plane": "interaction control",
        "force-drift": "interaction control",
        "mpc-torque-limits": "horizon MPC",
        "identify-scara": "identification",
        "potentials-chase": "potentials",
        "sweep-adaptive": "sweeps and tuning",
        "tune-ct-ur5": "sweeps and tuning",
    }
    assert {name: under[name] for name in expected} == expected
    assert any(line.split()[0] == "manipulability" and "Fig. 2" in line for line in lines[1:] if line.startswith(" "))
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and __version__ in capsys.readouterr().out


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_gives_one_line_exit_2_and_no_output(case, tmp_path, capsys):
    text, message = BAD[case]
    path = tmp_path / "p.toml"
    path.write_text(textwrap.dedent(text))
    out = tmp_path / "out"
    rc, _, err = run(["solve", path, "--out", out], capsys)
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2
    assert len(lines) == 1 and message in lines[0], err
    assert lines[0].startswith(f"workbench: error: {path}: ")
    assert not out.exists()


def test_missing_problem_file(tmp_path, capsys):
    rc, _, err = run(["solve", tmp_path / "none.toml", "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "expected an existing problem file" in err and err.count("\n") == 1


@pytest.mark.e2e
def test_table_inclusion_takes_keys_from_another_file(tmp_path, capsys):
    (tmp_path / "base.toml").write_text(GOOD)
    (tmp_path / "p.toml").write_text(
        "[robot]\nfrom = 'base.toml'\n[manipulability]\nfrom = 'base.toml'\ntasks = ['planar']\n"
    )
    rc, _, err = run(["solve", tmp_path / "p.toml", "--out", tmp_path / "o"], capsys)
    assert rc == 0, err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["manipulability"]["tasks"] == ["planar"]
    assert summary["manipulability"]["points"][0]["ee_position"] == pytest.approx([0.7, 0.1, 0.5], abs=1e-12)


@pytest.mark.e2e
def test_console_script_prints_no_traceback(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(GOOD.replace("0.7,", "1.5,"))
    proc = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "solve", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.strip().count("\n") == 0


@pytest.mark.parametrize("case", cases(PLAN_BAD, e2e=("no-timing-meets-limits",)))
def test_bad_plan_input_names_the_point_or_segment(case, tmp_path, capsys):
    (old, new), message = PLAN_BAD[case]
    assert old in STAIRWAY
    path = tmp_path / "stairway.toml"
    path.write_text(STAIRWAY.replace(old, new, 1).replace("enabled = true", "enabled = false"))
    out = tmp_path / "out"
    rc, _, err = run(["solve", path, "--out", out], capsys)
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert str(path) in lines[0]
    assert not out.exists()


@pytest.mark.e2e
def test_limits_no_trapezoid_timing_can_meet_fail_the_nlp(tmp_path, capsys):
    """Accelerations so small that the gravity-free motion still needs more time than the
    bounds on the durations allow (20 x the nominal ones): the NLP is infeasible."""
    path = tmp_path / "stairway.toml"
    path.write_text(
        STAIRWAY.replace(
            "[plan.time_optimal]",
            "[plan.limits]\nddq_max = [1e-6, 1e-6, 1e-6, 1e-6]\n\n[plan.time_optimal]\nmax_iter = 30",
        ).replace("samples_per_phase = 12", "samples_per_phase = 2")
    )
    rc, _, err = run(["solve", path, "--out", tmp_path / "out"], capsys)
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and "plan.time_optimal: solver failed" in lines[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
@pytest.mark.skipif(shutil.which("head") is None, reason="no head(1) to close the pipe early")
def test_a_closed_pipe_is_no_traceback():
    proc = subprocess.run(
        f"{sys.executable} -m workbench.cli list | head -1", shell=True, capture_output=True, text=True, check=False
    )
    assert proc.stdout.startswith("shipped problems") and "Traceback" not in proc.stderr


def test_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":class:" not in out and "TOML" in out


def test_versions_name_each_package_once():
    from workbench.results import versions

    v = versions()
    assert v["workbench"] == __version__ and {"scipy", "casadi", "pin", "proxsuite"} <= set(v)


@pytest.mark.e2e
def test_a_shipped_problem_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run(["solve", "manipulability", "--no-plots"], capsys)
    assert rc == 0, err
    assert (tmp_path / "results" / "manipulability" / "summary.json").exists()
    assert not (tmp_path / "results" / "manipulability" / "ellipsoids_3d.png").exists()


def test_a_misspelled_shipped_name_gets_the_closest_and_from_names_a_shipped_problem_anywhere(tmp_path, capsys):
    """`workbench solve ct-jiont`: one line naming ct-joint and `workbench list`; a problem
    in a user's own folder takes a table `from = "impedance-plane.toml"` (a shipped file's
    name) and gives the shipped problem's plan; a name that is neither stays refused."""
    rc, _, err = run(["solve", "ct-jiont", "--out", tmp_path / "x"], capsys)
    assert rc == 2 and err.strip().splitlines() == [
        "workbench: error: ct-jiont: no such problem file, nor a shipped problem; did you mean ct-joint?"
        " (workbench list shows the shipped ones)"
    ]
    assert not (tmp_path / "x").exists()
    from workbench.problem import read_problem_file

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "p.toml").write_text('[robot]\nmodel = "scara"\n[plan]\nfrom = "impedance-plane"\n')
    theirs = read_problem_file(PROBLEMS / "impedance-plane.toml").tables["plan"].data
    assert read_problem_file(mine / "p.toml").tables["plan"].data == theirs
    (mine / "q.toml").write_text('[robot]\nmodel = "scara"\n[plan]\nfrom = "impedance-plain.toml"\n')
    rc, _, err = run(["solve", mine / "q.toml", "--out", tmp_path / "y"], capsys)
    assert rc == 2 and "plan.from: expected an existing problem file" in err


def test_the_closest_shipped_names_are_offered_and_none_when_nothing_is_close():
    from workbench.cli import unknown_problem

    text = unknown_problem("robust-eps")  # the three closest, best first, joined by "or"
    assert "did you mean robust-eps-small or robust-eps-large or sweep-robust-epsilon?" in text
    assert (
        unknown_problem("zzzz")
        == "zzzz: no such problem file, nor a shipped problem (workbench list shows the shipped ones)"
    )
    many = unknown_problem("potentials-slalom")  # four close names: the three closest
    assert many.count(" or ") == 2


@pytest.mark.e2e
def test_several_problems_in_one_run_plan_once_and_write_what_each_alone_writes(shipped, tmp_path, capsys, monkeypatch):
    """Two problems whose plan is impedance-plane.toml's, in one process (one core): the
    second takes the first's plan (its progress says so) and copies its plots, and each
    folder holds the bytes solving it alone writes (impedance-plane's plan figures drawn
    afresh by the shared solve)."""
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    alone, summary = shipped("impedance-plane", plots=True)
    rc, _, err = run(["solve", "force-inner-velocity", "impedance-plane", "--out", tmp_path / "r"], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["force-inner-velocity", "impedance-plane"]
    both = tmp_path / "r" / "impedance-plane"
    assert "impedance-plane: plan: the result of an earlier run from the same inputs" in err
    assert "force-inner-velocity: plan: running" in err
    mine = json.loads((both / "summary.json").read_text())

    def untimed(metrics: dict) -> dict:
        return {k: v for k, v in metrics.items() if k not in ("step_us", "solve_s")}

    assert mine["files"] == summary["files"] and untimed(mine["control"]) == untimed(summary["control"])
    plan_plots = [name for name in summary["files"] if name.endswith(".png") and not name.startswith("control")]
    assert plan_plots and all((both / n).read_bytes() == (alone / n).read_bytes() for n in plan_plots)
    for name in ("plan.csv", "sim.csv"):
        assert (both / name).read_bytes() == (alone / name).read_bytes()


@pytest.mark.parametrize(
    ("second", "expected"),
    [
        ("[plan\n", "expected valid TOML"),  # the second file is bad: the first is not solved either
        (None, "two of the problems would write this folder"),
    ],
)
def test_several_problems_are_all_read_before_any_runs(second, expected, tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "m.toml").write_text(GOOD)
    (tmp_path / "b").mkdir()
    other = tmp_path / "b" / ("m.toml" if second is None else "n.toml")  # m: the same folder under r
    other.write_text(GOOD if second is None else second)
    rc, out, err = run(["solve", tmp_path / "a" / "m.toml", other, "--out", tmp_path / "r"], capsys)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and expected in lines[0] and "Traceback" not in err
    assert not (tmp_path / "r").exists()


@pytest.mark.e2e
def test_several_problems_share_the_cores_and_a_failure_in_either_process_is_one_line(shipped, tmp_path, capsys):
    """On two cores the problems are shared with a forked process: every folder holds what
    solving its problem alone writes; a problem that fails as it runs (a CLIK past its joint
    rates) ends the command with its one line, whichever process ran it."""
    assert (os.cpu_count() or 1) >= 2 or pytest.skip("one core: no second process")
    names = ["force-inner-velocity", "impedance-plane", "manipulability"]
    rc, _, err = run(["solve", *names, "--out", tmp_path / "r", "--no-plots"], capsys)
    assert rc == 0, err
    for name in names:
        alone, _ = shipped(name)
        csv = sorted(p.name for p in alone.glob("*.csv"))
        assert csv and all((tmp_path / "r" / name / c).read_bytes() == (alone / c).read_bytes() for c in csv)
        assert f"{name}: wrote {tmp_path / 'r' / name} in " in err
    bad = tmp_path / "bad.toml"
    text = (
        (PROBLEMS / "clik-inverse.toml")
        .read_text()
        .replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    )
    bad.write_text(text.split("[[ik.compare]]")[0].replace("K = 50.0", "K = 1990.0"))
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    for order in ([good, bad], [bad, good]):
        rc, _, err = run(["solve", *order, "--out", tmp_path / "s", "--no-plots", "--force"], capsys)
        lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
        assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
        assert str(bad) in lines[0] and "joint theta" in lines[0] and not (tmp_path / "s" / "bad").exists()
        left = sorted(p.name for p in (tmp_path / "s").iterdir()) if (tmp_path / "s").exists() else []
        assert left in ([], ["good"])  # the folder the command made is gone again unless a result is in it
