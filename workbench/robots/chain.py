r"""Symbolic kinematics and Lagrangian dynamics of a tree of rigid bodies, in CasADi.

A :class:`Chain` lists joints (revolute or prismatic, each with a parent joint, a
fixed placement and an axis) and, per joint, the body it moves. Body inertial data
are the ten standard parameters about the joint frame origin,
``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` (pinocchio's order),
given as CasADi expressions linear in the robot's parameter vector ``pi``. Motors add
a rotor per joint, mounted on the parent body and spinning about the joint axis at
``k_r`` times the joint rate; only the rotor's spin-axis inertia ``I_m`` is modelled.

From these, :func:`lagrangian_dynamics` derives

.. math::
    T = \sum_j \tfrac12 m_j v_j^T v_j + v_j^T(\omega_j \times R_j h_j)
        + \tfrac12 \omega_j^T R_j I_j R_j^T \omega_j
        + \sum_i \tfrac12 I_{m,i} (a_i^T \omega_{p(i)} + k_{r,i} \dot q_i)^2,

``B = d^2T/d dq^2``, ``C`` from the Christoffel symbols of the first kind and
``g = dU/dq``, all linear in ``pi``, so the regressor is the exact Jacobian of
``B ddq + C dq + g`` with respect to ``pi``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

REVOLUTE, PRISMATIC = "revolute", "prismatic"


@dataclass(frozen=True)
class Joint:
    """One joint: its parent joint (-1 for the base), its frame at q = 0 in the parent's
    frame (4x4), and the unit axis of motion in its own frame."""

    name: str
    kind: str
    parent: int
    placement: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class Rotor:
    """A motor rotor driving joint ``joint`` through gear ratio ``kr``; it sits on the
    parent body of that joint. ``inertia`` is the index of I_m in ``pi`` (-1: none)."""

    joint: int
    kr: float
    inertia: int


@dataclass(frozen=True)
class Chain:
    """Kinematic tree plus the linear map from ``pi`` to body parameters.

    ``body_params``: (n, 10, p) array A with standard parameters of body j = A[j] @ pi.
    ``ee_joint``/``ee_offset``: the end-effector frame, fixed to a joint frame.
    ``gravity``: (3,) gravity acceleration in the base frame [m/s^2].
    """

    joints: tuple[Joint, ...]
    body_params: np.ndarray
    rotors: tuple[Rotor, ...] = ()
    ee_joint: int = -1
    ee_offset: np.ndarray = field(default_factory=lambda: np.eye(4))
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))

    @property
    def n(self) -> int:
        return len(self.joints)


def _skew(v: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _axis_motion(joint: Joint, qj: ca.SX) -> ca.SX:
    """Homogeneous transform of the joint's own motion by ``qj``."""
    k = joint.axis / np.linalg.norm(joint.axis)
    T = ca.SX.eye(4)
    if joint.kind == REVOLUTE:
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        T[:3, :3] = np.eye(3) + ca.sin(qj) * K + (1 - ca.cos(qj)) * (K @ K)
    else:
        T[:3, 3] = qj * k
    return T


def joint_frames(chain: Chain, q: ca.SX) -> list[ca.SX]:
    """World poses (4x4 SX) of all joint frames; a parent always precedes its child."""
    frames: list[ca.SX] = []
    for j, joint in enumerate(chain.joints):
        parent = ca.SX.eye(4) if joint.parent < 0 else frames[joint.parent]
        frames.append(parent @ ca.SX(joint.placement) @ _axis_motion(joint, q[j]))
    return frames


def ancestors(chain: Chain, j: int) -> list[int]:
    """Joints from the base to ``j`` (inclusive)."""
    path = []
    while j >= 0:
        path.append(j)
        j = chain.joints[j].parent
    return path[::-1]


def world_axes(chain: Chain, frames: list[ca.SX]) -> list[ca.SX]:
    """Joint axes in the base frame, (3,) SX each."""
    return [frames[j][:3, :3] @ ca.SX(jt.axis / np.linalg.norm(jt.axis)) for j, jt in enumerate(chain.joints)]


