r"""The identified model written back as a URDF: the input file with its inertials replaced.

pinocchio lumps every link fixed to a moving joint (and every link of a locked joint) into
that joint's body, its ten parameters about the joint's origin in the joint's frame, which
is the URDF frame of the joint's child link. Writing an estimate back therefore puts the
whole body on the child link (mass, centre of mass ``c = h / m`` as the inertial origin,
the inertia about c, ``I_c = I_o - m (|c|^2 1 - c c^T)``, with no rotation) and removes the
inertials of the links lumped with it, so that pinocchio reading the file builds the same
body again. Bodies the estimate leaves unphysical keep the file's own inertials (and the
written model then differs from the estimate there: the caller is told which).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ..robots import Robot


def _lumped_links(robot: Robot) -> dict[str, list[str]]:
    """{joint name: [its child link, then the links lumped with it]} from pinocchio's model
    of the file, reduced as :func:`~workbench.robots.urdf.load_urdf` reduces it."""
    import pinocchio as pin

    from ..robots.urdf import reduced_model

    model = reduced_model(robot.info["urdf"], robot.info.get("locked_joints", []), robot.info.get("locked_at"))
    out: dict[str, list[str]] = {}
    for name in robot.joint_names:
        jid = model.getJointId(name)
        frames = [f for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == jid]
        child = [f for f in frames if np.allclose(f.placement.homogeneous, np.eye(4), atol=1e-12)]
        first = child[0] if child else frames[0]
        out[name] = [first.name, *(f.name for f in frames if f.name != first.name)]
    return out


def _fmt(x: float) -> str:
    return repr(float(x))


def identified_urdf(robot: Robot, pi: np.ndarray, replace: np.ndarray) -> tuple[str, list[str]]:
    """(the text of ``robot``'s URDF with the bodies ``replace`` (n,) set from ``pi`` (the
    ten standard parameters a body, pinocchio's order), the joints whose bodies it set)."""
    tree = ET.parse(robot.info["urdf"])
    root = tree.getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    lumped = _lumped_links(robot)
    done = []
    for j, joint in enumerate(robot.joint_names):
        if not replace[j]:
            continue
        phi = np.asarray(pi[10 * j : 10 * j + 10], dtype=float)
        m, h = phi[0], phi[1:4]
        c = h / m
        I_o = np.array([[phi[4], phi[5], phi[7]], [phi[5], phi[6], phi[8]], [phi[7], phi[8], phi[9]]])
        I_c = I_o - m * (c @ c * np.eye(3) - np.outer(c, c))
        child, *others = lumped[joint]
        for name in others:
            for inertial in links[name].findall("inertial"):
                links[name].remove(inertial)
        link = links[child]
        for inertial in link.findall("inertial"):
            link.remove(inertial)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(map(_fmt, c)), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=_fmt(m))
        ET.SubElement(
            inertial,
            "inertia",
            ixx=_fmt(I_c[0, 0]),
            ixy=_fmt(I_c[0, 1]),
            ixz=_fmt(I_c[0, 2]),
            iyy=_fmt(I_c[1, 1]),
            iyz=_fmt(I_c[1, 2]),
            izz=_fmt(I_c[2, 2]),
        )
        done.append(joint)
    ET.indent(tree)
    root.insert(0, ET.Comment(f" inertials of {', '.join(done) or 'no body'} identified by the workbench "))
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n", done
