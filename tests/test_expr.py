"""The expression language: precedence, functions, and errors at the right character."""

from __future__ import annotations

import math

import casadi as ca
import pytest

from itascc.spec import expr as ex


@pytest.mark.parametrize("text, value", [
    ("1 + 2 * 3", 7.0), ("(1 + 2) * 3", 9.0), ("-2^2", -4.0), ("2^3^2", 512.0),
    ("2 ** 3", 8.0), ("10 / 4 / 5", 0.5), ("pi / 2", math.pi / 2), ("atan2(1, 1)", math.pi / 4),
    ("sqrt(16) + abs(-3)", 7.0), ("1e-3 * 2", 0.002), ("-(-(3))", 3.0), ("+4", 4.0),
    ("max(1, min(5, 3))", 3.0), ("hypot(3, 4)", 5.0),
])
def test_values(text, value):
    assert float(ex.evaluate(ex.parse(text), {})) == pytest.approx(value, rel=1e-15)


def test_names_dotted_and_in_order():
    node = ex.parse("K * (R - robot1.shoulder_pan_joint) + pi")
    assert [(n.name, n.offset) for n in ex.names(node)] == [
        ("K", 0), ("R", 5), ("robot1.shoulder_pan_joint", 9)]


def test_symbolic():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ex.evaluate(ex.parse("sin(x)^2 + cos(x)^2"), {"x": x})])
    assert float(f(0.7)) == pytest.approx(1.0)


@pytest.mark.parametrize("text, offset, message", [
    ("1 +", 3, "expected a number"), ("2 * (3 + 4", 10, "expected ')'"),
    ("a b", 2, "unexpected 'b'"), ("x $ y", 2, "unexpected character '$'"),
    ("foo(1)", 0, "unknown function 'foo'"), ("atan2(1)", 0, "takes 2 arguments"),
    ("", 0, "empty expression"), ("__import__('os')", 11, "unexpected character"),
])
def test_errors_have_offsets(text, offset, message):
    with pytest.raises(ex.ExprSyntaxError) as e:
        ex.parse(text)
    assert e.value.offset == offset
    assert message in e.value.message


def test_depth_and_length_bounded():
    with pytest.raises(ex.ExprSyntaxError, match="nested deeper"):
        ex.parse("(" * 500 + "1" + ")" * 500)
    with pytest.raises(ex.ExprSyntaxError, match="longer than"):
        ex.parse("1+" * 3000 + "1")
