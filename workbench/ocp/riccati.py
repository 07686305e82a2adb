r"""The MPC's Gauss-Newton QP solved in its structure: a Riccati recursion over the nodes, the
input bounds by a primal-dual active set.

The QP is :func:`~workbench.ocp.mpc.rti_qp`'s, in the step ``(dx_k, du_k)`` from the guess
``w_bar``: :math:`\min \tfrac12 \sum_k |\rho_k + J_{x,k} dx_k + J_{u,k} du_k|^2 + \tfrac12
|\rho_H + J_{x,H} dx_H|^2` under ``dx_0 = x_hat - x_bar_0``, ``dx_{k+1} = A_k dx_k + B_k
du_k + c_k`` (``c_k = F_k - x_bar_{k+1}``, the defect) and the bounds on w. Without
inequalities it is one backward Riccati sweep (``P_k``, ``p_k``, the gains ``K_k``, ``k_k``)
and one forward rollout: O(H n^3), where condensing onto the inputs is O(H^2) to build and
O((nH)^3) to factor (the UR5 at H = 40: 2.2 ms of condensing and 1.2-1.9 ms of proxsuite on
240 dense variables, against 0.25 ms of sweep; the nodes cost 0.3-0.4 ms either way).

Inputs held at a bound are eliminated inside the same code: a mask ``d_k`` (1 free, 0 held)
and the held steps ``v_k`` enter as inputs, ``du_k = D_k du_f + (I - D_k) v_k``, so one
compiled Function serves every active set. :class:`RiccatiQP` iterates the active set of the
input bounds (a primal-dual active-set method: a free input past its bound is held at it, a
held input whose multiplier has the wrong sign is freed) until it repeats; the solution is
then the QP's (KKT: primal feasible, multipliers of the right sign). State bounds and path
constraints are not handled: where the solution breaks a state bound, or the active set does
not settle, the caller solves the QP another way (the status says why).

The two Functions: ``data(x_hat, R, p, w_bar)`` evaluates the nodes (one mapped call) and
``solve(data..., D, V)`` runs the recursion (two ``mapaccum`` of one-node SX Functions, so
its code does not grow with H); they share buffers, so an active-set iteration does not
evaluate the nodes again.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import mpc as ocp


def _cholesky_solve(M: ca.SX, rhs: ca.SX) -> ca.SX:
    """``M^{-1} rhs`` for a dense symmetric positive definite SX ``M`` (Cholesky, unrolled)."""
    n = M.shape[0]
    L = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(M[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0)))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    cols = []
    for c in range(rhs.shape[1]):
        y = [ca.SX(0)] * n
        for i in range(n):
            y[i] = (rhs[i, c] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
        x = [ca.SX(0)] * n
        for i in reversed(range(n)):
            x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def stage_functions(nx: int, nu: int) -> tuple[ca.Function, ca.Function]:
    """(backward, forward) of one node, SX. ``backward(P, p, A, B, c, Q, S, R, q, r, d, v) ->
    (P_k, p_k, K, k)``: the cost-to-go ``1/2 x'Px + p'x`` of node k+1 to node k's (the node's
    cost ``1/2 [x; u]' [Q S; S' R] [x; u] + q'x + r'u``), with ``du = K dx + k`` on the free
    inputs; ``forward(dx, K, k, P', p', A, B, c, Q, S, R, q, r, d, v) -> (dx_next, du,
    grad)``, grad the Lagrangian's gradient in du (0 on the free inputs, the held inputs'
    multipliers)."""
    P, pv = ca.SX.sym("P", nx, nx), ca.SX.sym("p", nx)
    A, B, c = ca.SX.sym("A", nx, nx), ca.SX.sym("B", nx, nu), ca.SX.sym("c", nx)
    Q, S, R = ca.SX.sym("Q", nx, nx), ca.SX.sym("S", nx, nu), ca.SX.sym("R", nu, nu)
    q, r = ca.SX.sym("q", nx), ca.SX.sym("r", nu)
    d, v = ca.SX.sym("d", nu), ca.SX.sym("v", nu)
    e = (1 - d) * v  # the held inputs' steps
    D = ca.diag(d)
    qt = q + S @ e
    Bt, ct = B @ D, c + B @ e
    Rt = D @ R @ D + ca.diag(1 - d)  # the held rows: du_f = 0 there
    St, rt = S @ D, d * (r + R @ e)
    PA, PB, Pc = P @ A, P @ Bt, P @ ct + pv
    Huu, Hux, hu = Rt + Bt.T @ PB, St.T + Bt.T @ PA, rt + Bt.T @ Pc
    sol = -_cholesky_solve(Huu, ca.horzcat(Hux, hu))
    K, k = sol[:, :nx], sol[:, nx]
    Pk = Q + A.T @ PA + Hux.T @ K
    pk = qt + A.T @ Pc + Hux.T @ k
    stage = [A, B, c, Q, S, R, q, r, d, v]
    backward = ca.Function("riccati_backward", [P, pv, *stage], [0.5 * (Pk + Pk.T), pk, K, k], {"cse": True})
    dx, Pn, pn = ca.SX.sym("dx", nx), ca.SX.sym("Pn", nx, nx), ca.SX.sym("pn", nx)
    Kf, kf = ca.SX.sym("K", nu, nx), ca.SX.sym("k", nu)
    du = d * (Kf @ dx + kf) + e
    dx_next = A @ dx + B @ du + c
    grad = R @ du + S.T @ dx + r + B.T @ (Pn @ dx_next + pn)
    forward = ca.Function("riccati_forward", [dx, Kf, kf, Pn, pn, *stage], [dx_next, du, grad], {"cse": True})
    return backward, forward


DATA = ("dx0", "c", "A", "B", "Q", "S", "R_uu", "q", "r", "QT", "qT")


def functions(model: ocp.NodeModel, shape: ocp.Shape) -> tuple[ca.Function, ca.Function]:
    """``data(x_hat, R, p, w_bar) -> (dx0, c, A, B, Q, S, R_uu, q, r, QT, qT)`` (the nodes'
    blocks side by side, dense; the Gauss-Newton blocks built in each node's SX) and
    ``solve(dx0, ..., qT, D, V) -> (dX, dU, G)`` (nx x H+1, n x H, n x H: the states' and
    inputs' steps and the gradient in du; D, V: n x H masks and held steps)."""
    n, H = model.n, shape.H
    nx = 2 * n
    x_hat, R, p, w, Xs, Us, (F, Fx, Fu, Q, S, Rr, q, r), (rT, rTx) = ocp._node_graph(model, shape, blocks=True)
    outs = [x_hat - Xs[:, 0], F - Xs[:, 1:], Fx, Fu, Q, S, Rr, q, r, rTx.T @ rTx, rTx.T @ rT]
    data = ca.Function(
        "mpc_riccati_data", [x_hat, R, p, w], [ca.densify(o) for o in outs], ["x_hat", "R", "p", "w_bar"], list(DATA)
    )
    backward, forward = stage_functions(nx, n)
    widths = {"c": 1, "A": nx, "B": n, "Q": nx, "S": n, "R": n, "q": 1, "r": 1}
    rows = {"c": nx, "A": nx, "B": nx, "Q": nx, "S": nx, "R": n, "q": nx, "r": n}
    sym = {"dx0": ca.MX.sym("dx0", nx)}
    sym |= {key: ca.MX.sym(key, rows[key], widths[key] * H) for key in widths}
    sym |= {"QT": ca.MX.sym("QT", nx, nx), "qT": ca.MX.sym("qT", nx)}
    Dm, Vm = ca.MX.sym("D", n, H), ca.MX.sym("V", n, H)

    def blocks(M, width):
        return [M[:, k * width : (k + 1) * width] for k in range(H)]

    keys = ("A", "B", "c", "Q", "S", "R", "q", "r")  # the stage Functions' order
    stage = [sym[key] for key in keys] + [Dm, Vm]
    reverse = [ca.horzcat(*blocks(M, M.shape[1] // H)[::-1]) for M in stage]
    PH, pH = sym["QT"], sym["qT"]
    Ps, ps, Ks, ks = backward.mapaccum("riccati_backward_sweep", H, 2)(PH, pH, *reverse)  # node H-1 first
    # node k's gains sit at H-1-k; the cost-to-go of node k+1: P_{k+1} at H-2-k, P_H last
    Pb, pb, Kb, kb = blocks(Ps, nx), blocks(ps, 1), blocks(Ks, nx), blocks(ks, 1)
    P_next = ca.horzcat(*[Pb[H - 2 - k] for k in range(H - 1)], PH)
    p_next = ca.horzcat(*[pb[H - 2 - k] for k in range(H - 1)], pH)
    K, k_ff = ca.horzcat(*Kb[::-1]), ca.horzcat(*kb[::-1])
    sweep = forward.mapaccum("riccati_forward_sweep", H)
    dX, dU, G = sweep(sym["dx0"], K, k_ff, P_next, p_next, *stage)
    solve = ca.Function(
        "mpc_riccati_solve",
        [*sym.values(), Dm, Vm],
        [ca.horzcat(sym["dx0"], dX), dU, G],
        [*DATA, "D", "V"],
        ["dX", "dU", "G"],
    )
    return data, solve


class RiccatiQP:
    """The RTI QP at a guess, solved by :func:`functions` (compiled, buffers bound once) with
    the input bounds ``lbw``/``ubw`` (on w's inputs) by a primal-dual active set; ``max_sets``
    active sets at most. ``__call__(x_hat, R, p, w) -> (z, status)``: z the new w, or None
    with the reason ("state bound", "active set did not settle", "not finite")."""

    def __init__(
        self,
        model: ocp.NodeModel,
        shape: ocp.Shape,
        lbw: np.ndarray,
        ubw: np.ndarray,
        max_sets: int = 25,
        compile: bool = True,
    ) -> None:
        from ..batch import PinnedFunction
        from ..compiled import compiled

        data, solve = functions(model, shape)
        if compile:
            data, solve = compiled(data, bodies="O1"), compiled(solve)
        self.data = PinnedFunction(data)
        self.solve = PinnedFunction(solve, shared=dict(enumerate(self.data.outputs)))
        n, H = model.n, shape.H
        self.n, self.H, self.max_sets = n, H, max_sets
        Xi, Ui = ocp.layout(n, H)
        self.Xi, self.Ui = Xi.ravel(), Ui.ravel()  # node by node: CasADi's column-major (n x H) data
        self.lu, self.uu = lbw[self.Ui], ubw[self.Ui]
        xl, xu = lbw[self.Xi].copy(), ubw[self.Xi].copy()
        xl[: 2 * n] = -np.inf  # x_0 is the measurement
        xu[: 2 * n] = np.inf
        self.lx, self.ux = xl, xu
        finite = np.where(np.isfinite(xl), np.abs(xl), 0.0), np.where(np.isfinite(xu), np.abs(xu), 0.0)
        self.xtol = 1e-6 * np.maximum(1.0, np.maximum(*finite))  # a state this near its bound counts as held there
        self.xslack = 1e-3 * self.xtol  # how far past its bound an answer's state may be
        bound = np.where(np.isfinite(self.uu), np.abs(self.uu), 0.0)
        self.tol = 1e-9 * np.maximum(1.0, np.maximum(bound, np.where(np.isfinite(self.lu), np.abs(self.lu), 0.0)))
        self.sets = 0  # the active sets the last call tried

    def __call__(self, x_hat: np.ndarray, R: np.ndarray, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray | None, str]:
        f, s = self.data, self.solve
        for buf, v in zip(f.inputs, (x_hat, R.T.ravel(order="C"), p, w), strict=True):
            buf[:] = v
        f()
        u_bar = w[self.Ui]
        lo, up = self.lu - u_bar, self.uu - u_bar  # the steps' bounds
        held_up = u_bar >= self.uu - self.tol  # the active set of the guess (the last solution's, shifted)
        held_lo = ~held_up & (u_bar <= self.lu + self.tol)
        D, V = s.inputs[len(DATA)], s.inputs[len(DATA) + 1]
        for sets in range(1, self.max_sets + 1):
            self.sets = sets
            D[:] = ~(held_up | held_lo)
            V[:] = np.where(held_up, up, np.where(held_lo, lo, 0.0))
            s()
            du, grad = s.outputs[1], s.outputs[2]
            if not np.all(np.isfinite(du)):
                return None, "not finite"
            free = ~(held_up | held_lo)
            new_up = (free & (du > up + self.tol)) | (held_up & (grad <= 0))  # held at the upper bound: grad <= 0
            new_lo = (free & (du < lo - self.tol)) | (held_lo & (grad >= 0))
            if np.array_equal(new_up, held_up) and np.array_equal(new_lo, held_lo):
                break
            held_up, held_lo = new_up, new_lo
        else:
            return None, "active set did not settle"
        z = np.empty_like(w)
        z[self.Xi] = w[self.Xi] + s.outputs[0]
        z[self.Ui] = np.clip(u_bar + du, self.lu, self.uu)
        X = z[self.Xi]
        if np.any(X < self.lx - self.xslack) or np.any(X > self.ux + self.xslack):
            return z, "state bound"
        return z, "optimal"
