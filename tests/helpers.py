"""Plain helpers of the tests (the cached robots and trajectories are fixtures in conftest.py)."""

from __future__ import annotations

import json
import math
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


# --- the IK's closed forms, written again in numpy (test_ik_clik.py, test_ik_qp.py) ------------


def pos_err(r):
    """The position error's norm at each step of an IK result."""
    return np.linalg.norm(r.errors[:, :3], axis=1)


def one_step(robot, scheme, q, dq, ref, dt=1e-3):
    """z of one closed-form step (the rate for order 1, the acceleration for order 2)."""
    from workbench.ocp.ik import closed_form_step, log_layout

    _, log = closed_form_step(robot, scheme, dt)(np.concatenate([q, dq]), ref)
    parts = log_layout(robot.n).split(np.array(log).ravel())
    return parts["dq"] if scheme.order == 1 else parts["ddq"]


def task_numbers(robot, space, q, dq, ref_row):
    """J (m, n), error (m,), dx_d (m,), ddx_d and dJ dq of a task, from numpy calls."""
    J = space.jacobian(robot.jacobian(q))
    T = robot.fk(q)
    e_all = np.concatenate(
        [
            ref_row[0:3] - T[:3, 3],
            [math.remainder(ref_row[24] - math.atan2(T[1, 0], T[0, 0]), 2 * math.pi)],
            np.zeros(3),
        ]
    )
    dx = np.concatenate([ref_row[3:6], ref_row[25:26], ref_row[18:21]])
    ddx = np.concatenate([ref_row[6:9], ref_row[26:27], ref_row[21:24]])
    return J, e_all[space.index], dx[space.index], ddx[space.index], robot.jdot_dq(q, dq)[space.rows]


def grad_w(robot, space, q, h=1e-6):
    """d sqrt(det(J J^T)) / dq by central differences."""

    def w(x):
        J = space.jacobian(robot.jacobian(x))
        return math.sqrt(np.linalg.det(J @ J.T))

    return np.array([(w(q + h * e) - w(q - h * e)) / (2 * h) for e in np.eye(q.size)])


def _no_compiler() -> bool:
    from workbench.compiled import compiler

    return compiler() is None


needs_compiler = pytest.mark.skipif(_no_compiler(), reason="no C compiler on this machine (cc, gcc, $CC)")


def cases(names, e2e=()) -> list:
    """``names`` as parametrize values, those in ``e2e`` marked e2e: bad input that a stage
    refuses while it runs (a solver fails, a loop diverges), not the reading of the tables."""
    names = list(names)
    assert set(e2e) <= set(names), set(e2e) - set(names)
    return [pytest.param(n, marks=pytest.mark.e2e) if n in e2e else n for n in names]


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


# --- TOML text of a table, for the fuzzers (tests/test_fuzz.py, tests/mutants.py) ---------------


def toml_key(k: str) -> str:
    """A key as TOML writes it: bare where it can be, quoted otherwise."""
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def toml_value(v) -> str:
    """A value as TOML text (nan and inf as TOML spells them, tables inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }" if v else "{}"
