"""Any robot from a URDF file: pinocchio parses it, the CasADi chain is built from its model.

The pip wheel of ``pin`` has no ``pinocchio.casadi``, so the symbolic model is rebuilt
from pinocchio's kinematic tree (joint placements, axes, body inertias): the same
:class:`~workbench.robots.chain.Chain` as the SCARA, so both robots share one code path.
``pi`` holds pinocchio's ten dynamic parameters per body, in its order.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError, one_line
from .chain import PRISMATIC, REVOLUTE, Chain, Joint
from .model import Limits, Robot

_AXES = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
PARAM_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")


@contextlib.contextmanager
def _quiet_stderr():
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


UNBOUNDED = {"JointModelRUBX": "X", "JointModelRUBY": "Y", "JointModelRUBZ": "Z"}
TOOL_NAMES = ("tcp", "tool0", "tool", "eef", "ee_link", "end_effector", "endeffector", "flange")
GRIPPER_WORDS = ("finger", "gripper", "jaw", "knuckle")


def _joint_kind_axis(jm, name: str, path: Path) -> tuple[str, np.ndarray, bool]:
    """(kind, axis, continuous) of a 1-DOF joint; continuous joints turn without bounds."""
    short = jm.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return REVOLUTE, _AXES[short[-1]], False
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return PRISMATIC, _AXES[short[-1]], False
    if short == "JointModelRevoluteUnaligned":
        return REVOLUTE, np.array(jm.extract().axis, dtype=float), False
    if short == "JointModelPrismaticUnaligned":
        return PRISMATIC, np.array(jm.extract().axis, dtype=float), False
    if short in UNBOUNDED:
        return REVOLUTE, _AXES[UNBOUNDED[short]], True
    if short == "JointModelRevoluteUnboundedUnaligned":
        return REVOLUTE, np.array(jm.extract().axis, dtype=float), True
    raise WorkbenchError(
        f"{path}: joint {name!r} is {short}; only revolute, continuous and prismatic joints are supported", "model"
    )


def _parse_xml(path: Path) -> dict[str, str]:
    """Check the file is XML (saying where it is not) and return its mimic joints: {joint: master}."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, column = exc.position
        raise WorkbenchError(f"{path}: not valid XML at line {line}, column {column + 1}", "model") from None
    if root.tag != "robot":
        raise WorkbenchError(f"{path}: not a URDF (its root element is <{root.tag}>, not <robot>)", "model")
    return {j.get("name"): j.find("mimic").get("joint") for j in root.iter("joint") if j.find("mimic") is not None}


def _is_gripper(name: str) -> bool:
    return any(word in name.lower() for word in GRIPPER_WORDS)


def end_effector_frame(model, ee_frame: str | None, path: Path):
    """The end-effector frame: ``ee_frame``; else the first frame named like a tool
    (TOOL_NAMES, in that order) on a joint that is not a gripper's; else the last frame on
    such a joint; else the last frame. Frames fixed to the base cannot be it."""
    import pinocchio as pin

    moving = [f for f in model.frames if f.parentJoint > 0]
    links = [f for f in moving if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
    frames = links or moving  # prefer links to the joints that fix them (the same placement)
    if ee_frame is not None:
        if not model.existFrame(ee_frame):
            names = ", ".join(dict.fromkeys(f.name for f in links or moving))
            raise WorkbenchError(f"{path}: no frame named {ee_frame!r}; the frames are {names}", "ee_frame")
        frame = next((f for f in model.frames if f.name == ee_frame), None)
        if frame.parentJoint == 0:
            raise WorkbenchError(
                f"{path}: frame {frame.name!r} is fixed to the base: it cannot be the end effector", "ee_frame"
            )
        return frame
    if not frames:
        raise WorkbenchError(f"{path}: no frame moves with a joint: nothing can be the end effector", "model")
    arm = [f for f in frames if not _is_gripper(model.names[f.parentJoint])]
    for tool in TOOL_NAMES:
        for f in arm:
            if tool in f.name.lower():
                return f
    return (arm or frames)[-1]


def _rename_clashes(model, locked: list[int]) -> None:
    """A joint named like a link (so100's locked "gripper", a fixed joint called after its
    child) makes pinocchio's reduction ambiguous ("Several frames match"): give such a
    locked joint, and every joint frame of a link's name, a name of its own."""
    import pinocchio as pin

    links = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
    for jid in locked:
        if model.names[jid] in links:
            model.names[jid] = f"{model.names[jid]}__joint"
    for k, f in enumerate(model.frames):
        if f.type in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT) and f.name in links:
            f.name = f"{f.name}__joint"
            model.frames[k] = f


