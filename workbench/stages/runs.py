"""The runs stages read from their tables, and the readers the IK, control and potentials
stages share: an IK run (a scheme, or the offline NLP) and a closed-loop run (a controller and
the plant's integrator), their resolvers, limits, plant and environment, and sim.csv's
columns. Here so that no stage imports another."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..controllers import (
    interaction,  # noqa: F401 (registers the interaction laws)
    mpc,  # noqa: F401 (registers the MPC torque resolver)
)
from ..controllers.elastic import ENCODERS, ElasticJoints
from ..controllers.environment import CompliantPlane, NoContact, Planes
from ..controllers.flexible import FlexibleLink, flexible_link
from ..controllers.laws import CONTROL_LAWS, ControlLaw
from ..controllers.plant import Friction, Payload, Plant
from ..controllers.resolvers import TORQUE_RESOLVERS, ClosedForm, TorqueResolver
from ..controllers.shaping import ZVShaper
from ..controllers.sim import INTEGRATORS, Reference, SimLog, simulate
from ..controllers.step import Controller
from ..ocp.ik import IKResult, Scheme, solve_clik
from ..ocp.ik_offline import OfflineIK
from ..ocp.resolution import read_resolver
from ..ocp.resolvers import RESOLVERS, Resolver
from ..problem import Table, changed_keys
from ..robots import Limits, Robot
from ..trajectory import TaskTrajectory
from .base import Series, joint_columns

OFFLINE = "offline"


@dataclass(frozen=True)
class IKRun:
    """One IK run: a label, the scheme and, for the offline NLP, its solver (else the CLIK)."""

    label: str
    scheme: Scheme
    offline: OfflineIK | None = None
    compiled: bool | None = None  # a closed-form resolver's loop as compiled C (None: where it pays)

    @property
    def resolver(self) -> str:
        return OFFLINE if self.offline else self.scheme.resolver.name

    def solve(self, robot: Robot, task: TaskTrajectory, q0: np.ndarray, limits: Limits) -> IKResult:
        if self.offline:
            return self.offline.solve(robot, task, self.scheme, q0, limits)
        return solve_clik(robot, task, self.scheme, q0, limits, compiled=self.compiled)


def read_variants(t: Table, main, read_one, reserved: tuple[str, ...] = ()) -> tuple:
    """The runs of ``[[<table>.compare]]``: each read by ``read_one(table, label)`` (the main
    run's values its defaults), labelled by ``label`` or by the keys it changes; every label
    once, among the main run's and ``reserved`` (runs a command adds, such as the other torque
    resolver of ``workbench compare``)."""
    out: list = []
    for c in t.tables("compare", []):
        label = c.string("label", None) if c.has("label") else None
        run = read_one(c, label)
        if label is None:  # law/resolver, and the other keys it changes
            changed = changed_keys(c.data, skip=("label", "law", "resolver"))
            run = replace(run, label=" ".join([run.label, *changed]))
        c.finish()
        if run.label in {main.label, *reserved, *(r.label for r in out)}:
            raise c.error("label", f"a label that no other run has (two runs called {run.label!r})")
        out.append(run)
    return tuple(out)


def read_ik_resolver(t: Table, name: str, base: Resolver | None) -> Resolver:
    """The IK resolver ``name`` with its options table (``dls``, ``qp``), whose keys it does
    not set come from ``base``; another resolver's options table is refused."""
    return read_resolver(t, RESOLVERS, base, name, name=name)


def read_limits(t: Table, robot: Robot) -> Limits:
    """The ``limits`` table of an IK: the joint ranges, rates and accelerations a QP
    resolver keeps (default: the robot's)."""
    lim = t.table("limits")
    limits = Limits(
        q_min=lim.vector("q_min", robot.n, robot.limits.q_min),
        q_max=lim.vector("q_max", robot.n, robot.limits.q_max),
        dq_max=lim.vector("dq_max", robot.n, robot.limits.dq_max, min=0.0, strict_min=True),
        ddq_max=lim.vector("ddq_max", robot.n, robot.limits.ddq_max, min=0.0, strict_min=True),
        tau_max=robot.limits.tau_max,
    )
    if np.any(limits.q_min >= limits.q_max):
        raise lim.error("q_min", "values below q_max")
    lim.finish()
    return limits


@dataclass(frozen=True)
class ControlRun:
    """One closed-loop run: a label, the controller and the integrator of the plant."""

    label: str
    controller: Controller
    integrator: str = "rk4"
    compiled: bool | None = None  # None: compiled where it pays (simulate's default)
    shaper: ZVShaper | None = None  # the reference shaped by a ZV input shaper (None: as planned)

    def solve(self, plant: Plant, reference: Reference, q0: np.ndarray) -> SimLog:
        if self.shaper is not None:
            reference = self.shaper.shape(self.controller.robot, reference)
        return simulate(plant, self.controller, reference, q0, self.integrator, self.compiled)


