"""The restricted evaluator: the report's expressions, and everything else refused."""

from __future__ import annotations

import math

import pytest

from workbench.expr import ExpressionError, evaluate


@pytest.mark.parametrize(
    "text, value",
    [
        ("0.8/sqrt(2) + 1/5", 0.8 / math.sqrt(2) + 0.2),
        ("pi/4", math.pi / 4),
        ("3/4*cos(8/10*pi/2) + 1/2", 0.75 * math.cos(0.4 * math.pi) + 0.5),
        ("-3/4*sin(8/10*pi/2) + 1/5", -0.75 * math.sin(0.4 * math.pi) + 0.2),
        ("2**-1", 0.5),
        ("atan2(1, -1)", 3 * math.pi / 4),
        ("exp(log(2.5))", 2.5),
        ("-(e - e)", 0.0),
        ("1e-3", 1e-3),
    ],
)
def test_report_expressions(text, value):
    assert evaluate(text) == pytest.approx(value, rel=1e-15, abs=1e-15)


@pytest.mark.parametrize(
    "text, message",
    [
        ("__import__('os')", "call of one of"),
        ("open('x')", "call of one of"),
        ("x + 1", "constants pi and e"),
        ("(1).real", "numbers, +"),
        ("[1, 2]", "numbers, +"),
        ("1 if 1 else 2", "numbers, +"),
        ("lambda: 1", "numbers, +"),
        ("'a' + 'b'", "numbers only"),
        ("True + 1", "numbers only"),
        ("1 // 2", "numbers, +"),
        ("1 / 0", "division by zero"),
        ("sqrt(-1)", "domains"),
        ("10 ** 10 ** 10", "exponent"),
        ("exp(1000)", "fit in a float"),
        ("10**400", "fit in a float"),
        ("((9**999)**999)**999", "fit in a float"),  # each intermediate is bounded, not the operands
        ("1e308 * 10 - 1e308 * 10", "finite real intermediate"),
        ("(-8) ** (1 / 3)", "finite real"),
        ("1" * 401, "fit in a float"),  # an int literal of 401 digits
        ("sqrt(1, 2)", "1 positional"),
        ("sin(x=1)", "1 positional"),
        ("1 +", "arithmetic expression"),
        ("9" * 600, "at most"),
    ],
)
def test_refused(text, message):
    with pytest.raises(ExpressionError, match=message):
        evaluate(text)
