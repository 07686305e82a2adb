r"""Interaction control laws (report Section 8): impedance, force with an inner position or
velocity loop, parallel force/position. Each is a control law of :mod:`.laws` (a desired
acceleration y and the model it compensates with), so either torque resolver runs it.

In operational space (task x, y, z, phi; J the square task Jacobian, x_e the end
effector's task position, ``dx_e = J dq``), with the report's Eq. (10) as the torque,
``u = B y + n + J^T h_e``, where ``h_e = -f`` is the force the end effector exerts on the
environment (``f``: the environment's force on it, what sim.csv logs):

* ``impedance`` (Eq. 11): ``y = J^-1 M_d^-1 (M_d ddx_d + K_D dx~ + K_P x~ - M_d dJ dq - h_A)``;
* ``force_inner_position`` (Eq. 12-13): ``y = J^-1 M_d^-1 (-K_D dx_e + K_P (x_F - x_e) - M_d dJ dq)``;
* ``force_inner_velocity`` (Eq. 14): ``y = J^-1 M_d^-1 (-K_D dx_e + K_P x_F - M_d dJ dq)``;
* ``parallel_force_position`` (Eq. 15-16): ``y = J^-1 M_d^-1 (-K_D dx_e + K_P (x~ + x_F) - M_d dJ dq)``;

with the force loop ``x_F = C_F (h_d - h_e)``, ``C_F`` a PI: ``x_F = xi + K_F (h_d - h_e)``,
``dxi/dt = K_I (h_d - h_e)`` (a P when K_I = 0). ``h_d = -f_d``: the file gives ``f_d``, the
force the environment should exert on the end effector (40 N up for a table pressed down).
The integrator starts at the end effector's own position for the inner position loop (so
that x_F = x_e at rest and no force) and at zero for the others.

Eq. (12) is printed with ``+K_D dx_e``; Siciliano et al. (2009, Eq. 9.58) have ``-K_D dx_e``.
The printed sign is a negative damping: with it the loop diverges (``report_sign = true``
reproduces it; see problems/force-inner-position.toml).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..robots import Robot
from ..tasks import ROWS, TaskSpace, task_state, wrap, yaw
from .laws import CONTROL_LAWS, Command, ControlLaw, ControlState, as_gain

PLANAR = ("x", "y", "z", "phi")


def matrix(value, m: int, key: str) -> np.ndarray:
    """A gain matrix (m, m) from a number, a list of m numbers (its diagonal) or m rows of m;
    symmetric positive definite."""
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(m, float(v))
    if v.ndim == 1 and v.shape == (m,):
        v = np.diag(v)
    if v.shape != (m, m) or not np.all(np.isfinite(v)):
        raise WorkbenchError(
            f"expected a number, a list of {m} numbers or {m} rows of {m}, got {np.asarray(value).tolist()}", key
        )
    if not np.allclose(v, v.T) or np.linalg.eigvalsh((v + v.T) / 2).min() <= 0:
        raise WorkbenchError(f"expected a symmetric positive definite matrix, got {v.tolist()}", key)
    return v


def _gains(value, m: int, key: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    v = np.full(m, float(v)) if v.ndim == 0 else v
    if v.shape != (m,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise WorkbenchError(
            f"expected a number >= 0 or a list of {m} numbers >= 0, got {np.asarray(value).tolist()}", key
        )
    return v


@dataclass(frozen=True)
class OperationalLaw(ControlLaw):
    """Shared by the interaction laws: the task, the desired impedance M_d [kg], K_D [N s/m],
    K_P [N/m] (a number, a diagonal or a full matrix)."""

    name: ClassVar[str]
    task: tuple[str, ...] = PLANAR
    M_d: float | np.ndarray = 1.0
    K_D: float | np.ndarray = 100.0
    K_P: float | np.ndarray = 2500.0

    def _bind(self, robot: Robot) -> dict:
        space = TaskSpace(self.task)
        bad = [c for c in self.task if c not in PLANAR]
        if bad:
            raise WorkbenchError(f"expected components of {', '.join(PLANAR)} (forces on positions), got {bad}", "task")
        if space.m != robot.n:
            raise WorkbenchError(
                f"expected as many task components as joints ({robot.n}), got {list(self.task)}", "task"
            )
        m = space.m
        return {**self.__dict__, **{k: matrix(getattr(self, k), m, k) for k in ("M_d", "K_D", "K_P")}}

    def bind(self, robot: Robot) -> OperationalLaw:
        return type(self)(**self._bind(robot))

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        """M_d, K_D, K_P and M_d's inverse (computed in numpy, so an input of its own)."""
        gains = {k: np.asarray(getattr(self, k), dtype=float) for k in ("M_d", "K_D", "K_P")}
        return gains | {"M_d_inv": np.linalg.inv(self.M_d)}

    def terms(self, s: ControlState, model: Robot):
        """(task state, x_e, dx_e, h_e in task components) at the measured state."""
        space = TaskSpace(self.task)
        ts = task_state(model, space, s.q, s.dq, s.ref)
        T = model.fn.fk(s.q)
        phi_d = s.ref["phi"]
        pose = ca.vertcat(T[:3, 3], phi_d - wrap(phi_d - yaw(T[:3, :3])))
        x_e = ca.vertcat(*[pose[PLANAR.index(c)] for c in self.task])
        wrench = ca.vertcat(-s.f, ca.SX.zeros(3))  # h_e = -f, no moment at a point contact
        h = ca.vertcat(*[wrench[ROWS[c]] for c in self.task])
        return ts, x_e, ts.J @ s.dq, h

    def command_from(self, a: ca.SX, ts, h: ca.SX, s: ControlState, model: Robot) -> Command:
        """y = J^-1 M_d^-1 a, with u = B y + n + J^T h_e."""
        B, n = self.model.terms(model, s.q, s.dq)
        inverse = self.__dict__["M_d_inv"] if "M_d_inv" in self.__dict__ else np.linalg.inv(self.M_d)
        y = ca.solve(ts.J, as_gain(inverse) @ a)
        return Command(y, B, n, ts.J.T @ h)


