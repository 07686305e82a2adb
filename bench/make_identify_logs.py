"""Make the driver-style logs of the shipped problem identify-ur5-log (not a benchmark: a
data generator kept beside them so that the files can be made again).

The UR5 of example-robot-data carrying a 2 kg payload (centre of mass 6 cm beyond tool0)
that its URDF does not know, with viscous and Coulomb joint friction (tanh sign, v_c =
0.01 rad/s), follows a random Fourier excitation (one 20 s period, 6 harmonics of 0.05 Hz)
under computed torque at 500 Hz, simulated by the workbench's plant (RK4). The driver then
logs, at about 125 Hz with uneven steps and a 0.4 s drop-out:

* ``ur5-positions.csv``: ``timestamp`` [s, epoch], ``<joint>_position`` [deg] (noise 0.005 deg);
* ``ur5-velocities.csv``: ``timestamp``, ``<joint>_velocity`` [deg/s] (noise 0.05 deg/s);
* ``ur5-currents.csv``: its own timestamps, ``<joint>_current`` [A]: (torque + offset) /
  (torque constant x gear ratio 101), noise 0.02 A.

``talos-arm``: the left arm of TALOS (example-robot-data's ``talos_reduced.urdf``, 32
joints) logged on its first four joints, every other joint locked (the torso turned by 0.3
rad and pitched by 0.25 rad, the wrist at 0.4, -0.3, 0.2 rad, the legs, head, other arm and
grippers at 0): the plant is the reduced model at that configuration carrying a 1 kg
payload at the wrist's tool frame, with viscous and Coulomb friction; one file
``talos-arm-left.csv``, time in ns, ``<joint>/position`` [rad] (noise 1e-4 rad) and
``<joint>/effort`` [N m] (noise 0.2 N m), 250 Hz.

``panda-poor``: the Panda (fingers locked) carrying a 1 kg payload, no friction, a poorly
excited log (``panda-poor.csv``: 0.15 rad amplitudes of 3 harmonics of 0.1 Hz about one
pose, 10 s) and a validation log (``panda-validation.csv``: wider and faster), 200 Hz,
``time`` [s], ``<joint>_q`` [rad] (noise 2e-4 rad), ``<joint>_tau`` [N m] (noise 0.1 N m).

Run from the repository root: ``python bench/make_identify_logs.py [ur5|talos-arm|panda-poor]``
(writes problems/).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.controllers.plant import Friction, Payload, Plant
from workbench.identification.data import simulate_data
from workbench.identification.excitation import check_limits, random_excitation
from workbench.robots import load

HERE = Path(__file__).resolve().parent.parent / "problems"
MODEL = "example-robot-data:ur_description/urdf/ur5_robot.urdf"
VISCOUS = np.array([3.0, 3.0, 2.0, 0.4, 0.4, 0.3])  # N m s/rad
COULOMB = np.array([4.0, 5.0, 3.0, 1.0, 0.8, 0.8])  # N m
OFFSET = np.array([0.5, -1.2, 0.4, 0.1, -0.05, 0.03])  # N m, in the current's zero
TORQUE_CONSTANT = np.array([0.125, 0.125, 0.125, 0.0922, 0.0922, 0.0922])  # N m/A at the motor
GEAR = 101.0
PAYLOAD = Payload(mass=2.0, offset=np.array([0.0, 0.0, 0.06]))
Q0 = np.array([0.0, -1.4, 1.5, -1.6, -1.5, 0.0])
AMPLITUDE = np.array([1.2, 0.6, 0.9, 1.2, 1.2, 1.5])


TALOS = "example-robot-data:talos_data/robots/talos_reduced.urdf"
TALOS_JOINTS = tuple(f"arm_left_{i}_joint" for i in range(1, 5))
TALOS_LOCKED = {
    "torso_1_joint": 0.3,
    "torso_2_joint": 0.25,
    "arm_left_5_joint": 0.4,
    "arm_left_6_joint": -0.3,
    "arm_left_7_joint": 0.2,
}
TALOS_VISCOUS = np.array([2.0, 2.0, 1.0, 1.0])
TALOS_COULOMB = np.array([1.5, 2.0, 1.0, 1.0])


def talos_arm() -> None:
    from workbench.robots import example_robot_data
    from workbench.robots.urdf import load_urdf

    robot = load_urdf(example_robot_data(TALOS.split(":", 1)[1]), None, TALOS_JOINTS, TALOS_LOCKED)
    plant = Plant.with_payload(
        robot,
        Payload(mass=1.0, offset=np.array([0.0, 0.0, 0.05])),
        friction=Friction(TALOS_VISCOUS, TALOS_COULOMB, smoothing=0.01),
    )
    q0 = np.array([-0.3, 0.6, 0.0, -1.6])
    excitation = random_excitation(q0, np.array([0.8, 0.9, 1.2, 0.8]), 2 * np.pi * 0.1, 5, seed=3)
    joints = excitation.sample(500.0)
    check_limits(robot, joints, robot.limits, "excitation")
    data = simulate_data(plant, robot, joints)
    rng = np.random.default_rng(7)
    k = np.arange(0, data.t.size, 2)
    q = data.q[k] + rng.normal(0, 1e-4, (k.size, 4))
    tau = data.tau[k] + rng.normal(0, 0.2, (k.size, 4))
    names = [f"{j}/{what}" for what in ("position", "effort") for j in robot.joint_names]
    stamps = (1718000000.0 + data.t[k]) * 1e9
    np.savetxt(
        HERE / "talos-arm-left.csv",
        np.column_stack([stamps, q, tau]),
        fmt=["%.0f", *["%.6f"] * 4, *["%.4f"] * 4],
        delimiter=",",
        header=",".join(["time", *names]),
        comments="",
    )
    print(f"{k.size} rows; max |tau| {np.abs(data.tau).max(axis=0).round(1)} of {robot.limits.tau_max}")


PANDA = "example-robot-data:panda_description/urdf/panda.urdf"
PANDA_Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])


def _panda_log(name: str, amplitude: np.ndarray, frequency: float, harmonics: int, seed: int) -> None:
    """One file of the Panda following a Fourier excitation: ``time`` [s], ``<joint>_q``
    [rad] (noise 2e-4 rad), ``<joint>_tau`` [N m] (noise 0.1 N m) at 200 Hz."""
    robot = load(PANDA)
    plant = Plant.with_payload(robot, Payload(mass=1.0, offset=np.array([0.0, 0.0, 0.05])))
    excitation = random_excitation(PANDA_Q0, amplitude, 2 * np.pi * frequency, harmonics, seed=seed)
    joints = excitation.sample(1000.0)
    check_limits(robot, joints, robot.limits, "excitation")
    data = simulate_data(plant, robot, joints)
    rng = np.random.default_rng(seed + 100)
    k = np.arange(0, data.t.size, 5)
    q = data.q[k] + rng.normal(0, 2e-4, (k.size, 7))
    tau = data.tau[k] + rng.normal(0, 0.1, (k.size, 7))
    head = ["time", *(f"{j}_q" for j in robot.joint_names), *(f"{j}_tau" for j in robot.joint_names)]
    np.savetxt(
        HERE / name,
        np.column_stack([data.t[k], q, tau]),
        fmt=["%.3f", *["%.6f"] * 7, *["%.4f"] * 7],
        delimiter=",",
        header=",".join(head),
        comments="",
    )
    print(f"{name}: {k.size} rows; max |q - q0| {np.abs(data.q - PANDA_Q0).max(axis=0).round(2)}")


def panda_poor() -> None:
    """The poorly excited log of identify-panda-consistent (small, slow motions about one
    pose) and its validation log (a wider, faster excitation of the same arm)."""
    _panda_log("panda-poor.csv", np.full(7, 0.15), 0.1, 3, seed=11)
    _panda_log("panda-validation.csv", np.array([0.6, 0.5, 0.6, 0.4, 0.8, 0.5, 0.8]), 0.2, 5, seed=12)


def main() -> None:
    import sys

    which = sys.argv[1] if len(sys.argv) > 1 else "ur5"
    if which == "talos-arm":
        return talos_arm()
    if which == "panda-poor":
        return panda_poor()
    robot = load(MODEL)
    names = robot.joint_names
    plant = Plant.with_payload(robot, PAYLOAD, friction=Friction(VISCOUS, COULOMB, smoothing=0.01))
    excitation = random_excitation(Q0, AMPLITUDE, 2 * np.pi * 0.05, 6, seed=4)
    joints = excitation.sample(500.0)
    check_limits(robot, joints, robot.limits, "excitation")
    data = simulate_data(plant, robot, joints)  # exact: every row B ddq + C dq + g + friction = tau
    rng = np.random.default_rng(24)
    t0 = 1718000000.0

    def rows(seed_shift: int) -> np.ndarray:
        """Indices of the 500 Hz samples the driver logs: about every 4th, +-1 (uneven), and
        none in a 0.4 s drop-out at 12 s."""
        k = np.arange(2, data.t.size - 2, 4)
        k = k + np.random.default_rng(seed_shift).integers(-1, 2, k.size)
        return k[(data.t[k] < 12.0) | (data.t[k] > 12.4)]

    kq, ktau = rows(1), rows(2)
    deg = 180 / np.pi
    q = data.q[kq] * deg + rng.normal(0, 0.005, (kq.size, 6))
    dq = data.dq[kq] * deg + rng.normal(0, 0.05, (kq.size, 6))
    current = (data.tau[ktau] + OFFSET) / (TORQUE_CONSTANT * GEAR) + rng.normal(0, 0.02, (ktau.size, 6))

    def write(name: str, t: np.ndarray, suffix: str, values: np.ndarray, fmt: str) -> None:
        head = ",".join(["timestamp", *(f"{j}_{suffix}" for j in names)])
        np.savetxt(
            HERE / name,
            np.column_stack([t0 + t, values]),
            fmt=["%.4f", *[fmt] * 6],
            delimiter=",",
            header=head,
            comments="",
        )

    write("ur5-positions.csv", data.t[kq], "position", q, "%.5f")
    write("ur5-velocities.csv", data.t[kq], "velocity", dq, "%.4f")
    write("ur5-currents.csv", data.t[ktau], "current", current, "%.4f")
    print(f"{kq.size} position rows, {ktau.size} current rows; max |tau| {np.abs(data.tau).max(axis=0).round(1)}")


if __name__ == "__main__":
    main()
