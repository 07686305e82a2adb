"""The planner against its definitions: times, profiles, circles, splines, blends, AD, limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main
from workbench.errors import SolverError, WorkbenchError
from workbench.ocp.joints import task_to_joints
from workbench.ocp.planner import PathPoint, SegmentSpec, build_path
from workbench.ocp.retime import sigma_rates


@pytest.fixture(scope="module")
def path(stairway_path):
    return stairway_path


@pytest.fixture(scope="module")
def task(path):
    return path.sample(1000.0)


def index(task, t):
    return int(round((t - task.t[0]) * 1000.0))


def test_path_points_reached_at_their_times_with_zero_velocity(path, task):
    for pt in path.points:
        if pt.kind == "path":
            k = index(task, pt.t)
            assert task.t[k] == pytest.approx(pt.t, abs=1e-12)
            assert np.max(np.abs(task.p[k] - pt.p)) <= 1e-9
            assert np.max(np.abs(task.dp[k])) <= 1e-9 and abs(task.dphi[k]) <= 1e-9
            assert task.phi[k] == pytest.approx(pt.angle, abs=1e-9)


def test_table_1_point_10_is_on_the_circle_it_names(path):
    """Point 10 of Table 1 is written as 3/4 (cos, -sin)(0.4 pi) + (1/2, 1/5)."""
    p = path.points[-1].p
    assert np.hypot(p[0] - 0.5, p[1] - 0.2) == pytest.approx(0.75, abs=1e-15)


def test_cruise_speed_and_phase_durations_follow_the_percentages(path, task):
    rates = sigma_rates(path, task.t)
    for k, seg in enumerate(path.segments):
        D, pa, pd = seg.end - seg.start, seg.spec.accel, seg.spec.decel
        v = 1.0 / (D * (1 - (pa + pd) / 2))  # area of the trapezoid is 1
        t_cruise = (task.t > seg.start + pa * D + 1e-3) & (task.t < seg.end - pd * D - 1e-3)
        assert np.allclose(rates[t_cruise, k], v, rtol=1e-12)
        rising = (task.t > seg.start + 1e-3) & (task.t < seg.start + pa * D - 1e-3)
        assert np.all(rates[rising, k] < v) and np.all(np.diff(rates[rising, k]) > 0)
        assert np.allclose(np.diff(rates[rising, k]) * 1000.0, v / (pa * D), rtol=1e-6)
        assert seg.profile.cruise_rate == pytest.approx(v, rel=1e-14)
        assert seg.profile.t_accel == pytest.approx(pa * D) and seg.profile.t_decel == pytest.approx(pd * D)
    # on a line alone (segment 3 before segment 4 starts) the path speed is L * sigma rate
    seg = path.segments[2]
    m = (task.t > seg.start + seg.profile.t_accel + 0.01) & (task.t < path.segments[3].start - 0.01)
    assert np.allclose(np.linalg.norm(task.dp[m], axis=1), seg.geometry.length * seg.profile.cruise_rate, rtol=1e-9)


def test_circles_keep_their_radius_and_plane(path, task):
    for seg in path.segments:
        if seg.geometry.kind != "circle":
            continue
        g = seg.geometry
        # the part of the segment that no neighbour's profile overlaps
        lo = path.segments[seg.index - 1].end if path.points[seg.index].advance > 0 else seg.start
        nxt = path.segments[seg.index + 1].start if seg.index + 1 < len(path.segments) else seg.end
        m = (task.t >= lo) & (task.t <= min(seg.end, nxt))
        assert m.sum() > 100
        assert np.allclose(np.linalg.norm(task.p[m] - g.center, axis=1), g.radius, atol=1e-12)
        assert np.allclose((task.p[m] - g.center) @ g.normal, 0.0, atol=1e-12)
        assert np.allclose(np.linalg.norm(path.points[seg.index].p - g.center), g.radius, atol=1e-12)
        assert np.allclose(np.linalg.norm(path.points[seg.index + 1].p - g.center), g.radius, atol=1e-12)
    assert path.segments[7].geometry.normal @ [0, 0, 1] == pytest.approx(1.0, abs=1e-12)  # segment 8 as printed


def test_global_spline_is_c2_at_interior_knots_and_interpolates(path):
    sp = path.spline
    for k in range(len(sp.times) - 2):
        T = sp.times[k + 1] - sp.times[k]
        c0, c1 = sp.coeffs[k], sp.coeffs[k + 1]
        value = c0[0] + c0[1] * T + c0[2] * T**2 + c0[3] * T**3
        d1 = c0[1] + 2 * c0[2] * T + 3 * c0[3] * T**2
        d2 = 2 * c0[2] + 6 * c0[3] * T
        assert np.allclose(value, c1[0], atol=1e-12) and np.allclose(value, path.points[k + 1].p, atol=1e-12)
        assert np.allclose(d1, c1[1], atol=1e-9)
        assert np.allclose(d2, 2 * c1[2], atol=1e-9)
    assert np.allclose(sp.coeffs[0][1], 0.0) and np.allclose(
        sp.coeffs[-1][1] + 2 * sp.coeffs[-1][2] * 3 + 3 * sp.coeffs[-1][3] * 9, 0.0, atol=1e-9
    )


def test_a_spline_segment_s_length_is_the_integral_of_its_speed(path):
    """Every piece of the global spline as a spline segment: its length (2,000 chords) is
    scipy's CubicSpline through the same knots, its speed integrated by quad."""
    from scipy.integrate import quad
    from scipy.interpolate import CubicSpline

    from workbench.ocp.segments import Spline

    sp = path.spline
    points = np.array([sp.coeffs[k][0] for k in range(len(sp.times) - 1)] + [path.points[-1].p])
    reference = CubicSpline(sp.times, points, bc_type="clamped").derivative()
    for k in range(len(sp.times) - 1):
        speed = lambda t: float(np.linalg.norm(reference(t)))  # noqa: E731
        want = quad(speed, sp.times[k], sp.times[k + 1], limit=200, epsabs=1e-12)[0]
        assert Spline(sp, k).length == pytest.approx(want, rel=1e-6)


