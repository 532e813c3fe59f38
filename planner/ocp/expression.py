"""Expressions of s in CasADi: the tree the numpy parser validated, built on a CasADi symbol.

:func:`dynamics.expression.parse_expression` parses and validates the text
once, against its one table of allowed functions and operators; its
:meth:`~dynamics.expression.Expression.build` walks that validated tree on any
arithmetic. Here the arithmetic is CasADi's and the functions are CasADi's of
the same names, so the path the optimiser sees is exactly the path the rest of
the project evaluates, with nothing parsed twice.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from dynamics.expression import Expression

__all__ = ["casadi_expression"]


def casadi_expression(expression: Expression, variable: Any) -> Any:
    """The parsed ``expression`` as a CasADi expression of ``variable``.

    Parameters
    ----------
    expression : Expression
        A validated expression (:func:`dynamics.expression.parse_expression`).
    variable : casadi.SX or casadi.MX
        The symbol that stands for its variable.

    Returns
    -------
    casadi.SX or casadi.MX or float
        The expression (a float when it does not depend on the variable).
    """
    return expression.build(variable, ca)
