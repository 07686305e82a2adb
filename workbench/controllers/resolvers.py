r"""Torque resolvers: from a law's :class:`~workbench.controllers.laws.Command` to motor torques u.

* ``closed_form``: ``u = B y + n + tau``;
* ``qp``: decision ``z = [ddq; u]``,

  .. math::
      \min_z \tfrac{W}{2} |\ddot q - y|^2 + \tfrac{r}{2} |u - u_{cf}|^2 \quad
      \text{s.t.} \quad B \ddot q + n + \tau = u, \quad |u| \le \tau_{max},

  with the joint position and velocity limits as bounds on ddq (over one control period,
  :mod:`workbench.ocp.limits`) and the torque limit on u. The regularization pulls u towards the closed form
  ``u_cf = B y + n + tau``, so with no bound active both terms vanish at ``ddq = y`` and
  the QP equals the closed form exactly (to solver tolerance), while H stays positive
  definite for solvers that need it.

Both follow the resolver protocol of :mod:`workbench.ocp.resolution` (the IK resolvers'
too): the command is the context's ``command``, the limits come as objects in the
context and land on the decision's ``motion`` and ``torque`` parts. Adding a resolver is one
class with a ``name`` and ``closed_form`` or ``decision`` and ``contributions``, registered
with ``@TORQUE_RESOLVERS.register``; it reads its options from its table (``from_table``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..ocp.qp import Equality, Inequality, Objective, check_solver
from ..ocp.resolution import Resolver, ResolverContext
from ..registry import Registry
from ..tasks import Layout

TORQUE_RESOLVERS = Registry("torque resolver")


@dataclass(frozen=True)
class TorqueResolver(Resolver):
    """Base of the torque resolvers: they hand back the torque."""

    output: ClassVar[str] = "torque"
    orders: ClassVar[tuple[int, ...]] = (2,)


@TORQUE_RESOLVERS.register
@dataclass(frozen=True)
class ClosedForm(TorqueResolver):
    name: ClassVar[str] = "closed_form"

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        return ctx.command.torque()


@TORQUE_RESOLVERS.register
@dataclass(frozen=True)
class TorqueQP(TorqueResolver):
    """``weight`` W on the acceleration error, ``regularization`` r towards the closed-form
    torque, ``position_gain`` (0, 1] of the position limits, ``solver``: "proxsuite" (kept
    warm), "casadi:<conic plugin>" (inside the graph) or a qpsolvers backend; ``f_max`` [N]:
    a bound on the normal force of each compliant plane, through the plane's stiffness and
    damping, as a barrier of time constant ``f_horizon`` [s] (see :meth:`force_bound`; inf:
    none). A bound on the force one period ahead alone turns infeasible as soon as the end
    effector moves into the plane fast: over one period the torque can barely change the
    penetration; the barrier brakes in time."""

    name: ClassVar[str] = "qp"
    table: ClassVar[str | None] = "qp"
    weight: float = 1.0
    regularization: float = 1e-4
    position_gain: float = 0.5
    solver: str = "proxsuite"
    eps_abs: float = 1e-10
    f_max: float = float("inf")
    f_horizon: float = 0.005

    def __post_init__(self) -> None:
        if not self.f_max > 0:
            raise WorkbenchError(f"expected a force > 0 [N], got {self.f_max}", "f_max")
        if not (np.isfinite(self.f_horizon) and self.f_horizon > 0):
            raise WorkbenchError(f"expected a time > 0 [s], got {self.f_horizon}", "f_horizon")
        for key in ("weight", "regularization", "eps_abs"):
            if not getattr(self, key) > 0:
                raise WorkbenchError(f"expected a number > 0, got {getattr(self, key)}", key)
        if not 0 < self.position_gain <= 1:
            raise WorkbenchError(f"expected a number in (0, 1], got {self.position_gain}", "position_gain")
        check_solver(self.solver)

    @property
    def runs_as_qp(self) -> bool:
        return True

    def decision(self, ctx: ResolverContext) -> Layout:
        return Layout(motion=ctx.n, torque=ctx.n)  # z = [ddq; u]

    def contributions(self, ctx: ResolverContext) -> list:
        c, n = ctx.command, ctx.n
        W, r = self.weight, self.regularization
        H = ca.diagcat(W * ca.SX.eye(n), r * ca.SX.eye(n))
        g = ca.vertcat(-W * c.y, -r * c.torque())
        out = [Objective(H, g), Equality(ca.horzcat(c.B, -ca.SX.eye(n)), -(c.n + c.tau))]
        if np.isfinite(self.f_max):
            h = max(self.f_horizon, ctx.dt)  # time constant of the barrier
            planes = getattr(ctx.environment, "planes", ())
            out += [self.force_bound(plane, ctx.model, ctx.q, ctx.dq, h) for plane in planes]
        return out

    def force_bound(self, plane, model, q, dq, h: float) -> Inequality:
        r"""The plane's force model ``P = K_e delta + D_e d delta`` (the force while in contact)
        kept below ``f_max`` by a barrier of time constant h, linear in ddq through
        ``dd delta = -n^T (J_p ddq + dJ_p dq)``: with damping, ``dP/dt <= (f_max - P) / h``;
        without, ``K_e (dd delta + 2 d delta / h) <= (f_max - K_e delta) / h^2``. P never
        crosses f_max in continuous time, and with h at least a control period the held
        torque keeps it below f_max at the control instants."""
        n_q = model.n
        T, J = model.fn.kinematics(q)
        Jp, normal = J[:3, :], ca.DM(plane.normal)
        delta = plane.penetration(T[:3, 3])
        rate = -ca.dot(normal, Jp @ dq)
        drift = -ca.dot(normal, model.fn.jdot_dq(q, dq)[:3])  # dd delta = -n^T J_p ddq + drift
        K, D = plane.stiffness, plane.damping
        if D > 0:  # D (-n^T J_p ddq + drift) + K rate <= (f_max - K delta - D rate) / h
            row = -D * normal.T @ Jp
            bound = (self.f_max - K * delta - D * rate) / h - K * rate - D * drift
        else:  # K (-n^T J_p ddq + drift) + 2 K rate / h <= (f_max - K delta) / h^2
            row = -K * normal.T @ Jp
            bound = (self.f_max - K * delta) / h**2 - 2 * K * rate / h - K * drift
        return Inequality(ca.horzcat(row, ca.SX.zeros(1, n_q)), ca.SX(-ca.inf), bound, "contact force")
