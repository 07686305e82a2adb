r"""QP contributions and the solvers that take the assembled problem.

Tasks, resolvers and limits do not build QPs: each contributes terms to one problem in the
decision variable z (a joint rate, acceleration or torque),

.. math::
    \min_z \tfrac12 z^T H z + g^T z \quad \text{s.t.} \quad A z = b, \quad l \le C z \le u,
    \quad lb \le z \le ub,

written once as CasADi expressions: an :class:`Objective` ``(H, g)``, an :class:`Equality`
``(A, b)``, an :class:`Inequality` ``(C, l, u)``, :class:`Bounds` ``(lb, ub)`` (pink's tasks
and limits have this shape). :func:`assemble` sums objectives, stacks equalities and
inequalities and intersects bounds. The assembled
expressions are compiled into one Function; the loops evaluate it and hand the numbers to
proxsuite (:class:`ProxsuiteSolver`, kept warm), to any qpsolvers backend
(:class:`QpsolversSolver`), or solve it inside a CasADi graph (:func:`conic_solution`).
"""

from __future__ import annotations

from collections.abc import Callable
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
class Inequality:
    """``l <= C z <= u``: C (k, n), l and u (k,), set by the limit called ``name``."""

    C: ca.SX
    l: ca.SX
    u: ca.SX
    name: str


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
    C: ca.SX = None
    l: ca.SX = None
    u: ca.SX = None
    inequalities: tuple[Inequality, ...] = ()

    def __post_init__(self) -> None:
        if self.C is None:
            n = self.H.shape[0]
            object.__setattr__(self, "C", ca.SX.zeros(0, n))
            object.__setattr__(self, "l", ca.SX.zeros(0))
            object.__setattr__(self, "u", ca.SX.zeros(0))

    @property
    def n_eq(self) -> int:
        return self.A.shape[0]

    @property
    def n_in(self) -> int:
        return self.C.shape[0]

    def outputs(self) -> list[ca.SX]:
        """[H, g, A, b, lb, ub, C, l, u], dense (numpy buffers are dense)."""
        parts = (self.H, self.g, self.A, self.b, self.lb, self.ub, self.C, self.l, self.u)
        return [ca.densify(ca.SX(v)) for v in parts]


def assemble(contributions: list, n: int) -> QPTerms:
    """Sum the objectives, stack the equalities, intersect the bounds of ``contributions``."""
    H, g = ca.SX.zeros(n, n), ca.SX.zeros(n)
    A, b = ca.SX.zeros(0, n), ca.SX.zeros(0)
    C, low, up = ca.SX.zeros(0, n), ca.SX.zeros(0), ca.SX.zeros(0)
    lb, ub = ca.SX(n, 1), ca.SX(n, 1)
    lb[:], ub[:] = -ca.inf, ca.inf
    bounds, inequalities = [], []
    for c in contributions:
        if isinstance(c, Objective):
            H, g = H + c.H, g + c.g
        elif isinstance(c, Equality):
            A, b = ca.vertcat(A, c.A), ca.vertcat(b, c.b)
        elif isinstance(c, Inequality):
            C, low, up = ca.vertcat(C, c.C), ca.vertcat(low, c.l), ca.vertcat(up, c.u)
            inequalities.append(c)
        elif isinstance(c, Bounds):
            lb, ub = ca.fmax(lb, c.lb), ca.fmin(ub, c.ub)
            bounds.append(c)
        else:
            raise TypeError(f"not a QP contribution: {type(c).__name__}")
    return QPTerms(H, g, A, b, lb, ub, tuple(bounds), C, low, up, tuple(inequalities))


def least_squares(J, v, weight: float = 1.0) -> Objective:
    """``weight/2 |J z - v|^2`` (up to a constant)."""
    return Objective(weight * J.T @ J, -weight * J.T @ v)


