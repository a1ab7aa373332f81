"""The bump-expression language: tokenise, parse to a tree, differentiate symbolically, evaluate over arrays.

A bump expression is a formula ``d(u, v)`` in texture coordinates, for example
``0.02*sin(16*pi*u)*sin(8*pi*v)``. The language is small and safe: user text is never given to ``eval``
or ``exec``; the project's own recursive-descent parser builds a tree of :class:`Node` and only the
whitelisted operations below can run.

Grammar (precedence from low to high; ``^`` and ``**`` are the same operator, right-associative, and bind
tighter than unary minus, so ``-u^2 = -(u^2)`` and ``2^-u`` is allowed)::

    expr    := term   (("+" | "-") term)*
    term    := unary  (("*" | "/") unary)*
    unary   := ("-" | "+") unary | power
    power   := primary (("^" | "**") unary)?
    primary := NUMBER | NAME | NAME "(" expr ("," expr)* ")" | "(" expr ")"
    NUMBER  := digits ["." digits] [("e"|"E") ["+"|"-"] digits]  |  "." digits [exponent]

Names: ``u``, ``v`` (texture coordinates in [0, 1]), constants ``pi``, ``tau`` (2 pi), ``e``. Functions
(:data:`FUNCTIONS`; GLSL/HLSL spellings): ``sin cos tan asin acos atan atan2 sinh cosh tanh exp exp2 log
log2 log10 sqrt inversesqrt abs sign floor ceil fract round trunc mod min max pow clamp saturate mix lerp
step smoothstep hypot radians degrees``. ``atan(y, x)`` with two arguments is ``atan2``, as in GLSL;
``step(edge, x)`` is 1 where ``x >= edge``; ``smoothstep(e0, e1, x)`` is GLSL's Hermite step;
``round(x) = floor(x + 0.5)``; ``mod(x, y) = x - y floor(x / y)``.

Derivatives ``d_u`` and ``d_v`` are exact to rounding: :func:`differentiate` differentiates the tree
symbolically (with constant folding and the ``0``/``1`` identities), never by finite differences. Functions
that are piecewise constant (``floor``, ``step``, ``sign``, ...) have derivative 0 away from their jumps;
``abs``, ``min``, ``max``, ``clamp`` take the derivative of the branch they select (at a tie: ``sign(0) = 0``
for ``abs``, the first argument for ``min``/``max``).

Limits, so that no input can hang or exhaust the parser: at most :data:`MAX_LENGTH` characters,
:data:`MAX_DEPTH` levels of nesting, a tree at most :data:`MAX_TREE_DEPTH` deep,
:data:`MAX_NODES` nodes, and constant exponents with
``|c| <= MAX_EXPONENT``. Constant sub-expressions are folded at parse time; one that is not finite
(``1/0``, ``exp(1000)``, ``log(-1)``) is an error at its column.

Errors are :class:`ExpressionError` (an :class:`~bakekit.errors.OptionError`, exit 2) carrying the 1-based
column, e.g. ``--bump: column 7: unknown name 'x'``. An expression that evaluates to NaN or infinity at
some (u, v) raises :class:`ExpressionDomainError` naming the sub-expression's column and the (u, v).

Evaluation (:meth:`BumpExpression.evaluate`) broadcasts: pass ``u`` as ``(1, W)`` and ``v`` as ``(H, 1)``
and sub-expressions of one variable are computed once per column or row. It works in any numpy float dtype
(``float64``, ``longdouble``) and, for an independent derivative check, in complex arithmetic
(:func:`complex_step_derivatives`).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import OptionError

MAX_LENGTH = 1000
"""Longest accepted expression, in characters."""
MAX_DEPTH = 64
"""Deepest accepted nesting of parentheses, calls, unary signs and powers."""
MAX_TREE_DEPTH = 128
"""Deepest accepted tree (operator chains such as ``u + u + ... + u`` count one level per operator)."""
MAX_NODES = 2000
"""Most nodes in the parsed tree."""
MAX_EXPONENT = 1024.0
"""Largest ``|c|`` for a constant exponent ``x ^ c``."""

VARIABLES = ("u", "v")
PI_TEXT = "3.14159265358979323846264338327950288"
E_TEXT = "2.71828182845904523536028747135266250"
CONSTANTS: dict[str, str] = {"pi": PI_TEXT, "e": E_TEXT, "tau": "6.28318530717958647692528676655900577"}
LN2_TEXT = "0.693147180559945309417232121458176568"
LN10_TEXT = "2.30258509299404568401799145468436421"


class ExpressionError(OptionError):
    """A bump expression that does not parse, with the 1-based ``column`` it points at."""

    def __init__(self, message: str, column: int, option: str | None = "bump"):
        self.column = column
        self.detail = message
        super().__init__(f"column {column}: {message}", option)


class ExpressionDomainError(OptionError):
    """A bump expression that is NaN or infinite somewhere in [0, 1]^2 (``log(0)``, ``sqrt(-1)``)."""

    def __init__(self, message: str, column: int | None, u: float, v: float, option: str | None = "bump"):
        self.column, self.u, self.v = column, u, v
        where = f"column {column}: " if column else ""
        super().__init__(f"{where}{message} at (u, v) = ({u:.6g}, {v:.6g})", option)


# ---------------------------------------------------------------------------------------------------
# The tree
# ---------------------------------------------------------------------------------------------------
class Node:
    """One node of an expression tree.

    ``op``: ``"num"``, ``"var"``, ``"neg"``, ``"add"``, ``"sub"``, ``"mul"``, ``"div"``, ``"pow"`` or a
    function name from :data:`FUNCTIONS`. ``args``: child nodes. ``value``: the float of a ``"num"``
    (``text`` keeps its decimal spelling, for higher-precision evaluation) or the name of a ``"var"``.
    ``column``: where in the source it came from (1-based; not part of equality). Nodes are immutable
    and compare structurally, so equal sub-trees share one evaluation.
    """

    __slots__ = ("op", "args", "value", "text", "column", "depth", "size", "_hash")

    def __init__(self, op: str, args: tuple[Node, ...] = (), value=None, text: str | None = None,
                 column: int = 0):
        self.op = op
        self.args = args
        self.value = value
        self.text = text
        self.column = column
        self.depth = 1 + max((a.depth for a in args), default=0)
        self.size = 1 + sum(a.size for a in args)
        self._hash = hash((op, value, tuple(a._hash for a in args)))

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        if self is other:
            return True
        if not isinstance(other, Node) or self._hash != other._hash:
            return False
        return self.op == other.op and self.value == other.value and self.args == other.args

    @property
    def is_const(self) -> bool:
        return self.op == "num"

    def __repr__(self) -> str:
        return f"Node({to_text(self)!r})"


def to_text(node: Node) -> str:
    """The node as expression text (fully parenthesised where needed); parses back to an equal tree."""
    op, a = node.op, node.args
    if op == "num":
        return node.text if node.text is not None else repr(float(node.value))
    if op == "var":
        return node.value
    if op == "neg":
        return f"(-{to_text(a[0])})"
    infix = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "^"}
    if op in infix:
        return f"({to_text(a[0])} {infix[op]} {to_text(a[1])})"
    return f"{op}({', '.join(to_text(x) for x in a)})"


def _num(value: float, column: int = 0) -> Node:
    value = float(value)
    return Node("num", (), value, repr(value), column)


ZERO, ONE = _num(0.0), _num(1.0)


# ---------------------------------------------------------------------------------------------------
# Functions: name -> arity, value on real arrays, value for complex-step evaluation
# ---------------------------------------------------------------------------------------------------
def _re(z):
    return np.real(z)


def _step(edge, x):
    return (x >= edge).astype(np.result_type(x, edge, np.float64))


def _minimum(a, b):
    return np.where(a <= b, a, b)


def _maximum(a, b):
    return np.where(a >= b, a, b)


def _smoothstep(e0, e1, x):
    t = np.minimum(np.maximum((x - e0) / (e1 - e0), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


def _c_minimum(a, b):
    return np.where(_re(a) <= _re(b), a, b)


def _c_maximum(a, b):
    return np.where(_re(a) >= _re(b), a, b)


def _c_floor(x):
    return np.floor(_re(x)).astype(np.result_type(x))


def _c_smoothstep(e0, e1, x):
    t = (x - e0) / (e1 - e0)
    t = _c_minimum(_c_maximum(t, 0.0 * t), 0.0 * t + 1.0)
    return t * t * (3.0 - 2.0 * t)


def _c_atan2(y, x):
    # value from the real parts; imaginary part carries the derivative of atan(y / x), which equals atan2's
    real = np.arctan2(_re(y), _re(x))
    return real + 1j * np.imag(np.arctan(y / x))


@dataclass(frozen=True)
class Function:
    name: str
    arity: tuple[int, ...]
    real: Callable
    complex: Callable


def _f(name, arity, real, cplx=None):
    return Function(name, arity, real, cplx if cplx is not None else real)


FUNCTIONS: dict[str, Function] = {f.name: f for f in (
    _f("sin", (1,), np.sin), _f("cos", (1,), np.cos), _f("tan", (1,), np.tan),
    _f("asin", (1,), np.arcsin), _f("acos", (1,), np.arccos),
    _f("atan", (1, 2), lambda y, x=None: np.arctan(y) if x is None else np.arctan2(y, x),
       lambda y, x=None: np.arctan(y) if x is None else _c_atan2(y, x)),
    _f("atan2", (2,), np.arctan2, _c_atan2),
    _f("sinh", (1,), np.sinh), _f("cosh", (1,), np.cosh), _f("tanh", (1,), np.tanh),
    _f("exp", (1,), np.exp), _f("exp2", (1,), np.exp2),
    _f("log", (1,), np.log), _f("log2", (1,), np.log2), _f("log10", (1,), np.log10),
    _f("sqrt", (1,), np.sqrt), _f("inversesqrt", (1,), lambda x: 1.0 / np.sqrt(x)),
    _f("abs", (1,), np.abs, lambda x: np.where(_re(x) < 0, -x, x)),
    _f("sign", (1,), np.sign, lambda x: np.sign(_re(x)).astype(np.result_type(x))),
    _f("floor", (1,), np.floor, _c_floor),
    _f("ceil", (1,), np.ceil, lambda x: np.ceil(_re(x)).astype(np.result_type(x))),
    _f("fract", (1,), lambda x: x - np.floor(x), lambda x: x - _c_floor(x)),
    _f("round", (1,), lambda x: np.floor(x + 0.5), lambda x: _c_floor(x + 0.5)),
    _f("trunc", (1,), np.trunc, lambda x: np.trunc(_re(x)).astype(np.result_type(x))),
    _f("mod", (2,), lambda x, y: x - y * np.floor(x / y), lambda x, y: x - y * _c_floor(x / y)),
    _f("min", (2,), _minimum, _c_minimum), _f("max", (2,), _maximum, _c_maximum),
    _f("pow", (2,), np.power),
    _f("clamp", (3,), lambda x, lo, hi: _minimum(_maximum(x, lo), hi),
       lambda x, lo, hi: _c_minimum(_c_maximum(x, lo), hi)),
    _f("saturate", (1,), lambda x: np.minimum(np.maximum(x, 0.0), 1.0),
       lambda x: _c_minimum(_c_maximum(x, 0.0 * x), 0.0 * x + 1.0)),
    _f("mix", (3,), lambda a, b, t: a + (b - a) * t), _f("lerp", (3,), lambda a, b, t: a + (b - a) * t),
    _f("step", (2,), _step, lambda e, x: (_re(x) >= _re(e)).astype(np.result_type(x))),
    _f("smoothstep", (3,), _smoothstep, _c_smoothstep),
    _f("hypot", (2,), np.hypot, lambda a, b: np.sqrt(a * a + b * b)),
    _f("radians", (1,), lambda x: x * (np.pi / 180.0)), _f("degrees", (1,), lambda x: x * (180.0 / np.pi)),
)}

_BINARY = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide, "pow": np.power}


# ---------------------------------------------------------------------------------------------------
# Building nodes, with constant folding and the 0 / 1 identities
# ---------------------------------------------------------------------------------------------------
def _fold(op: str, args: tuple[Node, ...], column: int) -> Node:
    """``op(args)`` with all-constant arguments folded to a number (float64)."""
    # folded in long double, so a higher-precision evaluation keeps the digits; the float64 value is its
    # rounding
    values = [np.longdouble(a.text if a.text is not None else a.value) for a in args]
    with np.errstate(all="ignore"):
        if op == "neg":
            result = -values[0]
        elif op in _BINARY:
            result = _BINARY[op](*values)
        else:
            result = FUNCTIONS[op].real(*values)
    result = np.longdouble(result)
    if not np.isfinite(result) or not math.isfinite(float(result)):
        raise ExpressionError(f"constant {to_text(Node(op, args))} is not finite", column)
    as_double = float(result)
    text = repr(as_double) if np.longdouble(as_double) == result else np.format_float_scientific(result, unique=True)
    return Node("num", (), as_double, text, column)


def make(op: str, *args: Node, column: int = 0) -> Node:
    """A node for ``op(args)``, simplified: constants folded, ``x+0``, ``x*1``, ``x*0``, ``x^1``, ``--x``."""
    if args and all(a.is_const for a in args):
        return _fold(op, args, column)
    if op == "neg":
        (a,) = args
        if a.op == "neg":
            return a.args[0]
        return Node("neg", args, column=column)
    if op in ("add", "sub", "mul", "div", "pow"):
        a, b = args
        if op == "add":
            if a == ZERO:
                return b
            if b == ZERO:
                return a
        elif op == "sub":
            if b == ZERO:
                return a
            if a == ZERO:
                return make("neg", b, column=column)
        elif op == "mul":
            if a == ZERO or b == ZERO:
                return _num(0.0, column)
            if a == ONE:
                return b
            if b == ONE:
                return a
        elif op == "div":
            if b == ONE:
                return a
            if a == ZERO and b.is_const:
                return _num(0.0, column)
        elif op == "pow":
            if b == ONE:
                return a
            if b == ZERO:
                return _num(1.0, column)
    return Node(op, tuple(args), column=column)


# ---------------------------------------------------------------------------------------------------
# Tokeniser
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Token:
    kind: str  # "num", "name", "op", "end"
    text: str
    column: int  # 1-based


_OPERATORS = ("**", "+", "-", "*", "/", "^", "(", ")", ",")


def tokenize(text: str, option: str | None = "bump") -> list[Token]:
    """Split ``text`` into tokens; anything outside the language is an :class:`ExpressionError` at its column."""
    tokens: list[Token] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in " \t":
            i += 1
            continue
        col = i + 1
        if c.isascii() and (c.isdigit() or (c == "." and i + 1 < n and text[i + 1].isascii() and text[i + 1].isdigit())):
            j = i
            while j < n and text[j].isascii() and text[j].isdigit():
                j += 1
            if j < n and text[j] == ".":
                j += 1
                while j < n and text[j].isascii() and text[j].isdigit():
                    j += 1
            if j < n and text[j] in "eE":
                k = j + 1
                if k < n and text[k] in "+-":
                    k += 1
                if k < n and text[k].isascii() and text[k].isdigit():
                    while k < n and text[k].isascii() and text[k].isdigit():
                        k += 1
                    j = k
                else:
                    raise ExpressionError(f"malformed number {text[i:k]!r}: exponent has no digits", col, option)
            if j < n and (text[j].isalpha() or text[j] == "_" or text[j] == "."):
                raise ExpressionError(f"malformed number {text[i:j + 1]!r}", col, option)
            tokens.append(Token("num", text[i:j], col))
            i = j
            continue
        if c.isascii() and (c.isalpha() or c == "_"):
            j = i
            while j < n and text[j].isascii() and (text[j].isalnum() or text[j] == "_"):
                j += 1
            tokens.append(Token("name", text[i:j], col))
            i = j
            continue
        two = text[i:i + 2]
        if two == "**":
            tokens.append(Token("op", "**", col))
            i += 2
            continue
        if c in "+-*/^(),":
            tokens.append(Token("op", c, col))
            i += 1
            continue
        if c in "'\"":
            raise ExpressionError("strings are not allowed", col, option)
        if c == ".":
            raise ExpressionError("attribute access is not allowed ('.' outside a number)", col, option)
        if c in "[]{}":
            raise ExpressionError(f"unexpected {c!r}: use parentheses ( ) for grouping", col, option)
        if c == "%":
            raise ExpressionError("unexpected '%': use mod(x, y)", col, option)
        shown = repr(c) if c.isprintable() else f"U+{ord(c):04X}"
        raise ExpressionError(f"unexpected character {shown}", col, option)
    tokens.append(Token("end", "", n + 1))
    return tokens


# ---------------------------------------------------------------------------------------------------
# Parser
# ---------------------------------------------------------------------------------------------------
class _Parser:
    def __init__(self, text: str, option: str | None):
        self.option = option
        self.tokens = tokenize(text, option)
        self.i = 0
        self.nesting = 0

    # -- helpers -----------------------------------------------------------------------------------
    @property
    def tok(self) -> Token:
        return self.tokens[self.i]

    def error(self, message: str, column: int | None = None):
        raise ExpressionError(message, column if column is not None else self.tok.column, self.option)

    def take(self) -> Token:
        t = self.tokens[self.i]
        self.i += 1
        return t

    def at(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    def expect(self, op: str, what: str) -> Token:
        if not self.at(op):
            found = "the end of the expression" if self.tok.kind == "end" else repr(self.tok.text)
            self.error(f"expected {what}, found {found}")
        return self.take()

    def node(self, op: str, *args: Node, column: int) -> Node:
        n = make(op, *args, column=column)
        if n.depth > MAX_TREE_DEPTH:
            self.error(f"expression is more than {MAX_TREE_DEPTH} operations deep", column)
        if n.size > MAX_NODES:
            self.error(f"expression has more than {MAX_NODES} operations", column)
        return n

    def enter(self, column: int) -> None:
        self.nesting += 1
        if self.nesting > MAX_DEPTH:
            self.error(f"expression nests more than {MAX_DEPTH} levels deep", column)

    def leave(self) -> None:
        self.nesting -= 1

    # -- grammar -----------------------------------------------------------------------------------
    def parse(self) -> Node:
        if self.tok.kind == "end":
            self.error("empty expression", 1)
        tree = self.expr()
        if self.tok.kind != "end":
            t = self.tok
            if t.kind == "op" and t.text == ")":
                self.error("unbalanced ')'")
            if t.kind == "op" and t.text == ",":
                self.error("unexpected ',' outside a function call")
            self.error(f"unexpected {t.text!r}: expected an operator or the end of the expression")
        return tree

    def expr(self) -> Node:
        left = self.term()
        while self.at("+", "-"):
            t = self.take()
            right = self.term()
            left = self.node("add" if t.text == "+" else "sub", left, right, column=t.column)
        return left

    def term(self) -> Node:
        left = self.unary()
        while self.at("*", "/"):
            t = self.take()
            right = self.unary()
            left = self.node("mul" if t.text == "*" else "div", left, right, column=t.column)
        return left

    def unary(self) -> Node:
        if self.at("-", "+"):
            t = self.take()
            self.enter(t.column)
            operand = self.unary()
            self.leave()
            return operand if t.text == "+" else self.node("neg", operand, column=t.column)
        return self.power()

    def power(self) -> Node:
        base = self.primary()
        if self.at("^", "**"):
            t = self.take()
            self.enter(t.column)
            exponent_column = self.tok.column
            exponent = self.unary()
            self.leave()
            self.check_exponent(exponent, exponent_column)
            return self.node("pow", base, exponent, column=t.column)
        return base

    def check_exponent(self, exponent: Node, column: int) -> None:
        if exponent.is_const and abs(exponent.value) > MAX_EXPONENT:
            self.error(f"constant exponent {exponent.value:g} is out of range (|exponent| <= {MAX_EXPONENT:g})",
                       column)

    def primary(self) -> Node:
        t = self.tok
        if t.kind == "num":
            self.take()
            value = float(t.text)
            if not math.isfinite(value):
                self.error(f"number {t.text} is too large", t.column)
            return Node("num", (), value, t.text, t.column)
        if t.kind == "name":
            self.take()
            name = t.text
            if self.at("("):
                return self.call(name, t.column)
            if name in VARIABLES:
                return Node("var", (), name, column=t.column)
            if name in CONSTANTS:
                return Node("num", (), float(CONSTANTS[name]), CONSTANTS[name], t.column)
            if name in FUNCTIONS:
                self.error(f"{name!r} is a function: call it as {name}(...)", t.column)
            self.error(f"unknown name {name!r}; the names are u, v, pi, tau and e", t.column)
        if self.at("("):
            open_ = self.take()
            self.enter(open_.column)
            if self.at(")"):
                self.error("empty parentheses")
            inner = self.expr()
            if self.tok.kind == "end":
                self.error(f"unbalanced '(' at column {open_.column}: missing ')'")
            self.expect(")", "')'")
            self.leave()
            return inner
        if t.kind == "end":
            self.error("the expression ends where an operand was expected")
        if self.at(","):
            self.error("unexpected ',' outside a function call")
        if self.at(")"):
            self.error("unexpected ')': an operand was expected")
        self.error(f"unexpected {t.text!r}: an operand was expected")

    def call(self, name: str, column: int) -> Node:
        if name not in FUNCTIONS:
            if name in VARIABLES or name in CONSTANTS:
                self.error(f"{name!r} is not a function", column)
            self.error(f"unknown function {name!r}; functions are {', '.join(FUNCTIONS)}", column)
        fn = FUNCTIONS[name]
        self.expect("(", "'('")
        self.enter(column)
        args: list[Node] = []
        if self.at(")"):
            self.error(f"{name}() takes {_arity_text(fn.arity)}, got none", column)
        while True:
            if self.tok.kind == "end":
                self.error(f"unbalanced '(' after {name}: missing ')'")
            arg_column = self.tok.column
            args.append(self.expr())
            if name == "pow" and len(args) == 2:
                self.check_exponent(args[1], arg_column)
            if self.at(","):
                self.take()
                continue
            if self.tok.kind == "end":
                self.error(f"unbalanced '(' after {name}: missing ')'")
            self.expect(")", "',' or ')'")
            break
        self.leave()
        if len(args) not in fn.arity:
            self.error(f"{name}() takes {_arity_text(fn.arity)}, got {len(args)}", column)
        if name == "atan" and len(args) == 2:
            name = "atan2"
        if name == "lerp":
            name = "mix"
        return self.node(name, *args, column=column)


def _arity_text(arity: tuple[int, ...]) -> str:
    words = {1: "one argument", 2: "two arguments", 3: "three arguments"}
    return " or ".join(words[a] for a in arity)


# ---------------------------------------------------------------------------------------------------
# Symbolic differentiation
# ---------------------------------------------------------------------------------------------------
def differentiate(node: Node, var: str, _memo: dict | None = None) -> Node:
    """The exact partial derivative of ``node`` with respect to ``var`` (``"u"`` or ``"v"``), as a tree.

    Derivative nodes carry the column of the node they came from, so a non-finite derivative is reported
    where the user wrote the function (``sqrt(u - 0.5)`` at u = 0.5).
    """
    memo = {} if _memo is None else _memo
    key = (node, var)
    if key in memo:
        return memo[key]
    result = _derivative(node, var, memo)
    memo[key] = result
    return result


def _derivative(node: Node, var: str, memo: dict) -> Node:
    op, a, col = node.op, node.args, node.column

    def d(x: Node) -> Node:
        return differentiate(x, var, memo)

    def m(o: str, *xs: Node) -> Node:
        return make(o, *xs, column=col)

    def c(x: float | str) -> Node:
        return Node("num", (), float(x), str(x), col) if isinstance(x, str) else _num(x, col)

    if op == "num":
        return ZERO
    if op == "var":
        return ONE if node.value == var else ZERO
    da = [d(x) for x in a]
    if all(x == ZERO for x in da):
        return ZERO
    if op == "neg":
        return m("neg", da[0])
    if op == "add":
        return m("add", da[0], da[1])
    if op == "sub":
        return m("sub", da[0], da[1])
    if op == "mul":
        return m("add", m("mul", da[0], a[1]), m("mul", a[0], da[1]))
    if op == "div":
        # (a/b)' = a'/b - a b' / b^2
        return m("sub", m("div", da[0], a[1]), m("div", m("mul", a[0], da[1]), m("mul", a[1], a[1])))
    if op in ("pow",):
        base, expo = a
        if da[1] == ZERO:
            # x^c: c x^(c-1) x'
            return m("mul", m("mul", expo, m("pow", base, m("sub", expo, ONE))), da[0])
        # x^y (x^y)' = x^y (y' ln x + y x' / x)
        return m("mul", node, m("add", m("mul", da[1], m("log", base)), m("div", m("mul", expo, da[0]), base)))
    x = a[0]
    dx = da[0]
    if op == "sin":
        return m("mul", m("cos", x), dx)
    if op == "cos":
        return m("neg", m("mul", m("sin", x), dx))
    if op == "tan":
        return m("div", dx, m("mul", m("cos", x), m("cos", x)))
    if op == "asin":
        return m("div", dx, m("sqrt", m("sub", ONE, m("mul", x, x))))
    if op == "acos":
        return m("neg", m("div", dx, m("sqrt", m("sub", ONE, m("mul", x, x)))))
    if op == "atan":
        return m("div", dx, m("add", ONE, m("mul", x, x)))
    if op == "atan2":
        y, xx = a
        dy, dxx = da
        return m("div", m("sub", m("mul", xx, dy), m("mul", y, dxx)), m("add", m("mul", xx, xx), m("mul", y, y)))
    if op == "sinh":
        return m("mul", m("cosh", x), dx)
    if op == "cosh":
        return m("mul", m("sinh", x), dx)
    if op == "tanh":
        return m("mul", m("sub", ONE, m("mul", node, node)), dx)
    if op == "exp":
        return m("mul", node, dx)
    if op == "exp2":
        return m("mul", m("mul", node, c(LN2_TEXT)), dx)
    if op == "log":
        return m("div", dx, x)
    if op == "log2":
        return m("div", dx, m("mul", x, c(LN2_TEXT)))
    if op == "log10":
        return m("div", dx, m("mul", x, c(LN10_TEXT)))
    if op == "sqrt":
        return m("div", dx, m("mul", c(2.0), node))
    if op == "inversesqrt":
        return m("neg", m("div", m("mul", m("mul", c(0.5), node), dx), x))
    if op == "abs":
        return m("mul", m("sign", x), dx)
    if op in ("sign", "floor", "ceil", "round", "trunc", "step"):
        return ZERO
    if op == "fract":
        return dx
    if op == "mod":
        y = a[1]
        return m("sub", dx, m("mul", da[1], m("floor", m("div", x, y))))
    if op == "min":
        pick = m("step", a[0], a[1])  # 1 where a0 <= a1: min is a0
        return m("add", m("mul", da[0], pick), m("mul", da[1], m("sub", ONE, pick)))
    if op == "max":
        pick = m("step", a[1], a[0])  # 1 where a0 >= a1: max is a0
        return m("add", m("mul", da[0], pick), m("mul", da[1], m("sub", ONE, pick)))
    if op == "clamp":
        return d(m("min", m("max", a[0], a[1]), a[2]))
    if op == "saturate":
        return d(m("min", m("max", x, ZERO), ONE))
    if op == "mix":
        return d(m("add", a[0], m("mul", m("sub", a[1], a[0]), a[2])))
    if op == "smoothstep":
        e0, e1, xx = a
        t = m("clamp", m("div", m("sub", xx, e0), m("sub", e1, e0)), ZERO, ONE)
        return d(m("mul", m("mul", t, t), m("sub", c(3.0), m("mul", c(2.0), t))))
    if op == "hypot":
        return m("div", m("add", m("mul", a[0], da[0]), m("mul", a[1], da[1])), node)
    if op == "radians":
        return m("mul", dx, c(math.pi / 180.0))
    if op == "degrees":
        return m("mul", dx, c(180.0 / math.pi))
    raise AssertionError(f"no derivative rule for {op}")  # every FUNCTIONS entry has a rule above


# ---------------------------------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------------------------------
def _schedule(roots: tuple[Node, ...]) -> tuple[list[Node], dict[Node, int]]:
    """Unique nodes of ``roots`` in dependency order, and for each the index of its last use."""
    order: list[Node] = []
    seen: set[Node] = set()
    stack: list[tuple[Node, bool]] = [(r, False) for r in reversed(roots)]
    while stack:
        node, expanded = stack.pop()
        if expanded:
            if node not in seen:
                seen.add(node)
                order.append(node)
            continue
        if node in seen:
            continue
        stack.append((node, True))
        for child in reversed(node.args):
            if child not in seen:
                stack.append((child, False))
    last_use: dict[Node, int] = {}
    for i, node in enumerate(order):
        for child in node.args:
            last_use[child] = i
    for r in roots:
        last_use[r] = len(order)
    return order, last_use


def _constant(node: Node, dtype) -> np.ndarray:
    if np.issubdtype(dtype, np.complexfloating):
        real = np.finfo(dtype).dtype.type
        return np.asarray(real(node.text if node.text is not None else node.value), dtype=dtype)
    return np.asarray(dtype.type(node.text if node.text is not None else node.value), dtype=dtype)


def evaluate_nodes(roots: tuple[Node, ...], u, v, complex_step: bool = False,
                   keep: bool = False) -> tuple[list[np.ndarray], dict[Node, np.ndarray]]:
    """Evaluate several trees at once over broadcastable ``u``, ``v``, sharing equal sub-trees.

    ``u``, ``v``: arrays (any float or, with ``complex_step``, complex dtype) that broadcast together;
    the result of each root has the broadcast shape of the variables it uses. Intermediate results are
    freed after their last use unless ``keep`` (then every node's value is returned in the dict, for
    locating a NaN). Floating-point warnings are silenced: callers check finiteness.
    """
    u = np.asarray(u)
    v = np.asarray(v)
    dtype = np.result_type(u, v, np.float64) if not complex_step else np.result_type(u, v, np.complex128)
    u = u.astype(dtype, copy=False)
    v = v.astype(dtype, copy=False)
    order, last_use = _schedule(roots)
    values: dict[Node, np.ndarray] = {}
    kept: dict[Node, np.ndarray] = {}
    table = "complex" if complex_step else "real"
    with np.errstate(all="ignore"):
        for i, node in enumerate(order):
            op = node.op
            if op == "num":
                out = _constant(node, dtype)
            elif op == "var":
                out = u if node.value == "u" else v
            else:
                args = [values[a] for a in node.args]
                if op == "neg":
                    out = np.negative(args[0])
                elif op in _BINARY:
                    out = _BINARY[op](*args)
                else:
                    out = getattr(FUNCTIONS[op], table)(*args)
                out = np.asarray(out, dtype=dtype)
            values[node] = out
            if keep:
                kept[node] = out
            for a in node.args:
                if last_use.get(a, -1) == i:
                    values.pop(a, None)
    return [values[r] for r in roots], kept


@dataclass
class BumpExpression:
    """A parsed bump expression ``d(u, v)`` with its exact partial derivatives.

    ``tree``, ``d_u``, ``d_v``: :class:`Node` trees. ``text``: the source. ``option``: the option named in
    errors. ``depends_on``: the subset of ``{"u", "v"}`` the expression uses.
    """

    text: str
    tree: Node
    d_u: Node
    d_v: Node
    option: str | None = "bump"

    @property
    def depends_on(self) -> frozenset[str]:
        names: set[str] = set()
        stack = [self.tree]
        while stack:
            n = stack.pop()
            if n.op == "var":
                names.add(n.value)
            stack.extend(n.args)
        return frozenset(names)

    def evaluate(self, u, v, check: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d, d_u, d_v)`` over broadcastable ``u``, ``v``, each broadcast to their common shape.

        With ``check`` a NaN or infinity anywhere raises :class:`ExpressionDomainError` naming the
        sub-expression (its column) and the first (u, v) where it happened (in row-major order).
        """
        u = np.asarray(u)
        v = np.asarray(v)
        shape = np.broadcast_shapes(u.shape, v.shape)
        (d, du, dv), _ = evaluate_nodes((self.tree, self.d_u, self.d_v), u, v)
        d, du, dv = (np.broadcast_to(x, shape) for x in (d, du, dv))
        if check:
            for arr, what in ((d, None), (du, "d_u"), (dv, "d_v")):
                if not np.isfinite(arr).all():
                    self._raise_domain_error(u, v, shape, what)
        return d, du, dv

    def value(self, u, v) -> np.ndarray:
        """``d(u, v)`` alone, unchecked, broadcast to the common shape."""
        u, v = np.asarray(u), np.asarray(v)
        (d,), _ = evaluate_nodes((self.tree,), u, v)
        return np.broadcast_to(d, np.broadcast_shapes(u.shape, v.shape))

    def _raise_domain_error(self, u, v, shape, what) -> None:
        root = {None: self.tree, "d_u": self.d_u, "d_v": self.d_v}[what]
        (result,), values = evaluate_nodes((root,), u, v, keep=True)
        result = np.broadcast_to(result, shape)
        bad = ~np.isfinite(result)
        flat = int(np.flatnonzero(bad.ravel())[0])
        index = np.unravel_index(flat, shape)
        uu = float(np.broadcast_to(u, shape)[index].real)
        vv = float(np.broadcast_to(v, shape)[index].real)
        # the innermost node that is non-finite at that point while all its children are finite there
        culprit = root
        for node, arr in values.items():  # dependency order: children before parents
            val = np.broadcast_to(arr, shape)[index]
            if np.isfinite(val):
                continue
            children_ok = all(np.isfinite(np.broadcast_to(values[c], shape)[index]) for c in node.args)
            if children_ok and node.op != "num":
                culprit = node
                break
        label = to_text(culprit)
        if len(label) > 60:
            label = label[:57] + "..."
        kind = "is NaN" if np.isnan(np.broadcast_to(values[culprit], shape)[index]) else "is infinite"
        prefix = "the derivative " + what + ": " if what else ""
        raise ExpressionDomainError(f"{prefix}{label} {kind}", culprit.column or None, uu, vv, self.option)


