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
from functools import lru_cache

import casadi as ca
import numpy as np

from ..batch import BatchFunction
from ..errors import SolverError, one_line
from ..robots import Limits, Robot
from ..tasks import REFERENCE, TaskSpace, pose_error, reference_rates
from ..trajectory import JointTrajectory, sample_count
from .joints import task_to_joints
from .numerical_ik import inverse_kinematics
from .planner import Path
from .timing import trapezoid

IK = Callable[[ca.SX, ca.SX], ca.SX]  # (p (3,), phi) -> q (n,), symbolic
Sym = ca.SX | ca.MX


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
    derivatives: str = "windows",
    compiled: bool = True,
) -> Retiming:
    """Minimize sum T_k over segment durations (and phase fractions) subject to the limits.

    The geometry stays that of ``path``; the advances stay fractions of the durations.
    ``margin``: the limits are tightened by this fraction inside the NLP, so that the
    dense resampling stays within the true limits between samples. ``sample`` turns the
    optimal timing into a sampled joint trajectory (the stage passes the planner's).
    ``ik=None``: an arm without a closed-form IK, its square task ``space``; the joints at
    the samples are variables, started from ``q_guess(t)`` (the plan's joints at times t).
    ``derivatives``: "windows" (the constraint Jacobian and the Lagrangian's Hessian from
    the samples' own, see :func:`window_derivatives`; about half the time) or "ad" (CasADi's
    AD of the whole NLP). ``compiled``: with "windows", the robot's part of the samples'
    derivatives runs as C compiled once per robot and IK (:func:`joint_limits`). The NLP itself
    is :func:`build_trapezoid_nlp`'s.
    """
    nlp = build_trapezoid_nlp(
        robot,
        path,
        ik,
        limits,
        samples_per_phase=samples_per_phase,
        optimize_phases=optimize_phases,
        margin=margin,
        ipopt=ipopt,
        expand=expand,
        space=space,
        q_guess=q_guess,
        derivatives=derivatives,
        compiled=compiled,
    )
    opti = nlp.opti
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
    Tv = np.atleast_1d(value(nlp.T))
    pav = np.atleast_1d(value(nlp.pa)) if optimize_phases else nlp.pa0
    pdv = np.atleast_1d(value(nlp.pd)) if optimize_phases else nlp.pd0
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
            "samples": nlp.samples,
            "iterations": int(opti.stats()["iter_count"]),
        },
    )


# The phase of a sample, as a row c for :func:`sample_times`: acceleration, cruise, deceleration.
PHASES = np.array([[0, 0, 1, 0, 0], [1, 0, 0, 1, 0], [0, 1, 0, 0, 1]], dtype=float)


def sample_times(start: Sym, D: Sym, pa: Sym, pd: Sym, c: Sym | list, f: Sym | ca.DM) -> Sym:
    """t = start + lo + f length in a window (start, D, pa, pd) for a phase row c of :data:`PHASES`
    (c[i] scalars, or rows for many samples) and fractions f in (0, 1) of the phase: lo = c0 ta +
    c1 (D - td), length = c2 ta + c3 (D - ta - td) + c4 td, ta = pa D, td = pd D (the terms a row
    leaves out are exact zeros)."""
    ta, td = pa * D, pd * D
    return start + (c[0] * ta + c[1] * (D - td)) + f * (c[2] * ta + c[3] * (D - ta - td) + c[4] * td)


WIDTH = 9  # columns of y_s handed to the robot's chain Functions: sigma and its two rates, 3 windows


@dataclass(frozen=True)
class JointLimits:
    r"""The limit quantities h(q, y) at a sample (``value``), [dq; ddq; tau] from the task value
    y = (x, dx, ddx) there (closed-form IK, q empty), or [e; dq; ddq; tau] from its joints q and
    the reference y (implicit IK).

    ``chain_jacobian``: (q, y, y_s) -> (h, h_q, (h_y y_s)^T) and ``chain_hessian``: (q, y, y_s,
    lambda) -> (y_s^T (\nabla^2_y lambda^T h) y_s, h_y^T lambda), y_s = dy/ds of :data:`WIDTH`
    columns (s: the sigmas of the sample's windows and their rates, :func:`trapezoid_samples`):
    the robot's part of a sample's derivatives, the same for every path, so compiled once per
    robot and IK (:func:`workbench.compiled.compiled`, cached on disk by the code's hash) when
    ``compiled``; none without derivatives, and no Hessian for the implicit IK (L-BFGS)."""

    q: ca.SX
    value: ca.Function
    chain_jacobian: ca.Function | None = None
    chain_hessian: ca.Function | None = None


