"""Compiled CasADi Functions: C code generation, the system compiler, and an on-disk cache.

An SX Function is evaluated by CasADi's virtual machine at some nanoseconds per operation;
the same Function generated as C and compiled runs several times faster (a control step of
the SCARA with its RK4 plant: about 45 us interpreted, 7 us compiled). Compiling costs a
few seconds, so the shared library is cached, keyed by a hash of the Function's
serialization (cheaper than generating its C code: 2 ms against 15 ms for the SCARA's
control step), the compiler, its flags, CasADi's version and the workbench's: the second run
of the same loop loads it at once. While a library compiles, one line on stderr says so.

``-O1``, measured: a Panda's control step (forward dynamics as calls, 2,048 steps in one
``mapaccum``) compiles in 2.3 s at -O1 and 3.8 s at -O2, and runs 5 % slower at -O1.

The cache folder is ``$WORKBENCH_CACHE``, else ``$XDG_CACHE_HOME/workbench``, else
``~/.cache/workbench``. A library is compiled into a temporary file and renamed into
place, so concurrent runs never load a half-written one. Without a C compiler the
Function is returned as it is (interpreted), with one line saying so.

Loading a library runs its code, so only a library that this user owns, in a folder this
user owns, that no one else can write, is loaded: where the cache folder cannot be written
the fallback is ``$TMPDIR/workbench-cache-<uid>``, made with mode 0700, and one that
someone else made or can write is not used (a private folder of this run's is).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from .errors import WorkbenchError

FLAGS = ("-O2", "-fPIC", "-shared")  # big Functions ask for their bodies at -O1 (compiled(..., bodies="O1"))
_warned: list[bool] = []
_warned_cache: list[bool] = []


def cache_folder() -> Path:
    if os.environ.get("WORKBENCH_CACHE"):
        return Path(os.environ["WORKBENCH_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "workbench"


def compiler() -> str | None:
    """The system C compiler ($CC, cc or gcc), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


# Measured on a 2-core machine (SCARA, UR5, Panda control steps): the CasADi virtual machine
# runs about 7 ns an instruction, and compiling a chunk's loop costs about 0.25 s plus
# 0.2 ms per instruction of the step at -O1 (SCARA 0.4 s, UR5 1.1 s, Panda 1.8 s CPU).
INTERPRETED_S = 7e-9
COMPILE_S, COMPILE_PER_INSTRUCTION_S = 0.25, 2e-4


def pays(instructions: int, calls: int, functions: int = 1, expanded: int | None = None) -> bool:
    """Whether compiling ``functions`` Functions of ``instructions`` in all costs less than
    interpreting ``calls`` calls of them (``expanded``: the instructions a call runs, where
    it calls other Functions)."""
    work = calls * (expanded or instructions) * INTERPRETED_S
    return work > functions * COMPILE_S + COMPILE_PER_INSTRUCTION_S * instructions


def cached(name: str, key: str) -> ca.Function | None:
    """The library ``name`` compiled before under ``key`` (see :func:`compiled`), or None:
    a caller that can name what it compiles finds it without building the Function."""
    if compiler() is None:
        return None
    library = _writable(cache_folder()) / f"{name}-{key}.so"
    if _trusted(library):
        try:
            return ca.external(name, str(library))
        except RuntimeError:
            return None
    return None


def function_key(f: ca.Function, *extra: object) -> str:
    """A cache key of ``f``: a hash of its serialization (what its code is generated from),
    ``extra``, the compiler, its flags and the versions of CasADi and the workbench."""
    return key_of(f.serialize().encode(), *extra)


def key_of(data: bytes, *extra: object) -> str:
    """A cache key of ``data`` (bytes standing for everything a library's code depends on)."""
    from . import __version__

    tail = " ".join((compiler() or "", *FLAGS, ca.__version__, __version__, *map(str, extra)))
    return hashlib.sha256(data + tail.encode()).hexdigest()[:24]


def _bodies_at(code: bytes, level: str) -> bytes:
    """The generated code with its Functions' bodies (``casadi_fN``) compiled at ``level``
    (GCC's optimize attribute; other compilers ignore it): CasADi's small helpers
    (casadi_mtimes, casadi_copy, ...) stay at -O2, where they are inlined and vectorized."""
    return re.sub(
        rb"^static int (casadi_f\d+)\(",
        f'__attribute__((optimize("{level}"))) static int \\1('.encode(),
        code,
        flags=re.M,
    )


def compiled(f: ca.Function, key: str | None = None, bodies: str | None = None) -> ca.Function:
    """``f`` as compiled C code, loaded with ``ca.external`` (cached on disk), or ``f`` itself
    when no C compiler is found. The cache key is :func:`function_key` of ``f`` (and
    ``bodies``), or ``key`` (which must then stand for everything the code depends on); the
    C code is generated only when the library is not in the cache. ``bodies`` (``"O1"``):
    the optimization level of the Functions' bodies, for large ones: GCC's -O2 on the MPC's
    condensed QP (680 kB of C) took 8.5 s, with its bodies at -O1 4.3 s, and the code ran as
    fast (318 against 316 us a call; the whole file at -O1: 418 us)."""
    return compiled_many([f], [bodies], [key])[0]


