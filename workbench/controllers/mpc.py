r"""Horizon MPC, the third torque resolver: plans the torques over H nodes, so that it brakes
for a bound it will hit later instead of clipping the torque at the bound it hits now.

The OCP (:mod:`workbench.ocp.mpc`) is multiple shooting over H nodes of the controller's
*model* robot, the dynamics the law compensates with, ``B ddq + n + tau = u`` (the law's
:class:`~workbench.controllers.laws.Command` at each node), integrated over the node interval
h (``integrator``: semi-implicit Euler or RK4, u held). The cost tracks **the law's command
y**, evaluated at each node's predicted state against the reference row of that node's time
(the window the step reads), with the one-step QP's two terms, plus optional tracking of
the reference itself and a terminal cost:

.. math::
    \sum_{k<H} \tfrac{W}{2} |\ddot q_k - y_k|^2 + \tfrac{r}{2} |u_k - u_{cf,k}|^2
    + \tfrac{w_q}{2} |q_k - q_{d,k}|^2 + \tfrac{w_{dq}}{2} |\dot q_k - \dot q_{d,k}|^2
    + \tfrac{w_T}{2} (|q_H - q_{d,H}|^2 + |\dot q_H - \dot q_{d,H}|^2),

under ``|u_k| <= tau_max`` and the joint position and velocity limits on the nodes 1..H.
With H = 1, Euler, ``w_q = w_dq = w_T = 0`` and h the control period it is the one-step QP
exactly (``q_1 <= q_max`` is the QP's position bound at gain 1, ``|dq_1| <= dq_max`` its
velocity bound, and ddq = B^{-1}(u - n - tau) a change of variables); with no bound active
its first torque tends to the closed form as h shrinks.

**Real-time iteration** (``mode = "rti"``): one Gauss-Newton SQP step per control period
(``iterations``: more), its QP solved by ``solver``: ``riccati`` (the default) in its
structure (:mod:`~workbench.ocp.riccati`: a compiled Riccati sweep over the nodes, the
torque bounds by an active set), falling back to the condensed QP where a state bound is
active or the model has path constraints; ``proxsuite`` on the QP condensed onto the inputs
(:func:`~workbench.ocp.mpc.condensed_qp`: nH variables, dense, the state bounds as rows),
kept warm; or a CasADi conic plugin (``hpipm``, structured) on the sparse multiple-shooting
QP. Measured (bench/bench_mpc.py, CPU): the UR5 at H = 40, 0.8 ms a QP by Riccati against
5.2 ms condensed (2.2 ms of it the O(H^2) condensing); on the SCARA at H = 20 the condensed
QP costs about half of hpipm's, whose IPM takes 15-35 iterations of ~80 us.
**The warm start is the controller's state**: the step's law state
xc is ``[law's state; w]`` with w the whole last solution shifted one period on, so the
step contract stays ``(x, r) -> (tau, xc_next)``, pure (no solver object carries anything
between steps that the answer depends on: rerunning a step from the same x and r gives the
same torque) and the loop carries w as it carries an integrator's state. The first step
iterates from a held guess until the SQP step is small. ``mode = "converged"`` solves the
NLP to convergence each step (``nlp_solver``: ipopt or fatrop) from the same warm start,
for checking.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from scipy import sparse

from ..errors import SolverError, WorkbenchError
from ..ocp import mpc as ocp
from ..ocp.limits import PositionLimit, TorqueLimit, VelocityLimit
from ..ocp.resolution import ResolverContext
from ..tasks import Layout
from .resolvers import TORQUE_RESOLVERS, TorqueQP, TorqueResolver

MODES = ("rti", "converged")
NLP_SOLVERS = ("ipopt", "fatrop")
QP_SOLVERS = ("riccati", "proxsuite", "hpipm", "osqp", "qrqp", "proxqp", "daqp")


@TORQUE_RESOLVERS.register
@dataclass(frozen=True)
class TorqueMPC(TorqueResolver):
    """``horizon`` H nodes of ``node_interval`` [s] (0: the control period; else a multiple
    of it), ``integrator`` "euler" | "rk4"; weights ``weight`` W (on ddq - y),
    ``regularization`` r (towards the closed form), ``q_weight``, ``dq_weight`` (on the
    reference), ``terminal``; ``mode`` "rti" | "converged", ``iterations`` SQP steps a
    period (RTI), ``solver`` the QP solver, ``nlp_solver`` (converged), ``eps_abs``;
    ``f_max`` [N]: the compliant planes' normal-force bound on every node, the one-step
    QP's barrier (:meth:`TorqueQP.force_bound`) of time constant ``f_horizon`` [s] (at
    least the node interval) on each node's state and acceleration (inf: none)."""

    name: ClassVar[str] = "mpc"
    table: ClassVar[str | None] = "mpc"
    horizon: int = 20
    node_interval: float = 0.0
    integrator: str = "rk4"
    weight: float = 1.0
    regularization: float = 1e-4
    q_weight: float = 0.0
    dq_weight: float = 0.0
    terminal: float = 0.0
    mode: str = "rti"
    iterations: int = 1
    solver: str = "riccati"
    nlp_solver: str = "ipopt"
    eps_abs: float = 1e-6  # hpipm's residual tolerances (1e-9 stalled it at its iteration limit mid-run)
    f_max: float = float("inf")
    f_horizon: float = 0.005

    def __post_init__(self) -> None:
        TorqueQP(f_max=self.f_max, f_horizon=self.f_horizon)  # the same checks, the same messages
        for key in ("horizon", "iterations"):
            v = getattr(self, key)
            if not (float(v).is_integer() and v >= 1):
                raise WorkbenchError(f"expected a whole number >= 1, got {v}", key)
            object.__setattr__(self, key, int(v))
        if not (np.isfinite(self.node_interval) and self.node_interval >= 0):
            raise WorkbenchError(
                f"expected a time >= 0 [s] (0: the control period), got {self.node_interval}", "node_interval"
            )
        for key in ("weight", "regularization", "eps_abs"):
            if not getattr(self, key) > 0:
                raise WorkbenchError(f"expected a number > 0, got {getattr(self, key)}", key)
        for key in ("q_weight", "dq_weight", "terminal"):
            if not getattr(self, key) >= 0:
                raise WorkbenchError(f"expected a number >= 0, got {getattr(self, key)}", key)
        for key, choices in (
            ("integrator", ocp.INTEGRATORS),
            ("mode", MODES),
            ("solver", QP_SOLVERS),
            ("nlp_solver", NLP_SOLVERS),
        ):
            if getattr(self, key) not in choices:
                raise WorkbenchError(
                    f"expected one of {', '.join(map(repr, choices))}, got {getattr(self, key)!r}", key
                )

    @property
    def runs_as_qp(self) -> bool:
        return True

    @property
    def stateful(self) -> bool:
        return True

    def shape(self, dt: float) -> ocp.Shape:
        """The OCP's shape at control period ``dt``; a node interval shorter than dt or not
        a multiple of it is refused."""
        h = self.node_interval or dt
        m = h / dt
        if m < 1 - 1e-9 or abs(m - round(m)) > 1e-6:
            raise WorkbenchError(
                f"expected a node interval that is a multiple of the control period {dt:g} s, got {h:g} s",
                "control.mpc.node_interval",
            )
        return ocp.Shape(self.horizon, round(m) * dt, round(m), self.integrator)

    def window_at(self, dt: float) -> int:
        return self.shape(dt).window()

    def memory(self, n: int) -> int:
        """The size of the warm start the step carries in its state (the decision w)."""
        return ocp.size(n, self.horizon)

    def describe(self, dt: float) -> dict:
        s = self.shape(dt)
        return {
            "horizon": s.H,
            "node_interval_s": s.h,
            "periods_per_node": s.m,
            "integrator": s.integrator,
            "mode": self.mode,
            "solver": self.nlp_solver if self.mode == "converged" else self.solver,
            "iterations": self.iterations if self.mode == "rti" else None,
            "preview_s": s.H * s.h,
        }


