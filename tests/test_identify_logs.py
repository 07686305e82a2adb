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


def _full_rnea(path, robot, values: dict, q, dq, ddq) -> np.ndarray:
    """pinocchio's rnea on the whole file (no reduction): the locked joints at their values
    and at rest, the active joints' torques."""
    import pinocchio as pin

    full = pin.buildModelFromUrdf(str(path))
    data = full.createData()
    Q, V, A = pin.neutral(full), np.zeros(full.nv), np.zeros(full.nv)
    for name, v in values.items():
        Q[full.idx_qs[full.getJointId(name)]] = v
    for j, name in enumerate(robot.joint_names):
        jid = full.getJointId(name)
        Q[full.idx_qs[jid]], V[full.idx_vs[jid]], A[full.idx_vs[jid]] = q[j], dq[j], ddq[j]
    tau = pin.rnea(full, data, Q, V, A)
    return np.array([tau[full.idx_vs[full.getJointId(name)]] for name in robot.joint_names])


def test_chosen_joints_with_the_others_locked_match_pinocchio_on_the_whole_robot():
    """TALOS's first two left-arm joints, the torso pitched and the rest of the arm bent;
    Baxter's left shoulder with its gripper finger locked at 1 cm, whose mimic partner
    (multiplier -1 in the URDF) follows at -1 cm: the reduced robot's inverse dynamics equal
    pinocchio's rnea on the whole, unreduced file at that configuration to 1e-9."""
    from tests.helpers import example_robot_urdf
    from workbench.robots.urdf import load_urdf

    rng = np.random.default_rng(5)
    talos = example_robot_urdf("talos_data/robots/talos_reduced.urdf")
    baxter = example_robot_urdf("baxter_description/urdf/baxter.urdf")
    for path, joints, locked in (
        (talos, ("arm_left_1_joint", "arm_left_2_joint"), {"torso_2_joint": 0.25, "arm_left_4_joint": -1.0}),
        (baxter, ("left_s0", "left_s1"), {"left_e1": 1.0, "l_gripper_l_finger_joint": 0.01}),
    ):
        robot = load_urdf(path, None, joints, locked)
        values = robot.info["locked_at"]
        assert robot.joint_names == joints and all(values[k] == v for k, v in locked.items())
        if path == baxter:
            assert values["l_gripper_r_finger_joint"] == -0.01
        for _ in range(3):
            q, dq, ddq = rng.normal(size=(3, 2))
            want = _full_rnea(path, robot, values, q, dq, ddq)
            assert robot.inverse_dynamics(q, dq, ddq) == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize(
    ("joints", "locked", "message"),
    [
        (("left_s0", "nope"), {}, r"joints\[1\]: .*no joint 'nope'"),
        (("left_s0", "left_s0"), {}, r"joints\[1\]: joint 'left_s0' is named twice"),
        (("left_s0",), {"left_s0": 0.1}, "locked.left_s0: joint 'left_s0' is both identified"),
        (("left_s0",), {"left_s1": 9.0}, r"locked.left_s1: .*limits \[-2.147, 1.047\]"),
        (("left_s0",), {"l_gripper_r_finger_joint": 0.0}, "follows its leader's locked value"),
        (("left_s0", "l_gripper_l_finger_joint"), {}, "cannot be one of a mimic pair: the workbench's symbolic"),
    ],
)
def test_bad_joint_choices_are_one_line(joints, locked, message):
    from tests.helpers import example_robot_urdf
    from workbench.robots.urdf import lock_configuration

    with pytest.raises(WorkbenchError, match=message) as info:
        lock_configuration(example_robot_urdf("baxter_description/urdf/baxter.urdf"), joints, locked)
    assert "\n" not in str(info.value)


