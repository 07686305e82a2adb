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


def _mimic_table(path: Path) -> dict[str, tuple[str, float, float]]:
    """{mimic joint: (leader, multiplier, offset)} of a URDF (already checked to be XML)."""
    import xml.etree.ElementTree as ET

    out = {}
    for j in ET.parse(path).getroot().iter("joint"):
        m = j.find("mimic")
        if m is not None:
            out[j.get("name")] = (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
    return out


def _read_full(path: Path):
    """pinocchio's model of the whole file (mimic joints as free DOFs) and its mimic joints."""
    import pinocchio as pin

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
    return full, mimic


def lock_configuration(
    path: str | Path, joints: tuple[str, ...], locked: dict[str, float] | None = None
) -> tuple[list[str], dict[str, float]]:
    """(the joints of the URDF at ``path`` that ``joints`` leaves out, in the file's order;
    {each of them: the value it is locked at}): ``locked``'s value, a mimic joint its
    leader's (``multiplier q + offset``), else 0 clipped into its limits. Raises naming
    the joint: not in the file, named twice, both active and locked, a mimic joint given a
    value, a value outside the joint's limits, an active joint that mimics or is mimicked
    (the workbench's symbolic chain gives every joint a coordinate of its own: pinocchio 4's
    ``JointModelMimic`` has no counterpart there, so an active mimic pair is refused)."""
    path = Path(path)
    full, _ = _read_full(path)
    mimic = _mimic_table(path)
    names = [full.names[j] for j in range(1, full.njoints)]
    locked = dict(locked or {})
    if not joints:
        raise WorkbenchError("a non-empty list of the URDF's joints to identify", "joints")
    for i, name in enumerate(joints):
        if name not in names:
            raise WorkbenchError(f"{path}: no joint {name!r}; its joints are {', '.join(names)}", f"joints[{i}]")
        if name in joints[:i]:
            raise WorkbenchError(f"joint {name!r} is named twice", f"joints[{i}]")
    for name in locked:
        if name not in names:
            raise WorkbenchError(
                f"{path}: no joint {name!r} to lock; its joints are {', '.join(names)}", f"locked.{name}"
            )
        if name in joints:
            raise WorkbenchError(f"joint {name!r} is both identified (in joints) and locked", f"locked.{name}")
        if name in mimic:
            raise WorkbenchError(
                f"joint {name!r} mimics {mimic[name][0]!r}: it follows its leader's locked value, give that one",
                f"locked.{name}",
            )
    for i, name in enumerate(joints):
        followers = [m for m, (lead, _, _) in mimic.items() if lead == name]
        if name in mimic or followers:
            pair = (name, mimic[name][0]) if name in mimic else (followers[0], name)
            raise WorkbenchError(
                f"joint {pair[0]!r} mimics {pair[1]!r}, and an identified joint cannot be one of a mimic pair: the "
                "workbench's symbolic chain gives every joint its own coordinate (pinocchio's JointModelMimic has no "
                "counterpart there); lock both (the follower takes its leader's value) or leave the pair out",
                f"joints[{i}]",
            )
    values: dict[str, float] = {}
    rest = [n for n in names if n not in joints]
    for name in rest:
        if name in mimic:
            continue
        jid = full.getJointId(name)
        lo, hi = full.lowerPositionLimit[full.idx_qs[jid]], full.upperPositionLimit[full.idx_qs[jid]]
        bounded = full.joints[jid].nq == 1
        if name in locked:
            v = float(locked[name])
            if bounded and not lo - 1e-12 <= v <= hi + 1e-12:
                raise WorkbenchError(f"a value within joint {name!r}'s limits [{lo:.6g}, {hi:.6g}]", f"locked.{name}")
        else:
            v = float(np.clip(0.0, lo, hi)) if bounded else 0.0
        values[name] = v
    for name in rest:
        if name in mimic:
            lead, k, o = mimic[name]
            values[name] = k * values.get(lead, 0.0) + o
    return rest, {n: values[n] for n in rest}


def _lock_q(full, values: dict[str, float]) -> np.ndarray:
    """pinocchio's q (nq,) of the full model: neutral, with ``values`` set (continuous
    joints as cos, sin)."""
    import pinocchio as pin

    q = pin.neutral(full)
    for name, v in values.items():
        jid = full.getJointId(name)
        i, nq = full.idx_qs[jid], full.joints[jid].nq
        q[i : i + nq] = [v] if nq == 1 else [np.cos(v), np.sin(v)]
    return q


def reduced_model(path: str | Path, locked: list[str], values: dict[str, float] | None = None):
    """pinocchio's model of the URDF at ``path`` with the joints ``locked`` fixed at ``values``
    (default neutral), and their names made unambiguous (:func:`_rename_clashes`)."""
    import pinocchio as pin

    with _quiet_stderr():
        full = pin.buildModelFromUrdf(str(path))
    ids = [full.getJointId(name) for name in locked]
    q = _lock_q(full, values or {})
    _rename_clashes(full, ids)
    return pin.buildReducedModel(full, ids, q) if ids else full


def link_names(model) -> list[str]:
    """The URDF link each joint moves (the body frame at the joint's origin; "" where none)."""
    import pinocchio as pin

    names = [""] * (model.njoints - 1)
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint > 0 and not names[f.parentJoint - 1]:
            if np.allclose(f.placement.homogeneous, np.eye(4)):
                names[f.parentJoint - 1] = f.name
    return names


def load_urdf(
    path: str | Path,
    ee_frame: str | None = None,
    joints: tuple[str, ...] | None = None,
    locked: dict[str, float] | None = None,
) -> Robot:
    """Robot from a URDF: the joints from the base to the end-effector frame
    (:func:`end_effector_frame`); joints off that path (grippers' fingers, mimic joints) are
    locked at their neutral position, their bodies carried rigidly. Continuous joints are
    revolute joints without position bounds. ``joints``: the joints to keep instead (an arm
    of a bigger robot), every other locked (pinocchio's reduced model) at its value in
    ``locked`` (:func:`lock_configuration`: mimic joints follow their leader)."""
    import pinocchio as pin

    path = Path(path)
    active = None if joints is None else tuple(joints)
    values: dict[str, float] = {}
    if active is not None:
        rest, values = lock_configuration(path, active, locked)
    full, mimic = _read_full(path)
    if active is None:
        frame = end_effector_frame(full, ee_frame, path)
        support = set(full.supports[frame.parentJoint]) - {0}
        for jid in sorted(support):
            if full.names[jid] in mimic:
                raise WorkbenchError(
                    f"{path}: joint {full.names[jid]!r} mimics {mimic[full.names[jid]]!r} on the way to the end "
                    f"effector {frame.name!r}: mimic joints are supported off that path only (grippers)",
                    "model",
                )
        locked_ids = [jid for jid in range(1, full.njoints) if jid not in support]
    else:
        locked_ids = [full.getJointId(name) for name in rest]
    locked_names = [full.names[j] for j in locked_ids]
    q_lock = _lock_q(full, values)
    _rename_clashes(full, locked_ids)
    try:
        model = pin.buildReducedModel(full, locked_ids, q_lock) if locked_ids else full
    except (ValueError, RuntimeError) as exc:  # pinocchio's own refusal, as one line
        raise WorkbenchError(f"{path}: pinocchio cannot lock {locked_names} ({one_line(exc, '; ')})", "model") from None
    if active is not None:
        frame = end_effector_frame(model, ee_frame, path)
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
            **({"locked_at": values, "joints": list(active)} if active is not None else {}),
            "continuous_joints": [j.name for j, b in zip(joints, bounded, strict=True) if not b],
            "link_names": link_names(model),
        },
    )
