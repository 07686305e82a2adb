"""The sidecar schema of every CSV file a result holds: per column its name, unit and meaning.

``sim.csv`` gets ``sim.schema.json`` beside it (:func:`schema_name`), written by
:func:`~workbench.results.write_results` from the header alone and the robot the summary
records (its joint names and kinds: the SCARA's d3 is in m, m/s and N where the others are
in rad, rad/s and N m). Desired quantities carry ``_ref`` (``q_ref1``, ``x_ref``,
``fz_ref``): ``qd1`` reads as a velocity to a Robotics Toolbox user. :data:`LEGACY` maps the
names results before that wrote to today's, so that older folders read back.
"""

from __future__ import annotations

import re
from collections.abc import Callable

JOINT = {
    "revolute": {"q": "rad", "dq": "rad/s", "ddq": "rad/s^2", "tau": "N m"},
    "prismatic": {"q": "m", "dq": "m/s", "ddq": "m/s^2", "tau": "N"},
}
JOINT_MEANING = {
    "q": "position of joint {joint}",
    "dq": "velocity of joint {joint}",
    "ddq": "acceleration of joint {joint}",
    "tau": "torque (force on a prismatic joint) of joint {joint}",
    "q_ref": "reference (desired) position of joint {joint}",
    "dq_ref": "reference (desired) velocity of joint {joint}",
    "ddq_ref": "reference (desired) acceleration of joint {joint}",
    "theta": "motor position of elastic joint {joint} (through the gear, in the joint's units)",
    "dtheta": "motor velocity of elastic joint {joint} (in the joint's units)",
    "max_abs_tau": "largest |torque| (force on a prismatic joint) of joint {joint} over the run",
}
POSE = {
    "x": ("m", "end-effector position x, base frame"),
    "y": ("m", "end-effector position y, base frame"),
    "z": ("m", "end-effector position z, base frame"),
    "phi": ("rad", "end-effector yaw (rotation about the base z axis), unwrapped"),
    "dx": ("m/s", "end-effector velocity x, base frame"),
    "dy": ("m/s", "end-effector velocity y, base frame"),
    "dz": ("m/s", "end-effector velocity z, base frame"),
    "dphi": ("rad/s", "yaw rate"),
    "ddx": ("m/s^2", "end-effector acceleration x, base frame"),
    "ddy": ("m/s^2", "end-effector acceleration y, base frame"),
    "ddz": ("m/s^2", "end-effector acceleration z, base frame"),
    "ddphi": ("rad/s^2", "yaw acceleration"),
    "rx": ("rad", "orientation as a rotation vector, x, base frame"),
    "ry": ("rad", "orientation as a rotation vector, y, base frame"),
    "rz": ("rad", "orientation as a rotation vector, z, base frame"),
    "wx": ("rad/s", "angular velocity x, base frame"),
    "wy": ("rad/s", "angular velocity y, base frame"),
    "wz": ("rad/s", "angular velocity z, base frame"),
    "fx": ("N", "force the environment exerts on the end effector, x, base frame"),
    "fy": ("N", "force the environment exerts on the end effector, y, base frame"),
    "fz": ("N", "force the environment exerts on the end effector, z, base frame"),
    "ex": ("m", "position error x, desired minus actual"),
    "ey": ("m", "position error y, desired minus actual"),
    "ez": ("m", "position error z, desired minus actual"),
    "ephi": ("rad", "yaw error, desired minus actual, wrapped"),
    "erx": ("rad", "orientation error: rotation vector of R_d R^T, x, base frame"),
    "ery": ("rad", "orientation error: rotation vector of R_d R^T, y, base frame"),
    "erz": ("rad", "orientation error: rotation vector of R_d R^T, z, base frame"),
}
FIXED = {
    "t": ("s", "time since the start"),
    "w": ("", "manipulability sqrt(det(J J^T)) of the task Jacobian (units of its rows' product)"),
    "depth": ("m", "penetration of the end effector into the first plane (> 0: in contact)"),
    "U": ("J", "potential energy of the field at the end effector"),
    "distance": ("m", "distance to the goal's centre over the field's position coordinates"),
    "task_index": ("", "index of the task in [manipulability] tasks"),
    "point": ("", "index of the point in [manipulability] positions"),
    "sigma_ratio": ("", "sigma_min / sigma_max of the task Jacobian"),
    "sigma_max": ("", "largest singular value of the task Jacobian (its rows' units per joint unit)"),
    "sigma_min": ("", "smallest singular value of the task Jacobian (its rows' units per joint unit)"),
    "run": ("", "index of the run, in the order of compare.json"),
    "max_joint_error": ("rad, m", "largest joint error over the run"),
    "rms_joint_error": ("rad, m", "rms joint error over the run"),
    "max_position_error_m": ("m", "largest end-effector position error"),
    "rms_position_error_m": ("m", "rms end-effector position error"),
    "max_position_error_last_s_m": ("m", "largest end-effector position error over the last second"),
    "saturation_count": ("", "control steps with a torque clipped at its limit"),
    "chattering": ("", "total variation of the torque over the run divided by its range"),
    "step_us": ("us", "time per control step"),
    "name": ("", "parameter (beta<i>: a base parameter; else an entry of pi)"),
    "kind": ("", "base: a base parameter; pi: an entry of the full parameter vector"),
    "combination": ("", "the combination of pi the base parameter is"),
    "true": ("SI", "the true value (kg, kg m, kg m^2 by the parameter)"),
    "prior": ("SI", "the prior's value, the URDF's (kg, kg m, kg m^2 by the parameter)"),
}


