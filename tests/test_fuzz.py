"""Fuzzing what users type: random [ik] and [plan] tables either solve or give one WorkbenchError line."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tests.helpers import toml_value
from workbench.errors import WorkbenchError
from workbench.solve import solve

PLAN = """
[robot]
model = "scara"
[plan]
rate = 200
time_optimal = { enabled = false }
[[plan.points]]
t = 0
position = [0.7, 0.1, 0.5]
[[plan.points]]
t = 0.5
position = [0.65, 0.2, 0.45]
angle = 0.3
[[plan.segments]]
kind = "line"
"""

scalars = st.one_of(
    st.integers(-3, 100),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.text(st.characters(codec="utf-8"), max_size=6),
    st.booleans(),
    st.lists(st.floats(-3, 3), max_size=5),
)
pos = st.floats(0.01, 3000.0)
four = st.lists(st.floats(-0.3, 0.3), min_size=4, max_size=4)
COMPONENTS = ["x", "y", "z", "phi", "rx", "ry", "rz"]
VALID = {  # values a user would plausibly write for each key, some of them wrong in combination
    "law": st.sampled_from(["first_order", "second_order"]),
    "resolver": st.sampled_from(["inverse", "transpose", "pinv", "dls", "qp", "offline"]),
    "task": st.lists(st.sampled_from(COMPONENTS), min_size=1, max_size=5, unique=True),
    "K": st.one_of(pos, st.lists(pos, min_size=1, max_size=5)),
    "K_P": pos,
    "K_D": pos,
    "k0": st.floats(0.0, 20.0),
    "null_damping": st.floats(0.0, 5.0),
    "q0_offset": four,
    "dls": st.fixed_dictionaries(
        {}, optional={"damping": st.floats(0, 0.5), "damping_max": st.floats(0, 0.5), "w_threshold": st.floats(0, 0.1)}
    ),
    "qp": st.fixed_dictionaries(
        {},
        optional={
            "mode": st.sampled_from(["equality", "weighted"]),
            "solver": st.sampled_from(["proxsuite", "casadi:daqp", "proxqp", "casadi:qpoases", "casadi:nope"]),
            "position_gain": st.floats(0.0, 1.2),
        },
    ),
    "offline": st.fixed_dictionaries({}, optional={"stride": st.integers(0, 200), "smoothness": st.floats(0, 1e-3)}),
    "limits": st.fixed_dictionaries({}, optional={"dq_max": st.lists(st.floats(0.0, 5.0), min_size=4, max_size=4)}),
}


def mostly(valid, wrong=scalars):
    """``valid`` nine times in ten (hypothesis' one_of would pick each branch alike)."""
    return st.integers(0, 9).flatmap(lambda k: wrong if k == 9 else valid)  # 0, the simplest, is valid


ik_tables = st.fixed_dictionaries({}, optional={k: mostly(v) for k, v in VALID.items()}) | st.fixed_dictionaries(
    {}, optional={k: mostly(v) for k, v in VALID.items()} | {"bogus": scalars}
)


def toml_lines(table: dict) -> str:
    """``key = value`` lines of a table's entries."""
    return "".join(f"{k} = {toml_value(v)}\n" for k, v in table.items())


def solve_or_refuse(path, folder):
    """(summary, None) for a solved file, or (None, error) for a refusal: one line that starts
    with the file, and no output folder."""
    try:
        return solve(path, folder / "out", progress=lambda message: None, plots=False), None
    except WorkbenchError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith(str(path)), text
        assert not (folder / "out").exists()
        event(f"refused: {exc.key}")
        return None, exc


@pytest.mark.e2e
@settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ik=ik_tables)
def test_random_ik_tables_solve_or_fail_with_one_line(ik, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "p.toml"
    body = "\n".join(f"{k} = {toml_value(v)}" for k, v in {"task": ["x", "y", "z", "phi"], **ik}.items())
    path.write_text(PLAN + "[ik]\n" + body + "\n")
    summary, refusal = solve_or_refuse(path, folder)
    if refusal is not None:
        assert refusal.key or "valid TOML" in str(refusal), str(refusal)  # every refusal names its key
    else:
        event("solved")
        assert (folder / "out" / "ik.csv").exists() and summary["ik"]["n_steps"] > 0


coordinate = st.one_of(st.floats(-1.2, 1.2), st.sampled_from(["0.8/sqrt(2)", "1/0", "pi", "x"]))
points = st.lists(
    st.fixed_dictionaries(
        {
            "t": st.one_of(st.floats(-1.0, 3.0), st.integers(0, 3)),
            "position": mostly(
                st.tuples(st.floats(0.2, 0.9), st.floats(-0.5, 0.5), st.floats(0.1, 0.9)).map(list),
                st.lists(coordinate, min_size=2, max_size=4),
            ),
        },
        optional={
            "type": st.integers(0, 9).map(lambda k: "stop" if k == 9 else ("via" if k % 2 else "path")),
            "advance": mostly(st.floats(0, 100), st.floats(-10, 120)),
            "angle": st.floats(-7, 7),
            "axis": st.lists(st.floats(-1, 1), min_size=3, max_size=3),
        },
    ),
    min_size=2,
    max_size=4,
).map(lambda pts: [dict(p, t=float(i) + 0.5 * float(p["t"]) / 3) if i % 3 else p for i, p in enumerate(pts)])
segment = st.fixed_dictionaries(
    {"kind": st.sampled_from(["line", "line", "spline", "circle", "bezier"])},
    optional={
        "accel": mostly(st.floats(5, 50), st.floats(-5, 80)),
        "decel": mostly(st.floats(5, 50), st.floats(-5, 80)),
    },
)
circle = st.fixed_dictionaries(
    {"kind": st.just("circle"), "radius": mostly(st.floats(0.05, 1.0), st.floats(-0.1, 1.0))},
    optional={"plane": st.lists(st.floats(-1, 1), min_size=3, max_size=3)},
)


@settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pts=points, data=st.data(), rate=mostly(st.sampled_from([50, 200]), st.sampled_from(["1e9", -1, "r"])))
def test_random_paths_plan_or_fail_with_one_line(pts, data, rate, tmp_path_factory):
    count = data.draw(st.sampled_from([len(pts) - 1] * 4 + [len(pts)]))
    segs = data.draw(st.lists(st.one_of(segment, segment, circle), min_size=count, max_size=count))
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "p.toml"
    text = f'[robot]\nmodel = "scara"\n[plan]\nrate = {toml_value(rate)}\ntime_optimal = {{ enabled = false }}\n'
    for p in pts:
        text += "[[plan.points]]\n" + toml_lines(p)
    for s in segs:
        text += "[[plan.segments]]\n" + toml_lines(s)
    path.write_text(text)
    summary, refusal = solve_or_refuse(path, folder)
    if refusal is None:
        event("planned")
        assert summary["plan"]["n_samples"] >= 2 and (folder / "out" / "plan_joints.csv").exists()


