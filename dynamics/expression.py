"""A small, safe expression language with exact derivatives.

Trajectories and paths may be given as formulas of one variable (``t`` for
time, ``s`` for a path parameter), e.g. ``"1.240 + 0.060*sin(t)"``. The text is
parsed with :func:`ast.parse` and the tree is walked against a whitelist; it is
never passed to ``eval``, ``exec`` or ``compile``.

Derivatives are exact: every node is evaluated on *jets*, arrays of shape
``(order + 1, m)`` whose row ``k`` is the ``k``-th derivative with respect to
the variable (``m`` is the number of samples, or 1 for a constant that
broadcasts). Products follow Leibniz's rule and functions Faà di Bruno's
formula up to the third order,

    (φ∘u)'   = φ' u'
    (φ∘u)''  = φ'' u'^2 + φ' u''
    (φ∘u)''' = φ''' u'^3 + 3 φ'' u' u'' + φ' u'''
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError

__all__ = ["FUNCTIONS", "MAX_ORDER", "Expression", "parse_expression"]

#: Highest derivative order :meth:`Expression.evaluate` computes.
MAX_ORDER = 3
#: Names of the functions an expression may call, with one argument each.
FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt")
#: Longest expression text accepted, in characters (a guard against abuse).
MAX_LENGTH = 10_000

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
#: The allowed binary operators on any operands (numbers, arrays, CasADi symbols).
_OPERATORS: dict[str, Callable[[Any, Any], Any]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
    "**": operator.pow,
}
_UNARY = {ast.UAdd: "+", ast.USub: "-"}
_OPERATOR_SYMBOLS = {
    ast.Mod: "%",
    ast.FloorDiv: "//",
    ast.MatMult: "@",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.Not: "not",
    ast.Invert: "~",
}
_ORDINALS = ("value", "1st derivative", "2nd derivative", "3rd derivative")

Jet = NDArray[np.float64]


def _allowed(variable: str) -> str:
    return f"numbers, {variable}, pi, + - * / **, (), {' '.join(FUNCTIONS)}"


def _quote(text: str, limit: int = 120) -> str:
    """Quote ``text`` for a message, shortened in the middle when very long."""
    if len(text) > limit:
        text = f"{text[: limit // 2]}...{text[-limit // 2 :]}"
    return repr(text)


# --------------------------------------------------------------------------- jet arithmetic


def _mul(a: Jet, b: Jet) -> Jet:
    """Leibniz product of two jets (derivative rows), broadcasting samples."""
    order = a.shape[0] - 1
    rows = [sum(math.comb(k, j) * a[j] * b[k - j] for j in range(k + 1)) for k in range(order + 1)]
    return np.array(np.broadcast_arrays(*rows))


def _compose(u: Jet, phi: list[Jet]) -> Jet:
    """Chain rule: jet of φ(u) from φ, φ', φ'', φ''' evaluated at u's value."""
    order = u.shape[0] - 1
    rows = [phi[0]]
    if order >= 1:
        rows.append(phi[1] * u[1])
    if order >= 2:
        rows.append(phi[2] * u[1] ** 2 + phi[1] * u[2])
    if order >= 3:
        rows.append(phi[3] * u[1] ** 3 + 3.0 * phi[2] * u[1] * u[2] + phi[1] * u[3])
    return np.array(np.broadcast_arrays(*rows))


def _sin(x: Jet, order: int) -> list[Jet]:
    s, c = np.sin(x), np.cos(x)
    return [s, c, -s, -c][: order + 1]


def _cos(x: Jet, order: int) -> list[Jet]:
    s, c = np.sin(x), np.cos(x)
    return [c, -s, -c, s][: order + 1]


def _tan(x: Jet, order: int) -> list[Jet]:
    tt = np.tan(x)
    sec2 = 1.0 + tt**2
    return [tt, sec2, 2.0 * tt * sec2, 2.0 * sec2 * (1.0 + 3.0 * tt**2)][: order + 1]


def _exp(x: Jet, order: int) -> list[Jet]:
    e = np.exp(x)
    return [e] * (order + 1)


