"""``workbench codegen``: a problem's step function as C a real system can call.

The report's future work (Section 10, item 2) is to turn its simulation functions into C
for a real system. This writes into a folder, for a problem with

* a ``[control]`` table whose main run has the closed-form torque resolver:
  ``control_step.c`` and ``.h``, the controller alone (what runs beside a real arm),
  ``(x = [q; dq; law state; force reading], u = [q_d; dq_d; ddq_d; task reference]) ->
  (tau, next law state)``, with the model the law compensates with, its gains and dt;
* else an ``[ik]`` table whose main run has a closed-form resolver (inverse, transpose,
  pinv, DLS): ``clik_step.c`` and ``.h``, one CLIK step ``(x = [q; dq], u = the task
  reference) -> (x_next, log row)``;

CasADi's generated code with everything folded in (no dependency but libm), and

* ``driver.c``: reads rows of the two inputs (comma separated) from stdin, writes rows of the two outputs;
* ``Makefile`` (``make``, ``make test``), ``layout.json`` (every input and output entry's
  name, unit and meaning, notes, the law state's start ``xc0``: :mod:`workbench.codegen_layout`),
  ``README.md`` and ``test_vector.csv`` (inputs and the Python step's outputs), and the
  driver built with the system C compiler (a missing compiler is an error here) and checked
  against the test vector.

A QP resolver needs a QP solver at run time and the offline NLP is no step: both are
refused with one line.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import codegen_layout as doc
from .compiled import compiler
from .errors import WorkbenchError
from .ocp.ik import log_layout, step
from .problem import read_problem_file
from .results import check_destination, current_umask, destination_lock, replace_folder
from .solve import read_specs
from .tasks import ERRORS, reference_names

DRIVER = r"""/* Runs the generated step on rows read from stdin: each row holds the values of its two
   inputs (see layout.json), comma separated; each output row holds its two outputs.
   Build with make; run ./driver < states.csv > out.csv */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "@NAME@.h"

