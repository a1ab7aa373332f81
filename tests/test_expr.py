"""The bump-expression language: parsing, precedence, errors with columns, limits, exact derivatives."""
from __future__ import annotations

import builtins
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bakekit import expr as E
from bakekit.errors import OptionError

U = np.linspace(0.05, 0.95, 13)[None, :]
V = np.linspace(0.1, 0.9, 11)[:, None]


def value(text, u=U, v=V):
    return np.asarray(E.parse(text).value(u, v), dtype=np.float64)


# --------------------------------------------------------------------------------------------------
# Known values and precedence
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, expected", [
    ("1 + 2 * 3", 7.0), ("(1 + 2) * 3", 9.0), ("1 - 2 - 3", -4.0), ("8 / 4 / 2", 1.0),
    ("2 ^ 3 ^ 2", 512.0), ("2 ** 3", 8.0), ("-2 ^ 2", -4.0), ("2 ^ -1", 0.5), ("--3", 3.0), ("+3", 3.0),
    ("pi", np.pi), ("tau", 2 * np.pi), ("e", np.e), ("1.5e2", 150.0), (".5", 0.5), ("2.", 2.0), ("3E-1", 0.3),
    ("mod(-1, 3)", 2.0), ("fract(-0.25)", 0.75), ("round(2.5)", 3.0), ("round(-2.5)", -2.0), ("trunc(-1.7)", -1.0),
    ("step(0.5, 0.5)", 1.0), ("step(0.5, 0.4)", 0.0), ("smoothstep(0, 1, 0.5)", 0.5), ("smoothstep(0, 1, 2)", 1.0),
    ("clamp(5, 0, 1)", 1.0), ("saturate(-3)", 0.0), ("mix(2, 4, 0.25)", 2.5), ("lerp(2, 4, 0.75)", 3.5),
    ("atan(1, 1)", np.pi / 4), ("atan2(-1, -1)", -3 * np.pi / 4), ("hypot(3, 4)", 5.0), ("radians(180)", np.pi),
    ("degrees(pi)", 180.0), ("inversesqrt(4)", 0.5), ("exp2(3)", 8.0), ("log2(8)", 3.0), ("log10(1000)", 3.0),
    ("pow(2, 10)", 1024.0), ("min(3, -1)", -1.0), ("max(3, -1)", 3.0), ("abs(-2)", 2.0), ("sign(-2)", -1.0),
])
def test_constant_expressions(text, expected):
    tree = E.parse(text).tree
    assert tree.is_const  # folded at parse time
    assert tree.value == pytest.approx(expected, rel=1e-15, abs=1e-15)


