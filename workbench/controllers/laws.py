r"""Control laws: each makes a desired joint acceleration y and the model it compensates with.

A law's :class:`Command` is ``(y, B, n, tau)``: the closed-form torque resolver applies
``u = B y + n + tau``, the QP resolver tracks y under the dynamics ``B ddq + n + tau = u``
and the plant's limits. Errors are desired minus actual, ``e = q_d - q``.

* ``inverse_dynamics``: ``y = ddq_d + K_D de + K_P e`` with ``B, n`` of a model
  (:class:`Model`: the true robot, the nominal one without the payload, its diagonal part);
* ``operational_inverse_dynamics``: ``y = J^{-1} (ddx_d + K_D dx~ + K_P x~ - dJ dq)``
  (task x, y, z, phi);
* ``potential`` (built by the potentials stage): operational-space inverse dynamics with
  the acceleration of an artificial potential field;
* ``robust``: inverse dynamics plus the unit-vector term ``w`` (Siciliano et al. 2009,
  Sec. 8.5.3): ``z = D^T Q xi`` with ``xi = [e; de]``, ``Q`` solving the Lyapunov equation
  of the error dynamics (here ``z = (K_P e + K_D de) / 2``, see :meth:`Robust.lyapunov`),
  ``w = rho z / |z|`` outside a boundary layer of width epsilon and ``rho z / epsilon``
  inside;
* ``adaptive`` (Slotine-Li, report Eq. 8-9): ``u = Y_r(q, dq, dq_r, ddq_r) pi_hat + K_D sigma``,
  ``dq_r = dq_d + Lambda e``, ``sigma = dq_r - dq``, ``dpi_hat/dt = K_pi^{-1} Y_r^T sigma``;
  pi_hat is the law's state, started from the model without the payload;
* ``composite`` (elastic joints, Spong's singular-perturbation control): the rigid
  computed torque with the rigid model ``B = B_L + B_m`` plus the fast joint damping
  ``-K_v (dtheta - dq)`` on the motors, which damps the joints' elastic mode and vanishes
  in the rigid limit and at rest (it needs motor and link encoders).

Adding a law is one class here with a ``name``, its gains as fields and ``command``,
registered with ``@CONTROL_LAWS.register``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import WorkbenchError
from ..registry import Registry
from ..robots import Robot
from ..tasks import TaskSpace, task_state

CONTROL_LAWS = Registry("control law")
MODELS = ("nominal", "true", "diagonal")
FEEDBACK = ("link", "motor")


@dataclass(frozen=True)
class ControlState:
    """Symbolic inputs of a law at one control instant: measured ``q, dq`` (n,), the joint
    reference ``q_d, dq_d, ddq_d`` (n,), the task reference ``ref`` (a
    :data:`~workbench.tasks.REFERENCE` split), the measured contact force ``f`` (3,) and the
    law's own state ``xc``."""

    q: ca.SX
    dq: ca.SX
    q_d: ca.SX
    dq_d: ca.SX
    ddq_d: ca.SX
    ref: dict
    f: ca.SX
    xc: ca.SX
    theta: ca.SX | None = None  # (n,) the motors' positions (the links' on rigid joints), when measured
    dtheta: ca.SX | None = None
    tip: ca.SX | None = None  # (k,) the flexible links' tip deflections [m], where a tip sensor reads them
    dtip: ca.SX | None = None  # (k,) their rates [m/s]
    tip_joints: tuple[int, ...] = ()  # the joints that move those links

    @property
    def e(self) -> ca.SX:
        return self.q_d - self.q

    @property
    def de(self) -> ca.SX:
        return self.dq_d - self.dq


@dataclass(frozen=True)
class Command:
    """``u = B y + n + tau``: desired acceleration y (n,), model B (n, n), n (n,), extra torque tau (n,)."""

    y: ca.SX
    B: ca.SX
    n: ca.SX
    tau: ca.SX

    def torque(self) -> ca.SX:
        return self.B @ self.y + self.n + self.tau


def sampled_radius(k_P, k_D, dt: float) -> float:
    r"""The largest spectral radius over the axes of the error dynamics ``dde = -k_D de - k_P e``
    [1/s^2, 1/s] sampled at period ``dt`` [s] with the acceleration held over each period:
    one period maps ``(e, de)`` by ``[[1 - k_P h^2/2, h - k_D h^2/2], [-k_P h, 1 - k_D h]]``.
    Above 1 the sampled loop is unstable, however stable the continuous one (``k_D dt`` past
    about 2)."""
    worst = 0.0
    for kp, kd in zip(np.ravel(k_P), np.ravel(k_D), strict=True):
        h = dt
        A = np.array([[1 - kp * h**2 / 2, h - kd * h**2 / 2], [-kp * h, 1 - kd * h]])
        worst = max(worst, float(np.abs(np.linalg.eigvals(A)).max()))
    return worst