int main(void) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    if (@NAME@_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
    const casadi_real *arg[sz_arg > 2 ? sz_arg : 2];
    casadi_real *res[sz_res > 2 ? sz_res : 2];
    casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw ? sz_iw : 1));
    casadi_real *w = malloc(sizeof(casadi_real) * (sz_w ? sz_w : 1));
    const casadi_int nx = @NAME@_sparsity_in(0)[0], nu = @NAME@_sparsity_in(1)[0];
    const casadi_int ny = @NAME@_sparsity_out(0)[0], nl = @NAME@_sparsity_out(1)[0];
    casadi_real *x = malloc(sizeof(casadi_real) * nx), *u = malloc(sizeof(casadi_real) * nu);
    casadi_real *y = malloc(sizeof(casadi_real) * ny), *l = malloc(sizeof(casadi_real) * nl);
    static char line[1 << 16];
    long row = 0;
    arg[0] = x; arg[1] = u; res[0] = y; res[1] = l;
    while (fgets(line, sizeof line, stdin)) {
        casadi_int k = 0;
        char *p = line, *end;
        ++row;
        if (strspn(line, " \t\r\n") == strlen(line)) continue;  /* blank line */
        for (;;) {
            double v = strtod(p, &end);
            if (end == p) break;
            if (k < nx) x[k] = v; else if (k < nx + nu) u[k - nx] = v;
            ++k;
            p = end + strspn(end, " \t");
            if (*p != ',') break;
            ++p;
        }
        if (k != nx + nu) {
            fprintf(stderr, "driver: row %ld has %lld values, expected %lld (x then u)\n", row, (long long)k,
                    (long long)(nx + nu));
            return 2;
        }
        if (@NAME@(arg, res, iw, w, 0)) return 3;
        for (k = 0; k < ny + nl; ++k) printf(k ? ",%.17g" : "%.17g", k < ny ? y[k] : l[k - ny]);
        printf("\n");
    }
    return 0;
}
"""

MAKEFILE = """# Builds the driver of the generated step (any C99 compiler; CC=clang make works too);
# make test checks it against test_vector.csv (see README.md)
CC ?= cc
CFLAGS ?= -O2
driver: driver.c @NAME@.c @NAME@.h
\t$(CC) $(CFLAGS) -o driver driver.c @NAME@.c -lm
test: driver test_vector.csv
\ttail -n +2 test_vector.csv | cut -d, -f1-@NIN@ | ./driver > test_out.csv
\ttail -n +2 test_vector.csv | cut -d, -f@NIN1@- | paste -d, - test_out.csv | awk -F, -v n=@NOUT@ \\
\t  -v rtol=@RTOL@ -v atol=@ATOL@ -f check.awk
clean:
\trm -f driver test_out.csv
.PHONY: test clean
"""

CHECK = r"""# make test: each line holds the n expected outputs, then the n the driver gave
{
    if (NF != 2 * n) { printf "row %d: %d values, expected %d\n", NR, NF, 2 * n; bad = 1; next }
    for (i = 1; i <= n; i++) {
        e = $i + 0; g = $(i + n) + 0; d = e - g; if (d < 0) d = -d; s = e < 0 ? -e : e
        if (d > atol + rtol * s) { printf "row %d, output %d: got %s, expected %s\n", NR, i, $(i + n), $i; bad = 1 }
    }
}
END {
    if (bad || NR == 0) { print "test_vector.csv: FAILED"; exit 1 }
    printf "test_vector.csv: %d rows, %d outputs each, match to %g + %g |expected|\n", NR, n, atol, rtol
}
"""


def step_function(problem_path: str | Path, include: tuple[Path, ...] = ()) -> tuple[ca.Function, dict]:
    """The dense step of the problem: its ``[control]`` run's controller if it has one, else
    its main ``[ik]`` run's CLIK step, and the layout (every entry's name, unit and meaning)."""
    f, layout, _ = _step(problem_path, include)
    return f, layout


def _step(problem_path: str | Path, include: tuple[Path, ...]) -> tuple[ca.Function, dict, np.ndarray]:
    """The step, its layout and the test vector's input rows [x, u]."""
    problem = read_problem_file(problem_path, include)
    try:
        robot, specs = read_specs(problem)
        if "control" in specs:
            f, layout, rows = _control_step(robot, specs)
        elif "ik" in specs:
            f, layout, rows = _ik_step(robot, specs)
        else:
            raise WorkbenchError(
                "expected an [ik] or a [control] table (codegen writes the step of its main run)", "ik"
            )
    except WorkbenchError as exc:
        raise exc.located(str(problem.path)) from None
    return f, {"problem": problem.path.name, **layout}, rows


def _dense(name: str, f: ca.Function, names_in: list[str], names_out: list[str]) -> ca.Function:
    x, u = ca.SX.sym(names_in[0], f.size1_in(0)), ca.SX.sym(names_in[1], f.size1_in(1))
    return ca.Function(name, [x, u], [ca.densify(o) for o in f(x, u)], names_in, names_out)


def _near(robot, q0: np.ndarray, rng: np.random.Generator, K: int) -> tuple[np.ndarray, np.ndarray]:
    """K joint states: the start at rest, then small moves about it within the limits."""
    lim = robot.limits
    q = np.clip(q0 + 0.05 * rng.normal(size=(K, robot.n)), lim.q_min, lim.q_max)
    dq = 0.3 * rng.normal(size=(K, robot.n))
    q[0], dq[0] = q0, 0.0
    return q, dq


ROWS = 5  # rows of the test vector


