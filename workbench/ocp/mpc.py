r"""The MPC transcription: multiple shooting over H nodes, its Gauss-Newton QP and its NLP.

The decision is interleaved by node, ``w = [x_0, u_0, x_1, u_1, ..., x_{H-1}, u_{H-1}, x_H]``
with ``x_k = (q_k, dq_k)`` (2n) and ``u_k`` (n) held over the node interval h. A
:class:`NodeModel` gives, at one node, the next state ``F(x_k, u_k)`` (the integrator over
h) and the residual vector ``rho_k(x_k, u_k)`` whose half squared norm is the node's cost,
and at the last node the terminal residual ``rho_H(x_H)``, and optionally path constraints
``G(x_k, u_k) <= 0`` (the contact-force barrier); all may read the node's row of reference
and held parameters p. The OCP is

.. math::
    \min_w \tfrac12 \sum_k |\rho_k(x_k, u_k)|^2 + \tfrac12 |\rho_H(x_H)|^2 \quad
    \text{s.t.} \quad x_0 = \hat x, \quad x_{k+1} = F(x_k, u_k), \quad G(x_k, u_k) \le 0,
    \quad lb \le w \le ub.

:func:`rti_qp` linearizes it at a guess ``w_bar`` (Gauss-Newton: Hessian ``J^T J`` of the
residuals, dynamics linearized), in the absolute decision w, with sparse H (block diagonal)
and A (the dynamics rows): one QP of the real-time iteration. The node Functions are built
once (SX) and mapped over the nodes, so the QP data Function grows with H only by the
assembly, and compiles to C in seconds. :func:`nlp` is the same OCP for an NLP solver
(the converged mode). :func:`shift` is the linear map that moves a solution one control
period on (a fraction ``1/m`` of a node interval of m periods), the next step's guess.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

INTEGRATORS = ("euler", "rk4")  # semi-implicit Euler, classical Runge-Kutta over the node interval


@dataclass(frozen=True)
class NodeModel:
    """What the OCP needs of the model at one node: ``n`` joints, ``rows`` the size of a
    reference row, ``params`` the size of the held parameters p; ``acceleration(q, dq, u,
    row, p)`` the model's ddq (SX), ``residual(q, dq, u, ddq, row, p)`` the node's residual
    (SX vector) and ``terminal(q, dq, row, p)`` the terminal one; ``constraint(q, dq, u, ddq,
    row, p)`` the path constraints G <= 0 of nodes 0..H-1 (``constraints`` rows; None: none)."""

    n: int
    rows: int
    params: int
    acceleration: Callable
    residual: Callable
    terminal: Callable
    constraint: Callable | None = None
    constraints: int = 0


@dataclass(frozen=True)
class Shape:
    """``H`` nodes of interval ``h`` [s], ``m`` control periods each, ``integrator``."""

    H: int
    h: float
    m: int
    integrator: str = "rk4"

    def window(self) -> int:
        """The reference rows the OCP reads: one each period up to the last node."""
        return self.H * self.m + 1


def node_functions(model: NodeModel, shape: Shape) -> tuple[ca.Function, ca.Function]:
    """(node, terminal): ``node(x, u, row, p) -> (F, F_x, F_u, rho, rho_x, rho_u[, G, G_x,
    G_u])`` (G: the path constraints, where the model has some) and ``terminal(x, row, p) ->
    (rho, rho_x)``, SX Functions of one node."""
    n, h = model.n, shape.h
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    row, p = ca.SX.sym("row", model.rows), ca.SX.sym("p", model.params)

    def f(s):
        return ca.vertcat(s[n:], model.acceleration(s[:n], s[n:], u, row, p))

    ddq = model.acceleration(x[:n], x[n:], u, row, p)
    if shape.integrator == "euler":  # semi-implicit: the new velocity moves the position
        dq_next = x[n:] + h * ddq
        F = ca.vertcat(x[:n] + h * dq_next, dq_next)
    else:
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        F = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rho = model.residual(x[:n], x[n:], u, ddq, row, p)
    outs = [F, ca.jacobian(F, x), ca.jacobian(F, u), rho, ca.jacobian(rho, x), ca.jacobian(rho, u)]
    names = ["F", "F_x", "F_u", "rho", "rho_x", "rho_u"]
    if model.constraints:
        G = model.constraint(x[:n], x[n:], u, ddq, row, p)
        outs += [ca.densify(G), ca.jacobian(G, x), ca.jacobian(G, u)]
        names += ["G", "G_x", "G_u"]
    node = ca.Function(
        "mpc_node",
        [x, u, row, p],
        outs,
        ["x", "u", "row", "p"],
        names,
        {"cse": True},  # the law's command is built at x by the integrator and the residual both
    )
    rho_H = model.terminal(x[:n], x[n:], row, p)
    terminal = ca.Function(
        "mpc_terminal", [x, row, p], [rho_H, ca.jacobian(rho_H, x)], ["x", "row", "p"], ["rho", "rho_x"]
    )
    return node, terminal


def layout(n: int, H: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices into w of the states (H+1, 2n) and inputs (H, n)."""
    b = 3 * n
    X = np.array([[k * b + i for i in range(2 * n)] for k in range(H + 1)])
    U = np.array([[k * b + 2 * n + i for i in range(n)] for k in range(H)])
    return X, U