def compiled_many(
    functions: list[ca.Function], bodies: list[str | None] | None = None, keys: list[str | None] | None = None
) -> list[ca.Function]:
    """:func:`compiled` of each of ``functions`` (with its ``bodies`` and ``key``): the code is
    generated one Function after another, and the compilers of those not in the cache run side
    by side (up to one per core), so that the wall time is about that of the largest."""
    cc = compiler()
    if cc is None:
        if not _warned:
            print("workbench: no C compiler found: CasADi Functions run interpreted", file=sys.stderr)
            _warned.append(True)
        return list(functions)
    n = len(functions)
    bodies, keys = bodies or [None] * n, keys or [None] * n
    folder = _writable(cache_folder())
    out: list[ca.Function | None] = [None] * n
    pending = []  # (index, name, library, source) of the libraries to build
    with tempfile.TemporaryDirectory() as tmp:
        for i, (f, level, key) in enumerate(zip(functions, bodies, keys, strict=True)):
            name = f.name()
            key = key or (function_key(f, "bodies", level) if level else function_key(f))
            library = folder / f"{name}-{key}.so"
            if _trusted(library):
                try:
                    out[i] = ca.external(name, str(library))
                    continue
                except RuntimeError:  # a corrupted or foreign file under the library's name: build it again
                    pass
            print(f"workbench: compiling {name} (first run; cached after)", file=sys.stderr, flush=True)
            here = Path(tmp) / str(i)
            here.mkdir()
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cg.add(f)
            cg.generate(str(here) + os.sep)
            source = here / f"{name}.c"
            if level:
                source.write_bytes(_bodies_at(source.read_bytes(), level))
            pending.append((i, name, library, source))
        running: list = []
        for job in pending:  # at most one compiler per core at a time
            while len(running) >= (os.cpu_count() or 1):
                _finish(running.pop(0), cc, folder)
            i, name, library, source = job
            command = [cc, *FLAGS, str(source), "-o", str(source.with_suffix(".so")), "-lm"]
            running.append((job, subprocess.Popen(command, stderr=subprocess.PIPE, text=True)))
        while running:
            _finish(running.pop(0), cc, folder)
    for i, name, library, _ in pending:
        if not _trusted(library):  # replaced meanwhile by someone else: not loaded
            raise WorkbenchError(f"{library}: changed by another user while it was written; not loaded")
        out[i] = ca.external(name, str(library))
    return out


def _finish(entry: tuple, cc: str, folder: Path) -> None:
    """Wait for one compiler run of :func:`compiled_many` and move its library into the cache."""
    (_, name, library, source), process = entry
    _, errors = process.communicate()
    if process.returncode != 0:
        first = (errors.strip().splitlines() or ["no output"])[0]
        raise WorkbenchError(f"compiling the CasADi Function {name!r} with {cc} failed: {first}")
    fd, staged = tempfile.mkstemp(dir=folder, suffix=".so.part")
    os.close(fd)
    shutil.copyfile(source.with_suffix(".so"), staged)
    os.replace(staged, library)  # atomic: a concurrent run loads the old file or this one, whole


def _private(path: Path) -> bool:
    """Owned by this user, not a symbolic link, and writable by no one else."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return not os.path.islink(path) and st.st_uid == os.getuid() and not st.st_mode & 0o022


def _trusted(library: Path) -> bool:
    """Whether ``library`` may be loaded: a regular file of this user's that no one else can
    write, in a folder of this user's that no one else can write (else another user could
    place or swap a library whose constructor runs as this one)."""
    return library.is_file() and _private(library) and _private(library.parent)


_fallback: list[Path] = []


def _writable(folder: Path) -> Path:
    """The cache folder, or, where it cannot be written or is not this user's alone, a
    private temporary one (with one line)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=folder, suffix=".probe")
        probe.close()
        if _private(folder):
            return folder
        why = "is not this user's alone (another user owns it or can write it)"
    except OSError:
        why = "is not writable"
    if not _fallback:
        fallback = Path(tempfile.gettempdir()) / f"workbench-cache-{os.getuid()}"
        try:
            fallback.mkdir(mode=0o700)
        except OSError:
            pass  # there already (ours from an earlier run, or planted), or not makeable: checked next
        if not _private(fallback):
            fallback = Path(tempfile.mkdtemp(prefix="workbench-cache-"))  # 0700, this run's own
        _fallback.append(fallback)
    if not _warned_cache:
        print(f"workbench: the cache folder {folder} {why}: compiled code goes to {_fallback[0]}", file=sys.stderr)
        _warned_cache.append(True)
    return _fallback[0]
