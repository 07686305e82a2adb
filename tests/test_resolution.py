"""The resolver protocol: limits land on the decision's part of their quantity, resolvers and
laws read themselves from their tables, unknown names list the registered ones."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np
import pytest

from workbench.controllers.laws import CONTROL_LAWS, Command, InverseDynamics
from workbench.controllers.resolvers import TORQUE_RESOLVERS, ClosedForm, TorqueQP
from workbench.errors import ProblemError, WorkbenchError
from workbench.ocp.limits import PositionLimit, TorqueLimit, VelocityLimit
from workbench.ocp.qp import Objective
from workbench.ocp.resolution import Resolver, ResolverContext, lift, qp_terms, read_resolver
from workbench.ocp.resolvers import DLS, QP, RESOLVERS
from workbench.problem import Table
from workbench.tasks import Layout

N = 3
DQ_MAX, TAU_MAX = np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0])


def _bounds(layout: Layout, qp) -> tuple[np.ndarray, np.ndarray]:
    f = ca.Function("b", [], [qp.lb, qp.ub])
    lb, ub = (np.array(v).ravel() for v in f.call([]))
    assert lb.size == layout.size
    return lb, ub


@dataclass(frozen=True)
class Free(Resolver):
    """A decision of two parts and no terms of its own: only the limits shape it."""

    name: ClassVar[str] = "free_test"

    def decision(self, ctx):
        return Layout(motion=ctx.n, torque=ctx.n)

    def contributions(self, ctx):
        return [Objective(ca.SX.eye(2 * ctx.n), ca.SX.zeros(2 * ctx.n))]


def test_each_limit_bounds_the_part_of_its_quantity_and_no_other():
    q, dq = ca.SX.zeros(N), ca.SX.zeros(N)
    limits = (TorqueLimit(TAU_MAX), VelocityLimit(DQ_MAX))
    ctx = ResolverContext(q=q, dq=dq, dt=0.1, model=None, order=1, limits=limits)
    layout, qp = qp_terms(Free(), ctx)
    lb, ub = _bounds(layout, qp)
    assert np.array_equal(ub, np.concatenate([DQ_MAX, TAU_MAX])) and np.array_equal(lb, -ub)
    assert [b.name for b in qp.bounds] == ["torque", "velocity"]
    # an IK decision has no torque: the torque limit is no term of it
    ik = ResolverContext(q=q, dq=dq, dt=0.1, model=None, order=1, limits=limits, z0=ca.SX.zeros(N))

    @dataclass(frozen=True)
    class Motion(Resolver):
        name: ClassVar[str] = "motion_test"

        def contributions(self, ctx):
            return [Objective(ca.SX.eye(ctx.n), ctx.z0)]

    layout, qp = qp_terms(Motion(), ik)
    lb, ub = _bounds(layout, qp)
    assert np.array_equal(ub, DQ_MAX) and [b.name for b in qp.bounds] == ["velocity"]


def test_lift_frees_the_other_parts():
    layout = Layout(a=2, motion=N, b=1)
    from workbench.ocp.qp import Bounds

    b = lift(Bounds(ca.DM([-1, -2, -3]), ca.DM([1, 2, 3]), "x"), layout, "motion")
    lb, ub = (np.array(ca.Function("f", [], [v]).call([])[0]).ravel() for v in (b.lb, b.ub))
    assert np.array_equal(ub, [np.inf, np.inf, 1, 2, 3, np.inf]) and np.array_equal(lb, -ub)


def test_the_torque_qp_decision_is_ddq_then_u_and_a_position_limit_bounds_ddq():
    q, dq = ca.SX.zeros(N), ca.SX.zeros(N)
    c = Command(y=ca.SX.zeros(N), B=ca.SX.eye(N), n=ca.SX.zeros(N), tau=ca.SX.zeros(N))
    lim = (TorqueLimit(TAU_MAX), PositionLimit(-np.ones(N), np.ones(N), 0.5))
    ctx = ResolverContext(q=q, dq=dq, dt=0.1, model=None, order=2, limits=lim, command=c)
    layout, qp = qp_terms(TorqueQP(), ctx)
    lb, ub = _bounds(layout, qp)
    assert list(layout.sizes) == ["motion", "torque"] and TorqueQP.output == "torque"
    assert np.allclose(ub[:N], 0.5 * 1.0 / 0.1**2) and np.array_equal(ub[N:], TAU_MAX)


def _table(data: dict, prefix: str = "control") -> Table:
    return Table(data, "p.toml", prefix)


def test_resolvers_read_their_own_table_and_refuse_another_ones():
    r = read_resolver(
        _table({"resolver": "qp", "qp": {"f_max": 50.0, "solver": "proxsuite"}}), TORQUE_RESOLVERS, None, "closed_form"
    )
    assert isinstance(r, TorqueQP) and r.f_max == 50.0 and r.weight == TorqueQP.weight
    base = TorqueQP(weight=3.0)
    r = read_resolver(_table({"resolver": "qp", "qp": {"eps_abs": 1e-8}}), TORQUE_RESOLVERS, base, "closed_form")
    assert r.weight == 3.0 and r.eps_abs == 1e-8  # the base's values where the table is silent
    assert isinstance(read_resolver(_table({}), TORQUE_RESOLVERS, None, "closed_form"), ClosedForm)
    with pytest.raises(ProblemError, match="control.qp: expected no qp options unless resolver = 'qp'"):
        read_resolver(_table({"resolver": "closed_form", "qp": {}}), TORQUE_RESOLVERS, None, "closed_form")
    with pytest.raises(ProblemError, match="control.resolver: expected one of 'closed_form', 'qp', 'mpc', got \"lqr\""):
        read_resolver(_table({"resolver": "lqr"}), TORQUE_RESOLVERS, None, "closed_form")
    with pytest.raises(WorkbenchError, match="ik.dls.damping: expected a number >= 0") as exc:
        read_resolver(_table({"resolver": "dls", "dls": {"damping": -1.0}}, "ik"), RESOLVERS, None, "pinv")
    assert exc.value.file == "p.toml"
    r = read_resolver(_table({"resolver": "qp", "qp": {"mode": "weighted"}}, "ik"), RESOLVERS, DLS(), "pinv")
    assert isinstance(r, QP) and r.mode == "weighted"
    with pytest.raises(ProblemError, match="ik.qp.modee"):
        t = _table({"resolver": "qp", "qp": {"modee": "weighted"}}, "ik")
        read_resolver(t, RESOLVERS, None, "pinv")


@dataclass(frozen=True)
class Scaled(InverseDynamics):
    """Test only: a law with a string, a flag and a scalar beside its gains."""

    name: ClassVar[str] = "scaled_test"
    mode: str = "plain"
    strict: bool = False
    factor: float = 1.0


def test_a_law_with_string_flag_and_number_fields_reads_itself():
    CONTROL_LAWS.register(Scaled)
    try:
        t = _table({"mode": "fancy", "strict": True, "factor": "1/4", "K_P": [1, 2, 3, 4], "model": "true"})
        law = Scaled.from_table(t)
        assert (law.mode, law.strict, law.factor, law.model.kind) == ("fancy", True, 0.25, "true")
        assert list(law.K_P) == [1, 2, 3, 4] and law.K_D == InverseDynamics.K_D
        with pytest.raises(ProblemError, match="control.factor: expected a number or an arithmetic string"):
            Scaled.from_table(_table({"factor": [1, 2]}))
        with pytest.raises(ProblemError, match="control.strict: expected true or false"):
            Scaled.from_table(_table({"strict": "yes"}))
    finally:
        CONTROL_LAWS.pop(Scaled.name)


def test_a_variant_without_its_own_table_keeps_the_base_and_a_closed_form_has_no_qp():
    """A compare run that names the main run's QP resolver and no [qp] table takes the main
    run's options (the base), not the class defaults; asking a closed form for QP terms is
    one error naming the resolver key."""
    base = TorqueQP(weight=3.0, position_gain=0.25)
    r = read_resolver(_table({"resolver": "qp"}), TORQUE_RESOLVERS, base, "closed_form")
    assert isinstance(r, TorqueQP) and (r.weight, r.position_gain) == (3.0, 0.25)
    assert read_resolver(_table({"resolver": "qp"}), TORQUE_RESOLVERS, None, "closed_form") == TorqueQP()
    c = Command(y=ca.SX.zeros(N), B=ca.SX.eye(N), n=ca.SX.zeros(N), tau=ca.SX.zeros(N))
    ctx = ResolverContext(q=ca.SX.zeros(N), dq=ca.SX.zeros(N), dt=0.1, model=None, order=2, limits=(), command=c)
    with pytest.raises(WorkbenchError, match="'closed_form' has no QP form") as exc:
        qp_terms(ClosedForm(), ctx)
    assert exc.value.key == "resolver"