WEIGHTS = ("weight", "regularization", "q_weight", "dq_weight", "terminal")


def parameters(resolver: TorqueMPC, law, model) -> tuple[Layout, np.ndarray]:
    """The numbers the OCP's Functions take as an input rather than fold in, so that one
    compiled library serves every payload, estimate and sweep value: ``pi`` of the model the
    law compensates with, the law's ``tunable`` gains, and the square roots of the
    resolver's weights (those > 0: a weight of 0 drops its residual rows, which changes the
    code). Their layout and values."""
    gains = {k: np.ravel(np.asarray(getattr(law, k), dtype=float)) for k in law.tunable}
    weights = {k: np.sqrt([getattr(resolver, k)]) for k in WEIGHTS if getattr(resolver, k) > 0}
    parts = {"pi": np.asarray(model.pi, dtype=float)} | gains | weights
    return Layout(**{k: v.size for k, v in parts.items()}), np.concatenate(list(parts.values()))


def node_model(
    resolver: TorqueMPC, law, model, nc: int, row_layout, state_of, theta: Layout, planes: tuple = (), h: float = 0.0
) -> ocp.NodeModel:
    """The OCP's node model of a law (its Command at each node) and the resolver's weights.
    ``state_of(q, dq, row, p)`` makes the law's :class:`ControlState` at a node; the held
    parameters are ``p = [xc; f; theta]`` with ``theta`` (:func:`parameters`) read as symbols:
    the model's pi, the law's gains, the weights. With ``f_max`` finite, each of ``planes``
    adds its force barrier on every node (nodes of ``h`` [s])."""
    n = model.n

    def split(p):
        return p[: nc + 3], theta.split(p[nc + 3 :])

    def command(q, dq, row, p):
        held, th = split(p)
        bound = law.with_gains({k: th[k] for k in law.tunable})
        return bound.command(state_of(q, dq, row, held), model.at(th["pi"]))

    def acceleration(q, dq, u, row, p):
        c = command(q, dq, row, p)
        return ca.solve(c.B, u - c.n - c.tau)

    def residual(q, dq, u, ddq, row, p):
        c, th = command(q, dq, row, p), split(p)[1]
        parts = [th["weight"] * (ddq - c.y), th["regularization"] * (u - c.torque())]
        r = row_layout.split(row)
        if "q_weight" in th:
            parts.append(th["q_weight"] * (q - r["q_d"]))
        if "dq_weight" in th:
            parts.append(th["dq_weight"] * (dq - r["dq_d"]))
        return ca.vertcat(*parts)

    def terminal(q, dq, row, p):
        r, th = row_layout.split(row), split(p)[1]
        if "terminal" not in th:
            return ca.SX.zeros(1)
        return th["terminal"] * ca.vertcat(q - r["q_d"], dq - r["dq_d"])

    bounded = planes if np.isfinite(resolver.f_max) else ()
    barrier = TorqueQP(f_max=resolver.f_max, f_horizon=resolver.f_horizon)
    h_b = max(resolver.f_horizon, h)

    def constraint(q, dq, u, ddq, row, p):  # the one-step QP's row r [ddq; u] <= b, at the node: r ddq - b <= 0
        m = model.at(split(p)[1]["pi"])
        rows = [(c := barrier.force_bound(plane, m, q, dq, h_b)).C[:, :n] @ ddq - c.u for plane in bounded]
        return ca.vertcat(*rows)

    size = nc + 3 + theta.size
    if not bounded:
        return ocp.NodeModel(n, row_layout.size, size, acceleration, residual, terminal)
    return ocp.NodeModel(n, row_layout.size, size, acceleration, residual, terminal, constraint, len(bounded))


