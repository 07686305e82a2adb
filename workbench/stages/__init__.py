"""Stages of a solve: each reads its table of the problem file and turns inputs into results.

A stage is picked by the name of its table (``[manipulability]``, ``[plan]``, ...).
``read`` validates the table (all errors before any computation), ``check`` the rules that
span stages, ``run`` computes, returning metrics for summary.json, CSV series, plots and a
typed ``value`` that later stages use (the planner's TaskTrajectory feeds the IK, and so
on); the types they share are in :mod:`.base`.
"""

from __future__ import annotations

from .base import Stage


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