def read_law(t: Table, robot: Robot, base: ControlLaw | None) -> ControlLaw:
    """A law from the table: its class by ``law`` (registered in CONTROL_LAWS), its fields
    read by the class itself; fields it does not set come from ``base`` when that is a law
    of the same class."""
    name = t.string("law", base.name if base else "inverse_dynamics")
    if name not in CONTROL_LAWS:
        raise t.error("law", "one of " + ", ".join(repr(k) for k in CONTROL_LAWS), name)
    with t.checking():
        return CONTROL_LAWS[name].from_table(t, base).bind(robot)


def read_integrator(t: Table, resolver: TorqueResolver, default: str = "rk4") -> str:
    """The plant's ``integrator``: a QP resolver's loop runs with the rk4 plant only."""
    integrator = t.string("integrator", default, choices=INTEGRATORS)
    if integrator != "rk4" and resolver.runs_as_qp:
        raise t.error("integrator", "'rk4' with resolver = 'qp'", integrator)
    return integrator


def read_torque_resolver(t: Table, base: TorqueResolver | None) -> TorqueResolver:
    """The torque resolver the table names (registered in TORQUE_RESOLVERS), from its own options table."""
    return read_resolver(t, TORQUE_RESOLVERS, base, ClosedForm.name)


def read_control_run(t: Table, robot: Robot, base: ControlRun | None = None, label: str | None = None) -> ControlRun:
    law = read_law(t, robot, base.controller.law if base else None)
    resolver = read_torque_resolver(t, base.controller.resolver if base else None)
    integrator = read_integrator(t, resolver, base.integrator if base else "rk4")
    compiled = t.boolean("compiled") if t.has("compiled") else (base.compiled if base else None)
    shaper = read_shaper(t) if t.has("shaper") else (base.shaper if base else None)
    controller = Controller(robot, law, resolver)
    return ControlRun(label or f"{law.name}/{resolver.name}", controller, integrator, compiled, shaper)


def read_shaper(t: Table) -> ZVShaper | None:
    """``shaper = { frequency_hz = ..., damping_ratio = 0 }``: a ZV input shaper on the
    reference (``shaper = false``: none, where the main run has one)."""
    if t.data.get("shaper") is False:
        t.boolean("shaper")
        return None
    st = t.table("shaper")
    f, zeta = st.number("frequency_hz"), st.number("damping_ratio", 0.0)
    st.finish()
    with st.checking():
        return ZVShaper(f, zeta)


def read_plant(t: Table, robot: Robot) -> tuple[Plant, np.ndarray]:
    """The ``[control.plant]`` table: the plant and the torque limits [N m, N] of the motors."""
    n = robot.n
    pt = t.table("plant")
    pay = pt.table("payload")
    with pt.checking():
        payload = Payload(
            mass=pay.number("mass", 0.0, min=0.0),
            offset=pay.vector("offset", 3, [0.0, 0.0, 0.0]),
            inertia=pay.vector("inertia", 3, [0.0, 0.0, 0.0], min=0.0),
        )
    pay.finish()
    fr = pt.table("friction")
    friction = Friction(
        viscous=fr.vector_or_scalar("viscous", n, 0.0, min=0.0), coulomb=fr.vector_or_scalar("coulomb", n, 0.0, min=0.0)
    )
    fr.finish()
    tau_max = pt.vector("tau_max", n, robot.limits.tau_max, min=0.0, strict_min=True)
    saturation = pt.boolean("saturation", True)  # real motors: false for a plant that applies any command
    noise = pt.table("noise")
    noise_q, noise_dq = noise.number("q", 0.0, min=0.0), noise.number("dq", 0.0, min=0.0)
    noise_f = noise.number("f", 0.0, min=0.0)
    force_filter = pt.number("force_filter", 0.0, min=0.0)
    seed = noise.integer("seed", 0, min=0)
    noise.finish()
    substeps = pt.integer("substeps", 4, min=1, max=1000)
    elastic = read_elastic(pt, robot)
    flexible = read_flexible(pt, robot)
    tip_sensor = pt.boolean("tip_sensor", False)
    pt.finish()
    environment = read_environment(t)
    with pt.checking():
        plant = Plant.with_payload(
            robot,
            payload,
            friction=friction if friction.on else None,
            tau_max=tau_max if saturation else None,
            noise_q=noise_q,
            noise_dq=noise_dq,
            noise_f=noise_f,
            force_filter=force_filter,
            seed=seed,
            substeps=substeps,
            environment=environment,
            elastic=elastic,
        )
    with pt.checking():
        return plant.with_flexible(flexible, tip_sensor), tau_max