def joint_limits(
    robot: Robot, ik: IK | None, space: TaskSpace | None, derivatives: bool = True, compiled: bool = False
) -> JointLimits:
    """The :class:`JointLimits` of ``robot`` through its closed-form ``ik``, or (``ik=None``) held
    on the square task ``space`` by its joints (without ``derivatives``: ``value`` only);
    ``compiled``: the chain Functions as compiled C (interpreted where no compiler is found)."""
    if ik is None:
        q, y = ca.SX.sym("q", robot.n), ca.SX.sym("u", REFERENCE.size)
        h = ca.vertcat(*implicit_joint_state(robot, space)(q, y))
    else:
        joint = joint_state_function(robot, ik)
        m = joint.numel_in(0)
        q, y = ca.SX.sym("q", 0), ca.SX.sym("y", 3 * m)
        h = ca.vertcat(*joint(y[:m], y[m : 2 * m], y[2 * m :])[1:])
    value = ca.Function("joint_limits", [q, y], [h])
    if not derivatives:
        return JointLimits(q, value)
    h_q, h_y = ca.jacobian(h, q), ca.jacobian(h, y)
    y_s = ca.SX.sym("y_s", y.numel(), WIDTH)
    tag = f"{robot.n}_{'closed' if ik is not None else 'implicit'}"
    # the Jacobian in two Functions (in q; in y along y_s), which compile side by side
    parts = [
        ca.Function(f"joint_chain_q_{tag}", [q, y], [h, h_q]),
        ca.Function(f"joint_chain_y_{tag}", [q, y, y_s], [ca.mtimes(h_y, y_s).T]),
    ]
    if ik is not None:
        lam = ca.SX.sym("lam", h.numel())
        H = ca.hessian(ca.dot(lam, h), y)[0]
        parts.append(
            ca.Function(
                f"joint_chain_hess_{tag}", [q, y, y_s, lam], [ca.mtimes([y_s.T, H, y_s]), ca.mtimes(h_y.T, lam)]
            )
        )
    if compiled:
        # bodies at -O1 (the SCARA's, up to 10k operations), the big ones at -O0: the UR5's two
        # (26k and 19k) compile in 2.4 s of CPU at -O0, 10 s at -O1, 16 s at -O2, and run 144
        # samples in 12.3, 7.5 and 6.4 ms (interpreted ~50 ms): 0.1 s more in an NLP of 25
        # Jacobians, 8 s less once
        from ..compiled import compiled_many

        parts = compiled_many(parts, ["O1" if f.n_instructions() < 15_000 else "O0" for f in parts])
    qm, ym, y_sm = ca.MX.sym("q", q.numel()), ca.MX.sym("y", y.numel()), ca.MX.sym("y_s", y.numel(), WIDTH)
    chain_jacobian = ca.Function(f"joint_chain_jac_{tag}", [qm, ym, y_sm], [*parts[0](qm, ym), parts[1](qm, ym, y_sm)])
    return JointLimits(q, value, chain_jacobian, parts[2] if len(parts) > 2 else None)


@dataclass(frozen=True)
class SegmentLimits:
    r"""The limit quantities h at the samples of one segment as Functions of (c, f, q, W): a
    sample's phase row c and fraction f (:data:`PHASES`), its joints q (implicit IK; else empty)
    and the window W = (start, D, pa, pd) of each segment of ``near`` (k-1, k, k+1).

    ``value`` -> h; ``jacobian`` -> (h, h_q, h_W^T); ``hessian`` (closed-form IK; one more input,
    lambda) -> \nabla^2_W lambda^T h, chained as :func:`segment_limits` says. ``value`` is SX
    (CasADi's AD of the NLP goes through it); the derivatives are MX, calling the trapezoid's and
    the robot's Functions (:func:`trapezoid_samples`, :class:`JointLimits`).
    """

    k: int
    near: list[int]
    value: ca.Function
    jacobian: ca.Function | None
    hessian: ca.Function | None


