"""Shared test robots and states (one place, so every test uses the same problems)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from workbench import robots
from workbench.robots.scara import URDF_PATH, motorless_pi

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"
PLANAR3R_URDF = ROOT / "workbench" / "robots" / "planar3r.urdf"


@lru_cache
def scara() -> robots.Robot:
    return robots.load("scara")


@lru_cache
def scara_motorless() -> robots.Robot:
    r = scara()
    return r.with_pi(motorless_pi(r.pi))


@lru_cache
def scara_urdf() -> robots.Robot:
    return robots.load(URDF_PATH)


@lru_cache
def planar3r() -> robots.Robot:
    return robots.load(PLANAR3R_URDF)


def random_states(robot: robots.Robot, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(count, n) positions inside the joint limits, velocities and accelerations."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.q_min, robot.limits.q_max
    q = lo + (hi - lo) * rng.random((count, robot.n))
    return q, rng.normal(size=(count, robot.n)), rng.normal(size=(count, robot.n))


@lru_cache
def stairway_spec():
    """The plan stage's spec of problems/stairway.toml (path, limits, options)."""
    from workbench.problem import read_problem_file
    from workbench.stages.plan import PlanStage

    problem = read_problem_file(PROBLEMS / "stairway.toml")
    return PlanStage().read(problem.tables["plan"], scara(), problem)


def stairway_path():
    return stairway_spec().path


@lru_cache
def stairway_task():
    """The stairway trajectory sampled at 1 kHz."""
    return stairway_path().sample(1000.0)


def scara_q0(offset=(0.05, -0.05, 0.02, 0.1)) -> np.ndarray:
    """Closed-form IK of the stairway's start, plus an initial joint error."""
    from workbench.robots.scara import inverse_kinematics

    task = stairway_task()
    return inverse_kinematics(scara(), task.p[0], task.phi[0], 1) + np.array(offset)


def truncated(task, t_end: float):
    """The first ``t_end`` seconds of a task trajectory."""
    from workbench.trajectory import TaskTrajectory

    m = task.t <= t_end + 1e-12
    return TaskTrajectory(**{f: getattr(task, f)[m] for f in task.__dataclass_fields__})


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