def regularization(z0, n: int, weight: float = 1.0) -> Objective:
    """``weight/2 |z - z0|^2`` (up to a constant)."""
    return Objective(weight * ca.SX.eye(n), -weight * z0)


class ProxsuiteSolver:
    """A dense proxsuite QP created once, then updated and warm-started from the previous
    solution. Bounds are rows of C = I (PITFALLS: re-solves with box constraints misbehave),
    under them the rows of the inequalities; a Hessian that does not change
    (``H_constant``) is passed only once."""

    def __init__(self, n: int, n_eq: int, eps_abs: float = 1e-9, H_constant: bool = False, n_in: int = 0) -> None:
        import proxsuite

        px = proxsuite.proxqp
        self.qp = px.dense.QP(n, n_eq, n + n_in)
        self.qp.settings.eps_abs, self.qp.settings.eps_rel = eps_abs, 0.0
        self.qp.settings.initial_guess = px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.eye, self.n_eq, self.n_in, self.H_constant = np.eye(n), n_eq, n_in, H_constant
        self.solved, self.first = px.PROXQP_SOLVED, True

    def __call__(self, H, g, A, b, lb, ub, C=None, l=None, u=None) -> tuple[np.ndarray | None, str]:
        A, b = (A, b) if self.n_eq else (None, None)
        if self.n_in:
            Cs, lo, up = np.vstack([self.eye, C]), np.concatenate([lb, l]), np.concatenate([ub, u])
        else:
            Cs, lo, up = self.eye, lb, ub
        if self.first:
            self.qp.init(H, g, A, b, Cs, lo, up)
            self.first = False
        elif self.H_constant:
            self.qp.update(g=g, A=A, b=b, C=Cs if self.n_in else None, l=lo, u=up)
        else:
            self.qp.update(H=H, g=g, A=A, b=b, C=Cs if self.n_in else None, l=lo, u=up)
        self.qp.solve()
        status = self.qp.results.info.status
        return (self.qp.results.x, "PROXQP_SOLVED") if status == self.solved else (None, status.name)

    def bind(self, H, g, A, b, lb, ub, C=None, l=None, u=None) -> Callable[[], tuple[np.ndarray | None, str]]:
        """A call without arguments that solves the QP these arrays hold when it is made (a
        loop's pinned buffers, written in place between calls), as ``self(H, g, ...)`` would:
        the stacked rows [I; C] and their bounds are buffers allocated here once and
        refreshed in place, and the solver's arguments are looked up once (a loop of
        calls runs at proxsuite's own cost). The solution it returns is the solver's own
        array, overwritten by the next call: copy what is kept."""
        n = self.eye.shape[0]
        A, b = (A, b) if self.n_eq else (None, None)
        Hs = None if self.H_constant else H
        if self.n_in:
            Cs, lo, up = np.vstack([self.eye, C]), np.concatenate([lb, l]), np.concatenate([ub, u])
        else:
            Cs, lo, up = self.eye, lb, ub
        qp, solved = self.qp, self.solved
        update, solve, n_in = qp.update, qp.solve, self.n_in
        info = x = None  # views of the solver's results, taken once after init: reading them
        # anew costs about 2 us a step (x is a view of the solution, updated by each solve)

        def step() -> tuple[np.ndarray | None, str]:
            nonlocal info, x
            if n_in:
                Cs[n:], lo[:n], lo[n:], up[:n], up[n:] = C, lb, l, ub, u
            if self.first:
                qp.init(H, g, A, b, Cs, lo, up)
                self.first = False
            else:
                update(Hs, g, A, b, Cs if n_in else None, lo, up)
            solve()
            if x is None:
                info, x = qp.results.info, qp.results.x
            status = info.status
            return (x, "PROXQP_SOLVED") if status == solved else (None, status.name)

        return step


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

    def __call__(self, H, g, A, b, lb, ub, C=None, l=None, u=None) -> tuple[np.ndarray | None, str]:
        import qpsolvers

        sol = qpsolvers.solve_problem(problem(H, g, A, b, lb, ub, C, l, u), solver=self.name, **self.tol)
        return (sol.x, "SOLVED (qpsolvers: found)") if sol.found else (None, "not found (qpsolvers)")

    def bind(self, H, g, A, b, lb, ub, C=None, l=None, u=None) -> Callable[[], tuple[np.ndarray | None, str]]:
        """A call without arguments that solves the QP these arrays hold when it is made."""
        return lambda: self(H, g, A, b, lb, ub, C, l, u)


