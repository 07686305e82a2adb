"""Identification from a real robot's logs: the reader (merge, units, gaps, resampling) against
the signals the files were made from, the drive model's regressor against its closed form,
the standard deviations against 200 seeded noise draws, the consistent estimate's bounds,
the written URDF against pinocchio, bad input as one line, and the shipped UR5 log."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.identification.base import base_parameters
from workbench.identification.data import IdentificationData
from workbench.identification.drive import DriveModel, DriveTerms, body_consistent, physical_violations
from workbench.identification.estimate import identify
from workbench.identification.logs import ColumnMap, LogSpec, read_log

JOINTS = ("j1", "j2", "j3")


def _signals(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q (N, 3) [rad] and tau (N, 3) [N m]: slow sines, well inside any cut-off."""
    w = 2 * np.pi * np.array([0.3, 0.5, 0.7])
    return np.sin(np.outer(t, w)), 2.0 * np.cos(np.outer(t, w) + 0.3)


def _write(path, t, names, values, fmt="%.10g"):
    np.savetxt(path, np.column_stack([t, values]), fmt=fmt, delimiter=",", header=",".join(names), comments="")


@pytest.fixture
def log_files(tmp_path):
    """Positions in degrees at uneven 2/3/4 ms steps with a 0.3 s gap, currents [A] in a
    second file with its own times; torque constant x gear ratio = 0.5 x 20 = 10 N m/A."""
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.choice([0.002, 0.003, 0.004], 2000))
    t = t[(t < 2.0) | (t > 2.3)]
    q, _ = _signals(t)
    _write(tmp_path / "pos.csv", t, ["time", *(f"{j}_pos" for j in JOINTS)], np.degrees(q))
    te = np.cumsum(rng.choice([0.002, 0.003, 0.004], 2000)) + 0.001
    _, tau = _signals(te)
    _write(tmp_path / "eff.csv", te, ["time", *(f"{j}_cur" for j in JOINTS)], tau / 10.0)
    return tmp_path


def _spec(folder, **kw) -> LogSpec:
    base = dict(
        files=(folder / "pos.csv", folder / "eff.csv"),
        columns=ColumnMap(q="{joint}_pos", tau="{joint}_cur"),
        time="time",
        units={"q": "deg", "tau": "A"},
        torque_constant=np.full(3, 0.5),
        gear_ratio=np.full(3, 20.0),
        cutoff=10.0,
    )
    return LogSpec(**(base | kw))


def test_a_log_in_two_files_gives_the_signals_it_was_made_from(log_files):
    """Merged on the positions' times, degrees and amps converted, the gap found and the
    log split there, resampled at the median step: q, dq and tau match the closed forms to
    1e-4, 1e-2 and 1e-3 away from the segment ends (the filter's edges). Carried with the
    real timestamps, the filter averages over uneven steps: q is off by velocity x step
    jitter (4.4 rad/s x 3 ms), why resampling is the default."""
    for resample in (True, False):
        log = read_log(_spec(log_files, resample=resample), JOINTS)
        s = log.report["sampling"]
        assert s["uneven"] and s["gap_count"] == 1 and s["gaps"][0]["length_s"] > 0.3
        assert log.report["segments"] == 2
        assert s["handled"].startswith("resampled" if resample else "carried")
        d = log.data
        inner = np.zeros(d.t.size, dtype=bool)
        for k in np.unique(log.segment):
            idx = np.flatnonzero(log.segment == k)
            inner[idx[50:-50]] = True
        t = d.t[inner] + _first_time(log_files)  # the log's times start at 0
        q, tau = _signals(t)
        w = 2 * np.pi * np.array([0.3, 0.5, 0.7])
        dq = np.cos(np.outer(t, w)) * w
        tol = 1e-4 if resample else 2e-2  # carried, the filter runs on sample indices (measured: 3e-5, 1.3e-2)
        assert d.q[inner] == pytest.approx(q, abs=tol)
        assert d.dq[inner] == pytest.approx(dq, abs=100 * tol if resample else 0.1)
        assert d.tau[inner] == pytest.approx(tau, abs=10 * tol if resample else 5e-2)