def angular_jacobian(chain: Chain, axes: list[ca.SX], j: int) -> ca.SX:
    """3xn map from dq to the angular velocity of body ``j`` (base frame); -1: the base."""
    Jw = ca.SX.zeros(3, chain.n)
    if j >= 0:
        for k in ancestors(chain, j):
            if chain.joints[k].kind == REVOLUTE:
                Jw[:, k] = axes[k]
    return Jw


def ee_pose(chain: Chain, q: ca.SX) -> ca.SX:
    return joint_frames(chain, q)[chain.ee_joint] @ ca.SX(chain.ee_offset)


def geometric_jacobian(chain: Chain, q: ca.SX) -> ca.SX:
    """6xn geometric Jacobian of the end effector, linear rows first, base frame: column k
    of an ancestor joint is ``(z_k x (p - o_k), z_k)`` if it turns, ``(z_k, 0)`` if it
    slides (z_k its world axis, o_k its origin, p the end effector's). Fewer operations than
    differentiating p (UR5 / Panda: fk and J together 291 / 387 SX instructions, not 488 /
    865), equal to it to 4e-16."""
    frames = joint_frames(chain, q)
    p = (frames[chain.ee_joint] @ ca.SX(chain.ee_offset))[:3, 3]
    axes = world_axes(chain, frames)
    J = ca.SX.zeros(6, chain.n)
    for k in ancestors(chain, chain.ee_joint):
        if chain.joints[k].kind == REVOLUTE:
            J[:3, k] = ca.cross(axes[k], p - frames[k][:3, 3])
            J[3:, k] = axes[k]
        else:
            J[:3, k] = axes[k]
    return J


@dataclass(frozen=True)
class Dynamics:
    """Symbolic B(q), C(q, dq), g(q) of a chain for given parameters ``pi`` (SX or numbers)."""

    B: ca.SX
    C: ca.SX
    g: ca.SX


def lagrangian_dynamics(chain: Chain, q: ca.SX, dq: ca.SX, pi: ca.SX | np.ndarray) -> Dynamics:
    """Derive B, C (Christoffel symbols of the first kind) and g from the Lagrangian."""
    n = chain.n
    pi = ca.SX(pi) if not isinstance(pi, ca.SX) else pi
    frames = joint_frames(chain, q)
    axes = world_axes(chain, frames)
    T = ca.SX(0)
    U = ca.SX(0)
    g0 = ca.SX(chain.gravity)
    for j in range(n):
        m, h, Io = _std_params(chain, j, pi)
        R, p = frames[j][:3, :3], frames[j][:3, 3]
        v = ca.jtimes(p, q, dq)
        w = angular_jacobian(chain, axes, j) @ dq
        Rh = R @ h
        T += 0.5 * m * ca.dot(v, v) + ca.dot(v, _skew(w) @ Rh) + 0.5 * ca.dot(w, R @ Io @ R.T @ w)
        U -= m * ca.dot(g0, p) + ca.dot(g0, Rh)
    T += _rotor_energy(chain, axes, dq, pi)
    B = ca.hessian(T, dq)[0]
    B = 0.5 * (B + B.T)
    dB = [ca.jacobian(B[:, k], q) for k in range(n)]  # dB[k][i, l] = d b_ik / d q_l
    C = ca.SX.zeros(n, n)
    for i in range(n):
        for k in range(n):
            # c_ik = sum_l 1/2 (db_ik/dq_l + db_il/dq_k - db_kl/dq_i) dq_l
            C[i, k] = 0.5 * sum((dB[k][i, l] + dB[l][i, k] - dB[l][k, i]) * dq[l] for l in range(n))
    g = ca.gradient(U, q)
    return Dynamics(B=B, C=C, g=g)