@CONTROL_LAWS.register
@dataclass(frozen=True)
class Impedance(OperationalLaw):
    """The end effector behaves as the mass-spring-damper M_d, K_D, K_P about the path,
    pushed by the contact force."""

    name: ClassVar[str] = "impedance"

    def command(self, s: ControlState, model: Robot) -> Command:
        ts, _, _, h = self.terms(s, model)
        M_d, K_D, K_P = (as_gain(getattr(self, k)) for k in ("M_d", "K_D", "K_P"))
        a = M_d @ ts.ddx_d + K_D @ ts.de + K_P @ ts.e - M_d @ ts.Jdot_dq - h
        return self.command_from(a, ts, h, s, model)


@dataclass(frozen=True)
class ForceLaw(OperationalLaw):
    """A force loop on top of the impedance: ``f_d`` (3,) [N] the environment's force on the
    end effector wanted (base frame), C_F gains ``K_F`` [m/N] and ``K_I`` [m/(N s)] (a number
    or one per task component, >= 0; K_I = 0 makes C_F a P)."""

    f_d: np.ndarray | tuple = (0.0, 0.0, 40.0)
    K_F: float | np.ndarray = 1e-4
    K_I: float | np.ndarray = 0.0
    cf: ClassVar[str] = "PI"  # what C_F may be

    def bind(self, robot: Robot) -> ForceLaw:
        values = self._bind(robot)
        m = len(self.task)
        f_d = np.asarray(self.f_d, dtype=float)
        if f_d.shape != (3,) or not np.all(np.isfinite(f_d)):
            raise WorkbenchError(f"expected 3 numbers [N], got {np.asarray(self.f_d).tolist()}", "f_d")
        K_F, K_I = _gains(self.K_F, m, "K_F"), _gains(self.K_I, m, "K_I")
        if not np.any(K_F) and not np.any(K_I):
            raise WorkbenchError("C_F needs K_F > 0 or K_I > 0 (it is a P or a PI controller)", "K_F")
        if self.cf == "P" and np.any(K_I):
            raise WorkbenchError(f"the {self.name} law's C_F is a P controller: K_I must be 0", "K_I")
        return type(self)(**{**values, "f_d": f_d, "K_F": K_F, "K_I": K_I})

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        return super().parameters(robot) | {k: np.asarray(getattr(self, k), dtype=float) for k in ("K_F", "K_I")}

    def desired_force(self) -> np.ndarray:
        return np.asarray(self.f_d, dtype=float)

    def state_size(self, robot: Robot) -> int:
        return len(self.task)

    def state_names(self, robot: Robot) -> tuple[str, ...]:
        return tuple(f"xi_{c}" for c in self.task)

    def force_error(self, h: ca.SX) -> ca.SX:
        """h_d - h_e in task components (h_d = -f_d)."""
        wrench = ca.vertcat(-ca.DM(self.desired_force()), ca.DM.zeros(3))
        return ca.vertcat(*[wrench[ROWS[c]] for c in self.task]) - h

    def x_F(self, s: ControlState, h: ca.SX) -> ca.SX:
        return s.xc + as_gain(self.K_F) * self.force_error(h)

    def state_rate(self, s: ControlState, model: Robot) -> ca.SX:
        _, _, _, h = self.terms(s, model)
        return as_gain(self.K_I) * self.force_error(h)


