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

from ..errors import WorkbenchError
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


def _joint_kind_axis(jm, name: str, path: Path) -> tuple[str, np.ndarray]:
    short = jm.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return REVOLUTE, _AXES[short[-1]]
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return PRISMATIC, _AXES[short[-1]]
    if short == "JointModelRevoluteUnaligned":
        return REVOLUTE, np.array(jm.extract().axis, dtype=float)
    if short == "JointModelPrismaticUnaligned":
        return PRISMATIC, np.array(jm.extract().axis, dtype=float)
    raise WorkbenchError(
        f"{path}: joint {name!r} is {short}; only revolute and prismatic joints are supported "
        "(write a continuous joint as revolute with limits)"
    )


def load_urdf(path: str | Path, ee_frame: str | None = None) -> Robot:
    """Robot from a URDF; ``ee_frame`` names the end-effector frame (default: the last one)."""
    import pinocchio as pin

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: URDF file not found")
    try:
        with _quiet_stderr():  # urdfdom prints its parse errors to fd 2
            model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise WorkbenchError(f"{path}: not a valid URDF ({first})") from None
    if model.nq != model.nv or model.nv == 0:
        raise WorkbenchError(f"{path}: needs 1-DOF revolute or prismatic joints, got nq={model.nq}, nv={model.nv}")
    joints, params = [], []
    for jid in range(1, model.njoints):
        name = model.names[jid]
        kind, axis = _joint_kind_axis(model.joints[jid], name, path)
        joints.append(
            Joint(name, kind, int(model.parents[jid]) - 1, model.jointPlacements[jid].homogeneous.copy(), axis)
        )
        params.append(model.inertias[jid].toDynamicParameters())
    n = len(joints)
    if ee_frame is None:
        frame = model.frames[len(model.frames) - 1]
    elif model.existFrame(ee_frame):
        frame = model.frames[model.getFrameId(ee_frame)]
    else:
        raise WorkbenchError(f"{path}: no frame named {ee_frame!r}")
    if frame.parentJoint == 0:
        raise WorkbenchError(f"{path}: frame {frame.name!r} is fixed to the base: it cannot be the end effector")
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
    dq_max = np.array(model.velocityLimit, dtype=float)
    limits = Limits(
        q_min=np.array(model.lowerPositionLimit, dtype=float),
        q_max=np.array(model.upperPositionLimit, dtype=float),
        dq_max=dq_max,
        ddq_max=10.0 * dq_max,  # URDF has no acceleration limits: 10 x velocity, as a default
        tau_max=np.array(model.effortLimit, dtype=float),
    )
    return Robot(
        name=model.name or path.stem,
        chain=chain,
        pi=np.concatenate(params),
        pi_names=tuple(f"{j.name}.{p}" for j in joints for p in PARAM_NAMES),
        joint_names=tuple(j.name for j in joints),
        limits=limits,
        kr=np.ones(n),
        info={"urdf": str(path), "ee_frame": frame.name},
    )