def _log(x: Jet, order: int) -> list[Jet]:
    out = [np.log(x)]
    if order >= 1:
        r = 1.0 / x
        out += [r, -(r**2), 2.0 * r**3][:order]
    return out


def _sqrt(x: Jet, order: int) -> list[Jet]:
    r = np.sqrt(x)
    out = [r]
    if order >= 1:
        out += [0.5 / r, -0.25 / r**3, 0.375 / r**5][:order]
    return out


def _power(x: Jet, c: float, order: int) -> list[Jet]:
    """φ(x) = x**c and its derivatives; a zero falling factorial gives exact zeros."""
    out = []
    coefficient = 1.0
    for k in range(order + 1):
        out.append(coefficient * x ** (c - k) if coefficient != 0.0 else np.zeros_like(x))
        coefficient *= c - k
    return out


def _reciprocal(x: Jet, order: int) -> list[Jet]:
    return _power(x, -1.0, order)


_FUNCTION_RULES: dict[str, Callable[[Jet, int], list[Jet]]] = {
    "sin": _sin,
    "cos": _cos,
    "tan": _tan,
    "exp": _exp,
    "log": _log,
    "sqrt": _sqrt,
}


# --------------------------------------------------------------------------- tree


class _Node:
    """A node of a parsed expression; ``constant`` when free of the variable."""

    constant: bool = True

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        """Jet of shape (order + 1, n) or (order + 1, 1) at the samples ``x``."""
        raise NotImplementedError

    def build(self, x: Any, library: Any) -> Any:
        """The node on ``x`` with the operators of its type and ``library``'s functions."""
        raise NotImplementedError


class _Constant(_Node):
    def __init__(self, value: float) -> None:
        self.value = value

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        out = np.zeros((order + 1, 1))
        out[0, 0] = self.value
        return out

    def build(self, x: Any, library: Any) -> Any:
        return self.value


class _Variable(_Node):
    constant = False

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        out = np.zeros((order + 1, x.size))
        out[0] = x
        if order >= 1:
            out[1] = 1.0
        return out

    def build(self, x: Any, library: Any) -> Any:
        return x


class _Negate(_Node):
    def __init__(self, operand: _Node) -> None:
        self.operand = operand
        self.constant = operand.constant

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        return -self.operand.jet(x, order)

    def build(self, x: Any, library: Any) -> Any:
        return -self.operand.build(x, library)


class _Call(_Node):
    def __init__(self, name: str, argument: _Node) -> None:
        self.name = name
        self.rule = _FUNCTION_RULES[name]
        self.argument = argument
        self.constant = argument.constant

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        u = self.argument.jet(x, order)
        return _compose(u, self.rule(u[0], order))

    def build(self, x: Any, library: Any) -> Any:
        return getattr(library, self.name)(self.argument.build(x, library))


class _Binary(_Node):
    def __init__(self, symbol: str, left: _Node, right: _Node) -> None:
        self.symbol = symbol
        self.left = left
        self.right = right
        self.constant = left.constant and right.constant

    def jet(self, x: NDArray[np.float64], order: int) -> Jet:
        a = self.left.jet(x, order)
        b = self.right.jet(x, order)
        if self.symbol == "+":
            return a + b
        if self.symbol == "-":
            return a - b
        if self.symbol == "*":
            return _mul(a, b)
        if self.symbol == "/":
            if self.right.constant:
                return a / b[0]
            return _mul(a, _compose(b, _reciprocal(b[0], order)))
        # "**": a constant exponent by the power rule, otherwise exp(b log a).
        if self.right.constant:
            return _compose(a, _power(a[0], float(b[0, 0]), order))
        log_a = _compose(a, _log(a[0], order))
        product = _mul(b, log_a)
        return _compose(product, _exp(product[0], order))

    def build(self, x: Any, library: Any) -> Any:
        return _OPERATORS[self.symbol](self.left.build(x, library), self.right.build(x, library))


# --------------------------------------------------------------------------- parsing


