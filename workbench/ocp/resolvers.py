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

A resolver with a closed form gives it as one expression (the loop runs in a CasADi
``mapaccum``); its QP contributions, where it has them, are the same law posed as a QP
(``tests`` check that the two agree). Adding a resolver is one class here with a ``name``,
``closed_form`` and/or ``contributions``, registered with ``@RESOLVERS.register``; its
options, if any, come from the problem table named ``options`` (``read``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca

from ..errors import WorkbenchError
from ..registry import Registry
from ..tasks import TaskState
from .qp import Equality, Objective, check_solver, least_squares, regularization

RESOLVERS = Registry("resolver")


@dataclass(frozen=True)
class Resolver:
    """Base of the resolvers: which law orders it serves, whether it needs a square task."""

    name: ClassVar[str]
    orders: ClassVar[tuple[int, ...]] = (1, 2)
    square: ClassVar[bool] = False
    options: ClassVar[str | None] = None  # the problem table of its options, if any

    def closed_form(self, s: TaskState, ff: ca.SX, fb: ca.SX, z0: ca.SX) -> ca.SX | None:
        """z as one expression, or None where the resolver has only a QP form."""
        return None

    def contributions(self, s: TaskState, ff: ca.SX, fb: ca.SX, z0: ca.SX) -> list | None:
        """The resolver's QP terms (:mod:`workbench.ocp.qp`), or None without a QP form."""
        return None

    @property
    def runs_as_qp(self) -> bool:
        """True when the loop solves this resolver's QP (with limits) instead of a closed form."""
        return False

    @classmethod
    def read(cls, t, base: Resolver | None) -> Resolver:
        """This resolver from its options table ``t`` (None without one); ``base`` is the
        main run's resolver, whose options a comparison inherits when it is of this class."""
        b = base if isinstance(base, cls) else cls()
        return b if t is None else cls(**cls.read_options(t, b))

    @classmethod
    def read_options(cls, t, base: Resolver) -> dict:
        """The options in table ``t``, with ``base``'s values as defaults (their values are
        checked where the resolver is built, in ``__post_init__``)."""
        return {}


@RESOLVERS.register
@dataclass(frozen=True)
class Inverse(Resolver):
    name: ClassVar[str] = "inverse"
    square: ClassVar[bool] = True

    def closed_form(self, s, ff, fb, z0):
        return ca.solve(s.J, ff + fb)


@RESOLVERS.register
@dataclass(frozen=True)
class Transpose(Resolver):
    name: ClassVar[str] = "transpose"
    orders: ClassVar[tuple[int, ...]] = (1,)

    def closed_form(self, s, ff, fb, z0):
        return s.J.T @ fb


@RESOLVERS.register
@dataclass(frozen=True)
class Pinv(Resolver):
    name: ClassVar[str] = "pinv"

    def closed_form(self, s, ff, fb, z0):
        J = s.J
        Jp = J.T @ ca.inv(J @ J.T)
        return Jp @ (ff + fb) + (ca.DM.eye(J.shape[1]) - Jp @ J) @ z0

    def contributions(self, s, ff, fb, z0):
        return [regularization(z0, s.J.shape[1]), Equality(s.J, ff + fb)]


@RESOLVERS.register
@dataclass(frozen=True)
class DLS(Resolver):
    """``damping`` lambda [-], or a variable damping up to ``damping_max`` below ``w_threshold``."""

    name: ClassVar[str] = "dls"
    options: ClassVar[str | None] = "dls"
    damping: float = 0.0
    damping_max: float = 0.0
    w_threshold: float = 0.0

    def __post_init__(self) -> None:
        for key in ("damping", "damping_max", "w_threshold"):
            if not getattr(self, key) >= 0:
                raise WorkbenchError(f"expected a number >= 0, got {getattr(self, key)}", f"dls.{key}")

    def lambda2(self, s: TaskState) -> ca.SX:
        lam2 = self.damping**2
        if self.w_threshold > 0:
            rise = self.damping_max**2 * (1 - (s.w / self.w_threshold) ** 2)
            lam2 = lam2 + ca.if_else(s.w < self.w_threshold, rise, 0)
        return lam2

    def closed_form(self, s, ff, fb, z0):
        m = s.J.shape[0]
        return s.J.T @ ca.solve(s.J @ s.J.T + self.lambda2(s) * ca.DM.eye(m), ff + fb)

    def contributions(self, s, ff, fb, z0):
        n = s.J.shape[1]
        return [least_squares(s.J, ff + fb), Objective(self.lambda2(s) * ca.SX.eye(n), ca.SX.zeros(n))]

    @classmethod
    def read_options(cls, t, b):
        return {key: t.number(key, getattr(b, key)) for key in ("damping", "damping_max", "w_threshold")}


@RESOLVERS.register
@dataclass(frozen=True)
class QP(Resolver):
    """``mode``: "equality" or "weighted"; ``position_gain`` (0, 1] scales the velocity
    bounds that keep joints in range; ``weight`` and ``regularization`` of the weighted
    mode; ``solver``: "proxsuite" (direct, warm-started), "casadi:<conic plugin>" (inside
    the CasADi loop) or a qpsolvers backend name."""

    name: ClassVar[str] = "qp"
    options: ClassVar[str | None] = "qp"
    mode: str = "equality"
    position_gain: float = 0.5
    weight: float = 1e4
    regularization: float = 1.0
    solver: str = "proxsuite"
    eps_abs: float = 1e-9

    def __post_init__(self) -> None:
        if self.mode not in ("equality", "weighted"):
            raise WorkbenchError(f"expected one of 'equality', 'weighted', got {self.mode!r}", "qp.mode")
        if not 0 < self.position_gain <= 1:
            raise WorkbenchError(f"expected a number in (0, 1], got {self.position_gain}", "qp.position_gain")
        for key in ("weight", "regularization"):
            if not getattr(self, key) > 0:
                raise WorkbenchError(f"expected a number > 0, got {getattr(self, key)}", f"qp.{key}")
        check_solver(self.solver)

    @property
    def runs_as_qp(self) -> bool:
        return True

    def contributions(self, s, ff, fb, z0):
        n = s.J.shape[1]
        if self.mode == "equality":
            return [regularization(z0, n), Equality(s.J, ff + fb)]
        return [least_squares(s.J, ff + fb, self.weight), regularization(z0, n, self.regularization)]

    @classmethod
    def read_options(cls, t, b):
        numbers = {key: t.number(key, getattr(b, key)) for key in ("position_gain", "weight", "regularization")}
        return {"mode": t.string("mode", b.mode), "solver": t.string("solver", b.solver), **numbers}
