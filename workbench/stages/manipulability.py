"""The manipulability stage: ellipsoids at a set of end-effector positions (Fig. 2, Fig. 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..manipulability import DEFAULT_TASKS, TASKS, Manipulability, manipulability
from ..ocp.numerical_ik import position_ik
from ..problem import Table
from ..robots import Robot
from ..tasks import TaskSpace
from .base import Context, Plot, Reading, Series, StageResult


@dataclass(frozen=True)
class ManipulabilitySpec:
    """``configurations`` (K, n) to analyse, ``tasks`` to report, plot ``scale`` [m per unit]
    per ellipsoid kind and ``clip`` [m] for infinite semi-axes."""

    configurations: np.ndarray
    tasks: tuple[str, ...]
    scale: dict[str, float | None]  # None: sized to the points' spacing (auto_scale)
    clip: float


KINDS = ("velocity", "force", "dynamic")


def auto_scale(ms: list[Manipulability], P: np.ndarray, kind: str) -> float:
    """Plot size [m per unit] that draws the largest finite semi-axis of ``kind`` over the
    points at a third of their typical spacing (a tenth of the farthest point's distance
    from the base for one point): ellipsoids of any arm visible and apart, whatever their units."""
    axes = np.concatenate([getattr(m, kind).semi_axes for m in ms])
    finite = axes[np.isfinite(axes) & (axes > 0)]
    if finite.size == 0:
        return 1.0
    if len(P) > 1:
        gaps = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=-1) + np.diag(np.full(len(P), np.inf))
        length = np.median(gaps.min(axis=1)) / 3
    else:
        length = 0.1 * np.linalg.norm(P[0])
    return float(length / finite.max()) if length > 0 else 1.0


def _metrics(m: Manipulability) -> dict:
    def ell(e) -> dict:
        return {
            "semi_axes": e.semi_axes.tolist(),  # inf becomes null when summary.json is written
            "axes": e.axes.T.round(12).tolist(),
            "center": e.center.round(12).tolist(),
        }

    return {
        "w": m.w,
        "sigma_ratio": m.ratio,
        "singular": m.singular,
        "velocity": ell(m.velocity),
        "force": ell(m.force),
        "dynamic": ell(m.dynamic),
    }


class ManipulabilityStage:
    name = "manipulability"
    needs: tuple[str, ...] = ()

    def read(self, t: Table, robot: Robot, reading: Reading) -> ManipulabilitySpec:
        if t.has("positions") == t.has("configurations"):
            raise t.error(
                "positions", "exactly one of 'positions' (end-effector points) or 'configurations' (joint vectors)"
            )
        if t.has("configurations"):
            Q = t.matrix("configurations", robot.n)
        else:
            P = t.matrix("positions", 3)
            yaw = t.number("yaw", 0.0)
            elbow = t.string("elbow", "up", choices=("up", "down"))
            up = 1 if elbow == "up" else -1
            if t.has("q0") and robot.analytic_ik is not None:
                raise t.error("q0", f"no q0 for {robot.name}: its closed-form IK takes the branch from elbow")
            ik = position_ik(robot, t.vector("q0", robot.n) if t.has("q0") else None)
            Q = []
            with t.checking():
                for i, p in enumerate(P):  # a numerical IK follows the branch from point to point
                    seed = {} if robot.analytic_ik is not None or not Q else {"q_seed": Q[-1]}
                    Q.append(ik.point(p, yaw, up, key=f"positions[{i}]", **seed))
            Q = np.array(Q)
        tasks = t.strings("tasks", list(DEFAULT_TASKS), choices=TASKS)
        scale = t.table("scale")
        spec = ManipulabilitySpec(
            configurations=Q,
            tasks=tasks,
            scale={k: scale.number(k, min=0.0, strict_min=True) if scale.has(k) else None for k in KINDS},
            clip=t.number("clip", 0.4, min=0.0, strict_min=True),
        )
        scale.finish()
        t.finish()
        return spec

    def check(self, spec: ManipulabilitySpec, robot: Robot, specs: dict) -> None:
        """No rule spans this stage and another."""

    def run(self, spec: ManipulabilitySpec, ctx: Context) -> StageResult:
        robot = ctx.robot
        results = {task: [manipulability(robot, q, task) for q in spec.configurations] for task in spec.tasks}
        P = robot.fk(spec.configurations)[:, :3, 3]
        drawn = results.get("position", results[spec.tasks[0]])
        scale = {k: spec.scale[k] or auto_scale(drawn, P, k) for k in KINDS}
        points = []
        for k, q in enumerate(spec.configurations):
            entry = {"q": q.tolist(), "ee_position": P[k].tolist()}
            entry.update({task: _metrics(results[task][k]) for task in spec.tasks})
            points.append(entry)
        rows = []
        for task in spec.tasks:
            for k, m in enumerate(results[task]):
                rows.append(
                    [spec.tasks.index(task), k, *P[k], m.w, m.ratio, m.velocity.semi_axes[0], m.velocity.semi_axes[-1]]
                )
        series = Series(
            ("task_index", "point", "x", "y", "z", "w", "sigma_ratio", "sigma_max", "sigma_min"), np.array(rows)
        )
        from . import manipulability_plots as mp

        plots = {}
        if "position" in spec.tasks:
            plots["ellipsoids_3d.png"] = Plot(mp.plot_3d, (robot, scale, spec.clip, results["position"], P))
        if "planar" in spec.tasks:
            plots["ellipsoids_top.png"] = Plot(mp.plot_top, (robot, scale, spec.clip, results["planar"], P))
        metrics = {
            "tasks": list(spec.tasks),
            "task_rows": {t: TaskSpace.named(t).rows for t in spec.tasks},
            "plot_scale_m_per_unit": scale,
            "points": points,
        }
        return StageResult(metrics=metrics, series={"manipulability.csv": series}, plots=plots)
