r"""Artificial potential fields (report Section 9): Gaussian attractive and repulsive terms.

.. math::
    U(x) = \sum_i A_i \exp\Big(-\tfrac12 \sum_k \big((x_k - c_{ik}) / \sigma_{ik}\big)^2\Big),
    \qquad f = -\nabla U(x) - D \dot x,

over task coordinates x (some of x, y, z, phi). A negative amplitude attracts (a well at
its centre), a positive one repels (a hill). One attractive term may be the goal, whose
centre the caller moves (a goal time series). The force comes from CasADi's AD of U.

The end effector is a point of mass M in the field, ``M ddx = f``: as an IK task law
(:class:`PotentialLaw`) a second-order resolver turns that acceleration
into joint motion, and as a control law
(:class:`~workbench.controllers.laws.PotentialField`) operational-space inverse dynamics makes
the torque. Task components outside the field are held at their reference by a PD term.
With ``D = 0`` and a fixed goal the end effector is a nonlinear mass-spring system that
conserves ``1/2 M |dx|^2 + U``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..tasks import TaskState
from .laws import TaskLaw

COORDINATES = ("x", "y", "z", "phi")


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
    """Terms over the task ``coordinates`` (default x, y, z); ``goal``: the index of the
    attractive term whose centre moves with the goal (-1: none); ``damping`` D [N s/m];
    ``mass`` M [kg]."""

    terms: tuple[GaussianTerm, ...]
    goal: int = -1
    damping: float = 0.0
    mass: float = 1.0
    coordinates: tuple[str, ...] = ("x", "y", "z")

    def to_json(self) -> dict:
        """The field as summary.json keeps it (:meth:`from_json` reads it back)."""
        return {
            "coordinates": list(self.coordinates),
            "damping": self.damping,
            "mass": self.mass,
            "goal_term": self.goal,
            "terms": [
                {
                    "center": term.center.tolist(),
                    "amplitude": term.amplitude,
                    "width": term.width.tolist(),
                    "kind": "goal" if i == self.goal else ("attractive" if term.attracts else "repulsive"),
                }
                for i, term in enumerate(self.terms)
            ],
        }

    @classmethod
    def from_json(cls, data: dict) -> Field:
        """The field :meth:`to_json` wrote."""
        terms = tuple(
            GaussianTerm(np.asarray(t["center"]), float(t["amplitude"]), np.asarray(t["width"])) for t in data["terms"]
        )
        return cls(
            terms=terms,
            goal=int(data.get("goal_term", -1)),
            damping=float(data.get("damping", 0.0)),
            mass=float(data.get("mass", 1.0)),
            coordinates=tuple(data["coordinates"]),
        )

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
        coords = tuple(self.coordinates)
        if len(set(coords)) != len(coords) or any(c not in COORDINATES for c in coords):
            raise WorkbenchError(
                f"expected distinct coordinates from {', '.join(COORDINATES)}, got {list(coords)}", "field"
            )
        if len(coords) != self.terms[0].center.size:
            raise WorkbenchError(
                f"the terms' centres have {self.terms[0].center.size} numbers, one per coordinate {list(coords)}",
                "terms",
            )
        object.__setattr__(self, "coordinates", coords)

    @property
    def m(self) -> int:
        return self.terms[0].center.size

    @property
    def goal_center(self) -> np.ndarray | None:
        """The goal term's own centre (m,), None without a goal."""
        return self.terms[self.goal].center if self.goal >= 0 else None

    def _goal(self, goal):
        if goal is not None:
            return goal
        return ca.DM(self.goal_center if self.goal >= 0 else np.zeros(self.m))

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
        return -grad(x, self._goal(goal)) - self.damping * dx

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

    def hessian(self, x: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
        """The Hessian of U (m, m) at x (AD): all eigenvalues > 0 at a minimum, one < 0 at a saddle."""
        xs = ca.SX.sym("x", self.m)
        H, _ = ca.hessian(self.potential(xs, self._goal(goal)), xs)
        return np.array(ca.Function("H", [xs], [H])(x))

    def minimum(self, start: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
        """The local minimum of U (m,) that a descent from ``start`` reaches (BFGS on the AD
        gradient): from the goal's centre, the bottom of its well, which nearby terms shift."""
        from scipy.optimize import minimize

        xs = ca.SX.sym("x", self.m)
        U = self.potential(xs, self._goal(goal))
        fun = ca.Function("U", [xs], [U, ca.gradient(U, xs)])

        def value_and_gradient(v: np.ndarray) -> tuple[float, np.ndarray]:
            u, g = fun(v)
            return float(u), np.array(g).ravel()

        res = minimize(
            value_and_gradient, np.asarray(start, dtype=float), jac=True, method="BFGS", options={"gtol": 1e-10}
        )
        return np.asarray(res.x)


def simulate_point(field: Field, x0: np.ndarray, dt: float, steps: int, goal: np.ndarray | None = None):
    """The field's own dynamics for a free point mass from rest at x0, M ddx = f
    (semi-implicit Euler): (t, x (N, m), dx (N, m)). ``goal``: the goal's centre (m,), or
    one per sample (steps + 1, m) for a moving goal. A reference for the robot runs."""
    _, f = field.functions()
    g = np.asarray(field._goal(goal), dtype=float)
    G = np.tile(g.ravel(), (steps, 1)) if g.ndim < 2 or 1 in g.shape else g[:steps]
    step_x, step_v, step_g = ca.SX.sym("x", field.m), ca.SX.sym("v", field.m), ca.SX.sym("g", field.m)
    v_next = step_v + dt * f(step_x, step_v, step_g) / field.mass
    step = ca.Function("step", [ca.vertcat(step_x, step_v), step_g], [ca.vertcat(step_x + dt * v_next, v_next)])
    X = np.array(step.mapaccum(steps)(np.concatenate([x0, np.zeros(field.m)]), G.T))
    xs = np.vstack([x0, X[: field.m].T])
    vs = np.vstack([np.zeros(field.m), X[field.m :].T])
    return np.arange(steps + 1) * dt, xs, vs


def released_deviation(
    field: Field, t: np.ndarray, x: np.ndarray, dx: np.ndarray, goal: np.ndarray, horizon: float
) -> tuple[float, float]:
    """How far a run's end effector (x, dx: (N, m) at times t) leaves the field's own motion:
    (the largest distance [m] between the run and a free point mass released from the run's
    state ``horizon`` [s] earlier, the largest field acceleration [m/s^2] the run does not
    realise in one step). ``goal``: the goal's centre per sample (N, m).

    The point mass is stepped like the arm's runs (semi-implicit Euler at the run's period)
    from the run's own position and velocity, a release every quarter of the horizon, so that
    the comparison measures the arm, not integration error: a free point mass released at
    the start and integrated for the whole run differs from the arm's joint-space
    integration by a first-order error that the field's hills amplify (3.2 cm at 1 kHz,
    0.82 cm at 4 kHz on potentials-slalom-1, where J^-1 follows the field exactly). Over a
    short horizon the integration's share is O(dt * horizon) and what stays is the arm's
    own deficit (a rate limit, damping near a singularity). The acceleration deficit is
    |dx[k+1] - dx[k] - dt f(x[k], dx[k]) / M| / dt: zero up to O(dt) for a resolver that
    follows the field."""
    N = t.size
    if N < 2:
        return 0.0, 0.0
    dt = float(t[1] - t[0])
    _, f = field.functions()
    a = np.array(f.map(N)(x.T, dx.T, goal[:N].T)).T / field.mass
    deficit = float((np.linalg.norm(dx[1:] - dx[:-1] - dt * a[:-1], axis=1) / dt).max())
    h = min(max(int(round(horizon / dt)), 1), N - 1)
    starts = np.arange(0, N - h, max(h // 4, 1))
    m = field.m
    sx, sv, sg = ca.SX.sym("x", m), ca.SX.sym("v", m), ca.SX.sym("g", m)
    v_next = sv + dt * f(sx, sv, sg) / field.mass
    step = ca.Function("step", [ca.vertcat(sx, sv), sg], [ca.vertcat(sx + dt * v_next, v_next)])
    released = step.mapaccum(h).map(starts.size)  # every release's h steps in one call
    goals = goal[starts[:, None] + np.arange(h)[None, :]]  # (M, h, m)
    states = np.array(released(np.hstack([x[starts], dx[starts]]).T, goals.reshape(-1, m).T))
    p = states[:m].T.reshape(starts.size, h, m)[:, -1]
    pos = [k for k, c in enumerate(field.coordinates) if c != "phi"]
    return float(np.linalg.norm(p[:, pos] - x[starts + h][:, pos], axis=1).max()), deficit


def task_acceleration(field: Field, task: tuple[str, ...], s, K_P, K_D) -> ca.SX:
    r"""The desired acceleration (m,) of the task components ``task`` from a
    :class:`~workbench.tasks.TaskState` ``s``: ``f(x, dx, goal) / M`` on the field's
    coordinates, the goal at the reference ``s.x_d`` (the goal's motion is the task
    trajectory), ``x = x_d - e`` and ``dx = dx_d - de`` the end effector's own; on the other
    components the PD law ``ddx_d + K_D de + K_P e`` holds them at their reference."""
    index = {c: i for i, c in enumerate(task)}
    field_rows = [index[c] for c in field.coordinates]
    x, dx = s.x_d - s.e, s.dx_d - s.de
    a_field = field.acceleration(x[field_rows], dx[field_rows], s.x_d[field_rows])
    a = [None] * len(task)
    for k, row in enumerate(field_rows):
        a[row] = a_field[k]
    K_P, K_D = (np.broadcast_to(np.asarray(v, dtype=float), (len(task),)) for v in (K_P, K_D))
    for i in range(len(task)):
        if a[i] is None:
            a[i] = s.ddx_d[i] + K_D[i] * s.de[i] + K_P[i] * s.e[i]
    return ca.vertcat(*a)


def check_task(field: Field, task: tuple[str, ...]) -> None:
    """The task must contain every coordinate of the field."""
    missing = [c for c in field.coordinates if c not in task]
    if missing:
        raise WorkbenchError(f"the task {list(task)} lacks the field's coordinates {missing}", "task")


def goal_trajectory(t: np.ndarray, goal: np.ndarray, rest: np.ndarray, coordinates: tuple[str, ...]):
    """The task trajectory the field runs along (N samples at times ``t``): the goal's
    coordinates ``goal`` (N, m) on the field's coordinates, the pose ``rest`` = (x, y, z, phi)
    on the others; rates by finite differences (the field uses the goal's position only)."""
    from ..trajectory import TaskTrajectory

    pose = np.tile(np.asarray(rest, dtype=float), (t.size, 1))
    for k, c in enumerate(coordinates):
        pose[:, COORDINATES.index(c)] = goal[:, k]
    dpose = np.gradient(pose, t, axis=0) if t.size > 1 else np.zeros_like(pose)
    ddpose = np.gradient(dpose, t, axis=0) if t.size > 1 else np.zeros_like(pose)
    c, s_ = np.cos(pose[:, 3]), np.sin(pose[:, 3])
    R = np.zeros((t.size, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s_, s_, c, 1.0
    zeros = np.zeros((t.size, 3))
    omega, domega = zeros.copy(), zeros.copy()
    omega[:, 2], domega[:, 2] = dpose[:, 3], ddpose[:, 3]
    return TaskTrajectory(
        t=t,
        p=pose[:, :3],
        dp=dpose[:, :3],
        ddp=ddpose[:, :3],
        R=R,
        omega=omega,
        domega=domega,
        phi=pose[:, 3],
        dphi=dpose[:, 3],
        ddphi=ddpose[:, 3],
    )


def potential_law(field: Field, task: tuple[str, ...] | None = None, K_P=2500.0, K_D=100.0):
    """The field as a second-order IK task law over ``task`` (default: the field's
    coordinates); components outside the field are held by ``K_P, K_D``. Returned as a
    :class:`PotentialLaw`."""
    return PotentialLaw(field=field, task=tuple(task or field.coordinates), K_P=K_P, K_D=K_D)


@dataclass(frozen=True)
class PotentialLaw(TaskLaw):
    """An artificial potential field as a second-order
    law over the components ``task``: ``ddx = f(x, dx, goal) / M`` on the field's
    coordinates with the goal at the reference, ``K_P, K_D`` hold the others; the command is
    ``ddx - dJ dq``. Built by the potentials stage (it is not a law of ``[ik]`` tables: the
    field has a table of its own)."""

    name: ClassVar[str] = "potential"
    order: ClassVar[int] = 2
    field: object = None
    task: tuple[str, ...] = ("x", "y", "z")
    K_P: float | np.ndarray = 2500.0
    K_D: float | np.ndarray = 100.0

    def __post_init__(self) -> None:
        if self.field is None:
            raise WorkbenchError("expected a potential field", "field")
        object.__setattr__(self, "task", tuple(self.task))
        check_task(self.field, self.task)
        for name in ("K_P", "K_D"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim > 1 or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise WorkbenchError(f"expected a number > 0 or a list of numbers > 0, got {value.tolist()}", name)

    def check(self, m: int) -> None:
        if m != len(self.task):
            raise WorkbenchError(f"the law is written for {len(self.task)} task components, the task has {m}", "task")
        for name in ("K_P", "K_D"):
            if np.size(getattr(self, name)) not in (1, m):
                raise WorkbenchError(f"expected a number or a list of {m} numbers (one per task component)", name)

    def gains(self) -> dict:
        held = [c for c in self.task if c not in self.field.coordinates]
        out = {"terms": len(self.field.terms), "damping": self.field.damping, "mass": self.field.mass}
        if held:
            out |= {"K_P": np.asarray(self.K_P).tolist(), "K_D": np.asarray(self.K_D).tolist()}
        return out

    def command(self, s: TaskState) -> tuple[ca.SX, ca.SX]:
        return -s.Jdot_dq, task_acceleration(self.field, self.task, s, self.K_P, self.K_D)