def _ik_step(robot, specs) -> tuple[ca.Function, dict, np.ndarray]:
    spec = specs["ik"]
    run = spec.main
    if run.offline is not None or run.scheme.resolver.runs_as_qp:
        raise WorkbenchError(
            f"expected a closed-form resolver for codegen (inverse, transpose, pinv, dls), got {run.resolver!r} "
            "(a QP needs a solver at run time; the offline NLP is no step)",
            "ik.resolver",
        )
    dt = 1.0 / specs["plan"].rate
    f = _dense("clik_step", step(robot, run.scheme, dt), ["x", "u"], ["x_next", "log"])
    joints = list(robot.joint_names)
    log_names = [f"{part}_{j}" for part in ("q", "dq", "ddq") for j in joints] + [f"e_{c}" for c in ERRORS] + ["w"]
    assert len(log_names) == log_layout(robot.n).size
    state = [f"q_{j}" for j in joints] + [f"dq_{j}" for j in joints]
    order = run.scheme.order
    catalog = doc.clik_catalog(robot, order)
    q0 = (spec.q0 if spec.q0 is not None else specs["plan"].q_start) + spec.q0_offset
    rng = np.random.default_rng(28)
    q, dq = _near(robot, q0, rng, ROWS)
    dq[0] = 0.0
    u = np.array(
        [
            doc.task_reference(robot, qk + 0.02 * rng.normal(size=robot.n), dqk, rng)
            for qk, dqk in zip(q, dq, strict=True)
        ]
    )
    layout = {
        "robot": robot.name,
        "dt": dt,
        "scheme": run.label,
        "order": order,
        "inputs": ["x", "u"],
        "outputs": ["x_next", "log"],
        "parts": {
            "x": "the CLIK's state [q; dq] at t_k",
            "u": "the task reference at t_k (the plan's sample)",
            "x_next": "the state one period on (q + dt dq_next, dq_next)",
            "log": "the log row of the step: the state before it, the applied motion, every task error and w",
        },
        "x": doc.entries(state, catalog),
        "u": doc.entries(reference_names(), catalog),
        "x_next": doc.entries(state, catalog),
        "log": doc.entries(log_names, catalog),
        "notes": [
            doc.R_ORDER,
            f"The step integrates {'a joint rate (first order)' if order == 1 else 'a joint acceleration'}: "
            "x_next's dq is the rate applied over the step just taken"
            + (" and log's ddq is 0 (differences of dq give it)." if order == 1 else "."),
        ],
    }
    return f, layout, np.column_stack([q, dq, u])


def _control_step(robot, specs) -> tuple[ca.Function, dict, np.ndarray]:
    """The controller alone (what a real system runs; the plant is the real one): its step
    (:meth:`~workbench.controllers.step.Controller.step`, what the simulator composes with
    the plant), from the measured state, the law's state and the force sensor's reading,
    and the reference, to the torque command and the law's next state."""
    spec = specs["control"]
    run, plant = spec.main, spec.plant
    controller = run.controller
    dt = 1.0 / specs["plan"].rate
    if getattr(controller.resolver, "stateful", False):
        raise WorkbenchError(
            "codegen exports closed-form steps; the MPC solves a QP each step with hpipm at run time and carries "
            "its last solution in the step's state (run it with workbench solve, or pick resolver = 'closed_form')",
            "control.resolver",
        )
    step = controller.step(dt, plant)
    if step.function is None:
        raise WorkbenchError(
            f"expected a closed-form torque resolver for codegen, got {controller.resolver.name!r} "
            "(a QP needs a solver at run time)",
            "control.resolver",
        )
    law = controller.law
    xc_names = law.state_names(controller.robot) or ()
    names = step.names(tuple(robot.joint_names), xc_names)
    f = _dense("control_step", step.function, ["x", "u"], ["tau", "xc_next"])
    catalog = doc.control_catalog(robot, law, step.elastic_joints)
    q0 = specs["plan"].q_start + spec.q0_offset
    xc0 = np.asarray(law.initial_state(controller.robot, controller.model_pi(plant), q0), dtype=float)
    rows = _control_rows(robot, plant, step, q0, xc0)
    xc0_entries = [
        {"name": name, "value": float(v), "unit": catalog[name][0]}
        for name, v in zip(names["xc_next"], xc0, strict=True)
    ]
    layout = {
        "robot": robot.name,
        "dt": dt,
        "law": law.name,
        "inputs": ["x", "u"],
        "outputs": ["tau", "xc_next"],
        "parts": {
            "x": "the measurements at t_k and the law's state: [q; dq; xc; f]"
            + (" then the elastic joints' motor encoders [theta; dtheta]" if step.x.sizes.get("theta") else "")
            + (" then the flexible links' tip sensor [tip; dtip]" if step.x.sizes.get("tip") else ""),
            "u": "the reference at t_k: [q_d; dq_d; ddq_d; task reference]"
            + (f", {step.window} rows (k .. k+{step.window - 1})" if step.window > 1 else ""),
            "tau": "the torque command, applied from t_k to t_k+1",
            "xc_next": "the law's state at t_k+1: copy it into x's xc for the next call",
        },
        "x": doc.entries(names["x"], catalog),
        "u": doc.entries(names["r"], catalog),
        "tau": doc.entries(names["tau"], catalog),
        "xc_next": doc.entries(names["xc_next"], catalog),
        "xc0": xc0_entries,
        "xc0_source": (
            f"The law's state at the start of the run (at rest at q0 = the plan's first sample"
            f"{' + control.q0_offset' if np.any(spec.q0_offset) else ''}): "
            + (
                "pi_hat starts at the model's parameters pi."
                if law.name == "adaptive"
                else "the law's initial_state at q0."
            )
        ),
        "notes": [
            doc.HOLD,
            doc.R_ORDER,
            "f is the force the environment exerts on the end effector (N, base frame), 0 without contact.",
        ],
    }
    return f, layout, rows