def load_urdf(path: str | Path, ee_frame: str | None = None) -> Robot:
    """Robot from a URDF: the joints from the base to the end-effector frame
    (:func:`end_effector_frame`); joints off that path (grippers' fingers, mimic joints) are
    locked at their neutral position, their bodies carried rigidly. Continuous joints are
    revolute joints without position bounds."""
    import pinocchio as pin

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: URDF file not found", "model")
    mimic = _parse_xml(path)
    try:
        with _quiet_stderr():  # urdfdom prints its parse errors to fd 2
            full = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise WorkbenchError(f"{path}: not a valid URDF ({first})", "model") from None
    if full.nv == 0:
        raise WorkbenchError(f"{path}: has no moving joint", "model")
    frame = end_effector_frame(full, ee_frame, path)
    support = set(full.supports[frame.parentJoint]) - {0}
    for jid in sorted(support):
        if full.names[jid] in mimic:
            raise WorkbenchError(
                f"{path}: joint {full.names[jid]!r} mimics {mimic[full.names[jid]]!r} on the way to the end effector "
                f"{frame.name!r}: mimic joints are supported off that path only (grippers)",
                "model",
            )
    locked = [jid for jid in range(1, full.njoints) if jid not in support]
    locked_names = [full.names[j] for j in locked]
    _rename_clashes(full, locked)
    try:
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    except (ValueError, RuntimeError) as exc:  # pinocchio's own refusal, as one line
        raise WorkbenchError(f"{path}: pinocchio cannot lock {locked_names} ({one_line(exc, '; ')})", "model") from None
    frame = model.frames[model.getFrameId(frame.name, frame.type)]
    joints, params, bounded = [], [], []
    for jid in range(1, model.njoints):
        name = model.names[jid]
        kind, axis, continuous = _joint_kind_axis(model.joints[jid], name, path)
        joints.append(
            Joint(name, kind, int(model.parents[jid]) - 1, model.jointPlacements[jid].homogeneous.copy(), axis)
        )
        params.append(model.inertias[jid].toDynamicParameters())
        bounded.append(not continuous)
    n = len(joints)
    idx_q = [model.joints[j].idx_q for j in range(1, model.njoints)]
    idx_v = [model.joints[j].idx_v for j in range(1, model.njoints)]
    A = np.zeros((n, 10, 10 * n))
    for j in range(n):
        A[j, :, 10 * j : 10 * j + 10] = np.eye(10)
    chain = Chain(
        joints=tuple(joints),
        body_params=A,
        ee_joint=int(frame.parentJoint) - 1,
        ee_offset=frame.placement.homogeneous.copy(),
        gravity=np.array(model.gravity.linear, dtype=float),
    )
    dq_max = np.array(model.velocityLimit, dtype=float)[idx_v]
    inf = np.full(n, np.inf)
    q_min = np.where(bounded, np.array(model.lowerPositionLimit, dtype=float)[idx_q], -inf)
    q_max = np.where(bounded, np.array(model.upperPositionLimit, dtype=float)[idx_q], inf)
    limits = Limits(
        q_min=q_min,
        q_max=q_max,
        dq_max=dq_max,
        ddq_max=10.0 * dq_max,  # URDF has no acceleration limits: 10 x velocity, as a default
        tau_max=np.array(model.effortLimit, dtype=float)[idx_v],
    )
    return Robot(
        name=model.name or path.stem,
        chain=chain,
        pi=np.concatenate(params),
        pi_names=tuple(f"{j.name}.{p}" for j in joints for p in PARAM_NAMES),
        joint_names=tuple(j.name for j in joints),
        limits=limits,
        kr=np.ones(n),
        info={
            "urdf": str(path),
            "ee_frame": frame.name,
            "locked_joints": locked_names,
            "continuous_joints": [j.name for j, b in zip(joints, bounded, strict=True) if not b],
        },
    )
