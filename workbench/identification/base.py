r"""Base parameters: the combinations of pi that torques can tell apart.

The regressor Y (n x p) of ``tau = Y(q, dq, ddq) pi`` has dependent columns (a parameter
that never moves a joint, two masses that always move together). Stacked over random
states, ``W`` has rank r <= p. QR with column pivoting gives r; independent columns are
then taken greedily in ``pi`` order, so that each base parameter is named after the first
parameter of its group, and the dependent columns follow as ``W_2 = W_1 K``:

.. math::
    W \pi = W_1 (\pi_1 + K \pi_2) = W_1 \beta, \qquad \beta = T \pi,

with ``T`` (r x p) the map from pi to the base parameters beta. Parameters whose columns
are zero (not moving any joint) belong to no base parameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..batch import FieldsOnly
from ..robots import Robot


@dataclass(frozen=True)
class BaseParameters(FieldsOnly):
    """``T`` (r, p): beta = T pi; ``columns`` (r,): the pi index naming each base parameter;
    ``names`` (r,): a readable combination each; ``unidentifiable``: names of the pi entries
    that enter no base parameter."""

    T: np.ndarray
    columns: tuple[int, ...]
    names: tuple[str, ...]
    unidentifiable: tuple[str, ...]

    @property
    def rank(self) -> int:
        return len(self.columns)

    def of(self, pi: np.ndarray) -> np.ndarray:
        """beta (r,) of a parameter vector pi (p,)."""
        return self.T @ np.asarray(pi, dtype=float)

    def regressor(self, Y: np.ndarray) -> np.ndarray:
        """The base regressor W_1 (..., r): the columns of Y that name the base parameters."""
        return Y[..., list(self.columns)]

    def stacked(
        self, robot: Robot, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, compiled: bool | None = None
    ) -> np.ndarray:
        """The base regressor stacked over samples (N n, r), from one mapped CasADi Function
        of the base columns alone (half the operations of the full regressor, and no copy
        of its other columns); ``compiled``: that Function as compiled C
        (:mod:`workbench.compiled`); None: compiled where it pays (a compiler, and the
        library cached or cheaper to build than the samples are to interpret)."""
        import casadi as ca

        cache = self.__dict__.setdefault("_function", {})
        source = ("source", robot.name)
        if source not in cache:
            x = [ca.SX.sym(name, robot.n) for name in ("q", "dq", "ddq")]
            Y = robot.fn.regressor(*x)[:, list(self.columns)]
            cache[source] = ca.Function("base_regressor", x, [ca.densify(ca.cse(Y))])
        if compiled is None:
            from ..ocp.stepping import worth_compiling

            compiled = worth_compiling(cache[source], len(np.atleast_2d(q)), loop=False)
        key = (robot.name, compiled)
        if key not in cache:
            from ..batch import BatchFunction

            f = cache[source]
            if compiled:
                from ..compiled import compiled as compile_function

                f = compile_function(f)
            cache[key] = BatchFunction(f)
        W = cache[key](np.atleast_2d(q), np.atleast_2d(dq), np.atleast_2d(ddq), batch=True)
        return W.reshape(-1, self.rank)

    def pi_from(self, beta: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """The pi closest to ``prior`` whose base parameters are ``beta``: the entries torques
        cannot tell apart keep the prior's split."""
        pinv = self.__dict__.get("_pinv")
        if pinv is None:  # once: an SVD per call is most of a small fit's time
            pinv = self.__dict__["_pinv"] = np.linalg.pinv(self.T)
        return prior + pinv @ (np.asarray(beta) - self.T @ prior)


def combination(row: np.ndarray, names: tuple[str, ...], tol: float = 1e-9) -> str:
    """``"m_l3 + m_l4 + 0.25 I_m3"``: the nonzero coefficients of a row of T with names."""
    terms = []
    for coef, name in zip(row, names, strict=True):
        if abs(coef) <= tol * max(1.0, np.abs(row).max()):
            continue
        c = f"{abs(coef):.6g}"
        label = f"({name})" if any(op in name for op in "+-") else name
        text = name if c == "1" else f"{c} {label}"
        terms.append(("- " if coef < 0 else "+ ") + text)
    joined = " ".join(terms)
    return joined[2:] if joined.startswith("+ ") else "-" + joined[1:]


def base_parameters(robot: Robot, samples: int = 200, seed: int = 0, tol: float = 1e-8) -> BaseParameters:
    """The base parameters of ``robot`` from its regressor at ``samples`` random states."""
    from scipy.linalg import qr

    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    q = lo + (hi - lo) * rng.random((samples, robot.n))
    dq, ddq = rng.normal(size=(2, samples, robot.n))
    W = robot.regressor(q, dq, ddq).reshape(-1, robot.pi.size)
    scale = np.linalg.norm(W, axis=0)
    R = qr(W, mode="r", pivoting=True)[0]
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > tol * d[0]))
    chosen: list[int] = []
    for j in range(W.shape[1]):  # greedy in pi order: a column joins if it raises the rank
        if scale[j] <= tol * scale.max():
            continue
        trial = chosen + [j]
        if np.linalg.matrix_rank(W[:, trial], tol=tol * d[0]) == len(trial):
            chosen = trial
        if len(chosen) == rank:
            break
    W1 = W[:, chosen]
    K = np.linalg.lstsq(W1, W, rcond=None)[0]  # W = W1 K exactly (r x p), K[:, chosen] = I
    K[np.abs(K) < 1e-10 * max(1.0, np.abs(K).max())] = 0.0
    names = tuple(combination(row, robot.pi_names) for row in K)
    unidentifiable = tuple(robot.pi_names[j] for j in range(W.shape[1]) if not np.any(K[:, j]))
    return BaseParameters(T=K, columns=tuple(chosen), names=names, unidentifiable=unidentifiable)


def column_scale(W: np.ndarray, beta_prior: np.ndarray) -> np.ndarray:
    """(r,) scales that put each base regressor column in units of the torque its parameter
    makes: the prior's |beta|, and for parameters the prior sets to zero (a first moment of
    a symmetric link) the scale that gives their column the median torque of the others."""
    norms = np.linalg.norm(W, axis=0)
    s = np.abs(np.asarray(beta_prior, dtype=float))
    known = s > 1e-9 * max(s.max(), 1e-300)
    if known.all():
        return s
    typical = np.median(norms[known] * s[known]) if known.any() else 1.0
    s[~known] = typical / np.where(norms[~known] > 0, norms[~known], 1.0)
    return s