def _control_rows(robot, plant, step, q0: np.ndarray, xc0: np.ndarray) -> np.ndarray:
    """The test vector's input rows of a controller step: the start at rest (x as the
    simulator builds it), then small moves about it, a contact force in the last rows."""
    rng = np.random.default_rng(28)
    q, dq = _near(robot, q0, rng, ROWS)
    xs = []
    m = step.x.sizes.get("theta", 0)
    for k in range(ROWS):
        xc = xc0 * (1.0 + (0.05 * rng.normal(size=xc0.size) if k else 0.0))
        f = 5.0 * rng.normal(size=3) if k >= ROWS - 2 else np.zeros(3)
        motors = np.zeros(2 * m)
        if m:
            theta = plant.elastic.equilibrium(plant.robot, q[k])
            motors = np.concatenate(
                [theta + (0.01 * rng.normal(size=m) if k else 0.0), dq[k][list(step.elastic_joints)]]
            )
        tips = step.x.sizes.get("tip", 0)
        sensed = np.concatenate([1e-3 * rng.normal(size=tips), 1e-2 * rng.normal(size=tips)]) if tips else np.zeros(0)
        xs.append(np.concatenate([q[k], dq[k], xc, f, motors, sensed]))
    us = []
    for k in range(ROWS):
        q_d = q[k] + (0.02 * rng.normal(size=robot.n) if k else 0.0)
        dq_d = 0.2 * rng.normal(size=robot.n)
        ddq_d = 0.5 * rng.normal(size=robot.n)
        row = np.concatenate([q_d, dq_d, ddq_d, doc.task_reference(robot, q_d, dq_d, rng)])
        us.append(np.tile(row, step.window))
    return np.column_stack([np.array(xs), np.array(us)])


GENERATOR = "workbench codegen"  # layout.json's "generator": the mark of a folder codegen wrote


