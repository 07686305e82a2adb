r"""Resolvers of closed-loop inverse kinematics: from a task command to joint motion z.

z is a joint rate under a first-order law and a joint acceleration under a second-order
one; ``cmd = ff + fb`` is the law's command and ``z0`` the preferred (null-space) motion.

* ``inverse``: ``z = J^{-1} cmd`` (square task);
* ``transpose``: ``z = J^T fb`` (first order; the feed-forward is not used);
* ``pinv``: ``z = J^+ cmd + (I - J^+ J) z0``, the QP ``min 1/2 |z - z0|^2 s.t. J z = cmd``;
* ``dls``: ``z = J^T (J J^T + lambda^2 I)^{-1} cmd``, the QP ``min 1/2 |J z - cmd|^2 +
  lambda^2/2 |z|^2``; lambda fixed, or ``lambda^2 = lambda_max^2 (1 - (w / w_0)^2)``
  where ``w < w_0``;
* ``qp``: a QP with the task as an equality (the ``pinv`` QP) or as a weighted objective
  (``weight/2 |J z - cmd|^2 + regularization/2 |z - z0|^2``), plus the joint limits
  (:mod:`workbench.ocp.limits`); it has no closed form.

Each resolver follows the protocol of :mod:`workbench.ocp.resolution` (shared with the torque
resolvers): a closed form gives z as one expression (the loop runs in a CasADi
``mapaccum``); its QP contributions, where it has them, are the same law posed as a QP
(``tests`` check that the two agree), the limits added by :func:`~workbench.ocp.resolution.qp_terms`.
Adding a resolver is one class here registered with ``@RESOLVERS.register``; it reads its
options from its table (``from_table``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca

from ..errors import WorkbenchError
from ..registry import Registry
from .qp import Equality, Objective, check_solver, least_squares, regularization
from .resolution import Resolver, ResolverContext

RESOLVERS = Registry("resolver")
__all__ = ["RESOLVERS", "DLS", "QP", "Inverse", "Pinv", "Resolver", "Transpose"]


@dataclass(frozen=True)
class IKResolver(Resolver):
    """Base of the IK resolvers: whether it needs a square task."""

    square: ClassVar[bool] = False


@RESOLVERS.register
@dataclass(frozen=True)
class Inverse(IKResolver):
    name: ClassVar[str] = "inverse"
    square: ClassVar[bool] = True

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        return ca.solve(ctx.task.J, ctx.ff + ctx.fb)


@RESOLVERS.register
@dataclass(frozen=True)
class Transpose(IKResolver):
    name: ClassVar[str] = "transpose"
    orders: ClassVar[tuple[int, ...]] = (1,)

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        return ctx.task.J.T @ ctx.fb


@RESOLVERS.register
@dataclass(frozen=True)
class Pinv(IKResolver):
    name: ClassVar[str] = "pinv"

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        J = ctx.task.J
        Jp = J.T @ ca.inv(J @ J.T)
        return Jp @ (ctx.ff + ctx.fb) + (ca.DM.eye(J.shape[1]) - Jp @ J) @ ctx.z0

    def contributions(self, ctx: ResolverContext) -> list:
        return [regularization(ctx.z0, ctx.n), Equality(ctx.task.J, ctx.ff + ctx.fb)]


@RESOLVERS.register
@dataclass(frozen=True)
class DLS(IKResolver):
    """``damping`` lambda [-], or a variable damping up to ``damping_max`` below ``w_threshold``."""

    name: ClassVar[str] = "dls"
    table: ClassVar[str | None] = "dls"
    damping: float = 0.0
    damping_max: float = 0.0
    w_threshold: float = 0.0

    def __post_init__(self) -> None:
        for key in ("damping", "damping_max", "w_threshold"):
            if not getattr(self, key) >= 0:
                raise WorkbenchError(f"expected a number >= 0, got {getattr(self, key)}", key)

    def lambda2(self, s) -> ca.SX:
        """lambda^2 at the task state ``s`` (its w)."""
        lam2 = self.damping**2
        if self.w_threshold > 0:
            rise = self.damping_max**2 * (1 - (s.w / self.w_threshold) ** 2)
            lam2 = lam2 + ca.if_else(s.w < self.w_threshold, rise, 0)
        return lam2

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        J, m = ctx.task.J, ctx.task.J.shape[0]
        return J.T @ ca.solve(J @ J.T + self.lambda2(ctx.task) * ca.DM.eye(m), ctx.ff + ctx.fb)

    def contributions(self, ctx: ResolverContext) -> list:
        n = ctx.n
        return [
            least_squares(ctx.task.J, ctx.ff + ctx.fb),
            Objective(self.lambda2(ctx.task) * ca.SX.eye(n), ca.SX.zeros(n)),
        ]


@RESOLVERS.register
@dataclass(frozen=True)
class QP(IKResolver):
    """``mode``: "equality" or "weighted"; ``position_gain`` (0, 1] scales the velocity
    bounds that keep joints in range; ``weight`` and ``regularization`` of the weighted
    mode; ``solver``: "proxsuite" (direct, warm-started), "casadi:<conic plugin>" (inside
    the CasADi loop) or a qpsolvers backend name."""

    name: ClassVar[str] = "qp"
    table: ClassVar[str | None] = "qp"
    mode: str = "equality"
    position_gain: float = 0.5
    weight: float = 1e4
    regularization: float = 1.0
    solver: str = "proxsuite"
    eps_abs: float = 1e-9

    def __post_init__(self) -> None:
        if self.mode not in ("equality", "weighted"):
            raise WorkbenchError(f"expected one of 'equality', 'weighted', got {self.mode!r}", "mode")
        if not 0 < self.position_gain <= 1:
            raise WorkbenchError(f"expected a number in (0, 1], got {self.position_gain}", "position_gain")
        for key in ("weight", "regularization"):
            if not getattr(self, key) > 0:
                raise WorkbenchError(f"expected a number > 0, got {getattr(self, key)}", key)
        check_solver(self.solver)

    @property
    def runs_as_qp(self) -> bool:
        return True

    def contributions(self, ctx: ResolverContext) -> list:
        n, J, cmd = ctx.n, ctx.task.J, ctx.ff + ctx.fb
        if self.mode == "equality":
            return [regularization(ctx.z0, n), Equality(J, cmd)]
        return [least_squares(J, cmd, self.weight), regularization(ctx.z0, n, self.regularization)]