@pytest.mark.e2e
def test_the_shipped_talos_arm_log_is_identified_with_the_other_joints_locked(shipped):
    """identify-talos-arm (four joints of 32): friction within 5 % (WLS), the pseudo-inertia
    estimate physical and R^2 > 0.99 on the held-out 20 % per joint, the URDF prior below 0
    on two joints; the summary records the lock, and the written URDF locked alike gives the
    estimate's bodies."""
    from workbench.robots.urdf import load_urdf

    out, summary = shipped("identify-talos-arm")
    s = summary["identify"]
    assert s["joints"] == [f"arm_left_{i}_joint" for i in range(1, 5)]
    assert s["locked_at"]["torso_2_joint"] == 0.25 and s["locked_at"]["head_1_joint"] == 0.0
    wls = s["methods"]["wls"]["joint_terms"]
    assert np.array(wls["viscous"]) == pytest.approx([2.0, 2.0, 1.0, 1.0], rel=0.05)
    assert np.array(wls["coulomb"]) == pytest.approx([1.5, 2.0, 1.0, 1.0], rel=0.05)
    nlp = s["methods"]["pseudo_inertia"]
    assert nlp["violations"] == [] and min(nlp["validation"]["r2"]) > 0.99
    assert sorted(s["prior"]["validation"]["r2"])[1] < 0
    assert s["identified_urdf"]["kept_from_input"] == []
    locked = {
        k: s["locked_at"][k] for k in ("torso_1_joint", "torso_2_joint", *(f"arm_left_{i}_joint" for i in (5, 6, 7)))
    }
    written = load_urdf(out / "identified.urdf", None, tuple(s["joints"]), locked)  # locked alike: the same bodies
    assert written.pi == pytest.approx(np.array(nlp["pi_hat"])[:40], abs=1e-12)


def test_on_a_poorly_excited_panda_log_ols_breaks_physics_and_the_consistent_estimate_does_not(shipped):
    """identify-panda-consistent: OLS and WLS break all seven bodies' pseudo-inertias and
    predict the other file's motion with R^2 below 0 on joints 1, 5 and 7; the pseudo-inertia
    estimate breaks nothing, R^2 > 0.99 on joints 1 to 4 and > 0.4 on every joint."""
    _, summary = shipped("identify-panda-consistent")
    s = summary["identify"]
    assert s["validated_on"].startswith("the validation files")
    for m in ("ols", "wls"):
        e = s["methods"][m]
        assert len(e["violations"]) == 7 and all("pseudo-inertia" in v for v in e["violations"])
        assert max(e["validation"]["r2"][k] for k in (0, 4, 6)) < 0
    nlp = s["methods"]["pseudo_inertia"]
    assert nlp["violations"] == [] and min(nlp["validation"]["r2"][:4]) > 0.99 and min(nlp["validation"]["r2"]) > 0.4


