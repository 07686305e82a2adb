"""Restricted arithmetic for problem files.

Problem files may write numbers as strings such as ``"0.8/sqrt(2) + 1/5"`` or
``"pi/4"``. They are parsed with :mod:`ast` and evaluated node by node over a small
whitelist: numbers, ``+ - * / **``, parentheses, the constants ``pi`` and ``e`` and
the functions below. Nothing is ever passed to ``eval`` or ``exec``.
"""

from __future__ import annotations

import ast
import math
import operator

from .errors import WorkbenchError, one_line

MAX_LENGTH = 500
MAX_EXPONENT = 1000.0

CONSTANTS = {"pi": math.pi, "e": math.e}
FUNCTIONS = {
    "sqrt": math.sqrt,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "asin": math.asin,
    "acos": math.acos,
    "atan": math.atan,
    "atan2": math.atan2,
    "exp": math.exp,
    "log": math.log,
}
ARITY = {name: 1 for name in FUNCTIONS} | {"atan2": 2}
BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}


class ExpressionError(WorkbenchError, ValueError):
    """The text is not an allowed expression, or its value is not a finite number."""


def evaluate(text: str) -> float:
    """Value of an arithmetic expression written with the whitelisted names only."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"an expression of at most {MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):  # ValueError: an int of > 4300 digits
        raise ExpressionError("an arithmetic expression") from None
    try:
        value = _eval(tree.body)
        if not isinstance(value, complex):
            value = float(value)  # an int too large for a float overflows here
    except ZeroDivisionError:
        raise ExpressionError("an expression without division by zero") from None
    except OverflowError:
        raise ExpressionError("an expression whose values fit in a float (below 1.8e308 in magnitude)") from None
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ExpressionError):
            raise
        raise ExpressionError(f"an expression inside the functions' domains ({one_line(exc, '; ')})") from None
    if isinstance(value, complex) or not math.isfinite(value):
        raise ExpressionError("an expression with a finite real value")
    return float(value)


def _eval(node: ast.AST) -> float:
    """Every value a float, every intermediate finite: ``((9**999)**999)**999`` overflows at
    its first power instead of building an integer of billions of digits."""
    value = _node(node)
    if isinstance(value, complex) or not math.isfinite(value):
        raise ExpressionError("an expression with finite real intermediate values")
    return value


def _node(node: ast.AST) -> float:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"numbers only, not {node.value!r}")
        return float(node.value)  # an integer too large for a float overflows here
    if isinstance(node, ast.Name):
        if node.id not in CONSTANTS:
            raise ExpressionError(f"only the constants pi and e, not {node.id!r}")
        return CONSTANTS[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in BINARY:
        left, right = _eval(node.left), _eval(node.right)
        if isinstance(node.op, ast.Pow) and abs(right) > MAX_EXPONENT:
            raise ExpressionError(f"an exponent of at most {MAX_EXPONENT:g} in magnitude")
        return BINARY[type(node.op)](left, right)
    if isinstance(node, ast.UnaryOp) and type(node.op) in UNARY:
        return UNARY[type(node.op)](_eval(node.operand))
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            allowed = ", ".join(FUNCTIONS)
            raise ExpressionError(f"a call of one of {allowed}")
        name = node.func.id
        if node.keywords or len(node.args) != ARITY[name]:
            raise ExpressionError(f"{name} with {ARITY[name]} positional argument(s)")
        return FUNCTIONS[name](*(_eval(arg) for arg in node.args))
    raise ExpressionError(f"numbers, + - * / **, parentheses, pi, e and {', '.join(FUNCTIONS)}")
