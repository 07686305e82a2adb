"""Plain helpers of the tests (the cached robots and trajectories are fixtures in conftest.py)."""

from __future__ import annotations

import os
import pickle
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "workbench" / "problems"
PLANAR3R_URDF = ROOT / "workbench" / "robots" / "planar3r.urdf"


def example_robot_urdf(relative: str) -> Path:
    """A URDF of the example-robot-data package (installed with the test extra)."""
    import sysconfig

    base = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    return base / relative


def random_states(robot, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(count, n) positions inside the joint limits, velocities and accelerations."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    q = lo + (hi - lo) * rng.random((count, robot.n))
    return q, rng.normal(size=(count, robot.n)), rng.normal(size=(count, robot.n))


def held(task, k: int, duration: float):
    """A task trajectory that holds sample ``k`` of ``task`` still for ``duration`` seconds."""
    from workbench.trajectory import TaskTrajectory

    t = np.arange(int(round(duration * 1000)) + 1) / 1000.0
    rep = lambda a: np.repeat(a[k : k + 1], t.size, axis=0)  # noqa: E731
    zero = lambda a: np.zeros((t.size,) + a.shape[1:])  # noqa: E731
    return TaskTrajectory(
        t=t,
        p=rep(task.p),
        dp=zero(task.dp),
        ddp=zero(task.ddp),
        R=rep(task.R),
        omega=zero(task.omega),
        domega=zero(task.domega),
        phi=rep(task.phi),
        dphi=zero(task.dphi),
        ddphi=zero(task.ddphi),
    )


def sine_joints(q0, amplitude, frequency: float, duration: float, rate: float = 1000.0):
    """A smooth joint trajectory ``q0 + amplitude sin(2 pi f t)`` (bounded jerk), sampled at ``rate``."""
    from workbench.trajectory import JointTrajectory

    t = np.arange(int(round(duration * rate)) + 1) / rate
    w = 2 * np.pi * frequency
    a = np.asarray(amplitude, dtype=float)
    s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
    return JointTrajectory(t=t, q=np.asarray(q0) + a * s, dq=a * w * c, ddq=-a * w**2 * s)


def _no_compiler() -> bool:
    from workbench.compiled import compiler

    return compiler() is None


needs_compiler = pytest.mark.skipif(_no_compiler(), reason="no C compiler on this machine (cc, gcc, $CC)")


def shared_folder(tmp_path_factory) -> Path:
    """A folder this test session's processes share: the xdist workers' common parent (each
    worker's basetemp is ``<session>/popen-gwN``), or the basetemp of a run without workers."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextmanager
def file_lock(path: Path):
    """An exclusive lock on ``path`` across processes (flock; a no-op where there is none)."""
    try:
        import fcntl
    except ImportError:  # no flock: each process computes for itself
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def once_per_session(tmp_path_factory, key: str, make):
    """``make(folder)`` computed by the first process of the test session that asks for ``key``,
    under a lock, and read back (pickled) by the others: a value each xdist worker would
    otherwise compute again. ``folder`` is the key's own, in the shared area, for the files
    ``make`` writes (they stay for the whole session)."""
    root = shared_folder(tmp_path_factory) / "once"
    root.mkdir(exist_ok=True)
    stored = root / f"{key}.pickle"
    with file_lock(root / f"{key}.lock"):
        if stored.exists():
            return pickle.loads(stored.read_bytes())
        folder = root / key
        shutil.rmtree(folder, ignore_errors=True)  # what a failed attempt left
        folder.mkdir()
        value = make(folder)
        partial = root / f"{key}.pickle.part"
        partial.write_bytes(pickle.dumps(value))
        partial.replace(stored)
        return value