def size(n: int, H: int) -> int:
    return (H + 1) * 2 * n + H * n


def _node_rows(R: ca.MX, shape: Shape) -> tuple[ca.MX, ca.MX]:
    """The reference rows of the nodes 0..H-1 (columns) and of node H, from the window R
    (rows x W, one column a period)."""
    cols = [k * shape.m for k in range(shape.H)]
    return ca.horzcat(*[R[:, c] for c in cols]), R[:, shape.H * shape.m]


def gauss_newton(node: ca.Function) -> ca.Function:
    """The node Function with its residual replaced by the Gauss-Newton blocks of its half
    squared norm: ``(x, u, row, p) -> (F, F_x, F_u, Q, S, R, q, r)`` with ``Q = rho_x' rho_x``,
    ``S = rho_x' rho_u``, ``R = rho_u' rho_u``, ``q = rho_x' rho``, ``r = rho_u' rho`` (SX: the
    products skip the residual's structural zeros)."""
    args = [ca.SX.sym(node.name_in(i), node.sparsity_in(i)) for i in range(4)]
    F, Fx, Fu, rho, rx, ru = node(*args)[:6]
    outs = [F, Fx, Fu, rx.T @ rx, rx.T @ ru, ru.T @ ru, rx.T @ rho, ru.T @ rho]
    names = ["F", "F_x", "F_u", "Q", "S", "R", "q", "r"]
    return ca.Function("mpc_gn_node", args, [ca.densify(o) for o in outs], ["x", "u", "row", "p"], names, {"cse": True})


def _node_graph(model: NodeModel, shape: Shape, w_name: str = "w_bar", blocks: bool = False) -> tuple:
    """The symbols every transcription of the OCP takes (``x_hat``, the window ``R``, the
    parameters ``p``, the decision ``w``) with w's states and inputs as columns (``Xs``,
    ``Us``), and the node Functions evaluated on them, mapped once over the nodes: (x_hat,
    R, p, w, Xs, Us, (F, Fx, Fu, rho, rx, ru, *Gs), (rT, rTx)); with ``blocks`` the nodes'
    Gauss-Newton blocks (:func:`gauss_newton`) in place of (rho, rx, ru, *Gs)."""
    n, H = model.n, shape.H
    node, terminal = node_functions(model, shape)
    if blocks:
        node = gauss_newton(node)
    x_hat = ca.MX.sym("x_hat", 2 * n)
    R = ca.MX.sym("R", model.rows, shape.window())
    p = ca.MX.sym("p", model.params)
    w = ca.MX.sym(w_name, size(n, H))
    Xi, Ui = layout(n, H)
    Xs = ca.horzcat(*[w[Xi[k, 0] : Xi[k, -1] + 1] for k in range(H + 1)])
    Us = ca.horzcat(*[w[Ui[k, 0] : Ui[k, -1] + 1] for k in range(H)])
    rows, row_H = _node_rows(R, shape)
    nodes = node.map(H)(Xs[:, :H], Us, rows, ca.repmat(p, 1, H))
    return x_hat, R, p, w, Xs, Us, nodes, terminal(Xs[:, H], row_H, p)


