"""A geometric path q(s) as a CasADi expression, for the fixed-path optimal control."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dynamics.hermite import horner, quintic_coefficients
from planner.ocp.expression import casadi_expression
from planner.path import ExpressionPath, Path

__all__ = ["SymbolicPath"]

#: Highest derivative in s of the jet, the third (the joint jerk needs it).
_JET_ORDER = 3

Array = NDArray[np.float64]


class SymbolicPath:
    """A :class:`planner.path.Path` for use inside CasADi.

    An :class:`~planner.path.ExpressionPath` is translated exactly: its
    (validated) expression tree becomes a CasADi expression of s, and CasADi
    differentiates it. Any other path is represented by quintic Hermite
    pieces matching q, q' and q'' at breakpoints: 64 equal pieces merged with
    the path's ``knots`` when it has them (a :class:`~planner.path.WaypointPath`
    does), which reproduces a spline of degree ≤ 5 exactly, since its knots
    are among the waypoints' parameters.

    Parameters
    ----------
    path : Path
        The path, s ∈ [0, 1].
    pieces : int
        Number of equal Hermite pieces (before merging the knots).
    """

    def __init__(self, path: Path, pieces: int = 64) -> None:
        self.path = path
        self.exact = isinstance(path, ExpressionPath)
        s = ca.SX.sym("s")
        if isinstance(path, ExpressionPath):
            q = ca.vertcat(*[casadi_expression(e, s) for e in path.expressions])
        else:
            grid = np.linspace(0.0, 1.0, pieces + 1)
            knots = getattr(path, "knots", None)
            if knots is not None:
                grid = np.union1d(grid, np.clip(np.asarray(knots, float), 0.0, 1.0))
            self.breakpoints = grid
            q = self._hermite(s, grid)
        jet = [q]
        for _ in range(_JET_ORDER):
            jet.append(ca.jacobian(jet[-1], s))
        self._jet = jet
        self._s = s
        self._numeric = ca.Function("path_jet", [s], jet)

    def _hermite(self, s: Any, grid: Array) -> Any:
        p = self.path.evaluate(grid)
        delta = np.diff(grid)[:, None]
        ends = np.stack(
            [
                p.q[:-1],
                p.dq[:-1] * delta,
                p.ddq[:-1] * delta**2,
                p.q[1:],
                p.dq[1:] * delta,
                p.ddq[1:] * delta**2,
            ],
            axis=1,
        )  # (M, 6, dimension)
        coefficients = quintic_coefficients(ends)  # (M, 6 powers, dimension)
        inner = ca.DM(grid[1:-1])
        start = ca.pw_const(s, inner, ca.DM(grid[:-1]))
        u = (s - start) / ca.pw_const(s, inner, ca.DM(np.diff(grid)))
        q = []
        for c in range(self.path.dimension):
            k = [ca.pw_const(s, inner, ca.DM(coefficients[:, i, c])) for i in range(6)]
            q.append(horner(k, u))
        return ca.vertcat(*q)

    def symbolic(self, s: Any) -> list[Any]:
        """q(s), q'(s), q''(s), q'''(s) as CasADi column vectors (dimension,)."""
        return list(ca.Function("path", [self._s], self._jet)(s))

    def jet(self, s: ArrayLike) -> Array:
        """Q … q''' of the CasADi form at s, shape (4, n, dimension)."""
        s = np.atleast_1d(np.asarray(s, float))
        out = self._numeric.map(s.size)(s.reshape(1, -1))
        return np.stack([np.array(o).T for o in out])
