r"""Artificial potential fields (report Section 9): Gaussian attractive and repulsive terms.

.. math::
    U(x) = \sum_i A_i \exp\Big(-\tfrac12 \sum_k \big((x_k - c_{ik}) / \sigma_{ik}\big)^2\Big),
    \qquad f = -\nabla U(x) - D \dot x,

over task coordinates x (x, y, z and optionally phi). A negative amplitude attracts (a
well at its centre), a positive one repels (a hill). One attractive term may be the goal,
whose centre the caller moves (a goal time series). The force comes from CasADi's AD of U.
As a task law, a unit (or given) mass M obeys ``M ddx = f`` and a second-order resolver
turns that acceleration into joint motion; with ``D = 0`` the end effector is a nonlinear
mass-spring system that conserves ``1/2 M |dx|^2 + U``.

This module holds the field; the stage that runs it along a goal series is the next step.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import WorkbenchError


@dataclass(frozen=True)
class GaussianTerm:
    """``amplitude`` [J] (< 0 attracts, > 0 repels), ``center`` (m,), ``width`` sigma [m]
    (a number or one per coordinate, > 0)."""

    center: np.ndarray
    amplitude: float
    width: float | np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        w = np.broadcast_to(np.asarray(self.width, dtype=float), c.shape).copy()
        if c.ndim != 1 or not np.all(np.isfinite(c)):
            raise WorkbenchError(f"expected a list of numbers, got {np.asarray(self.center).tolist()}", "center")
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise WorkbenchError(f"expected widths > 0, got {np.asarray(self.width).tolist()}", "width")
        if not np.isfinite(self.amplitude) or self.amplitude == 0:
            raise WorkbenchError(f"expected a nonzero amplitude, got {self.amplitude}", "amplitude")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "width", w)

    @property
    def attracts(self) -> bool:
        return self.amplitude < 0

    def value(self, x, center=None):
        c = ca.DM(self.center) if center is None else center
        z = (x - c) / ca.DM(self.width)
        return self.amplitude * ca.exp(-0.5 * ca.dot(z, z))


@dataclass(frozen=True)
class Field:
    """Terms over an m-dimensional task space; ``goal``: the index of the attractive term
    whose centre moves with the goal (-1: none); ``damping`` D [N s/m]; ``mass`` M [kg]."""

    terms: tuple[GaussianTerm, ...]
    goal: int = -1
    damping: float = 0.0
    mass: float = 1.0

    def __post_init__(self) -> None:
        if not self.terms:
            raise WorkbenchError("expected at least one term", "terms")
        sizes = {t.center.size for t in self.terms}
        if len(sizes) != 1:
            raise WorkbenchError(f"every term needs centres of one size, got {sorted(sizes)}", "terms")
        if self.goal >= 0 and (self.goal >= len(self.terms) or not self.terms[self.goal].attracts):
            raise WorkbenchError("the goal must be one of the attractive terms (amplitude < 0)", "goal")
        if not (self.damping >= 0 and self.mass > 0):
            raise WorkbenchError("expected damping >= 0 and mass > 0", "damping")

    @property
    def m(self) -> int:
        return self.terms[0].center.size

    def potential(self, x, goal=None):
        """U (SX/MX scalar) at x (m,), the goal term centred at ``goal`` when given."""
        U = 0
        for i, term in enumerate(self.terms):
            U = U + term.value(x, goal if (i == self.goal and goal is not None) else None)
        return U

    def force(self, x, dx, goal=None):
        """f = -grad U - D dx (m,) (AD)."""
        xs = ca.SX.sym("x", self.m)
        gs = ca.SX.sym("g", self.m)
        grad = ca.Function("grad_U", [xs, gs], [ca.gradient(self.potential(xs, gs), xs)])
        g = goal if goal is not None else ca.DM(self.terms[self.goal].center if self.goal >= 0 else np.zeros(self.m))
        return -grad(x, g) - self.damping * dx

    def acceleration(self, x, dx, goal=None):
        """ddx = f / M."""
        return self.force(x, dx, goal) / self.mass

    def functions(self) -> tuple[ca.Function, ca.Function]:
        """(U(x, goal), f(x, dx, goal)) as CasADi Functions, for numbers and batches."""
        x, dx, g = ca.SX.sym("x", self.m), ca.SX.sym("dx", self.m), ca.SX.sym("goal", self.m)
        return (
            ca.Function("U", [x, g], [self.potential(x, g)], ["x", "goal"], ["U"]),
            ca.Function("f", [x, dx, g], [self.force(x, dx, g)], ["x", "dx", "goal"], ["f"]),
        )

    def equilibrium(self, x: np.ndarray, goal: np.ndarray | None = None, tol: float = 1e-6) -> bool:
        """True where the force of the field alone (no damping) is below ``tol`` [N]."""
        _, f = self.functions()
        g = goal if goal is not None else (self.terms[self.goal].center if self.goal >= 0 else np.zeros(self.m))
        return bool(np.linalg.norm(np.array(f(x, np.zeros(self.m), g)).ravel()) < tol)


def simulate_point(field: Field, x0: np.ndarray, dt: float, steps: int, goal: np.ndarray | None = None):
    """The field's own dynamics for a free point mass, M ddx = f (semi-implicit Euler):
    (t, x (N, m), dx (N, m)). A reference for the robot runs and the tests."""
    _, f = field.functions()
    g = goal if goal is not None else (field.terms[field.goal].center if field.goal >= 0 else np.zeros(field.m))
    step_x, step_v = ca.SX.sym("x", field.m), ca.SX.sym("v", field.m)
    v_next = step_v + dt * f(step_x, step_v, ca.DM(g)) / field.mass
    step = ca.Function("step", [ca.vertcat(step_x, step_v)], [ca.vertcat(step_x + dt * v_next, v_next)])
    run = step.mapaccum(steps)
    X = np.array(run(np.concatenate([x0, np.zeros(field.m)])))
    xs = np.vstack([x0, X[: field.m].T])
    vs = np.vstack([np.zeros(field.m), X[field.m :].T])
    return np.arange(steps + 1) * dt, xs, vs


def potential_law(field: Field, components: tuple[str, ...]):
    """The field as a second-order IK task law over ``components`` (the field's coordinates,
    a subset of x, y, z, phi): the goal term sits at the reference (the task trajectory is
    the goal's motion), ``M ddx = f(x, dx, goal)``, and the resolver makes ``J ddq =
    ddx - dJ dq``. Returned as a :class:`~workbench.ocp.laws.TaskLaw` instance."""
    from .laws import PotentialLaw

    return PotentialLaw(field=field, components=tuple(components))