def is_codegen(folder: Path) -> bool:
    """Whether ``folder`` is one codegen wrote: its layout.json says so (a user's own
    layout.json is not taken for one)."""
    try:
        layout = json.loads((folder / "layout.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(layout, dict) and str(layout.get("generator", "")).startswith(GENERATOR)


def write(problem_path: str | Path, out: str | Path, include: tuple[Path, ...] = ()) -> Path:
    """Write the C source, header, driver, Makefile and layout of the problem's step into
    ``out`` (a new folder, or one codegen wrote before), all files at once. Like ``solve``'s
    results: never the current folder, a parent of it, a symbolic link or a folder of anyone
    else's (no layout.json of codegen's)."""
    from . import __version__

    out = Path(out)
    what = "a folder workbench codegen wrote"
    check_destination(out, True, is_codegen, what)
    cc = compiler()
    if cc is None:
        raise WorkbenchError("no C compiler found (cc or gcc on the PATH, or $CC): codegen builds what it writes")
    f, layout, rows = _step(problem_path, include)
    layout = {"generator": f"{GENERATOR} {__version__}", **layout}
    inputs, outputs = layout["inputs"], layout["outputs"]
    expected = np.column_stack(
        [np.array(v).T for v in f.map(len(rows))(*(rows[:, : f.size1_in(0)].T, rows[:, f.size1_in(0) :].T))]
    )
    vector = np.column_stack([rows, expected])
    header = [f"{key}.{e['name']}" for key in (*inputs, *outputs) for e in layout[key]]
    assert len(header) == vector.shape[1]
    nin = rows.shape[1]
    rtol, atol = doc.TOLERANCE
    makefile = MAKEFILE.replace("@NIN@", str(nin)).replace("@NIN1@", str(nin + 1))
    makefile = (
        makefile.replace("@NOUT@", str(expected.shape[1])).replace("@RTOL@", f"{rtol:g}").replace("@ATOL@", f"{atol:g}")
    )
    with destination_lock(out, True, is_codegen, what):
        tmp = None
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.resolve().parent))
            name = f.name()
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
            cg.add(f)
            cg.generate(str(tmp) + os.sep)
            (tmp / "driver.c").write_text(DRIVER.replace("@NAME@", name))
            (tmp / "Makefile").write_text(makefile.replace("@NAME@", name))
            (tmp / "check.awk").write_text(CHECK)
            (tmp / "layout.json").write_text(json.dumps(layout, indent=2) + "\n")
            (tmp / "README.md").write_text(
                doc.readme(
                    layout,
                    name,
                    tuple(inputs),
                    tuple(outputs),
                    len(rows),
                    (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()),
                )
            )
            quoted = [f'"{h}"' if "," in h else h for h in header]  # R[row,col]: quoted as CSV quotes
            lines = [",".join(quoted)] + [",".join(f"{v:.17g}" for v in row) for row in vector]
            (tmp / "test_vector.csv").write_text("\n".join(lines) + "\n")
            build = subprocess.run(
                [cc, "-O2", "-o", "driver", "driver.c", f"{name}.c", "-lm"], cwd=tmp, capture_output=True, text=True
            )
            if build.returncode != 0:  # the generated code must build where it was generated
                first = (build.stderr.strip().splitlines() or ["no output"])[0]
                raise WorkbenchError(f"{out}: the generated step does not build with {cc}: {first}")
            _check_vector(tmp, rows, expected, out)
            os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700
            replace_folder(tmp, out)
        except OSError as exc:  # a full disk, a read-only folder: what was there stays
            raise WorkbenchError(
                f"{out}: could not write the code ({exc.strerror or exc}); nothing was replaced"
            ) from None
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
    return out


def _check_vector(folder: Path, rows: np.ndarray, expected: np.ndarray, out: Path) -> None:
    """The built driver gives the test vector's outputs (what ``make test`` checks, here
    without make): code that does not is not written."""
    text = "\n".join(",".join(f"{v:.17g}" for v in row) for row in rows) + "\n"
    run = subprocess.run([str(folder / "driver")], input=text, capture_output=True, text=True)
    got = np.loadtxt(run.stdout.splitlines(), delimiter=",", ndmin=2) if run.returncode == 0 else None
    rtol, atol = doc.TOLERANCE
    if got is None or got.shape != expected.shape or np.any(np.abs(got - expected) > atol + rtol * np.abs(expected)):
        raise WorkbenchError(f"{out}: the built driver does not reproduce the test vector of the Python step")
