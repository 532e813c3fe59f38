"""Tests for dynamics.expression: the whitelist and the exact jet derivatives."""

from __future__ import annotations

import builtins
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from dynamics.expression import parse_expression
from posture_align.errors import ConfigError

# Jets are exact up to rounding: a few ulps of the largest value in a row, so the
# comparison is relative to the row's scale (rows cross zero).
RTOL = 1e-12

Array = NDArray[np.float64]
Derivatives = Callable[[Array], list[Array]]


def _sin2_exp(t: Array) -> list[Array]:
    # g = sin^2 t (g' = sin 2t, g'' = 2 cos 2t, g''' = -4 sin 2t), h = exp(-t/3).
    g = [np.sin(t) ** 2, np.sin(2 * t), 2 * np.cos(2 * t), -4 * np.sin(2 * t)]
    h = np.exp(-t / 3)
    return [
        g[0] * h,
        h * (g[1] - g[0] / 3),
        h * (g[2] - 2 * g[1] / 3 + g[0] / 9),
        h * (g[3] - g[2] + g[1] / 3 - g[0] / 27),
    ]


def _hypot(t: Array) -> list[Array]:
    r = np.sqrt(1 + t**2)
    return [r, t / r, 1 / r**3, -3 * t / r**5]


def _tan_quarter(t: Array) -> list[Array]:
    s, c = np.sin(t / 4), np.cos(t / 4)
    return [s / c, 1 / (4 * c**2), s / (8 * c**3), (1 + 2 * s**2) / (32 * c**4)]


def _log_shift(t: Array) -> list[Array]:
    u = 2 + t
    return [np.log(u), 1 / u, -1 / u**2, 2 / u**3]


def _two_power(t: Array) -> list[Array]:
    return [np.log(2.0) ** k * 2.0**t for k in range(4)]


def _power_2_5(t: Array) -> list[Array]:
    return [t**2.5, 2.5 * t**1.5, 3.75 * t**0.5, 1.875 * t**-0.5]


def _exp_sin(t: Array) -> list[Array]:
    s, c, e = np.sin(t), np.cos(t), np.exp(np.sin(t))
    return [e, c * e, (c**2 - s) * e, (c**3 - 3 * s * c - c) * e]


def _lorentz(t: Array) -> list[Array]:
    u = 1 + t**2
    return [1 / u, -2 * t / u**2, (6 * t**2 - 2) / u**3, 24 * t * (1 - t**2) / u**4]


def _cos_pi_over(t: Array) -> list[Array]:
    # cos(pi t) / 2: checks pi and division by a constant.
    w = np.pi
    return [
        np.cos(w * t) / 2,
        -w * np.sin(w * t) / 2,
        -(w**2) * np.cos(w * t) / 2,
        w**3 * np.sin(w * t) / 2,
    ]


CASES: dict[str, Derivatives] = {
    "sin(t)**2 * exp(-t/3)": _sin2_exp,
    "sqrt(1+t**2)": _hypot,
    "tan(t/4)": _tan_quarter,
    "log(2+t)": _log_shift,
    "2**t": _two_power,
    "t**2.5": _power_2_5,
    "exp(sin(t))": _exp_sin,
    "1/(1+t**2)": _lorentz,
    "cos(pi*t)/2": _cos_pi_over,
}

# Positive samples: t**2.5 needs t > 0; tan(t/4) stays away from its pole.
SAMPLES = np.linspace(0.05, 4.0, 157)


def _assert_rows_close(actual: Array, expected: list[Array]) -> None:
    for k, row in enumerate(expected):
        scale = max(float(np.max(np.abs(row))), 1.0)
        np.testing.assert_allclose(
            actual[k], row, rtol=RTOL, atol=RTOL * scale, err_msg=f"derivative {k}"
        )


