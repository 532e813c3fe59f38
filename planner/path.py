"""Geometric paths q(s) = (z, α, β), s ∈ [0, 1], for planning (MODEL.md §6).

A path is a curve in the platform's independent coordinates with its first two
derivatives with respect to the path parameter s. Two kinds:

- waypoints: an interpolating B-spline through the points, of degree
  k = min(5, n − 1) for n points (a single polynomial of degree n − 1 for
  n ≤ 5, a quintic spline with not-a-knot ends, C⁴, for n ≥ 6), so always C²
  or better. The knots are chord-length in *joint space*: the parameter of
  waypoint k is the accumulated length Σ ‖d(q_{i+1}) − d(q_i)‖ of the 9 joint
  displacements (m), normalised to [0, 1]. Joint space is where lengths have
  one unit (z is in m, α and β in rad) and where the limits act.
- expression: z, α, β as whitelisted expressions of ``s``
  (:mod:`dynamics.expression`), differentiated exactly.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, make_interp_spline

from dynamics.expression import Expression, parse_expression
from dynamics.kinematics import joint_state, platform_state
from dynamics.limits import Limits, check_strokes
from dynamics.mechanism import Mechanism
from dynamics.trajectory import COORDINATES, Trajectory
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Samples of the stroke check along s (at least; more for fine grids).
STROKE_SAMPLES = 2001
#: Largest spline degree of a waypoint path.
MAX_DEGREE = 5


@dataclass(frozen=True)
class PathPoints:
    """A path evaluated at path parameters.

    Attributes
    ----------
    s : ndarray, shape (n,)
        Path parameter, in [0, 1].
    q : ndarray, shape (n, 3)
        (z m, α rad, β rad).
    dq : ndarray, shape (n, 3)
        q'(s) = dq/ds (m, rad, rad per unit s).
    ddq : ndarray, shape (n, 3)
        q''(s) = d²q/ds².
    """

    s: Array
    q: Array
    dq: Array
    ddq: Array

    def trajectory(self, qd: Array | None = None, qdd: Array | None = None) -> Trajectory:
        """A :class:`Trajectory` at these poses, with ``t = s`` and the given rates (default 0)."""
        zero = np.zeros_like(self.q)
        return Trajectory.from_arrays(
            self.s, self.q, zero if qd is None else qd, zero if qdd is None else qdd, "path"
        )


class Path(abc.ABC):
    """A geometric path q(s) on s ∈ [0, 1] with exact first and second derivatives."""

    #: ``"waypoints"`` or ``"expression"``.
    kind: str

    @abc.abstractmethod
    def _evaluate(self, s: Array) -> tuple[Array, Array, Array]:
        """q, q', q'' at ``s``, each shape (n, 3)."""

    def evaluate(self, s: ArrayLike) -> PathPoints:
        """Evaluate the path.

        Parameters
        ----------
        s : array_like, shape (n,)
            Path parameters in [0, 1].

        Returns
        -------
        PathPoints
            q, q' and q'' at ``s``.

        Raises
        ------
        ConfigError
            If a value is not finite (naming s).
        """
        ss = np.asarray(s, dtype=float)
        q, dq, ddq = self._evaluate(ss)
        for what, arr in (("q", q), ("q'", dq), ("q''", ddq)):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ConfigError(
                    f"path: {what}(s) is not finite at s = {ss[k]:.6g} ({arr[k].tolist()}); "
                    "expected a finite path on [0, 1]"
                )
        return PathPoints(s=ss, q=q, dq=dq, ddq=ddq)


class WaypointPath(Path):
    """An interpolating spline through waypoints, chord-length knots in joint space.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Waypoints (z m, α rad, β rad), n ≥ 2.
    knots : ndarray, shape (n,)
        Path parameter of each waypoint, 0 = knots[0] < … < knots[-1] = 1.
    """

    kind = "waypoints"

    def __init__(self, points: Array, knots: Array) -> None:
        self.points = points
        self.knots = knots
        self.degree = min(MAX_DEGREE, points.shape[0] - 1)
        spline = make_interp_spline(knots, points, k=self.degree)
        self._splines: list[BSpline] = [spline]
        for order in (1, 2):
            if order <= self.degree:
                self._splines.append(spline.derivative(order))
            else:
                self._splines.append(BSpline(spline.t, np.zeros_like(spline.c), spline.k))

    def _evaluate(self, s: Array) -> tuple[Array, Array, Array]:
        q, dq, ddq = (np.asarray(sp(s), dtype=float).reshape(-1, 3) for sp in self._splines)
        return q, dq, ddq