def test_variables_and_broadcasting():
    e = E.parse("0.02*sin(16*pi*u)*sin(8*pi*v)")
    d, d_u, d_v = e.evaluate(U, V)
    assert d.shape == (11, 13)
    np.testing.assert_allclose(d, 0.02 * np.sin(16 * np.pi * U) * np.sin(8 * np.pi * V), rtol=0, atol=1e-17)
    np.testing.assert_allclose(d_u, 0.02 * 16 * np.pi * np.cos(16 * np.pi * U) * np.sin(8 * np.pi * V),
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(d_v, 0.02 * 8 * np.pi * np.sin(16 * np.pi * U) * np.cos(8 * np.pi * V),
                               rtol=0, atol=1e-15)
    assert e.depends_on == {"u", "v"}
    assert E.parse("u^2").depends_on == {"u"}


def test_constant_bump_has_zero_derivatives():
    d, d_u, d_v = E.parse("0.25").evaluate(U, V)
    assert d.shape == (11, 13) and np.all(d == 0.25) and np.all(d_u == 0) and np.all(d_v == 0)


def test_text_round_trip():
    for text in ["0.02*sin(16*pi*u)*sin(8*pi*v)", "-u^2 + v/3", "clamp(u, 0.2, 0.8) * smoothstep(0, 1, v)",
                 "atan(u, v) + mod(u, 0.3)", "2^-u"]:
        tree = E.parse(text).tree
        assert E.parse(E.to_text(tree)).tree == tree


# --------------------------------------------------------------------------------------------------
# Derivatives: symbolic, checked against the complex step (independent) for every function
# --------------------------------------------------------------------------------------------------
FUNCTION_CASES = {
    "sin": "sin(3*u + v)", "cos": "cos(3*u*v)", "tan": "tan(u - v)", "asin": "asin(0.9*u*v)",
    "acos": "acos(0.5*u - 0.3*v)", "atan": "atan(2*u - v)", "atan2": "atan2(u - 0.3, v + 0.1)",
    "sinh": "sinh(u*v)", "cosh": "cosh(u - v)", "tanh": "tanh(3*u - v)", "exp": "exp(u*v)",
    "exp2": "exp2(u + v)", "log": "log(u + v)", "log2": "log2(u*v)", "log10": "log10(1 + u)",
    "sqrt": "sqrt(u + v*v)", "inversesqrt": "inversesqrt(u + v)", "abs": "abs(u - v) * u",
    "sign": "sign(u - v) * u", "floor": "floor(4*u) + u*v", "ceil": "ceil(4*v) * u", "fract": "fract(3*u + v)",
    "round": "round(5*u) + v", "trunc": "trunc(5*v) * u", "mod": "mod(3*u, 0.7 + v)", "min": "min(u, v*v)",
    "max": "max(u*u, v)", "pow": "pow(u + 1, v)", "clamp": "clamp(2*u - v, 0.1, 0.6)",
    "saturate": "saturate(2*u - v)", "mix": "mix(u, v*v, u*v)", "lerp": "lerp(u, v, 0.3)",
    "step": "step(u, v) * u", "smoothstep": "smoothstep(0.2, 0.8, u*v + 0.1)", "hypot": "hypot(u, v - 0.2)",
    "radians": "radians(u*v)", "degrees": "degrees(u) * v",
}


def test_every_function_has_a_case():
    assert set(FUNCTION_CASES) == set(E.FUNCTIONS)


@pytest.mark.parametrize("name", sorted(FUNCTION_CASES))
def test_derivative_matches_complex_step(name):
    rng = np.random.default_rng(7)
    # random points, kept away from the kinks of the piecewise functions so both sides agree
    u = rng.uniform(0.05, 0.95, 400)
    v = rng.uniform(0.05, 0.95, 400)
    e = E.parse(FUNCTION_CASES[name])
    d, d_u, d_v = e.evaluate(u, v)
    c_u, c_v = E.complex_step_derivatives(e, u, v, h=1e-200)
    scale = 1.0 + np.abs(c_u) + np.abs(c_v)
    np.testing.assert_allclose(d_u / scale, c_u / scale, rtol=0, atol=1e-14)
    np.testing.assert_allclose(d_v / scale, c_v / scale, rtol=0, atol=1e-14)


def test_long_double_evaluation_is_more_precise():
    e = E.parse("sin(pi*u)")
    u = np.array([1.0], dtype=np.longdouble)
    v = np.array([0.0], dtype=np.longdouble)
    d = np.asarray(e.value(u, v))
    assert d.dtype == np.longdouble
    # sin(pi) in long double is ~1e-20 (pi's long-double rounding), in float64 ~1.2e-16
    assert abs(float(d[0])) < 1e-18
    assert abs(float(np.asarray(e.value(np.array([1.0]), np.array([0.0])))[0])) > 1e-17


def test_derivative_rules_for_kinks():
    # at a tie abs has derivative sign(0) = 0; min/max take the first argument
    e = E.parse("abs(u - 0.5)")
    _, d_u, _ = e.evaluate(np.array([0.25, 0.5, 0.75]), np.zeros(3))
    np.testing.assert_array_equal(d_u, [-1.0, 0.0, 1.0])
    _, d_u, d_v = E.parse("min(u, v)").evaluate(np.array([0.5]), np.array([0.5]))
    assert (d_u[0], d_v[0]) == (1.0, 0.0)
    _, d_u, _ = E.parse("floor(8*u)").evaluate(U, V)
    assert np.all(d_u == 0)


# --------------------------------------------------------------------------------------------------
# Errors point at the column
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, column, fragment", [
    ("u + x", 5, "unknown name 'x'"),
    ("sin(u) + foo(v)", 10, "unknown function 'foo'"),
    ("u.real", 2, "attribute access"),
    ("'os'", 1, "strings are not allowed"),
    ('u + "a"', 5, "strings are not allowed"),
    ("__import__(u)", 1, "unknown function '__import__'"),
    ("u ^ 2000", 5, "constant exponent 2000"),
    ("pow(u, -5000)", 8, "constant exponent"),
    ("1/0", 2, "not finite"),
    ("exp(1000)", 1, "not finite"),
    ("sqrt(-1)", 1, "not finite"),
    ("sin(u", 6, "missing ')'"),
    ("u)", 2, "unbalanced ')'"),
    ("", 1, "empty expression"),
    ("   ", 1, "empty expression"),
    ("sin", 1, "is a function"),
    ("u(2)", 1, "is not a function"),
    ("min(u)", 1, "min() takes two arguments, got 1"),
    ("clamp(u, 1)", 1, "clamp() takes three arguments"),
    ("sin()", 1, "takes one argument, got none"),
    ("1e999", 1, "too large"),
    ("u ** ", 6, "the expression ends"),
    ("u * * v", 5, "an operand was expected"),
    ("2 3", 3, "unexpected '3'"),
    ("u[0]", 2, "unexpected '['"),
    ("u % 2", 3, "use mod(x, y)"),
    ("1.2.3", 1, "malformed number"),
    ("3e+", 1, "exponent has no digits"),
    ("u; v", 2, "unexpected character ';'"),
    ("u \u00b7 v", 3, "unexpected character"),
    ("()", 2, "empty parentheses"),
    ("u, v", 2, "outside a function call"),
])
def test_parse_errors_name_the_column(text, column, fragment):
    with pytest.raises(E.ExpressionError) as info:
        E.parse(text)
    err = info.value
    assert isinstance(err, OptionError) and err.exit_code == 2
    assert err.column == column, (str(err), column)
    assert str(err).startswith(f"bump: column {column}: "), str(err)
    assert fragment in str(err)
    assert "\n" not in str(err)


