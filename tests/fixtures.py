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
