"""What every stage shares: the result a stage hands back, the context it runs in, and the
protocol a stage follows (read its table, check against the other specs, run)."""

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
class Plot:
    """A figure to draw: ``draw(*args, path, **kwargs)`` writes the PNG at ``path``. Data and a
    module-level function, not a closure, so that a result pickles (a worker's result is
    drawn where it is written)."""

    draw: Callable[..., None]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)

    def __call__(self, path: Path) -> None:
        self.draw(*self.args, path, **self.kwargs)


@dataclass(frozen=True)
class StageResult:
    """What a stage hands back: ``metrics`` (JSON-able), ``series``, ``documents`` (JSON files)
    and ``plots`` by file name (a plot is a function drawing into the given PNG path),
    ``value`` for later stages; every part pickles."""

    metrics: dict
    series: dict[str, Series] = field(default_factory=dict)
    plots: dict[str, Plot] = field(default_factory=dict)
    value: Any = None
    documents: dict[str, dict] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)  # files written as they are (CSV with names)
    violations: list = field(default_factory=list)  # workbench.checks.Violation of its runs


@dataclass
class Context:
    """Everything a running stage may use: the problem file's path, the robot, earlier
    results, progress."""

    problem: Path
    robot: Robot
    results: dict[str, StageResult]
    progress: Callable[[str], None]
    compare: bool = False  # ``workbench compare``: stages run their comparison variants too
    max_position_error: float | None = None  # [output] max_position_error [m], a bound on tracking


@dataclass(frozen=True)
class Reading:
    """What a stage's reader may use besides its table: the ``problem`` file, and
    ``other(path, stage)``: the spec of the ``[stage]`` table of another problem file (a
    validation plan), read by that stage's own reader with the same robot."""

    problem: ProblemFile
    other: Callable[[Path, str], Any]


class Stage(Protocol):
    """A stage: ``read`` validates its table (every error before anything runs), ``check``
    the rules that need the specs of the stages it ``needs`` (all read by then), ``run``
    computes."""

    name: str
    needs: tuple[str, ...]

    def read(self, table: Table, robot: Robot, reading: Reading) -> Any: ...

    def check(self, spec: Any, robot: Robot, specs: dict[str, Any]) -> None: ...

    def run(self, spec: Any, ctx: Context) -> StageResult: ...
