"""The potentials problems of report Section 9, checked from their files against numbers the
tests work out themselves (U written out in numpy, finite differences, the shipped CSV), and
one line for each bad input."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main


def read_csv(path):
    header = path.read_text().splitlines()[0].split(",")
    return {name: col for name, col in zip(header, np.loadtxt(path, delimiter=",", skiprows=1).T, strict=True)}


def U_of(field: dict, x: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
    """U at points x (N, m) from the summary's description of the field, in numpy; the goal
    term centred at ``goal`` (N, m) when given."""
    U = np.zeros(len(x))
    for i, term in enumerate(field["terms"]):
        c = goal if (goal is not None and i == field["goal_term"]) else np.asarray(term["center"])
        U += term["amplitude"] * np.exp(-0.5 * np.sum(((x - c) / np.asarray(term["width"])) ** 2, axis=1))
    return U


def fd_gradient(field: dict, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return np.array(
        [(U_of(field, (x + h * e)[None]) - U_of(field, (x - h * e)[None]))[0] / (2 * h) for e in np.eye(x.size)]
    )


def test_the_local_minimum_is_reported_at_a_zero_of_the_gradient(shipped):
    out, summary = shipped("potentials-local-minimum")
    pot = summary["potentials"]
    rest = pot["runs"]["J^-1"]["rest"]
    assert rest["stopped"] and rest["local_minimum"] and not rest["at_goal"]
    point = np.array(rest["point"])
    goal = np.array(pot["field"]["terms"][pot["field"]["goal_term"]]["center"])
    assert np.linalg.norm(point - goal) > 0.5  # far from the goal: it stopped in front of the wall
    assert np.linalg.norm(fd_gradient(pot["field"], point)) < 1e-3  # the rest thresholds' force
    h = 1e-4  # the Hessian by second differences of U: both curvatures > 0, a minimum
    H = np.array(
        [
            [
                (fd_gradient(pot["field"], point + h * ej)[i] - fd_gradient(pot["field"], point - h * ej)[i]) / (2 * h)
                for ej in np.eye(2)
            ]
            for i in range(2)
        ]
    )
    assert np.linalg.eigvalsh(H) == pytest.approx(rest["hessian_eigenvalues"], rel=1e-4)
    assert min(rest["hessian_eigenvalues"]) > 0
    ik = read_csv(out / "ik.csv")
    x = np.column_stack([ik["x"], ik["y"]])
    assert ik["U"] == pytest.approx(U_of(pot["field"], x), abs=1e-8)  # CSV precision
    assert rest["U"] == pytest.approx(ik["U"][-1], abs=1e-8)  # CSV precision


def test_dls_passes_the_singularity_where_the_jacobian_inverse_runs_away(shipped):
    _, summary = shipped("potentials-dls")
    runs = summary["potentials"]["runs"]
    inverse, dls, qp = runs["J^-1"], runs["DLS"], runs["QP with rate limits"]
    assert "ran away" in inverse["diverged"] and "singularity" in inverse["diverged"]
    dq_max = np.array([3.0, 4.0, 1.0, 6.0])  # the SCARA's rate limits
    assert np.any(np.asarray(inverse["rate_at_spike"]) > 10 * dq_max)
    assert dls["min_w"] < 0.01 and dls["rest"]["at_goal"]  # through the singularity, to the goal
    assert np.max(dls["max_joint_rate"]) < 10 * dq_max.max()
    assert np.all(np.asarray(qp["max_joint_rate"]) <= dq_max * (1 + 1e-6)) and qp["rest"]["at_goal"]


def test_the_chase_follows_the_shipped_goal_series(shipped):
    out, summary = shipped("potentials-chase")
    ik = read_csv(out / "ik.csv")
    goal = read_csv(PROBLEMS / "potentials-chase-goal.csv")
    for c in ("x", "y"):
        assert ik[f"goal_{c}"] == pytest.approx(np.interp(ik["t"], goal["t"], goal[c]), abs=1e-8)  # CSV precision
    x, g = np.column_stack([ik["x"], ik["y"]]), np.column_stack([ik["goal_x"], ik["goal_y"]])
    assert ik["distance"] == pytest.approx(np.linalg.norm(x - g, axis=1), abs=1e-8)  # CSV precision
    pot = summary["potentials"]
    assert ik["U"] == pytest.approx(U_of(pot["field"], x, g), abs=1e-8)  # CSV precision
    main = pot["runs"]["DLS"]
    assert main["energy_J"]["conserved"] is False  # the moving goal does work
    assert main["max_joint_rate"] == pytest.approx(np.abs([ik[f"dq{i}"] for i in range(1, 5)]).max(axis=1), rel=1e-8)
    assert "diverged" in pot["runs"]["J^-1"]


def test_a_slalom_keeps_the_qp_inside_the_files_rate_limits_and_writes_the_control_run(shipped):
    out, summary = shipped("potentials-slalom-1")
    runs = summary["potentials"]["runs"]
    limits = np.array([1.5, 2.0, 1.0, 6.0])  # [potentials.limits] of the file
    assert np.all(np.asarray(runs["QP with joint limits"]["max_joint_rate"]) <= limits * (1 + 1e-6))
    assert np.any(np.asarray(runs["J^-1"]["max_joint_rate"]) > limits * 1.1)
    assert runs["J^-1"]["max_joint_rate"] == pytest.approx(runs["DLS"]["max_joint_rate"], rel=1e-12)  # w > threshold
    sim = read_csv(out / "sim.csv")
    x = np.column_stack([sim["x"], sim["y"]])
    assert sim["U"] == pytest.approx(U_of(summary["potentials"]["field"], x), abs=1e-8)  # CSV precision
    for label in runs:
        assert runs[label]["rest"]["at_goal"], label
    # the header's numbers (its labels are no summary keys a "# measured:" line can name)
    deviation = {label: r["max_deviation_from_point_mass_m"] for label, r in runs.items()}
    deficit = {label: r["max_acceleration_deficit_m_s2"] for label, r in runs.items()}
    assert deviation["J^-1"] == pytest.approx(0.14e-3, abs=0.005e-3) and deficit["J^-1"] == pytest.approx(
        0.013, abs=1e-3
    )
    assert deviation["QP with joint limits"] == pytest.approx(9.0e-3, abs=0.05e-3)
    assert deficit["QP with joint limits"] == pytest.approx(2.7, abs=0.05)
    assert deviation["control: potential/closed_form"] < 0.2e-3


@pytest.mark.e2e
def test_the_deviation_from_the_point_mass_does_not_fall_with_the_rate():
    """potentials-slalom-1's first 4 s at 1 and 4 kHz: the rate-limited QP leaves the
    released point mass by the same 9 mm and misses the same 2.7 m/s^2 at both rates (the
    point mass from the start gave 3.2 cm at 1 kHz and 0.82 cm at 4 kHz for J^-1, which
    follows the field: integration error); J^-1's own figures are that error alone, a
    hundredth of the QP's."""
    from workbench import solve

    runs = {}
    for rate in (1000.0, 4000.0):
        job = solve.read(
            PROBLEMS / "potentials-slalom-1.toml", overrides={"potentials.duration": 4.0, "potentials.rate": rate}
        )
        runs[rate] = solve.execute(job).summary["potentials"]["runs"]
    qp = [runs[r]["QP with joint limits"] for r in (1000.0, 4000.0)]
    assert qp[0]["max_deviation_from_point_mass_m"] == pytest.approx(qp[1]["max_deviation_from_point_mass_m"], rel=0.05)
    assert qp[0]["max_acceleration_deficit_m_s2"] == pytest.approx(qp[1]["max_acceleration_deficit_m_s2"], rel=0.01)
    assert 5e-3 < qp[0]["max_deviation_from_point_mass_m"] < 2e-2
    for r in (1000.0, 4000.0):
        inverse = runs[r]["J^-1"]
        assert inverse["max_deviation_from_point_mass_m"] < 0.02 * qp[0]["max_deviation_from_point_mass_m"]
        assert inverse["max_acceleration_deficit_m_s2"] < 0.01 * qp[0]["max_acceleration_deficit_m_s2"]