def check_solver(solver: str, key: str = "solver") -> None:
    """Raise (under ``key``) unless ``solver`` is "proxsuite", a shipped CasADi conic plugin
    ("casadi:<plugin>") or an installed qpsolvers backend; the message lists them."""
    try:
        if solver != "proxsuite" and casadi_plugin(solver) is None:
            QpsolversSolver(solver)  # an installed backend, or an error listing them
    except WorkbenchError as exc:
        raise WorkbenchError(
            "expected 'proxsuite', 'casadi:<conic plugin>' or an installed qpsolvers backend; " + exc.message, key
        ) from None


def problem(H, g, A, b, lb, ub, C=None, l=None, u=None):
    """Numbers of an assembled QP as a ``qpsolvers.Problem`` (no equality when A has no rows;
    ``l <= C z <= u`` as ``G z <= h`` rows)."""
    import qpsolvers

    A = np.atleast_2d(A)
    has_eq = A.size > 0
    G = h = None
    if C is not None and np.size(C):
        C = np.atleast_2d(C)
        rows = [(C, np.asarray(u)), (-C, -np.asarray(l))]
        rows = [(M[np.isfinite(v)], v[np.isfinite(v)]) for M, v in rows]
        G, h = np.vstack([M for M, _ in rows]), np.concatenate([v for _, v in rows])
    return qpsolvers.Problem(H, g, G, h, A if has_eq else None, np.atleast_1d(b) if has_eq else None, lb, ub)


NOT_FOR_QPS = ("cplex", "gurobi", "mosek", "xpress", "cbc", "clp", "nlpsol", "fatrop", "hpipm")  # vendor
# libraries (the first four), linear programs only, or solvers that want a structure of their own


# CasADi's conic plugins inside a graph give no status per step: a step counts as solved
# when its solution meets the equalities and bounds (checked after the run, which fails
# otherwise), and qp_status says so under this name.
IN_GRAPH_SOLVED = "SOLVED (constraints and bounds checked)"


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
    """z of the assembled QP ``terms`` = [H, g, A, b, lb, ub, C, l, u] (MX) by a CasADi conic
    plugin (its linear rows are the equalities, then the inequalities; [H, g, A, b, lb, ub]
    without inequalities)."""
    H, g, A0, b, lb, ub = terms[:6]
    C, low, up = terms[6:] if len(terms) == 9 else (ca.MX(0, H.shape[0]), ca.MX(0, 1), ca.MX(0, 1))
    A = ca.vertcat(A0, C)
    n = H.shape[0]
    opts = {"error_on_fail": False, "print_time": False}
    opts |= {"printLevel": "none"} if plugin == "qpoases" else {}
    opts |= {"print_iter": False, "print_header": False} if plugin == "qrqp" else {}
    opts |= {"proxqp": {"eps_abs": eps_abs, "eps_rel": 0.0, "max_iter": 1000}} if plugin == "proxqp" else {}
    opts |= {"osqp": {"eps_abs": eps_abs, "eps_rel": eps_abs, "verbose": False}} if plugin == "osqp" else {}
    S = ca.conic("qp", plugin, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(A.shape[0], n)}, opts)
    return S(h=H, g=g, a=A, lba=ca.vertcat(b, low), uba=ca.vertcat(b, up), lbx=lb, ubx=ub)["x"]
