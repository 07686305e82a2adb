"""Bad input a user can type or hand over (issue 21): sizes without bounds, CSV files of any
shape and magnitude, animation rates, destinations and --include folders the workbench
cannot use, multi-line messages. Each ends in one line on stderr and exit status 2, with
nothing written; a fuzzer of CSV files finds no other exception."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tests.helpers import PROBLEMS, needs_compiler
from workbench.cli import main
from workbench.errors import ProblemError, SolverError, UnreachableError, WorkbenchError

POTENTIALS = """[robot]
model = "scara"
[potentials]
field = ["x", "y"]
start = [0.5, 0.2, 0.5]
rate = 200
@GOAL@
[[potentials.terms]]
center = [0.5, 0.3]
amplitude = -2.0
width = 0.4
"""
IDENTIFY_CSV = (PROBLEMS / "identify-data.csv").read_text()
PLAN = """[robot]
model = "scara"
[plan]
rate = 200
time_optimal = { enabled = false }
[[plan.points]]
t = 0
position = [0.7, 0.1, 0.5]
[[plan.points]]
t = 0.5
position = [0.65, 0.2, 0.45]
[[plan.segments]]
kind = "line"
"""


def refused(rc: int, capsys, expected: str, *absent: Path) -> str:
    """The one stderr line of a refusal (exit status 2, no traceback), holding ``expected``;
    none of ``absent`` exists."""
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("workbench: error: "), err
    assert expected in err[0], err[0]
    for path in absent:
        assert not path.exists(), path
    return err[0]


def potentials_problem(folder: Path, goal: str) -> Path:
    path = folder / "p.toml"
    path.write_text(POTENTIALS.replace("@GOAL@", goal))
    return path


def identify_problem(folder: Path, csv_text: str) -> Path:
    (folder / "d.csv").write_text(csv_text)
    path = folder / "p.toml"
    path.write_text((PROBLEMS / "identify-csv.toml").read_text().replace('csv = "identify-data.csv"', 'csv = "d.csv"'))
    return path


def scaled(text: str, column: int, factor: float) -> str:
    """The CSV ``text`` with one column multiplied by ``factor`` (written as repr, 17 digits)."""
    lines = text.strip().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        row[column] = repr(float(row[column]) * factor)
    return "\n".join([lines[0], *(",".join(row) for row in rows)]) + "\n"


# --- 1. sizes without bounds -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("goal", "key"),
    [
        ("duration = 1e9", "potentials.duration"),
        ("duration = 0.5\nrate = 1e11", "potentials.duration"),  # the rate of [potentials] has no bound of its own
        ('goal_csv = "goal.csv"', "potentials.goal_csv"),  # its times start at 1e8 s: the run lasts that long
    ],
    ids=["duration", "rate", "goal-csv-late"],
)
def test_a_potentials_run_of_too_many_samples_is_refused_as_the_table_is_read(tmp_path, capsys, goal, key):
    (tmp_path / "goal.csv").write_text("t,x,y\n1e8,0.5,0.3\n100000001,0.55,0.35\n")
    text = POTENTIALS.replace("rate = 200\n", "") if "rate" in goal else POTENTIALS
    (tmp_path / "p.toml").write_text(text.replace("@GOAL@", goal))
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out"), "--no-plots"])
    line = refused(rc, capsys, f"{key}: at most 10,000,000 samples a series", tmp_path / "out")
    assert "a shorter time or a lower rate" in line


@pytest.mark.parametrize(
    ("excitation", "key"),
    [
        ("base_frequency = 1e-9", "base_frequency"),
        ("base_frequency = 1e-6\nrate = 1000", "base_frequency"),  # 1e9 samples
        ("periods = 1000\nrate = 1e5", "base_frequency"),  # 5000 s at 100 kHz
    ],
    ids=["1e-9-Hz", "1e-6-Hz", "periods"],
)
def test_an_excitation_of_too_many_samples_is_refused_as_the_table_is_read(tmp_path, capsys, excitation, key):
    (tmp_path / "p.toml").write_text(f'[robot]\nmodel = "scara"\n[identify]\n[identify.excitation]\n{excitation}\n')
    rc = main(["identify", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out"), "--no-plots"])
    refused(rc, capsys, f"identify.excitation.{key}: at most 10,000,000 samples a series", tmp_path / "out")


def test_the_library_bounds_its_samples_too(scara):
    """Python callers meet the same bound: an excitation of 1e-9 Hz is made (its reach
    sampled at 100 000 points) and refuses to be sampled at 1 kHz; a plan refuses 1e12 Hz."""
    from workbench.identification.excitation import random_excitation
    from workbench.ocp.planner import PathPoint, SegmentSpec, build_path

    slow = random_excitation(np.zeros(4), np.full(4, 0.1), 2 * np.pi * 1e-9, 5)
    assert np.isfinite(slow.a).all()
    with pytest.raises(WorkbenchError, match="at most 10,000,000 samples") as exc:
        slow.sample(1000.0)
    assert exc.value.key == "excitation"
    path = build_path(
        [PathPoint(0.0, np.array([0.7, 0.1, 0.5])), PathPoint(1.0, np.array([0.6, 0.2, 0.5]))], [SegmentSpec("line")]
    )
    with pytest.raises(WorkbenchError, match="at most 10,000,000 samples"):
        path.sample(1e12)


# --- 2. finite but huge CSV values -------------------------------------------------------------


@pytest.mark.parametrize(
    ("column", "factor", "expected"),
    [
        (1, 1e300, "holds a number of magnitude beyond 1e+12 (in column 2 (q1)"),
        (2, 1e154, "holds a number of magnitude beyond 1e+12 (in column 3 (q2)"),
        (5, 1e300, "holds a number of magnitude beyond 1e+12 (in column 6 (tau1)"),
        (6, 1e154, "holds a number of magnitude beyond 1e+12 (in column 7 (tau2)"),
        (1, 3e11, "dq1, filtered and differentiated from q1, is not a number of magnitude at most 1e+12"),
        (0, 1e-300, "identify.data.cutoff: the cut-off must be at least 0.001 of the Nyquist frequency"),
    ],
    ids=["q1-1e300", "q2-1e154", "tau1-1e300", "tau2-1e154", "q1-3e11", "t-1e-300"],
)
def test_huge_values_of_an_identification_csv_name_their_column(tmp_path, capsys, column, factor, expected):
    problem = identify_problem(tmp_path, scaled(IDENTIFY_CSV, column, factor))
    rc = main(["identify", str(problem), "--out", str(tmp_path / "out"), "--no-plots"])
    line = refused(rc, capsys, expected, tmp_path / "out")
    assert "e+300" not in line and "e+154" not in line and "e-300" not in line.split("Nyquist")[0]  # no value quoted


def test_huge_given_rates_and_an_unread_column_are_named_by_what_the_workbench_reads(tmp_path, capsys):
    lines = IDENTIFY_CSV.strip().splitlines()
    data = np.loadtxt(lines[1:], delimiter=",")
    t, q = data[:, 0], data[:, 1:5]
    dq = np.gradient(q, t, axis=0)
    ddq = np.gradient(dq, t, axis=0) * 1e154
    header = lines[0] + "," + ",".join(f"{p}{i}" for p in ("dq", "ddq") for i in range(1, 5))
    body = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([data, dq, ddq]))
    problem = identify_problem(tmp_path, header + "\n" + body + "\n")
    rc = main(["identify", str(problem), "--out", str(tmp_path / "out"), "--no-plots"])
    refused(rc, capsys, "(in column 14 (ddq1)", tmp_path / "out")
    secret = "\n".join(line + (",s3cr3t" if i == 0 else ",1e300") for i, line in enumerate(lines)) + "\n"
    problem = identify_problem(tmp_path, secret)
    rc = main(["identify", str(problem), "--out", str(tmp_path / "out"), "--no-plots"])
    line = refused(rc, capsys, "(in column 10;", tmp_path / "out")
    assert "s3cr3t" not in line


# --- 3. a CSV with its header alone ------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("t,x,y\n", "no rows of numbers after the header line"),
        ("t,x,y\r\n\r\n\n", "no rows of numbers after the header line"),
        ("t,x,y\n# a comment\n", "no rows of numbers after the header line"),
        ("", "not a CSV of numbers with a header line (the first line is empty)"),
        ("\ufeff\n0,1,2\n", "not a CSV of numbers with a header line (the first line is empty)"),
    ],
    ids=["header", "blank-lines", "comment", "empty", "bom-empty-header"],
)
def test_a_goal_csv_without_rows_is_one_line_and_no_warning(tmp_path, capsys, text, expected):
    (tmp_path / "goal.csv").write_text(text, encoding="utf-8", newline="")
    problem = potentials_problem(tmp_path, 'goal_csv = "goal.csv"')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc = main(["solve", str(problem), "--out", str(tmp_path / "out"), "--no-plots"])
    refused(rc, capsys, f"potentials.goal_csv: {tmp_path / 'goal.csv'}: {expected}", tmp_path / "out")
    assert [str(w.message) for w in caught] == []


def test_an_identification_csv_with_its_header_alone_is_one_line_and_no_warning(tmp_path, capsys):
    problem = identify_problem(tmp_path, IDENTIFY_CSV.splitlines()[0] + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc = main(["identify", str(problem), "--out", str(tmp_path / "out"), "--no-plots"])
    refused(rc, capsys, "identify.data.csv: ", tmp_path / "out")
    assert [str(w.message) for w in caught] == []


def test_a_bom_and_crlf_line_ends_are_read_as_csv_writers_make_them(tmp_path):
    from workbench.csvdata import read_columns

    (tmp_path / "g.csv").write_bytes(b"\xef\xbb\xbft,x,y\r\n0,0.5,0.3\r\n0.2,0.55,0.35\r\n")
    columns = read_columns(tmp_path / "g.csv", ["t", "x", "y"])
    assert columns["t"].tolist() == [0.0, 0.2] and columns["y"].tolist() == [0.3, 0.35]
    (tmp_path / "g.csv").write_text("t,x,x\n0,0.5,0.3\n0.2,0.55,0.35\n")
    with pytest.raises(WorkbenchError, match="columns 2 and 3 have the same name"):
        read_columns(tmp_path / "g.csv", ["t", "x"])


# --- 4. animation rates ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def plan_result(tmp_path_factory):
    """A result folder of a 0.5 s plan (plan_joints.csv is what animate moves)."""
    folder = tmp_path_factory.mktemp("plan")
    (folder / "p.toml").write_text(PLAN)
    assert main(["solve", str(folder / "p.toml"), "--out", str(folder / "r"), "--no-plots"]) == 0
    return folder / "r"


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        (["--fps", "inf"], "expected fps from 0.1 to 120 frames per second, got fps inf"),
        (["--fps", "1e9"], "got fps 1e+09"),
        (["--fps", "1e-9"], "got fps 1e-09"),
        (["--speed", "1e-300"], "expected a speed from 0.001 to 1000 seconds of motion per second of video"),
        (["--speed", "inf"], "got speed inf"),
        (["--speed", "nan"], "expected fps and speed > 0"),
        (["--fps", "0.1", "--speed", "1000"], "expected at least 2 frames, got 1"),  # 0.5 s of motion
        (["--fps", "120", "--speed", "0.001"], "expected at most 10,000 frames, got 6e+04"),
    ],
    ids=["fps-inf", "fps-1e9", "fps-1e-9", "speed-1e-300", "speed-inf", "speed-nan", "one-frame", "frames"],
)
def test_animation_rates_and_frame_counts_are_bounded(plan_result, tmp_path, capsys, monkeypatch, options, expected):
    import workbench.animate

    def no_drawing(motion):
        raise AssertionError("a frame was drawn before the rates and the frame count were checked")

    monkeypatch.setattr(workbench.animate, "Scene", no_drawing)
    gif = tmp_path / "a.gif"
    rc = main(["animate", str(plan_result), "--out", str(gif), *options])
    refused(rc, capsys, expected, gif)
    assert list(tmp_path.iterdir()) == []


def test_the_animation_of_output_has_the_same_bounds(tmp_path, capsys):
    (tmp_path / "p.toml").write_text(PLAN + "[output]\nanimate = { speed = 1e-300 }\n")
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out")])
    refused(rc, capsys, "output.animate.speed: expected a number >= 0.001", tmp_path / "out")


# --- 5. destinations and --include ------------------------------------------------------------


@needs_compiler
@pytest.mark.parametrize(
    ("out", "expected"),
    [
        ("afile/x", "afile is not a folder"),
        ("afile/x/y", "afile is not a folder"),
        ("/proc/workbench-x", "/proc/workbench-x: cannot be made ("),
        ("/proc/self/fd/workbench-x", "cannot be made ("),
        ("link", "is a symbolic link"),
        ("dangling", "is a symbolic link"),
        ("loop/x", "cannot be used as a destination"),
    ],
    ids=["under-a-file", "deeper", "proc", "proc-fd", "symlink", "dangling", "loop"],
)
def test_codegen_destinations_that_cannot_be_written_are_one_line(tmp_path, capsys, monkeypatch, out, expected):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "folder").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "folder")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    rc = main(["codegen", str(PROBLEMS / "clik-inverse.toml"), "--out", out])
    refused(rc, capsys, expected, tmp_path / "nowhere")
    assert (tmp_path / "afile").read_text() == "x" and list((tmp_path / "folder").iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "dangling", "folder", "link", "loop"]


@pytest.mark.parametrize("command", ["solve", pytest.param("codegen", marks=needs_compiler), "animate"])
def test_a_destination_under_a_dangling_symlink_is_refused_and_its_target_not_made(
    plan_result, tmp_path, capsys, monkeypatch, command
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.toml").write_text(PLAN)
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "deeper")
    args = {
        "solve": ["solve", "p.toml", "--out", "dangling/out", "--no-plots"],
        "codegen": ["codegen", str(PROBLEMS / "clik-inverse.toml"), "--out", "dangling/out"],
        "animate": ["animate", str(plan_result), "--out", "dangling/a.gif", "--fps", "4"],
    }[command]
    refused(main(args), capsys, "dangling is a symbolic link to nothing", tmp_path / "nowhere")


@pytest.mark.parametrize(
    ("name", "options", "expected"),
    [
        ("theirs.gif", [], "theirs.gif: already exists; pass --force to replace it"),
        ("link.gif", ["--force"], "link.gif: is a symbolic link; give the file itself as --out"),
        ("folder.gif", ["--force"], "folder.gif: exists and is not a file"),
    ],
    ids=["a-file", "a-symlink", "a-folder"],
)
def test_animate_replaces_no_file_it_did_not_write(plan_result, tmp_path, capsys, monkeypatch, name, options, expected):
    import workbench.animate

    def no_drawing(motion):
        raise AssertionError("a frame was drawn before the destination was checked")

    monkeypatch.setattr(workbench.animate, "Scene", no_drawing)
    (tmp_path / "theirs.gif").write_text("someone's picture")
    (tmp_path / "link.gif").symlink_to(tmp_path / "theirs.gif")
    (tmp_path / "folder.gif").mkdir()
    rc = main(["animate", str(plan_result), "--out", str(tmp_path / name), "--fps", "4", *options])
    refused(rc, capsys, expected)
    assert (tmp_path / "theirs.gif").read_text() == "someone's picture" and (tmp_path / "link.gif").is_symlink()


@pytest.mark.e2e
def test_animate_replaces_a_file_with_force_and_its_own_animation_without(plan_result, tmp_path, capsys):
    gif = tmp_path / "theirs.gif"
    gif.write_text("someone's picture")
    assert main(["animate", str(plan_result), "--out", str(gif), "--fps", "4", "--force"]) == 0
    assert gif.read_bytes()[:6] == b"GIF89a"
    for _ in range(2):  # the result folder's animation.gif is the workbench's: replaced without --force
        assert main(["animate", str(plan_result), "--fps", "4"]) == 0
    assert (plan_result / "animation.gif").read_bytes()[:6] == b"GIF89a"
    (plan_result / "animation.gif").unlink()


def test_solve_into_a_pseudo_file_system_is_one_line(tmp_path, capsys):
    (tmp_path / "p.toml").write_text(PLAN)
    rc = main(["solve", str(tmp_path / "p.toml"), "--out", "/proc/workbench-x/out", "--no-plots"])
    refused(rc, capsys, "/proc/workbench-x/out: cannot be made (")


@pytest.mark.parametrize(
    "command", ["solve", "compare", "identify", pytest.param("codegen", marks=needs_compiler), "app"]
)
@pytest.mark.parametrize("include", ["missing", "afile"])
def test_an_include_that_is_no_folder_is_refused_by_every_command(tmp_path, capsys, monkeypatch, command, include):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "p.toml").write_text(PLAN)
    out = [] if command == "app" else ["--out", str(tmp_path / "out")]
    rc = main([command, str(tmp_path / "p.toml"), *out, "--include", include])
    refused(rc, capsys, f"--include {include}: expected an existing folder", tmp_path / "out")


# --- 9. one line from the library too ----------------------------------------------------------


def test_every_workbench_error_is_one_line_for_a_python_caller():
    errors = [
        WorkbenchError("first\nsecond\r\nthird\x00", "a\nkey", "/tmp/a\nfile.toml"),
        ProblemError("f\n.toml", "k\tey", "a number\nor two", "1\n2"),
        SolverError("stage", "status\nline", "hint\nline"),
        UnreachableError("[1,\n2]", "reach\n1 m", "key"),
    ]
    located = WorkbenchError("broken\nmessage")
    located.located("p\n.toml", "ik\nprefix")
    for exc in [*errors, located]:
        assert "\n" not in str(exc) and "\r" not in str(exc) and str(exc).isprintable(), repr(str(exc))
        assert "\n" not in exc.message
    assert str(errors[0]) == "/tmp/a\\nfile.toml: a\\nkey: first\\nsecond\\r\\nthird\\x00"  # a path told apart


def test_a_multi_line_library_text_in_a_message_reads_as_one_sentence():
    """What casadi, toppra or pinocchio say over several lines (indented, CRLF, blank lines,
    a trailing newline) is joined with "; " where a message quotes it; an expression's error
    is a WorkbenchError."""
    import casadi as ca

    from workbench.errors import one_line
    from workbench.expr import ExpressionError, evaluate

    try:
        ca.Function("f", [ca.SX.sym("x", 2)], [ca.SX.sym("x", 2) * 2])(ca.DM.ones(3))
    except RuntimeError as exc:
        text = str(exc)
    assert text.strip().count("\n") >= 1  # casadi's own text is multi-line
    line = one_line(text, "; ")
    assert "\n" not in line and "\\n" not in line and line.count("; ") >= text.strip().count("\n"), line
    assert one_line("a\r\n\n   b\n\tc\n", "; ") == "a; b; c" and one_line("a\tb\x00") == "a\\tb\\x00"
    with pytest.raises(WorkbenchError, match="without division by zero") as caught:
        evaluate("1/0")
    assert isinstance(caught.value, ExpressionError) and isinstance(caught.value, ValueError)


# --- the fuzzer: CSV files of every shape ------------------------------------------------------

ID_LINES = IDENTIFY_CSV.strip().splitlines()
GOAL_ROWS = [[f"{0.02 * k:.2f}", f"{0.5 + 0.01 * k:.3f}", f"{0.3 + 0.005 * k:.4f}"] for k in range(6)]
SCALES = [1e300, 1e154, 1e13, 1e11, 1e-9, 1e-300, 0.0, -1.0]
OPS = (1, 1, 1, 1, 10, 10, 0, 0, *range(3, 14))  # what csv_files does, a column scaled and the times most often
CELLS = ["nan", "-inf", "inf", "1e400", "1e300", "-1e154", "1e12", "5e-324", "abc", "", "0x10", "1_0", '"1"', " 1 "]


GOOD_CSV = {
    "identify": (ID_LINES[0].split(","), [line.split(",") for line in ID_LINES[1:]]),
    "goal": (["t", "x", "y"], GOAL_ROWS),
}


@st.composite
def csv_files(draw, kind: str) -> bytes:
    """A CSV made from a good one by a few of: a cell not a number (NaN, inf, text, empty,
    huge or tiny), a column scaled (by 1e300 down to 0), rows swapped, repeated, cut short or
    longer, the file truncated, blank lines, a renamed or repeated name, the rows dropped
    (header alone, empty file), the times shifted or squeezed; then a BOM, CRLF, NUL bytes,
    or bytes of no text at all."""
    header, rows = list(GOOD_CSV[kind][0]), [list(r) for r in GOOD_CSV[kind][1]]
    for op in draw(st.lists(st.sampled_from(OPS), max_size=3)):
        i, j = draw(st.integers(0, len(rows) - 1)) if rows else 0, draw(st.integers(0, len(header) - 1))
        if op == 0 and rows and j < len(rows[i]):
            rows[i][j] = draw(st.sampled_from(CELLS))
        elif op == 1:
            factor = draw(st.sampled_from(SCALES))
            for row in rows:
                if j < len(row) and _number(row[j]):
                    row[j] = repr(float(row[j]) * factor)
        elif op == 3 and rows:
            k = draw(st.integers(0, len(rows) - 1))
            rows[i], rows[k] = rows[k], rows[i]
        elif op == 4 and rows:
            rows.insert(i, list(rows[i]))
        elif op == 5 and rows:
            rows[i] = rows[i][:-1] if draw(st.booleans()) else [*rows[i], "1"]
        elif op == 6 and rows:
            text = ",".join(rows[i])
            rows = [*rows[:i], text[: draw(st.integers(0, len(text)))].split(",")]
        elif op == 7:
            rows.insert(i, [""])
        elif op == 8:
            header[j] = draw(st.sampled_from([header[(j + 1) % len(header)], header[j] + "x", "", "t "]))
        elif op == 9:
            rows = rows[: draw(st.sampled_from([0, 1, 2, 15, 17]))]
        elif op == 10:
            shift, squeeze = draw(st.sampled_from([0.0, 3.0, 1e8])), draw(st.sampled_from([1.0, 1e-12, 1e-300]))
            for row in rows:
                if _number(row[0]):
                    row[0] = repr(float(row[0]) * squeeze + shift)
        elif op == 11 and rows and j < len(rows[i]):
            rows[i][j] = rows[i][j][:1] + "\x00" + rows[i][j][1:]
        elif op == 12:
            return draw(st.binary(max_size=64))
        elif op == 13:
            return draw(st.sampled_from([b"", b"\n", b"\xef\xbb\xbf", b"\r\n\r\n", b"\x00" * 8]))
    end = "\r\n" if draw(st.booleans()) else "\n"
    text = end.join([",".join(header), *(",".join(row) for row in rows)]) + end
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode()


def _number(text: str) -> bool:
    try:
        return bool(np.isfinite(float(text)))
    except ValueError:
        return False


def one_line_or_success(action) -> None:
    """Run ``action`` with every warning an error: it returns, or raises one WorkbenchError
    of one line; any other exception (or a warning) fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            action()
            event("accepted")
        except WorkbenchError as exc:
            assert "\n" not in str(exc) and str(exc).isprintable(), repr(str(exc))
            event(f"refused: {exc.key}")