@dataclass(frozen=True)
class Model:
    """The model a law compensates with: ``kind`` "true" (the plant's parameters), "nominal"
    (the robot without the payload) or "diagonal" (the nominal B and C with their
    off-diagonal entries dropped, as the report's Section 6 does); ``scale`` multiplies
    the parameters."""

    kind: str = "nominal"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in MODELS:
            raise WorkbenchError(f"expected one of {', '.join(map(repr, MODELS))}, got {self.kind!r}", "model")
        if not self.scale > 0:
            raise WorkbenchError(f"expected a number > 0, got {self.scale}", "model_scale")

    def pi(self, robot: Robot, plant_pi: np.ndarray) -> np.ndarray:
        return self.scale * (plant_pi if self.kind == "true" else robot.pi)

    def terms(self, model: Robot, q: ca.SX, dq: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(B, n = C dq + g) of ``model`` (the robot with this model's parameters)."""
        if self.kind == "diagonal":
            B = ca.diag(ca.diag(model.fn.mass_matrix(q)))
            C = ca.diag(ca.diag(model.fn.coriolis(q, dq)))
            return B, C @ dq + model.fn.gravity(q)
        return model.fn.mass_matrix(q), model.fn.inverse_dynamics(q, dq, ca.DM.zeros(model.n))


def as_gain(v) -> ca.SX | ca.DM:
    """A gain as CasADi: numbers, or the symbols of a law whose gains are inputs (:meth:`ControlLaw.with_gains`)."""
    return v if isinstance(v, (ca.SX, ca.MX)) else ca.DM(v)


def _vector(value, n: int, key: str, positive: bool = True) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    v = np.full(n, float(v)) if v.ndim == 0 else v
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise WorkbenchError(f"expected a number or a list of {n} numbers, got {np.asarray(value).tolist()}", key)
    if positive and np.any(v <= 0):
        raise WorkbenchError(f"expected numbers > 0, got {v.tolist()}", key)
    return v


@dataclass(frozen=True)
class ControlLaw:
    """Base of the control laws: ``model`` the compensation, gains as fields (checked against
    the robot by :meth:`bind`)."""

    name: ClassVar[str]
    tunable: ClassVar[tuple[str, ...]] = ()  # gains its command reads as CasADi, so they may be symbols
    model: Model = field(default_factory=Model)

    def with_gains(self, values: dict) -> ControlLaw:
        """This law with the gains named in ``tunable`` set to ``values`` (SX of their sizes),
        unchecked: for a Function that takes the gains as inputs (the MPC's compiled QP
        serves every gain of a sweep)."""
        law = object.__new__(type(self))
        law.__dict__.update(self.__dict__ | values)
        return law

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        """The numbers of this law (bound to ``robot``) that its command and state rate read
        and that may be inputs of the loop's Function (:mod:`workbench.controllers.parameters`),
        by name: the ``tunable`` gains, and more for laws that say so. :meth:`with_parameters`
        reads them from symbols."""
        return {k: np.asarray(getattr(self, k), dtype=float) for k in self.tunable}

    def with_parameters(self, values: dict) -> ControlLaw:
        """This law reading the numbers of :meth:`parameters` from ``values`` (SX of their
        shapes); what decides the expression's shape stays a number (``numbers``: this law)."""
        law = self.with_gains(values)
        law.__dict__["numbers"] = self
        return law

    def bind(self, robot: Robot) -> ControlLaw:
        """This law with its gains as arrays of the robot's sizes (raises on a wrong shape)."""
        return self

    @classmethod
    def from_table(cls, t, base: ControlLaw | None = None) -> ControlLaw:
        """This law from its run's table ``t``: each field by its name, read as its annotation
        says (``str``, ``bool``, ``float``: one number, ``tuple[str, ...]``: names, ``Model``:
        ``model`` and ``model_scale``, a gain: a number, a list or the rows of a matrix); keys
        ``t`` does not set come from ``base`` when that is of this class, else the defaults.
        The law checks its values itself (``__post_init__``, ``bind``)."""
        start = base if isinstance(base, cls) else cls()
        values = {}
        for f in fields(cls):
            old, kind = getattr(start, f.name), str(f.type)
            if kind == "Model":
                values[f.name] = Model(t.string("model", old.kind, choices=MODELS), t.number("model_scale", old.scale))
            elif not t.has(f.name):
                values[f.name] = old
            elif kind == "str":
                values[f.name] = t.string(f.name)
            elif kind == "bool":
                values[f.name] = t.boolean(f.name)
            elif kind == "float":
                values[f.name] = t.number(f.name)
            elif kind.startswith("tuple[str"):
                values[f.name] = t.strings(f.name)
            else:  # a gain: a number, a list, or rows of a matrix
                raw = t.data[f.name]
                if isinstance(raw, list) and raw and all(isinstance(r, list) for r in raw):
                    values[f.name] = t.matrix(f.name)
                else:
                    values[f.name] = t.vector(f.name) if isinstance(raw, list) else t.number(f.name)
        return cls(**values)

    def compensation(self, robot: Robot, plant_pi: np.ndarray) -> Robot:
        """The robot with the parameters this law compensates with (``plant_pi``: the true ones)."""
        return robot.with_pi(self.model.pi(robot, plant_pi))

    def state_size(self, robot: Robot) -> int:
        return 0

    def check_measurement(self, elastic) -> None:
        """Raise where the plant's encoders (``elastic``: its elastic joints, or None) do
        not give what this law reads."""

    def for_joints(self, elastic) -> ControlLaw:
        """This law for the plant's elastic joints (``elastic``, or None): a law whose command
        reads their stiffness and motor inertias takes them here; the others stay as they are."""
        return self

    def check_tip(self, flexible) -> None:
        """Raise where this law reads a tip sensor that the plant (``flexible``: its flexible
        links, or None) does not have."""

    def initial_state(self, robot: Robot, model_pi: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """The law's state at the start, at rest at q0 (n,)."""
        return np.zeros(self.state_size(robot))

    def desired_force(self) -> np.ndarray:
        """The force f_d (3,) [N] the environment should exert on the end effector (base frame)."""
        return np.zeros(3)

    def command(self, s: ControlState, model: Robot) -> Command:
        raise NotImplementedError

    def state_rate(self, s: ControlState, model: Robot) -> ca.SX:
        """d xc / dt (integrated at the control rate)."""
        return ca.SX.zeros(0)

    def state_names(self, robot: Robot) -> tuple[str, ...]:
        """Names of the state's entries."""
        return ()

    def logged(self, robot: Robot) -> tuple[str, ...]:
        """Names of the state entries written to sim.csv (adaptive: pi_hat of each adapted one)."""
        return ()

    def gains(self) -> dict:
        out = {}
        for key, value in self.__dict__.items():
            if key == "model":
                out |= {"model": value.kind, "model_scale": value.scale}
            else:
                out[key] = np.asarray(value).tolist() if not isinstance(value, str) else value
        return out


@CONTROL_LAWS.register
@dataclass(frozen=True)
class InverseDynamics(ControlLaw):
    """Computed torque in joint space: the error obeys ``e'' + K_D e' + K_P e = 0`` when the
    model is the plant. ``feedback``: on a plant with elastic joints read by motor and link
    encoders, the positions the law feeds back, the links' ("link") or the motors' ("motor":
    the collocated rigid law of an arm with motor encoders only). ``K_tip`` [N m s/m] (n,):
    on a plant whose flexible links a tip sensor reads, the torque ``-K_tip,j dw_L`` added on
    the joint j that moves each link (a damper against its tip's deflection rate)."""

    name: ClassVar[str] = "inverse_dynamics"
    tunable: ClassVar[tuple[str, ...]] = ("K_P", "K_D")
    K_P: float | np.ndarray = 400.0
    K_D: float | np.ndarray = 40.0
    feedback: str = "link"
    K_tip: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        if self.feedback not in FEEDBACK:
            raise WorkbenchError(f"expected one of {', '.join(map(repr, FEEDBACK))}, got {self.feedback!r}", "feedback")

    def bind(self, robot: Robot) -> InverseDynamics:
        n = robot.n
        gains = {"K_P": _vector(self.K_P, n, "K_P"), "K_D": _vector(self.K_D, n, "K_D")}
        return type(self)(**{**self.__dict__, **gains, "K_tip": _vector(self.K_tip, n, "K_tip", positive=False)})

    def check_tip(self, flexible) -> None:
        K = np.ravel(self.K_tip)
        if not np.any(K):
            return
        if flexible is None or not flexible.tip_sensor:
            raise WorkbenchError(
                "K_tip damps a flexible link by its tip's rate, which only a tip sensor reads: set [control.plant] "
                "tip_sensor = true (and [[control.plant.flexible_links]])",
                "K_tip",
            )
        joints = flexible.joints
        for i in np.flatnonzero(K):
            if int(i) not in joints:
                raise WorkbenchError(f"joint {i + 1} moves no flexible link (K_tip[{i}] = {K[i]:g})", f"K_tip[{i}]")

    def tip_torque(self, s: ControlState, n: int) -> ca.SX:
        r"""``-K_tip,j dw_L`` on each joint j that moves a flexible link (a damper on the hub
        against the rate of the link's tip deflection, which a tip sensor reads), zeros elsewhere."""
        out = ca.SX.zeros(n)
        K = np.broadcast_to(np.asarray(self.K_tip, dtype=float), (n,))
        if not np.any(K):
            return out
        if s.dtip is None:
            raise WorkbenchError("K_tip reads the tip sensor, which this resolver does not predict", "K_tip")
        for i, j in enumerate(s.tip_joints):
            out[j] = -float(K[j]) * s.dtip[i]
        return out

    def check_measurement(self, elastic) -> None:
        if self.feedback == "motor" and (elastic is None or elastic.encoders == "link"):
            why = "the plant's joints are rigid" if elastic is None else "the plant has link encoders only"
            raise WorkbenchError(f"feedback = 'motor' reads the motor encoders, but {why}", "feedback")

    def acceleration(self, s: ControlState) -> ca.SX:
        return s.ddq_d + as_gain(self.K_D) * s.de + as_gain(self.K_P) * s.e

    def command(self, s: ControlState, model: Robot) -> Command:
        B, n = self.model.terms(model, s.q, s.dq)
        return Command(self.acceleration(s), B, n, self.tip_torque(s, model.n))


@CONTROL_LAWS.register
@dataclass(frozen=True)
class Composite(InverseDynamics):
    r"""Spong's composite control of elastic joints: the slow part is the rigid computed
    torque (the model's B is the rigid robot's, links and rotors, which the slow subsystem
    of the singular perturbation is), the fast part a damper ``K_v`` [N m s/rad or N s/m]
    between each motor and its link,

    .. math::
        u = B(q) y + C(q, \dot q) \dot q + g(q) - K_v (\dot\theta - \dot q),

    which adds ``K_v`` to the joints' own damping D: the elastic mode of a joint of
    frequency omega is critically damped near ``K_v = 2 omega / (1/B_L + 1/B_m)``."""

    name: ClassVar[str] = "composite"
    K_v: float | np.ndarray = 10.0

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        return super().parameters(robot) | {"K_v": np.asarray(self.K_v, dtype=float)}

    def bind(self, robot: Robot) -> Composite:
        law = super().bind(robot)
        return replace(law, K_v=_vector(self.K_v, robot.n, "K_v", positive=False))

    def check_measurement(self, elastic) -> None:
        if self.feedback == "motor":
            raise WorkbenchError("the composite law feeds back the links (feedback = 'link')", "feedback")
        if elastic is None or not elastic.m:
            raise WorkbenchError(
                "the composite law controls elastic joints: set [control.plant] joint_stiffness",
                "plant.joint_stiffness",
            )
        if elastic.encoders != "both":
            raise WorkbenchError(
                f"the composite law reads the joints' deflection rate, which {elastic.encoders} encoders alone do not "
                "see: set [control.plant] encoders = 'both'",
                "plant.encoders",
            )
        if np.any(self.K_v < 0):
            raise WorkbenchError(f"expected K_v >= 0, got {np.asarray(self.K_v).tolist()}", "K_v")

    def command(self, s: ControlState, model: Robot) -> Command:
        if s.theta is None:
            raise WorkbenchError(
                "the composite law needs the motors' rates, which this resolver does not predict", "law"
            )
        B, n = self.model.terms(model, s.q, s.dq)
        return Command(self.acceleration(s), B, n, -as_gain(self.K_v) * (s.dtheta - s.dq) + self.tip_torque(s, model.n))


@CONTROL_LAWS.register
@dataclass(frozen=True)
class FeedbackLinearization(ControlLaw):
    r"""Spong's feedback linearization of elastic joints (1987): the link positions are flat
    outputs of relative degree four. From the link dynamics ``B_L(q) ddq + n(q, dq) =
    K (theta - q)`` (no joint damping) the links' acceleration ``f_2(q, dq, theta)``, jerk
    ``f_3 = d f_2 / dt`` (through dtheta) and snap ``q^(4) = a(x) + B_L^-1 K B_m^-1 u``
    (through the motors' ``B_m ddtheta + K (theta - q) = u``) follow by CasADi's
    differentiation of the model, for any number of joints; the command

    .. math::
        u = B_m K^{-1} B_L (v - a), \quad v = \sum_i k_i (q_d^{(i)} - q^{(i)}),
        \quad (s + \omega)^4 = s^4 + k_3 s^3 + k_2 s^2 + k_1 s + k_0

    makes every link's error obey ``e^(4) + k_3 e^(3) + k_2 e^(2) + k_1 e' + k_0 e = 0``, four
    poles at ``-bandwidth`` [rad/s], with an exact model. The reference's jerk and snap are
    taken as zero (a plan gives positions, rates and accelerations): exact for a held target,
    a small forcing along a path. Every joint must be elastic, undamped and read by motor and
    link encoders; a compliant plane is outside the model it inverts."""

    name: ClassVar[str] = "feedback_linearization"
    bandwidth: float = 30.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise WorkbenchError(f"expected a bandwidth > 0 [rad/s], got {self.bandwidth}", "bandwidth")

    def check_measurement(self, elastic) -> None:
        if elastic is None or not elastic.m:
            raise WorkbenchError(
                "feedback linearization controls elastic joints: set [control.plant] joint_stiffness",
                "plant.joint_stiffness",
            )
        if elastic.m != elastic.stiffness.size:
            rigid = [elastic.joint_names[j] for j in np.flatnonzero(~np.isfinite(elastic.stiffness))]
            raise WorkbenchError(
                f"feedback linearization needs every joint elastic (relative degree four): {', '.join(rigid)} is rigid",
                "plant.joint_stiffness",
            )
        if np.any(elastic.damping > 0):
            raise WorkbenchError(
                "feedback linearization inverts undamped joints (damping lowers the relative degree to three): "
                "set [control.plant] joint_damping = 0",
                "plant.joint_damping",
            )
        if elastic.encoders != "both":
            raise WorkbenchError(
                f"feedback linearization reads the links and the motors, which {elastic.encoders} encoders alone "
                "do not: set [control.plant] encoders = 'both'",
                "plant.encoders",
            )

    def for_joints(self, elastic) -> FeedbackLinearization:
        law = object.__new__(type(self))
        law.__dict__.update(self.__dict__ | {"joints": elastic})
        return law

    def gains(self) -> dict:
        return {k: v for k, v in super().gains().items() if k != "joints"}

    def command(self, s: ControlState, model: Robot) -> Command:
        elastic = self.__dict__.get("joints")
        if elastic is None or s.theta is None:
            raise WorkbenchError("feedback linearization needs the motors' positions and rates", "law")
        n = model.n
        K, Bm = ca.DM(elastic.stiffness), ca.DM(elastic.motor_inertia)
        q, dq, theta, dtheta = (ca.SX.sym(k, n) for k in ("q", "dq", "theta", "dtheta"))
        B_L = elastic.link_inertia(model, q)
        f2 = ca.solve(B_L, K * (theta - q) - model.fn.nonlinear_effects(q, dq))
        x = ca.vertcat(q, dq, theta, dtheta)
        f3 = ca.jtimes(f2, x, ca.vertcat(dq, f2, dtheta, ca.DM.zeros(n)))
        a = ca.jtimes(f3, x, ca.vertcat(dq, f2, dtheta, -(K * (theta - q)) / Bm))
        w = self.bandwidth
        k0, k1, k2, k3 = w**4, 4 * w**3, 6 * w**2, 4 * w
        q_d, dq_d, ddq_d = (ca.SX.sym(k, n) for k in ("q_d", "dq_d", "ddq_d"))
        v = -k3 * f3 + k2 * (ddq_d - f2) + k1 * (dq_d - dq) + k0 * (q_d - q)
        u = Bm * ca.mtimes(B_L, v - a) / K
        # differentiated in symbols of its own, then put in terms of the step's inputs (the
        # model's pi may be symbols of the loop's parameters: they stay)
        ins = [q, dq, theta, dtheta, q_d, dq_d, ddq_d]
        tau = ca.substitute([u], ins, [s.q, s.dq, s.theta, s.dtheta, s.q_d, s.dq_d, s.ddq_d])[0]
        return Command(ca.SX.zeros(n), ca.SX.zeros(n, n), tau, ca.SX.zeros(n))


@CONTROL_LAWS.register
@dataclass(frozen=True)
class OperationalInverseDynamics(ControlLaw):
    """Computed torque in operational space, task ``task`` (as many components as joints)."""

    name: ClassVar[str] = "operational_inverse_dynamics"
    tunable: ClassVar[tuple[str, ...]] = ("K_P", "K_D")
    K_P: float | np.ndarray = 400.0
    K_D: float | np.ndarray = 40.0
    task: tuple[str, ...] = ("x", "y", "z", "phi")

    def bind(self, robot: Robot) -> OperationalInverseDynamics:
        space = TaskSpace(self.task)
        if space.m != robot.n:
            raise WorkbenchError(
                f"expected as many task components as joints ({robot.n}), got {list(self.task)}", "task"
            )
        m = space.m
        return type(self)(**{**self.__dict__, "K_P": _vector(self.K_P, m, "K_P"), "K_D": _vector(self.K_D, m, "K_D")})

    def command(self, s: ControlState, model: Robot) -> Command:
        ts = task_state(model, TaskSpace(self.task), s.q, s.dq, s.ref)
        a = ts.ddx_d + as_gain(self.K_D) * ts.de + as_gain(self.K_P) * ts.e - ts.Jdot_dq
        B, n = self.model.terms(model, s.q, s.dq)
        return Command(ca.solve(ts.J, a), B, n, ca.SX.zeros(model.n))


@dataclass(frozen=True)
class PotentialField(ControlLaw):
    """Operational-space inverse dynamics with the desired acceleration of an artificial
    potential field (:func:`workbench.ocp.potentials.task_acceleration`): the end effector
    moves as the field's point mass, ``K_P, K_D`` hold the task components outside the field
    at their reference. The task needs as many components as joints. Built by the
    potentials stage, not a law of ``[control]`` tables (the field has a table of its own)."""

    name: ClassVar[str] = "potential"
    field: object = None
    task: tuple[str, ...] = ("x", "y", "z", "phi")
    K_P: float | np.ndarray = 400.0
    K_D: float | np.ndarray = 40.0

    def bind(self, robot: Robot) -> PotentialField:
        from ..ocp.potentials import check_task

        space = TaskSpace(self.task)
        if space.m != robot.n:
            raise WorkbenchError(
                f"expected as many task components as joints ({robot.n}), got {list(self.task)}", "task"
            )
        if self.field is None:
            raise WorkbenchError("expected a potential field", "field")
        check_task(self.field, space.components)
        m = space.m
        values = {"task": space.components, "K_P": _vector(self.K_P, m, "K_P"), "K_D": _vector(self.K_D, m, "K_D")}
        return type(self)(**{**self.__dict__, **values})

    def gains(self) -> dict:
        f = self.field
        return {
            "terms": len(f.terms),
            "damping": f.damping,
            "mass": f.mass,
            "task": list(self.task),
            "K_P": np.asarray(self.K_P).tolist(),
            "K_D": np.asarray(self.K_D).tolist(),
            "model": self.model.kind,
            "model_scale": self.model.scale,
        }

    def command(self, s: ControlState, model: Robot) -> Command:
        from ..ocp.potentials import task_acceleration

        ts = task_state(model, TaskSpace(self.task), s.q, s.dq, s.ref)
        a = task_acceleration(self.field, self.task, ts, self.K_P, self.K_D) - ts.Jdot_dq
        B, n = self.model.terms(model, s.q, s.dq)
        return Command(ca.solve(ts.J, a), B, n, ca.SX.zeros(model.n))


@CONTROL_LAWS.register
@dataclass(frozen=True)
class Robust(InverseDynamics):
    """Inverse dynamics with an imperfect model plus the unit-vector term of gain ``rho``
    [rad/s^2] and boundary layer ``epsilon`` [rad/s^2, the units of z] (>= 0; 0 is the
    discontinuous law)."""

    name: ClassVar[str] = "robust"
    tunable: ClassVar[tuple[str, ...]] = ()  # its Lyapunov matrix is computed from the gains in numpy
    model: Model = field(default_factory=lambda: Model("diagonal"))
    rho: float = 50.0
    epsilon: float = 0.01

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.rho) and self.rho > 0):
            raise WorkbenchError(f"expected a number > 0, got {self.rho}", "rho")
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0):
            raise WorkbenchError(f"expected a number >= 0, got {self.epsilon}", "epsilon")

    def bind(self, robot: Robot) -> Robust:
        law = super().bind(robot)
        if np.any(law.K_D**2 <= law.K_P):
            raise WorkbenchError(
                "the robust law needs K_D^2 > K_P on every joint (an error dynamics that is not underdamped)", "K_D"
            )
        return law

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        """K_P, K_D, rho, epsilon, and the blocks Q_21, Q_22 of the Lyapunov matrix (computed
        from the gains in numpy, so inputs of their own)."""
        Q21, Q22 = self.lyapunov()
        numbers = {k: np.asarray(getattr(self, k), dtype=float) for k in ("K_P", "K_D", "rho", "epsilon")}
        return numbers | {"Q21": Q21, "Q22": Q22}

    def lyapunov(self) -> tuple[np.ndarray, np.ndarray]:
        r"""(Q_21, Q_22): the lower blocks of Q solving ``H^T Q + Q H = -P`` for the error
        dynamics ``H = [[0, I], [-K_P, -K_D]]``, so that ``z = D^T Q xi = Q_21 e + Q_22 de``.

        ``P = diag(K_P^2, K_D^2 - K_P)`` (positive definite when ``K_D^2 > K_P``). The textbook
        leaves P free; with ``P = I`` z is nearly ``de`` alone, a sliding surface that pulls e
        to zero at a rate of about ``1 / K_D`` per second. This P gives
        ``z = (K_P e + K_D de) / 2`` (half the PD term, an acceleration), so that epsilon and
        rho share units and the surface converges at ``K_P / K_D``.
        """
        from scipy.linalg import solve_continuous_lyapunov

        KP, KD = np.diag(self.K_P), np.diag(self.K_D)
        n = KP.shape[0]
        H = np.block([[np.zeros((n, n)), np.eye(n)], [-KP, -KD]])
        P = np.block([[KP @ KP, np.zeros((n, n))], [np.zeros((n, n)), KD @ KD - KP]])
        Q = solve_continuous_lyapunov(H.T, -P)
        return Q[n:, :n], Q[n:, n:]

    def layer_radius(self, epsilon: float, dt: float) -> float:
        r"""The spectral radius of the error's discrete-time dynamics inside the boundary layer
        at control period ``dt`` [s] (model exact; the acceleration held over the period):
        there ``w = rho z / epsilon`` with ``z = (K_P e + K_D de) / 2`` scales both gains by
        ``1 + a``, ``a = rho / (2 epsilon)``, and one period maps ``(e, de)`` by
        ``[[1 - k_P h^2/2, h - k_D h^2/2], [-k_P h, 1 - k_D h]]``. Above 1 the loop is unstable
        inside the layer: the torques chatter whatever the model."""
        if epsilon <= 0:
            return np.inf  # the discontinuous law: an unbounded gain at z = 0
        a = self.rho / (2 * epsilon)
        return sampled_radius(np.ravel(self.K_P) * (1 + a), np.ravel(self.K_D) * (1 + a), dt)

    def thinnest_layer(self, dt: float) -> float:
        """The smallest epsilon whose boundary layer keeps the loop at period ``dt`` stable
        (:meth:`layer_radius` <= 1), by bisection on a log scale to 1e-12 relative (about 65
        steps, not 200: each run of a sweep reads it)."""
        lo, hi = 1e-12, 1e12
        if self.layer_radius(hi, dt) > 1:
            return np.inf  # the PD alone is unstable at this period
        while hi > lo * (1 + 1e-12):
            mid = np.sqrt(lo * hi)
            lo, hi = (mid, hi) if self.layer_radius(mid, dt) > 1 else (lo, mid)
        return hi

    def unit_vector(self, s: ControlState) -> tuple[ca.SX, ca.SX]:
        """(w, z) of the unit-vector term."""
        Q21, Q22 = (self.Q21, self.Q22) if "Q21" in self.__dict__ else self.lyapunov()
        z = as_gain(Q21) @ s.e + as_gain(Q22) @ s.de
        norm = ca.norm_2(z)
        if self.__dict__.get("numbers", self).epsilon > 0:  # a layer or none: two expressions
            w = ca.if_else(norm >= self.epsilon, self.rho * z / ca.fmax(norm, 1e-300), self.rho * z / self.epsilon)
        else:
            w = ca.if_else(norm > 0, self.rho * z / ca.fmax(norm, 1e-300), 0 * z)
        return w, z

    def command(self, s: ControlState, model: Robot) -> Command:
        B, n = self.model.terms(model, s.q, s.dq)
        w, _ = self.unit_vector(s)
        return Command(self.acceleration(s) + w, B, n, self.tip_torque(s, model.n))