PI_NAMES = ["m_l1", "m_l3", "m_l4", "I_l4", "m_m4", "m_x"]
CONTROL = {
    "law": st.sampled_from(["inverse_dynamics", "operational_inverse_dynamics", "robust", "adaptive"]),
    "resolver": st.sampled_from(["closed_form", "qp"]),
    "model": st.sampled_from(["nominal", "true", "diagonal"]),
    "K_P": st.one_of(pos, st.lists(pos, min_size=1, max_size=5)),
    "K_D": st.one_of(pos, st.lists(pos, min_size=1, max_size=5)),
    "rho": st.floats(0.0, 50.0),
    "epsilon": st.floats(0.0, 10.0),
    "Lambda": pos,
    "K_pi": st.one_of(st.floats(-1.0, 10.0), st.lists(st.floats(-1.0, 10.0), min_size=1, max_size=3)),
    "adapt": st.lists(st.sampled_from(PI_NAMES), min_size=1, max_size=3),
    "integrator": st.sampled_from(["rk4", "cvodes", "euler"]),
    "q0_offset": four,
    "qp": st.fixed_dictionaries(
        {}, optional={"solver": st.sampled_from(["proxsuite", "casadi:daqp", "osqp"]), "weight": st.floats(-1, 10)}
    ),
    "plant": st.fixed_dictionaries(
        {},
        optional={
            "payload": st.fixed_dictionaries(
                {"mass": st.floats(-1.0, 10.0)}, optional={"offset": st.lists(st.floats(-0.1, 0.1), max_size=4)}
            ),
            "substeps": st.integers(-1, 6),
            "saturation": st.booleans(),
            "tau_max": st.lists(st.floats(-1.0, 200.0), min_size=4, max_size=4),
            "noise": st.fixed_dictionaries({}, optional={"q": st.floats(-1e-3, 1e-3), "seed": st.integers(-1, 5)}),
        },
    ),
}
control_tables = st.fixed_dictionaries({}, optional={k: mostly(v) for k, v in CONTROL.items()})


