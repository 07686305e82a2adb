"""Stages of a solve: each reads its table of the problem file and turns inputs into results.

A stage is picked by the name of its table (``[manipulability]``, ``[plan]``, ...).
``read`` validates the table (all errors before any computation), ``run`` computes,
returning metrics for summary.json, CSV series, plots and a typed ``value`` that later
stages use (the planner's TaskTrajectory feeds the IK, and so on).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..problem import ProblemFile, Table
from ..robots import Robot


@dataclass(frozen=True)
class Series:
    """A table of samples written as CSV: ``columns`` names, ``data`` (N, len(columns))."""

    columns: tuple[str, ...]
    data: np.ndarray


def joint_columns(n: int, quantities: tuple[str, ...] = ("q", "dq", "ddq")) -> tuple[str, ...]:
    """CSV column names ``q1..qn, dq1..dqn, ...`` of joint quantities."""
    return tuple(f"{name}{i + 1}" for name in quantities for i in range(n))


@dataclass(frozen=True)
class StageResult:
    """What a stage hands back: ``metrics`` (JSON-able), ``series``, ``documents`` (JSON files)
    and ``plots`` by file name (a plot is a function drawing into the given PNG path),
    ``value`` for later stages."""

    metrics: dict
    series: dict[str, Series] = field(default_factory=dict)
    plots: dict[str, Callable[[Path], None]] = field(default_factory=dict)
    value: Any = None
    documents: dict[str, dict] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)  # files written as they are (CSV with names)
    violations: list = field(default_factory=list)  # workbench.checks.Violation of its runs


@dataclass
class Context:
    """Everything a running stage may use: the problem, the robot, earlier results, progress."""

    problem: ProblemFile
    robot: Robot
    results: dict[str, StageResult]
    progress: Callable[[str], None]
    compare: bool = False  # ``workbench compare``: stages run their comparison variants too
    max_position_error: float | None = None  # [output] max_position_error [m], a bound on tracking


class Stage(Protocol):
    name: str
    needs: tuple[str, ...]

    def read(self, table: Table, robot: Robot, problem: ProblemFile) -> Any: ...

    def run(self, spec: Any, ctx: Context) -> StageResult: ...


def registry() -> dict[str, Stage]:
    """The stages in the order they run; imported lazily (no work at import time)."""
    from .control import ControlStage
    from .identify import IdentifyStage
    from .ik import IKStage
    from .manipulability import ManipulabilityStage
    from .plan import PlanStage
    from .potentials import PotentialsStage

    stages: list[Stage] = [
        ManipulabilityStage(),
        PlanStage(),
        IKStage(),
        ControlStage(),
        IdentifyStage(),
        PotentialsStage(),
    ]
    return {s.name: s for s in stages}
