r"""Numerical inverse kinematics for robots without a closed form (URDF arms).

The same interface as the SCARA's closed-form IK (``task``, ``point``, ``solve``), so that
manipulability positions, the plan's joint motion, retiming and the IK's start work for
every robot:

* :meth:`NumericalIK.point`: one pose by IPOPT, ``min 1/2 |e(q)|^2 + eps/2 |q - q_seed|^2`` (eps = 1e-10)
  within the joint bounds, from the seed and then from a few fixed others (the seed's
  branch wins where it reaches); a pose it cannot reach within ``tol`` raises
  :class:`~workbench.errors.UnreachableError` with how close the arm gets.
* :meth:`NumericalIK.solve`: a whole path, warm-started sample to sample: the first
  sample by :meth:`point`, then damped Newton steps ``q += J^T (J J^T + lambda^2 I)^{-1} e``
  unrolled in one CasADi ``mapaccum`` over the samples, so that the branch of the first
  sample is followed and no Python loop runs.

The error ``e`` is the task's components of :func:`workbench.tasks.pose_error` (position,
yaw, rotation vector of ``R_d R^T``), whose rates are the task rows of the geometric
Jacobian.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import UnreachableError
from ..robots import Robot
from ..tasks import REFERENCE, TaskSpace, pose_error


def inverse_kinematics(robot: Robot):
    """The robot's closed-form IK where it has one, else a numerical one on the task its
    joints can hold (:class:`NumericalIK`): the same interface."""
    return robot.analytic_ik if robot.analytic_ik is not None else NumericalIK(robot)


def default_task(robot: Robot) -> TaskSpace:
    """The task an arm's joints can hold: the position components its Jacobian moves, plus
    the full orientation where three more joints remain, else the yaw of a planar arm
    (all joint axes along z0), else nothing more."""
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(robot.limits.q_min), robot.limits.q_min, -np.pi)
    hi = np.where(np.isfinite(robot.limits.q_max), robot.limits.q_max, np.pi)
    J = robot.jacobian(lo + (hi - lo) * rng.random((8, robot.n)))
    moves = np.abs(J).max(axis=(0, 2)) > 1e-9
    position = [c for c, row in zip("xyz", moves[:3], strict=True) if row]
    rest = robot.n - len(position)
    if rest >= 3 and np.linalg.matrix_rank(J[0, 3:, :]) == 3:
        return TaskSpace((*position, "rx", "ry", "rz"))
    if rest >= 1 and moves[5] and not moves[3] and not moves[4]:
        return TaskSpace((*position, "phi"))
    return TaskSpace(tuple(position))


def position_ik(robot: Robot, q_seed: np.ndarray | None = None):
    """The robot's IK of points that name no orientation: the closed form where it has one,
    else a numerical IK of the position components (and the yaw of a planar arm) that
    follows the branch of ``q_seed``."""
    if robot.analytic_ik is not None:
        return robot.analytic_ik
    keep = tuple(c for c in default_task(robot).components if c in ("x", "y", "z", "phi"))
    return NumericalIK(robot, TaskSpace(keep), q_seed=q_seed)


def _rz(phi: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros((np.size(phi), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


class NumericalIK:
    """Inverse kinematics of ``robot`` on ``task`` (default :func:`default_task`) by
    optimization; ``q_seed`` picks the branch (default: the middle of the joint ranges, 0
    for unbounded joints); ``tol`` [m, rad] on the task error."""

    def __init__(
        self, robot: Robot, task: TaskSpace | None = None, q_seed: np.ndarray | None = None, tol: float = 1e-6
    ):
        self.robot = robot
        self.space = task or default_task(robot)
        self.task = self.space.components
        lo, hi = robot.limits.q_min, robot.limits.q_max
        bounded = np.isfinite(lo) & np.isfinite(hi)
        mid = np.zeros(robot.n)
        mid[bounded] = (lo[bounded] + hi[bounded]) / 2
        self.q_seed = mid if q_seed is None else np.asarray(q_seed, dtype=float)
        self.tol = tol

    def _error(self, q: ca.SX, u: ca.SX) -> ca.SX:
        return pose_error(self.robot.fn.fk(q), REFERENCE.split(u))[self.space.index]

    @staticmethod
    def reference(p: np.ndarray, R: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """REFERENCE rows (N, size) of poses p (N, 3), R (N, 3, 3), phi (N,) at rest."""
        N = len(p)
        zeros = np.zeros((N, 3))
        return REFERENCE.pack(
            p=p,
            dp=zeros,
            ddp=zeros,
            R=np.swapaxes(R, 1, 2).reshape(N, 9),
            omega=zeros,
            domega=zeros,
            phi=phi,
            dphi=np.zeros(N),
            ddphi=np.zeros(N),
        )

    @cached_property
    def _nlp(self) -> ca.Function:
        n = self.robot.n
        q, u, seed = ca.SX.sym("q", n), ca.SX.sym("u", REFERENCE.size), ca.SX.sym("seed", n)
        e = self._error(q, u)
        f = 0.5 * ca.dot(e, e) + 0.5e-10 * ca.dot(q - seed, q - seed)
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-14,
            "ipopt.max_iter": 300,
        }
        return ca.nlpsol("ik", "ipopt", {"x": q, "p": ca.vertcat(u, seed), "f": f}, opts)

    @cached_property
    def _residual(self) -> ca.Function:
        q, u = ca.SX.sym("q", self.robot.n), ca.SX.sym("u", REFERENCE.size)
        return ca.Function("residual", [q, u], [ca.norm_2(self._error(q, u))])

    @cached_property
    def _track(self) -> ca.Function:
        """(q of the previous sample, reference of this one) -> q: damped Newton steps."""
        n = self.robot.n
        q0, u = ca.SX.sym("q", n), ca.SX.sym("u", REFERENCE.size)
        q = q0
        for _ in range(4):
            e = self._error(q, u)
            J = self.robot.fn.jacobian(q)[self.space.rows, :]
            q = q + J.T @ ca.solve(J @ J.T + 1e-10 * ca.SX.eye(self.space.m), e)
        return ca.Function("track", [q0, u], [q])

    def pose(self, p, phi=0.0, R=None) -> np.ndarray:
        """One REFERENCE row of position p (3,), yaw phi and orientation R (default Rz(phi))."""
        R = _rz(np.array([phi]))[0] if R is None else np.asarray(R, dtype=float)
        return self.reference(np.asarray(p, dtype=float)[None], R[None], np.array([float(phi)]))[0]

    def point(self, p, phi: float = 0.0, elbow: int = 1, key: str | None = None, R=None, q_seed=None) -> np.ndarray:
        """q (n,) reaching position p (3,) and orientation R (3, 3) or yaw phi: the branch of
        ``q_seed`` (default the IK's); ``elbow`` is accepted for the closed form's sake."""
        u = self.pose(p, phi, R)
        best_err = np.inf
        seeds = [self.q_seed if q_seed is None else np.asarray(q_seed, dtype=float), *self._other_seeds()]
        lim = self.robot.limits
        for seed in seeds:
            q = self._minimize(u, seed)
            polished = np.array(self._track(q, u)).ravel()  # Newton removes the regularization's pull
            if np.all(polished >= lim.q_min) and np.all(polished <= lim.q_max):
                q = polished
            err = float(self._residual(q, u))
            best_err = min(best_err, err)
            if err < self.tol:
                return q
        where = f"[{p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}]"
        raise UnreachableError(
            where, f"the closest {self.robot.name} gets is {best_err:.3g} (m and rad) away on {list(self.task)}", key
        )

    def _other_seeds(self) -> list[np.ndarray]:
        lo = np.where(np.isfinite(self.robot.limits.q_min), self.robot.limits.q_min, -np.pi)
        hi = np.where(np.isfinite(self.robot.limits.q_max), self.robot.limits.q_max, np.pi)
        rng = np.random.default_rng(1)
        return [lo + (hi - lo) * r for r in rng.random((16, self.robot.n))]

    def _minimize(self, u: np.ndarray, seed: np.ndarray) -> np.ndarray:
        lim = self.robot.limits
        sol = self._nlp(x0=seed, p=np.concatenate([u, seed]), lbx=lim.q_min, ubx=lim.q_max)
        return np.array(sol["x"]).ravel()

    def solve(self, P: np.ndarray, phi: np.ndarray, elbow: int = 1, R: np.ndarray | None = None):
        """q (N, n) along positions P (N, 3) with yaws phi (N,) or orientations R (N, 3, 3),
        from the first sample's :meth:`point` (raising where even it is out of reach) on,
        and a mask (N,) of the samples reached within ``tol``."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        phi = np.broadcast_to(np.asarray(phi, dtype=float), (len(P),))
        R = _rz(phi) if R is None else np.asarray(R, dtype=float)
        U = self.reference(P, R, phi)
        q0 = self.point(P[0], phi[0], R=R[0])
        if len(P) == 1:
            return q0[None], np.array([True])
        track = self._track.mapaccum(len(P) - 1)
        q = np.vstack([q0, np.array(track(q0, U[1:].T)).T])
        err = np.array(self._residual.map(len(P))(q.T, U.T)).ravel()
        return q, err < self.tol
