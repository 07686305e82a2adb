"""``workbench report RESULT_DIR``: one self-contained HTML page per result folder.

index.html shows the problem file, the summary as tables with units (taken from the keys'
suffixes: ``_m``, ``_s``, ``_N``, ...), every plot, the animation, a side-by-side table for a
comparison, and links to the CSV and JSON files. Everything it references is in the folder
and referenced relatively, so the folder can be opened offline or sent as it is.
"""

from __future__ import annotations

import html
import json
import os
import re
import tempfile
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from .errors import WorkbenchError
from .results import ResultFolder, current_umask

# the unit of a summary key by its suffix, longest first
UNITS = (
    ("_Ns_per_m", "N s/m"),
    ("_N_per_m", "N/m"),
    ("_m_per_s2", "m/s^2"),
    ("_m_per_s", "m/s"),
    ("_rad_per_s", "rad/s"),
    ("_m_per_unit", "m per unit"),
    ("_per_s2", "1/s^2"),
    ("_per_s", "1/s"),
    ("_percent", "%"),
    ("_rad", "rad"),
    ("_deg", "deg"),
    ("_hz", "Hz"),
    ("_us", "us"),
    ("_kg", "kg"),
    ("_m", "m"),
    ("_s", "s"),
    ("_N", "N"),
    ("_J", "J"),
)
NAMED_UNITS = {"duration": "s"}  # keys without a suffix
MOVING = ("animation.gif", "animation.mp4")
STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.9em; display: block; overflow-x: auto; max-width: 100%; }
td, th { border: 1px solid #ddd; padding: 2px 8px; text-align: left; vertical-align: top; }
th { background: #f4f4f4; } td.num { font-family: monospace; text-align: right; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { display: block; margin: 0.8em 0; } figure img { width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #555; } .missing { color: #b00; }
"""


JOINT_UNITS = {
    "revolute": {"q": "rad", "dq": "rad/s", "ddq": "rad/s^2", "jerk": "rad/s^3", "tau": "N m", "": ""},
    "prismatic": {"q": "m", "dq": "m/s", "ddq": "m/s^2", "jerk": "m/s^3", "tau": "N", "": ""},
}
JOINT_VECTORS = (  # summary keys whose lists hold one value a joint, and the quantity of each
    (r"max_(dq|ddq|tau)_ratio", ""),
    (r"(max_abs_tau|tau_max|max_tau|residual_rms|validation_rms|validation_max)", "tau"),
    (r"(dq_max|max_joint_rate|max_dq|rate_at_spike)", "dq"),
    (r"(ddq_max|max_ddq)", "ddq"),
    (r"peak_jerk", "jerk"),
    (r"(q_min|q_max|q0|joint_limit_excess|(max|rms)_joint_error_per_joint)", "q"),
    (r"(K_P|K_D|K_I|Lambda)", ""),  # joint-space gains: per joint, their units by the law
)


@dataclass(frozen=True)
class Joints:
    """The robot's joints as the summary records them: names and kinds (revolute, prismatic)."""

    names: tuple[str, ...] = ()
    kinds: tuple[str, ...] = ()

    @classmethod
    def of(cls, robot: dict) -> Joints:
        n = robot.get("n") if isinstance(robot.get("n"), int) else 0
        names = robot.get("joint_names") if isinstance(robot.get("joint_names"), list) else None
        kinds = robot.get("joint_kinds") if isinstance(robot.get("joint_kinds"), list) else None
        names = tuple(str(x) for x in names) if names and len(names) == n else tuple(f"joint {i + 1}" for i in range(n))
        return cls(names, tuple(kinds) if kinds and len(kinds) == n else ())

    def rows(self, key: str, value) -> list[tuple[str, str, object]] | None:
        """``key``'s value as one row a joint (name, unit, value), if it is a known vector
        of one value a joint; None otherwise."""
        if not (isinstance(value, list) and len(value) == len(self.names) and value and _numeric(value)):
            return None
        quantity = next((q for pattern, q in JOINT_VECTORS if re.fullmatch(pattern, key)), None)
        if quantity is None:
            return None
        units = [JOINT_UNITS.get(k, {}).get(quantity, "") for k in self.kinds] or [""] * len(self.names)
        return [(f"{key} · {name}", unit, v) for name, unit, v in zip(self.names, units, value, strict=True)]


def unit_of(key: str) -> tuple[str, str]:
    """(name, unit) of a summary key: ``max_normal_force_N`` -> (max_normal_force, N)."""
    if key in NAMED_UNITS:
        return key, NAMED_UNITS[key]
    if key.endswith("_last_s"):  # a measure over the last second: its unit is not seconds
        return key, ""
    for suffix, unit in UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            return key[: -len(suffix)], unit
    return key, ""


def _number(x) -> str:
    if x is None:
        return "null"
    if isinstance(x, bool):
        return str(x).lower()
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def _value(x) -> str:
    """A value as short text: numbers to 4 digits, short lists in full, long ones by range,
    an absolute path by its file name (a page is sent to others: this machine's folders stay
    in summary.json)."""
    if isinstance(x, list):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
            if len(x) <= 10:
                return "[" + ", ".join(_number(v) for v in x) + "]"
            return f"{len(x)} values from {_number(min(x))} to {_number(max(x))}"
        if all(isinstance(v, list) for v in x) and len(x) <= 8:
            return "[" + "; ".join(_value(v)[1:-1] for v in x) + "]"
        if all(isinstance(v, str) for v in x):
            return ", ".join(x)
        return json.dumps(x)[:200]  # a mixed list, as JSON
    if isinstance(x, str) and os.path.isabs(
        x
    ):  # a path of the machine that ran it: the file's name is what a reader needs
        return Path(x).name
    return _number(x)  # dicts never get here: they are sections


def _numeric(v) -> bool:
    """Right-aligned digits for numbers and lists of them, text for the rest."""
    if isinstance(v, list):
        return bool(v) and all(_numeric(i) for i in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cell(text: str, numeric: bool) -> str:
    return f'<td class="num">{html.escape(text)}</td>' if numeric else f"<td>{html.escape(text)}</td>"


def _rows_table(rows: list[tuple[str, str, object]], anchor: str) -> str:
    body = "".join(
        f"<tr><th>{html.escape(name)}</th>{_cell(_value(v), _numeric(v))}<td>{html.escape(unit)}</td></tr>"
        for name, unit, v in rows
    )
    return f'<table id="{html.escape(anchor)}"><tr><th>quantity</th><th>value</th><th>unit</th></tr>{body}</table>'


def _records_table(items: list[dict], anchor: str) -> str:
    """A list of dicts (segments, points, terms) as one row per item."""
    keys: list[str] = []
    for item in items:
        keys += [k for k in item if k not in keys and not isinstance(item[k], dict)]
    head = "".join(f"<th>{html.escape(n)}{f' [{html.escape(u)}]' if u else ''}</th>" for n, u in map(unit_of, keys))
    body = "".join(
        "<tr>" + "".join(_cell(_value(item.get(k, "")), _numeric(item.get(k))) for k in keys) + "</tr>"
        for item in items
    )
    return f'<table id="{html.escape(anchor)}"><tr>{head}</tr>{body}</table>'


def _runs_table(runs: dict, anchor: str, joints: Joints | None = None) -> str:
    """Side by side: a row per scalar metric the runs share (a joint vector a row per
    joint, named and in its unit), a column per run."""
    labels = list(runs)
    keys = [k for k in runs[labels[0]] if k != "label" and all(_comparable(r.get(k)) for r in runs.values())]
    keys = [k for k in keys if not isinstance(runs[labels[0]][k], str) or len({r[k] for r in runs.values()}) > 1]
    head = "<th>quantity</th><th>unit</th>" + "".join(f"<th>{html.escape(str(label))}</th>" for label in labels)
    lines: list[tuple[str, str, list]] = []
    for k in keys:
        split = [joints.rows(k, runs[label][k]) for label in labels] if joints is not None else [None]
        if all(r is not None for r in split):
            lines += [(row[0], row[1], [r[j][2] for r in split]) for j, row in enumerate(split[0])]
        else:
            lines.append((*unit_of(k), [runs[label][k] for label in labels]))
    body = "".join(
        f"<tr><th>{html.escape(name)}</th><td>{html.escape(unit)}</td>"
        + "".join(_cell(_value(v), _numeric(v)) for v in values)
        + "</tr>"
        for name, unit, values in lines
    )
    return f'<table id="{html.escape(anchor)}" class="compare"><tr>{head}</tr>{body}</table>'


def _is_scalar(v) -> bool:
    return isinstance(v, (int, float, str))  # bool is an int


def _comparable(v) -> bool:
    """A number, a text or a short list of numbers (max |tau| per joint): one cell per run."""
    return _is_scalar(v) or (isinstance(v, list) and 0 < len(v) <= 10 and _numeric(v))


def _is_runs(v) -> bool:
    return isinstance(v, dict) and len(v) >= 1 and all(isinstance(r, dict) for r in v.values())


PI_KEYS = ("pi_names", "plant_pi", "model_pi", "pi_hat_final", "pi_hat")  # shown as the parameter table


def _section(name: str, data: dict, depth: int = 0, joints: Joints = Joints(), unit: str = "") -> str:
    """A summary section: its scalars and short lists as one table (a joint vector a row per
    joint, with its unit; numbers without a unit of their own take ``unit``, the section's:
    ``timings_s``), a table per parameter where the section holds pi vectors, the estimates
    as ``workbench identify`` prints them, then its parts."""
    anchor = anchor_of("summary-" + name)
    named = isinstance(data.get("pi_names"), list)
    rows: list[tuple[str, str, object]] = []
    for k, v in data.items():
        if isinstance(v, dict) or _list_of_dicts(v) or (named and k in PI_KEYS):
            continue
        per_joint = joints.rows(k, v)
        if per_joint is not None:
            rows += per_joint
            continue
        key, own = unit_of(k)
        rows.append((key, own or (unit if _numeric(v) else ""), v))
    parts = [_rows_table(rows, anchor)] if rows else [f'<div id="{html.escape(anchor)}"></div>']
    if "base_parameters" in data and isinstance(data.get("methods"), dict):
        parts.append(_identification_table(data, anchor_of("summary-" + name + "-estimates")))
    if named and not isinstance(data.get("methods"), dict):  # an identification's: a table per method
        parts.append(_parameter_table(name, data))
    for k, v in data.items():
        title = f"{name}.{k}"
        tag = "h3" if depth == 0 else "h4"
        side = _with_main(name, data, v) if k == "compare" and _is_runs(v) else v
        if named and k in PI_KEYS:
            continue
        if k in ("runs", "compare") and _is_runs(side) and len(side) > 1:
            table = _runs_table(side, anchor_of("summary-" + title), joints)
            parts.append(f"<{tag}>{html.escape(title)}: side by side</{tag}>" + table)
            each = "".join(
                f"<{tag}>{html.escape(title)}.{html.escape(label)}</{tag}>"
                + _section(f"{title}.{label}", run, depth + 1, joints)
                for label, run in v.items()
            )
            parts.append(f"<details><summary>each run in full</summary>{each}</details>")
        elif isinstance(v, dict) and v:
            methods = name.endswith("identify") and k == "methods"
            inner = {m: _with_pi(e, data) for m, e in v.items()} if methods else v
            parts.append(
                f"<{tag}>{html.escape(title)}</{tag}>" + _section(title, inner, depth + 1, joints, unit_of(k)[1])
            )
        elif _list_of_dicts(v):
            parts.append(f"<{tag}>{html.escape(title)}</{tag}>" + _records_table(v, anchor_of("summary-" + title)))
    return "".join(parts)


def _with_pi(method: dict, ident: dict):
    """An identify method's section with the parameter names, truth and prior of its stage,
    so that its pi_hat shows as a table of parameters."""
    if not isinstance(method, dict) or "pi_hat" not in method or "pi_names" not in ident:
        return method
    return {**method, **{k: ident[k] for k in ("pi_names", "plant_pi", "model_pi") if k in ident}}


def _parameter_table(name: str, data: dict) -> str:
    """pi a parameter a row: its name, unit, the plant's value, the model's and the estimate
    (a control run's final pi_hat, an identification's pi_hat) where the section has them."""
    from .schema import parameter_unit

    names = [str(x) for x in data["pi_names"]]
    estimate = data.get("pi_hat_final", data.get("pi_hat"))
    if isinstance(estimate, dict):
        estimate = [estimate.get(n) for n in names]
    columns = [(title, data.get(k)) for title, k in (("plant", "plant_pi"), ("model", "model_pi"))]
    columns.append(("estimate", estimate))
    columns = [(t, c) for t, c in columns if isinstance(c, list) and len(c) == len(names)]
    head = "<th>parameter</th><th>unit</th>" + "".join(f"<th>{t}</th>" for t, _ in columns)
    body = "".join(
        f"<tr><th>{html.escape(n)}</th><td>{html.escape(parameter_unit(n))}</td>"
        + "".join(_cell(_value(c[i]), _numeric(c[i])) for _, c in columns)
        + "</tr>"
        for i, n in enumerate(names)
    )
    anchor = anchor_of("summary-" + name + (".pi_hat_final" if "pi_hat_final" in data else "-parameters"))
    return f'<table id="{html.escape(anchor)}"><tr>{head}</tr>{body}</table>'


def _identification_table(ident: dict, anchor: str) -> str:
    """The estimates as ``workbench identify`` prints them: a row per base parameter."""
    from .identification.table import identification_notes, identification_rows

    try:
        rows = identification_rows(ident)
        notes = identification_notes(ident)
    except (KeyError, IndexError, TypeError, ValueError):  # a summary written by hand, or older
        return ""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    body = "".join(
        f"<tr><th>{html.escape(r[0])}</th>" + "".join(_cell(c, True) for c in r[1:]) + "</tr>" for r in rows[1:]
    )
    return f'<table id="{html.escape(anchor)}"><tr>{head}</tr>{body}</table>' + "".join(
        f"<p>{html.escape(line)}</p>" for line in notes
    )


def _with_main(name: str, data: dict, runs: dict) -> dict:
    """A stage's compared runs with its main run first, where the main run is kept apart."""
    label = str(data.get("label") or data.get("method") or f"{name} (main)")
    if label in runs:
        return runs
    return {label: {k: x for k, x in data.items() if k != "compare" and _comparable(x)}, **runs}


def anchor_of(text: str) -> str:
    """An HTML id for a summary path: letters, digits, - and _ only."""
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text)


def _list_of_dicts(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(i, dict) for i in v)


def _own_file(folder: Path, name: str) -> bool:
    """Whether ``name`` is a file of the folder itself: a plain name, no path, no link out
    (a received result's summary.json may list ``/etc/passwd`` or ``../x``)."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        return False
    path = folder / name
    try:
        return path.is_file() and not path.is_symlink() and path.resolve().parent == folder.resolve()
    except (OSError, ValueError):
        return False


def _url(name: str) -> str:
    """A file name as a relative URL in an attribute: percent-encoded, so no quote or
    character of the name can end the attribute or make it another scheme."""
    return urllib.parse.quote(name, safe="")


def _inline(folder: Path, name: str) -> str:
    """A file of the folder as a data URL: the page carries it (``--single-file``)."""
    import base64

    kind = {".png": "image/png", ".gif": "image/gif", ".mp4": "video/mp4"}[Path(name).suffix.lower()]
    return f"data:{kind};base64," + base64.b64encode((folder / name).read_bytes()).decode("ascii")


def render(folder: Path, single_file: bool = False) -> str:
    """The page of a result folder (the text of index.html); ``single_file``: the plots and
    the animation inlined, so the page alone can be sent (the data files are listed, not
    linked)."""
    src = (lambda name: _inline(folder, name)) if single_file else _url
    summary = ResultFolder.from_folder(folder).summary
    problem = summary.get("problem")
    if not isinstance(problem, dict):
        raise WorkbenchError(f"{folder / 'summary.json'}: not a workbench summary (no problem recorded)")
    files = [f for f in summary.get("files", []) if isinstance(f, str)]
    files += [m for m in MOVING if (folder / m).is_file() and m not in files]
    present = [f for f in files if _own_file(folder, f) and f != "index.html"]
    missing = [f for f in files if f not in present and f != "index.html"]
    name = html.escape(str(problem.get("name", folder.name)))
    out = [f"<!doctype html><html><head><meta charset='utf-8'><title>{name}</title><style>{STYLE}</style></head><body>"]
    out.append(f"<h1>{name}</h1><p>{html.escape(str(problem.get('description', '')))}</p>")
    robot = summary.get("robot", {})
    robot = robot if isinstance(robot, dict) else {}
    out.append(
        f"<p>robot <b>{html.escape(str(robot.get('name', '?')))}</b> ({html.escape(str(robot.get('n', '?')))} joints)</p>"
    )
    moving = [m for m in MOVING if m in present]
    for m in moving:
        if m.endswith(".gif"):
            out.append(f'<h2>Animation</h2><img id="animation" src="{src(m)}" alt="the moving robot">')
        else:
            out.append(f'<h2>Animation</h2><video id="animation" src="{src(m)}" controls></video>')
    if "compare.json" in present:
        try:
            runs = json.loads((folder / "compare.json").read_text())
        except ValueError:
            runs = None
        if _is_runs(runs):
            out.append("<h2>Comparison</h2>" + _runs_table(runs, "compare", Joints.of(robot)))
    if "sweep.csv" in present:
        out.append(_sweep_rows(folder / "sweep.csv"))
    main = _main_stage(summary)
    plots = [f for f in present if f.endswith(".png")]
    own = ("control", "compare") if main == "control" else (main or "",)
    plots.sort(key=lambda p: not p.startswith(own))  # the main stage's plots first, the rest as written
    if plots:
        out.append("<h2>Plots</h2>")
        out += [
            (
                f'<figure><img src="{src(p)}" alt="{html.escape(caption(p))}">'
                if single_file
                else f'<figure><a href="{_url(p)}"><img src="{_url(p)}" alt="{html.escape(caption(p))}"></a>'
            )
            + f"<figcaption>{html.escape(caption(p))}</figcaption></figure>"
            for p in plots
        ]
    out.append("<h2>Summary</h2>")
    joints = Joints.of(robot)
    keys = [k for k in summary if k != "files"]
    keys.sort(key=lambda k: k != main)  # the problem's own result first: a control run's table before the plan's
    for key in keys:
        value = summary[key]
        out.append(f"<h2>{html.escape(key)}</h2>")
        out.append(
            _section(key, value, 0, joints, unit_of(key)[1])
            if isinstance(value, dict)
            else _rows_table([(key, "", value)], anchor_of("summary-" + key))
        )
    if "problem.toml" in present:
        out.append(
            f"<h2>Problem file</h2><pre id='problem'>{html.escape((folder / 'problem.toml').read_text(errors='replace'))}</pre>"
        )
    data = [f for f in present if not f.endswith(".png") and f not in moving]
    if single_file:
        out.append(
            "<h2>Files</h2><p>in the result folder, beside this page:</p><ul>"
            + "".join(f"<li>{html.escape(f)}</li>" for f in data)
            + "</ul>"
        )
    else:
        out.append(
            "<h2>Files</h2><ul>" + "".join(f'<li><a href="{_url(f)}">{html.escape(f)}</a></li>' for f in data) + "</ul>"
        )
    if missing:
        out.append(
            f"<p class='missing'>listed in summary.json but not in the folder: {html.escape(', '.join(missing))}</p>"
        )
    out.append("</body></html>\n")
    return "\n".join(out)


CAPTIONS = {  # what each plot shows, for a reader who has not seen the code
    "ellipsoids_3d.png": "Manipulability ellipsoids (velocity, force, dynamic) at each point, in 3-D",
    "ellipsoids_top.png": "The same ellipsoids seen from above",
    "path_3d.png": "The planned path in the workspace, with its points and segments",
    "speed_profiles.png": "Speed along each segment: the trapezoidal profiles",
    "plan_timeseries.png": "Position, velocity and acceleration of the plan over time",
    "time_optimal.png": "Time-optimal retiming: the trapezoid NLP against TOPP-RA and Ruckig",
    "circle_substitution.png": "Circles the planner drew where the table's plane could not hold them",
    "ik_errors.png": "Inverse kinematics: the task error of each run over time",
    "ik_joints.png": "Inverse kinematics: the joint motion",
    "ik_manipulability.png": "Manipulability w along the motion",
    "ik_path_3d.png": "The end effector's path against the desired one",
    "control_path.png": "Closed loop: the end effector's path against the reference",
    "control_torques.png": "Closed loop: the applied torques, with the limits",
    "control_errors.png": "Closed loop: the tracking error of each run",
    "control_force.png": "Contact: the normal force on the end effector",
    "control_adaptation.png": "Adaptive control: the parameter estimates over time",
    "control_deflection.png": "Elastic joints: the deflection theta - q of each joint",
    "control_flexible.png": "Flexible links: the tip deflection and the modal energy of each run",
    "compare_torques.png": "The torques of every compared run",
    "identify_excitation.png": "Identification: the excitation trajectory",
    "identify_parameters.png": "Identification: the estimated parameters against the truth or the prior",
    "identify_validation.png": "Identification: predicted against measured torques on held-out data",
    "potentials_field.png": "Artificial potentials: the field, its terms and the paths through it",
    "potentials_energy.png": "Artificial potentials: kinetic and potential energy",
    "potentials_joint_rates.png": "Artificial potentials: the joint rates against their limits",
    "potentials_path3d.png": "Artificial potentials: the paths in 3-D",
}
STAGE_ORDER = ("manipulability", "plan", "ik", "control", "identify", "potentials")  # the order stages run in


def caption(name: str) -> str:
    """A plot's caption: what it shows (the file's name where none is known)."""
    text = CAPTIONS.get(name)
    if text is None and name.startswith("sweep"):
        text = "Sweep: " + name.removesuffix(".png").removeprefix("sweep-").replace("-", " ")
    return f"{text} ({name})" if text else name


def _main_stage(summary: dict) -> str | None:
    """The stage whose result the problem is about: the last one that ran."""
    ran = [s for s in STAGE_ORDER if isinstance(summary.get(s), dict)]
    return ran[-1] if ran else None


SWEEP_ROWS = 500  # rows of a sweep shown on the page; sweep.csv has them all


def _sweep_rows(path: Path) -> str:
    """A sweep's runs (sweep.csv) as a table, a row per run, failed runs marked."""

    try:
        rows = _csv_rows(path)
    except (OSError, ValueError, UnicodeDecodeError):
        return "<p class='missing'>sweep.csv could not be read</p>"
    shown = rows[:SWEEP_ROWS]
    more = f"<p>{len(rows) - SWEEP_ROWS} more rows in sweep.csv</p>" if len(rows) > SWEEP_ROWS else ""
    cols = [c for c in (rows[0] if rows else {}) if c != "id"]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        ("<tr>" if r.get("status") == "ok" else "<tr class='missing'>")
        + "".join(_cell(_value(_as_number(r[c])), _numeric(_as_number(r[c]))) for c in cols)
        + "</tr>"
        for r in shown
    )
    return f"<h2>Sweep ({len(rows)} runs)</h2><table id='sweep'><tr>{head}</tr>{body}</table>{more}"


def _as_number(text: str):
    try:
        return float(text) if text not in ("", "nan") else text
    except ValueError:
        return text


def write(folder: str | Path, single_file: bool = False) -> Path:
    """Write FOLDER/index.html (whole or not at all) and return its path; ``single_file``:
    FOLDER/report.html, one file with the plots inlined, to send."""
    folder = Path(folder)
    page = render(folder, single_file)
    target = folder / ("report.html" if single_file else "index.html")
    tmp = None
    try:  # a read-only or full file system: one line, and the page that was there stays
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, target)
    except OSError as exc:
        raise WorkbenchError(
            f"{target}: could not write the report ({exc.strerror or exc}); nothing was replaced"
        ) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _csv_rows(path: Path) -> list[dict[str, str]]:
    """A CSV file's rows as dicts of text (sweep.csv, as the page shows it)."""
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))
