"""Solving a problem file in three steps: :func:`read` (every table, file and cross-rule
checked), :func:`execute` (pure: its input and output pickle, so a worker process can run
it), :func:`write` (the result folder, whole or not at all)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from . import interrupt
from .errors import ProblemError, WorkbenchError
from .problem import ProblemFile, ResolvedProblem, Table, problem_file, read_problem_file, resolve_problem
from .progress import Progress
from .results import check_destination, destination_lock, read_summary, versions, write_results
from .robots import EXAMPLE_ROBOT_DATA, Robot, describe, example_robot_data, load
from .stages import registry
from .stages.base import Context, Reading, StageResult

TOP_LEVEL = ("problem", "robot", "output", "sweep", "tune")  # the last two: workbench sweep and tune read them


def read_robot(t: Table | None, problem: ProblemFile) -> Robot:
    """The ``[robot]`` table: ``model = "scara"`` (default) or the path of a URDF file."""
    if t is None:
        return load("scara")
    model = t.string("model", "scara")
    ee_frame = t.string("ee_frame", None) if t.has("ee_frame") else None
    t.finish()
    if model == "scara":
        if ee_frame is not None:
            raise t.error("ee_frame", "no ee_frame for the built-in SCARA (its end effector is the flange)", ee_frame)
        return load("scara")
    if model.startswith(EXAMPLE_ROBOT_DATA):
        with t.checking():
            path = example_robot_data(model[len(EXAMPLE_ROBOT_DATA) :])
    else:
        path = Path(t.sources.get("model", t.file)).parent / model
    if path.suffix.lower() != ".urdf":
        raise t.error("model", f"'scara', '{EXAMPLE_ROBOT_DATA}<path>' or the path of a .urdf file", model)
    try:
        found = path.is_file()
    except (OSError, ValueError):  # a name too long, a NUL byte
        found = False
    if not found:
        raise t.error("model", "an existing URDF file", str(path))
    with t.checking():  # the loader's errors name robot.model or robot.ee_frame
        return load(path, ee_frame)


def reading_of(problem: ProblemFile, robot: Robot, stages: dict | None = None) -> Reading:
    """What the stages' readers of ``problem`` get: the file, and a reader of another file's
    table (confined like the problem's own, read by that stage's reader with ``robot``)."""
    stages = stages or registry()

    def other(path: Path, stage_name: str):
        pf = read_problem_file(path, tuple(r for r in problem.roots if r != path.resolve().parent))
        table = pf.tables.get(stage_name)
        if table is None:
            raise WorkbenchError(f"{path} has no [{stage_name}] table")
        return stages[stage_name].read(table, robot, reading_of(pf, robot, stages))

    return Reading(problem, other)


def read_specs(problem: ProblemFile, stages: dict | None = None) -> tuple[Robot, dict]:
    """The robot and the validated spec of every stage the problem has a table for (what
    ``solve`` runs, and ``workbench codegen`` generates), then one pass of the rules that
    span stages (each stage's ``check``, with the specs it needs): nothing runs before all
    of it holds. Errors are not yet located."""
    stages = stages or registry()
    robot = read_robot(problem.tables.get("robot"), problem)
    reading = reading_of(problem, robot, stages)
    specs = {}
    for stage_name, stage in stages.items():
        table = problem.tables.get(stage_name)
        if table is None:
            continue
        for need in stage.needs:
            if need not in problem.tables:
                raise ProblemError(
                    str(problem.path),
                    stage_name,
                    f"a [{need}] table too (the {stage_name} stage uses its result)",
                )
        try:
            specs[stage_name] = stage.read(table, robot, reading)
        except WorkbenchError:
            typo = table.misspelled()  # a misspelled key is the likelier cause: say that
            if typo is not None:
                raise typo from None
            raise
    for stage_name, spec in specs.items():  # keys of these rules are whole (ik.q0): located in the problem file
        stages[stage_name].check(spec, robot, specs)
    return robot, specs


@dataclass(frozen=True)
class Output:
    """The ``[output]`` table: the series' ``rate`` [Hz] (None: every sample), what a limit
    excess does (``limits``: "fail" or "report"), ``animate`` options (None: no animation),
    ``report`` (index.html) and ``max_position_error`` [m] (None: no bound)."""

    rate: float | None = None
    limits: str = "fail"
    animate: dict | None = None
    report: bool = False
    max_position_error: float | None = None


@dataclass(frozen=True)
class Job:
    """A problem read and checked (every table, file and cross-rule), ready to execute
    anywhere: it pickles (a robot is built again from its fields on the other side)."""

    path: Path
    text: str  # the problem file as it was read (kept as problem.toml)
    name: str
    description: str
    robot: Robot
    specs: dict
    output: Output
    compare: bool = False
    notes: tuple[str, ...] = ()  # warnings the read problem deserves (a stage's ``notes``), as "stage: ..."


@dataclass(frozen=True)
class Result:
    """What a job made: ``summary`` (JSON types, what summary.json holds but the files and
    the writing's timings), each stage's result (series, plots, documents), the limit
    excesses the run reports; it pickles."""

    summary: dict
    stages: dict[str, StageResult]
    violations: tuple


def read_output(problem: ProblemFile) -> Output:
    output = problem.tables.get("output") or Table({}, problem.path, "output")
    rate = output.number("rate", min=0.0, strict_min=True) if output.has("rate") else None
    on_limit = output.string("limits", "fail", choices=("fail", "report"))
    animate = None  # [output] animate: true, or { fps, speed, ellipsoids } (workbench animate's options)
    if isinstance(output.data.get("animate"), dict):
        from .animate import ELLIPSOIDS, MAX_FPS, MAX_SPEED, MIN_FPS, MIN_SPEED

        at = output.table("animate")
        animate = {"fps": at.number("fps", 20.0, min=MIN_FPS, max=MAX_FPS)}
        animate["speed"] = at.number("speed", 1.0, min=MIN_SPEED, max=MAX_SPEED)
        if at.has("ellipsoids"):
            animate["ellipsoids"] = at.strings("ellipsoids", choices=ELLIPSOIDS)
        at.finish()
    elif output.boolean("animate", False):
        animate = {"fps": 20.0, "speed": 1.0}
    report = output.boolean("report", False)
    bound = output.number("max_position_error", min=0.0, strict_min=True) if output.has("max_position_error") else None
    output.finish()
    return Output(rate, on_limit, animate, report, bound)


def read(
    path: str | Path | ResolvedProblem,
    include: tuple[Path, ...] = (),
    compare: bool = False,
    needs: str | None = None,
    overrides: dict | None = None,
) -> Job:
    """Read and check the problem file ``path``: every table, every file it names and every
    rule across stages, so that a bad problem fails here, before anything runs. ``include``:
    folders besides the problem's own and the shipped problems whose files it may name;
    ``compare``: the command compares (control problems only); ``needs``: a stage the
    command runs (``identify``); ``path`` may be a problem already resolved (a sweep's
    worker reads it again from that plain data), ``overrides`` (dotted key -> TOML value)
    change its data before anything is read (a sweep's run)."""
    resolved = path if isinstance(path, ResolvedProblem) else resolve_problem(path, include)
    problem = problem_file(resolved, overrides)
    text = resolved.text
    stages = registry()
    for name in problem.tables:
        if name not in TOP_LEVEL and name not in stages:
            known = ", ".join(TOP_LEVEL + tuple(stages))
            raise ProblemError(str(problem.path), name, f"a known table ({known})")
    meta = problem.tables.get("problem") or Table({}, problem.path, "problem")
    name = meta.string("name", problem.path.stem)
    description = meta.string("description", "")
    meta.finish()
    output = read_output(problem)
    try:
        robot, specs = read_specs(problem, stages)
        if not specs:
            raise ProblemError(str(problem.path), "", "at least one stage table (" + ", ".join(stages) + ")")
        if output.animate and not {"plan", "ik", "control", "potentials", "manipulability"} & set(specs):
            raise ProblemError(
                str(problem.path),
                "output.animate",
                "a stage with motion (plan, ik, control, potentials) or manipulability points to animate",
                "true",
            )
        if needs and needs not in specs:
            raise ProblemError(str(problem.path), needs, f"an [{needs}] table (workbench {needs} runs it)")
        if compare and "control" not in specs:
            raise ProblemError(str(problem.path), "control", "a [control] table (compare runs control problems)")
    except WorkbenchError as exc:
        raise exc.located(str(problem.path)) from None
    notes = tuple(
        f"{stage_name}: {note}"
        for stage_name, spec in specs.items()
        for note in getattr(stages[stage_name], "notes", lambda spec, specs: ())(spec, specs)
    )
    return Job(problem.path, text, name, description, robot, specs, output, compare, notes)


class StageResults:
    """The results of the ``size`` stages run or taken last, by what they were run from
    (:func:`stage_key`): the runs of a sweep that vary only the control table plan the same
    path once per worker, not once per run."""

    def __init__(self, size: int = 4) -> None:
        self.size, self.results = size, {}

    def get(self, key: str) -> StageResult | None:
        """The result run from ``key``, now the last to be dropped (None: none)."""
        result = self.results.pop(key, None)
        if result is not None:
            self.results[key] = result
        return result

    def put(self, key: str, result: StageResult) -> None:
        self.results.pop(key, None)
        if len(self.results) >= self.size:
            self.results.pop(next(iter(self.results)))
        self.results[key] = result


def stage_key(job: Job, name: str) -> str:
    """What the stage ``name`` of ``job`` runs from, as a hash: the robot, the output table,
    compare, and the specs of this stage and of those before it (whose results it reads). A
    stage's run is a function of these alone, not of the file they were read from: problems
    whose plans are the same file's (``from = "stairway.toml"``) plan once in one command."""
    import hashlib
    import pickle

    names = list(job.specs)
    before = [(n, job.specs[n]) for n in names[: names.index(name) + 1]]
    data = pickle.dumps((job.robot, job.output, job.compare, before), protocol=5)
    return hashlib.sha256(data).hexdigest()


def execute(
    job: Job, progress: Callable[[str], None] = lambda message: None, reuse: StageResults | None = None
) -> Result:
    """Run the stages of ``job``: pure (nothing is written; its input and its output pickle,
    so a worker process anywhere can run it). A limit excess fails the run unless the job's
    ``[output] limits`` is "report". Errors are located in the job's problem file. ``reuse``:
    stage results kept across calls (:class:`StageResults`), taken where a stage would run
    from the same inputs (:func:`stage_key`) again."""
    stages = registry()
    results: dict[str, StageResult] = {}
    timings = {}
    ctx = Context(
        problem=job.path,
        robot=job.robot,
        results=results,
        progress=progress,
        compare=job.compare,
        max_position_error=job.output.max_position_error,
    )
    try:
        last = list(job.specs)[-1] if job.specs else None
        for stage_name, spec in job.specs.items():
            # the last stage's result feeds none: not kept (a run of the same inputs again is a resume's to skip)
            key = stage_key(job, stage_name) if reuse is not None and stage_name != last else None
            kept = reuse.get(key) if key else None
            if kept is not None:
                results[stage_name], timings[stage_name] = kept, 0.0
                progress(f"{stage_name}: the result of an earlier run from the same inputs")
                continue
            progress(f"{stage_name}: running")
            t0 = time.perf_counter()
            results[stage_name] = stages[stage_name].run(spec, ctx)
            timings[stage_name] = time.perf_counter() - t0
            if key:
                reuse.put(key, results[stage_name])
            progress(f"{stage_name}: done in {timings[stage_name]:.2f} s")
        violations = tuple(v for r in results.values() for v in r.violations)
        if violations and job.output.limits == "fail":
            v = min(violations, key=lambda v: v.t)
            raise WorkbenchError(f'{v.message}; [output] limits = "report" writes the results anyway', v.key)
    except WorkbenchError as exc:
        interrupt.check()  # a solver stopped by Ctrl-C reports a failure: the interrupt is the cause
        raise exc.located(str(job.path)) from None
    summary = {
        "problem": {"name": job.name, "file": str(job.path), "description": job.description},
        "robot": describe(job.robot),  # what workbench animate loads again
        **{k: r.metrics for k, r in results.items()},
        **({"output": {"series_rate_hz": job.output.rate}} if job.output.rate else {}),
        **({"warnings": [v.as_dict() for v in violations]} if violations else {}),
        **({"notes": list(job.notes)} if job.notes else {}),
        "timings_s": timings,
        "versions": versions(),
    }
    return Result(summary, results, violations)


def write(
    result: Result,
    job: Job,
    out: str | Path,
    force: bool = False,
    plots: bool = True,
    progress: Callable[[str], None] = lambda message: None,
    started: float | None = None,
    drawn: dict[str, Path] | None = None,
) -> dict:
    """Write ``result`` into the folder ``out`` (whole or not at all; an existing result is
    replaced only with ``force``): series, documents, the problem file, plots (unless
    ``plots`` is False), summary.json, and the animation and report the job's ``[output]``
    asks for. ``drawn``: plots of a stage result another folder has, copied from there.
    Returns the summary as written."""
    extras = []
    if job.output.animate and plots:  # [output] animate: the moving robot, from the files just written
        from .animate import write as write_animation

        def animation(folder: Path) -> None:
            write_animation(folder, folder / "animation.gif", progress=progress, **job.output.animate)

        extras.append(("animation.gif", animation))
    if job.output.report:  # [output] report: the page of everything above
        from .report import write as write_report

        extras.append(("index.html", write_report))
    return write_results(
        Path(out),
        result.summary,
        result.stages,
        force,
        plots=plots,
        started=started,
        progress=progress,
        output_rate=job.output.rate,
        problem_text=job.text,
        extras=extras,
        drawn=drawn,
    )


def solve(
    path: str | Path,
    out: str | Path,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    plots: bool = True,
    compare: bool = False,
    needs: str | None = None,
    include: tuple[Path, ...] = (),
) -> dict:
    """Solve the problem file ``path`` and write its results into the folder ``out``:
    :func:`read`, :func:`execute`, :func:`write`, with the destination checked first and
    locked from the stages to the rename (a second run writing the same folder fails at
    once). ``plots=False`` skips the PNG files (they take most of a solve's time). Returns
    the summary, the same as summary.json."""
    return solve_many([path], [Path(out)], force, progress, plots, include, compare, needs)[0]


def solve_many(
    paths: list[str | Path],
    outs: list[Path],
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    plots: bool = True,
    include: tuple[Path, ...] = (),
    compare: bool = False,
    needs: str | None = None,
) -> list[dict]:
    """:func:`solve` for several problem files in one process, each into its own folder
    (``outs``, one per path, all different): every destination is checked and every file
    read before the first runs, so a bad one fails the command with nothing written. A
    stage that runs from the same inputs as in an earlier problem (a plan read from the same
    file) is taken from it, its plots copied. Stops at the first problem that fails; the
    folders written before it are whole results. Progress lines start with the problem's
    name where there are several. Returns the summaries in order."""
    shown = progress or Progress()  # a bar on a terminal, lines otherwise
    outs = [Path(out) for out in outs]
    folders = [out.resolve() for out in outs]
    for k, folder in enumerate(folders):
        if folder in folders[:k]:
            raise WorkbenchError(f"{outs[k]}: two of the problems would write this folder; give each its own")
    for out in outs:
        check_destination(out, force)
    jobs = [read(path, include, compare, needs) for path in paths]
    reuse = StageResults() if len(jobs) > 1 else None
    written: dict[int, tuple[StageResult, Path]] = {}  # a kept stage result by id: the folder of its plots
    summaries: dict[int, dict] = {}

    def run(k: int, say: Callable[[str], None]) -> str:
        nonlocal written
        job, out, start = jobs[k], outs[k], time.perf_counter()
        prefix = f"{job.name}: " if len(jobs) > 1 else ""

        def progress(message: str) -> None:  # every step is a point where an interrupt ends the run
            interrupt.check()
            say(prefix + message)

        for note in job.notes:
            progress(f"warning: {note}")
        with destination_lock(out, force):
            result = execute(job, progress, reuse)
            for kind in dict.fromkeys(v.kind for v in result.violations):
                of_kind = [v for v in result.violations if v.kind == kind]
                more = f" (and {len(of_kind) - 1} more runs)" if len(of_kind) > 1 else ""
                progress(f"warning: {kind}: {of_kind[0].message}{more}")
            drawn = {
                name: written[id(r)][1] / name
                for r in result.stages.values()
                if written.get(id(r), (None,))[0] is r
                for name in r.plots
                if (written[id(r)][1] / name).is_file()
            }
            progress("writing results")
            summaries[k] = write(result, job, out, force, plots, progress, start, drawn)
        if reuse is not None:  # only what can be taken again is held: the series of the others are freed
            kept = {id(r) for r in reuse.results.values()}
            written = {i: w for i, w in written.items() if i in kept}
            written.update({id(r): (r, out) for r in result.stages.values() if id(r) in kept and id(r) not in written})
        progress(f"wrote {out} in {summaries[k]['timings_s']['total']:.2f} s")
        return str(k)

    if len(jobs) == 1:
        run(0, shown)
        return [summaries[0]]
    from .shared import share

    made = {p for out in outs for p in (out, *out.parents) if not p.exists()}  # removed again if left empty
    # the problems shared with a forked child (a problem is one core's work but for its plots):
    # each process keeps the plans it made; the child's summaries are read from its folders
    try:
        share([partial(run, k) for k in range(len(jobs))], lambda k: interrupt.wrote(outs[int(k)]), shown)
    except BaseException:  # each process cleans up its own problem; the folders they shared, here
        for folder in sorted(made, key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only an empty one: a whole result written before stays
        raise
    return [summaries.get(k) or read_summary(outs[k]) for k in range(len(jobs))]