def rti_qp(model: NodeModel, shape: Shape) -> ca.Function:
    """``(x_hat, R, p, w_bar) -> (H, g, A, b, lbw, ubw)``: the Gauss-Newton QP at ``w_bar``
    (R: the reference window, one row a period, rows x W; bounds without the limits, which
    the caller intersects, except ``x_0 = x_hat``). H (sparse, block diagonal) and A
    (sparse: ``F_x dx_k + F_u du_k - dx_{k+1}``) in the absolute w; ``A w = b`` on the first
    2nH rows (the dynamics), ``A w <= b`` on the path constraints' rows after them."""
    n, H = model.n, shape.H
    N = size(n, H)
    x_hat, R, p, w, Xs, Us, (F, Fx, Fu, rho, rx, ru, *Gs), (rT, rTx) = _node_graph(model, shape)
    blocks, grads, a_rows, b_rows = [], [], [], []
    for k in range(H):
        Jk = ca.horzcat(rx[:, k * 2 * n : (k + 1) * 2 * n], ru[:, k * n : (k + 1) * n])  # (nr, 3n)
        wk = ca.vertcat(Xs[:, k], Us[:, k])
        rk = rho[:, k]
        blocks.append(Jk.T @ Jk)
        grads.append(Jk.T @ (rk - Jk @ wk))
        Ak = ca.horzcat(Fx[:, k * 2 * n : (k + 1) * 2 * n], Fu[:, k * n : (k + 1) * n])
        a_rows.append(Ak)
        b_rows.append(Ak @ wk - F[:, k])
    blocks.append(rTx.T @ rTx)
    grads.append(rTx.T @ (rT - rTx @ Xs[:, H]))
    Hq = ca.diagcat(*blocks)
    g = ca.vertcat(*grads)
    # dynamics rows: [A_k, -I] over [x_k, u_k, x_{k+1}]; block rows shifted by 3n a node
    rows_A = []
    for k in range(H):
        left = ca.MX(2 * n, k * 3 * n)
        right = ca.MX(2 * n, N - (k + 1) * 3 * n - 2 * n)
        rows_A.append(ca.horzcat(left, a_rows[k], -ca.MX.eye(2 * n), right))
    if Gs:  # G + G_w (w_k - w_bar_k) <= 0
        G, Gx, Gu = Gs
        ng = model.constraints
        for k in range(H):
            Gk = ca.horzcat(Gx[:, k * 2 * n : (k + 1) * 2 * n], Gu[:, k * n : (k + 1) * n])
            wk = ca.vertcat(Xs[:, k], Us[:, k])
            rows_A.append(ca.horzcat(ca.MX(ng, k * 3 * n), Gk, ca.MX(ng, N - (k + 1) * 3 * n)))
            b_rows.append(Gk @ wk - G[:, k])
    A = ca.vertcat(*rows_A)
    b = ca.vertcat(*b_rows)  # A_k w_k - x_{k+1} = A_k w_bar_k - F_k
    lbw = ca.vertcat(x_hat, ca.MX(ca.DM.ones(N - 2 * n) * -ca.inf))
    ubw = ca.vertcat(x_hat, ca.MX(ca.DM.ones(N - 2 * n) * ca.inf))
    return ca.Function(
        "mpc_qp",
        [x_hat, R, p, w],
        [Hq, ca.densify(g), A, ca.densify(b), ca.densify(lbw), ca.densify(ubw)],
        ["x_hat", "R", "p", "w_bar"],
        ["H", "g", "A", "b", "lbw", "ubw"],
    )


