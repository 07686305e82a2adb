"""The command: the shipped problem end to end, and one clear line for each bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fixtures import PROBLEMS
from workbench import __version__
from workbench.cli import main


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_manipulability_problem_writes_summary_csv_and_plots(tmp_path, capsys):
    out = tmp_path / "m"
    rc, _, err = run(["solve", PROBLEMS / "manipulability.toml", "--out", out], capsys)
    assert rc == 0, err
    assert {p.name for p in out.iterdir()} == {
        "summary.json",
        "manipulability.csv",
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
    rc, out, _ = run(["list"], capsys)
    assert rc == 0 and "manipulability.toml" in out and "Fig. 2" in out
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and __version__ in capsys.readouterr().out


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
        "manipulability.elbo: expected a known key (clip, elbow, positions",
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
    "out-of-reach": (GOOD.replace("0.7,", "1.5,"), "manipulability.positions[0] [1.5, 0.1, 0.5] is out of reach"),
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
    assert str(path) in lines[0] or case == "out-of-reach" and "p.toml" in lines[0]
    assert not out.exists()


def test_missing_problem_file(tmp_path, capsys):
    rc, _, err = run(["solve", tmp_path / "none.toml", "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "expected an existing problem file" in err and err.count("\n") == 1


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
