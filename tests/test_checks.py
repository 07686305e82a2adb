"""Runs that go wrong say so: joint trajectories against their limits after the run, a
failure by default and warnings with [output] limits = "report"."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.checks import joint_violations, tracking_violation
from workbench.cli import main
from workbench.robots import Limits

LIMITS = Limits(
    q_min=np.array([-1.0, -2.0]),
    q_max=np.array([1.0, 2.0]),
    dq_max=np.array([1.0, 3.0]),
    ddq_max=np.array([5.0, 5.0]),
    tau_max=np.ones(2),
)


def test_the_earliest_excess_of_each_kind_names_its_joint_time_and_limit():
    t = np.arange(6) * 0.1
    q = np.array([[0, 0], [0.5, 0], [0.9, 1.9], [0.9, 2.1], [1.2, 0], [0, 0]], dtype=float)
    dq = np.zeros((6, 2))
    dq[4, 0], dq[2, 1] = 1.5, -3.5  # joint b passes its rate first
    ddq = np.zeros((6, 2))
    v = joint_violations("ik", "run", ("a", "b"), t, q, dq, LIMITS, ddq)
    assert [x.kind for x in v] == ["joint range", "joint rate"]
    assert v[0].t == pytest.approx(0.3) and "joint b reaches 2.1, outside its range [-2, 2]" in v[0].message
    assert (
        v[1].t == pytest.approx(0.2) and "joint b reaches the rate -3.5 (up to 3.5), beyond its limit 3" in v[1].message
    )
    at_limit = joint_violations("ik", "run", ("a", "b"), t, np.clip(q, -1, 1), np.clip(dq, -1, 1), LIMITS)
    assert at_limit == []  # exactly on a limit is inside it
    ddq[5, 0] = -6.0
    (acc,) = [x for x in joint_violations("ik", "r", ("a", "b"), t, q * 0, dq * 0, LIMITS, ddq)]
    assert acc.kind == "joint acceleration" and acc.t == pytest.approx(0.5)


def test_a_tracking_bound_is_passed_at_its_first_sample():
    t = np.arange(4) * 0.5
    (v,) = tracking_violation("ik", "r", t, np.array([0.0, 0.02, 0.05, 0.01]), 0.03)
    assert v.t == 1.0 and "reaches 0.05 m (up to 0.05) at t = 1.000 s" in v.message
    assert (
        tracking_violation("ik", "r", t, np.zeros(4), None) == [] == tracking_violation("ik", "r", t, np.zeros(4), 0.1)
    )


def clik_problem(tmp_path, ik_lines: str, output: str = "") -> str:
    text = (PROBLEMS / "clik-inverse.toml").read_text()
    text = text.replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    text = text.split("[[ik.compare]]")[0].split("[output]")[0]
    text = text.replace('resolver = "inverse"', 'resolver = "pinv"') + ik_lines + "\n" + output
    path = tmp_path / "p.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.e2e
def test_a_run_past_a_limit_fails_with_one_line_unless_the_file_says_report(tmp_path, capsys):
    """K = 1990 with J^+ (K dt = 1.99, just inside the stability bound: the error flips sign
    every step and decays by 1 % a step) asks rates of about 100 rad/s; it fails naming the
    joint, the time and the limit, and writes nothing. With limits = "report" the results
    are written with a warnings list and one line a kind."""
    path = clik_problem(tmp_path, "", "")
    text = open(path).read().replace("K = 50.0", "K = 1990.0")
    open(path, "w").write(text)
    rc = main(["solve", path, "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and not (tmp_path / "out").exists()
    assert "ik: run 'first_order/pinv': joint theta" in lines[0] and 'limits = "report"' in lines[0]
    open(path, "w").write(text + '\n[output]\nlimits = "report"\n')
    rc = main(["solve", path, "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    kinds = [w["kind"] for w in summary["warnings"]]
    assert "joint rate" in kinds and len(kinds) == len(set(kinds))
    warnings = [line for line in err.splitlines() if line.startswith("workbench: warning:")]
    assert len(warnings) == len(kinds)
    dq = np.loadtxt(tmp_path / "out" / "ik.csv", delimiter=",", skiprows=1)[:, 5:9]
    assert np.abs(dq).max(axis=0)[0] > 10 * 3.0  # the run it reports did leave theta1's 3 rad/s


@pytest.mark.e2e
def test_a_tracking_bound_from_the_file(tmp_path):
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    path = clik_problem(tmp_path, "", "[output]\nmax_position_error = 1e-4\n")
    with pytest.raises(
        WorkbenchError,
        match=r"ik: run 'first_order/pinv': the position error reaches .* beyond \[output\] max_position_error",
    ):
        solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    path = clik_problem(tmp_path, "", "[output]\nmax_position_error = 0.2\n")
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    assert "warnings" not in summary and summary["ik"]["max_position_error_m"] < 0.2


@pytest.mark.e2e
def test_an_infeasible_qp_at_a_singularity_blames_the_target_not_a_limit(tmp_path, capsys):
    """The equality QP on the line out to the outstretched arm (dls-singularity with the QP):
    at r = a1 + a2 its task Jacobian loses rank; the one line says so, not a velocity limit."""
    text = (PROBLEMS / "dls-singularity.toml").read_text().split("[[ik.compare]]")[0]
    text = text.replace('resolver = "dls"', 'resolver = "qp"').replace(
        "dls = { damping = 0.0, damping_max = 0.1, w_threshold = 0.02 }", ""
    )
    path = tmp_path / "p.toml"
    path.write_text(text)
    rc = main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    line = [x for x in capsys.readouterr().err.splitlines() if x.startswith("workbench: error:")][0]
    assert rc == 2 and "the QP is infeasible at t = 3.0" in line and "the task Jacobian has lost rank" in line
    assert "limit" not in line.split("infeasible")[1]


@pytest.mark.parametrize(
    ("ik_lines", "key"),
    [
        ("q0 = [3.0, 0.5, 0.5, 0.0]", "ik.q0"),  # theta1 beyond its 2.8
        ("offline = { stride = 20000 }", "ik.offline.stride"),
    ],
)
def test_the_start_and_the_offline_stride_are_checked_with_the_tables(tmp_path, ik_lines, key):
    """A start outside the limits and a stride that leaves too few samples are refused while
    the tables are read: before the plan runs (no plan progress line is printed)."""
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    path = clik_problem(tmp_path, "\n" + ik_lines, "")
    if "offline" in ik_lines:
        text = open(path).read()
        open(path, "w").write(text.replace('resolver = "pinv"', 'resolver = "offline"'))
    messages = []
    with pytest.raises(WorkbenchError, match=rf"{key}: "):
        solve(path, tmp_path / "out", progress=messages.append, plots=False)
    assert not any(m.startswith("plan:") for m in messages), messages


@pytest.mark.e2e
def test_a_control_run_is_held_to_the_bound_on_its_path(tmp_path):
    """ct-joint with the nominal model sags 2.3 mm under the unknown 4 kg: a 1 mm bound on
    the tracking error fails it, naming the run; with a 5 mm bound it solves."""
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    text = (
        (PROBLEMS / "ct-joint.toml")
        .read_text()
        .replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    )
    text = text.split("[[control.compare]]")[0].replace('model = "true"', 'model = "nominal"')
    path = tmp_path / "p.toml"
    path.write_text(text + "\n[output]\nmax_position_error = 1e-3\n")
    with pytest.raises(
        WorkbenchError, match=r"control: run 'inverse_dynamics/closed_form': the position error reaches"
    ):
        solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    path.write_text(text + "\n[output]\nmax_position_error = 5e-3\n")
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    assert 1e-3 < summary["control"]["max_position_error_m"] < 5e-3 and "warnings" not in summary


def test_the_tolerance_of_each_limit_is_one_part_in_a_million():
    """Inside: within 1e-6 of the range's span past a bound (a QP's precision), 1e-6 relative
    past a rate or acceleration limit; outside: twice that. A continuous joint has no range."""
    from workbench.checks import TOLERANCE

    lim = Limits(
        q_min=np.array([-1.0, -np.inf]),
        q_max=np.array([3.0, np.inf]),
        dq_max=np.array([2.0, 2.0]),
        ddq_max=np.array([4.0, 4.0]),
        tau_max=np.ones(2),
    )
    t = np.array([0.0, 0.1])
    for f, inside in ((0.75, True), (2.0, False)):
        tol = f * TOLERANCE
        for q0 in (3.0 + 4.0 * tol, -1.0 - 4.0 * tol):  # the span is 4
            v = joint_violations("k", "r", ("a", "b"), t, np.array([[0.0, 1e9], [q0, -1e9]]), np.zeros((2, 2)), lim)
            assert (v == []) is inside
        for scale in (1.0, -1.0):
            dq = np.array([[0.0, 0.0], [0.0, scale * 2.0 * (1 + tol)]])
            ddq = np.array([[0.0, 0.0], [scale * 4.0 * (1 + tol), 0.0]])
            v = joint_violations("k", "r", ("a", "b"), t, np.zeros((2, 2)), dq, lim, ddq)
            assert [x.kind for x in v] == ([] if inside else ["joint rate", "joint acceleration"])
            assert all(x.run == "r" and x.key == "k" and x.t == 0.1 for x in v)
    t4 = np.arange(3.0)
    assert tracking_violation("k", "r", t4, np.array([0.0, 0.1, 0.1]), 0.1) == []  # on the bound is inside
    (v,) = tracking_violation("k", "r", t4, np.array([0.0, 0.1, 0.2]), 0.1)
    assert (v.kind, v.run, v.key, v.t) == ("tracking error", "r", "k", 2.0)
