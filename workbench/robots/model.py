"""The :class:`Robot`: CasADi Functions of a chain, with numpy calls that batch.

Every quantity exists twice: as a CasADi ``Function`` in ``robot.fn`` (for use inside
optimization problems) and as a numpy method. A method takes ``(n,)`` inputs for one
state or ``(N, n)`` inputs for N states; batches go through ``Function.map`` and the
zero-copy buffers of :mod:`workbench.batch`, so no Python loop runs over the samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Protocol

import casadi as ca
import numpy as np

from ..batch import BatchFunction
from ..errors import WorkbenchError
from .chain import Chain, ee_pose, geometric_jacobian, joint_frames, lagrangian_dynamics, newton_euler

MATRICES = {"jacobian": (0,), "kinematics": (1,), "mass_matrix": (0,), "coriolis": (0,)}  # outputs with n columns


@dataclass(frozen=True)
class Limits:
    """Joint limits, (n,) each: position [rad or m], velocity, acceleration, torque/force."""

    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    tau_max: np.ndarray


class AnalyticIK(Protocol):
    """A closed-form inverse kinematics a robot may have (the SCARA's): q from the task
    components ``task`` of a pose, symbolic, in batch and for one point."""

    task: tuple[str, ...]

    def expression(self, p, phi, elbow: int = 1): ...

    def solve(self, P: np.ndarray, phi: np.ndarray, elbow: int = 1) -> tuple[np.ndarray, np.ndarray]: ...

    def point(self, p: np.ndarray, phi: float = 0.0, elbow: int = 1, key: str | None = None) -> np.ndarray: ...


@dataclass(frozen=True)
class Functions:
    """CasADi Functions of the robot (inputs and outputs are column vectors/matrices)."""

    fk: ca.Function  # q -> T (4x4)
    kinematics: ca.Function  # q -> T (4x4), J (6xn), sharing their subexpressions
    jacobian: ca.Function  # q -> J (6xn)
    jdot_dq: ca.Function  # q, dq -> dJ dq (6x1)
    mass_matrix: ca.Function  # q -> B (nxn)
    coriolis: ca.Function  # q, dq -> C (nxn)
    gravity: ca.Function  # q -> g (n)
    inverse_dynamics: ca.Function  # q, dq, ddq -> tau (n)
    forward_dynamics: ca.Function  # q, dq, tau -> ddq (n)
    regressor: ca.Function  # q, dq, ddq -> Y (nxp), independent of pi
    skeleton: ca.Function  # q -> 3x(2n+2) points base, joint origins before/after motion, ee


@dataclass(frozen=True)
class Robot:
    """A manipulator: kinematics, dynamics with motors, regressor and parameters ``pi``.

    ``kr``: (n,) gear ratios (1 where a joint has no motor model); ``analytic_ik``: a
    closed-form inverse kinematics where the robot has one (None otherwise); ``info``:
    model data worth showing a user (link lengths, where parameters come from).
    """

    name: str
    chain: Chain
    pi: np.ndarray
    pi_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    limits: Limits
    kr: np.ndarray
    analytic_ik: AnalyticIK | None = None
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.chain.n

    @property
    def joint_kinds(self) -> tuple[str, ...]:
        return tuple(j.kind for j in self.chain.joints)

    @property
    def link_lengths(self) -> tuple[float, ...] | None:
        """Link lengths [m] where the model has them (the SCARA's a1, a2)."""
        return self.info.get("link_lengths")

    def with_pi(self, pi: np.ndarray) -> Robot:
        """The same robot with other dynamic parameters (payload, estimates, no motors)."""
        pi = np.array(pi, dtype=float)
        if pi.shape != self.pi.shape:
            raise WorkbenchError(f"{self.name}: pi must have shape {self.pi.shape}, got {pi.shape}")
        return replace(self, pi=pi)

    @cached_property
    def ik(self):
        """The closed-form IK where the robot has one, else a numerical one on the task its
        joints can hold (:class:`~workbench.ocp.numerical_ik.NumericalIK`): same interface."""
        if self.analytic_ik is not None:
            return self.analytic_ik
        from ..ocp.numerical_ik import NumericalIK

        return NumericalIK(self)

    @cached_property
    def fn(self) -> Functions:
        """Build the CasADi Functions once (SX), with ``pi`` as numbers so zeros fold away."""
        n, p = self.n, self.pi.size
        q, dq, ddq, tau = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "tau"))
        pi_sym = ca.SX.sym("pi", p)
        J = geometric_jacobian(self.chain, q)
        T = ee_pose(self.chain, q)
        tau_id = newton_euler(self.chain, q, dq, ddq, self.pi)
        h = ca.substitute(tau_id, ddq, ca.DM.zeros(n))  # C dq + g
        g = ca.substitute(h, dq, ca.DM.zeros(n))
        B = ca.jacobian(tau_id, ddq)  # fewer operations than the Hessian of T; tests compare both
        # Christoffel's C from Newton-Euler: C dq = sum_jk Gamma_ijk dq_j dq_k with Gamma
        # symmetric in j, k, so d(C dq)/d dq = 2 C. n sweeps of an O(n) recursion instead of
        # the n^3 Christoffel symbols (the Panda's C: 5,205 CasADi instructions, not 46,367).
        C = 0.5 * ca.jacobian(h - g, dq)
        Y = ca.jacobian(newton_euler(self.chain, q, dq, ddq, pi_sym), pi_sym)  # exact: tau is linear in pi
        Y = ca.substitute(Y, pi_sym, ca.DM.zeros(p))

        def fun(name: str, inputs: list, output: ca.SX, names: list[str], out: str) -> ca.Function:
            # dense outputs (numpy buffers are dense) and shared subexpressions eliminated
            return ca.Function(name, inputs, [ca.densify(ca.cse(output))], names, [out])

        return Functions(
            fk=fun("fk", [q], T, ["q"], "T"),
            kinematics=ca.Function("kinematics", [q], [ca.densify(e) for e in ca.cse([T, J])], ["q"], ["T", "J"]),
            jacobian=fun("jacobian", [q], J, ["q"], "J"),
            jdot_dq=fun("jdot_dq", [q, dq], ca.jtimes(J @ dq, q, dq), ["q", "dq"], "Jdot_dq"),
            mass_matrix=fun("mass_matrix", [q], B, ["q"], "B"),
            coriolis=fun("coriolis", [q, dq], C, ["q", "dq"], "C"),
            gravity=fun("gravity", [q], g, ["q"], "g"),
            inverse_dynamics=fun("inverse_dynamics", [q, dq, ddq], tau_id, ["q", "dq", "ddq"], "tau"),
            forward_dynamics=fun("forward_dynamics", [q, dq, tau], ca.solve(B, tau - h), ["q", "dq", "tau"], "ddq"),
            regressor=fun("regressor", [q, dq, ddq], Y, ["q", "dq", "ddq"], "Y"),
            skeleton=fun("skeleton", [q], self._skeleton(q), ["q"], "points"),
        )

    @cached_property
    def reference_regressor(self) -> ca.Function:
        r"""(q, dq, dq_r, ddq_r) -> Y_r (n, p) with ``Y_r pi = B(q) ddq_r + C(q, dq) dq_r + g(q)``.

        The regressor of Slotine and Li's adaptive law (report Eq. 8): C is the Christoffel
        matrix (so that dB - 2C stays skew-symmetric, which the law's Lyapunov proof needs),
        and C, B and g are linear in ``pi``, so Y_r is their exact Jacobian. With
        ``dq_r = dq`` and ``ddq_r = ddq`` it is the regressor of ``fn.regressor``. Built on
        first use: adaptive control is its only user.
        """
        n, p = self.n, self.pi.size
        q, dq, dq_r, ddq_r = (ca.SX.sym(s, n) for s in ("q", "dq", "dq_r", "ddq_r"))
        pi_sym = ca.SX.sym("pi", p)
        dyn = lagrangian_dynamics(self.chain, q, dq, pi_sym)
        Y = ca.jacobian(dyn.B @ ddq_r + dyn.C @ dq_r + dyn.g, pi_sym)
        Y = ca.densify(ca.cse(ca.substitute(Y, pi_sym, ca.DM.zeros(p))))
        return ca.Function("reference_regressor", [q, dq, dq_r, ddq_r], [Y], ["q", "dq", "dq_r", "ddq_r"], ["Y_r"])

    def _skeleton(self, q: ca.SX) -> ca.SX:
        frames = joint_frames(self.chain, q)
        points = [ca.SX.zeros(3)]
        for j, joint in enumerate(self.chain.joints):
            parent = ca.SX.eye(4) if joint.parent < 0 else frames[joint.parent]
            points += [(parent @ ca.SX(joint.placement))[:3, 3], frames[j][:3, 3]]
        points.append(ee_pose(self.chain, q)[:3, 3])
        return ca.horzcat(*points)

    # numpy interface ---------------------------------------------------------------

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector pose in the base frame: (4, 4), or (N, 4, 4) for q of shape (N, n)."""
        return self._call("fk", q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6, n), linear rows first, base frame; (N, 6, n) in batch."""
        return self._call("jacobian", q)

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(fk(q), jacobian(q))`` from one evaluation (they share their trigonometry)."""
        return self._call("kinematics", q)

    def jdot_dq(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """dJ/dt dq (6,), the velocity-product term of the end-effector acceleration."""
        return self._call("jdot_dq", q, dq)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix B(q), (n, n), motors included."""
        return self._call("mass_matrix", q)

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Christoffel-symbol matrix C(q, dq), (n, n): dB/dt - 2C is skew-symmetric."""
        return self._call("coriolis", q, dq)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q), (n,)."""
        return self._call("gravity", q)

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """tau = B ddq + C dq + g, (n,)."""
        return self._call("inverse_dynamics", q, dq, ddq)

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ddq = B^-1 (tau - C dq - g), (n,)."""
        return self._call("forward_dynamics", q, dq, tau)

    def regressor(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Y with Y pi = B ddq + C dq + g, (n, p)."""
        return self._call("regressor", q, dq, ddq)

    def skeleton(self, q: np.ndarray) -> np.ndarray:
        """Points to draw the arm as a polyline, (2n+2, 3): base, each joint's origin
        before and after its own motion, end effector (a tree is drawn as one path)."""
        return self._call("skeleton", q).T if np.ndim(q) == 1 else self._call("skeleton", q).transpose(0, 2, 1)

    def _call(self, name: str, *args: np.ndarray) -> np.ndarray:
        arrays = [np.asarray(a, dtype=float) for a in args]
        shapes = {a.shape for a in arrays}
        if len(shapes) != 1 or arrays[0].ndim not in (1, 2) or arrays[0].shape[-1] != self.n:
            got = ", ".join(str(a.shape) for a in arrays)
            raise WorkbenchError(f"{self.name}.{name}: inputs must all be ({self.n},) or (N, {self.n}), got {got}")
        cache = self.__dict__.setdefault("_batch", {})
        if name not in cache:
            cache[name] = BatchFunction(getattr(self.fn, name))
        out = cache[name](*arrays, batch=arrays[0].ndim == 2)
        if self.n == 1 and name in MATRICES:  # a one-joint arm's (6, 1) Jacobian is no column vector
            if isinstance(out, tuple):
                return tuple(o[..., None] if i in MATRICES[name] else o for i, o in enumerate(out))
            return out[..., None]
        return out
