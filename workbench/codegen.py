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
* ``Makefile`` and ``layout.json`` (the names of every input and output entry), and the
  driver built with the system C compiler (a missing compiler is an error here).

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

from .compiled import compiler
from .errors import WorkbenchError
from .ocp.ik import log_layout, step
from .problem import read_problem_file
from .results import check_destination, current_umask, destination_lock, replace_folder
from .solve import read_specs
from .tasks import ERRORS, REFERENCE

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

MAKEFILE = """# Builds the driver of the generated step (any C99 compiler; CC=clang make works too)
CC ?= cc
CFLAGS ?= -O2
driver: driver.c @NAME@.c @NAME@.h
\t$(CC) $(CFLAGS) -o driver driver.c @NAME@.c -lm
clean:
\trm -f driver
"""


def step_function(problem_path: str | Path, include: tuple[Path, ...] = ()) -> tuple[ca.Function, dict]:
    """The dense step of the problem: its ``[control]`` run's controller if it has one, else
    its main ``[ik]`` run's CLIK step, and the layout (the names of every entry)."""
    problem = read_problem_file(problem_path, include)
    try:
        robot, specs = read_specs(problem)
        if "control" in specs:
            return _control_step(robot, specs)
        if "ik" in specs:
            return _ik_step(robot, specs)
        raise WorkbenchError("expected an [ik] or a [control] table (codegen writes the step of its main run)", "ik")
    except WorkbenchError as exc:
        raise exc.located(str(problem.path)) from None


def _dense(name: str, f: ca.Function, names_in: list[str], names_out: list[str]) -> ca.Function:
    x, u = ca.SX.sym(names_in[0], f.size1_in(0)), ca.SX.sym(names_in[1], f.size1_in(1))
    return ca.Function(name, [x, u], [ca.densify(o) for o in f(x, u)], names_in, names_out)


def _reference_names() -> list[str]:
    return [f"{name}[{i}]" if size > 1 else name for name, size in REFERENCE.sizes.items() for i in range(size)]


def _ik_step(robot, specs) -> tuple[ca.Function, dict]:
    run = specs["ik"].main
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
    layout = {"robot": robot.name, "dt": dt, "scheme": run.label, "x": state, "u": _reference_names()}
    return f, layout | {"x_next": state, "log": log_names}


def _control_step(robot, specs) -> tuple[ca.Function, dict]:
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
    names = step.names(tuple(robot.joint_names), law.state_names(controller.robot) or ())
    f = _dense("control_step", step.function, ["x", "u"], ["tau", "xc_next"])
    layout = {"robot": robot.name, "dt": dt, "law": law.name, "x": names["x"], "u": names["r"]}
    return f, layout | {"tau": names["tau"], "xc_next": names["xc_next"]}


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
    f, layout = step_function(problem_path, include)
    layout = {"generator": f"{GENERATOR} {__version__}", **layout}
    with destination_lock(out, True, is_codegen, what):
        tmp = None
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.resolve().parent))
            name = f.name()
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
            cg.add(f)
            cg.generate(str(tmp) + os.sep)
            (tmp / "driver.c").write_text(DRIVER.replace("@NAME@", name))
            (tmp / "Makefile").write_text(MAKEFILE.replace("@NAME@", name))
            (tmp / "layout.json").write_text(json.dumps(layout, indent=2) + "\n")
            build = subprocess.run(
                [cc, "-O2", "-o", "driver", "driver.c", f"{name}.c", "-lm"], cwd=tmp, capture_output=True, text=True
            )
            if build.returncode != 0:  # the generated code must build where it was generated
                first = (build.stderr.strip().splitlines() or ["no output"])[0]
                raise WorkbenchError(f"{out}: the generated step does not build with {cc}: {first}")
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