def test_via_points_blend_continuously_within_the_advance(path, task):
    f = path.function()
    for i, pt in enumerate(path.points):
        if pt.kind != "via":
            continue
        seg = path.segments[i]
        for t in (seg.start, path.segments[i - 1].end):  # the switches of the blend
            a, b = np.array(f(t - 1e-7)).ravel(), np.array(f(t + 1e-7)).ravel()
            assert np.max(np.abs(a[0:6] - b[0:6])) <= 1e-5  # position and velocity continuous
        # at the via time the previous segment is done: the offset is what segment i moved in its advance
        T, a_ = path.points[i + 1].t - pt.t, pt.advance
        D, pa = T * (1 + a_), seg.spec.accel
        tau = a_ * T
        v = 1 / (D * (1 - (pa + seg.spec.decel) / 2))
        sigma = 0.5 * v / (pa * D) * tau**2 if tau <= pa * D else v * (tau - 0.5 * pa * D)
        dev = np.linalg.norm(task.p[index(task, pt.t)] - pt.p)
        assert 0 < dev <= sigma * seg.geometry.length * (1 + 1e-9)
        assert np.linalg.norm(task.dp[index(task, pt.t)]) > 0.01  # it does not stop


def test_ad_velocity_and_acceleration_equal_finite_differences(path):
    from workbench.batch import BatchFunction

    f = BatchFunction(path.function())
    switches = np.array(
        [
            s.start + x
            for s in path.segments
            for x in (0, s.profile.t_accel, s.profile.D - s.profile.t_decel, s.profile.D)
        ]
    )
    t = np.random.default_rng(0).uniform(0, 30, 400)
    t = t[np.min(np.abs(t[:, None] - switches[None, :]), axis=1) > 1e-4]  # not across an acceleration step
    h = 1e-6
    X, Xp, Xm = f(t, batch=True), f(t + h, batch=True), f(t - h, batch=True)
    fd = (Xp - Xm) / (2 * h)
    for value, deriv in ((slice(0, 3), slice(3, 6)), (slice(3, 6), slice(6, 9)), (24, 25), (25, 26)):
        assert np.max(np.abs(fd[:, value] - X[:, deriv])) <= 1e-6 * max(1.0, np.max(np.abs(X[:, deriv])))


