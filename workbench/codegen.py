"""``workbench codegen``: a problem's step function as C a real system can call.

The report's future work (Section 10, item 2) is to turn its simulation functions into C
for a real system. For a problem with an ``[ik]`` table whose main run has a closed-form
resolver (inverse, transpose, pinv, DLS), this writes into a folder:

* ``clik_step.c`` and ``clik_step.h``: CasADi's generated code of one CLIK step,
  ``(x = [q; dq], u = the task reference) -> (x_next, log row)``, with the robot's model and
  the problem's gains and step dt folded in (no dependency but libm);
* ``driver.c``: reads rows ``x, u`` (comma separated) from stdin, writes ``x_next, log`` rows;
* ``Makefile`` and ``layout.json`` (the names of every input and output entry), and the
  driver built with the system C compiler (a missing compiler is an error here).

A QP resolver needs a QP solver at run time and the offline NLP is no step: both are
refused with one line. The control laws' steps come with a later version.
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
from .ocp.ik import closed_form_step, log_layout
from .problem import read_problem_file
from .results import _umask
from .solve import read_specs
from .tasks import ERRORS, REFERENCE

NAME = "clik_step"

DRIVER = r"""/* Runs the generated step on rows read from stdin: each row holds the NX state values
   x = [q; dq] and the NU reference values u (see layout.json), comma separated; each output
   row holds x_next and the log row. Build with make; run ./driver < states.csv > out.csv */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "clik_step.h"

int main(void) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    if (clik_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
    const casadi_real *arg[sz_arg > 2 ? sz_arg : 2];
    casadi_real *res[sz_res > 2 ? sz_res : 2];
    casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw ? sz_iw : 1));
    casadi_real *w = malloc(sizeof(casadi_real) * (sz_w ? sz_w : 1));
    const casadi_int nx = clik_step_sparsity_in(0)[0], nu = clik_step_sparsity_in(1)[0];
    const casadi_int ny = clik_step_sparsity_out(0)[0], nl = clik_step_sparsity_out(1)[0];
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
        if (clik_step(arg, res, iw, w, 0)) return 3;
        for (k = 0; k < ny + nl; ++k) printf(k ? ",%.17g" : "%.17g", k < ny ? y[k] : l[k - ny]);
        printf("\n");
    }
    return 0;
}
"""

MAKEFILE = """# Builds the driver of the generated CLIK step (any C99 compiler; CC=clang make works too)
CC ?= cc
CFLAGS ?= -O2
driver: driver.c clik_step.c clik_step.h
\t$(CC) $(CFLAGS) -o driver driver.c clik_step.c -lm
clean:
\trm -f driver
"""


def step_function(problem_path: str | Path, include: tuple[Path, ...] = ()) -> tuple[ca.Function, dict]:
    """The dense CLIK step of the problem's main ``[ik]`` run and its layout (entry names)."""
    problem = read_problem_file(problem_path, include)
    try:
        robot, specs = read_specs(problem)
        if "ik" not in specs:
            raise WorkbenchError("expected an [ik] table (codegen writes the step of its main run)", "ik")
        run = specs["ik"].main
        if run.offline is not None or run.scheme.resolver.runs_as_qp:
            raise WorkbenchError(
                f"expected a closed-form resolver for codegen (inverse, transpose, pinv, dls), got {run.resolver!r} "
                "(a QP needs a solver at run time; the offline NLP is no step)",
                "ik.resolver",
            )
        dt = 1.0 / specs["plan"].rate
        f = closed_form_step(robot, run.scheme, dt)
    except WorkbenchError as exc:
        raise exc.located(str(problem.path)) from None
    x, u = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("u", f.size1_in(1))
    outs = f(x, u)
    dense = ca.Function(NAME, [x, u], [ca.densify(o) for o in outs], ["x", "u"], ["x_next", "log"])
    n = robot.n
    joints = [f"{name}" for name in robot.joint_names]
    log = log_layout(n)
    log_names = [f"{part}_{j}" for part in ("q", "dq", "ddq") for j in joints] + [f"e_{c}" for c in ERRORS] + ["w"]
    assert len(log_names) == log.size
    layout = {
        "robot": robot.name,
        "dt": dt,
        "scheme": run.label,
        "x": [f"q_{j}" for j in joints] + [f"dq_{j}" for j in joints],
        "u": [f"{name}[{i}]" if size > 1 else name for name, size in REFERENCE.sizes.items() for i in range(size)],
        "x_next": [f"q_{j}" for j in joints] + [f"dq_{j}" for j in joints],
        "log": log_names,
    }
    return dense, layout


def write(problem_path: str | Path, out: str | Path, include: tuple[Path, ...] = ()) -> Path:
    """Write the C source, header, driver, Makefile and layout of the problem's step into
    ``out`` (a new folder, or one codegen wrote before), all files at once."""
    out = Path(out)
    if out.exists() and not (out / "layout.json").is_file():
        raise WorkbenchError(f"{out}: exists and is not a folder codegen wrote (no layout.json)")
    cc = compiler()
    if cc is None:
        raise WorkbenchError("no C compiler found (cc or gcc on the PATH, or $CC): codegen builds what it writes")
    f, layout = step_function(problem_path, include)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        cg = ca.CodeGenerator(f"{NAME}.c", {"with_header": True})
        cg.add(f)
        cg.generate(str(tmp) + os.sep)
        (tmp / "driver.c").write_text(DRIVER)
        (tmp / "Makefile").write_text(MAKEFILE)
        (tmp / "layout.json").write_text(json.dumps(layout, indent=2) + "\n")
        build = subprocess.run(
            [cc, "-O2", "-o", "driver", "driver.c", f"{NAME}.c", "-lm"], cwd=tmp, capture_output=True, text=True
        )
        if build.returncode != 0:  # the generated code must build where it was generated
            first = (build.stderr.strip().splitlines() or ["no output"])[0]
            raise WorkbenchError(f"{out}: the generated step does not build with {cc}: {first}")
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
