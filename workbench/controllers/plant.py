r"""The plant: the true robot the controller drives, and its fixed-step integration.

The true robot is the model with a payload rigidly fixed to the end effector, unknown to
the controller. The payload is lumped into the robot's own parameters ``pi`` (for the
SCARA: link 4's entries of Eq. 23), so the plant is ``robot.with_pi(plant_pi)``; a payload
that ``pi`` cannot hold (the SCARA's pi has no first moment off the flange axis) is
refused. On top of the rigid-body model the plant may have viscous and Coulomb friction,
torque saturation at ``tau_max`` and an environment force ``f`` on the end effector:

.. math::
    B(q) \ddot q + C(q, \dot q) \dot q + g(q) = \mathrm{sat}(u) - F_v \dot q
        - F_c \tanh(\dot q / v_c) + J_p^T(q) f.

Coulomb friction is smoothed over ``v_c`` (1e-3 by default) so that the fixed-step
integrator meets no discontinuity. With ``elastic`` joints (:mod:`.elastic`) the plant's
state gains the motor positions and rates of those joints, ``[q; dq; theta; dtheta]``, and
the command drives the motors, which drive the links through the joints' springs. With
``flexible`` links (:mod:`.flexible`) it gains their modal coordinates and rates,
``[q; dq; eta; deta]``, and the end effector sits at the deflected chain's end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..robots import Robot
from ..robots.chain import Chain, newton_euler
from .elastic import ElasticJoints
from .environment import NoContact
from .flexible import FlexibleArm


@dataclass(frozen=True)
class Payload:
    """A rigid body fixed to the end effector: ``mass`` [kg], centre of mass ``offset`` (3,)
    [m] in the end-effector frame, ``inertia`` (3,) [kg m^2] principal moments about its
    centre of mass along the end-effector axes."""

    mass: float = 0.0
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass) and self.mass >= 0):
            raise WorkbenchError(f"expected a mass >= 0 [kg], got {self.mass}", "payload.mass")
        for key in ("offset", "inertia"):
            v = np.asarray(getattr(self, key), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise WorkbenchError(f"expected 3 numbers, got {v.tolist()}", f"payload.{key}")
            object.__setattr__(self, key, v)
        if np.any(self.inertia < 0):
            raise WorkbenchError(f"expected moments >= 0, got {self.inertia.tolist()}", "payload.inertia")

    def standard_parameters(self, ee_offset: np.ndarray) -> np.ndarray:
        """The ten standard parameters (pinocchio's order) of the payload about the frame of
        the joint that carries the end effector, ``ee_offset`` (4, 4) being the end
        effector's pose in that frame."""
        R, p = ee_offset[:3, :3], ee_offset[:3, 3]
        c = R @ self.offset + p
        m = self.mass
        I_o = R @ np.diag(self.inertia) @ R.T + m * (c @ c * np.eye(3) - np.outer(c, c))  # parallel axes
        return np.array([m, *(m * c), I_o[0, 0], I_o[0, 1], I_o[1, 1], I_o[0, 2], I_o[1, 2], I_o[2, 2]])


def payload_pi(robot: Robot, payload: Payload, seed: int = 0) -> np.ndarray:
    """``robot.pi`` with ``payload`` lumped into the parameters of the end-effector body.

    Only parameters that belong to that body alone may change. The result is checked
    against the robot with the payload as a body of its own (inverse dynamics at random
    states): a payload the parameters cannot represent raises.
    """
    chain = robot.chain
    A, ee = chain.body_params, chain.ee_joint
    rotor_columns = {r.inertia for r in chain.rotors if r.inertia >= 0}
    own = [
        c
        for c in range(A.shape[2])
        if np.any(A[ee, :, c]) and not np.any(np.delete(A, ee, axis=0)[:, :, c]) and c not in rotor_columns
    ]
    phi = payload.standard_parameters(chain.ee_offset)
    delta = np.zeros(robot.pi.size)
    if own:
        delta[own] = np.linalg.lstsq(A[ee][:, own], phi, rcond=None)[0]
    pi = robot.pi + delta
    f = _with_payload_body(chain)
    all_pi = np.concatenate([robot.pi, phi])
    rng = np.random.default_rng(seed)
    lumped = robot.parametric_fn.inverse_dynamics  # built once per robot, unlike robot.with_pi(pi)'s
    for _ in range(5):
        x = rng.uniform(-1.5, 1.5, (3, robot.n))
        want = np.array(f(*x, all_pi)).ravel()
        got = np.array(lumped(*x, pi)).ravel()
        if not np.allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(want).max())):
            raise WorkbenchError(
                f"{robot.name}'s parameters pi cannot hold this payload (its offset or inertia): "
                f"torques differ by {np.abs(got - want).max():.3g}; for the SCARA put the centre of mass "
                "on the flange axis (offset [0, 0, z])",
                "payload",
            )
    return pi