@pytest.mark.e2e
@settings(deadline=None, max_examples=15, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(control=control_tables)
def test_random_control_tables_simulate_or_fail_with_one_line(control, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "p.toml"
    tables = {k: control.pop(k) for k in ("qp", "plant") if isinstance(control.get(k), dict)}
    text = PLAN + "[control]\n" + toml_lines(control)
    for name, table in tables.items():
        text += f"[control.{name}]\n" + toml_lines(table)
    path.write_text(text)
    summary, refusal = solve_or_refuse(path, folder)
    if refusal is not None:
        assert refusal.key or "valid TOML" in str(refusal), str(refusal)
    else:
        event("simulated")
        assert (folder / "out" / "sim.csv").exists() and summary["control"]["n_steps"] == 101


IDENTIFY = {
    "methods": st.lists(
        st.sampled_from(["ols", "wls", "consistent", "pseudo_inertia", "lasso"]), min_size=1, max_size=3
    ),
    "excitation": st.fixed_dictionaries(
        {},
        optional={
            "kind": st.sampled_from(["random", "optimized", "chirp"]),
            "amplitude": st.one_of(st.floats(0.01, 0.2), st.lists(st.floats(-0.1, 1.5), min_size=1, max_size=5)),
            "base_frequency": st.floats(-0.1, 2.0),
            "harmonics": st.integers(-1, 8),
            "q0": st.just([0.0, 1.2, 0.45, 0.0]) | four,
            "rate": st.floats(1.0, 2000.0),
        },
    ),
    "data": st.fixed_dictionaries(
        {},
        optional={
            "noise_q": st.floats(-1e-3, 1e-3),
            "noise_tau": st.one_of(st.floats(-0.1, 1.0), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=5)),
            "cutoff": st.floats(-1.0, 1000.0),
            "csv": st.sampled_from(["nowhere.csv", "identify-data.csv"]),
            "payload": st.fixed_dictionaries({"mass": st.floats(-1.0, 5.0)}),
        },
    ),
}
identify_tables = st.fixed_dictionaries({}, optional={k: mostly(v) for k, v in IDENTIFY.items()})


@settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(table=identify_tables)
def test_random_identify_tables_are_read_or_refused_with_a_key(table, tmp_path_factory):
    """The [identify] table's validation (no simulation): a spec, or one keyed error line."""
    from tests.helpers import PROBLEMS
    from workbench.problem import read_problem_file
    from workbench.robots import load
    from workbench.solve import reading_of
    from workbench.stages.identify import IdentifyStage

    folder = tmp_path_factory.mktemp("fuzz")
    (folder / "identify-data.csv").write_text((PROBLEMS / "identify-data.csv").read_text())
    subtables = {k: table.pop(k) for k in ("excitation", "data") if isinstance(table.get(k), dict)}
    text = '[robot]\nmodel = "scara"\n[identify]\n' + toml_lines(table)
    for name, sub in subtables.items():
        text += f"[identify.{name}]\n" + toml_lines(sub)
    path = folder / "p.toml"
    path.write_text(text)
    try:
        problem = read_problem_file(path)
        scara = load("scara")
        spec = IdentifyStage().read(problem.tables["identify"], scara, reading_of(problem, scara))
        event("read")
        assert spec.methods and (spec.csv is not None or spec.excitation is not None)
    except WorkbenchError as exc:
        assert "\n" not in str(exc) and (exc.key or "valid TOML" in str(exc)), str(exc)
        event(f"refused: {exc.key}")


POTENTIALS = {
    "field": mostly(st.just(["x", "y"]), st.sampled_from([["x", "y", "z"], ["x", "phi"], ["x", "x"], ["q"]])),
    "damping": st.floats(-1.0, 5.0),
    "mass": st.floats(-0.5, 3.0),
    "duration": mostly(st.floats(0.05, 0.3), st.floats(-0.1, 0.05)),
    "rate": st.sampled_from([200.0, 500.0, 0.0]),
    "start": mostly(st.just([0.5, 0.2, 0.5]), st.lists(st.floats(-1.2, 1.2), min_size=2, max_size=5)),
    "resolver": st.sampled_from(["inverse", "pinv", "dls", "qp", "transpose", "offline"]),
    "task": st.sampled_from([["x", "y", "z", "phi"], ["x", "y"], ["x", "y", "z"], ["z", "phi"]]),
    "inside_workspace": st.booleans(),
    "goal_csv": st.sampled_from(["goal.csv", "missing.csv"]),
    "K_P": st.floats(-10.0, 3000.0),
}


def term(amplitude, goal):
    """A [[potentials.terms]] table: mostly a 2-D centre in reach, ``amplitude``, a positive width."""
    return st.fixed_dictionaries(
        {
            "center": mostly(
                st.lists(st.floats(-0.9, 0.9), min_size=2, max_size=2), st.lists(st.floats(-1.5, 1.5), max_size=4)
            ),
            "amplitude": mostly(amplitude, st.floats(-5.0, 5.0)),
            "width": mostly(
                st.floats(0.05, 1.0), st.one_of(st.floats(-0.1, 0.05), st.lists(st.floats(-0.1, 1.0), max_size=4))
            ),
        },
        optional={"goal": goal},
    )


GOAL_AND_HILLS = st.tuples(
    term(st.floats(-5.0, -0.1), mostly(st.just(True))),
    st.lists(term(st.floats(0.1, 3.0), mostly(st.just(False))), max_size=2),
).map(lambda pair: [pair[0], *pair[1]])
potentials_tables = st.fixed_dictionaries(
    {
        "terms": mostly(GOAL_AND_HILLS, st.lists(term(st.floats(-5.0, 5.0), st.booleans()), max_size=3)),
        "field": POTENTIALS["field"],
        "start": POTENTIALS["start"],
        "duration": POTENTIALS["duration"],
    },
    optional={k: mostly(v) for k, v in POTENTIALS.items() if k not in ("field", "start", "duration")},
)


@pytest.mark.e2e
@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(table=potentials_tables)
def test_random_potentials_tables_run_or_fail_with_one_line(table, tmp_path_factory):
    """A [potentials] table of random terms, keys and values (runs of at most 0.3 s): a
    solve with ik.csv, or one line that names the file and a key."""
    folder = tmp_path_factory.mktemp("fuzz")
    (folder / "goal.csv").write_text("t,x,y\n0,0.5,0.3\n0.2,0.55,0.35\n")
    terms = table.pop("terms")
    text = '[robot]\nmodel = "scara"\n[potentials]\n' + toml_lines(table)
    text += "".join("[[potentials.terms]]\n" + toml_lines(t) for t in terms)
    path = folder / "p.toml"
    path.write_text(text)
    summary, refusal = solve_or_refuse(path, folder)
    if refusal is not None:
        assert refusal.key or "valid TOML" in str(refusal), str(refusal)
    else:
        event("solved")
        assert (folder / "out" / "ik.csv").exists() and summary["potentials"]["runs"]
