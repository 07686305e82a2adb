"""CLIK laws and resolvers against closed forms, each other, and the report's observations."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from fixtures import PROBLEMS, held, planar3r, scara, scara_q0, stairway_task, truncated
from workbench.cli import main
from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.ik import Damping, IKConfig, QPOptions, build_ik_qp, joint_bounds, solve_clik
from workbench.ocp.ik_offline import solve_offline_ik
from workbench.problem import read_problem_file
from workbench.robots import Limits
from workbench.stages.plan import PlanStage


def planar_task():
    problem = read_problem_file(PROBLEMS / "planar3r-path.toml")
    return PlanStage().read(problem.tables["plan"], planar3r(), problem).path.sample(1000.0)


PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])


def pos_err(r):
    return np.linalg.norm(r.errors[:, :3], axis=1)


def test_inverse_ends_with_a_smaller_error_than_transpose_at_the_same_gain():
    """Fig. 6 and Fig. 7: the Jacobian inverse tracks better than the transpose."""
    task, q0 = stairway_task(), scara_q0()
    inv = solve_clik(scara(), task, IKConfig(resolver="inverse", K=np.full(4, 50.0)), q0)
    tra = solve_clik(scara(), task, IKConfig(resolver="transpose", K=np.full(4, 50.0)), q0)
    after = task.t > 1.0
    assert pos_err(inv)[after].max() < 1e-4 < pos_err(tra)[after].max()
    assert pos_err(inv)[-1] < 0.01 * pos_err(tra)[-1]
    assert np.abs(inv.errors[after, 3]).max() < np.abs(tra.errors[after, 3]).max()
    # the first-order inverse scheme is e+ = (1 - K dt) e: the initial error decays geometrically
    e0 = inv.errors[0, 2]
    assert inv.errors[10, 2] == pytest.approx(e0 * (1 - 50.0 * 1e-3) ** 10, rel=1e-3)


def test_qp_without_active_bounds_equals_the_pinv_null_space_closed_form():
    """The equality-constrained QP min |dq - dq0|^2, J dq = v is J^+ v + (I - J^+ J) dq0."""
    task = truncated(planar_task(), 4.0)
    cfg = IKConfig(resolver="pinv", task=("x", "y"), K=np.full(2, 50.0), k0=5.0)
    closed = solve_clik(planar3r(), task, cfg, PLANAR_Q0)
    qp = solve_clik(planar3r(), task, replace(cfg, resolver="qp"), PLANAR_Q0)
    assert closed.joints.q[:, 2].max() < planar3r().limits.q_max[2] - 0.5  # no bound near
    assert np.max(np.abs(qp.joints.q - closed.joints.q)) <= 1e-8
    assert np.max(np.abs(qp.joints.dq - closed.joints.dq)) <= 1e-8
    assert qp.qp_status == {"PROXQP_SOLVED": task.t.size}
    # the same QP through qpsolvers and through CasADi's daqp inside the loop
    short = truncated(task, 0.5)
    ref = solve_clik(planar3r(), short, cfg, PLANAR_Q0)
    for solver in ("proxqp", "casadi:daqp"):
        other = solve_clik(planar3r(), short, replace(cfg, resolver="qp", qp=QPOptions(solver=solver)), PLANAR_Q0)
        assert np.max(np.abs(other.joints.q - ref.joints.q)) <= 1e-8


def test_build_ik_qp_is_the_problem_the_loop_solves():
    import qpsolvers

    J = np.array([[1.0, 0.5, 0.2], [0.0, 1.0, 0.3]])
    cmd, pref = np.array([0.1, -0.2]), np.array([0.3, 0.0, -0.1])
    lb, ub = -np.ones(3), np.ones(3)
    sol = qpsolvers.solve_problem(build_ik_qp(J, cmd, pref, lb, ub, QPOptions()), solver="proxqp")
    Jp = np.linalg.pinv(J)
    assert np.allclose(sol.x, Jp @ cmd + (np.eye(3) - Jp @ J) @ pref, atol=1e-8)


def test_qp_keeps_a_joint_limit_that_the_closed_form_exceeds():
    task = planar_task()
    robot = planar3r()
    limits = replace(robot.limits, q_max=np.array([3.0, 2.8, 1.1]))
    cfg = IKConfig(resolver="pinv", task=("x", "y"), K=np.full(2, 50.0), k0=5.0)
    closed = solve_clik(robot, task, cfg, PLANAR_Q0, limits)
    qp = solve_clik(robot, task, replace(cfg, resolver="qp"), PLANAR_Q0, limits)
    assert closed.joints.q[:, 2].max() > 1.3
    assert qp.joints.q[:, 2].max() <= 1.1 + 1e-9
    assert np.isclose(qp.joints.q[:, 2], 1.1, atol=1e-6).sum() > 100  # the bound is active for a while
    after = task.t > 1.0
    assert pos_err(qp)[after].max() < 1e-5  # and the task is still tracked


def test_bounds_keep_the_joints_inside_their_limits():
    lim = scara().limits
    q = lim.q_max - np.array([1e-3, 0.0, 0.1, 2.0])
    lb, ub = joint_bounds(q, np.zeros(4), 1e-3, lim, 1, 0.5)
    assert np.all(q + 1e-3 * ub <= lim.q_max + 1e-15) and np.all(lb == -lim.dq_max)
    assert ub[1] == 0.0 and ub[0] == pytest.approx(0.5)


def test_dls_stays_bounded_through_the_singularity_where_the_inverse_blows_up():
    problem = read_problem_file(PROBLEMS / "dls-singularity.toml")
    task = PlanStage().read(problem.tables["plan"], scara(), problem).path.sample(1000.0)
    q0 = scara_q0()  # any start: use the closed-form IK of this path's start
    from workbench.robots.scara import inverse_kinematics

    q0 = inverse_kinematics(scara(), task.p[0], task.phi[0], 1) + np.array([0.0, 0.05, 0.0, 0.0])
    dls = IKConfig(resolver="dls", K=np.full(4, 20.0), damping=Damping(lam_max=0.1, w0=0.02))
    r_dls = solve_clik(scara(), task, dls, q0)
    r_inv = solve_clik(scara(), task, replace(dls, resolver="inverse"), q0)
    assert r_inv.w.min() < 1e-4  # the inverse scheme gets to the singular arm
    assert np.abs(r_inv.joints.dq).max() > 20 * np.abs(r_dls.joints.dq).max()
    assert np.abs(r_dls.joints.dq).max() < 5.0
    # away from the singularity the damping is off: DLS equals the inverse there
    far = r_dls.w > 0.05
    assert np.allclose(r_dls.joints.dq[far & (task.t < 1.0)], r_inv.joints.dq[far & (task.t < 1.0)], atol=1e-9)


def test_manipulability_null_space_term_leaves_w_on_the_scara_and_raises_it_on_the_planar_3r():
    """Fig. 10: for the SCARA, w = a1 a2 |sin theta2| is fixed by the position; on a planar 3R
    arm the null space can change w, and the end-effector error stays the same."""
    task, q0 = stairway_task(), scara_q0()
    cfg = IKConfig(resolver="pinv", task=("x", "y", "z"), K=np.full(3, 50.0), k0=10.0)
    with_term = solve_clik(scara(), task, cfg, q0)
    without = solve_clik(scara(), task, replace(cfg, k0=0.0), q0)
    assert np.max(np.abs(with_term.w - without.w)) <= 1e-12
    assert np.max(np.abs(with_term.joints.dq[:, 3])) == 0.0  # theta4 is not actuated
    assert np.allclose(with_term.w, 0.25 * np.abs(np.sin(with_term.joints.q[:, 1])), atol=1e-12)
    ptask = planar_task()
    pcfg = IKConfig(resolver="pinv", task=("x", "y"), K=np.full(2, 50.0), k0=5.0)
    up = solve_clik(planar3r(), ptask, pcfg, PLANAR_Q0)
    flat = solve_clik(planar3r(), ptask, replace(pcfg, k0=0.0), PLANAR_Q0)
    assert up.w.mean() > 1.03 * flat.w.mean() and up.w.min() > flat.w.min()
    assert np.max(np.abs(pos_err(up) - pos_err(flat))) <= 1e-6


def overshoot(r, i):
    e = r.errors[:, i]
    return float(np.max(-np.sign(e[0]) * e) / abs(e[0]))


def test_second_order_critical_damping_has_no_overshoot_and_lower_damping_overshoots():
    """Fig. 8 and Fig. 9 on a held target: e'' + K_D e' + K_P e = 0."""
    task = held(stairway_task(), 0, 2.0)
    q0 = scara_q0()
    critical = IKConfig(law="second_order", resolver="inverse", K_P=np.full(4, 400.0), K_D=np.full(4, 40.0))
    under = replace(critical, K_D=np.full(4, 8.0))  # zeta = 0.2
    r_c, r_u = solve_clik(scara(), task, critical, q0), solve_clik(scara(), task, under, q0)
    for i in range(4):
        assert overshoot(r_c, i) <= 1e-3
        zeta = 0.2
        assert overshoot(r_u, i) == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.05)
    # and on the moving trajectory the critically damped scheme still tracks
    r = solve_clik(scara(), stairway_task(), critical, q0)
    assert pos_err(r)[stairway_task().t > 1.0].max() < 1e-3


