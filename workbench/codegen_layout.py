"""What ``workbench codegen`` writes beside the C code: every entry of the step's inputs
and outputs with its unit and meaning (layout.json), the law state's start, a test vector
from the Python step, and the README an embedded engineer reads first."""

from __future__ import annotations

import numpy as np

from .robots import Robot
from .tasks import ERRORS, REFERENCE, reference_names, yaw

HOLD = (
    "ddq_d (and the task reference's ddp, domega, ddphi) is the mean over the hold period that starts at t_k, "
    "(dq_d[k+1] - dq_d[k]) / dt, what the simulator feeds: the torque computed at t_k acts until t_k+1. "
    "The plan's sampled ddq_d(t_k) is wrong here: it differs wherever the acceleration changes within a "
    "period (at a trapezoidal profile's jumps by the whole jump), and the torque with it."
)
R_ORDER = (
    "R (the desired end-effector orientation, base frame) is stored column-major, as CasADi stores "
    "matrices: R[0,0], R[1,0], R[2,0], R[0,1], ... ; a caller that writes R row by row passes R^T, a "
    "wrong orientation reference."
)
TOLERANCE = (1e-9, 1e-9)  # make test: |got - expected| <= atol + rtol |expected|


def joint_units(kind: str) -> dict[str, str]:
    """Units of a joint's position, rate, acceleration and generalised force."""
    if kind == "prismatic":
        return {"q": "m", "dq": "m/s", "ddq": "m/s^2", "tau": "N"}
    return {"q": "rad", "dq": "rad/s", "ddq": "rad/s^2", "tau": "N m"}


def parameter_unit(name: str) -> str:
    """The unit of a dynamic parameter by its name (SCARA ``m_l1``, ``m_l1*l1``, ``I_l4``;
    URDF ``link.m``, ``link.mc_x``, ``link.I_xx``)."""
    base = name.rsplit(".", 1)[-1]
    if base.startswith("I"):
        return "kg m^2"
    if "*" in base or base.startswith("mc"):
        return "kg m"
    if base.startswith("m"):
        return "kg"
    return ""


def reference_catalog(averaged: bool) -> dict[str, tuple[str, str]]:
    """(unit, meaning) of every entry of a task reference (:data:`~workbench.tasks.REFERENCE`)."""
    hold = ", hold-averaged ({v}[k+1] - {v}[k]) / dt" if averaged else ", sampled at t_k"
    out: dict[str, tuple[str, str]] = {}
    for i, c in enumerate("xyz"):
        out[f"p[{i}]"] = ("m", f"desired end-effector position {c} (base frame)")
        out[f"dp[{i}]"] = ("m/s", f"desired end-effector velocity {c} (base frame)")
        out[f"ddp[{i}]"] = ("m/s^2", f"desired end-effector acceleration {c}" + hold.format(v="dp"))
        out[f"omega[{i}]"] = ("rad/s", f"desired end-effector angular velocity {c} (base frame)")
        out[f"domega[{i}]"] = ("rad/s^2", f"desired angular acceleration {c}" + hold.format(v="omega"))
    for j in range(3):
        for i in range(3):
            out[f"R[{i},{j}]"] = (
                "1",
                f"desired orientation R row {i} column {j} (column-major: entry {3 * j + i} of R)",
            )
    out["phi"] = ("rad", "desired yaw about z0 (unwrapped)")
    out["dphi"] = ("rad/s", "desired yaw rate")
    out["ddphi"] = ("rad/s^2", "desired yaw acceleration" + hold.format(v="dphi"))
    assert set(out) == set(reference_names())
    return out


def entries(names: list[str], catalog: dict[str, tuple[str, str]]) -> list[dict]:
    """layout.json's entries of one input or output: index, name, unit, meaning (a window's
    ``name@w`` is reference row k + w)."""
    out = []
    for i, name in enumerate(names):
        base, _, w = name.partition("@")
        unit, meaning = catalog[base]
        if w:
            meaning += f" (reference row k+{w})"
        out.append({"index": i, "name": name, "unit": unit, "meaning": meaning})
    return out


