r"""Timing the planned path against the robot's limits: trapezoid NLP, TOPP-RA, Ruckig.

* :func:`time_optimal_trapezoids`: a CasADi NLP (IPOPT) choosing each segment's
  duration and phase fractions to minimize the total time, with the joint velocity,
  acceleration and torque limits imposed at samples inside every phase of every
  segment, through the robot's inverse kinematics and inverse dynamics: the closed form
  as an expression, or, for arms without one, the joints at every sample as variables of
  the NLP held on the path by equality constraints (an implicit IK).
* :func:`toppra_retime`: TOPP-RA on the joint path of the planned trajectory, piece by
  piece between path points (where the motion stops), with the constant-acceleration
  parametrizer (toppra's default output exceeds the acceleration limits between grid
  points).
* :func:`ruckig_retime`: jerk-limited point-to-point motions through the joint
  configurations of the points (Ruckig's intermediate waypoints need its cloud API,
  so each segment is one call); via points are passed with the planned joint velocity.

:func:`check_limits` resamples any joint trajectory densely and reports the largest
ratio of each quantity to its limit, so that every timing is judged the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..batch import BatchFunction
from ..errors import SolverError
from ..robots import Limits, Robot
from ..tasks import REFERENCE, TaskSpace, pose_error, reference_rates
from ..trajectory import JointTrajectory, sample_count
from .joints import task_to_joints
from .numerical_ik import inverse_kinematics
from .planner import Path
from .timing import trapezoid

IK = Callable[[ca.SX, ca.SX], ca.SX]  # (p (3,), phi) -> q (n,), symbolic


@dataclass(frozen=True)
class LimitCheck:
    """Largest |value| / limit over the samples, per quantity and joint (n,) each."""

    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    peak_jerk: np.ndarray  # (n,) largest |d ddq / dt| by finite differences [unit/s^3]

    @property
    def worst(self) -> float:
        return float(max(self.dq.max(), self.ddq.max(), self.tau.max()))

    def as_dict(self) -> dict:
        return {
            "max_dq_ratio": self.dq.tolist(),
            "max_ddq_ratio": self.ddq.tolist(),
            "max_tau_ratio": self.tau.tolist(),
            "worst_ratio": self.worst,
            "peak_jerk": self.peak_jerk.tolist(),
        }


@dataclass(frozen=True)
class Retiming:
    """A timing of the path: ``duration`` [s], the sampled joint trajectory, its limit
    check, solver status and wall time [s]."""

    method: str
    duration: float
    trajectory: JointTrajectory
    check: LimitCheck
    status: str
    solve_s: float
    detail: dict


def check_limits(robot: Robot, traj: JointTrajectory, limits: Limits) -> LimitCheck:
    """Ratios of |dq|, |ddq| and |tau| (inverse dynamics of the samples) to the limits."""
    tau = robot.inverse_dynamics(traj.q, traj.dq, traj.ddq)
    dt = np.diff(traj.t)
    jerk = np.nanmax(np.abs(np.diff(traj.ddq, axis=0) / dt[:, None]), axis=0) if len(dt) else np.zeros(robot.n)
    return LimitCheck(  # NaN rates (singular samples of a plan) are left out
        dq=np.nanmax(np.abs(traj.dq), axis=0) / limits.dq_max,
        ddq=np.nanmax(np.abs(traj.ddq), axis=0) / limits.ddq_max,
        tau=np.nanmax(np.abs(tau), axis=0) / limits.tau_max,
        peak_jerk=jerk,
    )


YAW_TASK = TaskSpace.named("position_yaw")  # the task [p, phi] of a planar path


def joint_state_function(robot: Robot, ik: IK) -> ca.Function:
    """(x, dx, ddx) of the task [p, phi] -> (q, dq, ddq, tau), through the symbolic IK and the
    analytic Jacobian (rows x, y, z, yaw of the geometric one; exact for rotations about z0)."""
    x, dx, ddx = ca.SX.sym("x", 4), ca.SX.sym("dx", 4), ca.SX.sym("ddx", 4)
    q = ik(x[:3], x[3])
    rows = YAW_TASK.rows
    J = robot.fn.jacobian(q)[rows, :]
    dq = ca.solve(J, dx)
    ddq = ca.solve(J, ddx - robot.fn.jdot_dq(q, dq)[rows])
    tau = robot.fn.inverse_dynamics(q, dq, ddq)
    return ca.Function("joint_state", [x, dx, ddx], [q, dq, ddq, tau])


def implicit_joint_state(robot: Robot, space: TaskSpace) -> ca.Function:
    """(q, reference u) -> (task error e, dq, ddq, tau): the NLP holds e = 0 at its joint
    variables, and the rates follow from the (square) task Jacobian as in the closed form."""
    q, u = ca.SX.sym("q", robot.n), ca.SX.sym("u", REFERENCE.size)
    ref = REFERENCE.split(u)
    e = pose_error(robot.fn.fk(q), ref)[space.index]
    dx, ddx = (r[space.index] for r in reference_rates(ref))
    J = robot.fn.jacobian(q)[space.rows, :]
    dq = ca.solve(J, dx)
    ddq = ca.solve(J, ddx - robot.fn.jdot_dq(q, dq)[space.rows])
    return ca.Function("implicit_joint_state", [q, u], [e, dq, ddq, robot.fn.inverse_dynamics(q, dq, ddq)])


def time_optimal_trapezoids(
    robot: Robot,
    path: Path,
    ik: IK | None,
    limits: Limits,
    samples_per_phase: int = 12,
    optimize_phases: bool = True,
    margin: float = 0.0,
    sample: Callable[[Path, np.ndarray, np.ndarray, np.ndarray], JointTrajectory] | None = None,
    ipopt: dict | None = None,
    expand: bool = False,
    space: TaskSpace | None = None,
    q_guess: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Retiming:
    """Minimize sum T_k over segment durations (and phase fractions) subject to the limits.

    The geometry stays that of ``path``; the advances stay fractions of the durations.
    ``margin``: the limits are tightened by this fraction inside the NLP, so that the
    dense resampling stays within the true limits between samples. ``sample`` turns the
    optimal timing into a sampled joint trajectory (the stage passes the planner's).
    ``ik=None``: an arm without a closed-form IK, its square task ``space``; the joints at
    the samples are variables, started from ``q_guess(t)`` (the plan's joints at times t).
    """
    implicit = ik is None
    if implicit and (space is None or q_guess is None or space.m != robot.n):
        raise SolverError("plan.time_optimal", "unsupported", "the implicit-IK NLP needs a square task and a guess")
    if not implicit and not path.planar:
        raise SolverError("plan.time_optimal", "unsupported", "the trapezoid NLP needs orientations about z0")
    K = len(path.segments)
    T0 = np.array([path.points[k + 1].t - path.points[k].t for k in range(K)])
    adv = np.array([path.points[k].advance for k in range(K)])
    pa0 = np.array([s.profile.pa for s in path.segments])
    pd0 = np.array([s.profile.pd for s in path.segments])
    opti = ca.Opti()
    T = opti.variable(K)
    pa = opti.variable(K) if optimize_phases else ca.DM(pa0)
    pd = opti.variable(K) if optimize_phases else ca.DM(pd0)
    starts, D, t_k = [], [], ca.MX(path.points[0].t)
    for k in range(K):
        starts.append(t_k - adv[k] * T[k])
        D.append(T[k] * (1 + adv[k]))
        t_k = t_k + T[k]
    joint = implicit_joint_state(robot, space) if implicit else joint_state_function(robot, ik)
    fr = np.linspace(0.002, 0.998, samples_per_phase)
    columns, guesses = [], []
    for k in range(K):
        # a sample in segment k's window sees only segments k-1, k, k+1 move (the others
        # are done or not started: build_path and the constraints below keep it so)
        task, near = (_local_reference if implicit else _local_task)(path, k)
        ta, td = pa[k] * D[k], pd[k] * D[k]
        ts = [
            starts[k] + lo + f * length for lo, length in ((0, ta), (ta, D[k] - ta - td), (D[k] - td, td)) for f in fr
        ]
        w = ca.vertcat(*[ca.vertcat(starts[j], D[j], pa[j], pd[j]) for j in near])
        M = len(ts)
        if implicit:
            Q = opti.variable(robot.n, M)
            E, *rates = joint.map(M)(Q, task.map(M)(ca.horzcat(*ts), ca.repmat(w, 1, M)))
            opti.subject_to(ca.vec(E) == 0)
            guesses.append((Q, ca.horzcat(*ts)))
            columns.append(rates)
        else:
            X, dX, ddX = task.map(M)(ca.horzcat(*ts), ca.repmat(w, 1, M))
            columns.append(joint.map(M)(X, dX, ddX)[1:])
    dq, ddq, tau = (ca.horzcat(*[c[i] for c in columns]) for i in range(3))
    M = dq.shape[1]
    scale = 1.0 - margin
    for value, lim in ((dq, limits.dq_max), (ddq, limits.ddq_max), (tau, limits.tau_max)):
        bound = ca.repmat(ca.DM(lim * scale), 1, M)
        opti.subject_to(opti.bounded(-bound, value, bound))
    opti.subject_to(opti.bounded(0.05 * T0, T, 20 * T0))
    if optimize_phases:
        opti.subject_to(opti.bounded(0.05, pa, 0.5))
        opti.subject_to(opti.bounded(0.05, pd, 0.5))
    times = [ca.MX(path.points[0].t)]
    for k in range(K):
        times.append(times[-1] + T[k])
    for k in range(1, K):
        opti.subject_to(starts[k] >= times[k - 1] + 1e-3)  # only neighbours overlap
    opti.minimize(ca.sum1(T))
    opti.set_initial(T, T0)
    if optimize_phases:
        opti.set_initial(pa, pa0)
        opti.set_initial(pd, pd0)
    for Q, ts in guesses:  # the plan's joints at the samples' times of the plan's own timing
        opti.set_initial(Q, q_guess(np.atleast_1d(np.array(opti.value(ts, opti.initial())).ravel())).T)
    opti.solver(
        "ipopt",
        {"expand": expand, "print_time": False},
        {"print_level": 0, "max_iter": 1000, "tol": 1e-8, "sb": "yes"}
        # the implicit IK's exact Hessian (second derivatives of the dynamics at every joint
        # variable) costs 1 s an iteration on the UR5; L-BFGS reaches the same optimum 5x sooner
        | ({"hessian_approximation": "limited-memory"} if implicit else {})
        | (ipopt or {}),
    )
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        status = sol.stats()["return_status"]
        value = sol.value
    except RuntimeError:
        status = opti.stats()["return_status"]
        raise SolverError(
            "plan.time_optimal", status, "no timing of these trapezoids meets the joint limits (check [plan.limits])"
        ) from None
    solve_s = time.perf_counter() - t0
    Tv = np.atleast_1d(value(T))
    pav = np.atleast_1d(value(pa)) if optimize_phases else pa0
    pdv = np.atleast_1d(value(pd)) if optimize_phases else pd0
    traj = sample(path, Tv, pav, pdv) if sample else None
    check = check_limits(robot, traj, limits) if traj is not None else None
    return Retiming(
        method="trapezoid-nlp",
        duration=float(Tv.sum()),
        trajectory=traj,
        check=check,
        status=status,
        solve_s=solve_s,
        detail={
            "durations_s": Tv.tolist(),
            "accel_percent": (100 * pav).tolist(),
            "decel_percent": (100 * pdv).tolist(),
            "samples": M,
            "iterations": int(opti.stats()["iter_count"]),
        },
    )


def _local_reference(path: Path, k: int) -> tuple[ca.Function, list[int]]:
    """(t, windows of segments k-1..k+1) -> the REFERENCE row at t in segment k's window."""
    near = [j for j in (k - 1, k, k + 1) if 0 <= j < len(path.segments)]
    t, w = ca.SX.sym("t"), ca.SX.sym("w", 4 * len(near))
    windows = [tuple(w[4 * i + c] for c in range(4)) for i in range(len(near))]
    return ca.Function(f"reference{k}", [t, w], [path.reference(t, near, windows)]), near


def _local_task(path: Path, k: int) -> tuple[ca.Function, list[int]]:
    """(t, windows of segments k-1..k+1) -> (x, dx, ddx) of the task [p, phi] in segment k's window."""
    near = [j for j in (k - 1, k, k + 1) if 0 <= j < len(path.segments)]
    t, w = ca.SX.sym("t"), ca.SX.sym("w", 4 * len(near))
    p, phi, _ = path.state(t, near, [tuple(w[4 * i + c] for c in range(4)) for i in range(len(near))])
    x = ca.vertcat(p, phi)
    dx = ca.jacobian(x, t)
    return ca.Function(f"task{k}", [t, w], [x, dx, ca.jacobian(dx, t)]), near


def toppra_retime(
    robot: Robot,
    traj: JointTrajectory,
    stops: list[float],
    limits: Limits,
    rate: float = 1000.0,
    gridpoints_per_piece: int = 1001,
) -> Retiming:
    """TOPP-RA over the joint path of ``traj``, one piece between consecutive ``stops`` [s].

    Each piece is a cubic spline of the joint path against its joint-space arc length
    (scaled by the velocity limits), knots every 20 ms of the planned motion.
    """
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("ERROR")
    n = robot.n
    vel = constraint.JointVelocityConstraint(np.column_stack([-limits.dq_max, limits.dq_max]))
    acc = constraint.JointAccelerationConstraint(np.column_stack([-limits.ddq_max, limits.ddq_max]))
    tau = constraint.JointTorqueConstraint(
        lambda q, dq, ddq: robot.inverse_dynamics(q, dq, ddq),
        np.column_stack([-limits.tau_max, limits.tau_max]),
        np.zeros(n),
    )
    pieces, total, t_offset = [], 0.0, 0.0
    t0 = time.perf_counter()
    grid = 0
    for a, b in zip(stops[:-1], stops[1:], strict=True):
        mask = (traj.t >= a - 1e-9) & (traj.t <= b + 1e-9)
        Q = traj.q[mask][:: max(1, int(round(0.02 * rate)))]  # a knot every 20 ms
        if not np.array_equal(Q[-1], traj.q[mask][-1]):
            Q = np.vstack([Q, traj.q[mask][-1]])
        ds = np.linalg.norm(np.diff(Q, axis=0) / limits.dq_max, axis=1)
        keep = np.concatenate([[True], ds > 1e-9])
        Q, s = Q[keep], np.concatenate([[0.0], np.cumsum(ds[keep[1:]])])
        if len(Q) < 2:  # the joints hold still over this piece: nothing to time
            continue
        s = s / s[-1]
        gridpoints = np.linspace(0, 1, gridpoints_per_piece)
        try:  # the library's own failures (a degenerate spline, its grid) become one line
            geo = toppra.SplineInterpolator(s, Q, bc_type="not-a-knot" if len(Q) > 3 else "natural")
            instance = algo.TOPPRA([vel, acc, tau], geo, gridpoints=gridpoints, parametrizer="ParametrizeConstAccel")
            jt = instance.compute_trajectory(0, 0)
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            raise SolverError(
                "plan.time_optimal (toppra)", "failed", f"the piece from {a:g} s to {b:g} s: {exc}"
            ) from None
        if jt is None:
            raise SolverError(
                "plan.time_optimal (toppra)",
                "infeasible",
                f"no parametrization of the piece from {a:g} s to {b:g} s meets the limits",
            )
        grid += len(gridpoints)
        pieces.append((t_offset, jt))
        t_offset += jt.duration
        total += jt.duration
    solve_s = time.perf_counter() - t0
    if not pieces:
        raise SolverError(
            "plan.time_optimal (toppra)", "no motion", "the path does not move the joints: nothing to time"
        )
    out = _sample_pieces(pieces, total, rate, n, lambda jt, tl: (jt.eval(tl), jt.evald(tl), jt.evaldd(tl)))
    return Retiming(
        "toppra",
        total,
        out,
        check_limits(robot, out, limits),
        "ok",
        solve_s,
        {"pieces": len(pieces), "gridpoints": grid},
    )


def ruckig_retime(
    robot: Robot,
    waypoints: np.ndarray,
    velocities: np.ndarray,
    limits: Limits,
    jerk_max: np.ndarray,
    rate: float = 1000.0,
) -> Retiming:
    """Jerk-limited motions through ``waypoints`` (K, n), passing each with ``velocities`` (K, n)."""
    from ruckig import InputParameter, Result, Ruckig, RuckigError, Trajectory

    n = robot.n
    otg = Ruckig(n)
    pieces, total = [], 0.0
    t0 = time.perf_counter()
    for k in range(len(waypoints) - 1):
        inp = InputParameter(n)
        inp.current_position, inp.target_position = waypoints[k].tolist(), waypoints[k + 1].tolist()
        inp.current_velocity, inp.target_velocity = velocities[k].tolist(), velocities[k + 1].tolist()
        inp.current_acceleration = inp.target_acceleration = [0.0] * n
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = (
            limits.dq_max.tolist(),
            limits.ddq_max.tolist(),
            jerk_max.tolist(),
        )
        tr = Trajectory(n)
        try:
            result = otg.calculate(inp, tr)
        except RuckigError as exc:  # e.g. jerk limits too small to reach the target in its time range
            first = next((line for line in str(exc).splitlines() if line.strip()), "")
            raise SolverError("plan.time_optimal (ruckig)", "error", f"segment {k + 1}: {first}") from None
        if result not in (Result.Working, Result.Finished):
            raise SolverError("plan.time_optimal (ruckig)", str(result), f"segment {k + 1}")
        pieces.append((total, tr))
        total += tr.duration
    solve_s = time.perf_counter() - t0

    def at(tr, tl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = zip(*(tr.at_time(x) for x in tl), strict=True) if len(tl) else ([], [], [])
        return np.array(q).reshape(-1, n), np.array(dq).reshape(-1, n), np.array(ddq).reshape(-1, n)

    out = _sample_pieces(pieces, total, rate, n, at)
    return Retiming(
        "ruckig",
        total,
        out,
        check_limits(robot, out, limits),
        "ok",
        solve_s,
        {"segments": len(pieces), "jerk_max": jerk_max.tolist()},
    )


def _sample_pieces(pieces: list, total: float, rate: float, n: int, evaluate: Callable) -> JointTrajectory:
    """Sample consecutive pieces ``(offset [s], piece)`` at ``rate`` up to ``total`` [s];
    ``evaluate(piece, local_times)`` gives (q, dq, ddq) of a piece."""
    sample_count(total, rate, "plan.rate", f"the {total:.6g} s retimed motion at {rate:.6g} Hz")
    t = np.arange(int(np.floor(total * rate)) + 1) / rate
    if t[-1] < total:
        t = np.append(t, total)
    q, dq, ddq = (np.empty((len(t), n)) for _ in range(3))
    for k, (off, piece) in enumerate(pieces):
        end = pieces[k + 1][0] if k + 1 < len(pieces) else np.inf
        m = (t >= off) & (t < end)
        q[m], dq[m], ddq[m] = evaluate(piece, np.clip(t[m] - off, 0.0, piece.duration))
    return JointTrajectory(t=t, q=q, dq=dq, ddq=ddq)


def sigma_rates(path: Path, t: np.ndarray) -> np.ndarray:
    """d sigma_k / dt of every segment at times ``t`` (N,): (N, K), for speed-profile plots."""
    ts = ca.SX.sym("t")
    rates = [ca.jacobian(trapezoid(ts - s.start, s.profile.D, s.profile.pa, s.profile.pd), ts) for s in path.segments]
    f = ca.Function("rates", [ts], [ca.vertcat(*rates)])
    return BatchFunction(f)(t, batch=True)


@dataclass(frozen=True)
class TimeOptimal:
    """Options of the three timings: NLP samples per phase, whether the NLP chooses the phase
    fractions, its limit margin and IPOPT iteration cap, and Ruckig's jerk limits (n,)."""

    enabled: bool = True
    samples_per_phase: int = 12
    optimize_phases: bool = True
    margin: float = 0.01
    jerk_max: np.ndarray | None = None
    max_iter: int = 1000


def retime_all(
    robot: Robot,
    path: Path,
    joints: JointTrajectory,
    limits: Limits,
    elbow: int,
    rate: float,
    options: TimeOptimal,
    progress: Callable[[str], None] = lambda message: None,
    ik=None,
) -> dict[str, Retiming]:
    """The trapezoid NLP, TOPP-RA and Ruckig on the same path, each resampled at ``rate``;
    ``joints`` is the plan's joint trajectory (TOPP-RA's path, Ruckig's via velocities).
    The trapezoid NLP maps the path to the joints inside the NLP: by the closed-form IK of a
    planar path, or, for arms without one whose task is square, by joint variables held on
    the path (an implicit IK); redundant arms get TOPP-RA and Ruckig only. ``ik``: the IK
    of the plan's joints (default the robot's)."""
    ik = ik or inverse_kinematics(robot)
    out: dict[str, Retiming] = {}
    analytic = robot.analytic_ik is not None
    if analytic or ik.space.m == robot.n:

        def sample(p: Path, T, pa, pd) -> JointTrajectory:
            retimed = p.retimed(T, pa, pd)
            return task_to_joints(robot, retimed, retimed.sample(rate), elbow, limits, ik=None if analytic else ik)

        def q_guess(t: np.ndarray) -> np.ndarray:
            return np.column_stack([np.interp(t, joints.t, joints.q[:, j]) for j in range(robot.n)])

        progress("plan: time-optimal trapezoids (CasADi NLP, IPOPT" + ("" if analytic else ", implicit IK") + ")")
        out["trapezoid"] = time_optimal_trapezoids(
            robot,
            path,
            (lambda p, phi: ik.expression(p, phi, elbow)) if analytic else None,
            limits,
            samples_per_phase=options.samples_per_phase,
            optimize_phases=options.optimize_phases,
            margin=options.margin,
            sample=sample,
            ipopt={"max_iter": options.max_iter},
            space=None if analytic else ik.space,
            q_guess=q_guess,
        )
        progress(f"plan: trapezoids {out['trapezoid'].duration:.3f} s")
    progress("plan: TOPP-RA on the path")
    stops = [p.t for p in path.points if p.kind == "path"]
    out["toppra"] = toppra_retime(robot, joints, stops, limits, rate)
    progress(f"plan: TOPP-RA {out['toppra'].duration:.3f} s; Ruckig through the points")
    P = np.array([p.p for p in path.points])
    yaws = np.array([p.yaw for p in path.points])
    R = np.array([p.R for p in path.points])
    waypoints, _ = ik.solve(P, yaws, elbow, R=R)  # theta1 unwrapped along the points
    vel = np.zeros_like(waypoints)
    for i, p in enumerate(path.points):
        if p.kind == "via":
            k = int(np.argmin(np.abs(joints.t - p.t)))
            vel[i] = np.clip(joints.dq[k], -0.99 * limits.dq_max, 0.99 * limits.dq_max)
    jerk_max = options.jerk_max if options.jerk_max is not None else 10.0 * limits.ddq_max
    out["ruckig"] = ruckig_retime(robot, waypoints, vel, limits, jerk_max, rate)
    return out
