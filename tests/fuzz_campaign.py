"""A mutation campaign outside the suite: ``python -m tests.fuzz_campaign --count 20000``.

Each mutant (tests/mutants.py: a shipped problem's control, IK, potentials or compare table
mutated, maybe with a bad goal CSV) is read; one in ``--run-every`` is also run, with the
short plan and potentials of at most 0.3 s; three in four read the short plan too. Prints the counts (solved, refused with one
keyed line, crashes) and each crash class once with its first mutant, and writes them as
JSON to ``--json``. Run it under ``nice -n 19`` with ``OPENBLAS_NUM_THREADS=1``."""

from __future__ import annotations

import argparse
import collections
import json
import random
import signal
import sys
import tempfile
import time
from pathlib import Path

from tests.mutants import Outcome, mutant, outcome, write_mutant


class Slow(Exception):
    pass


def _alarm(signum, frame):
    raise Slow()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run-every", type=int, default=20, help="run one mutant in this many (0: none)")
    ap.add_argument("--timeout", type=int, default=30, help="[s] a mutant's limit (then counted as slow)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    signal.signal(signal.SIGALRM, _alarm)
    counts: collections.Counter = collections.Counter()
    classes: dict[str, dict] = {}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.count):
            rng = random.Random(args.seed * 10**7 + i)
            run = bool(args.run_every) and i % args.run_every == 0
            try:
                data, csv, what = mutant(rng, run=run, short=i % 4 != 0)  # the stairway plan in one of four
            except Exception as exc:  # noqa: BLE001 (the mutator's own fault: counted, not a finding)
                counts["mutator failed"] += 1
                print(f"mutator failed on #{i}: {type(exc).__name__}: {exc}")
                continue
            folder = Path(tmp) / f"m{i % 50}"
            folder.mkdir(exist_ok=True)
            (folder / "goal.csv").unlink(missing_ok=True)
            path = write_mutant(folder, data, csv)
            signal.alarm(args.timeout)
            try:
                got = outcome(path, run)
            except Slow:
                got = Outcome("crash", f"over {args.timeout} s", "slow")
            finally:
                signal.alarm(0)
            counts[got.kind] += 1
            if got.kind == "refused" and any(e in got.detail for e in ("\\n", "\\r", "\\t", "\\x")):
                counts["refused, escaped"] += 1  # a control character escaped: of the mutant's own strings?
            counts["run" if run else "read"] += 1
            if got.kind == "crash":
                entry = classes.setdefault(got.cls, {"count": 0, "first": i, "mutant": what, "detail": got.detail})
                entry["count"] += 1
            if (i + 1) % 500 == 0:
                print(f"{i + 1} mutants, {dict(counts)}, {len(classes)} classes, {time.perf_counter() - start:.0f} s")
                sys.stdout.flush()
    print(f"done: {dict(counts)} in {time.perf_counter() - start:.0f} s")
    for cls, entry in sorted(classes.items(), key=lambda kv: -kv[1]["count"]):
        print(f"{entry['count']:6d}  {cls}  first #{entry['first']} [{entry['mutant']}]: {entry['detail'][:200]}")
    if args.json:
        args.json.write_text(json.dumps({"counts": counts, "classes": classes}, indent=1))
    return 1 if classes else 0


if __name__ == "__main__":
    raise SystemExit(main())