def parse(text: str, option: str | None = "bump") -> BumpExpression:
    """Parse ``text`` into a :class:`BumpExpression` (tree plus exact derivatives).

    Raises :class:`ExpressionError` (an OptionError, exit 2) with the 1-based column of the problem.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected text, not {type(text).__name__}", 1, option)
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression is {len(text)} characters long; the limit is {MAX_LENGTH}",
                              MAX_LENGTH + 1, option)
    tree = _Parser(text, option).parse()
    memo: dict = {}
    d_u = differentiate(tree, "u", memo)
    d_v = differentiate(tree, "v", memo)
    return BumpExpression(text, tree, d_u, d_v, option)


def complex_step_derivatives(expr: BumpExpression, u, v, h: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(d_u, d_v)`` by the complex step ``Im d(u + i h, v) / h``: an independent check of :func:`differentiate`.

    Exact to rounding for analytic functions (no subtraction, so ``h`` can be tiny; default 1e-30, or
    1e-300 in float64). Works in ``float64`` or ``longdouble`` (then in ``clongdouble``). Non-analytic
    functions (``abs``, ``min``, ``floor``, ...) use the branch their real parts select.
    """
    u = np.asarray(u)
    v = np.asarray(v)
    real = np.result_type(u, v, np.float64)
    cdt = np.clongdouble if real == np.longdouble else np.complex128
    step = real.type(h if h is not None else 1e-30)
    iu = u.astype(cdt) + cdt(1j) * step
    iv = v.astype(cdt) + cdt(1j) * step
    (fu,), _ = evaluate_nodes((expr.tree,), iu, v.astype(cdt), complex_step=True)
    (fv,), _ = evaluate_nodes((expr.tree,), u.astype(cdt), iv, complex_step=True)
    shape = np.broadcast_shapes(u.shape, v.shape)
    return (np.broadcast_to(np.imag(fu) / step, shape), np.broadcast_to(np.imag(fv) / step, shape))


__all__ = [
    "BumpExpression", "CONSTANTS", "ExpressionDomainError", "ExpressionError", "FUNCTIONS", "MAX_DEPTH",
    "MAX_TREE_DEPTH",
    "MAX_EXPONENT", "MAX_LENGTH", "MAX_NODES", "Node", "complex_step_derivatives", "differentiate",
    "evaluate_nodes", "parse", "to_text", "tokenize",
]