@pytest.fixture(scope="module")
def scara_base(scara):
    """The SCARA's base parameters (what identify finds once per robot)."""
    from workbench.identification.base import base_parameters

    return base_parameters(scara)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=csv_files("identify"))
def test_identification_csv_files_are_read_and_fitted_or_refused_in_one_line(data, scara, scara_base, tmp_path_factory):
    """Read as identify reads it (with the table), then fitted by each estimator of
    identify-csv; the validation run (a simulation of the stairway) is left out for time."""
    from workbench.identification.estimate import identify
    from workbench.solve import read

    folder = tmp_path_factory.mktemp("fuzz")
    problem = identify_problem(folder, "")
    (folder / "d.csv").write_bytes(data)

    def action():
        job = read(problem)
        identify(scara, job.specs["identify"].data, job.specs["identify"].methods, scara_base)

    one_line_or_success(action)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=csv_files("goal"))
def test_goal_csv_files_run_or_are_refused_in_one_line(data, tmp_path_factory):
    """A potentials run along a goal CSV: read, and executed when it lasts a second at most."""
    from workbench.solve import execute, read

    folder = tmp_path_factory.mktemp("fuzz")
    problem = potentials_problem(folder, 'goal_csv = "goal.csv"')
    (folder / "goal.csv").write_bytes(data)

    def action():
        job = read(problem)
        if job.specs["potentials"].goal.t[-1] <= 1.0:
            execute(job)

    one_line_or_success(action)