def schema_name(csv_name: str) -> str:
    """The sidecar's file name: ``sim.csv`` -> ``sim.schema.json``."""
    return csv_name[: -len(".csv")] + ".schema.json" if csv_name.endswith(".csv") else csv_name + ".schema.json"


def parameter_unit(name: str) -> str:
    """The unit of a dynamic parameter by its name (the SCARA's ``m_l2``, ``m_l2*l2``,
    ``I_m3``; a URDF body's ``link.m``, ``link.mc_x``, ``link.I_xx``; friction)."""
    leaf = name.rsplit(".", 1)[-1]
    if leaf.startswith("mc_") or ("*" in leaf and "^2" not in leaf and not leaf.startswith("I")):
        return "kg m"
    if leaf == "m" or (leaf.startswith("m_") and "*" not in leaf):
        return "kg"
    if leaf.startswith("I") or "^2" in leaf:
        return "kg m^2"
    if leaf in ("viscous",):
        return "N m s/rad"
    if leaf in ("coulomb", "offset"):
        return "N m"
    return "SI"


def describe_column(name: str, joint_names: list[str], joint_kinds: list[str]) -> dict:
    """``{"name", "unit", "meaning"}`` of a column; a name no rule knows gets an empty unit
    and the meaning ``"(not described)"`` (tests keep every written column described)."""
    for rule in RULES:
        found = rule(name, joint_names, joint_kinds)
        if found is not None:
            unit, meaning = found
            return {"name": name, "unit": unit, "meaning": meaning}
    return {"name": name, "unit": "", "meaning": "(not described)"}


def _joint(name: str, names: list[str], kinds: list[str]):
    m = re.fullmatch(r"(q|dq|ddq|tau|q_ref|dq_ref|ddq_ref|theta|dtheta|max_abs_tau)(\d+)(?:_(\w+))?", name)
    if not m or not 1 <= int(m[2]) <= len(kinds):
        return None
    j = int(m[2]) - 1
    base = {"q_ref": "q", "dq_ref": "dq", "ddq_ref": "ddq", "theta": "q", "dtheta": "dq", "max_abs_tau": "tau"}
    unit = JOINT[kinds[j]][base.get(m[1], m[1])]
    meaning = JOINT_MEANING[m[1]].format(joint=f"{j + 1} ({names[j]})")
    if m[3]:  # validation.csv: tau1_wls, the torque a method's estimate predicts
        if m[1] != "tau":
            return None
        meaning = f"torque of joint {j + 1} ({names[j]}) that the {m[3]} estimate predicts"
    elif m[1] == "tau":
        meaning += " (applied, held over the period)"
    return unit, meaning


def _pose(name: str, names, kinds):
    m = re.fullmatch(r"(\w+?)(_ref)?", name)
    if m and m[1] in POSE and (m[2] is None or m[1] in ("x", "y", "z", "phi", "fx", "fy", "fz")):
        unit, meaning = POSE[m[1]]
        return (unit, "reference (desired) " + meaning) if m[2] else (unit, meaning)
    return None


def _fixed(name: str, names, kinds):
    return FIXED.get(name)


def _goal(name: str, names, kinds):
    m = re.fullmatch(r"goal_(x|y|z|phi)", name)
    if m:
        return ("rad" if m[1] == "phi" else "m"), f"centre of the goal's term, {m[1]}"
    return None


def _pi_hat(name: str, names, kinds):
    m = re.fullmatch(r"pi_hat_(.+)", name)
    if m:
        return parameter_unit(m[1]), f"adaptive estimate of the parameter {m[1]}"
    return None


