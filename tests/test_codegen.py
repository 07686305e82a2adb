"""``workbench codegen``: the C code of a problem's CLIK step, built with the system compiler
and run on the states the Python loop logged, gives the Python step's numbers."""

from __future__ import annotations

import csv
import json
import subprocess

import numpy as np
import pytest

from tests.helpers import PROBLEMS, needs_compiler
from workbench.cli import main
from workbench.codegen import step_function


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("codegen") / "clik"
    assert main(["codegen", str(PROBLEMS / "clik-inverse.toml"), "--out", str(out)]) == 0
    return out


@needs_compiler
def test_the_built_driver_gives_the_python_step_on_the_logged_states(generated, shipped, stairway_task):
    out, _ = shipped("clik-inverse")
    header = (out / "ik.csv").read_text().split("\n", 1)[0].split(",")
    log = dict(zip(header, np.loadtxt(out / "ik.csv", delimiter=",", skiprows=1).T, strict=True))
    n = 4
    q = np.column_stack([log[f"q{i + 1}"] for i in range(n)])
    dq = np.column_stack([log[f"dq{i + 1}"] for i in range(n)])
    rows = np.arange(0, 3000, 7)
    x = np.column_stack([q[rows], dq[np.maximum(rows - 1, 0)]])  # the state's rate is the last applied one
    u = stairway_task.reference()[rows]
    text = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([x, u])) + "\n"
    run = subprocess.run([str(generated / "driver")], input=text, capture_output=True, text=True, check=True)
    got = np.loadtxt(run.stdout.splitlines(), delimiter=",")
    f, layout = step_function(PROBLEMS / "clik-inverse.toml")
    x_next, row = (np.array(v).T for v in f.map(len(rows))(x.T, u.T))
    assert got.shape == (len(rows), len(layout["x_next"]) + len(layout["log"]))
    assert np.abs(got - np.column_stack([x_next, row])).max() <= 1e-12
    # and the Python loop went on from where the C step goes
    assert np.abs(got[:, :n] - q[rows + 1]).max() < 1e-8  # ik.csv keeps 9 digits
    assert json.loads((generated / "layout.json").read_text())["dt"] == pytest.approx(1e-3)


@pytest.mark.e2e
@needs_compiler
def test_the_makefile_builds_the_same_driver(generated, tmp_path):
    import shutil

    for name in ("clik_step.c", "clik_step.h", "driver.c", "Makefile"):
        shutil.copy(generated / name, tmp_path / name)
    subprocess.run(["make", "-s"], cwd=tmp_path, check=True, capture_output=True)
    x = "0.1,0.2,0.3,0.4,0,0,0,0," + ",".join(["0.5"] * 27)  # any numbers: both drivers must agree
    a = subprocess.run([str(tmp_path / "driver")], input=x, capture_output=True, text=True, check=True).stdout
    b = subprocess.run([str(generated / "driver")], input=x, capture_output=True, text=True, check=True).stdout
    assert a == b and len(a.strip().split(",")) == 8 + 3 * 4 + 7 + 1
    short = subprocess.run([str(tmp_path / "driver")], input=x[:-4] + "\n", capture_output=True, text=True)
    assert short.returncode == 2 and short.stderr.strip() == "driver: row 1 has 34 values, expected 35 (x then u)"