def read_flexible(pt: Table, robot: Robot) -> list[FlexibleLink]:
    """``[[control.plant.flexible_links]]``: each a link (``link``: the joint that moves it,
    1-based, or its name) as ``elements`` Euler-Bernoulli elements (4), ``modes`` kept
    clamped-free modes (2), ``E`` [Pa] and ``I`` [m^4] (either inf: a rigid link), ``rho_A``
    [kg/m], the modal ``damping_ratio`` (0) and the bending ``plane`` ("motion", "axis")."""
    links = []
    for ft in pt.tables("flexible_links", []):
        link = ft.string("link") if isinstance(ft.data.get("link"), str) else ft.integer("link")
        elements, modes = ft.integer("elements", 4, max=1000), ft.integer("modes", 2, max=1000)
        E, I = ft.vector_or_scalar_inf("E", 1)[0], ft.vector_or_scalar_inf("I", 1)[0]
        rho_A, zeta = ft.number("rho_A"), ft.number("damping_ratio", 0.0)
        plane = ft.string("plane", "motion")
        ft.finish()
        with ft.checking():
            stiff = (E if np.isfinite(E) else 1.0, I if np.isfinite(I) else 1.0)  # inf: checked, then left rigid
            one = flexible_link(robot, link, elements, modes, *stiff, rho_A, zeta, plane)
        if np.isfinite(E * I):
            links.append(one)
    return links


def read_elastic(pt: Table, robot: Robot) -> ElasticJoints | None:
    """``joint_stiffness`` (a number or one per joint, > 0; inf: a rigid joint),
    ``joint_damping`` (>= 0), ``encoders`` ("motor", "link", "both") and, for a robot without
    rotors in its model (a URDF's), ``motor_inertia`` (> 0 on the elastic joints) of ``[control.plant]``:
    the elastic joints (None without a stiffness, or with every joint rigid)."""
    if not pt.has("joint_stiffness"):
        for key in ("joint_damping", "encoders", "motor_inertia"):
            if pt.has(key):
                raise pt.error(key, "joint_stiffness beside it (the joints are rigid without one)", pt.data[key])
        return None
    K = pt.vector_or_scalar_inf("joint_stiffness", robot.n)
    bad = np.flatnonzero(~(K > 0))
    if bad.size:
        i = int(bad[0])
        raise pt.error(f"joint_stiffness[{i}]", "a stiffness > 0 [N m/rad or N/m] (inf: a rigid joint)", float(K[i]))
    D = pt.vector_or_scalar("joint_damping", robot.n, 0.0, min=0.0)
    encoders = pt.string("encoders", "motor", choices=ENCODERS)
    Bm = pt.vector_or_scalar("motor_inertia", robot.n, 0.0, min=0.0) if pt.has("motor_inertia") else None
    if not np.isfinite(K).any():
        return None
    with pt.checking():
        return ElasticJoints.of(robot, K, D, encoders, Bm)


def read_environment(t: Table):
    """``[[control.planes]]``: compliant planes (point, normal, stiffness, damping, friction); none: free space."""
    planes = []
    for pt in t.tables("planes", []):
        with pt.checking():
            planes.append(
                CompliantPlane(
                    point=pt.vector("point", 3),
                    normal=pt.vector("normal", 3),
                    stiffness=pt.number("stiffness"),
                    damping=pt.number("damping", 0.0),
                    friction=pt.number("friction", 0.0),
                )
            )
        pt.finish()
    return Planes(tuple(planes)) if planes else NoContact()


def sim_columns(
    robot: Robot, law: ControlLaw, elastic: tuple[int, ...] = (), modes: int = 0, flexible: tuple[int, ...] = ()
) -> tuple[str, ...]:
    """sim.csv's columns; ``elastic``: the joints whose motor positions and rates follow last;
    ``modes``: the flexible links' modal coordinates and rates (eta1, ..., deta1, ...), then
    the tip deflection [m] of each flexible link (``flexible``: the joints that move them)."""
    n = robot.n
    return (
        "t",
        *joint_columns(n, ("q", "dq", "ddq", "tau", "q_ref")),
        "x",
        "y",
        "z",
        "phi",
        "x_ref",
        "y_ref",
        "z_ref",
        "phi_ref",
        "fx",
        "fy",
        "fz",
        "fx_ref",
        "fy_ref",
        "fz_ref",
        "depth",
        *(f"pi_hat_{name}" for name in law.logged(robot)),
        *(f"{k}{j + 1}" for k in ("theta", "dtheta") for j in elastic),
        *(f"{k}{i + 1}" for k in ("eta", "deta") for i in range(modes)),
        *(f"tip{j + 1}" for j in flexible),
    )


def sim_series(robot: Robot, run: ControlRun, log: SimLog) -> Series:
    law = run.controller.law
    idx = [log.xc_names.index(k) for k in law.logged(robot)]
    motors = [log.theta, log.dtheta] if log.theta is not None else []
    modes = [log.eta, log.deta, log.tip] if log.eta is not None else []
    data = np.column_stack(
        [
            log.t,
            log.q,
            log.dq,
            log.ddq,
            log.tau,
            log.q_d,
            log.x,
            log.x_d,
            log.f,
            log.f_d,
            log.depth,
            log.xc[:, idx],
            *motors,
            *modes,
        ]
    )
    m = log.eta.shape[1] if log.eta is not None else 0
    return Series(sim_columns(robot, law, log.elastic_joints, m, log.flexible_links), data)