def test_too_large_a_gain_oscillates_and_beyond_the_bound_diverges():
    """Fig. 5: the discrete loop e+ = (1 - K dt) e rings for 1 < K dt < 2 and diverges beyond."""
    task, q0 = held(stairway_task(), 0, 0.5), scara_q0()
    ring = solve_clik(scara(), task, IKConfig(resolver="inverse", K=np.full(4, 1900.0)), q0)
    signs = np.sign(ring.errors[:20, 0])
    assert np.all(signs[1:] == -signs[:-1])  # the error alternates every step
    assert abs(ring.errors[-1, 0]) < 1e-9
    transpose = solve_clik(scara(), task, IKConfig(resolver="transpose", K=np.full(4, 500.0)), q0)
    e = transpose.errors[:, 0]
    assert np.sum(np.diff(np.sign(e[:200])) != 0) >= 5  # oscillations ...
    assert np.abs(e).max() > 2 * abs(e[0])  # ... of a large amplitude ...
    assert abs(e[-1]) < 0.05 * abs(e[0])  # ... that die out
    with pytest.raises(SolverError, match="diverged"):
        solve_clik(scara(), held(stairway_task(), 0, 2.0), IKConfig(resolver="inverse", K=np.full(4, 2100.0)), q0)


def test_offline_nlp_has_a_tiny_error_at_every_sample():
    task = truncated(stairway_task(), 3.0)
    sub = type(task)(**{f: getattr(task, f)[::10] for f in task.__dataclass_fields__})
    online = solve_clik(scara(), task, IKConfig(), scara_q0())
    off = solve_offline_ik(scara(), sub, IKConfig(), scara_q0(), q_init=online.joints.q[::10])
    assert np.abs(off.errors).max() <= 1e-8
    assert np.abs(online.errors[0]).max() > 0.01
    T = scara().fk(off.joints.q)
    assert np.max(np.linalg.norm(T[:, :3, 3] - sub.p, axis=1)) <= 1e-8


