"""The ``workbench`` command: solve shipped or own problem files, list the shipped ones.

User errors (bad files, bad values, unreachable points, solver failures) print one line
on stderr and exit with status 2; a traceback means a bug in the workbench.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from . import __version__
from .errors import WorkbenchError

PROBLEMS = Path(__file__).resolve().parent / "problems"  # shipped as package data
DESCRIPTION = (
    "Solve robot planning, inverse kinematics and control problems written as TOML files. "
    "User errors print one line and exit with status 2."
)


def shipped_problems() -> list[tuple[str, str]]:
    """(path, one-line description) of each problem file shipped in problems/."""
    import tomllib

    out = []
    for path in sorted(PROBLEMS.glob("*.toml")):
        try:
            with path.open("rb") as fh:
                meta = tomllib.load(fh).get("problem", {})
            text = str(meta.get("description", "")).strip().splitlines()
            out.append((str(path), text[0] if text else ""))
        except (OSError, tomllib.TOMLDecodeError):
            out.append((str(path), "(unreadable)"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="workbench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p_solve = sub.add_parser("solve", help="solve a problem file and write its results")
    p_solve.add_argument("problem", help="problem file (TOML), or the name of a shipped problem (see 'workbench list')")
    p_solve.add_argument("--out", help="result folder (default: results/<problem file name>)")
    p_solve.add_argument("--force", action="store_true", help="replace an existing result folder")
    p_solve.add_argument("--no-plots", action="store_true", help="write summary.json and CSV files only (faster)")
    sub.add_parser("list", help="list the shipped problem files")
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            print(f"shipped problems in {PROBLEMS} (workbench solve NAME):")
            for path, text in shipped_problems():
                print(f"  {Path(path).stem:28s} {text}")
            return 0
        from .solve import solve

        problem = Path(args.problem)
        if not problem.exists() and (PROBLEMS / f"{args.problem}.toml").is_file():
            problem = PROBLEMS / f"{args.problem}.toml"  # a shipped problem by name
        out = Path(args.out) if args.out else Path("results") / problem.stem
        solve(problem, out, force=args.force, plots=not args.no_plots)
        return 0
    except WorkbenchError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("workbench: interrupted; nothing was written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (workbench list | head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
