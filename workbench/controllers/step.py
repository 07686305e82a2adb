r"""The controller and its step: the one place a control period's torque command is derived.

A :class:`Controller` (a law, a torque resolver, the model robot and its limits) builds its
:class:`ControllerStep` once, from

* ``x``: the measured state, the law's state and the force sensor's reading, ``[q; dq; xc; f]``
  (:func:`step_inputs`), and on a plant with elastic joints read by motor and link encoders,
  the motors' ``[theta; dtheta]`` of those joints last;
* ``r``: the reference window, W rows of ``[q_d; dq_d; ddq_d; task reference]``
  (:func:`reference_row`; W = the resolver's ``window``, 1 for every law and resolver today),

to ``y = [tau; xc_next]`` (:func:`step_outputs`): the torque command and the law's state one
period on. A closed-form resolver makes it one CasADi Function; a QP resolver a
:class:`~workbench.ocp.stepping.QPStep` whose QP gives the decision z and whose
``advance(x, r, z)`` gives y. The simulator composes it with the plant's integrator
(:mod:`workbench.controllers.sim`), ``workbench codegen`` exports it as C, and the live page
runs the simulator's composition of it: all three apply the same expressions.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from ..ocp.limits import PositionLimit, TorqueLimit, VelocityLimit
from ..ocp.resolution import ResolverContext, qp_terms
from ..ocp.stepping import QPStep
from ..robots import Limits, Robot
from ..tasks import REFERENCE, Layout, reference_names
from .laws import ControlLaw, ControlState
from .parameters import Parameters
from .resolvers import ClosedForm, TorqueResolver


def step_inputs(n: int, nc: int, m: int = 0, tips: int = 0) -> Layout:
    """x of a controller step: the measured joints, the law's state, the force reading [N]
    (and the measured motor positions and rates of m elastic joints, or the tip deflections
    [m] and rates of the flexible links a tip sensor measures)."""
    parts = {"theta": m, "dtheta": m} if m else {}
    parts |= {"tip": tips, "dtip": tips} if tips else {}
    return Layout(q=n, dq=n, xc=nc, f=3, **parts)


def reference_row(n: int) -> Layout:
    """One row of a controller step's reference window."""
    return Layout(q_d=n, dq_d=n, ddq_d=n, ref=REFERENCE.size)


def step_outputs(n: int, nc: int) -> Layout:
    """y of a controller step: the torque command and the law's next state."""
    return Layout(tau=n, xc_next=nc)


@dataclass(frozen=True)
class ControllerStep:
    """A controller's step, built once: ``x`` (:func:`step_inputs`), ``r`` (``window`` rows
    of :func:`reference_row`), ``y`` (:func:`step_outputs`); ``function`` (x, r) -> (tau,
    xc_next) for a closed form, else ``qp`` (terms(x, r), advance(x, r, z) -> (y, z)) with
    the QP's ``decision`` layout."""

    x: Layout
    r: Layout
    window: int
    y: Layout
    function: ca.Function | None = None
    qp: QPStep | None = None
    decision: Layout | None = None
    mpc: Any = None  # a stateful resolver's numeric step (x, r) -> (tau, xc_next): workbench.controllers.mpc
    elastic_joints: tuple[int, ...] = ()  # the joints of x's theta part (motor encoders beside the links')
    tip_joints: tuple[int, ...] = ()  # the joints that move the links of x's tip part (a tip sensor)
    parameters: Parameters | None = None  # numbers read from a third input p (function (x, r, p); qp's x is [x; p])

    def names(self, joints: tuple[str, ...], xc_names: tuple[str, ...]) -> dict[str, list[str]]:
        """The name of every entry of x, r and y (codegen's layout.json)."""
        ref = reference_names()
        row = [f"{k}_{j}" for k in ("q_d", "dq_d", "ddq_d") for j in joints] + ref
        window = row if self.window == 1 else [f"{name}@{w}" for w in range(self.window) for name in row]
        xc = [f"xc[{name}]" for name in xc_names]
        m = self.x.sizes.get("theta", 0)
        elastic = self.elastic_joints[:m]
        motors = [f"{k}_{joints[j]}" for k in ("theta", "dtheta") for j in elastic]
        motors += [f"{k}_{joints[j]}" for k in ("tip", "dtip") for j in self.tip_joints]
        return {
            "x": [f"q_{j}" for j in joints] + [f"dq_{j}" for j in joints] + xc + ["f_x", "f_y", "f_z"] + motors,
            "r": window,
            "tau": [f"tau_{j}" for j in joints],
            "xc_next": xc,
        }