@pytest.mark.parametrize(
    "cfg, message",
    [
        (IKConfig(law="third_order"), "law"),
        (IKConfig(resolver="magic"), "resolver"),
        (IKConfig(law="second_order", resolver="transpose"), "no second_order form"),
        (IKConfig(task=("x", "roll")), "task"),
        (IKConfig(task=("x", "y", "z")), "'inverse' needs as many task components as joints"),
    ],
)
def test_configurations_that_do_not_fit_are_rejected(cfg, message):
    with pytest.raises(WorkbenchError, match=message):
        solve_clik(scara(), truncated(stairway_task(), 0.01), cfg, scara_q0())


def test_an_infeasible_qp_names_the_time_and_the_limit():
    task = truncated(stairway_task(), 1.0)
    limits = Limits(**{**scara().limits.__dict__, "dq_max": np.array([3.0, 4.0, 1.0, 0.5])})
    with pytest.raises(
        SolverError, match=r"infeasible at t = 0.000 s: joint theta4 needs the rate .* set by its velocity limit"
    ):
        solve_clik(scara(), task, IKConfig(resolver="qp"), scara_q0(), limits)


# --- problem files -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def clik_inverse(tmp_path_factory):
    out = tmp_path_factory.mktemp("ik") / "clik-inverse"
    assert main(["solve", str(PROBLEMS / "clik-inverse.toml"), "--out", str(out)]) == 0
    return out


def test_summary_errors_equal_the_errors_recomputed_from_ik_csv(clik_inverse):
    summary = json.loads((clik_inverse / "summary.json").read_text())["ik"]
    ik = np.loadtxt(clik_inverse / "ik.csv", delimiter=",", skiprows=1)
    plan = np.loadtxt(clik_inverse / "plan.csv", delimiter=",", skiprows=1)
    header = (clik_inverse / "ik.csv").read_text().splitlines()[0].split(",")
    assert header == [
        "t",
        "q1",
        "q2",
        "q3",
        "q4",
        "dq1",
        "dq2",
        "dq3",
        "dq4",
        "ddq1",
        "ddq2",
        "ddq3",
        "ddq4",
        "ex",
        "ey",
        "ez",
        "ephi",
        "w",
    ]
    assert np.array_equal(ik[:, 0], plan[:, 0])
    T = scara().fk(ik[:, 1:5])
    e = plan[:, 1:4] - T[:, :3, 3]
    assert np.allclose(e, ik[:, 13:16], atol=1e-9)
    assert np.linalg.norm(e, axis=1).max() == pytest.approx(summary["max_position_error_m"], abs=1e-9)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) == pytest.approx(summary["rms_position_error_m"], abs=1e-9)
    assert np.allclose(ik[:, 17], 0.25 * np.abs(np.sin(ik[:, 2])), atol=1e-9)  # w of the 4x4 task
    assert summary["min_w"] == pytest.approx(ik[:, 17].min(), abs=1e-9)
    assert set(summary) >= {
        "method",
        "max_position_error_m",
        "rms_position_error_m",
        "max_orientation_error_rad",
        "min_w",
        "qp_status",
        "step_us",
    }
    tra = summary["compare"]["first_order/transpose"]
    assert tra["max_position_error_after_1s_m"] > 100 * summary["max_position_error_after_1s_m"]
    for png in ("ik_errors.png", "ik_joints.png", "ik_manipulability.png"):
        assert (clik_inverse / png).stat().st_size > 10_000


