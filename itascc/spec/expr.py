"""A small, safe expression language for outputs, measurements and motion amounts.

Grammar (no ``eval``; a recursive-descent parser over a tokenizer)::

    expr  := term (('+' | '-') term)*
    term  := unary (('*' | '/') unary)*
    unary := ('-' | '+') unary | power
    power := atom (('^' | '**') unary)?          # right-associative
    atom  := NUMBER | NAME | NAME '(' expr (',' expr)* ')' | '(' expr ')'

Names may be dotted (``robot1.shoulder_pan_joint``). The parse gives an AST whose nodes keep
their character offset, so an unknown name or a bad call is reported at its own column.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

MAX_LENGTH = 4000
MAX_DEPTH = 100

# name -> (arity, builder over casadi/numpy values)
FUNCTIONS: dict[str, tuple[int, Callable[..., Any]]] = {}


def _register() -> None:
    import casadi as ca

    one = {
        "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "asin": ca.asin, "acos": ca.acos,
        "atan": ca.atan, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh, "exp": ca.exp,
        "log": ca.log, "sqrt": ca.sqrt, "abs": ca.fabs,
    }
    for k, f in one.items():
        FUNCTIONS[k] = (1, f)
    FUNCTIONS["atan2"] = (2, ca.atan2)
    FUNCTIONS["min"] = (2, ca.fmin)
    FUNCTIONS["max"] = (2, ca.fmax)
    FUNCTIONS["hypot"] = (2, lambda a, b: ca.sqrt(a * a + b * b))


_register()
BUILTIN_CONSTANTS = {"pi": math.pi}

_TOKEN = re.compile(
    r"\s*(?:"
    r"(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)"
    r"|(?P<op>\*\*|[-+*/^(),])"
    r")"
)


class ExprSyntaxError(Exception):
    """A parse error at character ``offset`` of the expression text."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset


@dataclass(frozen=True)
class Num:
    value: float
    offset: int


@dataclass(frozen=True)
class Name:
    name: str
    offset: int


@dataclass(frozen=True)
class Call:
    fn: str
    args: tuple[Node, ...]
    offset: int


@dataclass(frozen=True)
class Unary:
    op: str
    arg: Node
    offset: int


@dataclass(frozen=True)
class Binary:
    op: str
    lhs: Node
    rhs: Node
    offset: int


Node = Num | Name | Call | Unary | Binary


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out: list[tuple[str, str, int]] = []
    pos = 0
    n = len(text)
    while pos < n:
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            bad = len(text[pos:]) - len(text[pos:].lstrip()) + pos
            raise ExprSyntaxError(f"unexpected character {text[bad]!r}", bad)
        kind = m.lastgroup
        assert kind is not None
        out.append((kind, m.group(kind), m.start(kind)))
        pos = m.end()
    out.append(("end", "", len(text)))
    return out


class _Parser:
    def __init__(self, text: str) -> None:
        self.toks = _tokens(text)
        self.i = 0
        self.depth = 0

    def peek(self) -> tuple[str, str, int]:
        return self.toks[self.i]

    def take(self) -> tuple[str, str, int]:
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, op: str) -> None:
        kind, val, off = self.take()
        if val != op or kind != "op":
            got = "the end" if kind == "end" else repr(val)
            raise ExprSyntaxError(f"expected '{op}', got {got}", off)

    def parse(self) -> Node:
        node = self.expr()
        kind, val, off = self.peek()
        if kind != "end":
            raise ExprSyntaxError(f"unexpected {val!r} after a complete expression", off)
        return node

    def _enter(self, off: int) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ExprSyntaxError(f"expression nested deeper than {MAX_DEPTH} levels", off)

    def expr(self) -> Node:
        node = self.term()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            _, op, off = self.take()
            node = Binary(op, node, self.term(), off)
        return node

    def term(self) -> Node:
        node = self.unary()
        while self.peek()[1] in ("*", "/") and self.peek()[0] == "op":
            _, op, off = self.take()
            node = Binary(op, node, self.unary(), off)
        return node

    def unary(self) -> Node:
        kind, val, off = self.peek()
        if kind == "op" and val in ("-", "+"):
            self.take()
            self._enter(off)
            arg = self.unary()
            self.depth -= 1
            return arg if val == "+" else Unary("-", arg, off)
        return self.power()

    def power(self) -> Node:
        base = self.atom()
        kind, val, off = self.peek()
        if kind == "op" and val in ("^", "**"):
            self.take()
            self._enter(off)
            exp = self.unary()
            self.depth -= 1
            return Binary("^", base, exp, off)
        return base

    def atom(self) -> Node:
        kind, val, off = self.take()
        if kind == "num":
            x = float(val)
            if not math.isfinite(x):
                raise ExprSyntaxError(f"number out of range: {val}", off)
            return Num(x, off)
        if kind == "name":
            if self.peek()[1] == "(" and self.peek()[0] == "op":
                self.take()
                self._enter(off)
                args = [self.expr()]
                while self.peek()[1] == ",":
                    self.take()
                    args.append(self.expr())
                self.expect(")")
                self.depth -= 1
                return Call(val, tuple(args), off)
            return Name(val, off)
        if kind == "op" and val == "(":
            self._enter(off)
            node = self.expr()
            self.expect(")")
            self.depth -= 1
            return node
        got = "the end of the expression" if kind == "end" else repr(val)
        raise ExprSyntaxError(f"expected a number, a name or '(', got {got}", off)


def parse(text: str) -> Node:
    """Parse ``text`` into an AST. Raises ``ExprSyntaxError`` with the character offset."""
    if len(text) > MAX_LENGTH:
        raise ExprSyntaxError(f"expression longer than {MAX_LENGTH} characters", 0)
    if not text.strip():
        raise ExprSyntaxError("empty expression", 0)
    node = _Parser(text).parse()
    for call in walk(node):
        if isinstance(call, Call):
            if call.fn not in FUNCTIONS:
                raise ExprSyntaxError(f"unknown function '{call.fn}' (valid: "
                                      f"{', '.join(sorted(FUNCTIONS))})", call.offset)
            arity = FUNCTIONS[call.fn][0]
            if len(call.args) != arity:
                raise ExprSyntaxError(f"{call.fn}() takes {arity} argument"
                                      f"{'s' if arity > 1 else ''}, got {len(call.args)}",
                                      call.offset)
    return node


def walk(node: Node) -> Iterator[Node]:
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, Call):
            stack.extend(reversed(n.args))
        elif isinstance(n, Unary):
            stack.append(n.arg)
        elif isinstance(n, Binary):
            stack.extend((n.rhs, n.lhs))


def names(node: Node) -> list[Name]:
    """The free names of an expression, in reading order (builtin constants excluded)."""
    return sorted((n for n in walk(node) if isinstance(n, Name)
                   and n.name not in BUILTIN_CONSTANTS), key=lambda n: n.offset)


def evaluate(node: Node, env: Mapping[str, Any]) -> Any:
    """Evaluate over ``env`` (name -> casadi SX or float). Names must have been validated."""
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Name):
        if node.name in env:
            return env[node.name]
        return BUILTIN_CONSTANTS[node.name]
    if isinstance(node, Unary):
        return -evaluate(node.arg, env)
    if isinstance(node, Call):
        return FUNCTIONS[node.fn][1](*(evaluate(a, env) for a in node.args))
    a = evaluate(node.lhs, env)
    b = evaluate(node.rhs, env)
    if node.op == "+":
        return a + b
    if node.op == "-":
        return a - b
    if node.op == "*":
        return a * b
    if node.op == "/":
        return a / b
    return a ** b