@pytest.mark.e2e
def test_workbench_solve_runs_on_the_written_urdf_and_its_inverse_dynamics_are_the_estimates(log_files):
    """The planar 3R arm identified from a log (rigid bodies only); a problem whose [robot]
    model is the written identified.urdf loads, its robot's inverse dynamics equal the
    pseudo-inertia estimate's to 1e-9 at random states, and `workbench solve` of it predicts
    the held-out samples exactly as the estimate did (its URDF prior = the estimate)."""
    from tests.helpers import PLANAR3R_URDF
    from workbench.cli import main
    from workbench.solve import read

    table = (
        '[robot]\nmodel = "{model}"\n\n[identify]\nmethods = ["{method}"]\n\n[identify.data]\n'
        'files = ["pos.csv", "eff.csv"]\ntime = "time"\ncolumns = {{ q = "j{{index}}_pos", tau = "j{{index}}_cur" }}\n'
        'units = {{ q = "deg", tau = "A" }}\ntorque_constant = [0.5, 0.5, 0.5]\ngear_ratio = [20, 20, 20]\n'
    )
    (log_files / "first.toml").write_text(table.format(model=PLANAR3R_URDF, method="pseudo_inertia"))
    assert main(["identify", str(log_files / "first.toml"), "--out", str(log_files / "a"), "--no-plots"]) == 0
    first = json.loads((log_files / "a" / "summary.json").read_text())["identify"]
    assert first["identified_urdf"]["kept_from_input"] == []
    pi = np.array(first["methods"]["pseudo_inertia"]["pi_hat"])
    (log_files / "second.toml").write_text(table.format(model=log_files / "a" / "identified.urdf", method="ols"))
    robot = read(log_files / "second.toml").robot
    assert robot.pi == pytest.approx(pi, abs=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, dq, ddq = rng.normal(size=(3, 3))
        want = DriveModel.of(robot, DriveTerms()).with_pi(pi).inverse_dynamics(q, dq, ddq)
        assert robot.inverse_dynamics(q, dq, ddq) == pytest.approx(want, abs=1e-9)
    assert main(["solve", str(log_files / "second.toml"), "--out", str(log_files / "b"), "--no-plots"]) == 0
    a = np.loadtxt(log_files / "a" / "validation.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(log_files / "b" / "validation.csv", delimiter=",", skiprows=1)
    assert b[:, 4:7] == pytest.approx(a[:, 7:10], abs=1e-9)  # tau_urdf of the second = tau_pseudo_inertia of the first


@pytest.mark.e2e
def test_an_optimized_excitation_of_a_urdf_arm_is_exported_within_its_limits(tmp_path, capsys):
    """The planar 3R arm's excitation NLP (L-BFGS, the URDF default) lowers the condition
    number and its export starts at q0, holds one period at the rate (both ends), and
    stays within the URDF's position, velocity and torque limits: positions read back,
    differentiated by central differences, torques by pinocchio's rnea. A name outside the
    result folder is one line, exit 2, nothing written."""
    import pinocchio as pin

    from tests.helpers import PLANAR3R_URDF
    from workbench.cli import main

    problem = (
        f'[robot]\nmodel = "{PLANAR3R_URDF}"\n\n[identify]\nmethods = ["ols"]\n\n[identify.excitation]\n'
        'kind = "optimized"\nq0 = [0.0, 0.5, -0.5]\namplitude = [0.7, 1.0, 1.0]\nbase_frequency = 0.2\n'
        'harmonics = 5\nseed = 2\nrate = 200.0\nsamples = 30\nmax_iter = 40\nexport = "{name}"\n'
    )
    (tmp_path / "p.toml").write_text(problem.format(name="../escape.csv"))
    assert main(["identify", str(tmp_path / "p.toml"), "--out", str(tmp_path / "bad"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "identify.excitation.export: expected a CSV file name" in err[0]
    assert not (tmp_path / "bad").exists() and not (tmp_path / "escape.csv").exists()
    (tmp_path / "p.toml").write_text(problem.format(name="arm-excitation.csv"))
    out = tmp_path / "out"
    assert main(["identify", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 0
    ex = json.loads((out / "summary.json").read_text())["identify"]["excitation"]
    assert ex["hessian"] == "limited-memory" and ex["cond"] < ex["cond_random"] / 5
    assert (out / "arm-excitation.csv").read_text().splitlines()[0] == "t,q1,q2,q3"
    rows = np.loadtxt(out / "arm-excitation.csv", delimiter=",", skiprows=1)
    t, q = rows[:, 0], rows[:, 1:]
    assert t.size == 1001 and t[-1] == pytest.approx(5.0) and q[0] == pytest.approx([0.0, 0.5, -0.5], abs=1e-12)
    assert q[-1] == pytest.approx(q[0], abs=1e-9)  # one period, both ends: it closes on itself
    model = pin.buildModelFromUrdf(str(PLANAR3R_URDF))
    data = model.createData()
    qq = np.vstack([q[-2], q, q[1]])
    dq = (qq[2:] - qq[:-2]) / (2 * 0.005)
    ddq = (qq[2:] - 2 * qq[1:-1] + qq[:-2]) / 0.005**2
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    assert np.all(np.abs(dq) <= model.velocityLimit * 1.001)
    tau = np.array([pin.rnea(model, data, q[k], dq[k], ddq[k]) for k in range(t.size)])
    assert np.all(np.abs(tau) <= model.effortLimit * 1.01)


K = np.array([8.0, 5.0, 2.0])  # drive gains [N m per driver unit]


def test_a_drive_gain_is_known_up_to_the_scale_a_payload_or_the_prior_sets(planar3r):
    """Exact efforts u = tau / k: the gains and the parameters scale together, so a prior 1.2
    times the truth gives 1.2 k exactly, and a known payload's log gives k itself (1e-9),
    whatever the prior; neither: refused in one line."""
    from workbench.controllers.plant import Payload, payload_pi
    from workbench.identification.drive import drive_gains

    base = base_parameters(planar3r)
    rng = np.random.default_rng(4)
    q, dq, ddq = rng.normal(size=(3, 300, 3))
    W = base.stacked(planar3r, q, dq, ddq)
    tau = planar3r.inverse_dynamics(q, dq, ddq)
    beta = base.of(planar3r.pi)
    assert drive_gains(W, tau / K, 1.2 * beta, 1e-3) == pytest.approx(1.2 * K, rel=1e-9)
    delta = payload_pi(planar3r, Payload(2.0, np.array([0.05, 0.0, 0.0]))) - planar3r.pi
    tau_L = planar3r.with_pi(delta).inverse_dynamics(q, dq, ddq)
    assert drive_gains(W, tau / K, 1.2 * beta, 0.0, (W, (tau + tau_L) / K, tau_L)) == pytest.approx(K, rel=1e-9)
    with pytest.raises(WorkbenchError, match="only with a known payload or a prior") as info:
        drive_gains(W, tau / K, beta)
    assert "\n" not in str(info.value)


@pytest.fixture(scope="module")
def gain_logs(tmp_path_factory):
    """The planar 3R arm logged in driver units u = tau / k (k = 8, 5, 2), once bare and once
    carrying a known 2 kg payload, simulated by the plant on two random excitations."""
    from tests.helpers import PLANAR3R_URDF
    from workbench import robots
    from workbench.controllers.plant import Payload, Plant
    from workbench.identification.data import simulate_data
    from workbench.identification.excitation import random_excitation

    folder = tmp_path_factory.mktemp("gains")
    robot = robots.load(PLANAR3R_URDF)
    for name, mass, seed in (("bare.csv", 0.0, 2), ("loaded.csv", 2.0, 3)):
        plant = Plant.with_payload(robot, Payload(mass, np.array([0.05, 0.0, 0.0])))
        joints = random_excitation([0.0, 0.5, -0.5], [0.7, 1.0, 1.0], 2 * np.pi * 0.2, 5, seed).sample(500.0)
        d = simulate_data(plant, robot, joints)
        _write(
            folder / name, d.t, ["time", "j1_q", "j2_q", "j3_q", "j1_u", "j2_u", "j3_u"], np.hstack([d.q, d.tau / K])
        )
    return folder


@pytest.mark.e2e
def test_drive_gains_come_from_a_known_payload_or_the_prior_and_are_refused_otherwise(gain_logs, capsys):
    """Efforts in driver units, drive_gain = true: with the 2 kg payload's log (no prior) the
    gains are recovered within 1 % (measured 0.6 %) and the bare log then fits R^2 > 0.999; with the URDF as
    a prior alone, which sets only the common scale, within 5 % (measured 1.1, 1.3, 3.3 %,
    though the prior is the truth: the ratios come from the filtered data); with neither, one
    line, exit 2, nothing written."""
    from tests.helpers import PLANAR3R_URDF
    from workbench.cli import main

    head = (
        f'[robot]\nmodel = "{PLANAR3R_URDF}"\n\n[identify]\nmethods = ["ols"]\n\n[identify.model]\ndrive_gain = true\n'
        '{model}\n[identify.data]\nfiles = ["bare.csv"]\ntime = "time"\n'
        'columns = {{ q = "j{{index}}_q", tau = "j{{index}}_u" }}\ncutoff = 10.0\n{data}'
    )
    payload = 'payload_files = ["loaded.csv"]\npayload = { mass = 2.0, offset = [0.05, 0.0, 0.0] }\n'
    for model, data, source, rel in (("", payload, "payload", 1e-2), ("prior_weight = 1e-3\n", "", "prior", 5e-2)):
        (gain_logs / "p.toml").write_text(head.format(model=model, data=data))
        out = gain_logs / f"out-{source}"
        assert main(["identify", str(gain_logs / "p.toml"), "--out", str(out), "--no-plots"]) == 0
        s = json.loads((out / "summary.json").read_text())["identify"]
        assert s["drive_gain_from"] == source
        assert np.array(s["drive_gain"]) == pytest.approx(K, rel=rel)
        assert min(s["methods"]["ols"]["validation"]["r2"]) > 0.999
    (gain_logs / "p.toml").write_text(head.format(model="", data=""))
    capsys.readouterr()
    assert main(["identify", str(gain_logs / "p.toml"), "--out", str(gain_logs / "bad"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "identify.model.drive_gain: expected a drive gain only with a known payload" in err[-1]
    assert not (gain_logs / "bad").exists()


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
