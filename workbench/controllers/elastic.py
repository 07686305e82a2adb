r"""Elastic joints (Spong's model): a spring and a damper between each motor and its link.

An elastic joint i has a motor position theta_i (in the link's units: the rotor angle
divided by the gear ratio k_r) besides the link position q_i. With K, D the joints'
stiffness and damping (diagonal) and B_m the rotors' inertias reflected to the joint side,

.. math::
    B_L(q) \ddot q + C(q, \dot q) \dot q + g(q) = K (\theta - q) + D (\dot\theta - \dot q)
        + J_p^T f, \qquad
    B_m \ddot\theta + K (\theta - q) + D (\dot\theta - \dot q) = \mathrm{sat}(u) - F(\dot\theta)

(Spong 1987; Siciliano et al. 2009, Sec. 7.6). The rotor inertias are the model's own:
``B_m,i = k_r,i^2 I_m,i`` (the rotor spinning at k_r times the joint rate), and the link side
keeps everything else, ``B_L(q) = B(q) - B_m``: the links, the motor masses they carry and
the rotors' motion with the links that carry them, their gyroscopic coupling
``k_r I_m a_i^T omega_p(i)`` included (taken at the link rate, the model of Spong
neglects its deflection part ``k_r I_m a_i^T omega_p(i) (dtheta_i - dq_i)``). So
``B_L + B_m`` is the rigid robot's B exactly, C and g are the rigid robot's, and as K grows
the plant tends to the rigid one. A joint whose stiffness is infinite stays rigid (its
motor inertia stays in B_L and the command acts on the link). Friction acts on the motor
side of an elastic joint. Undamped and unforced, the energy

.. math::
    E = \tfrac12 \dot q^T B_L \dot q + \tfrac12 \dot\theta^T B_m \dot\theta + U_g(q)
        + \tfrac12 (\theta - q)^T K (\theta - q)

is conserved (a Lagrangian system: B_L and B differ by a constant).

What the controller measures (``encoders``): "motor" (the encoders on the motors, as on
most industrial arms: the law's q, dq are theta, dtheta), "link" (link-side encoders only)
or "both" (motor and link encoders: the law's q, dq are the links', and the motors' theta,
dtheta come as a part of its input of their own, which the composite law needs).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..robots import Robot

ENCODERS = ("motor", "link", "both")


def rotor_inertias(robot: Robot) -> np.ndarray:
    """(n,) the rotor inertias reflected to the joint side, ``k_r^2 I_m`` [kg m^2 or kg]
    (0 where the model has no rotor)."""
    out = np.zeros(robot.n)
    for rotor in robot.chain.rotors:
        if rotor.inertia >= 0:
            out[rotor.joint] += rotor.kr**2 * float(robot.pi[rotor.inertia])
    return out


@dataclass(frozen=True)
class ElasticJoints:
    """The joints' ``stiffness`` (n,) [N m/rad or N/m; inf: rigid] and ``damping`` (n,)
    [N m s/rad or N s/m], the motor side's inertia ``motor_inertia`` (n,) (B_m, reflected to
    the joint side) and what the controller measures, ``encoders``."""

    stiffness: np.ndarray
    damping: np.ndarray
    motor_inertia: np.ndarray
    encoders: str = "motor"
    joint_names: tuple[str, ...] = ()
    in_model: np.ndarray | None = None  # the part of B_m the model's B holds (its rotors); None: all of it

    def __post_init__(self) -> None:
        K = np.asarray(self.stiffness, dtype=float)
        D = np.asarray(self.damping, dtype=float)
        Bm = np.asarray(self.motor_inertia, dtype=float)
        n = K.size
        names = self.joint_names or tuple(f"joint {i + 1}" for i in range(n))
        object.__setattr__(self, "joint_names", tuple(names))
        if np.any(np.isnan(K)) or np.any(K <= 0):
            raise WorkbenchError(f"expected stiffnesses > 0 (inf: a rigid joint), got {K.tolist()}", "joint_stiffness")
        if D.shape != (n,) or not np.all(np.isfinite(D)) or np.any(D < 0):
            raise WorkbenchError(f"expected {n} dampings >= 0, got {D.tolist()}", "joint_damping")
        if self.encoders not in ENCODERS:
            raise WorkbenchError(f"expected one of {', '.join(map(repr, ENCODERS))}, got {self.encoders!r}", "encoders")
        for i in np.flatnonzero(np.isfinite(K)):
            if not (np.isfinite(Bm[i]) and Bm[i] > 0):
                raise WorkbenchError(
                    f"joint {names[i]} has no rotor inertia in the model (k_r^2 I_m = {Bm[i]:g}): an elastic joint "
                    "needs the motor side's inertia (a robot with motors, such as the SCARA, or [control.plant] "
                    "motor_inertia for a URDF's)",
                    "joint_stiffness",
                )
        held = Bm.copy() if self.in_model is None else np.asarray(self.in_model, dtype=float)
        for key, v in (("stiffness", K), ("damping", D), ("motor_inertia", Bm), ("in_model", held)):
            object.__setattr__(self, key, v)

    @classmethod
    def of(cls, robot: Robot, stiffness, damping=0.0, encoders: str = "motor", motor_inertia=None) -> ElasticJoints:
        """The elastic joints of ``robot`` with its own rotor inertias (:func:`rotor_inertias`),
        or, for a robot whose model has no rotors (a URDF's), ``motor_inertia`` (n,) [kg m^2 or
        kg, reflected to the joint side]: motors outside the model's B, which the links keep
        whole (``B_L = B``; the rigid robot with those motors would have ``B + B_m``)."""
        n = robot.n
        K = np.broadcast_to(np.asarray(stiffness, dtype=float), (n,)).copy()
        D = np.broadcast_to(np.asarray(damping, dtype=float), (n,)).copy()
        D[~np.isfinite(K)] = 0.0
        own = rotor_inertias(robot)
        if motor_inertia is None:
            return cls(K, D, own, encoders, robot.joint_names)
        Bm = np.broadcast_to(np.asarray(motor_inertia, dtype=float), (n,)).copy()
        clash = np.flatnonzero(np.isfinite(K) & (own > 0))
        if clash.size:
            raise WorkbenchError(
                f"joint {robot.joint_names[clash[0]]} has its rotor in the model (k_r^2 I_m = {own[clash[0]]:g}): "
                "motor_inertia is for a robot without motors in its model (a URDF's)",
                "motor_inertia",
            )
        return cls(K, D, Bm, encoders, robot.joint_names, in_model=np.zeros(n))

    @property
    def joints(self) -> np.ndarray:
        """Indices of the elastic joints (finite stiffness)."""
        return np.flatnonzero(np.isfinite(self.stiffness))

    @property
    def m(self) -> int:
        return int(self.joints.size)

    @property
    def measured(self) -> int:
        """Entries of the motor state the controller reads besides q, dq (encoders = 'both')."""
        return self.m if self.encoders == "both" else 0

    def select(self) -> np.ndarray:
        """(m, n) the rows of the identity of the elastic joints (theta_E = S theta)."""
        return np.eye(self.stiffness.size)[self.joints]

    def link_inertia(self, robot: Robot, q) -> ca.SX:
        """``B_L(q) = B(q) - B_m`` on the elastic joints (less only what the model's B holds
        of B_m: nothing for motors given beside a URDF's model)."""
        drop = np.zeros(self.stiffness.size)
        drop[self.joints] = self.in_model[self.joints]
        return robot.fn.mass_matrix(q) - ca.diag(ca.DM(drop))

    def link_diagonal(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        """(m,) ``B_L,ii`` of the elastic joints at q (n,), or their smallest over the rows of q (N, n)."""
        Q = np.atleast_2d(np.asarray(q, dtype=float))
        B = robot.mass_matrix(Q) if len(Q) > 1 else robot.mass_matrix(Q[0])[None]
        i = self.joints
        return np.diagonal(B, axis1=1, axis2=2)[:, i].min(axis=0) - self.in_model[i]

    def frequencies(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        r"""(m,) the natural frequencies [rad/s] of the elastic joints at q, each against its
        own link inertia with the other joints held: ``sqrt(K (1/B_L,ii + 1/B_m,i))`` (exact
        for one joint; for a joint of a chain, its mode with the others clamped). For q (N, n),
        the highest over the rows (the lightest link inertia)."""
        i = self.joints
        return np.sqrt(self.stiffness[i] * (1.0 / self.link_diagonal(robot, q) + 1.0 / self.motor_inertia[i]))

    def critical_damping(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        """(m,) the joint damping (the joint's own D plus the composite law's K_v) that makes
        each joint's elastic mode critically damped at q: ``2 sqrt(K M)``, ``M = (1/B_L,ii +
        1/B_m)^-1`` the mode's reduced inertia."""
        i = self.joints
        M = 1.0 / (1.0 / self.link_diagonal(robot, q) + 1.0 / self.motor_inertia[i])
        return 2.0 * np.sqrt(self.stiffness[i] * M)

    def check_period(self, robot: Robot, q: np.ndarray, dt: float, substeps: int) -> None:
        """Refuse a control period that cannot resolve the fastest joint at the configurations
        q (n,) or (N, n) (Nyquist: dt below pi / omega, two samples per period of the mode),
        and RK4 substeps that cannot integrate it (omega h <= 1, h = dt / substeps: RK4's
        amplitude error per step is below (omega h)^6 / 144; with a damping D, also
        (D / M) h <= 1, M the mode's reduced inertia)."""
        if not self.m:
            return
        w = self.frequencies(robot, q)
        k = int(np.argmax(w))
        name, omega = self.joint_names[self.joints[k]], float(w[k])
        check_sampling(dt, omega, f"joint {name}'s elastic mode", "a softer stiffness", "control.plant.joint_stiffness")
        i = self.joints
        M = 1.0 / (1.0 / self.link_diagonal(robot, q) + 1.0 / self.motor_inertia[i])
        rates = np.maximum(w, self.damping[i] / M)  # an overdamped joint's fast pole: D / M
        k = int(np.argmax(rates))
        need = int(np.ceil(dt * rates[k]))
        if substeps < need:
            raise WorkbenchError(
                f"joint {self.joint_names[i[k]]}'s elastic mode (omega = {w[k]:.4g} rad/s, D / M = "
                f"{self.damping[i[k]] / M[k]:.4g} 1/s) needs substeps >= {need} for RK4 (the larger times "
                f"dt / substeps <= 1 at dt = {dt * 1e3:.4g} ms), got {substeps}",
                "control.plant.substeps",
            )

    def equilibrium(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        """(m,) the motor positions that hold the links at rest at q: ``theta = q + K^-1 g(q)``."""
        i = self.joints
        g = robot.gravity(np.asarray(q, dtype=float))
        return np.asarray(q, dtype=float)[i] + g[i] / self.stiffness[i]

    def energy(self, robot: Robot, q, dq, theta, dtheta) -> float:
        """The kinetic and elastic energy (without gravity's potential) of one state:
        ``1/2 dq^T B_L dq + 1/2 dtheta^T B_m dtheta + 1/2 (theta - q_E)^T K (theta - q_E)``."""
        i = self.joints
        B_L = np.array(ca.DM(self.link_inertia(robot, ca.DM(q))))
        d = np.asarray(theta) - np.asarray(q)[i]
        return float(
            0.5 * dq @ B_L @ dq + 0.5 * self.motor_inertia[i] @ np.asarray(dtheta) ** 2 + 0.5 * self.stiffness[i] @ d**2
        )

    def describe(self) -> dict:
        i = self.joints
        return {
            "elastic_joints": [self.joint_names[j] for j in i],
            "stiffness": self.stiffness[i].tolist(),
            "damping": self.damping[i].tolist(),
            "motor_inertia": self.motor_inertia[i].tolist(),
            "encoders": self.encoders,
        }


def check_sampling(dt: float, omega: float, mode: str, remedy: str, key: str) -> None:
    """Refuse a control period ``dt`` [s] that cannot resolve ``mode`` of ``omega`` [rad/s]
    (Nyquist: dt below pi / omega, two samples per period of the mode), naming ``remedy``."""
    hz = omega / (2 * np.pi)
    if dt > np.pi / omega:
        raise WorkbenchError(
            f"the control period {dt * 1e3:.4g} ms cannot resolve {mode} "
            f"({hz:.4g} Hz, omega = {omega:.4g} rad/s): it needs a period below pi/omega = "
            f"{np.pi / omega * 1e3:.4g} ms (a rate above {2 * hz:.4g} Hz), or {remedy}",
            key,
        )
