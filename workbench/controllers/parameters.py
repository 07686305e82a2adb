r"""The numbers of a closed loop that are inputs of its Functions, not constants folded in.

A sweep runs one problem with other gains, payloads or plane stiffnesses; with those numbers
folded into the loop's CasADi graph, every run builds, and compiles, a loop of its own. As
inputs, the runs of a sweep (and the solves of the same problem with other numbers) build
one loop, found again by its serialization (:func:`workbench.ocp.stepping.run_chunked`), and
only feed it other values. :func:`of` collects them: the law's :meth:`parameters
<workbench.controllers.laws.ControlLaw.parameters>` (``law.K_P``, ``law.epsilon``, ...), the
parameters pi of the model the law compensates with (``model_pi``) and of the plant
(``plant_pi``: the payload lumped in), and the stiffness and damping of each compliant plane
(``plane0.stiffness``, ...). :meth:`Parameters.law`, :meth:`Parameters.model` and
:meth:`Parameters.plant` give the law, the model and the plant that read them from a symbol.

What decides the graph's shape stays a number: which branch a law takes (a boundary layer
of zero), the saturation, friction, the force filter, a QP's contact-force bound. A sweep
over those builds a loop per value, as before.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..tasks import Layout
from .environment import CompliantPlane, Planes
from .plant import Plant


@dataclass(frozen=True)
class Parameters:
    """The loop's parameter vector: its ``layout`` (named parts), ``values`` (the numbers of
    this run, each part flattened column-major) and the ``shapes`` of the parts."""

    layout: Layout
    values: np.ndarray
    shapes: dict[str, tuple[int, ...]]

    @property
    def size(self) -> int:
        return self.layout.size

    def symbol(self) -> ca.SX:
        return ca.SX.sym("p", self.size)

    def parts(self, p: ca.SX) -> dict[str, ca.SX]:
        """The parts of the symbol ``p`` in their shapes (a scalar 1 x 1, a vector n x 1, a
        matrix as its numbers)."""
        out = {}
        for name, v in self.layout.split(p).items():
            shape = self.shapes[name]
            out[name] = ca.reshape(v, shape[0], shape[1]) if len(shape) == 2 else v
        return out

    def law(self, law, p: ca.SX):
        """``law`` reading its parameters from ``p``."""
        parts = self.parts(p)
        return law.with_parameters({k[4:]: v for k, v in parts.items() if k.startswith("law.")})

    def model(self, model, p: ca.SX):
        """The robot the law compensates with, its dynamics at ``p``'s model_pi."""
        return model.at(self.parts(p)["model_pi"])

    def plant(self, plant: Plant, p: ca.SX) -> Plant:
        """``plant`` with its dynamics at ``p``'s plant_pi and its planes' springs from ``p``."""
        parts = self.parts(p)
        env = plant.environment
        if isinstance(env, Planes):
            planes = tuple(
                _plane_at(plane, parts[f"plane{i}.stiffness"], parts[f"plane{i}.damping"])
                for i, plane in enumerate(env.planes)
            )
            env = Planes(planes)
        return replace(plant, robot=plant.robot.at(parts["plant_pi"]), environment=env)


def _plane_at(plane: CompliantPlane, stiffness: ca.SX, damping: ca.SX) -> CompliantPlane:
    """The plane with symbols for its spring and damper (unchecked: its numbers were)."""
    out = object.__new__(CompliantPlane)
    out.__dict__.update(plane.__dict__ | {"stiffness": stiffness, "damping": damping})
    return out


def of(controller, plant: Plant) -> Parameters:
    """The parameters of the loop of ``controller`` driving ``plant``, with this run's values."""
    parts: dict[str, np.ndarray] = {
        f"law.{k}": np.asarray(v, dtype=float) for k, v in controller.law.parameters(controller.robot).items()
    }
    parts["model_pi"] = np.asarray(controller.model_pi(plant), dtype=float)
    parts["plant_pi"] = np.asarray(plant.robot.pi, dtype=float)
    if isinstance(plant.environment, Planes):
        for i, plane in enumerate(plant.environment.planes):
            parts[f"plane{i}.stiffness"] = np.asarray(plane.stiffness, dtype=float)
            parts[f"plane{i}.damping"] = np.asarray(plane.damping, dtype=float)
    shapes = {k: v.shape for k, v in parts.items()}
    layout = Layout(**{k: v.size for k, v in parts.items()})
    values = np.concatenate([v.ravel(order="F") for v in parts.values()]) if parts else np.zeros(0)
    return Parameters(layout, values, shapes)