def segment_limits(
    path: Path, k: int, joint: JointLimits, derivatives: bool = True, compiled: bool = False
) -> SegmentLimits:
    """The :class:`SegmentLimits` of segment ``k`` of ``path`` (without ``derivatives``: ``value`` only;
    ``compiled``: the trapezoid's part as compiled C).

    The derivatives chain three parts through s, the sigmas of the windows k-1, k, k+1 and their
    two rates at the sample (9): s(W) (:func:`trapezoid_samples`, the same for every path: compiled
    once), the path's y(s) (SX, small: the geometry at given sigmas) and the robot's h(q, y) (the
    chain Functions of ``joint``, compiled once per robot where it has them so). So h_W = h_y y_s
    s_W and \nabla^2_W lambda^T h = s_W^T (y_s^T H_y y_s + \nabla^2_s mu^T y) s_W + \nabla^2_W
    nu^T s, with H_y = \nabla^2_y lambda^T h, mu = h_y^T lambda and nu = y_s^T mu.
    """
    implicit = joint.q.numel() > 0
    task, near = (_local_reference if implicit else _local_task)(path, k)
    c, f, W = ca.SX.sym("c", 5), ca.SX.sym("f"), ca.SX.sym("w", 4 * len(near))
    t = sample_times(*(W[4 * near.index(k) + i] for i in range(4)), c, f)
    y = ca.vertcat(*task.call([t, W]))
    q = joint.q
    value = ca.Function(f"limits{k}", [c, f, q, W], [joint.value(q, y)])
    if not derivatives:
        return SegmentLimits(k, near, value, None, None)
    # the sigmas of k-1, k, k+1 as quadratics in a local time tt about the sample (tt = 0 there):
    # the geometry's time derivatives at tt = 0 are then those through the sigmas' rates
    sv, tt = ca.SX.sym("s", WIDTH), ca.SX.sym("tt")
    first = 1 - near.index(k)  # the place of near[0] among k-1, k, k+1
    sigmas = [sv[3 * i] + sv[3 * i + 1] * tt + 0.5 * sv[3 * i + 2] * tt**2 for i in range(first, first + len(near))]
    if implicit:
        ys = path.reference(tt, near, sigmas=sigmas)
    else:
        p, phi, _ = path.state(tt, near, sigmas=sigmas)
        xs = ca.vertcat(p, phi)
        dxs = ca.jacobian(xs, tt)
        ys = ca.vertcat(xs, dxs, ca.jacobian(dxs, tt))
    ys = ca.substitute(ys, tt, 0)
    y_s = ca.jacobian(ys, sv)
    geometry = ca.Function(f"geometry{k}", [sv], [ys, y_s])
    s_jac, s_hess = trapezoid_samples(compiled)
    nW = W.numel()
    cm, fm, qm, Wm = ca.MX.sym("c", 5), ca.MX.sym("f"), ca.MX.sym("q", q.numel()), ca.MX.sym("w", nW)
    pad = ca.DM([0.0, 1.0, 0.25, 0.25])  # a window of no segment (its sigmas are not used)
    Wp = ca.vertcat(*([pad] * first), Wm, *([pad] * (3 - first - len(near))))
    rows = slice(4 * first, 4 * first + nW)
    sm, s_W = s_jac(cm, fm, Wp)
    ym, y_sm = geometry(sm)
    h, h_q, h_st = joint.chain_jacobian(qm, ym, y_sm)
    inputs = [cm, fm, qm, Wm]
    jacobian = ca.Function(f"limits{k}_jac", inputs, [h, h_q, ca.mtimes(s_W.T, h_st)[rows, :]])
    hessian = None
    if joint.chain_hessian is not None:
        mu = ca.SX.sym("mu", ys.numel())
        geometry_hessian = ca.Function(
            f"geometry{k}_hess", [sv, mu], [ca.hessian(ca.dot(mu, ys), sv)[0], ca.mtimes(y_s.T, mu)]
        )
        lam = ca.MX.sym("lam", h.numel())
        H_s, mu_m = joint.chain_hessian(qm, ym, y_sm, lam)
        G_ss, nu = geometry_hessian(sm, mu_m)
        H = ca.mtimes([s_W.T, H_s + G_ss, s_W]) + s_hess(cm, fm, Wp, nu)
        hessian = ca.Function(f"limits{k}_hess", [*inputs, lam], [H[rows, rows]])
    return SegmentLimits(k, near, value, jacobian, hessian)