SLALOM = (PROBLEMS / "potentials-slalom-1.toml").read_text()


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("width = 0.13", "width = 0.0", "potentials.terms[1].width"),
        ("width = 0.13", "width = [0.1, -0.2]", "potentials.terms[1].width[1]"),
        ("amplitude = -4.0\nwidth = 0.8\ngoal = true", "amplitude = 4.0\nwidth = 0.8", "potentials.terms"),
        ("amplitude = 1.2\nwidth = 0.13", "amplitude = 1.2\nwidth = 0.13\ngoal = true", "potentials.terms[1].goal"),
        ("duration = 15.0", 'goal_csv = "missing.csv"', "potentials.goal_csv"),
        ("duration = 15.0", 'goal_csv = "backwards.csv"', "potentials.goal_csv"),
        ("duration = 15.0", 'goal_csv = "no-y.csv"', "potentials.goal_csv"),
        ("duration = 15.0", 'goal_csv = "outside.csv"', "potentials.goal_csv"),
        ("duration = 15.0", 'goal_csv = "one-row.csv"', "potentials.goal_csv"),
        ("duration = 15.0", 'goal_csv = "before-zero.csv"', "potentials.goal_csv"),
        ("center = [0.3, -0.3]", "center = [1.3, -0.3]", "potentials.terms[1].center"),
        ("start = [0.4, -0.69, 0.5, 0.0]", "start = [1.4, -0.69, 0.5, 0.0]", "potentials.start"),
        ('task = ["x", "y", "z", "phi"]', 'task = ["x", "z", "phi"]', "potentials.task"),
        ('resolver = "inverse"', 'resolver = "transpose"', "potentials.resolver"),
        ("damping = 2.0", "damping = -2.0", "potentials.damping"),
        ("damping = 2.0", "damping = 2.0\ndeviation_horizon = 0", "potentials.deviation_horizon"),
        ("[[potentials.terms]]", "[[potentials.terms]]\nsigma = 1", "potentials.terms[0].sigma"),
        ('resolver = "closed_form"', 'resolver = "closed_form"\ntask = ["x", "y", "z"]', "potentials.control.task"),
    ],
)
def test_bad_input_is_one_line_and_nothing_is_written(tmp_path, capsys, old, new, key):
    assert old in SLALOM
    (tmp_path / "backwards.csv").write_text("t,x,y\n0,0.4,0.6\n1,0.4,0.6\n0.5,0.4,0.6\n")
    (tmp_path / "no-y.csv").write_text("t,x\n0,0.4\n1,0.4\n")
    (tmp_path / "outside.csv").write_text("t,x,y\n0,0.4,0.6\n1,1.4,0.6\n")
    (tmp_path / "one-row.csv").write_text("t,x,y\n0,0.4,0.6\n")
    (tmp_path / "before-zero.csv").write_text("t,x,y\n-1,0.4,0.6\n1,0.4,0.6\n")
    path = tmp_path / "p.toml"
    path.write_text(SLALOM.replace(old, new, 1))
    rc = main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error:")]
    assert rc == 2 and len(lines) == 1 and f": {key}: " in lines[0], err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