def _first_time(folder) -> float:
    return float(np.loadtxt(folder / "pos.csv", delimiter=",", skiprows=1, max_rows=1)[0])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(columns=ColumnMap(q="{joint}_position", tau="{joint}_cur")), "no file has the column 'j1_position'"),
        (dict(columns=ColumnMap(q="{joint}_pos", tau="{joint}_pos")), None),  # both in pos.csv: fine, by design
        (dict(units={"q": "grad", "tau": "A"}), "units.q: expected one of"),
        (dict(torque_constant=None), "need a torque_constant"),
        (dict(time="stamp"), "has no time column 'stamp'"),
        (dict(window=(50.0, 60.0)), "keeps no samples"),
        (dict(cutoff=400.0), "Nyquist"),
    ],
)
def test_bad_logs_are_named_in_one_line(log_files, change, message):
    if message is None:
        read_log(_spec(log_files, **change), JOINTS)
        return
    with pytest.raises(WorkbenchError) as info:
        read_log(_spec(log_files, **change), JOINTS)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_files_that_do_not_overlap_or_hold_a_column_twice_or_a_bad_time_are_refused(log_files):
    t = np.arange(100) * 0.01 + 100.0
    _write(log_files / "late.csv", t, ["time", *(f"{j}_cur" for j in JOINTS)], np.zeros((100, 3)))
    _write(log_files / "twice.csv", t, ["time", "j1_cur"], np.zeros((100, 1)))
    back = np.arange(100) * 0.01
    back[50] = back[10]
    _write(log_files / "back.csv", back, ["time", *(f"{j}_cur" for j in JOINTS)], np.zeros((100, 3)))
    (log_files / "nan.csv").write_text("time,j1_cur,j2_cur,j3_cur\n0,1,1,1\nnan,1,1,1\n0.2,1,1,1\n")
    for name, message in (
        ("late.csv", "have no samples within"),
        ("back.csv", "does not increase at line 52"),
        ("nan.csv", "not a number"),
    ):
        with pytest.raises(WorkbenchError, match=message):
            read_log(_spec(log_files, files=(log_files / "pos.csv", log_files / name)), JOINTS)
    with pytest.raises(WorkbenchError, match="is in .*eff.csv and .*twice.csv"):
        read_log(
            _spec(log_files, files=(log_files / "pos.csv", log_files / "eff.csv", log_files / "twice.csv")), JOINTS
        )


def test_the_drive_models_regressor_is_its_closed_form(planar3r):
    """Y_ext pi = rigid-body inverse dynamics + F_v dq + F_c tanh(dq / v_c) + tau_0 + I_a ddq."""
    terms = DriveTerms(viscous=True, coulomb=True, offset=True, armature=True, smoothing=0.05)
    model = DriveModel.of(planar3r, terms)
    rng = np.random.default_rng(1)
    pi = np.concatenate([planar3r.pi, rng.uniform(0.1, 2.0, 12)])
    q, dq, ddq = rng.normal(size=(3, 20, 3))
    Fv, Fc, t0, Ia = pi[30:33], pi[33:36], pi[36:39], pi[39:42]
    want = planar3r.inverse_dynamics(q, dq, ddq) + Fv * dq + Fc * np.tanh(dq / 0.05) + t0 + Ia * ddq
    assert np.einsum("nij,j->ni", model.regressor(q, dq, ddq), pi) == pytest.approx(want, abs=1e-10)
    assert model.with_pi(pi).inverse_dynamics(q, dq, ddq) == pytest.approx(want, abs=1e-10)
    # joint 1's armature and everything turning about joint 1's axis only (ddq1) make one base
    # parameter; the other joints' armatures stand alone (their rotors sit on the base)
    base = base_parameters(model)
    assert "q1.I_zz + 0.25 q2.m + 0.25 q3.m + q1.armature" in base.names
    assert {"q2.armature", "q3.armature", "q1.coulomb", "q3.offset"} <= set(base.names)


@pytest.fixture(scope="module")
def friction_case(planar3r):
    """The planar 3R arm with friction and offsets, its base regressor at 300 random
    states built once, and the true base parameters."""
    terms = DriveTerms(viscous=True, coulomb=True, offset=True, smoothing=0.05)
    model = DriveModel.of(planar3r, terms)
    rng = np.random.default_rng(5)
    q, dq, ddq = rng.uniform(-2, 2, (3, 300, 3))
    truth = model.pi.copy()
    truth[30:] = np.concatenate([[0.5, 0.3, 0.2], [1.0, 0.6, 0.4], [0.2, -0.1, 0.05]])
    base = base_parameters(model)
    W = base.stacked(model, q, dq, ddq)
    data = IdentificationData(t=np.arange(300) * 0.01, q=q, dq=dq, ddq=ddq, tau=np.zeros((300, 3)))
    return model, base, W, data, truth


