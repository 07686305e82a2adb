r"""The report's SCARA "Oscar": DH Table 4, motors of Appendix A, pi of Eq. (23).

Geometry (Table 4): a1 = a2 = 0.5 m, every alpha = 0, joint order
q = [theta1, theta2, d3, theta4]; d3 is the height of the tool flange along +z0 and
gravity acts along -z0.

Motor mounting (Siciliano et al., Robotics, 2009, Sec. 7.1.2: motor i sits on link
i-1): motor 1 on the base, motor 2 at the elbow on link 1, motor 3 at the distal end
of link 2 driving a ball screw (so it turns with theta1 + theta2 but does *not* move
with d3), motor 4 on the quill (link 3), so it moves with d3. Rotor i spins about the
joint axis at k_ri times the joint rate relative to the link that carries it.

Link data: the report gives no masses or inertias. The defaults below scale the
two-link arm of Siciliano et al. (2009), Sec. 7.3.2 (a = 1 m, m = 50 kg, I = 10 kg m^2,
k_r = 100, m_m = 5 kg, I_m = 0.01 kg m^2) to 0.5 m aluminium links of a SCARA of the
size of an Epson G10 / Omron Cobra 800 (20-30 kg moving mass): uniform-rod link
inertias m a^2 / 12, a ball screw of 20 mm lead for joint 3 (k_r3 = 2 pi / 0.02 rad/m).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..batch import FieldsOnly
from ..errors import UnreachableError
from .chain import PRISMATIC, REVOLUTE, Chain, Joint, Rotor
from .model import Limits, Robot

URDF_PATH = Path(__file__).with_name("scara.urdf")

PI_NAMES = (
    "m_l1", "m_l2", "m_l3", "m_l4",
    "m_l1*l1", "m_l2*l2", "m_l3*l3", "m_l4*l4",
    "I_l1+m_l1*l1^2", "I_l2+m_l2*l2^2", "I_l3", "I_l4",
    "m_m1", "m_m2", "m_m3", "m_m4",
    "I_m1", "I_m2", "I_m3", "I_m4",
)  # fmt: skip


@dataclass(frozen=True)
class ScaraData:
    """Link and motor data of the SCARA (SI units).

    ``l_i``: centre of mass of link i from its joint axis (links 1, 2: along the link;
    links 3, 4: along z from the flange); ``I_li``: inertia about the vertical axis
    through the centre of mass; ``I_li_xy``: the transverse inertia (used by the URDF
    only: it does not enter the joint torques of this robot, whose links all turn
    about z).
    """

    a1: float = 0.5
    a2: float = 0.5
    m_l1: float = 12.0
    m_l2: float = 8.0
    m_l3: float = 2.0
    m_l4: float = 1.0
    l1: float = 0.25
    l2: float = 0.25
    l3: float = 0.2
    l4: float = -0.03
    I_l1: float = 12.0 * 0.5**2 / 12
    I_l2: float = 8.0 * 0.5**2 / 12
    I_l3: float = 4e-4
    I_l4: float = 1e-3
    I_l1_xy: float = 0.01
    I_l2_xy: float = 0.008
    I_l3_xy: float = 0.027
    I_l4_xy: float = 1e-3
    m_m1: float = 5.0
    m_m2: float = 3.0
    m_m3: float = 1.5
    m_m4: float = 1.0
    I_m1: float = 2e-4
    I_m2: float = 1e-4
    I_m3: float = 3e-5
    I_m4: float = 3e-5
    k_r1: float = 80.0
    k_r2: float = 60.0
    k_r3: float = 2 * math.pi / 0.02
    k_r4: float = 30.0

    @property
    def kr(self) -> np.ndarray:
        return np.array([self.k_r1, self.k_r2, self.k_r3, self.k_r4])

    def pi(self) -> np.ndarray:
        """The 20 parameters of Eq. (23)."""
        d = self
        return np.array([
            d.m_l1, d.m_l2, d.m_l3, d.m_l4,
            d.m_l1 * d.l1, d.m_l2 * d.l2, d.m_l3 * d.l3, d.m_l4 * d.l4,
            d.I_l1 + d.m_l1 * d.l1**2, d.I_l2 + d.m_l2 * d.l2**2, d.I_l3, d.I_l4,
            d.m_m1, d.m_m2, d.m_m3, d.m_m4,
            d.I_m1, d.I_m2, d.I_m3, d.I_m4,
        ])  # fmt: skip


LIMITS = Limits(
    q_min=np.array([-2.8, -2.85, 0.1, -2 * math.pi]),
    q_max=np.array([2.8, 2.85, 0.8, 2 * math.pi]),
    dq_max=np.array([3.0, 4.0, 1.0, 6.0]),
    ddq_max=np.array([10.0, 15.0, 5.0, 30.0]),
    tau_max=np.array([120.0, 60.0, 150.0, 10.0]),
)


def _translation(x: float, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _body_map(d: ScaraData) -> np.ndarray:
    """(4, 10, 20) linear map from pi to standard parameters about each joint frame.

    Motor masses are point masses on the carrying link at the next joint's axis:
    m_m2 at the elbow of link 1 (x = a1), m_m3 at the end of link 2 (x = a2), m_m4 at
    the origin of the quill frame; m_m1 sits on the base and moves nothing.
    Indices of the standard parameters: 0 m, 1-3 m c, 4 Ixx, 5 Ixy, 6 Iyy, 7 Ixz,
    8 Iyz, 9 Izz.
    """
    A = np.zeros((4, 10, 20))
    # link 1 (+ motor 2 at x = a1)
    A[0, 0, 0] = 1
    A[0, 1, 4] = 1
    A[0, 9, 8] = 1
    A[0, 0, 13], A[0, 1, 13], A[0, 6, 13], A[0, 9, 13] = 1, d.a1, d.a1**2, d.a1**2
    # link 2 (+ motor 3 at x = a2)
    A[1, 0, 1] = 1
    A[1, 1, 5] = 1
    A[1, 9, 9] = 1
    A[1, 0, 14], A[1, 1, 14], A[1, 6, 14], A[1, 9, 14] = 1, d.a2, d.a2**2, d.a2**2
    # link 3, the quill (+ motor 4 at its frame origin)
    A[2, 0, 2] = 1
    A[2, 3, 6] = 1
    A[2, 9, 10] = 1
    A[2, 0, 15] = 1
    # link 4, the flange and tool
    A[3, 0, 3] = 1
    A[3, 3, 7] = 1
    A[3, 9, 11] = 1
    return A


def chain(d: ScaraData) -> Chain:
    """DH Table 4 as a chain of joint frames, with the four rotors."""
    z = np.array([0.0, 0.0, 1.0])
    joints = (
        Joint("theta1", REVOLUTE, -1, np.eye(4), z),
        Joint("theta2", REVOLUTE, 0, _translation(d.a1), z),
        Joint("d3", PRISMATIC, 1, _translation(d.a2), z),
        Joint("theta4", REVOLUTE, 2, np.eye(4), z),
    )
    rotors = tuple(Rotor(j, float(k), 16 + j) for j, k in enumerate(d.kr))
    return Chain(joints=joints, body_params=_body_map(d), rotors=rotors, ee_joint=3)


def scara(data: ScaraData | None = None) -> Robot:
    """The report's SCARA with the default (or given) link and motor data."""
    d = data or ScaraData()
    return Robot(
        name="scara",
        chain=chain(d),
        pi=d.pi(),
        pi_names=PI_NAMES,
        joint_names=("theta1", "theta2", "d3", "theta4"),
        limits=LIMITS,
        kr=d.kr,
        analytic_ik=ScaraIK(d.a1, d.a2, float(LIMITS.q_min[2]), float(LIMITS.q_max[2])),
        info={
            "a1": d.a1,
            "a2": d.a2,
            "link_lengths": (d.a1, d.a2),
            "data": asdict(d),
            "source": __doc__.split("\n\n")[-1].strip(),
            "report_robot": True,  # the report's arm: plots cite the report's figures
        },
    )