@CONTROL_LAWS.register
@dataclass(frozen=True)
class ForceInnerPosition(ForceLaw):
    """Eq. (12)-(13). ``report_sign``: the printed +K_D dx_e (unstable)."""

    name: ClassVar[str] = "force_inner_position"
    K_I: float | np.ndarray = 2e-3
    report_sign: bool = False

    def initial_state(self, robot: Robot, model_pi: np.ndarray, q0: np.ndarray) -> np.ndarray:
        T = robot.fk(q0)
        pose = np.array([*T[:3, 3], float(yaw(T[:3, :3]))])
        return np.array([pose[PLANAR.index(c)] for c in self.task])

    def command(self, s: ControlState, model: Robot) -> Command:
        ts, x_e, dx_e, h = self.terms(s, model)
        M_d, K_D, K_P = (as_gain(getattr(self, k)) for k in ("M_d", "K_D", "K_P"))
        sign = 1.0 if self.report_sign else -1.0
        a = sign * K_D @ dx_e + K_P @ (self.x_F(s, h) - x_e) - M_d @ ts.Jdot_dq
        return self.command_from(a, ts, h, s, model)


@CONTROL_LAWS.register
@dataclass(frozen=True)
class ForceInnerVelocity(ForceLaw):
    """Eq. (14): C_F a P; the velocity loop integrates the force error (astatism)."""

    name: ClassVar[str] = "force_inner_velocity"
    cf: ClassVar[str] = "P"

    def command(self, s: ControlState, model: Robot) -> Command:
        ts, _, dx_e, h = self.terms(s, model)
        M_d, K_D, K_P = (as_gain(getattr(self, k)) for k in ("M_d", "K_D", "K_P"))
        a = -K_D @ dx_e + K_P @ self.x_F(s, h) - M_d @ ts.Jdot_dq
        return self.command_from(a, ts, h, s, model)


@CONTROL_LAWS.register
@dataclass(frozen=True)
class ParallelForcePosition(ForceLaw):
    """Eq. (15)-(16): the force loop and the position error together; along directions of
    no force the position loop alone acts."""

    name: ClassVar[str] = "parallel_force_position"
    K_I: float | np.ndarray = 2e-3

    def command(self, s: ControlState, model: Robot) -> Command:
        ts, _, dx_e, h = self.terms(s, model)
        M_d, K_D, K_P = (as_gain(getattr(self, k)) for k in ("M_d", "K_D", "K_P"))
        a = -K_D @ dx_e + K_P @ (ts.e + self.x_F(s, h)) - M_d @ ts.Jdot_dq
        return self.command_from(a, ts, h, s, model)
