"""The quintic Hermite interpolant: one piece through value, rate and second rate at both ends.

On a piece of length h with local coordinate u = (t − t0)/h ∈ [0, 1], the
quintic p(u) = Σ_k c_k u^k matches (y, ẏ, ÿ) at both ends when its power
coefficients are ``c = E @ QUINTIC_HERMITE`` with the end data
``E = [y0, h ẏ0, h² ÿ0, y1, h ẏ1, h² ÿ1]`` (derivatives in u). The matrix is
used by the simulation's servo references (numbers) and by the optimal
control's symbolic path (CasADi expressions), so both interpolate alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["QUINTIC_HERMITE", "quintic_coefficients", "quintic_hermite"]

#: Rows: y0, y0', y0'', y1, y1', y1'' (derivatives in u); columns: u^0 … u^5.
QUINTIC_HERMITE = np.array(
    [
        [1.0, 0.0, 0.0, -10.0, 15.0, -6.0],
        [0.0, 1.0, 0.0, -6.0, 8.0, -3.0],
        [0.0, 0.0, 0.5, -1.5, 1.5, -0.5],
        [0.0, 0.0, 0.0, 10.0, -15.0, 6.0],
        [0.0, 0.0, 0.0, -4.0, 7.0, -3.0],
        [0.0, 0.0, 0.0, 0.5, -1.0, 0.5],
    ]
)
QUINTIC_HERMITE.setflags(write=False)


def quintic_coefficients(ends: Array) -> Array:
    """Power coefficients of quintic pieces from their end data.

    Parameters
    ----------
    ends : ndarray, shape (..., 6, m)
        Per piece, the rows y0, h ẏ0, h² ÿ0, y1, h ẏ1, h² ÿ1 of m channels.

    Returns
    -------
    ndarray, shape (..., 6, m)
        Coefficients of u^0 … u^5 per channel.
    """
    return np.asarray(np.einsum("...rc,rk->...kc", ends, QUINTIC_HERMITE))


def horner(coefficients: Any, u: Any) -> Any:
    """Σ_k c_k u^k by Horner's rule; works on numpy arrays and CasADi expressions alike.

    Parameters
    ----------
    coefficients : sequence of length 6
        c_0 … c_5, each broadcastable against ``u``.
    u : array_like or CasADi expression
        Local coordinate in [0, 1].
    """
    value = coefficients[-1]
    for c in coefficients[-2::-1]:
        value = value * u + c
    return value


def quintic_hermite(
    h: float, s: Array, y0: Array, v0: Array, a0: Array, y1: Array, v1: Array, a1: Array
) -> tuple[Array, Array]:
    """Value and rate of the quintic through (y, ẏ, ÿ) at both ends of an interval.

    Parameters
    ----------
    h : float
        Interval length, s.
    s : ndarray, shape (k,)
        Normalised times in [0, 1].
    y0, v0, a0, y1, v1, a1 : ndarray, shape (m,)
        Value, rate and second rate at the start and the end.

    Returns
    -------
    y, v : ndarray, shape (k, m)
        The interpolant and its time derivative.
    """
    ends = np.stack([y0, h * v0, h**2 * a0, y1, h * v1, h**2 * a1])  # (6, m)
    c = quintic_coefficients(ends)  # (6, m)
    u = np.asarray(s, float)[:, None]
    y = horner(list(c), u)
    dc = [k * c[k] for k in range(1, 6)]  # d/du
    v = horner(dc, u) / h
    return np.asarray(y), np.asarray(v)
