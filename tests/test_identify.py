"""Batch identification: base parameters against the SCARA's structure and pinocchio's
regressor, estimators against exact and noisy data, the payload, bad input."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.helpers import random_states
from workbench.controllers.plant import Payload, Plant
from workbench.errors import WorkbenchError
from workbench.identification.base import base_parameters
from workbench.identification.data import differentiated, simulate_data
from workbench.identification.estimate import identify
from workbench.identification.excitation import random_excitation

Q0 = np.array([0.0, 1.2, 0.45, 0.0])
AMPLITUDE = np.array([1.0, 1.0, 0.2, 2.0])
NOISE_TAU = np.array([0.05, 0.05, 0.5, 0.005])


@functools.cache
def excitation():
    return random_excitation(Q0, AMPLITUDE, 2 * np.pi / 5, 5, seed=1).sample(500.0)


def test_base_parameters_follow_from_the_scara_structure(scara):
    """Every joint axis is vertical, so: first moments along z (m_l3*l3, m_l4*l4) and what
    sits on the base or on joint 1's axis (m_m1, m_l1, m_l1*l1 beyond its inertia) move no
    torque; m_l3, m_l4 and m_m4 all translate with d3 on one vertical axis at the end of
    link 2, so their columns are equal and they form one base parameter, with weight 1
    each; the rotors of joints 2-4 are the only terms with their k_r patterns. 20 - 5 zero
    columns - 7 dependencies = 8."""
    base = base_parameters(scara)
    assert base.rank == 8
    assert set(base.unidentifiable) == {"m_l1", "m_l1*l1", "m_l3*l3", "m_l4*l4", "m_m1"}
    assert "m_l3 + m_l4 + m_m4" in base.names
    for rotor in ("I_m2", "I_m3", "I_m4", "I_l4"):
        assert rotor in base.names  # alone
    q, dq, ddq = random_states(scara, 20, seed=9)
    Y = scara.regressor(q, dq, ddq)
    pi = np.random.default_rng(3).uniform(0.1, 2.0, scara.pi.size)
    assert base.regressor(Y) @ base.of(pi) == pytest.approx(Y @ pi, rel=1e-12, abs=1e-10)  # entries up to 3e5


def test_urdf_regressor_is_pinocchios_joint_torque_regressor(scara_urdf, planar3r):
    import pinocchio as pin

    for robot in (scara_urdf, planar3r):
        model = pin.buildModelFromUrdf(robot.info["urdf"])
        data = model.createData()
        q, dq, ddq = random_states(robot, 5, seed=4)
        for k in range(5):
            want = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
            assert robot.regressor(q[k], dq[k], ddq[k]) == pytest.approx(want, abs=1e-10)
        base = base_parameters(robot)
        assert base.rank < robot.pi.size and base.rank == np.linalg.matrix_rank(
            robot.regressor(*random_states(robot, 100, seed=5)).reshape(-1, robot.pi.size)
        )


def test_exact_data_recover_the_base_parameters_with_every_estimator(scara):
    for payload in (0.0, 4.0):
        plant = Plant.with_payload(scara, Payload(payload))
        data = simulate_data(plant, scara, excitation())
        result = identify(scara, data)
        truth = result.base.of(plant.robot.pi)
        for e in result.estimates.values():
            assert e.beta == pytest.approx(truth, rel=1e-8)
            Y = scara.regressor(data.q, data.dq, data.ddq)
            assert result.base.regressor(Y) @ e.beta == pytest.approx(Y @ e.pi_hat, abs=1e-9)
            assert scara.with_pi(e.pi_hat).inverse_dynamics(data.q, data.dq, data.ddq) == pytest.approx(
                data.tau, abs=1e-7
            )
    # the payload moves only the combination that holds m_l4, by its mass
    nominal = result.base.of(scara.pi)
    moved = result.base.of(plant.robot.pi) - nominal
    k = result.base.names.index("m_l3 + m_l4 + m_m4")
    assert moved[k] == pytest.approx(4.0) and np.count_nonzero(np.abs(moved) > 1e-12) == 1


def test_noisy_data_std_covers_the_error_and_wls_beats_ols(scara):
    """Over four seeds, the WLS truth lies within 3 std for at least 90 % of the base
    parameters; joints whose torque noise differs by two decades favour WLS over OLS."""
    plant = Plant.with_payload(scara, Payload(0.0))
    truth = base_parameters(scara).of(scara.pi)
    covered, wins = [], 0
    for seed in range(4):
        data = simulate_data(plant, scara, excitation(), noise_q=1e-6, noise_tau=NOISE_TAU, cutoff=20.0, seed=seed)
        result = identify(scara, data, ("ols", "wls"))
        wls, ols = result.estimates["wls"], result.estimates["ols"]
        covered += list(np.abs(wls.beta - truth) <= 3 * wls.std)
        err = lambda e: np.linalg.norm((e.beta - truth) / truth)  # noqa: E731
        wins += err(wls) < err(ols)
    assert np.mean(covered) >= 0.9
    assert wins >= 3


@pytest.fixture(scope="module")
def clean_log(scara):
    """The SCARA's exact log of excitation() (positions at the samples, torques held over
    each 2 ms period), from which the tests below measure with their own noise."""
    return simulate_data(Plant.with_payload(scara, Payload(0.0)), scara, excitation())


def test_a_held_torque_goes_with_the_states_in_the_middle_of_its_period(scara, clean_log):
    """Noise-free positions differentiated: with the states at the middle of each period the
    torque was held over, every base parameter within 0.02 % (measured: 0.011 %, I_m2);
    central differences at the samples are half a period late and move I_m2 by 2.6 %."""
    log = clean_log
    truth = base_parameters(scara).of(scara.pi)
    held = identify(scara, differentiated(log.t, log.q, log.tau, 20.0, "held"), ("wls",))
    sampled = identify(scara, differentiated(log.t, log.q, log.tau, 20.0, "sampled"), ("wls",))
    assert held.estimates["wls"].beta == pytest.approx(truth, rel=2e-4)
    k = held.base.names.index("I_m2")
    assert abs(sampled.estimates["wls"].beta[k] / truth[k] - 1) > 0.02


def test_the_bootstrap_std_covers_the_error_that_differentiated_noise_makes(scara, clean_log):
    """Positions with 1e-4 rad (m) of noise, filtered and differentiated, over three seeds:
    every OLS and WLS base parameter within 3 bootstrap std of the truth; the least
    squares' own std (white residuals, an exact regressor) puts I_m3 beyond 10 of its std,
    its ddq3 column attenuated by the noise differentiation carries into it."""
    from workbench.identification.uncertainty import bootstrap_std

    log = clean_log
    truth = base_parameters(scara).of(scara.pi)
    worst_boot, worst_residual = 0.0, 0.0
    for seed in range(3):
        rng = np.random.default_rng(seed)
        q = log.q + rng.normal(0.0, 1e-4, log.q.shape)
        data = differentiated(log.t, q, log.tau + rng.normal(size=log.tau.shape) * NOISE_TAU, 20.0, "held")
        result = identify(scara, data, ("ols", "wls"))
        std = bootstrap_std(scara, data, result, draws=15, seed=seed)
        for m, e in result.estimates.items():
            worst_boot = max(worst_boot, float(np.max(np.abs(e.beta - truth) / std[m])))
            worst_residual = max(worst_residual, float(np.max(np.abs(e.beta - truth) / e.std)))
    assert worst_boot <= 3.0
    assert worst_residual > 10.0


def test_bounded_estimate_holds_its_bounds_and_bad_input_is_named(scara):
    plant = Plant.with_payload(scara, Payload(0.0))
    data = simulate_data(plant, scara, excitation(), noise_tau=NOISE_TAU, seed=5)
    result = identify(scara, data, ("consistent",))
    pi_hat = result.estimates["consistent"].pi_hat
    from workbench.identification.estimate import physical

    assert np.all(pi_hat[physical(scara)] >= -1e-9)
    lb, ub = np.full(20, -np.inf), np.full(20, np.inf)
    lb[3], ub[3] = 2.0, 1.0
    with pytest.raises(WorkbenchError, match="bounds exclude every value of m_l4"):
        identify(scara, data, ("consistent",), bounds=(lb, ub))
    with pytest.raises(WorkbenchError, match="expected one of"):
        identify(scara, data, ("ridge",))
    from dataclasses import replace as dc_replace

    few = dc_replace(data, t=data.t[:2], q=data.q[:2], dq=data.dq[:2], ddq=data.ddq[:2], tau=data.tau[:2])
    with pytest.raises(WorkbenchError, match="2 samples give 8 equations for 8 base parameters"):
        identify(scara, few)
    still = random_excitation(Q0, [1e-9, 1e-9, 0.2, 1e-9], 2 * np.pi / 5, 5, seed=1).sample(500.0)  # d3 alone moves
    with pytest.raises(WorkbenchError, match="do not excite the base parameters"):
        identify(scara, simulate_data(plant, scara, still))


@pytest.mark.e2e
def test_identify_command_writes_the_results_and_refuses_bad_tables(tmp_path, capsys):
    import json

    from tests.helpers import PROBLEMS
    from workbench.cli import main

    out = tmp_path / "id"
    assert main(["identify", str(PROBLEMS / "identify-payload.toml"), "--out", str(out), "--no-plots"]) == 0
    table = capsys.readouterr().out
    assert "m_l3 + m_l4 + m_m4" in table and "rank 8" in table
    summary = json.loads((out / "summary.json").read_text())["identify"]
    assert summary["rank"] == 8 and summary["payload_kg"] == 4.0
    k = summary["base_parameters"].index("m_l3 + m_l4 + m_m4")
    assert summary["methods"]["wls"]["beta"][k] == pytest.approx(8.0, rel=1e-8)
    assert max(summary["methods"]["ols"]["validation_rms"]) < 1e-6  # exact data: the stairway is predicted
    assert all(m["base_error_percent"] < 1e-6 for m in summary["methods"].values())  # and the parameters found
    # the adaptive controller (adaptive-diagonal) found the same 4 kg in the same combination online
    assert abs(summary["adaptive"]["relative_error"][k]) < 1e-6 and summary["adaptive"]["beta"][k] == pytest.approx(8.0)
    assert {p.name for p in out.iterdir()} >= {"excitation.csv", "parameters.csv", "validation.csv"}
    import csv

    rows = list(csv.DictReader((out / "parameters.csv").open()))
    assert [r["kind"] for r in rows] == ["base"] * 8 + ["pi"] * 20
    assert rows[k]["combination"] == "m_l3 + m_l4 + m_m4" and float(rows[k]["wls"]) == pytest.approx(8.0, rel=1e-8)
    pi_rows = {r["name"]: r for r in rows[8:]}
    assert float(pi_rows["m_l4"]["true"]) == pytest.approx(5.0)  # 1 kg + the payload, in the plant's pi
    text = (PROBLEMS / "identify-noise-free.toml").read_text()
    for old, new, message in (
        (
            "amplitude = [0.5, 1.0, 0.2, 2.0]",
            "amplitude = [0.5, 1.0, 0.5, 2.0]",
            "identify.excitation.amplitude: expected an excitation inside the joint limits: joint d3",
        ),
        (
            'methods = ["ols", "wls", "consistent"]',
            'methods = ["ols", "lasso"]',
            "identify.methods[1]: expected one of",
        ),
        (
            "seed = 1",
            "seed = 1\n[identify.data]\ncutoff = 600",
            "identify.data.cutoff: expected a cut-off below the Nyquist frequency",
        ),
        (
            "seed = 1",
            'seed = 1\n[identify.data]\ntorque = "zoh"',
            "identify.data.torque: expected one of 'held', 'sampled'",
        ),
        (
            'methods = ["ols", "wls", "consistent"]',
            'methods = ["ols", "wls", "consistent"]\nbootstrap = -1',
            "identify.bootstrap: expected",
        ),
    ):
        assert old in text, old
        path = tmp_path / "p.toml"
        path.write_text(text.replace(old, new))
        assert main(["identify", str(path), "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
        assert not (tmp_path / "bad").exists()
    assert main(["identify", str(PROBLEMS / "manipulability.toml"), "--out", str(tmp_path / "m")]) == 2
    assert "identify: expected an [identify] table" in capsys.readouterr().err


def test_optimized_excitation_is_better_conditioned_than_its_random_start(scara):
    from workbench.identification.excitation import check_limits, optimal_excitation, regressor_cond

    base = base_parameters(scara)
    start = random_excitation(Q0, AMPLITUDE, 2 * np.pi / 5, 5, seed=1)
    design = optimal_excitation(
        scara, base, start, scara.limits, "cond", samples=40, margin=0.15, max_iter=40, rate=200.0
    )
    dense = design.excitation.sample(200.0)
    assert design.cond == pytest.approx(regressor_cond(scara, base, dense))
    assert (
        design.cond < 0.7 * design.cond_random == pytest.approx(0.7 * regressor_cond(scara, base, start.sample(200.0)))
    )
    check_limits(scara, dense, scara.limits, "x")  # within every limit at the data's rate
    assert np.abs(dense.dq[0]).max() < 1e-9 and np.abs(dense.ddq[0]).max() < 1e-9  # at rest at the start
    with pytest.raises(WorkbenchError, match="breaks joint d3's torque limit at t = 0.000 s") as exc:
        check_limits(scara, dense, replace_tau(scara.limits, 3, 1.0), "identify.excitation")
    assert exc.value.key == "identify.excitation"


def replace_tau(limits, j: int, value: float):
    from dataclasses import replace

    tau = limits.tau_max.copy()
    tau[j - 1] = value
    return replace(limits, tau_max=tau)


def test_the_csv_path_gives_the_in_memory_estimate_and_refuses_bad_files(scara, tmp_path):
    from workbench.identification.data import IdentificationData, read_csv
    from workbench.results import write_series
    from workbench.stages.base import Series

    plant = Plant.with_payload(scara, Payload(0.0))
    data = simulate_data(plant, scara, excitation(), noise_tau=NOISE_TAU, seed=7)
    cols = ("t", *(f"{p}{i}" for p in ("q", "dq", "ddq", "tau") for i in range(1, 5)))
    path = tmp_path / "d.csv"
    write_series(path, Series(cols, np.column_stack([data.t, data.q, data.dq, data.ddq, data.tau])))
    back = read_csv(path, 4, 20.0)
    a, b = identify(scara, data, ("wls",)), identify(scara, back, ("wls",))
    assert b.estimates["wls"].beta == pytest.approx(a.estimates["wls"].beta, rel=1e-6)  # 10 digits in the file
    assert isinstance(back, IdentificationData)
    text = path.read_text().splitlines()
    cases = {
        "missing": ("\n".join([text[0].replace("tau2", "torque2"), *text[1:]]), "lacks the columns tau2"),
        "nan": (
            "\n".join([text[0], text[1], text[2].replace(text[2].split(",")[3], "nan", 1), *text[3:]]),
            "row 3 holds a value that is not a number",
        ),
        "time": ("\n".join([text[0], text[2], text[1], *text[3:]]), "time does not increase at row 3"),
        "short": ("\n".join(text[:5]).replace(",dq1", ",xdq1"), "too few to differentiate"),
        "one-row": ("\n".join(text[:2]).replace(",dq1", ",xdq1"), "1 samples are too few to differentiate"),
        "text": (
            "\n".join([text[0], text[1].replace(text[1].split(",")[2], "abc", 1), *text[2:]]),
            "not a CSV of numbers with a header line",
        ),
        "header": ("\n".join([text[0] + ",extra", *text[1:]]), "18 names in the header, 17 values a row"),
    }
    for name, (body, message) in cases.items():
        bad = tmp_path / f"{name}.csv"
        bad.write_text(body + "\n")
        with pytest.raises(WorkbenchError, match=message) as exc:
            read_csv(bad, 4, 20.0)
        assert exc.value.key == "csv" and str(bad) in str(exc.value)
    with pytest.raises(WorkbenchError, match="expected an existing CSV file") as exc:
        read_csv(tmp_path / "none.csv", 4, 20.0)
    assert exc.value.key == "csv"


@pytest.mark.e2e
def test_pseudo_inertia_estimate_makes_every_body_physical(tmp_path, capsys):
    """identify-urdf: the same base parameters from every method, but only the log-Cholesky
    estimate has positive definite pseudo-inertias (the planar arm's prior split does not)."""
    import json

    from tests.helpers import PROBLEMS
    from workbench.cli import main

    out = tmp_path / "u"
    assert main(["identify", str(PROBLEMS / "identify-urdf.toml"), "--out", str(out), "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())["identify"]
    truth = np.array(s["true_base"])
    for m in ("ols", "wls", "pseudo_inertia"):
        assert np.abs(np.array(s["methods"][m]["beta"]) - truth).max() < 1e-8 * np.abs(truth).max()
    assert min(s["methods"]["pseudo_inertia"]["min_pseudo_inertia_eigenvalue"]) > 0
    assert min(s["methods"]["ols"]["min_pseudo_inertia_eigenvalue"]) < 0
    assert s["rank"] == 7 and len(s["methods"]["ols"]["pi_hat"]) == 30


def test_pseudo_inertia_needs_ten_parameters_a_body(scara):
    plant = Plant.with_payload(scara, Payload(0.0))
    data = simulate_data(plant, scara, excitation())
    with pytest.raises(WorkbenchError, match="ten standard parameters of each body"):
        identify(scara, data, ("pseudo_inertia",))


@pytest.mark.parametrize(
    ("table", "key", "extra"),
    [
        ("identify.data", "csv", ""),
        ("identify.validation", "plan", "\n[identify.data]\ncsv = 'd.csv'\n"),
        ("identify.validation", "adaptive", "\n[identify.data]\ncsv = 'd.csv'\n"),
    ],
)
def test_named_files_are_confined_like_from_and_never_quoted(tmp_path, capsys, table, key, extra):
    """A file outside the problem's folder, the shipped problems and --include is refused
    (naming the key), and a file inside that is no CSV is refused without its content."""
    from workbench.cli import main

    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "token.csv").write_text("hunter2-the-password\n1,2\n")
    folder = tmp_path / "p"
    folder.mkdir()
    (folder / "d.csv").write_text("hunter2-the-password,x\nsecret-value,1\n")
    head = "[identify]\nmethods = ['ols']\n"
    for name, body in {
        "outside": f"{head}\n[{table}]\n{key} = '../secret/token.csv'\n",
        "absolute": f"{head}\n[{table}]\n{key} = '{secret / 'token.csv'}'\n",
    }.items():
        path = folder / f"{name}.toml"
        path.write_text(body + (extra if table != "identify.data" else ""))
        assert main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{table}.{key}" in err[0] and "workbench solve --include" in err[0], err
        assert "hunter2" not in err[0]
        assert main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--include", str(secret)]) == 2
        err = capsys.readouterr().err
        assert "--include" not in err and "hunter2" not in err  # allowed now: it fails as no problem or CSV
    if table == "identify.data":
        (folder / "inside.toml").write_text(f"{head}\n[identify.data]\ncsv = 'd.csv'\n")
        assert main(["solve", str(folder / "inside.toml"), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("workbench: error:") and "line 2, column 1 is not a number" in err[-1], err
        assert "hunter2" not in err[-1] and "secret-value" not in err[-1]
    assert not (tmp_path / "out").exists()


UR5_MODEL = "example-robot-data:ur_description/urdf/ur5_robot.urdf"


@pytest.fixture(scope="module")
def ur5_log(ur5, tmp_path_factory):
    """(folder, data, truth): a UR5 log made by the workbench, noise free (its plant's own dq
    and ddq, no filter), of a random excitation of 4 s at 200 Hz (801 samples), written with
    every digit as ``t, q1..q6, dq1..dq6, ddq1..ddq6, tau1..tau6`` (ur5.csv), and the true
    base parameters of its plant."""
    plant = Plant.with_payload(ur5, Payload(0.0))
    q0 = np.array([0.0, -1.2, 1.0, -1.0, 1.2, 0.0])
    joints = random_excitation(q0, np.full(6, 0.8), 2 * np.pi / 4.0, 4, seed=3).sample(200.0)
    assert np.all((joints.q > ur5.limits.q_min) & (joints.q < ur5.limits.q_max))
    data = simulate_data(plant, ur5, joints)
    folder = tmp_path_factory.mktemp("ur5")
    cols = ("t", *(f"{p}{i}" for p in ("q", "dq", "ddq", "tau") for i in range(1, 7)))
    table = np.column_stack([data.t, data.q, data.dq, data.ddq, data.tau])
    np.savetxt(folder / "ur5.csv", table, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")
    return folder, data, base_parameters(ur5).of(plant.robot.pi)


def ur5_problem(folder, name: str, csv: str = "ur5.csv", extra: str = "") -> str:
    """The path of a problem ``name``.toml in ``folder`` that identifies the UR5 from ``csv``."""
    path = folder / f"{name}.toml"
    path.write_text(f'[robot]\nmodel = "{UR5_MODEL}"\n\n[identify]\n\n[identify.data]\ncsv = "{csv}"\n{extra}')
    return str(path)


@pytest.mark.e2e
def test_a_urdf_robots_csv_is_fitted_on_its_first_80_percent_and_validated_on_the_rest(ur5, ur5_log, capsys):
    """The UR5 (no closed-form IK) from a CSV: the first 80 % of the log (640 of 801 samples)
    give the true base parameters to 1e-8 relative (1e-10 absolute for those that are 0: its
    URDF's inertias are diagonal), and the torques of the held-out last 20 % (161 samples,
    time-contiguous) are predicted to 1e-9 N m (measured: 4e-11 relative, 1e-12 N m)."""
    import csv
    import json

    from workbench.cli import main

    folder, data, truth = ur5_log
    out = folder / "out"
    assert main(["identify", ur5_problem(folder, "ur5"), "--out", str(out), "--no-plots"]) == 0
    assert "identify: estimating on the first 80 % of the log" in capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())["identify"]
    assert s["validated_on"] == "the last 20 % of the log (held out)"
    assert (s["fit_samples"], s["validation_samples"]) == (640, 161) and data.t.size == 801
    assert s["base_parameters"] == list(base_parameters(ur5).names) and s["rank"] == len(truth)
    assert set(s["methods"]) == {"ols", "wls", "consistent"}
    for m, e in s["methods"].items():
        assert np.array(e["beta"]) == pytest.approx(truth, rel=1e-8, abs=1e-10), m
        assert len(e["validation_rms"]) == len(e["validation_max"]) == 6
        assert max(e["validation_max"]) < 1e-9 and max(e["validation_rms"]) <= max(e["validation_max"]), m
    read = lambda name: list(csv.DictReader((out / name).open()))  # noqa: E731
    fitted, held = read("excitation.csv"), read("validation.csv")
    assert [float(r["t"]) for r in fitted] == pytest.approx(data.t[:640], abs=1e-12)
    assert [float(r["t"]) for r in held] == pytest.approx(data.t[640:], abs=1e-12)
    tau = np.array([[float(r[f"tau{j}"]) for j in range(1, 7)] for r in held])
    wls = np.array([[float(r[f"tau{j}_wls"]) for j in range(1, 7)] for r in held])
    assert tau == pytest.approx(data.tau[640:], rel=1e-8, abs=1e-9)
    assert wls == pytest.approx(tau, abs=1e-6)  # the file's 9 digits of torques up to 150 N m


def test_a_bad_csv_fails_as_the_table_is_read(ur5_log, capsys):
    """Before any stage runs ("identify: running" is the first progress line), with one
    line naming the key and never the file's content; keys that only make simulated data
    are refused beside a CSV."""
    from workbench.cli import main

    folder, _, _ = ur5_log
    lines = (folder / "ur5.csv").read_text().splitlines()
    row = lines[2].split(",")
    (folder / "broken.csv").write_text("\n".join([*lines[:2], ",".join([row[0], "s3cr3t", *row[2:]]), *lines[3:]]))
    (folder / "short.csv").write_text("\n".join(lines[:6]) + "\n")
    for csv, extra, message in (
        ("broken.csv", "", f"identify.data.csv: {folder / 'broken.csv'}: not a CSV of numbers with a header line"),
        ("broken.csv", "", "(line 3, column 2 is not a number)"),
        ("short.csv", "", "5 samples are too few to fit on some and hold the last 20 % out for validation"),
        ("none.csv", "", "identify.data.csv: expected an existing CSV file"),
        ("ur5.csv", "noise_q = 1e-4\n", "identify.data.noise_q: expected no noise_q beside csv"),
        ("ur5.csv", "seed = 3\n", "identify.data.seed: expected no seed beside csv"),
    ):
        out = folder / "bad"
        problem = ur5_problem(folder, "bad", csv, extra)
        assert main(["identify", problem, "--out", str(out), "--no-plots"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("workbench: error:") and message in err[0], err
        assert "s3cr3t" not in err[0] and not out.exists()


def test_the_scara_from_a_csv_is_still_validated_on_the_stairway(shipped):
    """identify-csv (the SCARA has a closed-form IK): fitted on all of its 1251 samples (1250
    rows: the states in the middle of each period its torque is held over) and
    validated on the stairway tracked by the true plant (30001 samples at 1 kHz), with the
    4 kg payload found as the problem file says (WLS: 8.00001 kg)."""
    _, summary = shipped("identify-csv")
    s = summary["identify"]
    assert s["validated_on"] == "the plan of stairway"
    assert (s["fit_samples"], s["validation_samples"]) == (1250, 30001)
    k = s["base_parameters"].index("m_l3 + m_l4 + m_m4")
    assert s["methods"]["wls"]["beta"][k] == pytest.approx(8.0, abs=2e-5)