@dataclass(frozen=True)
class Controller:
    """What the controller knows and does: ``robot`` (the model without the payload), the
    ``law``, the torque ``resolver`` and the ``limits`` a QP resolver keeps (default: the
    robot's)."""

    robot: Robot
    law: ControlLaw
    resolver: TorqueResolver = field(default_factory=ClosedForm)
    limits: Limits | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", self.law.bind(self.robot))

    def memory(self) -> int:
        """Entries a stateful resolver (MPC: its warm start) keeps after the law's state in xc."""
        return self.resolver.memory(self.robot.n) if getattr(self.resolver, "stateful", False) else 0

    def state_size(self) -> int:
        """The size of the controller's state xc: the law's, then the resolver's memory."""
        return self.law.state_size(self.robot) + self.memory()

    def window(self, dt: float) -> int:
        """The reference rows the step reads at control period ``dt``."""
        at = getattr(self.resolver, "window_at", None)
        return at(dt) if at else self.resolver.window

    def model(self, plant) -> Robot:
        """The robot with the parameters the law compensates with (``plant``: the true one,
        for a law whose model is the truth)."""
        return self.law.compensation(self.robot, plant.robot.pi)

    def model_pi(self, plant) -> np.ndarray:
        return self.model(plant).pi

    def limit_objects(self) -> tuple:
        """The limits a QP resolver keeps, as the objects its context takes: the torque, then
        the joint positions (approached at the resolver's ``position_gain``) and rates."""
        lim = self.limits or self.robot.limits
        gain = getattr(self.resolver, "position_gain", 0.5)
        return (TorqueLimit(lim.tau_max), PositionLimit(lim.q_min, lim.q_max, gain), VelocityLimit(lim.dq_max))

    def step(self, dt: float, plant, parameters: Parameters | None = None) -> ControllerStep:
        """The step at control period ``dt`` [s]; ``plant`` gives the true parameters (for a
        law that compensates with them) and the environment (for a QP's contact-force bound).
        ``parameters`` (:func:`workbench.controllers.parameters.of`, a closed-form or QP
        resolver): the law's gains and the model's pi read from an input p, not folded in."""
        robot, law, resolver = self.robot, self.law, self.resolver
        n, nc_law, nc = robot.n, law.state_size(robot), self.state_size()
        elastic = getattr(plant, "elastic", None)
        m = elastic.measured if elastic is not None else 0
        joints = tuple(int(j) for j in elastic.joints) if m else ()
        flexible = getattr(plant, "flexible", None)
        tip_joints = flexible.joints if flexible is not None and flexible.tip_sensor else ()
        X, R, Y = step_inputs(n, nc, m, len(tip_joints)), reference_row(n), step_outputs(n, nc)
        W = self.window(dt)
        x, r = ca.SX.sym("x", X.size), ca.SX.sym("r", R.size * W)
        xs = X.split(x)

        def state_of(q, dq, row, p) -> ControlState:  # the law's inputs at a state and a reference row (p = [xc; f])
            ref = R.split(row)
            return ControlState(
                q=q,
                dq=dq,
                q_d=ref["q_d"],
                dq_d=ref["dq_d"],
                ddq_d=ref["ddq_d"],
                ref=REFERENCE.split(ref["ref"]),
                f=p[nc_law:],
                xc=p[:nc_law],
            )

        s = state_of(xs["q"], xs["dq"], r[: R.size], ca.vertcat(xs["xc"][:nc_law], xs["f"]))
        if m:  # the motors' positions and rates, the links' on the rigid joints
            S = ca.DM(elastic.select())
            s = replace(s, theta=s.q + S.T @ (xs["theta"] - S @ s.q), dtheta=s.dq + S.T @ (xs["dtheta"] - S @ s.dq))
            if getattr(law, "feedback", "link") == "motor":  # the law closes its loop on the motors
                s = replace(s, q=s.theta, dq=s.dtheta)
        if tip_joints:
            s = replace(s, tip=xs["tip"], dtip=xs["dtip"], tip_joints=tip_joints)
        law.check_measurement(elastic)
        law.check_tip(flexible)
        law = law.for_joints(elastic)
        model = self.model(plant)
        stateful = getattr(resolver, "stateful", False)
        p = parameters.symbol() if parameters is not None and not stateful else None
        if p is not None:
            law, model = parameters.law(law, p), parameters.model(model, p)
        command = law.command(s, model)
        xc_next = s.xc + dt * law.state_rate(s, model) if nc_law else s.xc
        ctx = ResolverContext(
            q=s.q,
            dq=s.dq,
            dt=dt,
            model=model,
            order=2,
            limits=self.limit_objects(),
            reference=ca.reshape(r, R.size, W).T,
            environment=plant.environment,
            command=command,
        )
        if stateful:  # MPC: the warm start rides in xc after the law's state (its own parameter inputs)
            from .mpc import build_step

            mpc = build_step(resolver, ctx, law, x, r, X, R, xc_next, state_of)
            return ControllerStep(X, R, W, Y, mpc=mpc, elastic_joints=joints, tip_joints=tip_joints)
        if not resolver.runs_as_qp:
            tau = resolver.closed_form(ctx)
            ins, names = ([x, r], ["x", "r"]) if p is None else ([x, r, p], ["x", "r", "p"])
            f = ca.Function("control_step", ins, [ca.densify(tau), ca.densify(xc_next)], names, ["tau", "xc_next"])
            return ControllerStep(
                X,
                R,
                W,
                Y,
                function=f,
                elastic_joints=joints,
                tip_joints=tip_joints,
                parameters=parameters if p is not None else None,
            )
        layout, qp = qp_terms(resolver, ctx)
        z = ca.SX.sym("z", layout.size)
        y = ca.vertcat(z[layout[resolver.output]], xc_next)
        qp_step = QPStep.build(x if p is None else ca.vertcat(x, p), r, qp, z, y, z, ("y", "decision"))
        return ControllerStep(
            X,
            R,
            W,
            Y,
            qp=qp_step,
            decision=layout,
            elastic_joints=joints,
            tip_joints=tip_joints,
            parameters=parameters if p is not None else None,
        )