_PAYLOAD_BODIES: dict[int, tuple[Chain, ca.Function]] = {}


def _with_payload_body(chain: Chain) -> ca.Function:
    """(q, dq, ddq, [pi; phi]) -> tau of ``chain`` with a payload as ten extra parameters phi
    of its end-effector body: built once per chain (each build is a symbolic Newton-Euler)."""
    if id(chain) not in _PAYLOAD_BODIES:
        extra = np.zeros((chain.n, 10, 10))
        extra[chain.ee_joint] = np.eye(10)
        full = Chain(
            joints=chain.joints,
            body_params=np.concatenate([chain.body_params, extra], axis=2),
            rotors=chain.rotors,
            ee_joint=chain.ee_joint,
            ee_offset=chain.ee_offset,
            gravity=chain.gravity,
        )
        q, dq, ddq = (ca.SX.sym(s, chain.n) for s in ("q", "dq", "ddq"))
        p = ca.SX.sym("pi", full.body_params.shape[2])
        f = ca.Function("tau", [q, dq, ddq, p], [newton_euler(full, q, dq, ddq, p)])
        _PAYLOAD_BODIES[id(chain)] = (chain, f)  # the chain kept alive: its id stays its own
    return _PAYLOAD_BODIES[id(chain)][1]


@dataclass(frozen=True)
class Friction:
    """Viscous ``viscous`` (n,) [N m s/rad] and Coulomb ``coulomb`` (n,) [N m] joint friction,
    the Coulomb term smoothed as ``tanh(dq / smoothing)``."""

    viscous: np.ndarray
    coulomb: np.ndarray
    smoothing: float = 1e-3

    @property
    def on(self) -> bool:
        return bool(np.any(self.viscous) or np.any(self.coulomb))

    def torque(self, dq):
        return ca.DM(self.viscous) * dq + ca.DM(self.coulomb) * ca.tanh(dq / self.smoothing)