class ExpressionPath(Path):
    """z, α, β as expressions of ``s``, differentiated exactly.

    Parameters
    ----------
    z, alpha, beta : str
        Expressions of ``s`` (:func:`dynamics.expression.parse_expression`).
    field : str
        Configuration prefix for messages.
    """

    kind = "expression"

    def __init__(self, z: str, alpha: str, beta: str, field: str = "path") -> None:
        self.texts = (z, alpha, beta)
        self._expressions = [
            parse_expression(text, "s", f"{field}.{name}")
            for name, text in zip(COORDINATES, self.texts, strict=True)
        ]

    @property
    def expressions(self) -> tuple[Expression, Expression, Expression]:
        """The parsed (validated) expressions of z, α, β."""
        z, alpha, beta = self._expressions
        return z, alpha, beta

    def _evaluate(self, s: Array) -> tuple[Array, Array, Array]:
        jets = np.stack([e.evaluate(s, order=2) for e in self._expressions], axis=-1)
        return jets[0], jets[1], jets[2]


def joint_displacements(mech: Mechanism, q: Array) -> Array:
    """Joint displacements at poses ``q`` (shape (n, 3)), shape (n, n_joints), m."""
    n = q.shape[0]
    zero = np.zeros_like(q)
    traj = Trajectory.from_arrays(np.arange(n, dtype=float), q, zero, zero, "path")
    return joint_state(mech, platform_state(mech, traj)).d


def path_from_waypoints(
    points: Sequence[Sequence[float]] | Array, mech: Mechanism, field: str = "path.points"
) -> WaypointPath:
    """A C²-or-better interpolating spline through waypoints (see the module notes).

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Waypoints (z m, α rad, β rad), n ≥ 2, finite.
    mech : Mechanism
        The machine: the knots are chord lengths of its joint displacements.
    field : str
        Configuration field named in messages.

    Returns
    -------
    WaypointPath

    Raises
    ------
    ConfigError
        For fewer than 2 points, a wrong shape, a non-finite value, or two
        consecutive waypoints at the same joint displacements.
    """
    pts = np.array(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        raise ConfigError(
            f"{field}: shape {pts.shape}; expected at least 2 points [z, alpha, beta]"
        )
    if not np.all(np.isfinite(pts)):
        k = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise ConfigError(f"{field}[{k}] = {pts[k].tolist()}; expected finite numbers")
    d = joint_displacements(mech, pts)
    chord = np.linalg.norm(np.diff(d, axis=0), axis=1)
    if np.any(chord <= 1e-12):
        k = int(np.flatnonzero(chord <= 1e-12)[0])
        raise ConfigError(
            f"{field}[{k + 1}] = {pts[k + 1].tolist()} repeats {field}[{k}]; "
            "expected consecutive waypoints at different poses"
        )
    knots = np.concatenate([[0.0], np.cumsum(chord)])
    knots /= knots[-1]
    knots[-1] = 1.0
    return WaypointPath(pts, knots)


def path_from_expressions(z: str, alpha: str, beta: str, field: str = "path") -> ExpressionPath:
    """A path from expressions of ``s`` (see :class:`ExpressionPath`)."""
    return ExpressionPath(z, alpha, beta, field)


def check_path_strokes(
    mech: Mechanism, limits: Limits, path: Path, samples: int = STROKE_SAMPLES
) -> None:
    """Refuse a path that leaves a joint stroke anywhere on a dense sampling of s.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Strokes, shape (n_joints, 2), m.
    path : Path
        The path.
    samples : int
        Number of evenly spaced s values checked (at least :data:`STROKE_SAMPLES`).

    Raises
    ------
    ConfigError
        Naming the joint, the value and the s where it leaves its stroke.
    """
    s = np.linspace(0.0, 1.0, max(samples, STROKE_SAMPLES))
    pts = path.evaluate(s)
    d = joint_displacements(mech, pts.q)
    check_strokes(mech, limits, d, s, variable="s")


__all__ = [
    "ExpressionPath",
    "Path",
    "PathPoints",
    "WaypointPath",
    "check_path_strokes",
    "joint_displacements",
    "path_from_expressions",
    "path_from_waypoints",
]
