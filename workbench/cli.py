"""The ``workbench`` command: solve shipped or own problem files, list the shipped ones.

User errors (bad files, bad values, unreachable points, solver failures) print one line
on stderr and exit with status 2; a traceback means a bug in the workbench.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from pathlib import Path

from . import __version__
from .errors import WorkbenchError
from .progress import one_line

PROBLEMS = Path(__file__).resolve().parent / "problems"  # shipped as package data
DESCRIPTION = (
    "Solve robot planning, inverse kinematics and control problems written as TOML files. "
    "User errors print one line and exit with status 2."
)


INCLUDE_HELP = (
    "a folder whose problem files 'from' may name, besides the problem's own and the shipped ones (repeatable)"
)


KINDS = (  # the headings of `workbench list`, in the report's order
    "manipulability",
    "planning",
    "inverse kinematics",
    "control",
    "interaction control",
    "horizon MPC",
    "identification",
    "potentials",
    "sweeps and tuning",
)


def kind_of(doc: dict) -> str:
    """The heading a problem file is listed under: its last stage, as the file's tables say."""
    if "sweep" in doc or "tune" in doc:
        return "sweeps and tuning"
    for table, kind in (("potentials", "potentials"), ("identify", "identification")):
        if table in doc:
            return kind
    control = doc.get("control")
    if isinstance(control, dict):
        if control.get("resolver") == "mpc":
            return "horizon MPC"
        return "interaction control" if "planes" in control else "control"  # every interaction law needs a plane
    for table, kind in (("ik", "inverse kinematics"), ("plan", "planning")):
        if table in doc:
            return kind
    return "manipulability"


def shipped_problems() -> list[tuple[str, str, str]]:
    """(path, one-line description, kind) of each problem file shipped in problems/."""
    import tomllib

    out = []
    for path in sorted(PROBLEMS.glob("*.toml")):
        try:
            with path.open("rb") as fh:
                doc = tomllib.load(fh)
            text = str(doc.get("problem", {}).get("description", "")).strip().splitlines()
            out.append((str(path), text[0] if text else "", kind_of(doc)))
        except (OSError, tomllib.TOMLDecodeError):
            out.append((str(path), "(unreadable)", "manipulability"))
    return out