def grad_U(field: dict, x: np.ndarray) -> np.ndarray:
    """The gradient of U (m,) at x, written out: d/dx A exp(-|z|^2/2) = -A exp(...) (x - c) / sigma^2."""
    g = np.zeros_like(x)
    for term in field["terms"]:
        c, w = np.asarray(term["center"]), np.asarray(term["width"])
        g += -term["amplitude"] * np.exp(-0.5 * np.sum(((x - c) / w) ** 2)) * (x - c) / w**2
    return g


def test_every_number_of_a_run_in_the_summary_is_recomputed_from_ik_csv(shipped, scara):
    """The summary's run against ik.csv and U written out in numpy: the keys exactly, and each
    value (w = a1 a2 |sin theta2| of the SCARA's x, y rows; the free point mass by a numpy
    semi-implicit Euler; the rest by its thresholds; the goal's minimum by scipy)."""
    from scipy.optimize import minimize

    out, summary = shipped("potentials-local-minimum")
    pot = summary["potentials"]
    field, run = pot["field"], pot["runs"]["J^-1"]
    assert set(run) == {
        "n_steps", "final_distance_m", "min_distance_m", "final_position", "min_w", "max_joint_rate",
        "max_joint_rate_norm", "max_speed", "max_deviation_from_point_mass_m", "deviation_horizon_s",
        "max_acceleration_deficit_m_s2", "repulsive", "rest", "energy_J", "resolver", "joint_limit_excess", "step_us",
    }  # fmt: skip
    ik = read_csv(out / "ik.csv")
    t = ik["t"]
    q = np.column_stack([ik[f"q{i}"] for i in range(1, 5)])
    dq = np.column_stack([ik[f"dq{i}"] for i in range(1, 5)])
    x = np.column_stack([ik["x"], ik["y"]])
    goal = np.array(field["terms"][field["goal_term"]]["center"])
    dx = np.einsum("kij,kj->ki", scara.jacobian(q)[:, :2, :], dq)
    speed = np.linalg.norm(dx, axis=1)
    d = np.linalg.norm(x - goal, axis=1)
    tol = 1e-8  # CSV precision
    assert run["n_steps"] == t.size == 10001 and run["resolver"] == "inverse" and run["step_us"] > 0  # 10 s at 1 kHz
    assert run["final_distance_m"] == pytest.approx(d[-1], abs=tol) and run["min_distance_m"] == pytest.approx(
        d.min(), abs=tol
    )
    assert run["final_position"] == pytest.approx(x[-1], abs=tol)
    assert run["min_w"] == pytest.approx((0.25 * np.abs(np.sin(q[:, 1]))).min(), abs=tol)
    assert run["max_joint_rate"] == pytest.approx(np.abs(dq).max(axis=0), abs=tol)
    assert run["max_joint_rate_norm"] == pytest.approx(np.linalg.norm(dq, axis=1).max(), abs=tol)
    assert run["max_speed"] == pytest.approx(speed.max(), abs=1e-7)
    assert run["joint_limit_excess"] == [0.0] * 4
    # point masses of the same field released from the run's state every 25 ms, stepped
    # 0.1 s by a numpy semi-implicit Euler (dt = 1 ms), against where the run is then
    dt, h = t[1] - t[0], 100
    assert run["deviation_horizon_s"] == 0.1

    def accel(p, v):  # (M, m) rows at once; the terms of grad_U
        g = np.zeros_like(p)
        for term in field["terms"]:
            c, w = np.asarray(term["center"]), np.asarray(term["width"])
            g += -term["amplitude"] * np.exp(-0.5 * np.sum(((p - c) / w) ** 2, axis=1))[:, None] * (p - c) / w**2
        return (-g - field["damping"] * v) / field["mass"]

    assert accel(x[:3], dx[:3]) == pytest.approx(np.array([-grad_U(field, xk) for xk in x[:3]]) - 3.0 * dx[:3])
    starts = np.arange(0, t.size - h, h // 4)
    p, v = x[starts].copy(), dx[starts].copy()
    for _ in range(h):
        v = v + dt * accel(p, v)
        p = p + dt * v
    assert run["max_deviation_from_point_mass_m"] == pytest.approx(
        np.linalg.norm(p - x[starts + h], axis=1).max(), abs=1e-6
    )
    deficit = np.linalg.norm(dx[1:] - dx[:-1] - dt * accel(x, dx)[:-1], axis=1) / dt
    assert run["max_acceleration_deficit_m_s2"] == pytest.approx(deficit.max(), rel=0.02, abs=1e-3)  # CSV rounding / dt
    for rep in run["repulsive"]:
        dist = np.linalg.norm(x - np.array(field["terms"][rep["term"]]["center"]), axis=1)
        assert rep["min_distance_m"] == pytest.approx(dist.min(), abs=tol) and rep["t_s"] == pytest.approx(
            t[np.argmin(dist)]
        )
    assert [r["term"] for r in run["repulsive"]] == [1, 2, 3]
    force = np.linalg.norm([grad_U(field, xk) for xk in x], axis=1)
    resting = (speed < 1e-3) & (force < 1e-3)  # the default rest thresholds
    rest = run["rest"]
    first = int(np.flatnonzero(~resting)[-1] + 1)
    assert rest["stopped"] and rest["t_s"] == pytest.approx(t[first], abs=2e-3)  # CSV-rounded speeds may cross a sample
    assert not resting[first - 5] and resting[first + 5 :].all()
    bottom = minimize(lambda z: U_of(field, z[None])[0], goal, jac=lambda z: grad_U(field, z), method="BFGS").x
    assert pot["goal"]["minimum"] == pytest.approx(bottom, abs=1e-5)
    assert rest["distance_to_goal_minimum_m"] == pytest.approx(np.linalg.norm(x[-1] - bottom), abs=1e-5)
    assert rest["point"] == pytest.approx(x[-1], abs=tol) and rest["U"] == pytest.approx(ik["U"][-1], abs=tol)
    assert rest["force_N"] == pytest.approx(force[-1], abs=1e-7) and rest["speed"] == pytest.approx(speed[-1], abs=1e-7)
    energy = 0.5 * field["mass"] * speed**2 + ik["U"]
    assert run["energy_J"] == pytest.approx({"start": energy[0], "end": energy[-1]}, abs=1e-7)
    assert pot["duration_s"] == t[-1] and pot["rate_hz"] == pytest.approx(1000.0) and pot["main"] == "J^-1"
    assert pot["goal"]["motion"] == "fixed" and pot["goal"]["start"] == pot["goal"]["end"] == goal.tolist()
    assert pot["q0"] == pytest.approx(q[0], abs=tol)
    assert [term["kind"] for term in field["terms"]] == ["goal", "repulsive", "repulsive", "repulsive"]
    assert field["coordinates"] == ["x", "y"] and field["damping"] == 3.0 and field["mass"] == 1.0


PLANAR3R_FIELD = """
[robot]
model = "{urdf}"
[potentials]
field = ["x", "y"]
damping = 3.0
duration = 8.0
start = [0.8, -0.3, 0.0]
inside_workspace = true
task = ["x", "y"]
[[potentials.terms]]
center = {goal}
amplitude = -2.0
width = 0.6
"""


@pytest.mark.e2e
def test_a_urdf_arm_starts_by_its_numerical_ik_and_checks_its_workspace(tmp_path, planar3r):
    """The planar 3R arm (no closed form) starts where its numerical IK puts the start, follows
    the field to the goal, and a goal beyond its 1.2 m reach is refused before anything runs."""
    from tests.helpers import PLANAR3R_URDF
    from workbench.solve import solve

    path = tmp_path / "p.toml"
    path.write_text(PLANAR3R_FIELD.format(urdf=PLANAR3R_URDF, goal=[0.5, 0.6]))
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    q0 = np.array(summary["potentials"]["q0"])
    assert planar3r.fk(q0)[:2, 3] == pytest.approx([0.8, -0.3], abs=1e-6)
    assert summary["potentials"]["runs"]["pinv"]["final_distance_m"] < 1e-3
    path.write_text(PLANAR3R_FIELD.format(urdf=PLANAR3R_URDF, goal=[1.5, 0.6]))
    rc = main(["solve", str(path), "--out", str(tmp_path / "out2"), "--no-plots"])
    assert rc == 2 and not (tmp_path / "out2").exists()


@pytest.mark.e2e
def test_an_undamped_arm_drifts_in_energy_at_first_order_and_conserves_only_at_a_fine_period(tmp_path, scara):
    """potentials-local-minimum undamped for 5 s with a fixed goal: the energy M |dx|^2 / 2 + U
    recomputed from ik.csv (U in numpy) drifts 4x less at 4 kHz than at 1 kHz (the joint-space
    integration is first order for it), as the summary says; `conserved` follows the drift
    (2.3 % of the largest kinetic energy at 1 kHz: false; 0.6 % at 4 kHz: true)."""
    from workbench.solve import solve

    text = (PROBLEMS / "potentials-local-minimum.toml").read_text()
    drift, conserved = {}, {}
    for rate in (1000.0, 4000.0):
        path = tmp_path / f"p{rate:g}.toml"
        path.write_text(
            text.replace("damping = 3.0", "damping = 0.0").replace("duration = 10.0", f"duration = 5.0\nrate = {rate}")
        )
        summary = solve(path, tmp_path / f"out{rate:g}", progress=lambda m: None, plots=False)
        pot = summary["potentials"]
        energy = pot["runs"][pot["main"]]["energy_J"]
        ik = read_csv(tmp_path / f"out{rate:g}" / "ik.csv")
        x = np.column_stack([ik["x"], ik["y"]])
        q, dq = (np.column_stack([ik[f"{k}{i}"] for i in range(1, 5)]) for k in ("q", "dq"))
        v = np.einsum("kij,kj->ki", scara.jacobian(q)[:, :2], dq)  # the tip's x, y rates from the logged joints
        E = 0.5 * pot["field"]["mass"] * np.sum(v**2, axis=1) + U_of(pot["field"], x)
        assert np.abs(E - E[0]).max() == pytest.approx(energy["drift"], rel=1e-6)
        drift[rate], conserved[rate] = energy["drift"], energy["conserved"]
    assert 3.5 < drift[1000.0] / drift[4000.0] < 4.5
    assert conserved == {1000.0: False, 4000.0: True}