def motorless_pi(pi: np.ndarray) -> np.ndarray:
    """pi with motor masses and rotor inertias set to zero (links only)."""
    out = np.array(pi, dtype=float)
    out[12:] = 0.0
    return out


@dataclass(frozen=True)
class ScaraIK(FieldsOnly):
    """The SCARA's closed-form inverse kinematics, written once as a CasADi expression.

    ``q = [theta1, theta2, d3, theta4]`` from an end-effector position p (3,) and yaw phi,
    for the elbow +1 (theta2 >= 0) or -1. The same expression serves NLPs
    (:meth:`expression`), batches (:meth:`solve`, theta1 unwrapped along the samples) and
    single points (:meth:`point`, which raises for a point out of reach).
    """

    a1: float
    a2: float
    z_min: float
    z_max: float
    task: tuple[str, ...] = ("x", "y", "z", "phi")
    tol: float = 1e-12

    def _c2(self, p):
        return (p[0] ** 2 + p[1] ** 2 - self.a1**2 - self.a2**2) / (2 * self.a1 * self.a2)

    def expression(self, p, phi, elbow: int = 1):
        """q (4,) as an expression of p (3,) and phi (SX or MX)."""
        import casadi as ca

        c2 = ca.fmin(ca.fmax(self._c2(p), -1.0), 1.0)
        s2 = elbow * ca.sqrt(ca.fmax(1 - c2**2, 0.0))
        th2 = ca.atan2(s2, c2)
        th1 = ca.atan2(p[1], p[0]) - ca.atan2(self.a2 * s2, self.a1 + self.a2 * c2)
        return ca.vertcat(th1, th2, p[2], phi - th1 - th2)

    def _function(self, elbow: int):
        import casadi as ca

        cache = self.__dict__.setdefault("_fn", {})
        if elbow not in cache:
            p, phi = ca.SX.sym("p", 3), ca.SX.sym("phi")
            f = ca.Function("scara_ik", [p, phi], [self.expression(p, phi, elbow), self._c2(p)])
            from ..batch import BatchFunction

            cache[elbow] = BatchFunction(f)
        return cache[elbow]

    def reachable(self, P: np.ndarray, c2: np.ndarray) -> np.ndarray:
        z = P[..., 2]
        return (np.abs(c2) <= 1 + self.tol) & (z >= self.z_min - self.tol) & (z <= self.z_max + self.tol)

    def solve(self, P: np.ndarray, phi: np.ndarray, elbow: int = 1, R=None) -> tuple[np.ndarray, np.ndarray]:
        """q (N, 4) of N samples P (N, 3), phi (N,) and a mask (N,) of the reachable ones
        (``R``, the numerical IK's orientations, is not needed: the SCARA turns about z0)."""
        P = np.asarray(P, dtype=float)
        q, c2 = self._function(elbow)(P, np.asarray(phi, dtype=float), batch=True)
        q = np.array(q)
        th1 = np.unwrap(q[:, 0])
        q[:, 3] += q[:, 0] - th1  # theta4 = phi - theta1 - theta2 with the unwrapped theta1
        q[:, 0] = th1
        return q, self.reachable(P, c2[:, 0] if c2.ndim == 2 else c2)

    def point(self, p: np.ndarray, phi: float = 0.0, elbow: int = 1, key: str | None = None, R=None) -> np.ndarray:
        """q (4,) of one point; raises UnreachableError (with ``key``) outside the workspace."""
        p = np.asarray(p, dtype=float)
        q, c2 = self._function(elbow)(p, np.array([float(phi)]), batch=False)
        c2 = float(np.ravel(c2)[0])
        if not self.reachable(p, c2):
            where = f"[{p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}]"
            if abs(c2) > 1 + self.tol:
                r, lo, hi = math.hypot(p[0], p[1]), abs(self.a1 - self.a2), self.a1 + self.a2
                reach = f"horizontal distance {r:.4g} m is outside [{lo:.4g}, {hi:.4g}] m"
            else:
                reach = f"height z must lie in [{self.z_min:.4g}, {self.z_max:.4g}] m (d3 range)"
            raise UnreachableError(where, reach, key)
        return np.asarray(q, dtype=float)