def test_orientation_is_angle_axis_interpolation_about_z0(path, task):
    assert path.planar
    R = task.R
    assert np.allclose(R[:, 0, 0], np.cos(task.phi), atol=1e-12) and np.allclose(
        R[:, 1, 0], np.sin(task.phi), atol=1e-12
    )
    # within segment 1 (no blend) phi follows the segment's own sigma times the angle change
    seg = path.segments[0]
    m = task.t <= path.segments[1].start
    rate = sigma_rates(path, task.t[m])[:, 0]
    assert np.allclose(task.dphi[m], rate * seg.rot_angle, atol=1e-12)
    assert seg.rot_angle == pytest.approx(math.pi / 4)


def test_via_deviation_is_the_closest_approach_recomputed_from_the_samples(path, task):
    """closest_m is the smallest distance over the blend window, at_time_m the one at the via time."""
    rows = path.via_deviations(task)
    vias = [i for i, p in enumerate(path.points) if p.kind == "via"]
    assert [r["point"] for r in rows] == [i + 1 for i in vias] and rows
    for r, i in zip(rows, vias, strict=True):
        d = np.linalg.norm(task.p - path.points[i].p, axis=1)
        window = (task.t >= path.segments[i - 1].start) & (task.t <= path.segments[i].end)
        assert r["closest_m"] == pytest.approx(d[window].min(), abs=1e-15)
        assert r["at_time_m"] == pytest.approx(d[index(task, path.points[i].t)], abs=1e-15)
        assert r["closest_m"] <= r["at_time_m"] and r["closest_m"] < 0.5 * d[window].max()


def test_the_yaw_of_a_tilted_rotation_is_unwrapped_through_pi():
    """About an axis off z0 the yaw comes from R; past +-pi it must stay continuous."""
    pts = [
        PathPoint(0.0, np.array([0.6, 0.0, 0.5]), angle=2.9, axis=np.array([0.1, 0.0, 1.0])),
        PathPoint(2.0, np.array([0.6, 0.2, 0.5]), angle=3.6, axis=np.array([0.1, 0.0, 1.0])),
        PathPoint(4.0, np.array([0.6, 0.0, 0.5]), angle=0.5, axis=np.array([0.0, 0.2, 1.0])),
    ]
    path = build_path(pts, [SegmentSpec("line"), SegmentSpec("line")])
    assert not path.planar
    task = path.sample(500.0)
    raw = np.arctan2(task.R[:, 1, 0], task.R[:, 0, 0])
    assert np.abs(np.diff(raw)).max() > 6  # the wrapped yaw jumps ...
    assert np.abs(np.diff(task.phi)).max() < 0.05  # ... the sampled one does not
    assert np.allclose(task.phi, np.unwrap(raw), atol=1e-12)


def test_limit_ratios_are_the_peaks_over_the_limits(scara, stairway_path, stairway_task):
    """check_limits against the Lagrangian torque B ddq + C dq + g (another path than Newton-Euler)."""
    from workbench.ocp.joints import task_to_joints
    from workbench.ocp.retime import check_limits

    traj = task_to_joints(scara, stairway_path, stairway_task, 1, scara.limits)
    c = check_limits(scara, traj, scara.limits)
    B, C, g = scara.mass_matrix(traj.q), scara.coriolis(traj.q, traj.dq), scara.gravity(traj.q)
    tau = np.einsum("nij,nj->ni", B, traj.ddq) + np.einsum("nij,nj->ni", C, traj.dq) + g
    assert np.allclose(c.tau, np.abs(tau).max(axis=0) / scara.limits.tau_max, rtol=1e-9)
    assert np.allclose(c.dq, np.abs(traj.dq).max(axis=0) / scara.limits.dq_max, rtol=1e-12)
    assert np.allclose(c.ddq, np.abs(traj.ddq).max(axis=0) / scara.limits.ddq_max, rtol=1e-12)
    assert c.worst == pytest.approx(max(c.tau.max(), c.dq.max(), c.ddq.max()))