def control_catalog(robot: Robot, law, elastic: tuple[int, ...]) -> dict[str, tuple[str, str]]:
    """(unit, meaning) of every name a controller step's x, r and y use."""
    out = reference_catalog(averaged=True)
    for j, kind in zip(robot.joint_names, robot.joint_kinds, strict=True):
        u = joint_units(kind)
        out |= {
            f"q_{j}": (u["q"], "measured joint position"),
            f"dq_{j}": (u["dq"], "measured joint velocity"),
            f"q_d_{j}": (u["q"], "desired joint position"),
            f"dq_d_{j}": (u["dq"], "desired joint velocity"),
            f"ddq_d_{j}": (u["ddq"], "desired joint acceleration, hold-averaged (dq_d[k+1] - dq_d[k]) / dt"),
            f"tau_{j}": (u["tau"], "commanded joint torque (force on a prismatic joint), held until the next step"),
            f"theta_{j}": (
                u["q"],
                "measured motor position of the elastic joint, in the link's units (rotor angle / gear ratio)",
            ),
            f"dtheta_{j}": (u["dq"], "measured motor velocity of the elastic joint, in the link's units"),
            f"tip_{j}": ("m", "measured tip deflection of the flexible link the joint moves (tip sensor)"),
            f"dtip_{j}": ("m/s", "measured rate of that tip deflection (tip sensor)"),
        }
    for c in "xyz":
        out[f"f_{c}"] = ("N", f"measured force the environment exerts on the end effector, {c} (base frame)")
    for name in law.state_names(robot) or ():
        out[f"xc[{name}]"] = _state_entry(law, name)
    return out


def _state_entry(law, name: str) -> tuple[str, str]:
    if law.name == "adaptive":
        return parameter_unit(name), f"law state: the estimate pi_hat of the parameter {name}, integrated at dt"
    if name.startswith("xi_"):
        c = name[3:]
        unit = "m" if c in ("x", "y", "z") else "rad"
        return unit, f"law state: the force loop's integral term of x_F, {c} (integrated at dt)"
    return "", f"law state {name} (integrated at dt)"


def clik_catalog(robot: Robot, order: int) -> dict[str, tuple[str, str]]:
    """(unit, meaning) of every name a CLIK step's x, u, x_next and log use."""
    out = reference_catalog(averaged=False)
    for j, kind in zip(robot.joint_names, robot.joint_kinds, strict=True):
        u = joint_units(kind)
        rate = (
            "joint velocity (the last applied rate: a first-order scheme does not read it)"
            if order == 1
            else "joint velocity (the second-order CLIK's integrated state)"
        )
        out |= {
            f"q_{j}": (u["q"], "joint position (the CLIK's integrated state)"),
            f"dq_{j}": (u["dq"], rate),
            f"ddq_{j}": (
                u["ddq"],
                "0: a first-order scheme applies a rate, not an acceleration (differences of dq give ddq)"
                if order == 1
                else "applied joint acceleration over the step",
            ),
        }
    for c in ERRORS:
        unit = "m" if c in ("x", "y", "z") else "rad"
        out[f"e_{c}"] = (unit, f"task error {c}, desired minus actual (logged for every component, controlled or not)")
    out["w"] = ("", "manipulability sqrt(det(J J^T)) of the task Jacobian")
    return out