@dataclass(frozen=True)
class Plant:
    """The true robot and what acts on it.

    ``robot``: the true robot (payload lumped in); ``friction`` (None: none);
    ``tau_max`` (n,) saturation of the motor torques (None: none); ``noise_q``,
    ``noise_dq``, ``noise_f``: standard deviations of the measured q, dq [rad, m, /s] and
    contact force [N], with ``seed``; ``force_filter``: the time constant [s] of a
    first-order low-pass filter on the force sensor (0: none);
    ``environment``: the end effector's surroundings (a ``force(p, v)`` in the base
    frame); ``substeps``: RK4 steps per control period; ``elastic``: the joints' springs
    (None: a rigid robot); ``flexible``: the flexible links (None: rigid links), built on
    this plant's robot (:meth:`with_flexible`).
    """

    robot: Robot
    payload: Payload = field(default_factory=Payload)
    friction: Friction | None = None
    tau_max: np.ndarray | None = None
    noise_q: float = 0.0
    noise_dq: float = 0.0
    noise_f: float = 0.0
    force_filter: float = 0.0
    seed: int = 0
    environment: object = field(default_factory=NoContact)
    substeps: int = 4
    elastic: ElasticJoints | None = None
    flexible: FlexibleArm | None = None

    def __post_init__(self) -> None:
        if self.flexible is not None and self.m:
            raise WorkbenchError(
                "elastic joints and flexible links together are not modelled: pick one", "flexible_links"
            )
        if self.flexible is not None and not (
            self.flexible.robot.chain is self.robot.chain and np.array_equal(self.flexible.robot.pi, self.robot.pi)
        ):
            raise WorkbenchError("the flexible links are built on another robot than the plant's", "flexible_links")
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise WorkbenchError(f"expected an integer >= 1, got {self.substeps}", "substeps")
        for key in ("noise_q", "noise_dq", "noise_f", "force_filter"):
            if not getattr(self, key) >= 0:
                raise WorkbenchError(f"expected a standard deviation >= 0, got {getattr(self, key)}", key)
        if self.tau_max is not None and not np.all(np.asarray(self.tau_max) > 0):
            raise WorkbenchError(f"expected torques > 0, got {np.asarray(self.tau_max).tolist()}", "tau_max")

    @classmethod
    def with_payload(cls, robot: Robot, payload: Payload, **kwargs) -> Plant:
        """The plant of ``robot`` carrying ``payload`` (lumped into its parameters)."""
        pi = payload_pi(robot, payload) if payload.mass > 0 else robot.pi
        return cls(robot=robot.with_pi(pi), payload=payload, **kwargs)

    @property
    def effects(self) -> list[str]:
        """What is on besides the rigid body (for the summary)."""
        on = []
        if self.payload.mass > 0:
            on.append("payload")
        if self.friction is not None and self.friction.on:
            on.append("friction")
        if self.tau_max is not None:
            on.append("saturation")
        if self.noise_q or self.noise_dq or self.noise_f:
            on.append("noise")
        if self.force_filter:
            on.append("force filter")
        if not isinstance(self.environment, NoContact):
            on.append("contact")
        if self.elastic is not None and self.elastic.m:
            on.append("elastic joints")
        if self.modes:
            on.append("flexible links")
        return on

    def with_flexible(self, links, tip_sensor: bool = False) -> Plant:
        """This plant with the flexible ``links`` (:class:`~.flexible.FlexibleLink`; none:
        rigid), their tips measured for the controller where ``tip_sensor``."""
        from dataclasses import replace

        if tip_sensor and not links:
            raise WorkbenchError(
                "a tip sensor measures a flexible link's tip: set [[control.plant.flexible_links]]", "tip_sensor"
            )
        return replace(self, flexible=FlexibleArm(self.robot, tuple(links), tip_sensor) if links else None)

    @property
    def tips(self) -> int:
        """The tip deflections the controller reads (one per flexible link with a tip sensor)."""
        return len(self.flexible.links) if self.flexible is not None and self.flexible.tip_sensor else 0

    @property
    def modes(self) -> int:
        """The flexible links' modal coordinates (they and their rates are states)."""
        return self.flexible.m if self.flexible is not None else 0

    @property
    def extra(self) -> dict[str, int]:
        """The state's parts after ``[q; dq]``: the motors' (elastic joints) or the modes' (flexible links)."""
        if self.m:
            return {"theta": self.m, "dtheta": self.m}
        if self.modes:
            return {"eta": self.modes, "deta": self.modes}
        return {}

    @property
    def m(self) -> int:
        """The number of elastic joints (their motor positions and rates are states)."""
        return self.elastic.m if self.elastic is not None else 0

    @property
    def state_size(self) -> int:
        """The plant's state ``[q; dq]``, ``[q; dq; theta; dtheta]`` with elastic joints, or
        ``[q; dq; eta; deta]`` with flexible links."""
        return 2 * self.robot.n + 2 * self.m + 2 * self.modes

    def applied(self, u):
        """The torque the motors apply for a command u (saturated where the plant saturates)."""
        if self.tau_max is None:
            return u
        t = ca.DM(self.tau_max)
        return ca.fmin(ca.fmax(u, -t), t)

    def contact(self, q, dq, eta=None, deta=None):
        """(f (3,) on the end effector in the base frame, J_p^T f (n,), and (m,) on the
        modes with flexible links, given eta, deta)."""
        if eta is not None:
            if isinstance(self.environment, NoContact):
                return ca.DM.zeros(3), ca.DM.zeros(self.robot.n + self.modes)
            X = ca.vertcat(q, eta)
            p, Jp = self.flexible.functions["ee_point"](X)
            f = self.environment.force(p, Jp @ ca.vertcat(dq, deta))
            return f, Jp.T @ f
        T, J = self.robot.fn.kinematics(q)
        Jp = J[:3, :]
        f = self.environment.force(T[:3, 3], Jp @ dq)
        return f, Jp.T @ f

    def acceleration(self, q, dq, tau, split: bool = False):
        """ddq of the plant under the applied torque ``tau``, and the contact force f.
        ``split``: the forward dynamics as a call of one Function (see :meth:`rk4`)."""
        f, tau_f = self.contact(q, dq)
        rhs = tau + tau_f
        if self.friction is not None and self.friction.on:
            rhs = rhs - self.friction.torque(dq)
        fd = self.robot.fn.forward_dynamics_call if split else self.robot.fn.forward_dynamics
        return fd(q, dq, rhs), f

    def dynamics(self, x, tau, split: bool = False):
        """(dx/dt, ddq, f) of the plant's state x (:attr:`state_size`) under the applied
        torque ``tau`` (n,): the rigid robot's, or Spong's elastic-joint model. ``split``:
        the rigid forward dynamics as a call of one Function (see :meth:`rk4`)."""
        n = self.robot.n
        if self.modes:
            return self._flexible_dynamics(x, tau, split)
        if not self.m:
            ddq, f = self.acceleration(x[:n], x[n : 2 * n], tau, split)
            return ca.vertcat(x[n : 2 * n], ddq), ddq, f
        e, m = self.elastic, self.m
        i = [int(j) for j in e.joints]
        q, dq, th, dth = x[:n], x[n : 2 * n], x[2 * n : 2 * n + m], x[2 * n + m :]
        z = ca.DM(e.stiffness[i]) * (th - q[i]) + ca.DM(e.damping[i]) * (dth - dq[i])  # the springs' torque
        S = ca.DM(e.select())
        f, tau_f = self.contact(q, dq)
        tau_link = tau + S.T @ (z - S @ tau)  # the springs drive the elastic joints, the motors the others
        motor_tau = S @ tau
        if self.friction is not None and self.friction.on:
            F = self.friction.torque(dq + S.T @ (dth - S @ dq))  # at the motors' rate on the elastic joints
            tau_link = tau_link - (F - S.T @ (S @ F))
            motor_tau = motor_tau - S @ F
        h = self.robot.fn.nonlinear_effects(q, dq)
        ddq = ca.solve(e.link_inertia(self.robot, q), tau_link + tau_f - h)
        ddth = (motor_tau - z) / ca.DM(e.motor_inertia[i])
        return ca.vertcat(dq, ddq, dth, ddth), ddq, f

    def _flexible_dynamics(self, x, tau, split: bool):
        n, k = self.robot.n, self.modes
        q, dq, eta, deta = x[:n], x[n : 2 * n], x[2 * n : 2 * n + k], x[2 * n + k :]
        rhs = tau
        if self.friction is not None and self.friction.on:
            rhs = rhs - self.friction.torque(dq)
        f, Qf = self.contact(q, dq, eta, deta)
        X, dX = ca.vertcat(q, eta), ca.vertcat(dq, deta)
        forward = self.flexible.forward_call if split else self.flexible.functions["forward"]
        if isinstance(self.environment, NoContact):
            ddX = forward(X, dX, rhs)
        else:  # the contact's generalized force on the modes too: the joints' rows carry Q_f[:n]
            fwd_q = forward(X, dX, rhs + Qf[:n])
            M = self.flexible.functions["mass"](X)
            ddX = fwd_q + ca.solve(M, ca.vertcat(ca.SX.zeros(n), Qf[n:]))
        return ca.vertcat(dq, ddX[:n], deta, ddX[n:]), ddX[:n], f

    def rk4(self, x, tau, dt: float, split: bool = False):
        """The state (:attr:`state_size`) after ``dt`` under the constant applied torque
        ``tau`` (``substeps`` classical Runge-Kutta steps). ``split``: the 4 x ``substeps``
        forward dynamics stay calls of one Function instead of being expanded in place: the
        same numbers, C code a tenth the size (a Panda's step compiles in about 1 s, not
        15-30 s) and a few per cent slower compiled; interpreted, the calls cost more than
        they save."""

        def rate(x):
            return self.dynamics(x, tau, split)[0]

        h = dt / self.substeps
        for _ in range(self.substeps):
            k1 = rate(x)
            k2 = rate(x + h / 2 * k1)
            k3 = rate(x + h / 2 * k2)
            k4 = rate(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    def cvodes(self, dt: float, tol: float = 1e-12) -> ca.Function:
        """(x0, tau) -> x after ``dt``: the same plant integrated by CVODES (variable step,
        tolerance ``tol``), the reference the fixed-step result is checked against."""
        n = self.robot.n
        x, tau = ca.SX.sym("x", self.state_size), ca.SX.sym("tau", n)
        ode = self.dynamics(x, tau)[0]
        opts = {"abstol": tol, "reltol": tol, "max_num_steps": 100000}
        return ca.integrator("plant", "cvodes", {"x": x, "p": tau, "ode": ode}, 0.0, dt, opts)

    def noise(self, N: int) -> np.ndarray:
        """(N, 2n + 3) measurement noise on [q, dq, f], seeded (zeros without noise)."""
        n = self.robot.n
        out = np.zeros((N, 2 * n + 3))
        if self.noise_q or self.noise_dq or self.noise_f:
            rng = np.random.default_rng(self.seed)
            out[:, :n] = rng.normal(0.0, self.noise_q, (N, n)) if self.noise_q else 0.0
            out[:, n : 2 * n] = rng.normal(0.0, self.noise_dq, (N, n)) if self.noise_dq else 0.0
            out[:, 2 * n :] = rng.normal(0.0, self.noise_f, (N, 3)) if self.noise_f else 0.0
        return out

    def force_sensor(self, f_raw, f_filtered, dt: float):
        """(reading the controller sees, next filter state) of the force sensor."""
        if not self.force_filter:
            return f_raw, f_filtered
        alpha = 1.0 - np.exp(-dt / self.force_filter)  # exact for a held input
        return f_filtered, f_filtered + alpha * (f_raw - f_filtered)