IK_BAD = {
    "unknown-law": (
        ('law = "first_order"', 'law = "zeroth_order"'),
        "ik.law: expected one of 'first_order', 'second_order'",
    ),
    "unknown-resolver": (('resolver = "inverse"', 'resolver = "oracle"'), "ik.resolver: expected one of"),
    "bad-gain-sign": (("K = 50.0 ", "K = -50.0 "), "ik.K: expected a number > 0"),
    "bad-gain-shape": (("K = 50.0 ", "K = [50, 50] "), "ik.K: expected a list of 4 numbers"),
    "unknown-task": (
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "y", "yaw"]'),
        "ik.task[2]: expected one of 'x', 'y', 'z', 'phi'",
    ),
    "non-square-inverse": (
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "y", "z"]'),
        "ik.resolver: 'inverse' needs as many task components as joints",
    ),
}


@pytest.mark.parametrize("case", list(IK_BAD))
def test_bad_ik_input_gives_one_line_and_exit_2(case, tmp_path, capsys):
    (old, new), message = IK_BAD[case]
    text = (PROBLEMS / "clik-inverse.toml").read_text()
    assert old in text
    path = tmp_path / "p.toml"
    path.write_text(
        text.replace(old, new, 1).replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"')
    )
    rc = main(["solve", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / "out").exists()


def test_infeasible_qp_problem_file_names_time_and_limit(tmp_path, capsys):
    text = (
        (PROBLEMS / "qp-limits.toml")
        .read_text()
        .replace('from = "planar3r-path.toml"', f'from = "{PROBLEMS / "planar3r-path.toml"}"')
    )
    path = tmp_path / "p.toml"
    path.write_text(
        text.replace(
            "limits = { q_min = [-3.0, -2.8, -2.8], q_max = [3.0, 2.8, 1.1] }", "limits = { dq_max = [0.3, 0.3, 0.3] }"
        )
    )
    rc = main(["solve", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert (
        rc == 2
        and "the QP is infeasible at t = " in err
        and "velocity limit" in err
        and err.count("workbench: error:") == 1
    )
    assert not (tmp_path / "out").exists()


def ik_file(tmp_path, base: str, replacements: dict[str, str]) -> str:
    text = (PROBLEMS / base).read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    for ref in ("stairway.toml", "planar3r-path.toml"):
        text = text.replace(f'from = "{ref}"', f'from = "{PROBLEMS / ref}"')
    path = tmp_path / "p.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    "base, replacements, message",
    [
        (
            "clik-inverse.toml",
            {'resolver = "transpose"': 'resolver = "transpose"\nlabel = "first_order/inverse"'},
            "ik.compare[0].label: expected a label that no other run has",
        ),
        (
            "qp-limits.toml",
            {'solver = "proxsuite"': 'solver = "casadi:nosuch"'},
            "ik.qp.solver: expected a CasADi conic plugin",
        ),
        (
            "qp-limits.toml",
            {
                "q_min = [-3.0, -2.8, -2.8]": "q_min = [-3.0, -0.1, -2.8]",
                "q_max = [3.0, 2.8, 1.1]": "q_max = [3.0, 0.1, 1.1]",
            },
            "ik.q0: joint q2 starts at 0.78, outside ik.limits [-0.1, 0.1]",
        ),
        (
            "redundancy-planar3r.toml",
            {'task = ["x", "y"]': 'task = ["x", "y", "z"]'},
            "ik.task: planar3r cannot move its end effector along 'z'",
        ),
        ("ik-offline.toml", {"stride = 10": "stride = 100000"}, "ik.offline.stride: 100000 leaves fewer than 3"),
    ],
)
def test_ik_setups_that_cannot_run_are_refused_before_any_output(base, replacements, message, tmp_path, capsys):
    path = ik_file(tmp_path, base, replacements)
    rc = main(["solve", path, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and message in lines[0] and path in lines[0], err
    assert not (tmp_path / "out").exists()