@lru_cache(maxsize=2)
def trapezoid_samples(compiled: bool) -> tuple[ca.Function, ca.Function]:
    r"""s(c, f, W) at a sample of the middle one of three windows W (12: start, D, pa, pd each; c
    and f as in :func:`sample_times`): s (9) the three windows' sigma, its rate and its second
    rate at the sample's time. Returns (c, f, W) -> (s, s_W) and (c, f, W, nu) -> \nabla^2_W nu^T
    s, the same for every path and robot (``compiled``: as C, compiled once)."""
    c, f, W, ts = ca.SX.sym("c", 5), ca.SX.sym("f"), ca.SX.sym("w", 12), ca.SX.sym("t")
    rates = []
    for j in range(3):
        sigma = trapezoid(ts - W[4 * j], W[4 * j + 1], W[4 * j + 2], W[4 * j + 3])
        rate = ca.jacobian(sigma, ts)
        rates += [sigma, rate, ca.jacobian(rate, ts)]
    s = ca.substitute(ca.vertcat(*rates), ts, sample_times(*(W[4 + i] for i in range(4)), c, f))
    nu = ca.SX.sym("nu", WIDTH)
    jac = ca.Function("trapezoid_samples_jac", [c, f, W], [s, ca.jacobian(s, W)])
    hess = ca.Function("trapezoid_samples_hess", [c, f, W, nu], [ca.hessian(ca.dot(nu, s), W)[0]])
    if compiled:
        from ..compiled import compiled_many

        jac, hess = compiled_many([jac, hess])
    return jac, hess


def sample_rows(samples_per_phase: int) -> tuple[np.ndarray, np.ndarray]:
    """The phase rows C (5, 3S) and fractions F (1, 3S) of a segment's samples, phase after phase."""
    fr = np.linspace(0.002, 0.998, samples_per_phase)
    return np.repeat(PHASES, samples_per_phase, axis=0).T, np.tile(fr, 3)[None, :]


def nlp_parts(
    robot: Robot, path: Path, ik: IK | None, space: TaskSpace | None, derivatives: str, compiled: bool
) -> tuple[JointLimits, list[SegmentLimits]]:
    """The :class:`JointLimits` and every segment's :class:`SegmentLimits` of the timing NLP."""
    if derivatives not in ("windows", "ad"):
        raise ValueError(f"derivatives: 'windows' or 'ad', not {derivatives!r}")
    joint = joint_limits(robot, ik, space, derivatives == "windows", compiled)
    segments = [segment_limits(path, k, joint, derivatives == "windows", compiled) for k in range(len(path.segments))]
    return joint, segments


@dataclass(frozen=True)
class TrapezoidNLP:
    """The timing NLP of :func:`build_trapezoid_nlp`: the Opti (solver set), the durations ``T``
    and phase fractions ``pa, pd`` (variables, or the plan's ``pa0, pd0`` (K,)), the number of
    constraint samples, and the derivative Functions handed to IPOPT (``jac_g``, ``hess_lag``;
    none with derivatives="ad")."""

    opti: ca.Opti
    T: ca.MX
    pa: ca.MX | ca.DM
    pd: ca.MX | ca.DM
    pa0: np.ndarray
    pd0: np.ndarray
    samples: int
    derivatives: dict[str, ca.Function]