def condensed_qp(model: NodeModel, shape: Shape) -> ca.Function:
    r"""``(x_hat, R, p, w_bar) -> (H_c, g_c, M, m[, C_g, u_g])``: the same Gauss-Newton QP as
    :func:`rti_qp`, condensed onto the inputs ``u = (u_0, ..., u_{H-1})`` (nH, dense): the
    linearized dynamics ``x_{k+1} = A_k x_k + B_k u_k + c_k`` from ``x_0 = x_hat`` eliminate
    the states, ``X = M u + m`` (X the states x_0..x_H stacked, 2n(H+1)), so the QP is
    ``min 1/2 u' H_c u + g_c' u`` under the input bounds, the state bounds as rows of M and
    the linearized path constraints ``C_g u <= u_g``.

    Built in O(H^2) blocks (not by forming M' H M): with the node's Gauss-Newton blocks
    ``Q_k, S_k, R_k, q_k, r_k`` (x'Qx/2 + x'Su + u'Ru/2 + q'x + r'u), ``V_H = Q_H``,
    ``V_k = Q_k + A_k' V_{k+1} A_k`` and ``l_k = Q_k s_k + q_k + A_k' l_{k+1}`` (s_k: the
    states at u = 0), the blocks for ``i < j`` are ``M_{j+1,i}' V_{j+1} B_j + M_{j,i}' S_j``,
    the diagonal ``B_j' V_{j+1} B_j + R_j``, and ``g_j = r_j + S_j' s_j + B_j' l_{j+1}``.
    """
    n, H = model.n, shape.H
    nx = 2 * n
    x_hat, R, p, w, Xs, Us, (F, Fx, Fu, rho, rx, ru, *Gs), (rT, rTx) = _node_graph(model, shape)
    A, B, c, Q, S, Rr, q, r = [], [], [], [], [], [], [], []
    for k in range(H):
        Ak, Bk = Fx[:, k * nx : (k + 1) * nx], Fu[:, k * n : (k + 1) * n]
        Jx, Ju = rx[:, k * nx : (k + 1) * nx], ru[:, k * n : (k + 1) * n]
        e = rho[:, k] - Jx @ Xs[:, k] - Ju @ Us[:, k]  # the residual's offset, affine in (x_k, u_k)
        A.append(Ak)
        B.append(Bk)
        c.append(F[:, k] - Ak @ Xs[:, k] - Bk @ Us[:, k])
        Q.append(Jx.T @ Jx)
        S.append(Jx.T @ Ju)
        Rr.append(Ju.T @ Ju)
        q.append(Jx.T @ e)
        r.append(Ju.T @ e)
    eT = rT - rTx @ Xs[:, H]
    Q.append(rTx.T @ rTx)
    q.append(rTx.T @ eT)
    # forward: s_k (the states at u = 0) and the block row M_k = [M_{k,0} ... M_{k,k-1}],
    # M_{k+1} = [A_k M_k, B_k]: one product a node (few, larger operations compile and run faster)
    s, Mrow = [x_hat], [ca.MX(nx, 0)]
    for k in range(H):
        s.append(A[k] @ s[k] + c[k])
        Mrow.append(ca.horzcat(A[k] @ Mrow[k], B[k]) if k else B[k])
    # backward: V_k, l_k
    V, lam = [None] * (H + 1), [None] * (H + 1)
    V[H], lam[H] = Q[H], Q[H] @ s[H] + q[H]
    for k in range(H - 1, 0, -1):
        V[k] = Q[k] + A[k].T @ V[k + 1] @ A[k]
        lam[k] = Q[k] @ s[k] + q[k] + A[k].T @ lam[k + 1]
    cols, diag, g = [], [], []
    for j in range(H):
        upper = Mrow[j + 1].T @ (V[j + 1] @ B[j])  # rows of u_0..u_j; the last block is B_j' V B_j
        if j:
            upper = upper + ca.vertcat(Mrow[j].T @ S[j], ca.MX(n, n))
        last = upper[j * n :, :] + Rr[j]
        upper = ca.vertcat(upper[: j * n, :], last) if j else last
        diag.append(last)
        cols.append(ca.vertcat(upper, ca.MX((H - j - 1) * n, n)))
        g.append(r[j] + S[j].T @ s[j] + B[j].T @ lam[j + 1])
    Hu = ca.horzcat(*cols)  # the upper triangle with the diagonal blocks
    Hc = Hu + Hu.T - ca.diagcat(*diag)
    M = ca.vertcat(*[ca.horzcat(Mrow[k], ca.MX(nx, (H - k) * n)) for k in range(H + 1)])
    outs = [ca.densify(Hc), ca.densify(ca.vertcat(*g)), ca.densify(M), ca.densify(ca.vertcat(*s))]
    names = ["H", "g", "M", "m"]
    if Gs:  # G + G_x (x_k - x_bar_k) + G_u (u_k - u_bar_k) <= 0 with x_k = M_k u + s_k
        G, Gx, Gu = Gs
        ng = model.constraints
        Cg, ug = [], []
        for k in range(H):
            Gxk, Guk = Gx[:, k * nx : (k + 1) * nx], Gu[:, k * n : (k + 1) * n]
            left = ca.horzcat(Gxk @ Mrow[k], Guk) if k else Guk  # x_0 = x_hat: G_u alone
            Cg.append(ca.horzcat(left, ca.MX(ng, (H - k - 1) * n)))
            ug.append(Gxk @ (Xs[:, k] - s[k]) + Guk @ Us[:, k] - G[:, k])
        outs += [ca.densify(ca.vertcat(*Cg)), ca.densify(ca.vertcat(*ug))]
        names += ["C_g", "u_g"]
    return ca.Function("mpc_condensed_qp", [x_hat, R, p, w], outs, ["x_hat", "R", "p", "w_bar"], names)