class _Parser:
    """Walk a Python AST, accepting only the whitelisted constructs."""

    def __init__(self, text: str, variable: str, field: str) -> None:
        self.text = text
        self.variable = variable
        self.field = field

    def reject(self, what: str) -> ConfigError:
        return ConfigError(
            f"{self.field}: {_quote(self.text)} {what}; allowed: {_allowed(self.variable)}"
        )

    def not_allowed(self, node: ast.AST, kind: str = "") -> ConfigError:
        segment = ast.get_source_segment(self.text, node) or type(node).__name__
        detail = f" ({kind})" if kind else ""
        return self.reject(f"uses {segment!r}{detail}, which is not allowed")

    def walk(self, node: ast.AST) -> _Node:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            symbol = _BINARY.get(type(node.op))
            if symbol is None:
                op = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
                raise self.reject(f"uses the operator {op!r}, which is not allowed")
            return _Binary(symbol, self.walk(node.left), self.walk(node.right))
        if isinstance(node, ast.UnaryOp):
            unary = _UNARY.get(type(node.op))
            if unary is None:
                op = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
                raise self.reject(f"uses the operator {op!r}, which is not allowed")
            operand = self.walk(node.operand)
            return operand if unary == "+" else _Negate(operand)
        if isinstance(node, ast.Call):
            return self.call(node)
        kinds = {
            ast.Attribute: "attribute access",
            ast.Compare: "a comparison",
            ast.BoolOp: "a boolean operator",
            ast.IfExp: "a conditional",
            ast.Subscript: "a subscript",
            ast.List: "a list",
            ast.Tuple: "a tuple",
            ast.Lambda: "a lambda",
        }
        raise self.not_allowed(node, kinds.get(type(node), ""))

    def constant(self, node: ast.Constant) -> _Node:
        # type() rather than isinstance(): bool is a subclass of int.
        raw = node.value
        if type(raw) is not int and type(raw) is not float:
            raise self.not_allowed(node)
        try:
            value = float(raw)
        except OverflowError:
            raise self.reject(f"has the number {_quote(str(raw))}, which is too large") from None
        if not math.isfinite(value):
            raise self.not_allowed(node, "a number that is not finite")
        return _Constant(value)

    def name(self, node: ast.Name) -> _Node:
        if node.id == self.variable:
            return _Variable()
        if node.id == "pi":
            return _Constant(math.pi)
        if node.id in FUNCTIONS:
            raise self.reject(f"uses {node.id!r} without calling it on one argument")
        raise self.not_allowed(node)

    def call(self, node: ast.Call) -> _Node:
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            raise self.not_allowed(node.func, "" if isinstance(node.func, ast.Name) else "a call")
        name = node.func.id
        if node.keywords:
            keyword = node.keywords[0].arg or "**"
            raise self.reject(
                f"calls {name!r} with the keyword argument {keyword!r}; "
                "expected exactly one positional argument"
            )
        starred = [arg for arg in node.args if isinstance(arg, ast.Starred)]
        if starred:
            raise self.not_allowed(starred[0], "argument unpacking")
        if len(node.args) != 1:
            count = f"{len(node.args)} argument{'' if len(node.args) == 1 else 's'}"
            raise self.reject(
                f"calls {name!r} with {count}; expected exactly one positional argument"
            )
        return _Call(name, self.walk(node.args[0]))