def build_trapezoid_nlp(
    robot: Robot,
    path: Path,
    ik: IK | None,
    limits: Limits,
    samples_per_phase: int = 12,
    optimize_phases: bool = True,
    margin: float = 0.0,
    ipopt: dict | None = None,
    expand: bool = False,
    space: TaskSpace | None = None,
    q_guess: Callable[[np.ndarray], np.ndarray] | None = None,
    derivatives: str = "windows",
    compiled: bool = True,
) -> TrapezoidNLP:
    """The NLP of :func:`time_optimal_trapezoids` (same arguments), ready to solve."""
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
    joint, segments = nlp_parts(robot, path, ik, space, derivatives, compiled)
    C, F = sample_rows(samples_per_phase)
    S = C.shape[1]
    windows, joints, values = [], [], []
    for seg in segments:
        # a sample in segment k's window sees only segments k-1, k, k+1 move (the others
        # are done or not started: build_path and the constraints below keep it so);
        # the samples see only the starts' differences (the path is the same shifted in time): from
        # segment k's own start, W depends on the durations of k-1, k, k+1 alone (a sparser Jacobian)
        W = ca.vertcat(*[ca.vertcat(starts[j] - starts[seg.k], D[j], pa[j], pd[j]) for j in seg.near])
        Q = opti.variable(robot.n, S) if implicit else ca.DM(0, S)
        values.append(seg.value.map(f"limits{seg.k}_map", "serial", S, [3], [])(C, F, Q, W))  # W: one for all
        windows.append(W)
        joints.append(Q)
    Y = ca.horzcat(*values)  # the limit quantities at every sample, a column each
    M, n = Y.shape[1], robot.n
    if implicit:
        opti.subject_to(ca.vec(Y[:n, :]) == 0)  # the joints on the path
    rates = Y[n:, :] if implicit else Y
    scale = 1.0 - margin
    for i, lim in enumerate((limits.dq_max, limits.ddq_max, limits.tau_max)):
        bound = ca.repmat(ca.DM(lim * scale), 1, M)
        opti.subject_to(opti.bounded(-bound, rates[i * n : (i + 1) * n, :], bound))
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
    if implicit:  # the plan's joints at the samples' times of the plan's own timing
        rows = [ca.DM(c).T for c in C]
        for k, Q in enumerate(joints):
            ts = opti.value(sample_times(starts[k], D[k], pa[k], pd[k], rows, ca.DM(F)), opti.initial())
            opti.set_initial(Q, q_guess(np.array(ts).ravel()).T)
    # the implicit IK's exact Hessian (second derivatives of the dynamics at every joint
    # variable) costs 1 s an iteration on the UR5; L-BFGS reaches the same optimum 5x sooner.
    # The closed form's exact Hessian stays: L-BFGS found other local optima of some of its NLPs.
    # Measured on stairway / ur5-pose (same optima): the closed form from mu = 1e-3 takes 34
    # iterations (39 from 0.1), the implicit IK with the adaptive barrier 23 (35); one iterative
    # refinement less a step saves 10 % of IPOPT's own time.
    options = {"min_refinement_steps": 0}
    if implicit:
        options |= {"hessian_approximation": "limited-memory", "mu_strategy": "adaptive", "mu_oracle": "probing"}
    else:
        options |= {"mu_init": 1e-3}
    options |= {"print_level": 0, "max_iter": 1000, "tol": 1e-8, "sb": "yes"} | (ipopt or {})
    found = {}
    if derivatives == "windows":
        exact = options.get("hessian_approximation", "exact") == "exact" and joint.chain_hessian is not None
        found = window_derivatives(opti, segments, windows, joints, values, C, F, exact)
    opti.solver("ipopt", {"expand": expand, "print_time": False} | found, options)
    return TrapezoidNLP(opti, T, pa, pd, pa0, pd0, M, found)


