"""The control table from the command line: compare's table and files, one line for each bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.helpers import PROBLEMS, cases
from workbench.cli import main

SHORT = """
[robot]
model = "scara"

[plan]
rate = 1000.0
[[plan.points]]
t = 0
position = [0.7, 0.2, 0.52]
angle = 0
[[plan.points]]
t = 0.5
position = [0.6, 0.3, 0.45]
angle = 0.3
[[plan.segments]]
kind = "line"
[plan.time_optimal]
enabled = false

[control]
law = "inverse_dynamics"
K_P = 2500.0
K_D = 100.0
{control}

[control.plant]
payload = {{ mass = 4.0 }}
{plant}
"""


def problem(tmp_path, control: str = "", plant: str = ""):
    """The short problem with ``control`` and ``plant`` lines added; a key they set replaces
    the template's (law, K_P, K_D)."""
    text = SHORT.format(control=control, plant=plant)
    for key in ("law", "K_P", "K_D"):
        if f"\n{key} =" in "\n" + control:
            text = "\n".join(line for line in text.splitlines() if not line.startswith(f"{key} = ") or line in control)
    if 'law = "adaptive"' in control:  # the adaptive law has Lambda and K_D, no K_P
        text = text.replace("K_P = 2500.0\n", "")
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.e2e
def test_compare_prints_one_row_per_run_and_writes_the_table(tmp_path, capsys):
    path = problem(tmp_path, control='[[control.compare]]\nlabel = "robust"\nlaw = "robust"\nepsilon = 1.0')
    out = tmp_path / "cmp"
    rc, stdout, err = run(["compare", path, "--out", out, "--no-plots"], capsys)
    assert rc == 0, err
    lines = stdout.splitlines()
    assert lines[0].split()[0] == "run" and len(lines) == 2 + 3 + 1  # header, rule, three runs, QP check
    assert [line.split()[0] for line in lines[2:5]] == ["inverse_dynamics/closed_form", "inverse_dynamics/qp", "robust"]
    table = json.loads((out / "compare.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert table == summary["control"]["compare"] and len(table) == 3
    assert summary["control"]["qp_vs_closed_form_max_torque_difference"] < 1e-7
    csv = np.loadtxt(out / "compare.csv", delimiter=",", skiprows=1)
    assert csv.shape == (3, 1 + 8 + 4)
    assert csv[:, 1] == pytest.approx([m["max_joint_error"] for m in table.values()], rel=1e-9)
    # sim.csv: the columns, and the plant identity's tau column is the applied torque
    header = (out / "sim.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t", "q1", "q2", "q3", "q4"] and header[-7:] == [
        "fx",
        "fy",
        "fz",
        "fx_ref",
        "fy_ref",
        "fz_ref",
        "depth",
    ]
    assert len(header) == 1 + 5 * 4 + 8 + 7
    # every compared run's series beside the main one's: its torques are the ones its row sums up
    assert "series" not in table["inverse_dynamics/closed_form"]  # the main run's is sim.csv
    for label in ("inverse_dynamics/qp", "robust"):
        name = table[label]["series"]
        rows = np.loadtxt(out / name, delimiter=",", skiprows=1)
        tau = rows[:, [header.index(f"tau{i}") for i in range(1, 5)]]
        assert np.abs(tau).max(axis=0) == pytest.approx(table[label]["max_abs_tau"], rel=1e-8)  # the CSV's 9 digits
    assert sorted(p.name for p in out.glob("sim-*.csv")) == ["sim-1-inverse-dynamics-qp.csv", "sim-2-robust.csv"]


@pytest.mark.e2e
def test_adaptive_run_writes_pi_hat_columns_and_the_payload_estimate(tmp_path, capsys):
    control = 'law = "adaptive"\nLambda = 20.0\nK_D = [200, 60, 200, 2]\nadapt = ["m_l4", "m_l3"]\nK_pi = [0.01, 0.02]'
    path = problem(tmp_path, control=control)
    rc, _, err = run(["solve", path, "--out", tmp_path / "a", "--no-plots"], capsys)
    assert rc == 0, err
    header = (tmp_path / "a" / "sim.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["pi_hat_m_l4", "pi_hat_m_l3"]
    control = json.loads((tmp_path / "a" / "summary.json").read_text())["control"]
    assert set(control["pi_hat_final"]) == set(control["pi_names"])
    assert control["payload_estimate_kg"] == pytest.approx(control["pi_hat_final"]["m_l4"] - 1.0, abs=1e-12)
    assert control["plant_pi"][3] == pytest.approx(5.0) and control["model_pi"][3] == pytest.approx(1.0)
    # the time the estimate is within 2 % of the payload for good, from the series written
    sim = np.genfromtxt(tmp_path / "a" / "sim.csv", delimiter=",", names=True)
    off = np.abs(sim["pi_hat_m_l4"] - 1.0 - control["payload_kg"]) > 0.02 * control["payload_kg"]
    expected = None if off[-1] else pytest.approx(sim["t"][np.flatnonzero(off)[-1] + 1], abs=1e-9)
    assert control["payload_found_s"] == expected  # here m_l3 takes a share: the estimate ends outside, None


BAD = {
    "unknown-law": ('law = "pid"', "", "control.law: expected one of 'inverse_dynamics'"),
    "unknown-resolver": ('resolver = "lqr"', "", "control.resolver: expected one of 'closed_form', 'qp'"),
    "gain-shape": ("K_P = [1.0, 2.0]", "", "control.K_P: expected a number or a list of 4 numbers"),
    "gain-sign": ("K_D = -1.0", "", "control.K_D: expected numbers > 0"),
    "k-pi-not-pd": (
        'law = "adaptive"\nadapt = ["m_l4", "m_l3"]\nK_pi = [1.0, -1.0]',
        "",
        "control.K_pi: K_pi must be positive definite",
    ),
    "unknown-parameter": ('law = "adaptive"\nadapt = ["m_l9"]', "", "control.adapt[0]: expected names of scara's"),
    "key-of-another-law": ("rho = 5.0", "", "control.rho: expected a known key"),
    "negative-payload": ("", "", "control.plant.payload.mass: expected a number >= 0"),
    "zero-substeps": ("", "substeps = 0", "control.plant.substeps: expected an integer >= 1"),
    "qp-options-without-qp": ("[control.qp]\nsolver = 'proxsuite'", "", "control.qp: expected no qp options unless"),
    "bad-qp-solver": (
        'resolver = "qp"\n[control.qp]\nsolver = "gurobi"',
        "",
        "control.qp.solver: expected 'proxsuite'",
    ),
    "diverges": (  # on a plant that applies any torque (saturating motors would hold the state bounded)
        'law = "adaptive"\nK_D = 200.0\nadapt = ["m_l4"]',
        "saturation = false",
        "control: solver failed (diverged); the simulation diverged at t = 0.0",
    ),
    "qp-infeasible": (
        'resolver = "qp"',
        "tau_max = [120, 60, 10, 10]\nsaturation = true",
        "control: solver failed (PROXQP_PRIMAL_INFEASIBLE); the torque QP is infeasible at t = 0.160 s: joint d3 "
        "needs the torque",
    ),
    "qp-infeasible-in-graph": (
        'resolver = "qp"\n[control.qp]\nsolver = "casadi:proxqp"',
        "tau_max = [120, 60, 10, 10]\nsaturation = true",
        "control: solver failed (proxqp infeasible); the torque QP is infeasible at t = 0.160 s: joint d3",
    ),
}


@pytest.mark.parametrize("case", cases(BAD, e2e=("diverges", "qp-infeasible", "qp-infeasible-in-graph")))
def test_bad_control_input_gives_one_line_and_no_output(case, tmp_path, capsys):
    control, plant, message = BAD[case]
    path = problem(tmp_path, control, plant)
    if case == "negative-payload":
        path.write_text(path.read_text().replace("mass = 4.0", "mass = -4.0"))
    out = tmp_path / "out"
    rc, _, err = run(["solve", path, "--out", out], capsys)
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert lines[0].startswith(f"workbench: error: {path}: ")
    assert not out.exists()


def test_compare_needs_a_control_table(tmp_path, capsys):
    rc, _, err = run(["compare", PROBLEMS / "manipulability.toml", "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "control: expected a [control] table" in err and not (tmp_path / "o").exists()


@pytest.mark.e2e
def test_summary_numbers_are_those_of_sim_csv(tmp_path, capsys):
    """Each metric recomputed from the written series (not from the solver's log)."""
    path = problem(tmp_path, plant="tau_max = [0.2, 0.2, 150, 10]\nsaturation = true")
    path.write_text('[output]\nlimits = "report"\n' + path.read_text())  # commands past tau_max: warned, written
    out = tmp_path / "s"
    rc, _, err = run(["solve", path, "--out", out, "--no-plots"], capsys)
    assert rc == 0, err
    header = (out / "sim.csv").read_text().splitlines()[0].split(",")
    joints = [f"{name}{i}" for name in ("q", "dq", "ddq", "tau", "q_ref") for i in range(1, 5)]
    assert header == [
        "t",
        *joints,
        "x",
        "y",
        "z",
        "phi",
        "x_ref",
        "y_ref",
        "z_ref",
        "phi_ref",
        "fx",
        "fy",
        "fz",
        "fx_ref",
        "fy_ref",
        "fz_ref",
        "depth",
    ]
    data = np.loadtxt(out / "sim.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    t = col["t"]
    stack = lambda names: np.column_stack([col[n] for n in names])  # noqa: E731
    e = np.linalg.norm(stack([f"q_ref{i}" for i in range(1, 5)]) - stack([f"q{i}" for i in range(1, 5)]), axis=1)
    p = np.linalg.norm(stack(["x_ref", "y_ref", "z_ref"]) - stack(["x", "y", "z"]), axis=1)
    tau = stack([f"tau{i}" for i in range(1, 5)])
    last = t >= t[-1] - 1.0
    m = json.loads((out / "summary.json").read_text())["control"]
    rel = dict(rel=1e-6, abs=1e-9)
    assert m["max_joint_error"] == pytest.approx(e.max(), **rel)
    assert m["rms_joint_error"] == pytest.approx(np.sqrt(np.mean(e**2)), **rel)
    assert m["max_position_error_m"] == pytest.approx(p.max(), **rel)
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt(np.mean(p**2)), **rel)
    assert m["max_joint_error_last_s"] == pytest.approx(e[last].max(), **rel)
    assert m["max_position_error_last_s_m"] == pytest.approx(p[last].max(), **rel)
    assert m["rms_position_error_last_s_m"] == pytest.approx(np.sqrt(np.mean(p[last] ** 2)), **rel)
    assert m["max_abs_tau"] == pytest.approx(np.abs(tau).max(axis=0).tolist(), **rel)
    assert m["max_abs_tau"][:2] == pytest.approx([0.2, 0.2])  # saturated
    assert m["chattering"] == pytest.approx(np.abs(np.diff(tau, axis=0)).sum() / (t[-1] - t[0]), rel=1e-6)
    assert 0 < m["saturation_count"] <= t.size and m["plant"] == ["payload", "saturation"]
    assert m["n_steps"] == t.size == 501 and m["payload_kg"] == 4.0 and m["substeps"] == 4
    assert m["tau_max"] == [0.2, 0.2, 150.0, 10.0] and m["law"] == "inverse_dynamics" and m["resolver"] == "closed_form"
    assert m["gains"]["K_P"] == [2500.0] * 4 and m["gains"]["model"] == "nominal"


def test_payload_found_is_when_the_estimate_stays_within_2_percent(scara):
    from workbench.stages.control import payload_found

    t = np.arange(6) * 0.1
    e = np.zeros(len(scara.pi))
    e[list(scara.pi_names).index("m_l4")] = 1.0  # the flange body's mass: the estimate is its excess
    estimate = np.array([0.0, 3.0, 3.95, 4.1, 3.99, 4.05])  # within 0.08 of 4 kg at 2, out at 3, in from 4 on
    pi_hat = scara.pi + estimate[:, None] * e
    assert payload_found(scara, t, pi_hat, 4.0) == pytest.approx(0.4, abs=1e-15)
    assert payload_found(scara, t, pi_hat[:4], 4.0) is None  # ends outside
    assert payload_found(scara, t, scara.pi + 4.0 * e + 0 * t[:, None], 4.0) == 0.0  # within from the start