def unknown_problem(name: str) -> str:
    """The one line for a problem that is neither a file nor a shipped name: the closest
    shipped names, and where the list is."""
    import difflib

    names = [Path(p).stem for p, _, _ in shipped_problems()]
    close = difflib.get_close_matches(Path(name).stem, names, n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    return f"{name}: no such problem file, nor a shipped problem{hint} (workbench list shows the shipped ones)"


def _stopped(signum: int) -> str:
    """What an interrupt left: nothing, or the result already put in place."""
    from . import interrupt

    how = "interrupted" if signum == signal.SIGINT else "terminated"
    written = interrupt.written()
    return f"{how} after {written} was written" if written is not None else f"{how}; nothing was written"


def problem_path(name: str) -> Path:
    """The problem file a command names: a path, or the name of a shipped problem."""
    problem = Path(name)
    if not problem.is_file() and (PROBLEMS / f"{name}.toml").is_file():
        return PROBLEMS / f"{name}.toml"  # a shipped problem by name
    if not problem.exists() and problem.suffix in ("", ".toml") and len(problem.parts) == 1:
        raise WorkbenchError(unknown_problem(name))
    return problem


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="workbench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p_solve = sub.add_parser("solve", help="solve a problem file and write its results")
    p_solve.add_argument(
        "problem",
        nargs="+",
        help="problem file (TOML), or the name of a shipped problem (see 'workbench list'); several are solved "
        "in one run (a plan they share is computed once)",
    )
    p_solve.add_argument(
        "--out",
        help="result folder (default: results/<problem file name>); with several problems, the folder their "
        "results go into, each under its file name",
    )
    p_solve.add_argument("--force", action="store_true", help="replace an existing result folder")
    p_solve.add_argument("--no-plots", action="store_true", help="write summary.json and CSV files only (faster)")
    p_solve.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_cmp = sub.add_parser(
        "compare", help="run a control problem with each torque resolver and every [[control.compare]] variant"
    )
    p_cmp.add_argument("problem", help="problem file (TOML) with a [control] table, or the name of a shipped one")
    p_cmp.add_argument("--out", help="result folder (default: results/<problem file name>-compare)")
    p_cmp.add_argument("--force", action="store_true", help="replace an existing result folder")
    p_cmp.add_argument("--no-plots", action="store_true", help="write summary.json and CSV files only (faster)")
    p_cmp.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_id = sub.add_parser("identify", help="identify the dynamic parameters pi of a problem's [identify] table")
    p_id.add_argument("problem", help="problem file (TOML) with an [identify] table, or the name of a shipped one")
    p_id.add_argument("--out", help="result folder (default: results/<problem file name>)")
    p_id.add_argument("--force", action="store_true", help="replace an existing result folder")
    p_id.add_argument("--no-plots", action="store_true", help="write summary.json and CSV files only (faster)")
    p_id.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_cg = sub.add_parser(
        "codegen", help="write the C code of a problem's controller or IK step, a driver and a Makefile"
    )
    p_cg.add_argument("problem", help="problem file (TOML) with an [ik] table, or the name of a shipped one")
    p_cg.add_argument("--out", help="folder for the code (default: codegen/<problem file name>)")
    p_cg.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_an = sub.add_parser("animate", help="a result folder as a moving robot (GIF, or MP4 with imageio-ffmpeg)")
    p_an.add_argument("result", help="a result folder written by workbench solve")
    p_an.add_argument("--out", help="the .gif or .mp4 file (default: RESULT/animation.gif)")
    p_an.add_argument("--fps", type=float, default=20.0, help="frames per second of the video (default 20)")
    p_an.add_argument("--speed", type=float, default=1.0, help="seconds of motion per second of video (default 1)")
    p_an.add_argument("--force", action="store_true", help="replace an existing --out file")
    p_an.add_argument("--size", metavar="WxH", help="frame size in pixels (default 640x480, 1040x480 with time plots)")
    p_an.add_argument("--dpi", type=float, default=100.0, help="pixels per inch: the text's scale (default 100)")
    p_an.add_argument(
        "--ellipsoids",
        help="manipulability ellipsoids at the tip, e.g. velocity,force,dynamic (default: all for a manipulability result)",
    )
    p_app = sub.add_parser("app", help="a live page to play with impedance control (viser, on 127.0.0.1)")
    p_app.add_argument("problem", help="a problem with the impedance law and a [[control.planes]]")
    p_app.add_argument("--port", type=int, default=8080, help="the first port to try (default 8080)")
    p_app.add_argument("--host", default="127.0.0.1", help="the address to serve on (default 127.0.0.1)")
    p_app.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second (default 1)")
    p_app.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_re = sub.add_parser("report", help="a result folder as one self-contained page, RESULT/index.html")
    p_re.add_argument("result", help="a result folder written by workbench solve")
    p_re.add_argument(
        "--single-file", action="store_true", help="RESULT/report.html with the plots inlined: one file to send"
    )
    p_sw = sub.add_parser("sweep", help="run a problem over a grid of values of its keys, on Dask (a row per run)")
    p_sw.add_argument(
        "problem", help="problem file (TOML), with a [sweep] table or --set, or the name of a shipped one"
    )
    p_sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUES",
        help="an axis: a dotted key and its values, e.g. control.epsilon=0.01,0.1,1 or 'control.K_P=logrange(100,1e4,5)' "
        "(also range(a,b,n), random(a,b,n), lograndom(a,b,n)); repeatable, added to the [sweep] table's keys",
    )
    p_sw.add_argument(
        "--metric", action="append", default=[], metavar="PATH", help="a summary number to collect (repeatable)"
    )
    p_sw.add_argument("--mode", choices=("grid", "zip"), help="every combination (grid) or the i-th values (zip)")
    p_sw.add_argument(
        "--cluster",
        help="none (serial, in this process), tcp://HOST:PORT, or a scheduler file; default: DASK_SCHEDULER_ADDRESS, "
        "else a local cluster of one process per core",
    )
    p_sw.add_argument("--workers", type=int, help="processes of the local cluster (default: one per core)")
    p_sw.add_argument("--out", help="sweep folder (default: results/<problem file name>-sweep); a rerun resumes")
    p_sw.add_argument("--force", action="store_true", help="drop the rows already in the folder and start over")
    p_sw.add_argument("--no-plots", action="store_true", help="write sweep.csv and summary.json only")
    p_sw.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    p_tu = sub.add_parser(
        "tune", help="tune a problem's keys with Optuna (minimise a metric under constraints), on Dask"
    )
    p_tu.add_argument("problem", help="problem file (TOML) with a [tune] table or --set, or the name of a shipped one")
    p_tu.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=DOMAIN",
        help="a key and its domain: 'control.K_P=logrange(100,1e4)', 'control.K_D=range(10,200)' or a list of choices",
    )
    p_tu.add_argument(
        "--minimize", action="append", default=[], metavar="PATH", help="the metric to minimise (twice: a Pareto front)"
    )
    p_tu.add_argument(
        "--constraint",
        action="append",
        default=[],
        metavar="COND",
        help="e.g. 'control.chattering <= 1000' (repeatable)",
    )
    p_tu.add_argument(
        "--trials", type=int, help="finished trials the study should have (default: [tune] trials, or 20)"
    )
    p_tu.add_argument("--cluster", help="as for workbench sweep: none, tcp://HOST:PORT, a scheduler file")
    p_tu.add_argument("--workers", type=int, help="processes of the local cluster (default: one per core)")
    p_tu.add_argument(
        "--out", help="tune folder (default: results/<problem file name>-tune); a rerun resumes the study"
    )
    p_tu.add_argument("--include", action="append", default=[], metavar="DIR", help=INCLUDE_HELP)
    sub.add_parser("list", help="list the shipped problem files")
    args = parser.parse_args(argv)
    from . import interrupt

    previous = interrupt.install()
    warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow notes: the checks and errors say what matters
    try:
        if args.command == "list":
            print(f"shipped problems in {PROBLEMS} (workbench solve NAME):")
            listed = shipped_problems()
            for kind in KINDS:
                rows = [(path, text) for path, text, k in listed if k == kind]
                if rows:
                    print(f"\n{kind}:")
                    for path, text in rows:
                        print(f"  {Path(path).stem:28s} {text}")
            return 0
        if args.command == "animate":
            from .animate import write as animate
            from .progress import Progress

            kinds = (
                None if args.ellipsoids is None else tuple(k.strip() for k in args.ellipsoids.split(",") if k.strip())
            )
            out = animate(
                args.result,
                args.out,
                fps=args.fps,
                speed=args.speed,
                progress=Progress(),
                ellipsoids=kinds,
                force=args.force,
                size=args.size,
                dpi=args.dpi,
            )
            print(f"wrote {out}")
            return 0
        if args.command == "report":
            from .report import write as report

            print(f"wrote {report(args.result, single_file=args.single_file)}")
            return 0
        from .solve import solve

        if args.command == "solve":
            from .solve import solve_many

            problems = [problem_path(name) for name in args.problem]
            if len(problems) == 1:
                outs = [Path(args.out) if args.out else Path("results") / problems[0].stem]
            else:
                outs = [Path(args.out or "results") / p.stem for p in problems]
            solve_many(
                problems, outs, args.force, plots=not args.no_plots, include=tuple(Path(p) for p in args.include)
            )
            return 0
        problem = problem_path(args.problem)
        if args.command == "sweep":
            from .sweep import sweep, text_summary

            summary = sweep(
                problem,
                Path(args.out) if args.out else Path("results") / f"{problem.stem}-sweep",
                sets=args.set,
                metrics=args.metric,
                mode=args.mode,
                cluster=args.cluster,
                workers=args.workers,
                force=args.force,
                plots=not args.no_plots,
                include=tuple(Path(p) for p in args.include),
            )
            print(text_summary(summary))
            return 0
        if args.command == "tune":
            from .tune import text_summary, tune

            summary = tune(
                problem,
                Path(args.out) if args.out else Path("results") / f"{problem.stem}-tune",
                sets=args.set,
                minimize=args.minimize,
                constraints=args.constraint,
                trials=args.trials,
                cluster=args.cluster,
                workers=args.workers,
                include=tuple(Path(p) for p in args.include),
            )
            print(text_summary(summary))
            return 0
        if args.command == "app":
            from .app import run

            return run(problem, args.host, args.port, args.speed, tuple(Path(p) for p in args.include))
        if args.command == "codegen":
            from .codegen import write

            out = write(problem, Path(args.out or Path("codegen") / problem.stem), tuple(Path(p) for p in args.include))
            name = next(out.glob("*_step.c")).stem
            print(
                f"wrote {out}: {name}.c, {name}.h, driver.c, Makefile, layout.json, README.md, test_vector.csv "
                "and the built driver (it reproduces the test vector)"
            )
            print(f"try: {out / 'driver'} < rows.csv  (each row: the inputs x and u named in layout.json), make test")
            return 0
        compare = args.command == "compare"
        out = Path(args.out) if args.out else Path("results") / (problem.stem + ("-compare" if compare else ""))
        needs = "identify" if args.command == "identify" else None
        summary = solve(
            problem,
            out,
            force=args.force,
            plots=not args.no_plots,
            compare=compare,
            needs=needs,
            include=tuple(Path(p) for p in args.include),
        )
        if compare:
            from .stages.control import compare_table

            print(compare_table(summary["control"]))
        if needs:
            from .identification.table import identification_table

            print(identification_table(summary["identify"]))
        return 0
    except WorkbenchError as exc:
        if interrupt.received() is not None:  # a solver turned the interrupt into a failure
            print(f"workbench: {_stopped(interrupt.received())}", file=sys.stderr)
            return 130 if interrupt.received() == signal.SIGINT else 143
        print(f"workbench: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"workbench: {_stopped(signal.SIGINT)}", file=sys.stderr)
        return 130
    except interrupt.Terminated:
        print(f"workbench: {_stopped(signal.SIGTERM)}", file=sys.stderr)
        return 143
    except BrokenPipeError:  # the reader went away (workbench list | head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        interrupt.restore(previous)


if __name__ == "__main__":
    sys.exit(main())