def window_derivatives(
    opti: ca.Opti,
    segments: list[SegmentLimits],
    windows: list[ca.MX],
    joints: list[ca.MX | ca.DM],
    values: list[ca.MX],
    C: np.ndarray,
    F: np.ndarray,
    exact: bool,
) -> dict[str, ca.Function]:
    r"""IPOPT's constraint Jacobian (and, if ``exact``, the Lagrangian's Hessian) of the timing
    NLP, from the samples' own (:class:`SegmentLimits`) instead of AD through the whole NLP.

    The constraints are g(x, Y), linear in the quantities Y at the samples; segment k's samples
    depend on the variables x only through its window W_k and their joints Q_k, both linear in x
    (A_k = dW_k/dx and P_k = dQ_k/dx are constant). So dg/dx = g_x + g_Y [h_W A_k + h_Q P_k]_k,
    and, as only the closed form's h has a Hessian to give (its Q is empty), the Hessian of the
    Lagrangian is that of g and f at fixed Y (none here, kept for exactness) plus
    sum_k A_k^T (sum over k's samples of \nabla^2_W mu^T h) A_k with mu = g_Y^T lambda.
    """
    x, p = opti.x, ca.MX.sym("p", 0)
    symbols = [ca.MX.sym(f"Y{k}", Y.shape) for k, Y in enumerate(values)]
    Ysym = ca.vertcat(*[ca.vec(s) for s in symbols])
    g = ca.graph_substitute(opti.g, values, symbols)  # the constraints of x and of symbols for Y
    g_Y = ca.jacobian(g, Ysym)
    A = ca.jacobian(ca.vertcat(*windows), x)
    P = ca.jacobian(ca.vertcat(*[ca.vec(Q) for Q in joints]), x)
    if ca.depends_on(g_Y, ca.vertcat(x, Ysym)) or ca.depends_on(ca.vertcat(A, P), x):
        raise ValueError("the constraints must be linear in the samples' quantities, the windows linear in x")
    g_Y, A, P = ca.evalf(g_Y), ca.evalf(A), ca.evalf(P)
    jacobians, h_values, w0, q0 = [], [], 0, 0
    for seg, W, Q, Y in zip(segments, windows, joints, values, strict=True):
        m = Y.shape[1]
        h, h_q, h_Wt = seg.jacobian.map(f"{seg.jacobian.name()}_map", "serial", m, [3], [])(C, F, Q, W)
        J = ca.mtimes(h_Wt.T, A[w0 : w0 + W.numel(), :])  # the samples' rows, one after the other
        if Q.numel():  # each sample's rows depend on its own joints: a block diagonal
            blocks = ca.MX(ca.diagcat(*[ca.Sparsity.dense(h.shape[0], Q.shape[0])] * m), ca.vec(h_q))
            J += ca.mtimes(blocks, P[q0 : q0 + Q.numel(), :])
        jacobians.append(J)
        h_values.append(h)
        w0, q0 = w0 + W.numel(), q0 + Q.numel()
    jac = ca.graph_substitute(ca.jacobian(g, x), symbols, h_values) + ca.mtimes(g_Y, ca.vertcat(*jacobians))
    out = {"jac_g": ca.Function("nlp_jac_g", [x, p], [ca.graph_substitute(g, symbols, h_values), jac])}
    if exact:
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        H = ca.graph_substitute(ca.hessian(lam_f * opti.f + ca.dot(lam_g, g), x)[0], symbols, values)
        mu, w0, y0 = ca.mtimes(g_Y.T, lam_g), 0, 0
        for seg, W, Q, Y in zip(segments, windows, joints, values, strict=True):
            m = Y.shape[1]
            lam = ca.reshape(mu[y0 : y0 + Y.numel()], Y.shape)
            H_W = seg.hessian.map(f"{seg.hessian.name()}_map", "serial", m, [3], [0])(C, F, Q, W, lam)  # summed
            A_k = A[w0 : w0 + W.numel(), :]
            H += ca.mtimes([A_k.T, H_W, A_k])
            w0, y0 = w0 + W.numel(), y0 + Y.numel()
        out["hess_lag"] = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(H)])
    return out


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
                "plan.time_optimal (toppra)", "failed", f"the piece from {a:g} s to {b:g} s: {one_line(exc, '; ')}"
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
    fractions, its limit margin and IPOPT iteration cap, and Ruckig's jerk limits (n,);
    ``derivatives``: how IPOPT gets the NLP's derivatives, ``compiled``: whether the robot's part
    of them runs compiled (see :func:`time_optimal_trapezoids`)."""

    enabled: bool = True
    samples_per_phase: int = 12
    optimize_phases: bool = True
    margin: float = 0.01
    jerk_max: np.ndarray | None = None
    max_iter: int = 1000
    derivatives: str = "windows"
    compiled: bool = True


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
            derivatives=options.derivatives,
            compiled=options.compiled,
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