def task_reference(robot: Robot, q: np.ndarray, dq: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A consistent task reference (REFERENCE.size,) at joints (q, dq): the pose and rates
    of forward kinematics, small accelerations."""
    T, J = robot.fk(q), robot.jacobian(q)
    v = J @ dq
    parts = {
        "p": T[:3, 3],
        "dp": v[:3],
        "ddp": 0.1 * rng.normal(size=3),
        "R": T[:3, :3].flatten(order="F"),  # column-major, as the step reads it
        "omega": v[3:],
        "domega": 0.1 * rng.normal(size=3),
        "phi": [float(yaw(T[:3, :3]))],
        "dphi": [v[5]],
        "ddphi": [0.1 * rng.normal()],
    }
    return np.concatenate([np.ravel(parts[k]) for k in REFERENCE.sizes])


def readme(layout: dict, name: str, inputs: tuple[str, str], outputs: tuple[str, str], rows: int, sizes) -> str:
    """The README.md of the generated folder."""
    nx, nu = (len(layout[k]) for k in inputs)
    ny, nl = (len(layout[k]) for k in outputs)
    rtol, atol = TOLERANCE
    what = (
        f"the controller of `{layout['problem']}` (law `{layout['law']}`, robot {layout['robot']})"
        if "law" in layout
        else f"one CLIK step of `{layout['problem']}` (scheme `{layout['scheme']}`, robot {layout['robot']})"
    )
    lines = [
        f"# {name}: {what}",
        "",
        f"Generated by {layout['generator']}. Control period dt = {layout['dt']:g} s: call the step once per period.",
        "CasADi's generated C with every gain and model parameter folded in; it needs only libm.",
        "",
        "## Calling the step",
        "",
        "```c",
        f'#include "{name}.h"',
        f"casadi_real {inputs[0]}[{max(nx, 1)}], {inputs[1]}[{max(nu, 1)}], {outputs[0]}[{max(ny, 1)}], "
        f"{outputs[1]}[{max(nl, 1)}];  /* {nx}, {nu}, {ny}, {nl} entries (C has no empty arrays) */",
        f"const casadi_real *arg[{max(sizes[0], 2)}];",
        f"casadi_real *res[{max(sizes[1], 2)}];",
        f"casadi_int iw[{max(sizes[2], 1)}];",
        f"casadi_real w[{max(sizes[3], 1)}];  /* work sizes as {name}_work() gives them: static, no malloc */",
        f"arg[0] = {inputs[0]}; arg[1] = {inputs[1]}; res[0] = {outputs[0]}; res[1] = {outputs[1]};",
        f"if ({name}(arg, res, iw, w, 0)) {{ /* error */ }}",
        "```",
        "",
        "No allocation, no global state: the step is a pure function; keep the law's state yourself"
        if layout.get("xc0")
        else "No allocation, no global state: the step is a pure function.",
    ]
    if layout.get("xc0"):
        lines += [
            f"(copy `{outputs[1]}` into the `xc` entries of `{inputs[0]}` each period; start from `xc0`"
            " in layout.json, listed below).",
        ]
    lines += ["", "## Notes", ""] + [f"- {n}" for n in layout["notes"]]
    for key in (*inputs, *outputs):
        lines += ["", f"## `{key}` ({len(layout[key])} entries): {layout['parts'][key]}", ""]
        lines += ["| index | name | unit | meaning |", "|---|---|---|---|"]
        lines += [f"| {e['index']} | `{e['name']}` | {e['unit'] or '-'} | {e['meaning']} |" for e in layout[key]]
    if "xc0" in layout and layout["xc0"]:
        lines += ["", "## Initial law state `xc0`", "", layout["xc0_source"], ""]
        lines += ["| name | value | unit |", "|---|---|---|"]
        lines += [f"| `{e['name']}` | {e['value']:.17g} | {e['unit'] or '-'} |" for e in layout["xc0"]]
    lines += [
        "",
        "## The driver and the test vector",
        "",
        f"`make` builds `driver`, which reads rows of `{inputs[0]},{inputs[1]}` (comma separated, in the order above)"
        f" from stdin and writes rows of `{outputs[0]},{outputs[1]}`: `./driver < rows.csv > out.csv`.",
        "",
        f"`test_vector.csv` holds {rows} rows: a header naming each column `part.name` (R[row,col] quoted, as CSV quotes a comma), then the inputs and the"
        " outputs the Python step (workbench, CasADi) gives at them; its first row is the run's start at rest."
        f" `make test` builds the driver, runs it on the inputs and checks every output to"
        f" |got - expected| <= {atol:g} + {rtol:g} |expected| (run it after porting or changing compiler flags).",
        "",
    ]
    return "\n".join(lines)
