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

Run from the repository root: ``python bench/make_identify_logs.py`` (writes problems/).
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


def main() -> None:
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