@dataclass(frozen=True, eq=False)
class Expression:
    """A parsed expression of one variable, evaluated with exact derivatives.

    Attributes
    ----------
    text : str
        The expression as written by the user.
    variable : str
        Name of the independent variable (``"t"`` or ``"s"``).
    field : str
        Configuration field the expression came from; named in every error.
    """

    text: str
    variable: str
    field: str
    _root: _Node = dataclass_field(repr=False)

    def evaluate(self, x: ArrayLike, order: int = 2) -> NDArray[np.float64]:
        """Value and derivatives with respect to the variable at the samples ``x``.

        Parameters
        ----------
        x : array_like, shape (n,)
            Samples of the variable (s for time, dimensionless for a path
            parameter). A scalar counts as one sample.
        order : int, optional
            Highest derivative, 0 to 3. Default 2.

        Returns
        -------
        numpy.ndarray, shape (order + 1, n)
            Row ``k`` is the ``k``-th derivative at each sample (row 0 the value).

        Raises
        ------
        ConfigError
            If ``order`` is out of range, ``x`` is not a finite 1-D array, or a
            value or derivative is not finite (a domain error such as
            ``log`` of a non-positive number or a division by zero).
        """
        if isinstance(order, bool) or not isinstance(order, int) or not 0 <= order <= MAX_ORDER:
            raise ConfigError(
                f"{self.field}: derivative order {order!r} is not supported; "
                f"expected an integer from 0 to {MAX_ORDER}"
            )
        samples = np.atleast_1d(np.asarray(x, dtype=np.float64))
        if samples.ndim != 1 or not np.all(np.isfinite(samples)):
            raise ConfigError(
                f"{self.field}: samples of {self.variable} must be a finite 1-D array, "
                f"got shape {samples.shape}"
            )
        try:
            with np.errstate(all="ignore"):
                jet = self._root.jet(samples, order)
        except RecursionError:
            raise ConfigError(
                f"{self.field}: {_quote(self.text)} is nested too deeply to evaluate; "
                "expected a simpler expression"
            ) from None
        result = np.array(np.broadcast_to(jet, (order + 1, samples.size)), dtype=np.float64)
        bad = ~np.isfinite(result)
        if bad.any():
            column = int(np.flatnonzero(bad.any(axis=0))[0])
            row = int(np.flatnonzero(bad[:, column])[0])
            raise ConfigError(
                f"{self.field}: {_quote(self.text)} is not finite at {self.variable} = "
                f"{samples[column]:.12g} (its {_ORDINALS[row]} is {result[row, column]}); "
                "expected a finite value and derivatives over the whole range"
            )
        return result

    def build(self, x: Any, library: Any) -> Any:
        """The validated expression applied to ``x``, in another arithmetic.

        The tree :func:`parse_expression` accepted is walked once more: numbers
        and ``pi`` become floats, the variable becomes ``x``, the operators
        ``+ - * / **`` and negation are those of ``x``'s type, and each call
        ``f(...)`` is ``getattr(library, f)`` (every name of :data:`FUNCTIONS`).
        This is how the optimal-control planner gets a CasADi expression
        (``expression.build(ca.SX.sym("s"), casadi)``) without parsing the
        text again.

        Parameters
        ----------
        x : object
            The variable: a number, an array or a symbolic expression.
        library : module or object
            Provides the functions of :data:`FUNCTIONS` by name (``numpy``,
            ``casadi``).

        Returns
        -------
        object
            The expression in ``x``'s arithmetic (a float if it is constant).
        """
        return self._root.build(x, library)


def parse_expression(text: str, variable: str, field: str) -> Expression:
    """Parse a whitelisted expression of one variable.

    Parameters
    ----------
    text : str
        The formula, e.g. ``"1.240 + 0.060*sin(t)"``. Allowed: int and float
        numbers, the variable, ``pi``, ``+ - * / **``, unary ``+ -``,
        parentheses and one-argument calls to ``sin cos tan exp log sqrt``.
    variable : str
        Name of the independent variable, e.g. ``"t"`` or ``"s"``.
    field : str
        Configuration field the text came from, e.g. ``"trajectory.z"``.

    Returns
    -------
    Expression
        The parsed expression; call :meth:`Expression.evaluate` on it.

    Raises
    ------
    ConfigError
        If the text is empty, not valid syntax, or uses anything outside the
        whitelist. The message names ``field``, quotes the text and lists what
        is allowed.
    """
    if not isinstance(text, str):
        raise ConfigError(
            f"{field}: {text!r} is a {type(text).__name__}; expected a string expression "
            f"using {_allowed(variable)}"
        )
    stripped = text.strip()
    parser = _Parser(stripped, variable, field)
    if not stripped:
        raise parser.reject("is empty; expected an expression")
    if len(stripped) > MAX_LENGTH:
        raise ConfigError(
            f"{field}: expression of {len(stripped)} characters is too long; "
            f"expected at most {MAX_LENGTH}"
        )
    try:
        tree = ast.parse(stripped, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as error:
        reason = getattr(error, "msg", None) or str(error) or type(error).__name__
        raise parser.reject(f"is not a valid expression ({reason})") from None
    try:
        root = parser.walk(tree.body)
    except RecursionError:
        raise parser.reject("is nested too deeply") from None
    return Expression(text=text, variable=variable, field=field, _root=root)
