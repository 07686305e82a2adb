"""Problem files that once raised, hung or printed a traceback (found by fuzzing them, issue 12,
section 6): huge or deep values, `from` and model paths that cannot be read, a library's
error, a plan of one sample; each ends in one line and exit status 2 with nothing written,
or runs correctly."""

from __future__ import annotations

import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main

GOOD = '[robot]\nmodel = "scara"\n[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n'
STAIRWAY = (PROBLEMS / "stairway.toml").read_text()


def run(tmp_path, text, capsys, *extra):
    (tmp_path / "p.toml").write_text(text)
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out"), "--no-plots", *extra])
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


def one_line_error(tmp_path, text, capsys, expected, *extra):
    rc, err = run(tmp_path, text, capsys, *extra)  # progress lines, then one error line
    assert rc == 2 and err[-1].startswith("workbench: error:") and all(line.startswith("workbench: ") for line in err)
    assert sum(line.startswith("workbench: error:") for line in err) == 1
    assert expected in err[-1], err[-1]
    assert not (tmp_path / "out").exists()


CLIK = (PROBLEMS / "clik-inverse.toml").read_text().replace('"stairway.toml"', f'"{PROBLEMS / "stairway.toml"}"')


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (GOOD.replace("0.7", "1" * 401), "magnitude at most 1e+12"),  # an int no float holds
        (GOOD.replace("0.7", "1" * 4301), "numbers Python can read"),  # past Python's int parser
        (GOOD + "x = " + "[" * 500 + "]" * 500 + "\n", "nested less deep"),
        (GOOD + "x = " + "{a = " * 500 + "1" + "}" * 500 + "\n", "nested less deep"),
        (GOOD.replace("0.7", '"((9**999)**999)**999"'), "fit in a float"),  # bounded at each power
        (GOOD.replace("0.7", "1e200"), "magnitude at most"),
        (STAIRWAY.replace("samples_per_phase = 12", "samples_per_phase = 1000000000"), "<= 1000"),
        (GOOD.replace("[manipulability]", '[manipulability]\n"bad\\nkey" = 1'), "bad\\nkey"),
        (GOOD.replace("[manipulability]", "[manipulability]\nscale = { velocity = 1e-3 }\nq0 = [0, 0, 0, 0]"), "no q0"),
    ],
    ids=["int-401", "int-4301", "arrays-500", "tables-500", "powers", "1e200", "samples", "newline-key", "q0-scara"],
)
def test_values_that_once_raised_or_hung(tmp_path, capsys, text, expected):
    one_line_error(tmp_path, text, capsys, expected)


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("a\\u0000b.toml", "the path of another problem file"),
        ("a\\nb.toml", "a\\nb.toml"),  # escaped: still one line
        ("x" * 300 + ".toml", "an existing problem file"),
        ("loop.toml", "a path that resolves"),
        ("sub", "an existing problem file"),
        ("/etc/hostname", "a file under"),
    ],
    ids=["nul", "newline", "long", "symlink-loop", "directory", "outside"],
)
def test_from_names_a_readable_problem_file_of_the_allowed_folders(tmp_path, capsys, source, expected):
    (tmp_path / "sub").mkdir()
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    one_line_error(tmp_path, GOOD.replace('model = "scara"', f'from = "{source}"'), capsys, expected)


@pytest.mark.e2e
def test_include_allows_a_folder_outside_the_problem_s(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "robot.toml").write_text('[robot]\nmodel = "scara"\n')
    (tmp_path / "mine").mkdir()
    text = GOOD.replace('model = "scara"', 'from = "../other/robot.toml"')
    one_line_error(tmp_path / "mine", text, capsys, "--include DIR allows another")
    rc, _ = run(tmp_path / "mine", text, capsys, "--include", str(other))
    assert rc == 0 and (tmp_path / "mine" / "out" / "summary.json").is_file()


def test_a_robot_model_path_too_long_for_the_file_system(tmp_path, capsys):
    one_line_error(tmp_path, GOOD.replace('"scara"', '"' + "a" * 300 + '.urdf"'), capsys, "an existing URDF file")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        pytest.param(  # the trapezoid NLP (which runs before Ruckig) on 2 samples a phase, not 12: Ruckig's input is the same
            STAIRWAY.replace("jerk_max = [100, 150, 50, 300]", "jerk_max = [1e-300, 1e-300, 1e-300, 1e-300]").replace(
                "samples_per_phase = 12", "samples_per_phase = 2"
            ),
            "ruckig",
            marks=pytest.mark.e2e,  # the plan stage runs
        ),
        (CLIK.replace('resolver = "inverse"', 'resolver = "dls"\ndls = { damping = 1e200 }', 1), "magnitude"),
    ],
    ids=["ruckig-jerk", "dls-damping"],
)
def test_library_errors_become_one_line(tmp_path, capsys, text, expected):
    one_line_error(tmp_path, text, capsys, expected)


def test_a_plan_of_one_sample_that_asks_for_timing(tmp_path, capsys):
    text = (
        '[robot]\nmodel = "scara"\n[plan]\nrate = 1000.0\ntime_optimal = { enabled = true }\n'
        "[[plan.points]]\nt = 0\nposition = [0.6, 0.0, 0.5]\n[[plan.points]]\nt = 0.0006\nposition = [0.6001, 0.0, 0.5]\n"
    )
    rc, err = run(tmp_path, text, capsys)
    assert rc == 2 and err[-1].startswith("workbench: error:") and "Traceback" not in "\n".join(err)