def test_quoted_names_in_a_csv_header_are_the_names(tmp_path):
    from workbench.csvdata import read_columns

    (tmp_path / "g.csv").write_text('"t","x"\n0,0.5\n0.2,0.55\n')  # what csv.QUOTE_ALL of the header writes
    assert read_columns(tmp_path / "g.csv", ["t", "x"])["x"].tolist() == [0.5, 0.55]


def flexible_problem(tmp_path, old: str, new: str) -> Path:
    """flexible-link-step.toml with ``old`` replaced by ``new``."""
    text = (PROBLEMS / "flexible-link-step.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("E = 70e9", "E = 0.0", "control.plant.flexible_links[0].E: expected a number > 0"),
        ("I = 1.7e-8", "I = -1.7e-8", "control.plant.flexible_links[0].I: expected a number > 0"),
        ("elements = 4", "elements = 0", "control.plant.flexible_links[0].elements: expected an integer >= 1"),
        ("modes = 2", "modes = 9", "control.plant.flexible_links[0].modes: expected between 1 and 8 modes"),
        ("link = 2", "link = 3", "control.plant.flexible_links[0].link: link d3 has no length along which to bend"),
        ("link = 2", 'link = "elbow"', "control.plant.flexible_links[0].link: expected a joint of scara"),
        ("rho_A = 16.0", "rho_A = 0.0", "control.plant.flexible_links[0].rho_A: expected a mass per length > 0"),
        ("damping_ratio = 0.01", "damping_ratio = -0.1", "flexible_links[0].damping_ratio: expected a damping ratio"),
        (
            "I = 1.7e-8",
            "I = 1.7e-4",
            "cannot resolve the flexible links' highest kept mode (9",
        ),
        ("elements = 4", "element = 4", "(did you mean 'elements'?)"),
        (
            "tip_sensor = true  ",
            "tip_sensor = false  ",
            "control.compare[2].K_tip: K_tip damps a flexible link by its tip",
        ),
        ("K_tip = [0.0, 200.0", "K_tip = [5.0, 200.0", "control.compare[2].K_tip[0]: joint 1 moves no flexible link"),
        ("frequency_hz = 8.78", "frequency_hz = 0", "control.shaper.frequency_hz: expected a frequency > 0"),
        ("frequency_hz = 8.78", "frequency_hz = 0.3", "control.shaper: the shaper's delay 1.725 s (half the damped"),
    ],
)
def test_bad_flexible_link_input_is_one_line_and_exit_2(tmp_path, capsys, old, new, expected):
    """Flexible links (issue 26): non-positive E or I, elements < 1, more modes than the beam's
    degrees of freedom, a link with no length, a period too long for the highest kept mode
    (its frequency said), the ZV shaper's frequency and delay, K_tip without a tip sensor or
    on a rigid link."""
    out = tmp_path / "out"
    rc = main(["solve", str(flexible_problem(tmp_path, old, new)), "--out", str(out)])
    refused(rc, capsys, expected, out)
