"""What fuzzing problem files found (issue 12, section 6): every case ends in one line and
exit status 2 (130 for Ctrl-C, 143 for SIGTERM) with nothing written, or runs correctly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import PLANAR3R_URDF, PROBLEMS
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


def test_a_fixed_joint_named_like_a_link_and_a_one_joint_arm_load_and_agree_with_pinocchio(tmp_path, capsys):
    """Pinocchio refuses to reduce a model whose joint frame has a link's name ("Several
    frames match"): the clashing frames are renamed; and a one-joint arm keeps a (6, 1) Jacobian."""
    import pinocchio as pin

    from workbench import robots

    text = PLANAR3R_URDF.read_text()
    assert '<joint name="tool" type="fixed">' in text
    (tmp_path / "c.urdf").write_text(
        text.replace('<joint name="tool" type="fixed">', '<joint name="link3" type="fixed">')
    )
    robot = robots.load(tmp_path / "c.urdf", "link2")  # locks the third joint
    assert robot.n == 2 and robot.info["locked_joints"]
    model = pin.buildModelFromUrdf(str(tmp_path / "c.urdf"))
    data = model.createData()
    q = np.array([0.3, -0.4])
    pin.framesForwardKinematics(model, data, np.concatenate([q, [0.0]]))
    fid = next(i for i, f in enumerate(model.frames) if f.name == "link2" and f.type == pin.FrameType.BODY)
    assert np.allclose(robot.fk(q), data.oMf[fid].homogeneous, atol=1e-12)
    one = robots.load(tmp_path / "c.urdf", "link1")
    assert one.n == 1 and one.jacobian(np.array([0.2])).shape == (6, 1)
    assert one.jacobian(np.zeros((3, 1))).shape == (3, 6, 1) and one.mass_matrix(np.array([0.2])).shape == (1, 1)
    (tmp_path / "m.toml").write_text(
        '[robot]\nmodel = "c.urdf"\nee_frame = "link1"\n[manipulability]\npositions = [[0, 0.5, 0]]\ntasks = ["position"]\n'
    )
    rc = main(["solve", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 0, capsys.readouterr().err


CLIK = (PROBLEMS / "clik-inverse.toml").read_text().replace('"stairway.toml"', f'"{PROBLEMS / "stairway.toml"}"')


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (  # the trapezoid NLP (which runs before Ruckig) on 2 samples a phase, not 12: Ruckig's input is the same
            STAIRWAY.replace("jerk_max = [100, 150, 50, 300]", "jerk_max = [1e-300, 1e-300, 1e-300, 1e-300]").replace(
                "samples_per_phase = 12", "samples_per_phase = 2"
            ),
            "ruckig",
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


# --- the destination -------------------------------------------------------------------------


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


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_nlp_ends_the_run_and_keeps_the_previous_result(tmp_path, sig, code):
    """Ctrl-C inside IPOPT (which CasADi turns into a failed solve) and SIGTERM: exit 130
    or 143, the earlier --force result untouched, no temporary folder left."""
    out = tmp_path / "out"
    out.mkdir()
    earlier = '{"earlier": true, "versions": {"workbench": "0"}}'  # a result of the workbench's
    (out / "summary.json").write_text(earlier)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    cmd = [sys.executable, "-m", "workbench.cli", "solve", str(PROBLEMS / "stairway.toml"), "--out", str(out)]
    proc = subprocess.Popen([*cmd, "--force", "--no-plots"], stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stderr:  # wait for the trapezoid NLP to start
        if "IPOPT" in line:
            break
    time.sleep(0.5)
    proc.send_signal(sig)
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == code, rest
    assert "nothing was written" in rest.strip().splitlines()[-1] and "Traceback" not in rest
    assert (out / "summary.json").read_text() == earlier
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_progress_escapes_a_folder_name_with_a_newline(tmp_path, capsys):
    (tmp_path / "p.toml").write_text(GOOD)
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "a\nb"), "--no-plots"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("workbench: ") for line in lines), lines
    assert Path(tmp_path / "a\nb" / "summary.json").is_file()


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


@pytest.mark.parametrize("swap", [True, False])
def test_a_signal_while_the_result_is_replaced_says_it_was_written(tmp_path, capsys, monkeypatch, swap):
    """SIGINT arriving between the two halves of a --force replacement (injected there): the
    replacement completes, the new result is whole, and the command says it was written
    (exit 130), with paths swapped in one step and with two renames alike."""
    import workbench.results as results

    (tmp_path / "p.toml").write_text(GOOD)
    out = tmp_path / "out"
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 0
    first = (out / "summary.json").read_text()
    real_exchange = results._exchange

    def exchange(a, b):
        os.kill(os.getpid(), signal.SIGINT)  # the signal arrives inside the replacement
        return real_exchange(a, b) if swap else False

    monkeypatch.setattr(results, "_exchange", exchange)
    capsys.readouterr()
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots", "--force"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"workbench: interrupted after {out} was written", err
    assert (out / "summary.json").read_text() != first and "versions" in (out / "summary.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.toml"]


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