def test_the_standard_deviations_cover_the_true_error_in_200_seeded_runs(friction_case):
    """Noise of 0.05, 0.1 and 0.02 N m per joint: every base parameter's OLS and WLS error
    lies within 3 std in at least 95 % of 200 seeded runs (for a Gaussian, 99.7 %)."""
    model, base, W, data, truth = friction_case
    beta = base.of(truth)
    clean = (W @ beta).reshape(300, 3)
    sigma = np.array([0.05, 0.1, 0.02])
    inside = {"ols": np.zeros(base.rank), "wls": np.zeros(base.rank)}
    for seed in range(200):
        tau = clean + np.random.default_rng(seed).normal(size=clean.shape) * sigma
        result = identify(model, data, ("ols", "wls"), base, W=W, tau=tau)
        for m, e in result.estimates.items():
            inside[m] += np.abs(e.beta - beta) <= 3 * e.std
    for m, count in inside.items():
        assert count.min() / 200 >= 0.95, (m, count.min())


def test_the_consistent_estimate_keeps_friction_and_bodies_physical(friction_case):
    """Noisy data pushed towards negative friction: the OLS estimate's violations are listed,
    the pseudo-inertia estimate has none (friction >= 0, every pseudo-inertia PD)."""
    model, base, W, data, truth = friction_case
    truth = truth.copy()
    truth[30:33] = [0.0, 1e-3, 0.0]  # no viscous friction: noise makes some OLS values negative
    tau = (W @ base.of(truth)).reshape(300, 3) + np.random.default_rng(0).normal(0, 0.5, (300, 3))
    result = identify(model, data, ("ols", "pseudo_inertia"), base, W=W, tau=tau, prior_weight=1e-4)
    ols, nlp = result.estimates["ols"].pi_hat, result.estimates["pseudo_inertia"].pi_hat
    assert physical_violations(model, ols)  # the prior's split of a fitted combination is no body
    assert physical_violations(model, nlp) == []
    assert np.all(model.term(nlp, "viscous") >= -1e-9) and np.all(model.term(nlp, "coulomb") >= -1e-9)
    assert body_consistent(model.robot, nlp[:30]).all()


def test_the_written_urdf_reproduces_the_estimates_torques(tmp_path):
    """The Panda (fingers locked into link 7's body): every body replaced by a consistent
    pi, pinocchio's rnea on the written file (reduced alike) gives the workbench's inverse
    dynamics of that pi to 1e-9."""
    import pinocchio as pin

    from tests.helpers import example_robot_urdf
    from workbench import robots
    from workbench.identification.urdf_out import identified_urdf

    robot = robots.load(example_robot_urdf("panda_description/urdf/panda.urdf"))
    rng = np.random.default_rng(2)
    pi = robot.pi * np.repeat(1 + rng.random(robot.n), 10)  # each body scaled: still physical
    assert body_consistent(robot, pi).all()
    text, done = identified_urdf(robot, pi, np.ones(robot.n, dtype=bool))
    assert done == list(robot.joint_names)
    (tmp_path / "panda.urdf").write_text(text)
    model = pin.buildModelFromUrdf(str(tmp_path / "panda.urdf"))
    locked = [model.getJointId(n) for n in robot.info["locked_joints"]]
    model = pin.buildReducedModel(model, locked, pin.neutral(model))
    data = model.createData()
    for _ in range(5):
        q, dq, ddq = rng.normal(size=(3, robot.n))
        want = robot.with_pi(pi).inverse_dynamics(q, dq, ddq)
        assert pin.rnea(model, data, q, dq, ddq) == pytest.approx(want, abs=1e-9)