@pytest.mark.parametrize("order", [0, 1, 2, 3])
@pytest.mark.parametrize("text", list(CASES))
def test_jets_match_closed_form_derivatives(text: str, order: int) -> None:
    jet = parse_expression(text, "t", "test").evaluate(SAMPLES, order=order)
    assert jet.shape == (order + 1, SAMPLES.size)
    assert jet.dtype == np.float64
    _assert_rows_close(jet, CASES[text](SAMPLES)[: order + 1])


@pytest.mark.parametrize("text", list(CASES))
def test_jets_match_central_differences_as_the_step_shrinks(text: str) -> None:
    expression = parse_expression(text, "t", "test")
    t = np.linspace(0.5, 3.5, 31)
    exact = expression.evaluate(t, order=3)
    for k in range(3):
        errors = []
        for h in (1e-2, 5e-3, 2.5e-3):
            difference = (expression.evaluate(t + h, 3)[k] - expression.evaluate(t - h, 3)[k]) / (
                2 * h
            )
            errors.append(float(np.max(np.abs(difference - exact[k + 1]))))
        # Central differences are second order: halving h divides the error by ~4.
        assert errors[0] < 1e-3 * max(1.0, float(np.max(np.abs(exact[k + 1]))))
        assert errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3, errors


def test_polynomial_derivatives_vanish_beyond_degree_even_at_zero() -> None:
    jet = parse_expression("t**2 - 3*t + 1", "t", "test").evaluate([0.0, 1.0, 2.0], order=3)
    np.testing.assert_array_equal(jet[0], [1.0, -1.0, -1.0])
    np.testing.assert_array_equal(jet[1], [-3.0, -1.0, 1.0])
    np.testing.assert_array_equal(jet[2], [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(jet[3], [0.0, 0.0, 0.0])


def test_variable_exponent_uses_exp_log() -> None:
    t = np.linspace(0.2, 2.0, 10)
    jet = parse_expression("t**t", "t", "test").evaluate(t, order=2)
    f = t**t
    d1 = f * (np.log(t) + 1)
    d2 = f * ((np.log(t) + 1) ** 2 + 1 / t)
    _assert_rows_close(jet, [f, d1, d2])


def test_constant_expression_broadcasts_with_zero_derivatives() -> None:
    jet = parse_expression("2*pi - (-1) + +3", "t", "test").evaluate(np.arange(5.0), order=3)
    assert jet.shape == (4, 5)
    np.testing.assert_allclose(jet[0], 2 * np.pi + 4)
    np.testing.assert_array_equal(jet[1:], 0.0)


def test_unary_signs_and_scalar_input() -> None:
    jet = parse_expression("-(+t) - -t*2", "t", "test").evaluate(1.5, order=1)
    np.testing.assert_allclose(jet, [[1.5], [1.0]])


def test_other_variable_name() -> None:
    expression = parse_expression("s**3", "s", "path.z")
    np.testing.assert_allclose(expression.evaluate([2.0], 3)[:, 0], [8.0, 12.0, 12.0, 6.0])
    with pytest.raises(ConfigError, match=r"path\.z: 't\*\*3' uses 't'"):
        parse_expression("t**3", "s", "path.z")


def test_attributes_are_kept() -> None:
    expression = parse_expression("  sin(t) ", "t", "trajectory.z")
    assert expression.text == "  sin(t) "
    assert expression.field == "trajectory.z"
    assert expression.variable == "t"


FORBIDDEN = [
    "__import__('os')",
    "__import__('os').system('true')",
    "t.real",
    "x",
    "e",
    "1 if t else 2",
    "sin(t, 2)",
    "sin(t=1)",
    "sin()",
    "sin(*t)",
    "sin",
    "foo(t)",
    "t(1)",
    "[t]",
    "(t, t)",
    "'a'",
    "b'a'",
    "t < 1",
    "t and 1",
    "not t",
    "True",
    "None",
    "1j",
    "t % 2",
    "t // 2",
    "~t",
    "lambda: t",
    "[t][0]",
    "{t}",
    "(y := 1)",
    "f'{t}'",
    "...",
    "1e999",
]


@pytest.mark.parametrize("text", FORBIDDEN)
def test_forbidden_constructs_are_rejected(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("user text reached eval/exec")

    monkeypatch.setattr(builtins, "eval", refuse)
    monkeypatch.setattr(builtins, "exec", refuse)
    with pytest.raises(ConfigError) as info:
        parse_expression(text, "t", "trajectory.z")
    message = str(info.value)
    assert message.startswith(f"trajectory.z: {text!r} ")
    assert "allowed: numbers, t, pi, + - * / **, (), sin cos tan exp log sqrt" in message


def test_message_names_the_offending_name() -> None:
    with pytest.raises(ConfigError) as info:
        parse_expression("foo(t)", "t", "trajectory.z")
    assert str(info.value) == (
        "trajectory.z: 'foo(t)' uses 'foo', which is not allowed; "
        "allowed: numbers, t, pi, + - * / **, (), sin cos tan exp log sqrt"
    )


@pytest.mark.parametrize("text", ["", "   ", "1 +", "sin(t", "t ** * 2", "1 2", "t\x00"])
def test_empty_and_syntax_errors_are_config_errors(text: str) -> None:
    with pytest.raises(ConfigError, match=r"^trajectory\.beta: "):
        parse_expression(text, "t", "trajectory.beta")


def test_non_string_and_overlong_text_are_rejected() -> None:
    with pytest.raises(ConfigError, match="expected a string"):
        parse_expression(3, "t", "trajectory.z")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="too long"):
        parse_expression("t+" * 6000 + "t", "t", "trajectory.z")
    with pytest.raises(ConfigError, match=r"^trajectory\.z: "):
        parse_expression("-" * 5000 + "t", "t", "trajectory.z")


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(
    ("text", "samples", "where", "order"),
    [
        ("log(t)", [0.0, 1.0], "t = 0", 2),
        ("log(t - 1)", [3.0, 2.0, 1.0, 0.5], "t = 1", 0),
        ("sqrt(-1 - t)", [0.0], "t = 0", 0),
        ("1/(t - 2)", [1.0, 1.5, 2.0], "t = 2", 1),
        ("exp(1000*t)", [0.0, 0.5, 1.0], "t = 1", 0),
        ("sqrt(t)", [1.0, 0.0], "t = 0", 1),
        ("t**0.5", [0.0], "t = 0", 1),
        ("(t - 1)**-1", [0.0, 1.0], "t = 1", 0),
        ("log(0)", [5.0, 6.0], "t = 5", 0),
    ],
)
def test_non_finite_values_are_reported(
    text: str, samples: list[float], where: str, order: int
) -> None:
    expression = parse_expression(text, "t", "trajectory.z")
    with pytest.raises(ConfigError) as info:
        expression.evaluate(samples, order=order)
    assert str(info.value).startswith(f"trajectory.z: {text!r} is not finite at {where} ")


def test_value_finite_where_derivative_is_not() -> None:
    expression = parse_expression("sqrt(t)", "t", "trajectory.z")
    np.testing.assert_array_equal(expression.evaluate([0.0, 4.0], order=0), [[0.0, 2.0]])
    with pytest.raises(ConfigError, match="1st derivative"):
        expression.evaluate([0.0, 4.0], order=1)


@pytest.mark.parametrize("order", [-1, 4, True, 1.0])
def test_bad_order_is_rejected(order: object) -> None:
    expression = parse_expression("t", "t", "trajectory.z")
    with pytest.raises(ConfigError, match=r"trajectory\.z: derivative order"):
        expression.evaluate([0.0], order=order)  # type: ignore[arg-type]


@pytest.mark.parametrize("samples", [[[0.0, 1.0]], [np.nan], [0.0, np.inf]])
def test_bad_samples_are_rejected(samples: object) -> None:
    expression = parse_expression("t", "t", "trajectory.z")
    with pytest.raises(ConfigError, match=r"trajectory\.z: samples of t"):
        expression.evaluate(samples)  # type: ignore[arg-type]
