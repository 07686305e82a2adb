"""A resolver that reads the reference ahead (a window of W rows, as a horizon controller
will) gets rows k .. k+W-1 at step k, the last held at the end."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from workbench.controllers.laws import InverseDynamics, Model
from workbench.controllers.plant import Plant
from workbench.controllers.resolvers import ClosedForm, TorqueResolver
from workbench.controllers.sim import Reference, simulate, windows
from workbench.controllers.step import Controller, reference_row
from workbench.ocp.resolution import ResolverContext

W = 3
NUDGE = 1e-9  # small enough that the plant follows the closed form's motion


@dataclass(frozen=True)
class LookAhead(TorqueResolver):
    """Test only: the closed form plus NUDGE times the joint reference two rows ahead."""

    name: ClassVar[str] = "look_ahead_test"
    window: ClassVar[int] = W

    def closed_form(self, ctx: ResolverContext) -> ca.SX:
        row = reference_row(ctx.n)
        assert ctx.reference.shape == (W, row.size)
        last = ctx.reference[W - 1, :].T
        return ctx.command.torque() + NUDGE * last[row["q_d"]]


def test_the_window_holds_the_next_rows_in_order(scara):
    from tests.helpers import sine_joints

    reference = Reference.from_joints(scara, sine_joints([0.2, 1.0, 0.4, 0.0], [0.3, 0.4, 0.1, 0.5], 0.5, 0.3))
    law = InverseDynamics(model=Model("true"))
    plant = Plant(scara)
    log = simulate(plant, Controller(scara, law, LookAhead()), reference)
    rows = reference.rows()
    N, n = len(rows), scara.n
    f = Controller(scara, law, ClosedForm()).step(reference.dt, plant).function
    x = np.column_stack([log.q, log.dq, log.xc, log.f])
    closed = np.array(f.map(N)(x.T, rows.T)[0]).T
    ahead = rows[np.minimum(np.arange(N) + W - 1, N - 1), :n]  # q_d two rows on, the last one held
    assert np.abs((log.u - closed) - NUDGE * ahead).max() <= 1e-12
    assert np.abs(ahead[:-2] - rows[2:, :n]).max() == 0 and np.abs(np.diff(ahead[:5], axis=0)).max() > 0
    stacked = windows(rows, W)
    assert stacked.shape == (N, W * rows.shape[1]) and np.array_equal(stacked[-1], np.tile(rows[-1], W))
