"""The :class:`Robot`: CasADi Functions of a chain, with numpy calls that batch.

Every quantity exists twice: as a CasADi ``Function`` in ``robot.fn`` (for use inside
optimization problems) and as a numpy method. A method takes ``(n,)`` inputs for one
state or ``(N, n)`` inputs for N states; batches go through ``Function.map`` and the
zero-copy buffers of :mod:`workbench.batch`, so no Python loop runs over the samples.
One state, after the first call of a method, goes straight to a buffer bound to that
Function (:meth:`BatchFunction.single`, set as the method of the object): a compiled UR5's
mass matrix in 1.8 us from Python, pinocchio's ``crba`` 1.4 us.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import Protocol

import casadi as ca
import numpy as np

from ..batch import BatchFunction, FieldsOnly
from ..errors import WorkbenchError
from .chain import (
    Chain,
    articulated_body_dynamics,
    composite_rigid_body_inertia,
    ee_pose,
    geometric_jacobian,
    joint_frames,
    lagrangian_dynamics,
    newton_euler,
)

_NONE: dict = {}
SHORT = {"fk", "jacobian", "kinematics", "jdot_dq", "mass_matrix", "coriolis", "nonlinear_effects", "gravity"}
SHORT |= {"inverse_dynamics", "forward_dynamics", "regressor"}  # the methods that return _call's result as it is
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


class Functions:
    """CasADi Functions of the robot (inputs and outputs are column vectors/matrices), each
    built when first used (SX, with ``pi`` as numbers so zeros fold away): a plan needs fk
    and J, not the regressor, and a 7-joint arm's full set takes seconds to build.

    ``fk``: q -> T (4x4); ``kinematics``: q -> T, J (6xn), sharing their subexpressions;
    ``jacobian``: q -> J; ``jdot_dq``: q, dq -> dJ dq (6x1); ``mass_matrix``: q -> B (nxn);
    ``coriolis``: q, dq -> C (nxn); ``nonlinear_effects``: q, dq -> C dq + g (n), by
    Newton-Euler with ddq = 0 (what the control loops need); ``gravity``: q -> g (n); ``inverse_dynamics``:
    q, dq, ddq -> tau (n); ``forward_dynamics``: q, dq, tau -> ddq (n), by the
    articulated-body algorithm; ``regressor``:
    q, dq, ddq -> Y (nxp), independent of pi; ``skeleton``: q -> 3x(2n+2) points (base,
    joint origins before and after their motion, end effector).
    """

    def __init__(self, robot: Robot, parametric: bool = False) -> None:
        self._robot = robot
        n = robot.n
        self.q, self.dq, self.ddq, self.tau = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "tau"))
        self.parametric = parametric
        self.pi = ca.SX.sym("pi", robot.pi.size) if parametric else robot.pi

    def _fun(self, name: str, inputs: list, output: ca.SX, names: list[str], out: str) -> ca.Function:
        # dense outputs (numpy buffers are dense) and shared subexpressions eliminated
        if self.parametric:
            inputs, names = [*inputs, self.pi], [*names, "pi"]
        return ca.Function(name, inputs, [ca.densify(ca.cse(output))], names, [out])

    # the expressions, each derived once -----------------------------------------------------

    @cached_property
    def _J(self) -> ca.SX:
        return geometric_jacobian(self._robot.chain, self.q)

    @cached_property
    def _T(self) -> ca.SX:
        return ee_pose(self._robot.chain, self.q)

    @cached_property
    def _tau(self) -> ca.SX:
        return newton_euler(self._robot.chain, self.q, self.dq, self.ddq, self.pi)

    @cached_property
    def _h(self) -> ca.SX:  # C dq + g
        return ca.substitute(self._tau, self.ddq, ca.DM.zeros(self._robot.n))

    @cached_property
    def _g(self) -> ca.SX:
        return ca.substitute(self._h, self.dq, ca.DM.zeros(self._robot.n))

    @cached_property
    def _B(self) -> ca.SX:
        # the composite-rigid-body algorithm: fewer operations than the Jacobian of Newton-Euler
        # in ddq or the Hessian of T (tests compare all three)
        return composite_rigid_body_inertia(self._robot.chain, self.q, self.pi)

    # the Functions ----------------------------------------------------------------------------

    @cached_property
    def fk(self) -> ca.Function:
        return self._fun("fk", [self.q], self._T, ["q"], "T")

    @cached_property
    def kinematics(self) -> ca.Function:
        T, J = ca.cse([self._T, self._J])
        return ca.Function("kinematics", [self.q], [ca.densify(T), ca.densify(J)], ["q"], ["T", "J"])

    @cached_property
    def jacobian(self) -> ca.Function:
        return self._fun("jacobian", [self.q], self._J, ["q"], "J")

    @cached_property
    def jdot_dq(self) -> ca.Function:
        q, dq = self.q, self.dq
        return self._fun("jdot_dq", [q, dq], ca.jtimes(self._J @ dq, q, dq), ["q", "dq"], "Jdot_dq")

    @cached_property
    def mass_matrix(self) -> ca.Function:
        return self._fun("mass_matrix", [self.q], self._B, ["q"], "B")

    @cached_property
    def coriolis(self) -> ca.Function:
        # Christoffel's C from Newton-Euler: C dq = sum_jk Gamma_ijk dq_j dq_k with Gamma
        # symmetric in j, k, so d(C dq)/d dq = 2 C. n sweeps of an O(n) recursion instead of
        # the n^3 Christoffel symbols (the Panda's C: 5,205 CasADi instructions, not 46,367).
        C = 0.5 * ca.jacobian(self._h - self._g, self.dq)
        return self._fun("coriolis", [self.q, self.dq], C, ["q", "dq"], "C")

    @cached_property
    def nonlinear_effects(self) -> ca.Function:
        return self._fun("nonlinear_effects", [self.q, self.dq], self._h, ["q", "dq"], "h")

    @cached_property
    def gravity(self) -> ca.Function:
        return self._fun("gravity", [self.q], self._g, ["q"], "g")

    @cached_property
    def inverse_dynamics(self) -> ca.Function:
        q, dq, ddq = self.q, self.dq, self.ddq
        return self._fun("inverse_dynamics", [q, dq, ddq], self._tau, ["q", "dq", "ddq"], "tau")

    @cached_property
    def forward_dynamics(self) -> ca.Function:
        # Featherstone's articulated-body algorithm, rotors included exactly: O(n) and no
        # symbolic solve (UR5 / Panda: 1,271 / 1,903 instructions, not 1,740 / 3,555 for
        # ca.solve(B, tau - h), which the tests compare it with)
        q, dq, tau = self.q, self.dq, self.tau
        ddq = articulated_body_dynamics(self._robot.chain, q, dq, tau, self.pi)
        return self._fun("forward_dynamics", [q, dq, tau], ddq, ["q", "dq", "tau"], "ddq")

    @cached_property
    def forward_dynamics_call(self) -> ca.Function:
        """``forward_dynamics`` that stays one call node where an SX expression calls it
        (``never_inline``): generated once in C, however often a step evaluates it."""
        f = self.forward_dynamics
        inputs = [self.q, self.dq, self.tau, *([self.pi] if self.parametric else [])]
        names = ["q", "dq", "tau", *(["pi"] if self.parametric else [])]
        return ca.Function("forward_dynamics_call", inputs, [f(*inputs)], names, ["ddq"], {"never_inline": True})

    @cached_property
    def regressor(self) -> ca.Function:
        robot, p = self._robot, self._robot.pi.size
        pi_sym = ca.SX.sym("pi", p)
        Y = ca.jacobian(newton_euler(robot.chain, self.q, self.dq, self.ddq, pi_sym), pi_sym)  # tau is linear in pi
        Y = ca.substitute(Y, pi_sym, ca.DM.zeros(p))
        return self._fun("regressor", [self.q, self.dq, self.ddq], Y, ["q", "dq", "ddq"], "Y")

    @cached_property
    def skeleton(self) -> ca.Function:
        return self._fun("skeleton", [self.q], self._robot._skeleton(self.q), ["q"], "points")


@dataclass(frozen=True)
class Robot(FieldsOnly):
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
    # the numpy calls run the Functions as compiled C (cached on disk): True, or None (the
    # default) where it pays (a library already cached, or a batch that outlasts its
    # compiling); False: interpreted
    compiled: bool | None = None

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

    def with_compiled(self, compiled: bool | None = True) -> Robot:
        """The same robot whose numpy calls (fk, jacobian, mass_matrix, ...) evaluate the
        Functions as C code compiled once and cached (:mod:`workbench.compiled`); the
        symbolic ``fn`` stays SX for building other expressions. False: interpreted always;
        None: compiled where it pays (the default)."""
        return replace(self, compiled=compiled)

    def with_pi(self, pi: np.ndarray) -> Robot:
        """The same robot with other dynamic parameters (payload, estimates, no motors)."""
        pi = np.array(pi, dtype=float)
        if pi.shape != self.pi.shape:
            raise WorkbenchError(f"{self.name}: pi must have shape {self.pi.shape}, got {pi.shape}")
        out = replace(self, pi=pi)
        out.__dict__["_pi_source"] = self.__dict__.get("_pi_source", self)  # shares what pi does not change
        return out

    @cached_property
    def fn(self) -> Functions:
        """The CasADi Functions, each built on first use (:class:`Functions`)."""
        return Functions(self)

    @cached_property
    def parametric_fn(self) -> Functions:
        """The same Functions with the parameters an input, last (``mass_matrix(q, pi)``,
        ``inverse_dynamics(q, dq, ddq, pi)``, ...): code built from them once serves every
        value of pi (a payload, an estimate, a sweep). Fewer zeros fold away: larger. The same
        object for this robot and every copy of it :meth:`with_pi` made (built once for both)."""
        source = self.__dict__.get("_pi_source")
        return source.parametric_fn if source is not None else Functions(self, parametric=True)

    def at(self, pi: ca.SX) -> ModelAt:
        """This robot with its dynamics at the parameters ``pi``, an expression (see :class:`ModelAt`)."""
        return ModelAt(self, pi)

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

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq) dq + g(q), (n,): Newton-Euler with ddq = 0, without forming C."""
        return self._call("nonlinear_effects", q, dq)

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

    def _library_key(self, name: str) -> str:
        """The cache key of a compiled Function: everything its code depends on (the chain,
        pi, kr, the sources that derive the expressions, CasADi, the compiler and flags)."""
        import hashlib
        import pickle
        from pathlib import Path

        from .. import compiled as comp

        base = self.__dict__.get("_library_base")
        if base is None:
            here = Path(__file__).resolve().parent
            sources = b"".join((here / f).read_bytes() for f in ("chain.py", "model.py"))
            data = pickle.dumps((self.chain, self.pi, self.kr)) + sources
            data += " ".join((comp.compiler() or "", *comp.FLAGS, ca.__version__)).encode()
            base = hashlib.sha256(data).hexdigest()
            self.__dict__["_library_base"] = base
        return hashlib.sha256(f"{base}:{name}".encode()).hexdigest()[:24]

    def _call(self, name: str, *args: np.ndarray) -> np.ndarray:
        short = self.__dict__.get("_short", _NONE).get(name)
        if short is not None:  # one state's bound buffer, the general path for anything else
            return short(*args)
        return self._general(name, *args)

    def _evaluator(self, name: str, states: int) -> ca.Function:
        """The Function the numpy call ``name`` of ``states`` states runs: compiled where
        :attr:`compiled` says so (a library in the cache is found by the model's key, without
        building the SX Function), else interpreted."""
        from ..compiled import cached, compiled, pays

        marks = self.__dict__.setdefault("_compiled", {})
        if self.compiled is not False:
            key = self._library_key(name)
            f = cached(name, key)
            if f is None and (self.compiled or pays(getattr(self.fn, name).n_instructions(), states)):
                symbolic = getattr(self.fn, name)
                f = compiled(symbolic, key)
                f = None if f is symbolic else f  # no compiler: interpreted, as compiled() said
            if f is not None:
                marks[name] = True
                return f
        marks[name] = False
        marks[name, "states"] = max(states, marks.get((name, "states"), 0))
        return getattr(self.fn, name)

    def _compile_now(self, name: str, states: int) -> bool:
        """Whether a default robot interpreting ``name`` so far should compile it for a batch of
        ``states`` (larger than any it interpreted: the cost is measured once per size)."""
        marks = self.__dict__.get("_compiled", {})
        if self.compiled is not None or marks.get(name, True) or states <= marks.get((name, "states"), 0):
            return False
        from ..compiled import compiler, pays

        if compiler() is None or not pays(getattr(self.fn, name).n_instructions(), states):
            marks[name, "states"] = states
            return False
        return True

    def _general(self, name: str, *args: np.ndarray) -> np.ndarray:
        arrays = [np.asarray(a, dtype=float) for a in args]
        shape = arrays[0].shape
        if any(a.shape != shape for a in arrays) or len(shape) not in (1, 2) or shape[-1] != self.n:
            got = ", ".join(str(a.shape) for a in arrays)
            raise WorkbenchError(f"{self.name}.{name}: inputs must all be ({self.n},) or (N, {self.n}), got {got}")
        cache = self.__dict__.setdefault("_batch", {})
        states = shape[0] if len(shape) == 2 else 1
        if name not in cache or self._compile_now(name, states):
            cache[name] = BatchFunction(self._evaluator(name, states))
            if self.n > 1:  # a one-joint arm's outputs are reshaped below
                short = cache[name].single(((self.n,),) * len(arrays), partial(self._general, name))
                self.__dict__.setdefault("_short", {})[name] = short
                if name in SHORT:
                    # the method of this object from now on: (n,) arrays go straight to
                    # this thread's bound buffer, anything else here
                    short.__name__, short.__doc__ = name, getattr(type(self), name).__doc__
                    self.__dict__[name] = short
        if shape == (self.n,) and self.n > 1:  # one state (a method looked up before the first call)
            return self.__dict__["_short"][name](*arrays)
        out = cache[name](*arrays, batch=arrays[0].ndim == 2)
        if self.n == 1 and name in MATRICES:  # a one-joint arm's (6, 1) Jacobian is no column vector
            if isinstance(out, tuple):
                return tuple(o[..., None] if i in MATRICES[name] else o for i, o in enumerate(out))
            return out[..., None]
        return out


class _FunctionsAt:
    """``robot.fn`` with every dynamics Function evaluated at given parameters."""

    def __init__(self, functions: Functions, pi: ca.SX) -> None:
        self._functions, self._pi = functions, pi

    def __getattr__(self, name: str):
        f = getattr(self._functions, name)
        if "pi" not in f.name_in():  # kinematics: no parameters
            return f
        return lambda *args: f(*args, self._pi)


class ModelAt:
    """A robot whose dynamics (``fn.mass_matrix``, ``fn.inverse_dynamics``, ...) read the
    parameters from the expression ``pi`` (SX) instead of its numbers: what a law compensates
    with inside a Function that takes pi as an input, so that one compiled Function serves
    every payload. Every other attribute (``n``, ``pi`` the numbers, kinematics) is the
    robot's."""

    def __init__(self, robot: Robot, pi: ca.SX) -> None:
        self._robot = robot
        self.fn = _FunctionsAt(robot.parametric_fn, pi)

    def __getattr__(self, name: str):
        return getattr(self._robot, name)