@pytest.mark.e2e
def test_the_shipped_ur5_log_recovers_friction_and_writes_a_physical_urdf(tmp_path, capsys):
    """identify-ur5-log: three files merged, one drop-out found; the Coulomb friction of
    every joint within 3 % and the viscous within 15 % of the generator's (WLS); the
    pseudo-inertia estimate breaks no constraint and predicts the held-out 20 % with R^2
    > 0.95 per joint where the URDF prior (no payload, no friction) has R^2 < 0.1; its
    URDF through pinocchio's rnea plus the joint terms gives its torques to 1e-9."""
    import pinocchio as pin

    from workbench.cli import main
    from workbench.problem import SHIPPED
    from workbench.robots import load

    out = tmp_path / "out"
    assert main(["identify", str(SHIPPED / "identify-ur5-log.toml"), "--out", str(out), "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())["identify"]
    assert s["log"]["sampling"]["gap_count"] == 1 and s["log"]["sampling"]["uneven"]
    wls = s["methods"]["wls"]["joint_terms"]
    assert np.array(wls["coulomb"]) == pytest.approx([4.0, 5.0, 3.0, 1.0, 0.8, 0.8], rel=0.03)
    assert np.array(wls["viscous"]) == pytest.approx([3.0, 3.0, 2.0, 0.4, 0.4, 0.3], rel=0.15)
    nlp = s["methods"]["pseudo_inertia"]
    assert nlp["violations"] == [] and s["methods"]["ols"]["violations"]
    assert min(nlp["validation"]["r2"]) > 0.95 and max(s["prior"]["validation"]["r2"]) < 0.1
    robot = load("example-robot-data:ur_description/urdf/ur5_robot.urdf")
    model = DriveModel.of(robot, DriveTerms(viscous=True, coulomb=True, offset=True, smoothing=0.01))
    pi = np.array(nlp["pi_hat"])
    written = pin.buildModelFromUrdf(str(out / "identified.urdf"))
    data = written.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, dq, ddq = rng.normal(size=(3, 6))
        got = pin.rnea(written, data, q, dq, ddq) + model.joint_torque(pi, dq, ddq)
        assert got == pytest.approx(model.with_pi(pi).inverse_dynamics(q, dq, ddq), abs=1e-9)


@pytest.mark.e2e
def test_a_bad_log_table_is_one_line_and_exit_2_before_any_stage_runs(log_files, capsys):
    """Each as the table is read: one line naming the key, status 2, nothing written."""
    from tests.helpers import PLANAR3R_URDF
    from workbench.cli import main

    good = (
        f'[robot]\nmodel = "{PLANAR3R_URDF}"\n\n[identify]\nmethods = ["ols"]\n\n[identify.data]\n'
        'files = ["pos.csv", "eff.csv"]\ntime = "time"\ncolumns = {{ q = "{{joint}}_pos", tau = "{{joint}}_cur" }}\n'
        'units = {{ q = "deg", tau = "{unit}" }}\ntorque_constant = [0.5, 0.5, 0.5]\n{extra}'
    )
    for unit, extra, message in (
        ("amps", "", "identify.data.units.tau: expected one of"),
        ("A", "window = [5.0, 1.0]\n", "identify.data.window: expected [t0, t1]"),
        ("A", "decimate = 0\n", "identify.data.decimate: expected an integer >= 1"),
        ("A", "gear_ratio = [1, 1]\n", "identify.data.gear_ratio: expected a list of 3 numbers"),
    ):
        path = log_files / "bad.toml"
        path.write_text(good.format(unit=unit, extra=extra))
        out = log_files / "out"
        assert main(["identify", str(path), "--out", str(out), "--no-plots"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
        assert not out.exists()


@pytest.mark.e2e
def test_a_consistent_fit_a_short_log_cannot_condition_says_so_not_that_the_bounds_conflict(tmp_path, capsys):
    """The shipped UR5 log cut to its first 149 samples: proxqp stops at its iteration limit
    on the bounded fit (the default bounds always hold somewhere), and the line says that,
    with the fit's condition number, where it once asked whether the bounds were consistent."""
    from workbench.cli import main
    from workbench.problem import SHIPPED

    for name in ("positions", "velocities", "currents"):
        lines = (SHIPPED / f"ur5-{name}.csv").read_text().splitlines()[:150]
        (tmp_path / f"ur5-{name}.csv").write_text("\n".join(lines) + "\n")
    text = (SHIPPED / "identify-ur5-log.toml").read_text()
    (tmp_path / "p.toml").write_text(text.replace('"wls", "pseudo_inertia"', '"wls", "consistent"'))
    assert main(["identify", str(tmp_path / "p.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "PROXQP_MAX_ITER_REACHED" in err and "did not converge" in err and "bounds" not in err, err
    cond = float(err.split("fit is ")[1].split()[0])
    assert cond > 1e10, err  # a fit that eps_abs = 1e-10 cannot resolve
    assert not (tmp_path / "out").exists()