def test_error_option_name_is_configurable():
    with pytest.raises(E.ExpressionError, match=r"^--height-fn: column 1: unknown name 'q'"):
        E.parse("q", option="--height-fn")


def test_limits_reject_promptly():
    start = time.perf_counter()
    with pytest.raises(E.ExpressionError, match="limit is 1000"):
        E.parse("u+" * 600 + "u")
    with pytest.raises(E.ExpressionError, match="nests more than 64"):
        E.parse("(" * 200 + "u" + ")" * 200)
    with pytest.raises(E.ExpressionError, match="nests more than 64"):
        E.parse("-" * 300 + "u")
    with pytest.raises(E.ExpressionError, match="nests more than 64"):
        E.parse("sin(" * 100 + "u" + ")" * 100)
    with pytest.raises(E.ExpressionError, match="operations deep"):
        E.parse("+".join(["u"] * 200))
    with pytest.raises(E.ExpressionError, match="constant exponent 3.8742e"):
        E.parse("9^9^9")  # the exponent 9^9 is folded first, then refused: no huge power is attempted
    with pytest.raises(E.ExpressionError, match="not finite"):
        E.parse("1000^1000")
    assert time.perf_counter() - start < 2.0
    # within the limits, long expressions are fine
    E.parse("+".join(["u*v"] * 100))
    E.parse("(" * 60 + "u" + ")" * 60)