def nlp(model: NodeModel, shape: Shape) -> tuple[dict, ca.Function]:
    """The OCP as an nlpsol problem ``{x: w, p: [x_hat; R; p], f, g}`` (g: ``x_0 - x_hat``,
    the dynamics defects, all = 0, then the path constraints G <= 0) and the Function packing
    its parameter."""
    H = shape.H
    x_hat, R, p, w, Xs, Us, (F, _, _, rho, _, _, *Gs), (rT, _) = _node_graph(model, shape, "w")
    cost = 0.5 * ca.sumsqr(rho) + 0.5 * ca.sumsqr(rT)
    defects = [Xs[:, k + 1] - F[:, k] for k in range(H)]
    g = ca.vertcat(Xs[:, 0] - x_hat, *defects, *([ca.vec(Gs[0])] if Gs else []))
    par = ca.vertcat(x_hat, ca.vec(R), p)
    problem = {"x": w, "p": par, "f": cost, "g": g}
    pack = ca.Function("mpc_parameters", [x_hat, R, p], [par])
    return problem, pack


def shift(n: int, H: int, m: int) -> np.ndarray:
    """(N, N) map of a solution to the next period's guess: each node moved 1/m of a node
    interval on (linear interpolation; the last state and input held)."""
    N = size(n, H)
    S = np.zeros((N, N))
    Xi, Ui = layout(n, H)
    s = 1.0 / m
    for k in range(H + 1):
        nxt = min(k + 1, H)
        S[Xi[k], Xi[k]] += 1 - s
        S[Xi[k], Xi[nxt]] += s
    for k in range(H):
        nxt = min(k + 1, H - 1)
        S[Ui[k], Ui[k]] += 1 - s
        S[Ui[k], Ui[nxt]] += s
    return S


def cost_of(model: NodeModel, shape: Shape) -> ca.Function:
    """``(w, x_hat, R, p) -> J``: the OCP's cost at w (for checks and the bench)."""
    problem, pack = nlp(model, shape)
    x_hat = ca.MX.sym("x_hat", 2 * model.n)
    R = ca.MX.sym("R", model.rows, shape.window())
    p = ca.MX.sym("p", model.params)
    f = ca.Function("f", [problem["x"], problem["p"]], [problem["f"]])
    w = ca.MX.sym("w", size(model.n, shape.H))
    return ca.Function("mpc_cost", [w, x_hat, R, p], [f(w, pack(x_hat, R, p))])