@pytest.mark.parametrize(
    ("problem", "expected"),
    [
        ("qp-limits", "expected a closed-form resolver for codegen"),
        ("manipulability", "expected an [ik] or a [control] table"),
        ("torque-limits", "control.resolver: expected a closed-form torque resolver for codegen"),
    ],
)
@needs_compiler
def test_problems_without_a_closed_form_step_are_refused(problem, expected, tmp_path, capsys):
    assert main(["codegen", str(PROBLEMS / f"{problem}.toml"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0] and not (tmp_path / "c").exists()


def test_no_compiler_is_one_line(tmp_path, capsys, monkeypatch):
    import workbench.codegen as cg

    monkeypatch.setattr(cg, "compiler", lambda: None)
    assert main(["codegen", str(PROBLEMS / "clik-inverse.toml"), "--out", str(tmp_path / "c")]) == 2
    assert "no C compiler found" in capsys.readouterr().err and not (tmp_path / "c").exists()


@pytest.mark.e2e
@needs_compiler
def test_the_controller_step_of_computed_torque_is_the_textbook_law_in_c(tmp_path):
    """ct-joint's controller as C: at random states, tau = B(q) (ddq_d + K_D (dq_d - dq) +
    K_P (q_d - q)) + C(q, dq) dq + g(q) with the model the law compensates with (numpy)."""
    from workbench.problem import read_problem_file
    from workbench.solve import read_specs

    out = tmp_path / "ct"
    assert main(["codegen", str(PROBLEMS / "ct-joint.toml"), "--out", str(out)]) == 0
    layout = json.loads((out / "layout.json").read_text())
    problem = read_problem_file(PROBLEMS / "ct-joint.toml")
    _, specs = read_specs(problem)
    controller, plant = specs["control"].main.controller, specs["control"].plant
    model, law = controller.model(plant), controller.law
    rng = np.random.default_rng(5)
    n, K = 4, 20
    q, dq = rng.uniform(model.limits.q_min, model.limits.q_max, (K, n)), rng.normal(size=(K, n))
    q_d, dq_d, ddq_d = q + 0.01 * rng.normal(size=(K, n)), rng.normal(size=(K, n)), rng.normal(size=(K, n))
    ref = rng.normal(size=(K, len(layout["u"]) - 3 * n))  # the joint-space law does not read it
    x = np.column_stack([q, dq, np.zeros((K, len(layout["x"]) - 2 * n))])
    u = np.column_stack([q_d, dq_d, ddq_d, ref])
    text = "\n".join(",".join(f"{v:.17g}" for v in row) for row in np.column_stack([x, u])) + "\n"
    got = np.loadtxt(
        subprocess.run(
            [str(out / "driver")], input=text, capture_output=True, text=True, check=True
        ).stdout.splitlines(),
        delimiter=",",
    ).reshape(K, -1)
    K_P, K_D = np.broadcast_to(law.K_P, (n,)), np.broadcast_to(law.K_D, (n,))
    for k in range(K):
        a = ddq_d[k] + K_D * (dq_d[k] - dq[k]) + K_P * (q_d[k] - q[k])
        tau = model.mass_matrix(q[k]) @ a + model.nonlinear_effects(q[k], dq[k])
        assert np.abs(got[k, :n] - tau).max() <= 1e-9 * max(1.0, np.abs(tau).max())
    f, _ = step_function(PROBLEMS / "ct-joint.toml")
    py = np.column_stack([np.array(v).T for v in f.map(K)(x.T, u.T)])
    assert np.abs(got - py).max() <= 1e-12 * max(1.0, np.abs(py).max())
    # the test vector: its tau columns are the textbook law at its inputs, its first row the start at rest
    header = next(csv.reader(open(out / "test_vector.csv")))  # R[row,col] names are quoted
    assert len(header) == len(layout["x"]) + len(layout["u"]) + len(layout["tau"]) + len(layout["xc_next"])
    vector = np.loadtxt(out / "test_vector.csv", delimiter=",", skiprows=1)
    col = {name: i for i, name in enumerate(header)}
    joints = model.joint_names
    for row in vector:
        q, dq = (row[[col[f"x.{k}_{j}"] for j in joints]] for k in ("q", "dq"))
        q_d, dq_d, ddq_d = (row[[col[f"u.{k}_{j}"] for j in joints]] for k in ("q_d", "dq_d", "ddq_d"))
        tau = model.mass_matrix(q) @ (ddq_d + K_D * (dq_d - dq) + K_P * (q_d - q)) + model.nonlinear_effects(q, dq)
        assert np.abs(row[[col[f"tau.tau_{j}"] for j in joints]] - tau).max() <= 1e-9 * np.abs(tau).max()
    assert np.all(vector[0, [col[f"x.dq_{j}"] for j in joints]] == 0.0)
    assert np.allclose(vector[0, [col[f"x.q_{j}"] for j in joints]], specs["plan"].q_start)
    # make test passes, and fails naming the row and the output when an expected value is off by 1e-6
    done = subprocess.run(["make", "-s", "test"], cwd=out, capture_output=True, text=True)
    assert done.returncode == 0 and "test_vector.csv: 5 rows, 4 outputs each" in done.stdout, done.stdout + done.stderr
    lines = (out / "test_vector.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[col["tau.tau_d3"]] = repr(float(cells[col["tau.tau_d3"]]) + 1e-6)
    (out / "test_vector.csv").write_text("\n".join([*lines[:2], ",".join(cells), *lines[3:]]) + "\n")
    bad = subprocess.run(["make", "-s", "test"], cwd=out, capture_output=True, text=True)
    assert bad.returncode != 0 and "row 2, output 3:" in bad.stdout, bad.stdout
    # the README's C snippet compiles against the generated step as it stands
    snippet = (out / "README.md").read_text().split("```c\n", 1)[1].split("```", 1)[0].splitlines()
    includes = [line for line in snippet if line.startswith("#include")]
    body = [line for line in snippet if not line.startswith("#include")]
    (out / "snippet.c").write_text("\n".join([*includes, "int main(void) {", *body, "return 0;", "}"]) + "\n")
    cc = subprocess.run(
        ["cc", "-std=c99", "-pedantic", "-Werror", "-o", "snippet", "snippet.c", "control_step.c", "-lm"],
        cwd=out,
        capture_output=True,
        text=True,
    )
    assert cc.returncode == 0, cc.stderr


@pytest.mark.e2e
@pytest.mark.parametrize("name", sorted(p.stem for p in PROBLEMS.glob("*.toml")))
@needs_compiler
def test_every_shipped_problem_generates_its_step_or_says_why_not(name, tmp_path, capsys):
    rc = main(["codegen", str(PROBLEMS / f"{name}.toml"), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err.strip().splitlines()
    if rc == 0:
        assert (tmp_path / "c" / "driver").is_file() and not err
    else:
        assert rc == 2 and len(err) == 1
        assert any(why in err[0] for why in ("closed-form", "expected an [ik] or a [control] table")), err[0]


@pytest.mark.e2e
@needs_compiler
def test_codegen_replaces_only_a_folder_it_wrote(tmp_path, capsys, monkeypatch):
    """--out . / .. / a symbolic link / a user's folder with a layout.json of its own: one
    line, exit 2, nothing deleted; a folder codegen wrote is replaced."""
    monkeypatch.chdir(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    (work / "layout.json").write_text('{"mine": true}')
    (work / "notes.txt").write_text("keep")
    (tmp_path / "link").symlink_to(work)
    monkeypatch.chdir(work)
    problem = str(PROBLEMS / "clik-inverse.toml")
    for out, expected in {
        ".": "is the current folder or one of its parents",
        "..": "is the current folder or one of its parents",
        str(tmp_path / "link"): "is a symbolic link",
        str(work): "is the current folder",
    }.items():
        assert main(["codegen", problem, "--out", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expected in err[0], (out, err)
    monkeypatch.chdir(tmp_path)
    assert main(["codegen", problem, "--out", "work"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a folder workbench codegen wrote" in err[0]
    assert sorted(p.name for p in work.iterdir()) == ["layout.json", "notes.txt"]
    assert (work / "notes.txt").read_text() == "keep"
    assert main(["codegen", problem, "--out", "gen"]) == 0
    (tmp_path / "gen" / "stale.txt").write_text("from before")
    assert main(["codegen", problem, "--out", "gen"]) == 0  # its own folder: replaced whole
    assert not (tmp_path / "gen" / "stale.txt").exists() and (tmp_path / "gen" / "driver").is_file()
    assert json.loads((tmp_path / "gen" / "layout.json").read_text())["generator"].startswith("workbench codegen")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen", "link", "work"]  # no lock or temporary left


def test_layout_names_every_entry_with_its_unit_and_meaning(scara, stairway_task):
    """The CLIK step's layout: SCARA units by joint kind (d3 prismatic), R named R[row,col]
    in column-major order (checked on a reference row against the trajectory's own 3x3 R),
    and the notes say so."""
    _, layout = step_function(PROBLEMS / "clik-inverse.toml")
    for key in ("x", "u", "x_next", "log"):
        assert [e["index"] for e in layout[key]] == list(range(len(layout[key])))
        assert all(e["name"] and e["meaning"] and "unit" in e for e in layout[key])
    units = {e["name"]: e["unit"] for key in ("x", "log") for e in layout[key]}
    assert units["q_theta1"] == "rad" and units["q_d3"] == "m" and units["dq_d3"] == "m/s"
    assert units["ddq_theta4"] == "rad/s^2" and units["e_x"] == "m" and units["e_phi"] == "rad"
    names = [e["name"] for e in layout["u"]]
    row, k = stairway_task.reference()[1234], 1234
    for i in range(3):
        for j in range(3):
            assert row[names.index(f"R[{i},{j}]")] == pytest.approx(stairway_task.R[k][i, j], abs=1e-15)
    assert any("column-major" in note for note in layout["notes"])
    assert layout["inputs"] == ["x", "u"] and layout["outputs"] == ["x_next", "log"]


def test_the_adaptive_laws_state_is_named_with_units_and_starts_at_the_models_parameters(scara):
    """adaptive-payload: xc is pi_hat, one entry per parameter of the SCARA's, named and with
    its unit, starting at the model's pi (the SCARA's nominal parameters, not the plant's
    payload); tau in N m, on d3 in N; ddq_d stated hold-averaged."""
    _, layout = step_function(PROBLEMS / "adaptive-payload.toml")
    xc0 = layout["xc0"]
    assert [e["name"] for e in xc0] == [f"xc[{n}]" for n in scara.pi_names]
    assert np.array([e["value"] for e in xc0]) == pytest.approx(scara.pi, rel=1e-12)
    unit = {e["name"]: e["unit"] for e in xc0}
    assert unit["xc[m_l1]"] == "kg" and unit["xc[m_l1*l1]"] == "kg m" and unit["xc[I_l4]"] == "kg m^2"
    assert [e["name"] for e in layout["xc_next"]] == [e["name"] for e in xc0]
    assert {e["name"]: e["unit"] for e in layout["tau"]} == {
        "tau_theta1": "N m", "tau_theta2": "N m", "tau_d3": "N", "tau_theta4": "N m"
    }  # fmt: skip
    ddq = next(e for e in layout["u"] if e["name"] == "ddq_d_theta1")
    assert "(dq_d[k+1] - dq_d[k]) / dt" in ddq["meaning"] and ddq["unit"] == "rad/s^2"
    assert any("hold" in note and "wrong" in note for note in layout["notes"])