def _estimate(name: str, names, kinds):
    m = re.fullmatch(r"(ols|wls|consistent|pseudo_inertia)(_std|_rel_std_percent)?", name)
    if not m:
        return None
    if m[2] == "_rel_std_percent":
        return "%", f"relative std of the {m[1]} estimate"
    what = "std of the " if m[2] else ""
    return "SI", f"{what}{m[1]} estimate (kg, kg m, kg m^2 by the parameter)"


def _joint_named(name: str, names, kinds):
    if name in names:  # an excitation exported for a controller: a column per joint by its name
        j = names.index(name)
        return JOINT[kinds[j]]["q"], f"position of joint {j + 1} ({name})"
    return None


def _flexible(name: str, names, kinds):
    m = re.fullmatch(r"(eta|deta|tip)(\d+)", name)
    if not m:
        return None
    if m[1] == "tip":  # tip<j>: j the joint that moves the link
        j = int(m[2]) - 1
        link = f"{j + 1} ({names[j]})" if j < len(names) else m[2]
        return "m", f"tip deflection of the flexible link moved by joint {link}, in the link's frame"
    what = "coordinate" if m[1] == "eta" else "rate"
    unit = "m kg^0.5" if m[1] == "eta" else "m kg^0.5/s"
    return (
        unit,
        f"modal {what} {m[2]} of the flexible links (mass-normalized modes, the links' modes one after the other)",
    )


RULES: tuple[Callable, ...] = (_fixed, _joint, _pose, _goal, _pi_hat, _estimate, _joint_named, _flexible)

LEGACY = {  # names of results written before the _ref names -> today's
    **{k: f"{k[0]}_ref" if len(k) == 2 else "phi_ref" for k in ("xd", "yd", "zd", "phid")},
    **{f"fd{a}": f"f{a}_ref" for a in "xyz"},
}


def legacy_name(name: str) -> str:
    """Today's name of a column an older result wrote (``qd3`` -> ``q_ref3``, ``xd`` ->
    ``x_ref``, ``fdz`` -> ``fz_ref``), other names as they are."""
    m = re.fullmatch(r"qd(\d+)", name)
    if m:
        return f"q_ref{m[1]}"
    return LEGACY.get(name, name)


def csv_schema(file: str, columns: list[str], robot: dict) -> dict:
    """The sidecar document of ``file`` with header ``columns``; ``robot``: the summary's
    robot (``joint_names``, ``joint_kinds``)."""
    names = list(robot.get("joint_names", []))
    kinds = list(robot.get("joint_kinds", ["revolute"] * len(names)))
    return {
        "file": file,
        "format": "CSV, a header line of the names below, then one row a sample",
        "columns": [describe_column(c, names, kinds) for c in columns],
    }


SUFFIX_UNITS = (("_m", "m"), ("_s", "s"), ("_us", "us"), ("_percent", "%"), ("_N", "N"), ("_J", "J"), ("_kg", "kg"))
RUN_COLUMNS = {
    "index": ("", "index of the run in the grid"),
    "trial": ("", "Optuna's number of the trial"),
    "id": ("", "the run's id (its overrides' hash)"),
    "status": ("", "ok, failed or diverged"),
    "state": ("", "Optuna's state of the trial"),
    "feasible": ("", "whether the trial completed and met every constraint"),
    "error": ("", "the run's one-line error, empty when it ran"),
    "time_s": ("s", "wall time of the run"),
}


def metric_unit(key: str) -> str:
    """The unit a summary key's name states by its suffix (``max_position_error_m``: m), else ''."""
    leaf = key.rsplit(".", 1)[-1]
    return next((unit for suffix, unit in SUFFIX_UNITS if leaf.endswith(suffix)), "")


def runs_schema(file: str, columns: list[str], keys: list[str], metrics: tuple[str, ...]) -> dict:
    """The sidecar of sweep.csv or trials.csv: a row per run, the overrides ``keys`` (the
    problem's keys set by --set or the sweep table) and the summary's ``metrics``."""
    described = []
    for c in columns:
        if c in keys:
            unit, meaning = "", f"the value of the problem key {c} in this run"
        elif c in metrics:
            unit, meaning = metric_unit(c), f"the run's summary value {c}"
        else:
            unit, meaning = RUN_COLUMNS.get(c, ("", "(not described)"))
        described.append({"name": c, "unit": unit, "meaning": meaning})
    return {"file": file, "format": "CSV, a header line of the names below, then one row a run", "columns": described}
