"""What a user reads: values quoted as TOML, a misspelled key named as such, thinned series."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.problem import Table, _describe, _toml
from workbench.results import thinned
from workbench.stages.base import Series


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (True, "true"),
        (False, "false"),
        ('say "hi"', '"say \\"hi\\""'),
        (math.nan, "nan"),
        (math.inf, "inf"),
        (-math.inf, "-inf"),
        (1.5, "1.5"),
        (3, "3"),
        ([1, "a", False], '[1, "a", false]'),
        ((0.5,), "[0.5]"),
        ({"mass": 4.0, "on": True}, "{ mass = 4.0, on = true }"),
        ({}, "{}"),
        (None, "None"),
    ],
)
def test_values_are_quoted_as_toml_writes_them(value, text):
    assert _toml(value) == text


def test_a_long_value_is_cut_at_60_characters():
    assert _describe("x" * 100) == '"' + "x" * 56 + "..." and len(_describe("x" * 100)) == 60
    assert _describe("x" * 58) == '"' + "x" * 58 + '"'


def test_a_misspelled_key_is_found_here_and_in_tables_read_from_here():
    t = Table({"resolvr": "qp", "K": 1.0, "sub": {"dampng": 0.1, "w_threshold": 0.1}}, "p.toml", "ik")
    t.string("resolver", "inverse")
    t.number("K")
    sub = t.table("sub")
    sub.number("w_threshold")
    sub.number("damping", 0.0)
    err = t.misspelled()
    assert err.key == "ik.resolvr" and "did you mean 'resolver'?" in err.message and err.got == '"resolvr"'
    t.string("resolvr")  # read: no longer a typo; the nested one is next
    err = t.misspelled()
    assert err.key == "ik.sub.dampng" and "did you mean 'damping'?" in err.message
    far = Table({"colour": 1}, "p.toml", "ik")
    far.number("K", 1.0)
    assert far.misspelled() is None  # nothing asked for looks like it


def test_a_series_is_thinned_to_the_output_rate_and_other_tables_are_not():
    t = np.arange(11) * 0.1  # 10 Hz
    s = Series(("t", "x"), np.column_stack([t, t**2]))
    assert thinned(s, 5.0).data[:, 0] == pytest.approx(t[::2])
    assert thinned(s, None) is s and thinned(s, 10.0) is s and thinned(s, 20.0) is s  # not faster than it is
    table = Series(("run", "x"), np.column_stack([t, t]))
    assert thinned(table, 1.0) is table
    short = Series(("t", "x"), np.array([[0.0, 1.0], [0.1, 2.0]]))
    assert thinned(short, 1.0) is short
    three = Series(("t", "x"), np.array([[0.0, 1.0], [0.1, 2.0], [0.2, 3.0]]))
    assert thinned(three, 5.0).data[:, 0] == pytest.approx([0.0, 0.2])


def test_compared_keys_become_flat_words():
    from workbench.problem import changed_keys

    data = {"label": "x", "dls": {"damping": 0.02, "inner": {"on": True}}, "K": [1, 2], "solver": "casadi:daqp"}
    data |= {"on": False, "empty": {}, "law": "second_order"}
    assert changed_keys(data, skip=("label", "law")) == [
        "dls.damping=0.02",
        "dls.inner.on=true",
        "K=[1, 2]",
        "solver=casadi:daqp",
        "on=false",
        "empty={}",
    ]
    assert changed_keys({"a": 1}) == ["a=1"]


@pytest.mark.parametrize(
    ("value", "bounds", "message"),
    [
        (5, {"min": 1, "max": 4}, "an integer >= 1 and <= 4, got 5"),
        (0, {"min": 1, "max": 4}, "an integer >= 1 and <= 4, got 0"),
        (2**31, {}, f"an integer <= {2**31 - 1}, got {2**31}"),
        (True, {"min": 0}, "an integer, got true"),
        (2.0, {"min": 0}, "an integer, got 2.0"),
        ("3", {}, 'an integer, got "3"'),
    ],
)
def test_integers_are_bounded_both_ways(value, bounds, message):
    from workbench.errors import ProblemError

    t = Table({"n": value}, "p.toml", "plan")
    with pytest.raises(ProblemError) as exc:
        t.integer("n", **bounds)
    assert f"plan.n: expected {message}" in str(exc.value)


def test_integers_inside_their_bounds_and_defaults_are_read():
    t = Table({"n": 4, "m": -3}, "p.toml", "plan")
    assert t.integer("n", min=1, max=4) == 4 and t.integer("m") == -3 and t.integer("k", 7, min=1) == 7


def test_a_key_beside_the_one_it_resembles_is_no_typo_of_it():
    t = Table({"dq_max": 1.0, "ddq_max": 2.0, "x": 1}, "p.toml", "plan.limits")
    t.number("dq_max")  # read; ddq_max not yet (the read stopped at an error, say)
    assert t.misspelled() is None
    u = Table({"dq_max": 1.0, "zeta": 1, "ddq_mx": 2.0, "tau_mx": 3}, "p.toml", "plan.limits")
    for name in ("dq_max", "ddq_max", "tau_max"):
        u.number(name, 1.0)
    err = u.misspelled()  # each typo's key is found, the first in the file's order
    assert err.key == "plan.limits.ddq_mx" and "did you mean 'ddq_max'?" in err.message


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (True, "plan.rate: expected a number or an arithmetic string, got true"),
        (math.nan, "plan.rate: expected a number or an arithmetic string, got nan"),
        (math.inf, "plan.rate: expected a number or an arithmetic string, got inf"),
        ([1], "plan.rate: expected a number or an arithmetic string, got [1]"),
        (10**12 + 1, "plan.rate: expected a number of magnitude at most 1e+12, got 1000000000001"),
        (-1.5e12, "plan.rate: expected a number of magnitude at most 1e+12, got -1500000000000.0"),
        ("2e12", 'plan.rate: expected a number of magnitude at most 1e+12, got "2e12"'),
        ("1 +", 'plan.rate: expected an arithmetic expression, got "1 +"'),
    ],
)
def test_numbers_are_refused_with_their_key_and_value(value, message):
    from workbench.errors import ProblemError

    with pytest.raises(ProblemError) as exc:
        Table({"rate": value}, "p.toml", "plan").number("rate")
    assert str(exc.value) == f"p.toml: {message}"


def test_numbers_at_the_bounds_are_read():
    t = Table({"a": 10**12, "b": -1e12, "c": "10**12", "d": 3}, "p.toml", "plan")
    assert [t.number(k) for k in "abcd"] == [1e12, -1e12, 1e12, 3.0]


def test_expressions_at_their_limits():
    from workbench.expr import MAX_LENGTH, ExpressionError, evaluate

    text = "10" + "+0" * ((MAX_LENGTH - 2) // 2)
    assert len(text) == MAX_LENGTH and evaluate(text) == 10.0
    with pytest.raises(ExpressionError, match=f"at most {MAX_LENGTH} characters"):
        evaluate(text + "0")
    assert evaluate("1.001**1000") == pytest.approx(1.001**1000) and evaluate("2**-1000") == 2.0**-1000
    with pytest.raises(ExpressionError, match="exponent of at most 1000"):
        evaluate("1**1000.5")
    with pytest.raises(ExpressionError) as exc:
        evaluate("(-1)**0.5")  # a complex value, even at the top
    assert str(exc.value) == "an expression with finite real intermediate values"
    for text, message in (
        ("1/0", "an expression without division by zero"),
        ("exp(710)", "an expression whose values fit in a float (below 1.8e308 in magnitude)"),
        ("1 + ", "an arithmetic expression"),
        ("f(1)", "a call of one of sqrt, sin, cos, tan, asin, acos, atan, atan2, exp, log"),
        ("[1]", "numbers, + - * / **, parentheses, pi, e and sqrt, sin, cos, tan, asin, acos, atan, atan2, exp, log"),
    ):
        with pytest.raises(ExpressionError) as exc:
            evaluate(text)
        assert str(exc.value) == message