def test_general_axis_orientation_gives_consistent_angular_velocity():
    pts = [
        PathPoint(0.0, np.array([0.6, 0.0, 0.5]), angle=0.0, axis=np.array([1.0, 0, 0])),
        PathPoint(2.0, np.array([0.6, 0.2, 0.5]), angle=0.8, axis=np.array([0.0, 1.0, 1.0])),
    ]
    path = build_path(pts, [SegmentSpec("line")])
    assert not path.planar
    task = path.sample(500.0)
    dR = (task.R[2:] - task.R[:-2]) / (2 / 500.0)
    W = dR @ task.R[1:-1].transpose(0, 2, 1)
    # central differences over 4 ms: O(h) error only where the acceleration steps
    assert np.allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1), task.omega[1:-1], atol=5e-4)
    from scipy.spatial.transform import Rotation

    end = Rotation.from_rotvec(0.8 * np.array([0, 1, 1]) / math.sqrt(2)).as_matrix()
    assert np.allclose(task.R[-1], end, atol=1e-12)


def test_plan_samples_at_the_default_rate():
    from workbench.ocp.planner import plan

    pts = [PathPoint(0.0, np.array([0.6, 0.0, 0.5])), PathPoint(2.0, np.array([0.7, 0.1, 0.5]))]
    task = plan(pts, [SegmentSpec("line")])
    assert task.t.size == 2001 and np.allclose(task.p[-1], [0.7, 0.1, 0.5], atol=1e-12)


@pytest.mark.parametrize(
    "points, segments, message",
    [
        ([(0, "path"), (0, "path")], ["line"], "must be later"),
        ([(0, "via"), (1, "path")], ["line"], "first and the last point must be path points"),
        ([(0, "path"), (1, "path")], ["zigzag"], "kind must be one of"),
        ([(0, "path"), (1, "path")], [], "need 1 segments"),
        ([(0, "path")], [], "at least two points, got 1"),
    ],
)
def test_build_path_rejects(points, segments, message):
    pts = [PathPoint(t, np.array([0.6 + 0.1 * t, 0.0, 0.5]), kind) for t, kind in points]
    with pytest.raises(WorkbenchError, match=message):
        build_path(pts, [SegmentSpec(k) for k in segments])


