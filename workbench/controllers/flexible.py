r"""Flexible links: Euler-Bernoulli beams in the floating frame, coupled into the arm by one Lagrangian.

A flexible link is the body that joint j moves, bending as a clamped-free beam
(:class:`~workbench.robots.beam.Beam`: n cubic elements, E I, rho A, its length the
distance from joint j's frame to the next joint's) in one plane of the link's frame: the
plane the joint swings it in (``plane = "motion"``; the SCARA's links bend horizontally) or
the plane of the joint's axis (``"axis"``; the SCARA's links sag under gravity). With e the
unit vector along the link and d the bending direction (both in the link frame, e ⊥ d), a
point at x along the link sits at ``x e + w(x, t) d`` in the link frame, ``w = N(x) s``
(the beam's shape functions and nodal coordinates), truncated to the first m clamped-free
modes, ``s = Phi eta`` (mass-normalized). The link frame itself moves rigidly with the
joints (the floating frame), and the frames outboard of the link hang at its deflected tip,
``Trans(L e + w_L d) Rot(e × d, w'_L)``: the tip's deflection moves them and its slope
turns them.

The generalized coordinates are ``X = [q; eta]`` (all links' modal coordinates after the
joints) and the equations of motion come from one Lagrangian ``L = T - U`` in CasADi,

.. math::
    M(X) \ddot X + \frac{\partial^2 T}{\partial \dot X \partial X} \dot X
        - \frac{\partial T}{\partial X} + \frac{\partial U}{\partial X}
        = \begin{bmatrix} \tau \\ -2 \zeta \Omega \dot\eta \end{bmatrix},
    \qquad M = \frac{\partial^2 T}{\partial \dot X^2},

so the mass matrix, the Coriolis and centrifugal terms and gravity are one energy's
derivatives (and the energy ``T + U`` is conserved without damping and torques). T holds:

* every rigid body of the model (its ten standard parameters about its joint frame) moving
  with its frame, the rotors spinning at ``a^T omega_carrier + k_r dq``; a point mass that
  the model puts on a flexible link exactly at the next joint's origin (the SCARA's motors 2
  and 3 at the elbow and at link 2's end) rides the link's deflected tip;
* the beam's elastic part: the kinetic energy of the distributed mass rho A along the link,
  ``1/2 ∫ rho A |v(x)|^2 dx``, ``v = v_0 + omega × (x e + w d) + wdot d`` in the link frame,
  minus its rigid part (w = 0), which is the model's link body. In the modal coordinates,
  with ``alpha = Phi^T ∫ rho A N^T dx`` and ``beta = Phi^T ∫ rho A x N^T dx``,

  .. math::
      T_e = (v_0 \cdot (\omega \times d)) \alpha^T \eta
          + \tfrac12 \left(|\eta|^2 (|\omega|^2 - (\omega \cdot d)^2)
          - 2 \beta^T \eta (\omega \cdot e)(\omega \cdot d)\right)
          + (v_0 \cdot d) \alpha^T \dot\eta + (\omega \cdot (e \times d)) \beta^T \dot\eta
          + \tfrac12 |\dot\eta|^2

  (v_0, omega: the link frame's velocity and angular velocity in that frame). So at
  eta = 0 the joints' block of M and the bias are the rigid robot's exactly, and the
  rigid part is consistent with the beam when rho A L is the model's link mass (the
  SCARA's links are uniform rods: 24 and 16 kg/m).

U holds gravity on every body, the point masses and the beam's deflection
(``-(g · R d) alpha^T eta``), and the strain energy ``1/2 eta^T Omega^2 eta``. The damping
is modal: ``2 zeta omega_k`` on each mode (its clamped-free frequency omega_k).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..batch import FieldsOnly
from ..errors import WorkbenchError
from ..robots import Robot
from ..robots.beam import Beam, ModalBeam
from ..robots.chain import REVOLUTE, Chain, _axis_motion, ancestors
from .elastic import check_sampling

PLANES = ("motion", "axis")
SAMPLES = 4  # points of a flexible link's drawn shape per element


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def _hermite(xi: np.ndarray, h: float) -> np.ndarray:
    """(len(xi), 4) the cubic Hermite shape functions (w_a, w'_a, w_b, w'_b) at xi in [0, 1]."""
    return np.column_stack(
        [1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, h * (xi**3 - xi**2)]
    )


def moments(beam: Beam) -> tuple[np.ndarray, np.ndarray]:
    """(2n,) ``∫ rho A N dx`` and ``∫ rho A x N dx`` over the beam, the clamped node removed
    (three-point Gauss-Legendre on each element: exact for the quartic integrands)."""
    n, h = beam.elements, beam.h
    xg, wg = np.polynomial.legendre.leggauss(3)
    xi, wt = (xg + 1) / 2, wg / 2 * h
    N = _hermite(xi, h)
    a, b = np.zeros(2 * n + 2), np.zeros(2 * n + 2)
    for e in range(n):
        x = e * h + xi * h
        a[2 * e : 2 * e + 4] += beam.rhoA * (wt @ N)
        b[2 * e : 2 * e + 4] += beam.rhoA * ((wt * x) @ N)
    return a[2:], b[2:]


def tip_point(chain: Chain, j: int) -> np.ndarray:
    """(3,) where link j ends in its joint's frame: its child joint's origin (or the end
    effector's, on the last link)."""
    points = [jt.placement[:3, 3] for jt in chain.joints if jt.parent == j]
    if chain.ee_joint == j and (not points or np.linalg.norm(chain.ee_offset[:3, 3]) > 1e-12):
        points.append(chain.ee_offset[:3, 3])
    points = [np.asarray(p, dtype=float) for p in points]
    if len(points) > 1 and any(np.linalg.norm(p - points[0]) > 1e-12 for p in points):
        raise WorkbenchError(
            f"link {chain.joints[j].name} branches (its children sit at different points): a beam has one tip", "link"
        )
    return points[0] if points else np.zeros(3)


def tip_mass_columns(chain: Chain, j: int, t: np.ndarray) -> list[int]:
    """The columns of body j's parameter map that are a point mass at t (the next joint's
    origin): ``[1, t, |t|^2 I - t t^T]`` times a coefficient."""
    A = chain.body_params[j]
    I = t @ t * np.eye(3) - np.outer(t, t)
    pattern = np.array([1.0, *t, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])
    out = []
    for c in range(A.shape[1]):
        col = A[:, c]
        if col[0] != 0 and np.allclose(col, col[0] * pattern, rtol=1e-12, atol=1e-12 * abs(col[0])):
            out.append(c)
    return out


@dataclass(frozen=True)
class FlexibleLink:
    """One flexible link: the body of joint ``joint`` (0-based) as ``beam``, its first
    ``modes`` clamped-free modes with the damping ratio ``zeta``, bending in ``plane``."""

    joint: int
    beam: Beam
    modes: int
    zeta: float = 0.0
    plane: str = "motion"
    name: str = ""

    @property
    def modal(self) -> ModalBeam:
        return self.beam.modal(self.modes, self.zeta)


def flexible_link(
    robot: Robot, link: int | str, elements: int, modes: int, E: float, I: float, rho_A: float,
    damping_ratio: float = 0.0, plane: str = "motion",
) -> FlexibleLink:  # fmt: skip
    """The flexible link of ``robot`` moved by joint ``link`` (1-based, or the joint's name, or
    a URDF robot's link name), its length that of the link (to the next joint's origin, or
    the end effector's on the last link). Raises naming the key."""
    names = robot.joint_names
    links = list(robot.info.get("link_names", ()))
    if isinstance(link, str):
        if link in names:
            j = names.index(link)
        elif link in links:  # a URDF link by its own name
            j = links.index(link)
        else:
            known = ", ".join([*names, *(f"{k} (link)" for k in links if k)])
            raise WorkbenchError(f"expected a joint of {robot.name} or a link it moves ({known}), got {link!r}", "link")
    else:
        if not (isinstance(link, int | np.integer) and 1 <= link <= robot.n):
            raise WorkbenchError(
                f"expected a link between 1 and {robot.n} (the joint that moves it), got {link!r}", "link"
            )
        j = int(link) - 1
    for key, v in (("E", E), ("I", I)):
        if not (v > 0):
            raise WorkbenchError(f"expected a number > 0 (E I > 0: a link that resists bending), got {v}", key)
    if not (np.isfinite(rho_A) and rho_A > 0):
        raise WorkbenchError(f"expected a mass per length > 0 [kg/m], got {rho_A}", "rho_A")
    if plane not in PLANES:
        raise WorkbenchError(f"expected one of {', '.join(map(repr, PLANES))}, got {plane!r}", "plane")
    chain = robot.chain
    t = tip_point(chain, j)
    L = float(np.linalg.norm(t))
    if L < 1e-9:
        raise WorkbenchError(
            f"link {names[j]} has no length along which to bend (its next joint sits at its joint's origin)", "link"
        )
    jt = chain.joints[j]
    a, e = _unit(jt.axis), t / L
    if plane == "motion" and jt.kind != REVOLUTE:
        raise WorkbenchError(
            f"link {names[j]} slides (a prismatic joint): it has no plane of motion; use plane = 'axis'", "plane"
        )
    if np.linalg.norm(np.cross(a, e)) < 1e-9:
        raise WorkbenchError(f"link {names[j]} lies along its joint's axis: no bending plane is defined by it", "plane")
    if not (np.isfinite(damping_ratio) and damping_ratio >= 0):
        raise WorkbenchError(f"expected a damping ratio >= 0, got {damping_ratio}", "damping_ratio")
    beam = Beam(L, float(E) * float(I), float(rho_A), elements)
    beam.modal(modes, damping_ratio)  # checks modes against the beam's 2n degrees of freedom
    return FlexibleLink(j, beam, int(modes), float(damping_ratio), plane, names[j])


@dataclass(frozen=True)
class FlexibleArm(FieldsOnly):
    """A robot with flexible ``links`` (at most one per joint), its equations from one
    Lagrangian (module docstring). ``X = [q; eta]``, eta the links' modal coordinates in
    the order of ``links``. ``tip_sensor``: the controller reads each link's tip deflection
    w_L and its rate besides the joint encoders."""

    robot: Robot
    links: tuple[FlexibleLink, ...]
    tip_sensor: bool = False  # the controller reads each link's tip deflection and its rate

    def __post_init__(self) -> None:
        joints = [k.joint for k in self.links]
        if len(set(joints)) != len(joints):
            raise WorkbenchError("a link is flexible once (two tables name the same link)", "flexible_links")

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def m(self) -> int:
        """The modal coordinates of all links."""
        return sum(k.modes for k in self.links)

    @cached_property
    def _geometry(self) -> list[dict]:
        chain, out = self.robot.chain, []
        start = 0
        for k in self.links:
            jt = chain.joints[k.joint]
            t = tip_point(chain, k.joint)
            e, a = t / np.linalg.norm(t), _unit(jt.axis)
            d = _unit(np.cross(a, e)) if k.plane == "motion" else _unit(a - (a @ e) * e)
            modal = k.modal
            A, B = moments(k.beam)
            out.append(
                {
                    "t": t,
                    "e": e,
                    "d": d,
                    "n": np.cross(e, d),
                    "modal": modal,
                    "alpha": modal.shapes.T @ A,
                    "beta": modal.shapes.T @ B,
                    "tip_w": modal.shapes[-2],
                    "tip_slope": modal.shapes[-1],
                    "masses": tip_mass_columns(chain, k.joint, t),
                    "slice": slice(start, start + k.modes),
                }
            )
            start += k.modes
        return out

    def omega(self) -> np.ndarray:
        """(m,) the clamped-free frequencies [rad/s] of the kept modes, link by link."""
        return np.concatenate([g["modal"].omega for g in self._geometry])

    def damping(self) -> np.ndarray:
        """(m,) the modal damping ``2 zeta omega`` [1/s]."""
        return np.concatenate([2 * k.zeta * g["modal"].omega for k, g in zip(self.links, self._geometry, strict=True)])

    # the symbolic model ------------------------------------------------------------------------

    def _frames(self, q, eta, dq, deta):
        """World (R, p, omega) of every joint frame, of each flexible link's tip, and the end
        effector's pose; omega linear in (dq, deta)."""
        chain = self.robot.chain
        geo = {k.joint: g for k, g in zip(self.links, self._geometry, strict=True)}
        frames, omegas, tips = [], [], {}
        for i, jt in enumerate(chain.joints):
            p = jt.parent
            if p < 0:
                T, w = ca.SX.eye(4), ca.SX.zeros(3)
            elif p in tips:
                T, w = tips[p]
            else:
                T, w = frames[p], omegas[p]
            T = T @ ca.SX(jt.placement) if p not in tips else T @ ca.SX(_rotation_only(jt.placement))
            T = T @ _axis_motion(jt, q[i])
            if jt.kind == REVOLUTE:
                w = w + T[:3, :3] @ ca.SX(_unit(jt.axis)) * dq[i]
            frames.append(T)
            omegas.append(w)
            if i in geo:
                g = geo[i]
                s = g["slice"]
                wL, sL = ca.dot(ca.SX(g["tip_w"]), eta[s]), ca.dot(ca.SX(g["tip_slope"]), eta[s])
                dsL = ca.dot(ca.SX(g["tip_slope"]), deta[s])
                D = ca.SX.eye(4)
                D[:3, 3] = ca.SX(g["t"]) + wL * ca.SX(g["d"])
                D[:3, :3] = _rotation(g["n"], sL)
                Tt = T @ D
                tips[i] = (Tt, w + T[:3, :3] @ ca.SX(g["n"]) * dsL)
        ee = chain.ee_joint
        if ee in tips and np.linalg.norm(chain.ee_offset[:3, 3]) > 1e-12:  # at the link's tip
            return frames, omegas, tips, tips[ee][0] @ ca.SX(_rotation_only(chain.ee_offset))
        return frames, omegas, tips, frames[ee] @ ca.SX(chain.ee_offset)

    @cached_property
    def _symbols(self):
        n, m = self.n, self.m
        X, dX = ca.SX.sym("X", n + m), ca.SX.sym("dX", n + m)
        q, eta, dq, deta = X[:n], X[n:], dX[:n], dX[n:]
        chain, pi = self.robot.chain, ca.DM(self.robot.pi)
        frames, omegas, tips, T_ee = self._frames(q, eta, dq, deta)
        g0 = ca.SX(chain.gravity)
        geo = {k.joint: g for k, g in zip(self.links, self._geometry, strict=True)}
        T, U = ca.SX(0), ca.SX(0)
        for j in range(n):
            A = np.array(chain.body_params[j], dtype=float)
            if j in geo:
                cols = geo[j]["masses"]
                m_tip = float(A[0, cols] @ self.robot.pi[cols]) if cols else 0.0
                A[:, cols] = 0.0
                if m_tip:
                    Tt = tips[j][0]
                    v = ca.jtimes(Tt[:3, 3], X, dX)
                    T += 0.5 * m_tip * ca.dot(v, v)
                    U -= m_tip * ca.dot(g0, Tt[:3, 3])
            phi = ca.SX(ca.DM(A) @ pi)
            mass, h = phi[0], phi[1:4]
            Io = ca.vertcat(
                ca.horzcat(phi[4], phi[5], phi[7]),
                ca.horzcat(phi[5], phi[6], phi[8]),
                ca.horzcat(phi[7], phi[8], phi[9]),
            )
            R, p, w = frames[j][:3, :3], frames[j][:3, 3], omegas[j]
            v = ca.jtimes(p, X, dX)
            Rh = R @ h
            T += 0.5 * mass * ca.dot(v, v) + ca.dot(v, ca.cross(w, Rh)) + 0.5 * ca.dot(w, R @ Io @ R.T @ w)
            U -= mass * ca.dot(g0, p) + ca.dot(g0, Rh)
            if j in geo:  # the beam's elastic part, in the link frame
                gk = geo[j]
                e, d, nn = (ca.SX(gk[key]) for key in ("e", "d", "n"))
                s = gk["slice"]
                et, det = eta[s], deta[s]
                al, be = ca.SX(gk["alpha"]), ca.SX(gk["beta"])
                v0, wl = R.T @ v, R.T @ w
                ae, be_ = ca.dot(al, et), ca.dot(be, et)
                e2 = ca.dot(et, et)
                wd, we = ca.dot(wl, d), ca.dot(wl, e)
                T += ca.dot(v0, ca.cross(wl, d)) * ae
                T += 0.5 * (e2 * (ca.dot(wl, wl) - wd**2) - 2 * be_ * we * wd)
                T += ca.dot(v0, d) * ca.dot(al, det) + ca.dot(wl, nn) * ca.dot(be, det) + 0.5 * ca.dot(det, det)
                U -= ca.dot(g0, R @ d) * ae
                U += 0.5 * ca.dot(ca.SX(gk["modal"].omega ** 2), et**2)
        for rotor in chain.rotors:
            if rotor.inertia < 0:
                continue
            i, p = rotor.joint, chain.joints[rotor.joint].parent
            w_carrier = ca.SX.zeros(3) if p < 0 else (tips[p][1] if p in tips else omegas[p])
            axis = frames[i][:3, :3] @ ca.SX(_unit(chain.joints[i].axis))
            spin = ca.dot(axis, w_carrier) + rotor.kr * dq[i]
            T += 0.5 * float(self.robot.pi[rotor.inertia]) * spin**2
        return X, dX, T, U, T_ee, tips

    @cached_property
    def functions(self) -> dict[str, ca.Function]:
        """``mass`` X -> M; ``bias`` (X, dX) -> the left side without M ddX (Coriolis,
        centrifugal, gravity, strain, modal damping); ``forward`` (X, dX, tau) -> ddX
        (tau: the joints' generalized force); ``energy`` (X, dX) -> (T, U); ``fk`` X -> the
        end effector's pose (4, 4); ``tips`` X -> (w_L, w'_L) of each link (2 k,); ``ee_point`` X -> the end
        effector's position and its Jacobian (3, n + m)."""
        X, dX, T, U, T_ee, _ = self._symbols
        n, m = self.n, self.m
        M = ca.hessian(T, dX)[0]
        M = 0.5 * (M + M.T)
        bias = ca.jtimes(ca.gradient(T, dX), X, dX) - ca.gradient(T, X) + ca.gradient(U, X)
        bias = bias + ca.vertcat(ca.SX.zeros(n), ca.DM(self.damping()) * dX[n:])
        tau = ca.SX.sym("tau", n)
        ddX = ca.solve(M, ca.vertcat(tau, ca.SX.zeros(m)) - bias)
        tips = []
        for g in self._geometry:
            s = g["slice"]
            tips += [ca.dot(ca.SX(g["tip_w"]), X[n:][s]), ca.dot(ca.SX(g["tip_slope"]), X[n:][s])]

        def fun(name, ins, outs, i_names, o_names, **opts):
            return ca.Function(name, ins, [ca.densify(ca.cse(o)) for o in outs], i_names, o_names, opts)

        return {
            "mass": fun("flex_mass", [X], [M], ["X"], ["M"]),
            "bias": fun("flex_bias", [X, dX], [bias], ["X", "dX"], ["h"]),
            "forward": fun("flex_forward", [X, dX, tau], [ddX], ["X", "dX", "tau"], ["ddX"]),
            "energy": fun("flex_energy", [X, dX], [T, U], ["X", "dX"], ["T", "U"]),
            "fk": fun("flex_fk", [X], [T_ee], ["X"], ["T"]),
            "tips": fun("flex_tips", [X], [ca.vertcat(*tips)], ["X"], ["tips"]),
            "ee_point": fun("flex_ee_point", [X], [T_ee[:3, 3], ca.jacobian(T_ee[:3, 3], X)], ["X"], ["p", "J_p"]),
        }

    @cached_property
    def skeleton(self) -> ca.Function:
        """X -> (3, P) the robot as a polyline (base, each joint's origin before and after its
        motion, the end effector), each flexible link drawn through ``SAMPLES`` points of its
        deflected shape per element; and (P,) 1 where a point is a joint's origin after its motion."""
        X = ca.SX.sym("X", self.n + self.m)
        chain = self.robot.chain
        q, eta = X[: self.n], X[self.n :]
        frames, _, tips, T_ee = self._frames(q, eta, ca.SX.zeros(self.n), ca.SX.zeros(self.m))
        geo = {k.joint: (k, g) for k, g in zip(self.links, self._geometry, strict=True)}
        points, joint = [ca.SX.zeros(3)], [0.0]
        for j, jt in enumerate(chain.joints):
            p = jt.parent
            pre = ca.SX.eye(4) if p < 0 else (tips[p][0] if p in tips else frames[p] @ ca.SX(jt.placement))
            points += [pre[:3, 3], frames[j][:3, 3]]
            joint += [0.0, 1.0]
            if j in geo:
                k, g = geo[j]
                beam = k.beam
                xi = np.arange(1, SAMPLES + 1) / SAMPLES
                N = _hermite(xi, beam.h)
                s = ca.SX(g["modal"].shapes) @ eta[g["slice"]]
                nodes = ca.vertcat(ca.SX.zeros(2), s)  # the clamped node first
                R, o = frames[j][:3, :3], frames[j][:3, 3]
                for e in range(beam.elements):
                    w = ca.SX(N) @ nodes[2 * e : 2 * e + 4]
                    for i in range(SAMPLES):
                        x = (e + xi[i]) * beam.h
                        points.append(o + R @ (ca.SX(x * g["e"]) + w[i] * ca.SX(g["d"])))
                        joint.append(0.0)
        points.append(T_ee[:3, 3])
        joint.append(0.0)
        return ca.Function("flex_skeleton", [X], [ca.horzcat(*points), ca.DM(joint).T], ["X"], ["points", "joint"])

    @cached_property
    def forward_call(self) -> ca.Function:
        """``forward`` as one call node where an SX expression calls it (``never_inline``)."""
        f = self.functions["forward"]
        X, dX, tau = (ca.SX.sym(s, k) for s, k in (("X", self.n + self.m), ("dX", self.n + self.m), ("tau", self.n)))
        return ca.Function(
            "flex_forward_call", [X, dX, tau], [f(X, dX, tau)], ["X", "dX", "tau"], ["ddX"], {"never_inline": True}
        )

    # numbers --------------------------------------------------------------------------------------

    def energy(self, X: np.ndarray, dX: np.ndarray) -> float:
        """T + U of one state (gravity, strain; constant-free)."""
        T, U = self.functions["energy"](X, dX)
        return float(T) + float(U)

    def modal_energy(self, eta: np.ndarray, deta: np.ndarray) -> np.ndarray:
        """(N, k) each link's modal energy ``1/2 (|deta|^2 + eta^T Omega^2 eta)`` along rows (N, m) [J]."""
        eta, deta = np.atleast_2d(eta), np.atleast_2d(deta)
        out = []
        for g in self._geometry:
            s = g["slice"]
            out.append(0.5 * ((deta[:, s] ** 2).sum(axis=1) + (eta[:, s] ** 2) @ g["modal"].omega ** 2))
        return np.column_stack(out)

    def tip_matrix(self) -> np.ndarray:
        """(k, m) the map from the modal coordinates to each link's tip deflection."""
        out = np.zeros((len(self.links), self.m))
        for i, g in enumerate(self._geometry):
            out[i, g["slice"]] = g["tip_w"]
        return out

    @property
    def joints(self) -> tuple[int, ...]:
        """The joints that move the flexible links, in their order."""
        return tuple(k.joint for k in self.links)

    def tip_deflection(self, eta: np.ndarray) -> np.ndarray:
        """(N, k) each link's tip deflection w_L [m] of modal rows eta (N, m)."""
        eta = np.atleast_2d(eta)
        return np.column_stack([eta[:, g["slice"]] @ g["tip_w"] for g in self._geometry])

    def held_frequencies(self, q: np.ndarray) -> np.ndarray:
        """(m,) the natural frequencies [rad/s] of the links with the joints held at q (n,):
        the modes of ``(Omega^2, M_eta,eta(q, 0))``; with no mass outboard, the beams'."""
        from scipy.linalg import eigh

        n = self.n
        M = np.array(self.functions["mass"](np.concatenate([q, np.zeros(self.m)])))[n:, n:]
        return np.sqrt(eigh(np.diag(self.omega() ** 2), M, eigvals_only=True))

    def free_frequencies(self, q: np.ndarray) -> np.ndarray:
        """(m,) the elastic frequencies [rad/s] with the joints free (no torque) at q: the
        nonzero modes of ``(diag(0, Omega^2), M(q, 0))``, the highest the loop must resolve."""
        from scipy.linalg import eigh

        n = self.n
        M = np.array(self.functions["mass"](np.concatenate([q, np.zeros(self.m)])))
        K = np.zeros_like(M)
        K[n:, n:] = np.diag(self.omega() ** 2)
        lam = eigh(K, M, eigvals_only=True)
        return np.sqrt(np.clip(np.sort(lam)[-self.m :], 0.0, None))

    def check_period(self, q: np.ndarray, dt: float, substeps: int) -> None:
        """Refuse a control period that cannot resolve the highest kept mode at the
        configurations q (n,) or (N, n) (Nyquist: dt < pi / omega), and RK4 substeps that
        cannot integrate it (omega h <= 1, h = dt / substeps)."""
        Q = np.atleast_2d(np.asarray(q, dtype=float))
        Q = Q[np.linspace(0, len(Q) - 1, min(len(Q), 5)).round().astype(int)]
        omega = max(float(self.free_frequencies(x).max()) for x in Q)
        check_sampling(
            dt, omega, "the flexible links' highest kept mode", "fewer modes", "control.plant.flexible_links"
        )
        need = int(np.ceil(dt * omega))
        if substeps < need:
            raise WorkbenchError(
                f"the flexible links' highest kept mode (omega = {omega:.4g} rad/s) needs substeps >= {need} for RK4 "
                f"(omega dt / substeps <= 1 at dt = {dt * 1e3:.4g} ms), got {substeps}",
                "control.plant.substeps",
            )

    def equilibrium(self, q: np.ndarray, iterations: int = 20) -> np.ndarray:
        """(m,) the modal coordinates at rest at q with the joints held: ``dU/deta = 0``
        (gravity against the strain), by Newton's method from the linear solution."""
        n = self.n
        X = ca.SX.sym("X", n + self.m)
        _, _, _, U, _, _ = self._symbols
        Xs = self._symbols[0]
        grad = ca.substitute(ca.gradient(U, Xs)[n:], Xs, X)
        f = ca.Function("dU", [X], [grad, ca.jacobian(grad, X)[:, n:]])
        eta = np.zeros(self.m)
        for _ in range(iterations):
            r, H = (np.array(v) for v in f(np.concatenate([q, eta])))
            step = np.linalg.solve(H, r.ravel())
            eta = eta - step
            if np.abs(step).max() <= 1e-15 * max(1.0, np.abs(eta).max()):
                break
        return eta

    def outboard_mass(self) -> np.ndarray:
        """(k,) the mass [kg] each link carries at its tip: every body outboard of it and the
        point masses riding its tip (the model's, payload included)."""
        chain, pi = self.robot.chain, self.robot.pi
        out = []
        for k, g in zip(self.links, self._geometry, strict=True):
            below = [i for i in range(chain.n) if i != k.joint and k.joint in ancestors(chain, i)]
            mass = sum(float(chain.body_params[i][0] @ pi) for i in below)
            out.append(mass + sum(float(chain.body_params[k.joint][0, c] * pi[c]) for c in g["masses"]))
        return np.array(out)

    @classmethod
    def described(cls, robot: Robot, links: list[dict]) -> FlexibleArm:
        """The arm of ``robot`` with the flexible links of a summary (:meth:`describe`)."""
        return cls(
            robot,
            tuple(
                flexible_link(
                    robot,
                    d["link"],
                    d["elements"],
                    d["modes"],
                    d["EI"],
                    1.0,
                    d["rho_A"],
                    d["damping_ratio"],
                    d["plane"],
                )
                for d in links
            ),
        )

    def describe(self) -> list[dict]:
        masses = self.outboard_mass()
        return [
            {
                "link": k.name,
                "length_m": k.beam.length,
                "elements": k.beam.elements,
                "modes": k.modes,
                "EI": k.beam.EI,
                "rho_A": k.beam.rhoA,
                "damping_ratio": k.zeta,
                "plane": k.plane,
                "clamped_free_hz": (g["modal"].omega / (2 * np.pi)).tolist(),
                "tip_mass_kg": float(M),
                "tip_mass_exact_hz": k.beam.tip_mass_frequency(M) / (2 * np.pi),
                "tip_mass_rayleigh_hz": k.beam.rayleigh_tip_mass(M) / (2 * np.pi),
            }
            for k, g, M in zip(self.links, self._geometry, masses, strict=True)
        ]


def _rotation(n: np.ndarray, angle) -> ca.SX:
    """Rodrigues' rotation by ``angle`` about the unit vector n."""
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return ca.SX(np.eye(3)) + ca.sin(angle) * ca.SX(K) + (1 - ca.cos(angle)) * ca.SX(K @ K)


def _rotation_only(T: np.ndarray) -> np.ndarray:
    """T with its translation removed (the tip frame already carries it)."""
    out = np.array(T, dtype=float)
    out[:3, 3] = 0.0
    return out