def node_bounds(limits: tuple, n: int, H: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Bounds on w from the limit objects: torque limits on every u_k, position and velocity
    limits on the states of nodes 1..H (x_0 is the measurement); the name of the limit
    setting each entry's tighter side (for messages)."""
    N = ocp.size(n, H)
    lb, ub = np.full(N, -np.inf), np.full(N, np.inf)
    Xi, Ui = ocp.layout(n, H)
    for limit in limits:
        if isinstance(limit, TorqueLimit):
            lo, hi, idx = -limit.tau_max, limit.tau_max, Ui
        elif isinstance(limit, PositionLimit):
            lo, hi, idx = limit.q_min, limit.q_max, Xi[1:, :n]
        elif isinstance(limit, VelocityLimit):
            lo, hi, idx = -limit.dq_max, limit.dq_max, Xi[1:, n:]
        else:
            continue
        lb[idx] = np.maximum(lb[idx], np.asarray(lo, dtype=float))
        ub[idx] = np.minimum(ub[idx], np.asarray(hi, dtype=float))
    return lb, ub, []


@dataclass
class MPCStep:
    """The MPC controller step, numeric: ``__call__(x, r) -> (tau, xc_next)`` with x the
    controller's input ``[q; dq; xc; f]`` (xc = [law's state; w]) and r the reference window
    (W rows). ``info`` holds what the last call did (iterations, solve time [s])."""

    resolver: TorqueMPC
    n: int
    nc_law: int
    shape: ocp.Shape
    qp_data: ca.Function
    law_next: ca.Function  # (x, r) -> law's xc_next
    first_guess: ca.Function  # (x, r) -> w (held state, closed-form torque clipped)
    lbw: np.ndarray
    ubw: np.ndarray
    S: np.ndarray
    solver: Any = None
    nlp: Any = None
    nlp_pack: Any = None
    info: dict = field(default_factory=dict)
    last: np.ndarray | None = None
    _pinned: Any = None
    _sp: Any = None
    condensed: Any = None  # the condensed QP's data Function (solver "proxsuite"; "riccati"'s fallback)
    make_condensed: Any = None  # () -> (condensed QP data Function, its proxsuite solver)
    riccati: Any = None  # the Riccati solve of the QP (solver "riccati")
    _path: str = ""  # which solved the last QP: "riccati" or "condensed"
    _cpinned: Any = None
    _lpinned: Any = None
    theta: Any = None  # the values of the Functions' parameter inputs (pi, gains, weights)
    n_g: int = 0  # path-constraint rows (the force barrier on the nodes)
    time_of: Any = None  # k -> t [s], for messages
    joint_names: Any = None

    @property
    def memory(self) -> int:
        return ocp.size(self.n, self.shape.H)

    def _split(self, x: np.ndarray, r: np.ndarray):
        n, nc = self.n, self.nc_law
        x_hat = x[: 2 * n]
        xc_law = x[2 * n : 2 * n + nc]
        w = x[2 * n + nc : 2 * n + nc + self.memory]
        f0 = 2 * n + nc + self.memory
        f = x[f0 : f0 + 3]  # the force reading; after it, measured motors or tips the rigid model does not predict
        R = np.reshape(r, (self.shape.window(), -1)).T
        return x_hat, xc_law, w, f, R

    def __call__(self, x: np.ndarray, r: np.ndarray, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float).ravel()
        r = np.asarray(r, dtype=float).ravel()
        x_hat, xc_law, w, f, R = self._split(x, r)
        p = self.held(xc_law, f)
        t0 = time.perf_counter()
        if not np.any(w):  # no guess yet: the held state and the clipped closed form
            w = np.asarray(self.first_guess(x, r)).ravel()
            sweeps = 20
        else:
            sweeps = self.resolver.iterations
        if self.resolver.mode == "converged":
            z, its = self._converged(x_hat, R, p, w, k)
            status = "converged"
        else:
            z, its = self._rti(x_hat, R, p, w, k, sweeps, first=sweeps > self.resolver.iterations)
            status = f"RTI: QP solved ({self._path})"
        self.info = {"iterations": its, "solve_s": time.perf_counter() - t0, "status": status}
        self.last = z
        n = self.n
        tau = z[2 * n : 3 * n]
        law = self._law_next(x, r) if self.nc_law else np.zeros(0)
        xc_next = np.concatenate([law, self.S @ z])
        return tau, xc_next

    def held(self, xc_law: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The OCP's held parameters p: the law's state, the force reading, then the numbers
        its Functions take as inputs (:func:`parameters`)."""
        return np.concatenate([xc_law, f, self.theta])

    def _law_next(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The law's next state through buffers bound once (the window r is thousands of
        numbers: converting it to a DM costs ~0.4 ms a call)."""
        if self._lpinned is None:
            from ..batch import PinnedFunction

            self._lpinned = PinnedFunction(self.law_next)
        f = self._lpinned
        f.inputs[0][:], f.inputs[1][:] = x, r
        f()
        return f.outputs[0].copy()

    def planned_torques(self) -> np.ndarray:
        """(H, n) the torques the last solution plans, one row a node."""
        _, Ui = ocp.layout(self.n, self.shape.H)
        return self.last[Ui]

    def describe(self) -> dict:
        return self.resolver.describe(self.shape.h / self.shape.m)

    def _data(self, x_hat, R, p, w):
        """The QP at w through buffers bound once (a call with conversions costs ~10x more)."""
        if self._pinned is None:
            from ..batch import PinnedFunction

            self._pinned = PinnedFunction(self.qp_data)
            self._sp = [self.qp_data.sparsity_out(i) for i in range(6)]
        f = self._pinned
        for buf, v in zip(f.inputs, (x_hat, R.T.ravel(order="C"), p, w), strict=True):
            buf[:] = v
        f()
        Hq, g, A, b, lbw, ubw = (f.outputs[i][: self._sp[i].nnz()] for i in range(6))
        return ca.DM(self._sp[0], Hq), g.copy(), ca.DM(self._sp[2], A), b.copy(), lbw, ubw

    def _rti(self, x_hat, R, p, w, k, sweeps, first):
        its = 0
        while its < sweeps:
            its += 1
            z = self._solve_riccati(x_hat, R, p, w) if self.riccati is not None else None
            if z is None and (self.condensed is not None or self.riccati is not None):
                z = self._solve_condensed(x_hat, R, p, w, k)
            elif z is None:
                Hq, g, A, b, lbw, ubw = self._data(x_hat, R, p, w)
                lb = np.maximum(lbw, self.lbw)
                ub = np.minimum(ubw, self.ubw)
                z = self._solve_qp(Hq, g, A, b, lb, ub, w, k)
            step = np.abs(z - w).max()
            w = z
            if first and step < 1e-8 * max(1.0, np.abs(z).max()):
                break
        return w, its

    def _solve_riccati(self, x_hat, R, p, w) -> np.ndarray | None:
        """The RTI QP by the Riccati sweep (:class:`~workbench.ocp.riccati.RiccatiQP`), or None
        where it does not apply: a state bound active in the guess w (the last solution, shifted)
        or broken by the answer, an active set that does not settle."""
        qp = self.riccati
        X = w[qp.Xi]
        if np.any(X <= qp.lx + qp.xtol) or np.any(X >= qp.ux - qp.xtol):
            return None
        z, status = qp(x_hat, R, p, w)
        if status != "optimal":
            return None
        self._path = "riccati"
        return z

    def _solve_condensed(self, x_hat, R, p, w, k):
        """One RTI QP condensed onto the inputs (dense, nH variables), solved by proxsuite kept
        warm: the input bounds and the bounded states' rows of ``X = M u + m``; w back from u.
        The Riccati sweep's fallback (built with it where a state bound is finite)."""
        n, H = self.n, self.shape.H
        nu = n * H
        self._path = "condensed"
        if self.condensed is None:
            self.condensed, self.solver = self.make_condensed()
        if self._cpinned is None:
            from ..batch import PinnedFunction

            self._cpinned = PinnedFunction(self.condensed)
            Xi, Ui = ocp.layout(n, H)
            self._Xi, self._Ui = Xi.ravel(), Ui.ravel()
            bx = np.isfinite(self.lbw[self._Xi]) | np.isfinite(self.ubw[self._Xi])
            bx[: 2 * n] = False  # x_0 is the measurement
            self._rows = np.flatnonzero(bx)
            self._lu, self._uu = self.lbw[self._Ui], self.ubw[self._Ui]
            self._lx, self._ux = self.lbw[self._Xi][self._rows], self.ubw[self._Xi][self._rows]
            self._z = np.zeros(self.memory)
        f = self._cpinned
        for buf, v in zip(f.inputs, (x_hat, R.T.ravel(order="C"), p, w), strict=True):
            buf[:] = v
        f()
        Hc = f.outputs[0].reshape(nu, nu)  # symmetric: the column-major order does not matter
        gc = f.outputs[1]
        M = f.outputs[2].reshape(nu, -1).T  # (2n(H+1), nH), CasADi's column-major data
        m = f.outputs[3]
        C = M[self._rows]
        mb = m[self._rows]
        lo, up = self._lx - mb, self._ux - mb
        if self.n_g:  # the force barrier's rows C_g u <= u_g
            C = np.vstack([C, f.outputs[4].reshape(nu, -1).T])
            lo, up = np.concatenate([lo, np.full(self.n_g, -np.inf)]), np.concatenate([up, f.outputs[5]])
        # unscaled: dividing the cost by its size (1e6 here) made proxsuite call a QP with a
        # bound active at the start (d3 on its stop) primal infeasible
        u, status = self.solver(Hc, gc, None, None, self._lu, self._uu, C, lo, up)
        if u is None or not np.all(np.isfinite(u)):
            raise self._failure(k, status, self.lbw, self.ubw, self._worst_node(C[: len(mb)], mb))
        u = np.clip(u, self._lu, self._uu)  # proxsuite meets the box to eps_abs: the torques exactly
        z = self._z.copy()
        z[self._Ui] = u
        z[self._Xi] = M @ u + m
        return z

    def _solve_qp(self, Hq, g, A, b, lb, ub, w, k):
        b = np.asarray(b).ravel()
        nd = b.size - self.n_g  # the dynamics rows (=), then the force barrier's (<=)
        lba = np.concatenate([b[:nd], np.full(self.n_g, -np.inf)])
        sol = self.solver(h=Hq, g=g, a=A, lba=lba, uba=b, lbx=lb, ubx=ub, x0=w)
        z = np.asarray(sol["x"]).ravel()
        stats = self.solver.stats()
        ok = stats.get("success", False)
        if ok:  # some plugins report success loosely: check the answer
            viol = max(np.max(lb - z, initial=0), np.max(z - ub, initial=0))
            Az = np.asarray(A @ ca.DM(z)).ravel()
            defect = max(np.abs(Az[:nd] - b[:nd]).max(), np.max(Az[nd:] - b[nd:], initial=0.0))
            ok = viol <= 1e-6 * max(1.0, np.abs(ub[np.isfinite(ub)]).max(initial=1.0)) and defect <= 1e-6 * max(
                1.0, np.abs(z).max()
            )
        status = stats.get("return_status", "")
        if not ok or not np.all(np.isfinite(z)):
            raise self._failure(k, str(status), lb, ub)
        return z

    def _worst_node(self, C, mb) -> str | None:
        """Where the solver's last iterate breaks the state bounds most: 'node k (t + ...):
        joint j's position/velocity bound', or None."""
        x = getattr(getattr(self.solver, "qp", None), "results", None)
        u = None if x is None else np.asarray(x.x)
        if u is None or u.size != C.shape[1] or not np.all(np.isfinite(u)):
            return None
        X = C @ u + mb
        excess = np.maximum(self._lx - X, X - self._ux)
        if excess.max() <= 0:
            return None
        i = int(self._rows[int(np.argmax(excess))])
        node, j = divmod(i, 2 * self.n)
        what = "position" if j < self.n else "velocity"
        names = self.joint_names or [str(a) for a in range(self.n)]
        return f"node {node} (t + {node * self.shape.h * 1e3:.0f} ms): joint {names[j % self.n]}'s {what} bound"

    def _failure(self, k: int, status: str, lb, ub, where: str | None = None) -> SolverError:
        t = self.time_of(k) if self.time_of else float(k)
        name = "proxsuite" if self._path == "condensed" else self.resolver.solver
        why = f"the MPC's QP ({name}) has no solution at t = {t:.3f} s ({status})"
        if np.any(lb > ub + 1e-12):
            i = int(np.argmax(lb - ub))
            node = i // (3 * self.n)
            why += f": the bounds of node {node} cross"
        elif where:
            why += f": the torque bound cannot keep {where} over the horizon"
        else:
            why += ": the torque bound cannot keep the joints within their limits over the horizon"
        return SolverError("control", status or "failed", why)

    def _converged(self, x_hat, R, p, w, k):
        par = np.asarray(self.nlp_pack(x_hat, R, p)).ravel()
        N = self.memory
        lb, ub = self.lbw.copy(), self.ubw.copy()
        ng = self.nlp.size1_out("g")
        lbg = np.concatenate([np.zeros(ng - self.n_g), np.full(self.n_g, -np.inf)])  # = 0, then G <= 0
        sol = self.nlp(x0=w, p=par, lbx=lb, ubx=ub, lbg=lbg, ubg=0)
        stats = self.nlp.stats()
        if not stats.get("success", False):
            t = self.time_of(k) if self.time_of else float(k)
            raise SolverError(
                "control",
                str(stats.get("return_status")),
                f"the MPC's NLP ({self.resolver.nlp_solver}) did not converge at t = {t:.3f} s ({stats.get('return_status')})",
            )
        z = np.asarray(sol["x"]).ravel()
        assert z.size == N
        return z, int(stats.get("iter_count", 0))


def check_start(controller, q0: np.ndarray, dq0: np.ndarray) -> None:
    """An MPC's start must meet the bounds its nodes keep: one line naming the joint and the limit."""
    lim = controller.limits or controller.robot.limits
    names = controller.robot.joint_names
    for what, v, lo, hi in (("position", q0, lim.q_min, lim.q_max), ("velocity", dq0, -lim.dq_max, lim.dq_max)):
        bad = (v < lo) | (v > hi)
        if bad.any():
            j = int(np.argmax(bad))
            raise WorkbenchError(
                f"infeasible start for the MPC: joint {names[j]} starts at the {what} {v[j]:.4g} outside "
                f"[{lo[j]:.4g}, {hi[j]:.4g}] at t = 0",
                "control.q0_offset",
            )


def qp_solver(name: str, Hs: ca.Sparsity, As: ca.Sparsity, eps_abs: float):
    """A solver of the MPC's sparse QP: a CasADi conic plugin on the sparse patterns."""
    opts: dict = {"error_on_fail": False, "print_time": False}
    if name == "qrqp":
        opts |= {"print_iter": False, "print_header": False, "print_info": False}
    elif name == "osqp":
        opts |= {
            "osqp": {"eps_abs": eps_abs, "eps_rel": eps_abs, "verbose": False, "polish": True, "max_iter": 20000},
            "warm_start_primal": True,
        }
    elif name == "proxqp":
        opts |= {"proxqp": {"eps_abs": eps_abs, "eps_rel": 0.0, "max_iter": 1000}}
    elif name == "hpipm":
        opts |= {
            "hpipm": {
                "res_g_max": eps_abs,
                "res_b_max": eps_abs,
                "res_d_max": eps_abs,
                "res_m_max": eps_abs,
                "iter_max": 100,
                "mode": "robust",
            }
        }
    return ca.conic("mpc_qp", name, {"h": Hs, "a": As}, opts)


def nlp_solver(name: str, problem: dict, eps: float):
    if name == "ipopt":
        opts = {
            "print_time": False,
            "ipopt": {"print_level": 0, "tol": eps, "acceptable_tol": eps, "sb": "yes", "max_iter": 500},
        }
    else:
        opts = {"print_time": False, "fatrop": {"print_level": 0, "tol": eps}, "structure_detection": "auto"}
    return ca.nlpsol("mpc_nlp", name, problem, opts)


def build_step(
    resolver: TorqueMPC, ctx: ResolverContext, law, x: ca.SX, r: ca.SX, X, R, xc_law_next, state_of
) -> MPCStep:
    """The :class:`MPCStep` of ``resolver`` in a controller step: ``x``, ``r`` its symbols
    (layouts X, R: one reference row), ``xc_law_next`` the law's next state (SX of x, r),
    ``state_of(q, dq, row, p)`` the law's ControlState at a node."""
    n = ctx.n
    nc_law = X.sizes["xc"] - resolver.memory(n)
    shape = resolver.shape(ctx.dt)
    theta, values = parameters(resolver, law, ctx.model)
    planes = tuple(getattr(ctx.environment, "planes", ()) or ())
    model = node_model(resolver, law, ctx.model, nc_law, R, state_of, theta, planes, shape.h)
    data = ocp.rti_qp(model, shape)
    from ..compiled import compiled

    plugin = resolver.mode == "rti" and resolver.solver not in ("proxsuite", "riccati")
    data_c = compiled(data, bodies="O1") if plugin else data  # compiled only where it runs each step
    lbw, ubw, _ = node_bounds(ctx.limits, n, shape.H)
    # the first guess: every node at the measured state, u the clipped closed form
    xs = X.split(x)
    u0 = ca.fmin(
        ca.fmax(ctx.command.torque(), ca.DM(np.where(np.isfinite(lbw[2 * n : 3 * n]), lbw[2 * n : 3 * n], -1e20))),
        ca.DM(np.where(np.isfinite(ubw[2 * n : 3 * n]), ubw[2 * n : 3 * n], 1e20)),
    )
    node = ca.vertcat(xs["q"], xs["dq"], u0)
    w0 = ca.vertcat(ca.repmat(node, shape.H, 1), ca.vertcat(xs["q"], xs["dq"]))
    first = ca.Function("mpc_first_guess", [x, r], [w0])
    law_next = ca.Function("law_next", [x, r], [ca.densify(xc_law_next)])
    Hs, As = data.sparsity_out(0), data.sparsity_out(2)
    shift = sparse.csr_array(ocp.shift(n, shape.H, shape.m))  # dense, S @ z cost the UR5 0.2 ms a step
    step = MPCStep(resolver, n, nc_law, shape, data_c, law_next, first, lbw, ubw, shift)
    step.theta = values
    step.n_g = model.constraints * shape.H
    if resolver.mode == "converged":
        problem, pack = ocp.nlp(model, shape)
        step.nlp, step.nlp_pack = nlp_solver(resolver.nlp_solver, problem, 1e-10), pack
    elif resolver.solver in ("proxsuite", "riccati"):

        def make_condensed():  # condensed onto the inputs, dense, kept warm
            from ..ocp.qp import ProxsuiteSolver

            condensed = compiled(ocp.condensed_qp(model, shape), bodies="O1")
            Xi = ocp.layout(n, shape.H)[0].ravel()
            bounded = np.isfinite(lbw[Xi]) | np.isfinite(ubw[Xi])
            n_in = int(bounded[2 * n :].sum()) + step.n_g
            solver = ProxsuiteSolver(n * shape.H, 0, resolver.eps_abs, n_in=n_in)
            # proxsuite's default infeasibility threshold (1e-4) called a feasible MPC QP (d3 held on
            # its stop, cost ~1e6) primal infeasible after one iteration; at 1e-9 it solved it
            solver.qp.settings.eps_primal_inf = solver.qp.settings.eps_dual_inf = 1e-9
            return condensed, solver

        step.make_condensed = make_condensed
        if resolver.solver == "riccati" and not step.n_g:  # path constraints: the condensed QP alone
            from ..ocp.riccati import RiccatiQP

            step.riccati = RiccatiQP(model, shape, lbw, ubw)
            states = ocp.layout(n, shape.H)[0][1:]
            if np.isfinite(lbw[states]).any() or np.isfinite(ubw[states]).any():
                # its fallback built now, not in the step that first needs it (0.7 s of CasADi graph)
                step.condensed, step.solver = make_condensed()
        else:
            step.condensed, step.solver = make_condensed()
    else:
        step.solver = qp_solver(resolver.solver, Hs, As, resolver.eps_abs)
    step.joint_names = list(getattr(ctx.model, "joint_names", []) or [])
    return step