@CONTROL_LAWS.register
@dataclass(frozen=True)
class Adaptive(ControlLaw):
    """Slotine-Li adaptive control. ``adapt``: names of the parameters that adapt (empty:
    all), each with gain ``K_pi`` (a number or one per adapted parameter, > 0); the
    others keep their model value (an infinite gain)."""

    name: ClassVar[str] = "adaptive"
    tunable: ClassVar[tuple[str, ...]] = ("Lambda", "K_D")
    Lambda: float | np.ndarray = 20.0
    K_D: float | np.ndarray = 200.0
    K_pi: float | np.ndarray = 1.0
    adapt: tuple[str, ...] = ()

    def bind(self, robot: Robot) -> Adaptive:
        n = robot.n
        names = self.adapt or robot.pi_names
        for i, name in enumerate(names):
            if name not in robot.pi_names:
                raise WorkbenchError(
                    f"expected names of {robot.name}'s parameters ({', '.join(robot.pi_names)}), got {name!r}",
                    f"adapt[{i}]",
                )
        if len(set(names)) != len(names):
            raise WorkbenchError("each parameter once", "adapt")
        K_pi = np.asarray(self.K_pi, dtype=float)
        if K_pi.ndim == 0:
            K_pi = np.full(len(names), float(K_pi))
        if K_pi.shape != (len(names),) or not np.all(np.isfinite(K_pi)) or np.any(K_pi <= 0):
            raise WorkbenchError(
                f"K_pi must be positive definite: a number > 0 or {len(names)} numbers > 0 (one per adapted "
                f"parameter), got {np.asarray(self.K_pi).tolist()}",
                "K_pi",
            )
        return type(self)(
            model=self.model,
            Lambda=_vector(self.Lambda, n, "Lambda"),
            K_D=_vector(self.K_D, n, "K_D"),
            K_pi=K_pi,
            adapt=tuple(names),
        )

    def parameters(self, robot: Robot) -> dict[str, np.ndarray]:
        """Lambda, K_D and the adaptation's gain on each parameter (1 / K_pi, 0 where it does
        not adapt)."""
        return super().parameters(robot) | {"pi_rate": self.rate_gain(robot)}

    def rate_gain(self, robot: Robot) -> np.ndarray:
        """(p,) the gain of d pi_hat / dt on each parameter of ``robot``: 1 / K_pi of those
        that adapt, 0 for the others."""
        gain = np.zeros(robot.pi.size)
        gain[[robot.pi_names.index(k) for k in self.adapt]] = 1.0 / np.asarray(self.K_pi)
        return gain

    def compensation(self, robot: Robot, plant_pi: np.ndarray) -> Robot:
        """The nominal robot: the estimate pi_hat is the law's state, started from its pi."""
        return robot

    def state_size(self, robot: Robot) -> int:
        return robot.pi.size

    def initial_state(self, robot: Robot, model_pi: np.ndarray, q0: np.ndarray) -> np.ndarray:
        return np.array(model_pi, dtype=float)

    def state_names(self, robot: Robot) -> tuple[str, ...]:
        return robot.pi_names

    def logged(self, robot: Robot) -> tuple[str, ...]:
        return self.adapt

    def _reference(self, s: ControlState) -> tuple[ca.SX, ca.SX, ca.SX]:
        Lam = as_gain(self.Lambda)
        dq_r = s.dq_d + Lam * s.e
        ddq_r = s.ddq_d + Lam * s.de
        return dq_r, ddq_r, dq_r - s.dq

    def command(self, s: ControlState, model: Robot) -> Command:
        dq_r, ddq_r, sigma = self._reference(s)
        a = ca.SX.sym("a", model.n)
        B = ca.jacobian(model.reference_regressor(s.q, s.dq, dq_r, a) @ s.xc, a)  # linear in a: B(q) of pi_hat
        n = model.reference_regressor(s.q, s.dq, dq_r, ca.DM.zeros(model.n)) @ s.xc  # C(q, dq) dq_r + g
        return Command(ddq_r, B, n, as_gain(self.K_D) * sigma)

    def state_rate(self, s: ControlState, model: Robot) -> ca.SX:
        dq_r, ddq_r, sigma = self._reference(s)
        Y = model.reference_regressor(s.q, s.dq, dq_r, ddq_r)
        gain = self.__dict__["pi_rate"] if "pi_rate" in self.__dict__ else self.rate_gain(model)
        return as_gain(gain) * (Y.T @ sigma)