def test_a_path_too_short_for_its_rate_is_refused(tmp_path, capsys):
    text = STAIRWAY_SHORT.replace("RATE", "50")
    path = tmp_path / "p.toml"
    path.write_text(text)
    assert main(["solve", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "plan.rate: expected at least 2 samples over the 0.005 s path" in capsys.readouterr().err


STAIRWAY_SHORT = """
[plan]
rate = RATE
time_optimal = { enabled = false }
[[plan.points]]
t = 0
position = [0.5, 0.0, 0.5]
[[plan.points]]
t = 0.005
position = [0.5, 0.001, 0.5]
[[plan.segments]]
kind = "line"
"""


def test_a_plan_that_leaves_the_workspace_names_the_time_and_segment(scara):
    """A circle between two reachable points that bulges past the outstretched arm."""
    from workbench.ocp.joints import task_to_joints

    ends = [PathPoint(0.0, np.array([0.95, 0.1, 0.5])), PathPoint(2.0, np.array([0.95, -0.1, 0.5]))]
    path = build_path(ends, [SegmentSpec("circle", radius=0.1, plane=np.array([0.0, 0.0, -1.0]))])
    task = path.sample(100.0)
    assert np.linalg.norm(task.p[:, :2], axis=1).max() == pytest.approx(1.05, abs=1e-9)
    with pytest.raises(WorkbenchError, match=r"leaves the workspace at t = 0.480 s \(segment 1\)") as exc:
        task_to_joints(scara, path, task, 1, scara.limits)
    assert exc.value.key == "plan"


# --- retiming (one solve of the shipped problem, shared) -----------------------------------


@pytest.fixture(scope="module")
def solved(shipped):
    return shipped("stairway", plots=True)


def test_outputs_of_the_stairway_problem(solved, path):
    out, summary = solved
    plan = summary["plan"]
    assert plan["duration"] == 30.0 and plan["n_samples"] == 30001 and len(plan["segments"]) == 9
    assert set(plan["time_optimal"]) >= {"trapezoid_s", "toppra_s", "ruckig_s", "ratio"}
    header = (out / "plan.csv").read_text().splitlines()[0]
    assert header == "t,x,y,z,phi,dx,dy,dz,dphi,ddx,ddy,ddz,ddphi,rx,ry,rz,wx,wy,wz"
    data = np.loadtxt(out / "plan.csv", delimiter=",", skiprows=1)
    assert data.shape == (30001, 19)
    # the SCARA turns about z0 only: its rotation vector is (0, 0, phi wrapped), omega (0, 0, dphi)
    assert np.allclose(data[:, 13:15], 0.0, atol=1e-9) and np.allclose(data[:, 16:18], 0.0, atol=1e-9)
    assert np.allclose(data[:, 15], np.angle(np.exp(1j * data[:, 4])), atol=1e-7)
    assert np.allclose(data[:, 18], data[:, 8], atol=1e-7)
    assert np.allclose(data[8000, 1:4], path.points[2].p, atol=1e-9)  # point 3 at t = 8 s (CSV keeps 10 digits)
    for png in (
        "path_3d.png",
        "plan_timeseries.png",
        "speed_profiles.png",
        "circle_substitution.png",
        "time_optimal.png",
    ):
        assert (out / png).stat().st_size > 10_000


def test_trapezoid_nlp_respects_every_limit_and_is_no_shorter_than_toppra(solved):
    to = solved[1]["plan"]["time_optimal"]
    nlp = to["methods"]["trapezoid"]
    assert nlp["status"] == "Solve_Succeeded"
    assert nlp["worst_ratio"] <= 1.0 + 1e-9  # 1 kHz resampling of the optimal timing
    assert to["trapezoid_s"] >= to["toppra_s"]
    assert to["trapezoid_s"] < 30.0  # much faster than the report's timing, within the limits
    assert all(5 - 1e-6 <= p <= 50 + 1e-6 for p in nlp["accel_percent"] + nlp["decel_percent"])


def test_toppra_and_ruckig_respect_their_limits(solved):
    methods = solved[1]["plan"]["time_optimal"]["methods"]
    rk = methods["ruckig"]
    assert max(rk["max_dq_ratio"]) <= 1 + 1e-9 and max(rk["max_ddq_ratio"]) <= 1 + 1e-9
    assert np.all(np.array(rk["peak_jerk"]) <= np.array(rk["jerk_max"]) * (1 + 1e-6))
    tp = methods["toppra"]
    assert max(tp["max_dq_ratio"]) <= 1 + 1e-6
    assert max(tp["max_ddq_ratio"]) <= 1.06  # 1.049 measured: the parametrizer, between grid points
    # the trapezoid and TOPP-RA have acceleration steps: their finite-difference jerk is far above Ruckig's
    assert max(methods["trapezoid"]["peak_jerk"]) > 10 * max(rk["jerk_max"])


def test_nominal_timing_uses_a_fraction_of_the_limits(solved):
    assert solved[1]["plan"]["nominal_limit_check"]["worst_ratio"] < 1.0


def test_spec_reads_percentages(path, scara, stairway_spec):
    spec = stairway_spec
    assert spec.path.points[3].advance == pytest.approx(0.3) and spec.path.points[6].advance == pytest.approx(0.5)
    assert [s.spec.kind for s in spec.path.segments] == [
        "spline",
        "spline",
        "line",
        "circle",
        "line",
        "spline",
        "spline",
        "circle",
        "circle",
    ]
    assert [s.geometry.radius for s in spec.path.segments if s.geometry.kind == "circle"] == [0.08, 0.18, 0.12]
    assert scara.name == "scara"


def test_rotations_about_minus_z0_have_the_opposite_yaw():
    pts = [
        PathPoint(0.0, np.array([0.6, 0.0, 0.5]), angle=0.2, axis=np.array([0.0, 0.0, -1.0])),
        PathPoint(2.0, np.array([0.7, 0.1, 0.5]), angle=0.7, axis=np.array([0.0, 0.0, -2.0])),
    ]
    assert pts[1].yaw == pytest.approx(-0.7)
    task = build_path(pts, [SegmentSpec("line")]).sample(100.0)
    assert task.phi[0] == pytest.approx(-0.2) and task.phi[-1] == pytest.approx(-0.7)


def test_too_many_samples_are_refused(tmp_path, capsys):
    text = (PROBLEMS / "stairway.toml").read_text().replace("rate = 1000.0", "rate = 1e9")
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["solve", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "plan.rate: expected a number <= 100000" in capsys.readouterr().err


def test_the_plan_summary_echoes_the_file_and_checks_the_nominal_timing(solved, path, scara, stairway_spec):
    """Keys and values of summary.plan against the problem file and a recomputation here."""
    out, summary = solved
    plan = summary["plan"]
    assert set(plan) == {
        "nominal_limit_check", "duration", "n_samples", "rate_hz", "elbow", "segments", "points",
        "via_deviation_m", "limits", "time_optimal", "ik",
    }  # fmt: skip
    assert plan["ik"] == {"kind": "closed_form", "task": ["x", "y", "z", "phi"]}
    assert plan["rate_hz"] == 1000.0 and plan["elbow"] == "up"
    assert [p["type"] for p in plan["points"]] == [p.kind for p in path.points]
    assert [p["advance_percent"] for p in plan["points"]] == pytest.approx([100 * p.advance for p in path.points])
    assert [p["t"] for p in plan["points"]] == [p.t for p in path.points]
    assert [p["angle"] for p in plan["points"]] == pytest.approx([p.angle for p in path.points])
    assert plan["points"][2]["position"] == pytest.approx(path.points[2].p.tolist())
    L = stairway_spec.limits
    assert plan["limits"] == {"dq_max": L.dq_max.tolist(), "ddq_max": L.ddq_max.tolist(), "tau_max": L.tau_max.tolist()}
    assert [s["index"] for s in plan["segments"]] == list(range(1, 10))
    ruckig = plan["time_optimal"]["methods"]["ruckig"]
    assert ruckig["jerk_max"] == [100, 150, 50, 300] and ruckig["segments"] == 9
    joints = np.loadtxt(out / "plan_joints.csv", delimiter=",", skiprows=1)
    assert (out / "plan_joints.csv").read_text().splitlines()[0] == "t," + ",".join(
        f"{k}{i}" for k in ("q", "dq", "ddq") for i in range(1, 5)
    )
    q, dq, ddq = joints[:, 1:5], joints[:, 5:9], joints[:, 9:13]
    assert np.allclose(
        scara.fk(q)[:, :3, 3], np.loadtxt(out / "plan.csv", delimiter=",", skiprows=1)[:, 1:4], atol=1e-8
    )
    tau = scara.inverse_dynamics(q, dq, ddq)
    check = plan["nominal_limit_check"]
    assert check["max_tau_ratio"] == pytest.approx((np.abs(tau).max(axis=0) / L.tau_max).tolist(), rel=1e-6)
    assert check["max_dq_ratio"] == pytest.approx((np.abs(dq).max(axis=0) / L.dq_max).tolist(), rel=1e-6)


@pytest.mark.e2e
def test_a_urdf_plan_maps_its_joints_by_the_numerical_ik_and_retimes(tmp_path, planar3r):
    """The planar 3R arm has no closed form: its plan's joints come from the numerical IK
    (positions only: the points give no angle), fk of them is the planned path, their rates
    are the finite differences of q, and TOPP-RA and Ruckig retime it (the trapezoid NLP
    needs a closed form)."""
    from tests.helpers import PLANAR3R_URDF
    from workbench.solve import solve

    text = (PROBLEMS / "planar3r-path.toml").read_text().replace("../robots/planar3r.urdf", str(PLANAR3R_URDF))
    path = tmp_path / "p.toml"
    path.write_text(text.replace("time_optimal = { enabled = false }", "time_optimal = { enabled = true }"))
    summary = solve(path, tmp_path / "out", progress=lambda m: None, plots=False)
    plan = summary["plan"]
    assert plan["ik"] == {"kind": "numerical", "task": ["x", "y"]}
    joints = np.loadtxt(tmp_path / "out" / "plan_joints.csv", delimiter=",", skiprows=1)
    task = np.loadtxt(tmp_path / "out" / "plan.csv", delimiter=",", skiprows=1)
    t, q, dq = joints[:, 0], joints[:, 1:4], joints[:, 4:7]
    assert np.abs(planar3r.fk(q)[:, :2, 3] - task[:, 1:3]).max() < 1e-8  # CSV precision
    fd = np.gradient(q, t, axis=0)
    assert np.abs(fd - dq)[1:-1].max() < 1e-3 * np.abs(dq).max()
    to = plan["time_optimal"]
    assert to["trapezoid_s"] is None and set(to["methods"]) == {"toppra", "ruckig"}
    assert 0 < to["toppra_s"] < plan["duration"] and to["methods"]["ruckig"]["status"] == "ok"


@pytest.mark.parametrize(
    "table, message",
    [
        ("rate = 0.5", "plan.rate: expected a number >= 1"),
        ("rate = 2e5", "plan.rate: expected a number <= 100000"),
        ("elbow = 'left'", "plan.elbow: expected one of 'up', 'down'"),
        ("limits = { dq_max = [1, 1, 0, 1] }", "plan.limits.dq_max[2]: expected a number > 0"),
        ("time_optimal = { enabled = false, margin = 0.6 }", "plan.time_optimal.margin: expected a number <= 0.5"),
        ("time_optimal = { enabled = false, max_iter = 0 }", "plan.time_optimal.max_iter: expected an integer >= 1"),
        ("time_optimal = { enabled = false, samples_per_phase = 0 }", "plan.time_optimal.samples_per_phase"),
        ("time_optimal = { enabled = false, compiled = 1 }", "plan.time_optimal.compiled: expected true or false"),
    ],
)
def test_bad_plan_options_name_their_key(table, message, tmp_path):
    from workbench.errors import WorkbenchError
    from workbench.solve import solve

    text = STAIRWAY_SHORT.replace("RATE", "1000").replace("time_optimal = { enabled = false }\n", "")
    if not table.startswith("time_optimal"):
        text = text.replace("[plan]\n", "[plan]\ntime_optimal = { enabled = false }\n")
    text = text.replace("rate = 1000\n", "" if table.startswith("rate") else "rate = 1000\n")
    path = tmp_path / "p.toml"
    path.write_text(text.replace("[plan]\n", f"[plan]\n{table}\n"))
    with pytest.raises(WorkbenchError, match=message.replace("[", r"\[").replace("]", r"\]")):
        solve(path, tmp_path / "out", progress=lambda m: None, plots=False)


def test_the_plans_joint_motion_names_ranges_and_singularities(scara):
    """A joint range left along the path names the joint, the time and the other elbow; a path
    through the outstretched arm is singular (rates NaN where allowed, an error where not)."""
    from workbench.ocp.joints import task_to_joints

    ends = [PathPoint(0.0, np.array([0.6, 0.0, 0.5])), PathPoint(2.0, np.array([1.0, 0.0, 0.5]))]
    path = build_path(ends, [SegmentSpec("line")])
    task = path.sample(100.0)
    with pytest.raises(WorkbenchError, match=r"passes a kinematic singularity at t = 2.000 s \(segment 1\)"):
        task_to_joints(scara, path, task, 1, scara.limits)
    joints = task_to_joints(scara, path, task, 1, scara.limits, singular_ok=True)
    assert np.isnan(joints.dq[-1]).all() and np.isfinite(joints.dq[:-1]).all()
    J = scara.jacobian(joints.q[50])[[0, 1, 2, 5]]
    assert np.allclose(J @ joints.dq[50], np.concatenate([task.dp[50], [task.dphi[50]]]), atol=1e-12)
    narrow = replace(scara.limits, q_max=np.array([3.0, 1.0, 1.0, 6.0]))
    with pytest.raises(
        WorkbenchError, match=r"joint theta2 = 1.\d+ leaves its range \[.*, 1\] at t = 0.000 s .*try elbow = 'down'"
    ):
        task_to_joints(scara, path, task, 1, narrow)
    low = replace(scara.limits, q_min=np.array([-3.0, -1.0, 0.0, -6.0]))
    with pytest.raises(WorkbenchError, match="try elbow = 'up'"):
        task_to_joints(scara, path, task, -1, low)


def test_the_implicit_ik_nlp_finds_the_closed_form_nlp_s_timing(scara, stairway_spec):
    """The trapezoid NLP of an arm without a closed-form IK (joints as variables held on the
    path by equalities) is the same problem as the SCARA's closed-form one: same optimum."""
    from workbench.ocp.retime import time_optimal_trapezoids
    from workbench.tasks import TaskSpace

    path, limits = stairway_spec.path, stairway_spec.limits
    plan_joints = task_to_joints(scara, path, path.sample(100.0), 1, limits)
    common = dict(samples_per_phase=3, optimize_phases=False, margin=0.01)
    closed = time_optimal_trapezoids(
        scara, path, lambda p, phi: scara.analytic_ik.expression(p, phi, 1), limits, **common
    )

    def q_guess(t):
        return np.column_stack([np.interp(t, plan_joints.t, plan_joints.q[:, j]) for j in range(4)])

    implicit = time_optimal_trapezoids(
        scara, path, None, limits, space=TaskSpace(("x", "y", "z", "phi")), q_guess=q_guess, **common
    )
    assert implicit.status == "Solve_Succeeded"
    assert np.allclose(implicit.detail["durations_s"], closed.detail["durations_s"], rtol=1e-5)
    with pytest.raises(SolverError, match="square task"):
        time_optimal_trapezoids(scara, path, None, limits, space=TaskSpace(("x", "y", "z")), q_guess=q_guess, **common)


def test_the_nlp_s_derivatives_through_the_windows_are_casadi_s_ad_of_it(scara, stairway_spec):
    """The constraint Jacobian and the Lagrangian's Hessian that IPOPT is handed (each segment's
    samples differentiated in its window, carried to the variables by the window's constant
    Jacobian) are CasADi's AD of the same NLP, away from the plan's timing, for the closed form
    (the robot's and the trapezoid's parts compiled, and interpreted) and for the implicit IK (its joints as variables; L-BFGS, so no Hessian); and both ways of
    differentiating reach the same optimum in the same iterations."""
    import casadi as ca

    from workbench.ocp.retime import build_trapezoid_nlp, time_optimal_trapezoids
    from workbench.tasks import TaskSpace

    path, limits = stairway_spec.path, stairway_spec.limits
    plan_joints = task_to_joints(scara, path, path.sample(100.0), 1, limits)

    def q_guess(t):
        return np.column_stack([np.interp(t, plan_joints.t, plan_joints.q[:, j]) for j in range(4)])

    ik = lambda p, phi: scara.analytic_ik.expression(p, phi, 1)  # noqa: E731
    closed = build_trapezoid_nlp(scara, path, ik, limits, samples_per_phase=2, margin=0.01)
    interpreted = build_trapezoid_nlp(scara, path, ik, limits, samples_per_phase=2, margin=0.01, compiled=False)
    implicit = build_trapezoid_nlp(
        scara, path, None, limits, samples_per_phase=2, space=TaskSpace(("x", "y", "z", "phi")), q_guess=q_guess
    )
    assert set(closed.derivatives) == {"jac_g", "hess_lag"} and set(implicit.derivatives) == {"jac_g"}
    rng = np.random.default_rng(7)
    for nlp in (closed, interpreted, implicit):
        opti = nlp.opti
        ad = ca.nlpsol("ad", "ipopt", {"x": opti.x, "f": opti.f, "g": opti.g}, {"ipopt": {"sb": "yes"}})
        x = opti.debug.value(opti.x, opti.initial()) * (1 + 0.05 * rng.standard_normal(opti.nx))
        g, J = (m.full() for m in nlp.derivatives["jac_g"](x, []))
        g_ad, J_ad = (m.full() for m in ad.get_function("nlp_jac_g")(x, []))
        assert np.array_equal(g, g_ad)
        assert np.abs(J - J_ad).max() <= 1e-12 * np.abs(J_ad).max()
        if "hess_lag" in nlp.derivatives:
            lam_g = rng.standard_normal(opti.ng)
            H = nlp.derivatives["hess_lag"](x, [], 1.0, lam_g).full()
            H_ad = ad.get_function("nlp_hess_l")(x, [], 1.0, lam_g).full()
            assert np.abs(H - H_ad).max() <= 1e-12 * np.abs(H_ad).max()
    common = dict(samples_per_phase=2, optimize_phases=False, margin=0.01)
    windows, by_ad = (
        time_optimal_trapezoids(scara, path, ik, limits, **common, derivatives=d) for d in ("windows", "ad")
    )
    assert windows.status == by_ad.status == "Solve_Succeeded"
    assert windows.detail["iterations"] == by_ad.detail["iterations"]
    assert np.allclose(windows.detail["durations_s"], by_ad.detail["durations_s"], rtol=1e-9, atol=0)
