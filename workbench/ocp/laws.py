r"""Task laws of closed-loop inverse kinematics (report Section 4): the operational-space command.

A law makes the command from a :class:`~workbench.tasks.TaskState`, split into a
feed-forward and a feedback part (the transpose resolver uses the feedback only):

* ``first_order`` (order 1, a joint rate follows): ``v = dx_d + K e``;
* ``second_order`` (order 2, a joint acceleration follows):
  ``a = ddx_d - dJ dq + K_D de + K_P e``.

A :class:`NullSpace` gives the preferred joint motion that redundant resolvers follow
in the null space of the task: ``k0 (dw/dq)^T``, minus ``d0 dq`` in the second order.

Adding a law is one class here with a ``name``, an ``order``, its gains and ``command``,
registered with ``@LAWS.register``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..registry import Registry
from ..tasks import TaskState

LAWS = Registry("task law")


def gain(value, m: int) -> ca.DM:
    """A gain (one number or one per task component) as an (m,) column."""
    return ca.DM(np.broadcast_to(np.asarray(value, dtype=float), (m,)).copy())


@dataclass(frozen=True)
class TaskLaw:
    """Base of the task laws: gains are dataclass fields (a number or one per component)."""

    name: ClassVar[str]
    order: ClassVar[int]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = np.asarray(getattr(self, f.name), dtype=float)
            if value.ndim > 1 or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise WorkbenchError(f"expected a number > 0 or a list of numbers > 0, got {value.tolist()}", f.name)
            object.__setattr__(self, f.name, value if value.ndim else float(value))

    def check(self, m: int) -> None:
        """Raise where a gain has neither one value nor one per task component."""
        for f in fields(self):
            size = np.size(getattr(self, f.name))
            if size not in (1, m):
                raise WorkbenchError(f"expected a number or a list of {m} numbers (one per task component)", f.name)

    def gains(self) -> dict[str, float | list[float]]:
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    def command(self, s: TaskState) -> tuple[ca.SX, ca.SX]:
        """(feed-forward, feedback) of the command (m,) each."""
        raise NotImplementedError

    @classmethod
    def read(cls, t, base: TaskLaw | None, m: int) -> TaskLaw:
        """This law from a problem table; gains it does not set come from ``base`` (a law of
        the same gains) or the defaults. A base gain of another task size gives its first value."""
        values = {}
        for f in fields(cls):
            default = np.asarray(getattr(base, f.name, f.default), dtype=float)
            default = default if default.size == m else np.full(m, default.flat[0])
            values[f.name] = t.vector_or_scalar(f.name, m, default.tolist(), min=0.0, strict_min=True)
        return cls(**values)


@LAWS.register
@dataclass(frozen=True)
class FirstOrder(TaskLaw):
    """``v = dx_d + K e``: with the inverse resolver, the error decays as ``(1 - K dt)^k``."""

    name: ClassVar[str] = "first_order"
    order: ClassVar[int] = 1
    K: float | np.ndarray = 50.0

    def command(self, s: TaskState) -> tuple[ca.SX, ca.SX]:
        return s.dx_d, gain(self.K, s.e.numel()) * s.e


@LAWS.register
@dataclass(frozen=True)
class SecondOrder(TaskLaw):
    """``a = ddx_d - dJ dq + K_D de + K_P e``: the error obeys ``e'' + K_D e' + K_P e = 0``."""

    name: ClassVar[str] = "second_order"
    order: ClassVar[int] = 2
    K_P: float | np.ndarray = 2500.0
    K_D: float | np.ndarray = 100.0

    def command(self, s: TaskState) -> tuple[ca.SX, ca.SX]:
        m = s.e.numel()
        return s.ddx_d - s.Jdot_dq, gain(self.K_D, m) * s.de + gain(self.K_P, m) * s.e


@dataclass(frozen=True)
class NullSpace:
    r"""Preferred joint motion: ``k0 (dw/dq)^T`` raises the manipulability w; in the second
    order ``- damping dq`` damps the self-motion."""

    k0: float = 0.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        for name in ("k0", "damping"):
            if not getattr(self, name) >= 0:
                raise WorkbenchError(f"expected a number >= 0, got {getattr(self, name)}", name)

    def preferred(self, s: TaskState, order: int) -> ca.SX:
        z0 = self.k0 * s.grad_w
        return z0 - self.damping * s.dq if order == 2 else z0