def test_never_uses_eval_or_exec(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("eval/exec called")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    e = E.parse("0.02*sin(16*pi*u)*sin(8*pi*v) + clamp(u, 0, 1)")
    e.evaluate(U, V)
    with pytest.raises(E.ExpressionError):
        E.parse("__import__('os').system('true')")


# --------------------------------------------------------------------------------------------------
# NaN and infinity say where in (u, v)
# --------------------------------------------------------------------------------------------------
def test_nan_expression_names_uv():
    u = ((np.arange(8) + 0.5) / 8)[None, :]
    v = (1 - (np.arange(4) + 0.5) / 4)[:, None]
    with pytest.raises(E.ExpressionDomainError) as info:
        E.parse("0.1 + log(u - 0.5)").evaluate(u, v)
    err = info.value
    assert isinstance(err, OptionError)
    assert err.column == 7 and err.u == pytest.approx(0.0625) and err.v == pytest.approx(0.875)
    assert "(u, v) = (0.0625, 0.875)" in str(err) and "NaN" in str(err)


def test_infinite_derivative_names_uv():
    u = np.array([0.25, 0.5, 0.75])
    with pytest.raises(E.ExpressionDomainError, match=r"d_u.*\(u, v\) = \(0.5, 0.3\)"):
        E.parse("sqrt(abs(u - 0.5))").evaluate(u, np.full(3, 0.3))
    with pytest.raises(E.ExpressionDomainError, match="infinite"):
        E.parse("1/(v - 0.3)").evaluate(u, np.full(3, 0.3))


# --------------------------------------------------------------------------------------------------
# Property tests: random grammar expressions, random text
# --------------------------------------------------------------------------------------------------
_SAFE_UNARY = ["sin", "cos", "atan", "tanh", "exp", "abs", "sqrt"]


def _safe_expressions():
    """Expressions drawn from the grammar that are finite on [0, 1]^2 (sqrt of squares, exp of bounded)."""
    leaf = st.sampled_from(["u", "v", "pi", "e", "0.5", "2", "0.25", "3"])

    def extend(children):
        binary = st.tuples(children, st.sampled_from(["+", "-", "*"]), children).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})")
        unary = st.tuples(st.sampled_from(_SAFE_UNARY), children).map(
            lambda t: f"{t[0]}(1 + ({t[1]})^2)" if t[0] == "sqrt" else
            f"exp(sin({t[1]}))" if t[0] == "exp" else f"{t[0]}({t[1]})")
        neg = children.map(lambda c: f"-{c}")
        power = children.map(lambda c: f"({c})^2")
        two = st.tuples(st.sampled_from(["min", "max", "hypot"]), children, children).map(
            lambda t: f"{t[0]}({t[1]}, {t[2]})")
        return st.one_of(binary, unary, neg, power, two)

    return st.recursive(leaf, extend, max_leaves=10)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_safe_expressions())
def test_random_expressions_derivatives_match_complex_step(text):
    e = E.parse(text)
    rng = np.random.default_rng(len(text))
    u = rng.uniform(0.02, 0.98, 64)
    v = rng.uniform(0.02, 0.98, 64)
    d, d_u, d_v = e.evaluate(u, v)
    assert np.isfinite(d).all() and np.isfinite(d_u).all() and np.isfinite(d_v).all()
    c_u, c_v = E.complex_step_derivatives(e, u, v, h=1e-200)
    scale = 1.0 + np.abs(c_u) + np.abs(c_v) + np.abs(d)
    # min/max/abs ties are measure-zero; at random points both derivatives agree to rounding
    assert np.max(np.abs(d_u - c_u) / scale) < 1e-12
    assert np.max(np.abs(d_v - c_v) / scale) < 1e-12


_ALPHABET = "uvpiesncolgqrtxmabdh0123456789.+-*/^(),eE _'\"[]%;#"


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=_ALPHABET, max_size=80) | st.text(max_size=40))
def test_fuzzing_only_raises_the_parse_error(text):
    start = time.perf_counter()
    try:
        e = E.parse(text)
    except E.ExpressionError as err:
        assert 1 <= err.column <= len(text) + 1
        assert "\n" not in str(err)
    else:
        try:
            e.evaluate(U[:, :3], V[:3])
        except E.ExpressionDomainError:
            pass
    assert time.perf_counter() - start < 0.5


@settings(max_examples=50, deadline=None)
@given(st.integers(min_value=1, max_value=3000))
def test_fuzzing_long_and_deep_inputs_promptly(n):
    start = time.perf_counter()
    for text in ("(" * n + "u" + ")" * n, "-" * n + "u", "u^" * n + "2", "sin(" * n + "u" + ")" * n,
                 "1" * n, "u*" * n + "v"):
        try:
            E.parse(text)
        except E.ExpressionError:
            pass
    assert time.perf_counter() - start < 1.0
