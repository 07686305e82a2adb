r"""QP contributions and the solvers that take the assembled problem.

Tasks, resolvers and limits do not build QPs: each contributes terms to one problem in the
decision variable z (a joint rate, acceleration or torque),

.. math::
    \min_z \tfrac12 z^T H z + g^T z \quad \text{s.t.} \quad A z = b, \quad lb \le z \le ub,

written once as CasADi expressions: an :class:`Objective` ``(H, g)``, an :class:`Equality`
``(A, b)``, :class:`Bounds` ``(lb, ub)`` (pink's tasks and limits have this shape).
:func:`assemble` sums objectives, stacks equalities and intersects bounds. The assembled
expressions are compiled into one Function; the loops evaluate it and hand the numbers to
proxsuite (:class:`ProxsuiteSolver`, kept warm), to any qpsolvers backend
(:class:`QpsolversSolver`), or solve it inside a CasADi graph (:func:`conic_solution`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import WorkbenchError


@dataclass(frozen=True)
class Objective:
    """``1/2 z^T H z + g^T z``: H (n, n), g (n,)."""

    H: ca.SX
    g: ca.SX


@dataclass(frozen=True)
class Equality:
    """``A z = b``: A (k, n), b (k,)."""

    A: ca.SX
    b: ca.SX


@dataclass(frozen=True)
class Bounds:
    """``lb <= z <= ub`` (n,) each, set by the limit called ``name``."""

    lb: ca.SX
    ub: ca.SX
    name: str


@dataclass(frozen=True)
class QPTerms:
    """The assembled QP (symbolic) and the bounds it intersected, in order."""

    H: ca.SX
    g: ca.SX
    A: ca.SX
    b: ca.SX
    lb: ca.SX
    ub: ca.SX
    bounds: tuple[Bounds, ...]

    @property
    def n_eq(self) -> int:
        return self.A.shape[0]

    def outputs(self) -> list[ca.SX]:
        """[H, g, A, b, lb, ub], dense (numpy buffers are dense)."""
        return [ca.densify(ca.SX(v)) for v in (self.H, self.g, self.A, self.b, self.lb, self.ub)]


def assemble(contributions: list, n: int) -> QPTerms:
    """Sum the objectives, stack the equalities, intersect the bounds of ``contributions``."""
    H, g = ca.SX.zeros(n, n), ca.SX.zeros(n)
    A, b = ca.SX.zeros(0, n), ca.SX.zeros(0)
    lb, ub = ca.SX(n, 1), ca.SX(n, 1)
    lb[:], ub[:] = -ca.inf, ca.inf
    bounds = []
    for c in contributions:
        if isinstance(c, Objective):
            H, g = H + c.H, g + c.g
        elif isinstance(c, Equality):
            A, b = ca.vertcat(A, c.A), ca.vertcat(b, c.b)
        elif isinstance(c, Bounds):
            lb, ub = ca.fmax(lb, c.lb), ca.fmin(ub, c.ub)
            bounds.append(c)
        else:
            raise TypeError(f"not a QP contribution: {type(c).__name__}")
    return QPTerms(H, g, A, b, lb, ub, tuple(bounds))


def least_squares(J, v, weight: float = 1.0) -> Objective:
    """``weight/2 |J z - v|^2`` (up to a constant)."""
    return Objective(weight * J.T @ J, -weight * J.T @ v)


def regularization(z0, n: int, weight: float = 1.0) -> Objective:
    """``weight/2 |z - z0|^2`` (up to a constant)."""
    return Objective(weight * ca.SX.eye(n), -weight * z0)


class ProxsuiteSolver:
    """A dense proxsuite QP created once, then updated and warm-started from the previous
    solution. Bounds are rows of C = I (PITFALLS: re-solves with box constraints misbehave);
    a Hessian that does not change (``H_constant``) is passed only once."""

    def __init__(self, n: int, n_eq: int, eps_abs: float = 1e-9, H_constant: bool = False) -> None:
        import proxsuite

        px = proxsuite.proxqp
        self.qp = px.dense.QP(n, n_eq, n)
        self.qp.settings.eps_abs, self.qp.settings.eps_rel = eps_abs, 0.0
        self.qp.settings.initial_guess = px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.eye, self.n_eq, self.H_constant = np.eye(n), n_eq, H_constant
        self.solved, self.first = px.PROXQP_SOLVED, True

    def __call__(self, H, g, A, b, lb, ub) -> tuple[np.ndarray | None, str]:
        A, b = (A, b) if self.n_eq else (None, None)
        if self.first:
            self.qp.init(H, g, A, b, self.eye, lb, ub)
            self.first = False
        elif self.H_constant:
            self.qp.update(g=g, A=A, b=b, l=lb, u=ub)
        else:
            self.qp.update(H=H, g=g, A=A, b=b, l=lb, u=ub)
        self.qp.solve()
        status = self.qp.results.info.status
        return (self.qp.results.x, "PROXQP_SOLVED") if status == self.solved else (None, status.name)


class QpsolversSolver:
    """Any qpsolvers backend, one ``solve_problem`` per call (solver-agnostic, slower)."""

    def __init__(self, name: str, eps_abs: float = 1e-9) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise WorkbenchError(
                f"expected an installed qpsolvers backend ({', '.join(qpsolvers.available_solvers)}), got {name!r}",
                "solver",
            )
        self.name = name
        self.tol = {"eps_abs": eps_abs, "eps_rel": 0.0} if name == "proxqp" else {}

    def __call__(self, H, g, A, b, lb, ub) -> tuple[np.ndarray | None, str]:
        import qpsolvers

        sol = qpsolvers.solve_problem(problem(H, g, A, b, lb, ub), solver=self.name, **self.tol)
        return (sol.x, "found") if sol.found else (None, "not found")


def problem(H, g, A, b, lb, ub):
    """Numbers of an assembled QP as a ``qpsolvers.Problem`` (no equality when A has no rows)."""
    import qpsolvers

    A = np.atleast_2d(A)
    has_eq = A.size > 0
    return qpsolvers.Problem(H, g, None, None, A if has_eq else None, np.atleast_1d(b) if has_eq else None, lb, ub)


NOT_FOR_QPS = ("cplex", "gurobi", "mosek", "xpress", "cbc", "clp", "nlpsol", "fatrop", "hpipm")  # vendor
# libraries (the first four), linear programs only, or solvers that want a structure of their own


def casadi_plugin(solver: str) -> str | None:
    """The conic plugin of ``casadi:<plugin>`` (None for another solver name). Only plugins
    shipped in casadi's own folder are accepted (PITFALLS: ``has_conic`` would also load a
    library lying beside the user's file)."""
    if not solver.startswith("casadi:"):
        return None
    import pathlib

    plugin = solver.split(":", 1)[1]
    folder = pathlib.Path(ca.__file__).parent
    found = (p.name[len("libcasadi_conic_") : -3] for p in folder.glob("libcasadi_conic_*.so"))
    shipped = sorted(name for name in found if name not in NOT_FOR_QPS)
    if plugin not in shipped or not ca.has_conic(plugin):
        raise WorkbenchError(
            f"expected a CasADi conic plugin after 'casadi:' ({', '.join(shipped)}), got {solver!r}", "solver"
        )
    return plugin


def conic_solution(terms: list[ca.MX], plugin: str, eps_abs: float = 1e-9) -> ca.MX:
    """z of the assembled QP ``terms`` = [H, g, A, b, lb, ub] (MX) by a CasADi conic plugin."""
    H, g, A, b, lb, ub = terms
    n = H.shape[0]
    opts = {"error_on_fail": False, "print_time": False}
    opts |= {"printLevel": "none"} if plugin == "qpoases" else {}
    opts |= {"print_iter": False, "print_header": False} if plugin == "qrqp" else {}
    opts |= {"proxqp": {"eps_abs": eps_abs, "eps_rel": 0.0, "max_iter": 1000}} if plugin == "proxqp" else {}
    opts |= {"osqp": {"eps_abs": eps_abs, "eps_rel": eps_abs, "verbose": False}} if plugin == "osqp" else {}
    S = ca.conic("qp", plugin, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(A.shape[0], n)}, opts)
    return S(h=H, g=g, a=A, lba=b, uba=b, lbx=lb, ubx=ub)["x"]