def inverse_kinematics(robot: Robot, p: np.ndarray, phi: float = 0.0, elbow: int = 1) -> np.ndarray:
    """Closed-form q (4,) of the SCARA for a position p (3,) and yaw phi (see :class:`ScaraIK`)."""
    return robot.analytic_ik.point(p, phi, elbow)


def urdf(data: ScaraData | None = None) -> str:
    """URDF text of the SCARA's links (no motors: URDF has no rotor model)."""
    d = data or ScaraData()
    L = LIMITS

    def link(name: str, m: float, c: tuple, izz: float, ixy: float) -> str:
        return (
            f'  <link name="{name}">\n    <inertial>\n'
            f'      <origin xyz="{c[0]!r} {c[1]!r} {c[2]!r}" rpy="0 0 0"/>\n'
            f'      <mass value="{m!r}"/>\n'
            f'      <inertia ixx="{ixy!r}" ixy="0" ixz="0" iyy="{izz if c[2] == 0 else ixy!r}" iyz="0" izz="{izz!r}"/>\n'
            "    </inertial>\n  </link>\n"
        )

    def joint(i: int, name: str, kind: str, parent: str, child: str, x: float) -> str:
        lo, hi, v, e = (float(a[i]) for a in (L.q_min, L.q_max, L.dq_max, L.tau_max))
        return (
            f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{x!r} 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{lo!r}" upper="{hi!r}" velocity="{v!r}" effort="{e!r}"/>\n'
            "  </joint>\n"
        )

    return (
        '<?xml version="1.0"?>\n<!-- generated by workbench.robots.scara.urdf(); links only, no motors -->\n'
        '<robot name="scara">\n  <link name="base"/>\n'
        + link("link1", d.m_l1, (d.l1, 0.0, 0.0), d.I_l1, d.I_l1_xy)
        + link("link2", d.m_l2, (d.l2, 0.0, 0.0), d.I_l2, d.I_l2_xy)
        + link("link3", d.m_l3, (0.0, 0.0, d.l3), d.I_l3, d.I_l3_xy)
        + link("link4", d.m_l4, (0.0, 0.0, d.l4), d.I_l4, d.I_l4_xy)
        + joint(0, "theta1", "revolute", "base", "link1", 0.0)
        + joint(1, "theta2", "revolute", "link1", "link2", d.a1)
        + joint(2, "d3", "prismatic", "link2", "link3", d.a2)
        + joint(3, "theta4", "revolute", "link3", "link4", 0.0)
        + "</robot>\n"
    )
