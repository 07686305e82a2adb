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
    """6xn geometric Jacobian of the end effector, linear rows first, base frame."""
    frames = joint_frames(chain, q)
    p = (frames[chain.ee_joint] @ ca.SX(chain.ee_offset))[:3, 3]
    Jw = angular_jacobian(chain, world_axes(chain, frames), chain.ee_joint)
    return ca.vertcat(ca.jacobian(p, q), Jw)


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
    """Inverse dynamics tau (n,) by the recursive Newton-Euler algorithm in the base frame.

    Far fewer operations than B ddq + C dq + g from the Lagrangian, and an independent
    derivation of the same torques. Rotor torques come from the rotors' kinetic energy
    (Lagrange): d/dt dT_r/d dq - dT_r/dq.
    """
    n = chain.n
    pi = ca.SX(pi) if not isinstance(pi, ca.SX) else pi
    frames = joint_frames(chain, q)
    axes = world_axes(chain, frames)
    zero = ca.SX.zeros(3)
    w, dw, a, f, m_o = [], [], [], [], []
    for j, joint in enumerate(chain.joints):
        k, pj = axes[j], frames[j][:3, 3]
        if joint.parent < 0:
            wp, dwp, ap, pp = zero, zero, -ca.SX(chain.gravity), zero
        else:
            i = joint.parent
            wp, dwp, ap, pp = w[i], dw[i], a[i], frames[i][:3, 3]
        r = pj - pp
        aj = ap + ca.cross(dwp, r) + ca.cross(wp, ca.cross(wp, r))
        if joint.kind == REVOLUTE:
            wj = wp + k * dq[j]
            dwj = dwp + k * ddq[j] + ca.cross(wp, k) * dq[j]
        else:
            wj, dwj = wp, dwp
            aj = aj + k * ddq[j] + 2 * ca.cross(wp, k) * dq[j]
        w.append(wj)
        dw.append(dwj)
        a.append(aj)
        m, h, Io = _std_params(chain, j, pi)
        R = frames[j][:3, :3]
        hw, Iw = R @ h, R @ Io @ R.T
        f.append(m * aj + ca.cross(dwj, hw) + ca.cross(wj, ca.cross(wj, hw)))
        m_o.append(Iw @ dwj + ca.cross(wj, Iw @ wj) + ca.cross(hw, aj))
    tau = [ca.SX(0)] * n
    for j in reversed(range(n)):
        joint = chain.joints[j]
        tau[j] = ca.dot(axes[j], m_o[j] if joint.kind == REVOLUTE else f[j])
        if joint.parent >= 0:
            i = joint.parent
            r = frames[j][:3, 3] - frames[i][:3, 3]
            f[i] = f[i] + f[j]
            m_o[i] = m_o[i] + m_o[j] + ca.cross(r, f[j])
    tau = ca.vertcat(*tau)
    T_r = _rotor_energy(chain, axes, dq, pi)
    if chain.rotors:
        p_r = ca.gradient(T_r, dq)
        tau += ca.jtimes(p_r, ca.vertcat(q, dq), ca.vertcat(dq, ddq)) - ca.gradient(T_r, q)
    return tau