def _std_params(chain: Chain, j: int, pi: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Mass, first moment h = m c (3,) and inertia about the frame origin (3x3) of body j."""
    phi = ca.SX(chain.body_params[j]) @ pi
    Io = ca.vertcat(
        ca.horzcat(phi[4], phi[5], phi[7]),
        ca.horzcat(phi[5], phi[6], phi[8]),
        ca.horzcat(phi[7], phi[8], phi[9]),
    )
    return phi[0], phi[1:4], Io


def _rotor_energy(chain: Chain, axes: list[ca.SX], dq: ca.SX, pi: ca.SX) -> ca.SX:
    T = ca.SX(0)
    for rotor in chain.rotors:
        if rotor.inertia >= 0:
            w_parent = angular_jacobian(chain, axes, chain.joints[rotor.joint].parent) @ dq
            spin = ca.dot(axes[rotor.joint], w_parent) + rotor.kr * dq[rotor.joint]
            T += 0.5 * pi[rotor.inertia] * spin**2
    return T


def newton_euler(chain: Chain, q: ca.SX, dq: ca.SX, ddq: ca.SX, pi: ca.SX | np.ndarray) -> ca.SX:
    """Inverse dynamics tau (n,) by the recursive Newton-Euler algorithm (as pinocchio's
    ``rnea``), in joint-frame coordinates like :func:`articulated_body_dynamics`.

    Spatial velocities and accelerations out from the base (gravity as the base's
    acceleration -g), each body's force I a + v x* I v, forces carried in to the parents;
    tau_j = S_j^T f_j. Far fewer operations than B ddq + C dq + g from the Lagrangian, and an
    independent derivation of the same torques: UR5 / Panda 633 / 1,094 instructions (in
    base-frame coordinates, with 4x4 poses and R I R^T per body: 1,051 / 1,814). Rotor
    torques come from the rotors' kinetic energy (Lagrange): d/dt dT_r/d dq - dT_r/dq, the
    spin of joint j's rotor a^T omega_parent + k_r dq_j.
    """
    n = chain.n
    pi = ca.SX(pi) if not isinstance(pi, ca.SX) else pi
    zero = ca.SX.zeros(3)
    g0 = -ca.SX(chain.gravity)
    rotors = {r.joint: r for r in chain.rotors if r.inertia >= 0}
    T_r = ca.SX(0)  # the rotors' kinetic energy
    X, S, v, a, f = [], [], [], [], []
    for j, joint in enumerate(chain.joints):
        placement = np.where(np.abs(joint.placement) <= SNAP, 0.0, joint.placement)
        T = ca.SX(placement) @ _axis_motion(joint, q[j])
        R, p = T[:3, :3], T[:3, 3]
        X.append((R, p))
        k = ca.SX(joint.axis / np.linalg.norm(joint.axis))
        Sj = (k, zero) if joint.kind == REVOLUTE else (zero, k)
        S.append(Sj)
        if joint.parent < 0:
            vp, ap = (zero, zero), (zero, R.T @ g0)
        else:
            w, lin = v[joint.parent]
            vp = (R.T @ w, R.T @ (lin - ca.cross(p, w)))
            w, lin = a[joint.parent]
            ap = (R.T @ w, R.T @ (lin - ca.cross(p, w)))
        if j in rotors:  # the parent's angular velocity in j's frame, which its rotor spins on
            T_r = T_r + 0.5 * pi[rotors[j].inertia] * (ca.dot(k, vp[0]) + rotors[j].kr * dq[j]) ** 2
        motion = (Sj[0] * dq[j], Sj[1] * dq[j])
        vj = (vp[0] + motion[0], vp[1] + motion[1])
        cj = _crm(vj, motion)
        aj = (ap[0] + Sj[0] * ddq[j] + cj[0], ap[1] + Sj[1] * ddq[j] + cj[1])
        v.append(vj)
        a.append(aj)
        I = _spatial_inertia(*_std_params(chain, j, pi))
        pv = I @ ca.vertcat(*vj)
        f.append(I @ ca.vertcat(*aj) + ca.vertcat(*_crf(vj, (pv[:3], pv[3:]))))
    tau = [ca.SX(0)] * n
    for j in reversed(range(n)):  # a parent precedes its children: f_j is whole here
        joint = chain.joints[j]
        tau[j] = ca.dot(ca.vertcat(*S[j]), f[j])
        if joint.parent >= 0:
            R, p = X[j]
            moment, force = R @ f[j][:3], R @ f[j][3:]
            f[joint.parent] = f[joint.parent] + ca.vertcat(moment + ca.cross(p, force), force)
    tau = ca.vertcat(*tau)
    if rotors:
        p_r = ca.gradient(T_r, dq)
        tau += ca.jtimes(p_r, ca.vertcat(q, dq), ca.vertcat(dq, ddq)) - ca.gradient(T_r, q)
    return tau


def _crm(v: tuple[ca.SX, ca.SX], m: tuple[ca.SX, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """Spatial motion cross product v x m, vectors as (angular, linear) pairs."""
    return ca.cross(v[0], m[0]), ca.cross(v[0], m[1]) + ca.cross(v[1], m[0])


def _crf(v: tuple[ca.SX, ca.SX], f: tuple[ca.SX, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """Spatial force cross product v x* f, (moment, force) pairs."""
    return ca.cross(v[0], f[0]) + ca.cross(v[1], f[1]), ca.cross(v[0], f[1])


def _spatial_inertia(m: ca.SX, h: ca.SX, Io: ca.SX) -> ca.SX:
    """6x6 spatial inertia about the frame origin, (angular, linear) order: [[I_o, h^], [h^T, m 1]]."""
    H = _skew(h)
    return ca.vertcat(ca.horzcat(Io, H), ca.horzcat(H.T, m * ca.SX.eye(3)))


SNAP = 1e-15  # placement entries this close to zero are zero in the articulated-body algorithm


def articulated_body_dynamics(chain: Chain, q: ca.SX, dq: ca.SX, tau: ca.SX, pi: ca.SX | np.ndarray) -> ca.SX:
    r"""Forward dynamics ddq (n,) by Featherstone's articulated-body algorithm (as
    pinocchio's ``aba``), in joint-frame coordinates: O(n), no mass matrix and no solve.

    Three sweeps: velocities and velocity-product accelerations c_j out from the base,
    articulated inertias I^A_j and bias forces p^A_j in from the tips, accelerations out
    again, gravity entering as the base's acceleration -g.

    Rotors: a rotor of joint j sits on j's parent body and spins about j's axis a at
    ``k_r dq_j`` relative to it; only its spin inertia ``I_m`` is modelled, so it is a
    massless body of rotational inertia I_r = I_m a a^T (the same about any point of the
    axis and in joint j's frame, where a is constant), whose spatial velocity is the
    parent's plus ``S_r k_r dq_j`` with S_r = (a, 0). It moves with ``ddq_j`` as body j
    does, so the articulated-body step that eliminates ddq_j holds for the pair: with
    U = I^A S + k_r I_r S_r and D = S^T I^A S + k_r^2 I_m, the parent receives
    I^A + I_r - U U^T / D. Thus k_r^2 I_m is the armature on the diagonal (pinocchio's
    ``model.armature``), I_m a a^T adds to the parent's inertia, and the gyroscopic
    coupling I_m k_r a^T omega_parent (B's off-diagonal terms between a joint and the
    joints that carry its rotor) enters exactly through U and the rotor's bias terms:
    the SCARA's motors are represented exactly, not approximated.

    Placement entries within ``SNAP`` of zero (a URDF's ``rpy = pi/2`` gives cos = 2e-16)
    are taken as zero here: a change at the level of rounding that lets the zeros fold
    away (the Panda's ABA: 1,903 CasADi instructions instead of 2,601).
    """
    n = chain.n
    pi = ca.SX(pi) if not isinstance(pi, ca.SX) else pi
    rotors = {r.joint: r for r in chain.rotors if r.inertia >= 0}
    X, S, v, c, IA, pA, vr = [], [], [], [], [], [], {}
    for j, joint in enumerate(chain.joints):
        placement = np.where(np.abs(joint.placement) <= SNAP, 0.0, joint.placement)
        T = ca.SX(placement) @ _axis_motion(joint, q[j])
        R, p = T[:3, :3], T[:3, 3]
        X.append((R, p))
        k = ca.SX(joint.axis / np.linalg.norm(joint.axis))
        zero = ca.SX.zeros(3)
        Sj = (k, zero) if joint.kind == REVOLUTE else (zero, k)
        S.append(Sj)
        if joint.parent < 0:
            vp = (zero, zero)
        else:
            w, lin = v[joint.parent]
            vp = (R.T @ w, R.T @ (lin - ca.cross(p, w)))
        vj = (vp[0] + Sj[0] * dq[j], vp[1] + Sj[1] * dq[j])
        v.append(vj)
        c.append(_crm(vj, (Sj[0] * dq[j], Sj[1] * dq[j])))
        m, h, Io = _std_params(chain, j, pi)
        I = _spatial_inertia(m, h, Io)
        IA.append(I)
        pv = I @ ca.vertcat(*vj)
        pA.append(ca.vertcat(*_crf(vj, (pv[:3], pv[3:]))))
        if j in rotors:
            vr[j] = vp
    U, D, u = [None] * n, [None] * n, [None] * n
    for j in reversed(range(n)):
        Sj, cj = ca.vertcat(*S[j]), ca.vertcat(*c[j])
        Uj = IA[j] @ Sj
        Dj = ca.dot(Sj, Uj)
        Ia = IA[j]
        bias = pA[j] + IA[j] @ cj
        uj = tau[j] - ca.dot(Sj, bias)
        if j in rotors:
            rotor = rotors[j]
            k, Im, kr = S[j][0] if chain.joints[j].kind == REVOLUTE else S[j][1], pi[rotor.inertia], rotor.kr
            w_p = vr[j][0]
            w_r = w_p + k * kr * dq[j]
            # the rotor's bias force I_r c_r + w_r x I_r w_r (angular: a massless rotor has no linear terms)
            f_r = Im * k * ca.dot(k, ca.cross(w_p, k) * kr * dq[j]) + ca.cross(w_r, Im * k * ca.dot(k, w_r))
            Uj = Uj + ca.vertcat(Im * kr * k, ca.SX.zeros(3))
            Dj = Dj + kr**2 * Im
            uj = uj - kr * ca.dot(k, f_r)
            Ia = Ia + ca.diagcat(Im * (k @ k.T), ca.SX.zeros(3, 3))
            bias = bias + ca.vertcat(f_r, ca.SX.zeros(3))
        Ud = Uj / Dj
        Ia = _symmetric(Ia - _outer(Uj, Ud))
        pa = bias + Uj * (uj / Dj)
        U[j], D[j], u[j] = Uj, Dj, uj
        parent = chain.joints[j].parent
        if parent >= 0:
            R, p = X[j]
            IA[parent] = IA[parent] + _inertia_to_parent(Ia, R, p)
            n_, f_ = R @ pa[:3], R @ pa[3:]
            pA[parent] = pA[parent] + ca.vertcat(n_ + ca.cross(p, f_), f_)
    a: list[ca.SX] = [None] * n
    ddq = [None] * n
    g0 = -ca.SX(chain.gravity)
    for j, joint in enumerate(chain.joints):
        R, p = X[j]
        if joint.parent < 0:
            ap = ca.vertcat(ca.SX.zeros(3), R.T @ g0)
        else:
            w, lin = a[joint.parent][:3], a[joint.parent][3:]
            ap = ca.vertcat(R.T @ w, R.T @ (lin - ca.cross(p, w)))
        ddq[j] = (u[j] - ca.dot(U[j], ap)) / D[j]
        a[j] = ap + ca.vertcat(*c[j]) + ca.vertcat(*S[j]) * ddq[j]
    return ca.vertcat(*ddq)


def composite_rigid_body_inertia(chain: Chain, q: ca.SX, pi: ca.SX | np.ndarray) -> ca.SX:
    r"""The mass matrix B(q) (n, n) by the composite-rigid-body algorithm (as pinocchio's
    ``crba``), in joint-frame coordinates like :func:`articulated_body_dynamics`.

    One sweep in from the tips: the composite inertia Ic_j of the bodies j carries,
    F = Ic_j S_j, b_jj = S_j^T F, and F carried to each ancestor i for b_ij = S_i^T F.
    A rotor of joint j (on j's parent, spinning at ``k_r dq_j`` about j's axis a, spin
    inertia I_m) is the massless body I_r = I_m a a^T moving with the parent and with
    k_r S_r dq_j, S_r = (a, 0): it adds to the parent's composite inertia, k_r^2 I_m to
    b_jj, and k_r I_r S_r = (k_r I_m a, 0) to the F carried up (its coupling with the
    joints that carry it), as in the Hessian of the kinetic energy. Fewer operations than
    the Jacobian of Newton-Euler in ddq: UR5 / Panda 638 / 997 CasADi instructions, not
    1,038 / 2,521.
    """
    n = chain.n
    pi = ca.SX(pi) if not isinstance(pi, ca.SX) else pi
    rotors = {r.joint: r for r in chain.rotors if r.inertia >= 0}
    zero = ca.SX.zeros(3)
    X, S, Ic = [], [], []
    for j, joint in enumerate(chain.joints):
        placement = np.where(np.abs(joint.placement) <= SNAP, 0.0, joint.placement)
        T = ca.SX(placement) @ _axis_motion(joint, q[j])
        X.append((T[:3, :3], T[:3, 3]))
        k = ca.SX(joint.axis / np.linalg.norm(joint.axis))
        S.append(ca.vertcat(k, zero) if joint.kind == REVOLUTE else ca.vertcat(zero, k))
        Ic.append(_spatial_inertia(*_std_params(chain, j, pi)))
    B = ca.SX.zeros(n, n)
    for j in reversed(range(n)):  # a parent precedes its children: Ic_j is whole here
        joint = chain.joints[j]
        F = Ic[j] @ S[j]
        B[j, j] = ca.dot(S[j], F)
        carried = Ic[j]
        if j in rotors:
            rotor = rotors[j]
            a, Im, kr = ca.SX(joint.axis / np.linalg.norm(joint.axis)), pi[rotor.inertia], rotor.kr
            B[j, j] = B[j, j] + kr**2 * Im
            F = F + ca.vertcat(kr * Im * a, zero)
            carried = carried + ca.diagcat(Im * (a @ a.T), ca.SX.zeros(3, 3))
        i = j
        while chain.joints[i].parent >= 0:
            R, p = X[i]
            moment, force = R @ F[:3], R @ F[3:]
            F = ca.vertcat(moment + ca.cross(p, force), force)
            i = chain.joints[i].parent
            B[i, j] = ca.dot(S[i], F)
            B[j, i] = B[i, j]
        if joint.parent >= 0:
            R, p = X[j]
            Ic[joint.parent] = Ic[joint.parent] + _inertia_to_parent(carried, R, p)
    return B


def _outer(a: ca.SX, b: ca.SX) -> ca.SX:
    """a b^T, upper triangle only (the rest mirrored by :func:`_symmetric`)."""
    M = ca.SX.zeros(a.numel(), b.numel())
    for i in range(a.numel()):
        for k in range(i, b.numel()):
            M[i, k] = a[i] * b[k]
    return M


def _symmetric(M: ca.SX) -> ca.SX:
    """M with its lower triangle taken from the upper one (no operations)."""
    out = ca.SX(M)
    for i in range(M.size1()):
        for k in range(i):
            out[i, k] = M[k, i]
    return out


def _rotate_sym(R: ca.SX, A: ca.SX) -> ca.SX:
    """R A R^T of a symmetric A, each entry of the upper triangle computed once."""
    AR = A @ R.T
    M = ca.SX.zeros(3, 3)
    for i in range(3):
        for k in range(i, 3):
            M[i, k] = ca.dot(R[i, :].T, AR[:, k])
    return _symmetric(M)


def _inertia_to_parent(I: ca.SX, R: ca.SX, p: ca.SX) -> ca.SX:
    r"""X^T I X of a symmetric 6x6 spatial inertia given in a child frame (pose R, p in its
    parent): rotated block by block, then moved by P = p^ as
    [[A + P B^T + B P^T + P C P^T, B + P C], [., C]]."""
    A, B, C = _rotate_sym(R, I[:3, :3]), R @ I[:3, 3:] @ R.T, _rotate_sym(R, I[3:, 3:])
    P = _skew(p)
    PC = P @ C
    BPt = B @ P.T
    top = ca.SX.zeros(3, 3)
    for i in range(3):
        for k in range(i, 3):
            top[i, k] = A[i, k] + BPt[k, i] + BPt[i, k] + ca.dot(PC[i, :].T, P[k, :].T)
    top = _symmetric(top)
    off = B + PC
    return ca.vertcat(ca.horzcat(top, off), ca.horzcat(off.T, C))
