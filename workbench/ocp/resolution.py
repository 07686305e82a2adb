r"""The resolver protocol that IK and control share: a law's command in, joint motion or
torques out, as a closed form or as QP terms over a decision the resolver lays out.

A law makes a command at one instant (IK: the task command ``ff + fb`` and the preferred
motion ``z0``; control: ``u = B y + n + tau``). A :class:`Resolver` turns it into what the
step applies: its :meth:`~Resolver.closed_form`, or :meth:`~Resolver.contributions`
(:mod:`workbench.ocp.qp` terms) over its :meth:`~Resolver.decision`, a
:class:`~workbench.tasks.Layout` whose parts are named by quantity (``motion``: the joint
rate or acceleration; ``torque``; a horizon's nodes for MPC), and the part it hands back,
:attr:`~Resolver.output`. Limits are objects passed in as a list (as toppra takes its
constraints): each bounds one quantity (:attr:`quantity`) and :func:`qp_terms` lifts its
bounds onto the decision's part of that name, so a limit needs no resolver's help and a
resolver no limit's.

Every resolver reads itself from its table (:meth:`Resolver.from_table`) and is picked by
the name problem files use (:func:`read_resolver` over a :class:`~workbench.registry.Registry`):
registering a class is all a new resolver takes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import casadi as ca

from ..errors import WorkbenchError
from ..registry import Registry
from ..tasks import Layout
from . import qp as qpmod


@dataclass(frozen=True)
class ResolverContext:
    """What a resolver sees at one step (symbols): the measured ``q, dq`` (n,), the step
    ``dt`` [s], the ``model`` robot the controller compensates with, ``order`` of the joint
    motion (1: a rate, 2: an acceleration), the ``limits`` (objects with ``quantity`` and
    ``bounds(q, dq, dt, order)``), the ``reference`` window (W rows of the step's reference
    input, the first one now), the ``environment`` (compliant planes, or None), and what the
    law made: ``task``, ``ff``, ``fb``, ``z0`` (IK) or ``command`` (control)."""

    q: ca.SX
    dq: ca.SX
    dt: float
    model: Any
    order: int = 2
    limits: tuple = ()
    reference: ca.SX | None = None
    environment: Any = None
    task: Any = None
    ff: ca.SX | None = None
    fb: ca.SX | None = None
    z0: ca.SX | None = None
    command: Any = None

    @property
    def n(self) -> int:
        return self.q.numel()


@dataclass(frozen=True)
class Resolver:
    """Base of the resolvers of both halves. ``table``: the name of the table of its options
    under the run's table (``dls``, ``qp``), if it has one; ``orders``: the joint-motion
    orders it serves; ``window``: the rows of reference it reads (1: the current one)."""

    name: ClassVar[str]
    table: ClassVar[str | None] = None
    orders: ClassVar[tuple[int, ...]] = (1, 2)
    output: ClassVar[str] = "motion"  # the decision's part the step applies
    window: ClassVar[int] = 1

    @property
    def runs_as_qp(self) -> bool:
        """True when the loop solves this resolver's QP instead of a closed form."""
        return False

    def decision(self, ctx: ResolverContext) -> Layout:
        """The QP's variables by quantity; the joint motion alone by default."""
        return Layout(motion=ctx.n)

    def closed_form(self, ctx: ResolverContext) -> ca.SX | None:
        """The output as one expression, or None where the resolver has only a QP form."""
        return None

    def contributions(self, ctx: ResolverContext) -> list | None:
        """QP terms over :meth:`decision` (limits are added by :func:`qp_terms`), or None."""
        return None

    @classmethod
    def from_table(cls, t, base: Resolver | None = None) -> Resolver:
        """This resolver from its options table ``t`` (None: no table): each field by its name,
        a number unless its default is a string; keys ``t`` does not set come from ``base``
        when that is of this class, else the defaults. Values are checked in
        ``__post_init__``, with keys relative to the table."""
        start = base if isinstance(base, cls) else cls()
        if t is None:
            return start
        values = {}
        for f in fields(cls):
            old = getattr(start, f.name)
            if not t.has(f.name):
                values[f.name] = old
            elif isinstance(old, str):
                values[f.name] = t.string(f.name)
            else:
                values[f.name] = t.number(f.name)
        return cls(**values)


def lift(bounds: qpmod.Bounds, layout: Layout, part: str) -> qpmod.Bounds:
    """Bounds on one part of a decision, free elsewhere."""
    lb, ub = ca.SX(layout.size, 1), ca.SX(layout.size, 1)
    lb[:], ub[:] = -ca.inf, ca.inf
    s = layout[part]
    lb[s], ub[s] = bounds.lb, bounds.ub
    return qpmod.Bounds(lb, ub, bounds.name)


def qp_terms(resolver: Resolver, ctx: ResolverContext) -> tuple[Layout, qpmod.QPTerms]:
    """The decision layout and the assembled QP of ``resolver`` at ``ctx``: its contributions,
    then each limit's bounds on the decision's part of the limit's quantity (a limit on a
    quantity the decision does not have, a torque bound in IK, is not one of its terms)."""
    layout = resolver.decision(ctx)
    terms = resolver.contributions(ctx)
    if terms is None:
        raise WorkbenchError(f"{resolver.name!r} has no QP form", "resolver")
    for limit in ctx.limits:
        if limit.quantity in layout.sizes:
            b = limit.bounds(ctx.q, ctx.dq, ctx.dt, ctx.order)
            if b is not None:
                terms = [*terms, lift(b, layout, limit.quantity)]
    return layout, qpmod.assemble(terms, layout.size)


def read_resolver(t, registry: Registry, base: Resolver | None, default: str, name: str | None = None) -> Resolver:
    """The resolver a run's table ``t`` names by ``resolver`` (or ``name``), from its own
    options table; an unknown name is one error listing the registered ones, and another
    resolver's options table is refused."""
    if name is None:
        name = t.string("resolver", base.name if base else default)
    if name not in registry:
        raise t.error("resolver", "one of " + ", ".join(repr(k) for k in registry), name)
    cls = registry[name]
    for other in registry.values():
        if other.table and other.table != cls.table and t.has(other.table):
            raise t.error(other.table, f"no {other.table} options unless resolver = {other.name!r}")
    if not (cls.table and t.has(cls.table)):
        return cls.from_table(None, base)
    options = t.table(cls.table)
    with options.checking():  # the resolver's own keys, relative to its table
        chosen = cls.from_table(options, base)
    options.finish()
    return chosen
