"""Geometric paths q(s), s ∈ [0, 1], for planning (MODEL.md §6).

A path is a curve in the platform's independent coordinates (a machine's
:class:`~dynamics.pose.PoseCoordinates`; the paper's q = (z, α, β)) with its
first two derivatives with respect to the path parameter s. Two kinds:

- waypoints: an interpolating B-spline through the points, of degree
  k = min(5, n − 1) for n points (a single polynomial of degree n − 1 for
  n ≤ 5, a quintic spline with not-a-knot ends, C⁴, for n ≥ 6), so always C²
  or better. The knots are chord-length in *joint space*: the parameter of
  waypoint k is the accumulated length Σ ‖d(q_{i+1}) − d(q_i)‖ of the 9 joint
  displacements (m), normalised to [0, 1]. Joint space is where lengths have
  one unit (z is in m, α and β in rad) and where the limits act.
- expression: every coordinate as a whitelisted expression of ``s``
  (:mod:`dynamics.expression`), differentiated exactly.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, make_interp_spline

from dynamics.expression import Expression, parse_expression
from dynamics.kernels import ring
from dynamics.limits import Limits, check_strokes
from dynamics.mechanism import Mechanism
from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError, UnreachablePoseError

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
    q : ndarray, shape (n, dimension)
        The coordinates (the paper's z m, α rad, β rad).
    dq : ndarray, shape (n, dimension)
        q'(s) = dq/ds (m, rad, rad per unit s).
    ddq : ndarray, shape (n, dimension)
        q''(s) = d²q/ds².
    coordinates : PoseCoordinates
        Which coordinates the columns are (the path's).
    """

    s: Array
    q: Array
    dq: Array
    ddq: Array
    coordinates: PoseCoordinates = Z_ALPHA_BETA

    def trajectory(self, qd: Array | None = None, qdd: Array | None = None) -> Trajectory:
        """A :class:`Trajectory` at these poses, with ``t = s`` and the given rates (default 0)."""
        zero = np.zeros_like(self.q)
        return Trajectory.from_arrays(
            self.s,
            self.q,
            zero if qd is None else qd,
            zero if qdd is None else qdd,
            "path",
            self.coordinates,
        )


class Path(abc.ABC):
    """A geometric path q(s) on s ∈ [0, 1] with exact first and second derivatives."""

    #: ``"waypoints"`` or ``"expression"``.
    kind: str
    #: The coordinates of q (the machine's).
    coordinates: PoseCoordinates

    @property
    def dimension(self) -> int:
        """Number of coordinates, the columns of q."""
        return self.coordinates.dimension

    @abc.abstractmethod
    def _evaluate(self, s: Array) -> tuple[Array, Array, Array]:
        """q, q', q'' at ``s``, each shape (n, dimension)."""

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
        return PathPoints(s=ss, q=q, dq=dq, ddq=ddq, coordinates=self.coordinates)


class WaypointPath(Path):
    """An interpolating spline through waypoints, chord-length knots in joint space.

    Parameters
    ----------
    points : ndarray, shape (n, dimension)
        Waypoints in the coordinates (the paper's z m, α rad, β rad), n ≥ 2.
    knots : ndarray, shape (n,)
        Path parameter of each waypoint, 0 = knots[0] < … < knots[-1] = 1.
    coordinates : PoseCoordinates
        Which coordinates the columns are.
    """

    kind = "waypoints"

    def __init__(
        self, points: Array, knots: Array, coordinates: PoseCoordinates = Z_ALPHA_BETA
    ) -> None:
        self.coordinates = coordinates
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
        n = self.dimension
        q, dq, ddq = (np.asarray(sp(s), dtype=float).reshape(-1, n) for sp in self._splines)
        return q, dq, ddq


class ExpressionPath(Path):
    """Every coordinate as an expression of ``s``, differentiated exactly.

    Parameters
    ----------
    expressions : mapping of str to str
        Coordinate name → expression of ``s``
        (:func:`dynamics.expression.parse_expression`), one for each of the
        coordinates' names (in any order; q's columns follow the coordinates).
    coordinates : PoseCoordinates
        Which coordinates the path is in (the machine's).
    field : str
        Configuration prefix for messages.

    Raises
    ------
    ConfigError
        For a missing or unknown coordinate (naming the expected ones) or a bad
        expression (naming ``field.<coordinate>``).
    """

    kind = "expression"

    def __init__(
        self,
        expressions: Mapping[str, str],
        coordinates: PoseCoordinates = Z_ALPHA_BETA,
        field: str = "path",
    ) -> None:
        names = coordinates.names
        missing = [n for n in names if n not in expressions]
        unknown = [n for n in expressions if n not in names]
        if missing or unknown:
            raise ConfigError(
                f"{field}: expressions of {' '.join(map(str, expressions)) or 'nothing'}; "
                f"expected one of s for each of the {coordinates.dimension} coordinates "
                f"{' '.join(names)}"
            )
        self.coordinates = coordinates
        self.texts = tuple(expressions[n] for n in names)
        self._expressions = tuple(
            parse_expression(text, "s", f"{field}.{name}")
            for name, text in zip(names, self.texts, strict=True)
        )

    @property
    def expressions(self) -> tuple[Expression, ...]:
        """The parsed (validated) expressions, in the order of the coordinates."""
        return self._expressions

    def _evaluate(self, s: Array) -> tuple[Array, Array, Array]:
        jets = np.stack([e.evaluate(s, order=2) for e in self._expressions], axis=-1)
        return jets[0], jets[1], jets[2]


def joint_displacements(mech: Mechanism, q: Array) -> Array:
    """Joint displacements at poses ``q`` (shape (n, dimension)), shape (n, n_joints), m.

    Positions only: the pose (P, R) of :meth:`~dynamics.pose.Coordinates.pose`,
    the joint centres S_p = P + R λ_p and d_ij = (S_i − O_i)·n_j, without the
    rates :func:`dynamics.kinematics.platform_state` also computes (the same
    sums, so the same values; about a third of its cost).
    """
    try:
        P, R = mech.coordinates.pose(q, mech.closure)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(f"path at sample {exc.sample}: {exc}", exc.sample) from None
    jp, jd = mech.joint_positioner, mech.joint_direction
    zeta = ring(R, mech.closure.anchors)  # (n, n_pos, 3)
    return np.asarray(P[:, jd] + zeta[:, jp, jd] - mech.origins[jp, jd])


def path_from_waypoints(
    points: Sequence[Sequence[float]] | Array,
    mech: Mechanism,
    field: str = "path.points",
    labels: Sequence[str] | None = None,
) -> WaypointPath:
    """A C²-or-better interpolating spline through waypoints (see the module notes).

    Parameters
    ----------
    points : array_like, shape (n, dimension)
        Waypoints in the machine's coordinates (the paper's z m, α rad, β rad),
        n ≥ 2, finite.
    mech : Mechanism
        The machine: its coordinates, and the knots are chord lengths of its
        joint displacements.
    field : str
        Configuration field named in messages.
    labels : sequence of str, optional
        The field of each point, when the points come from several
        (``plan.start``, ``plan.via[0]``, ``plan.goal``); default ``field[k]``.

    Returns
    -------
    WaypointPath

    Raises
    ------
    ConfigError
        For fewer than 2 points, a wrong shape, a non-finite value, or two
        consecutive waypoints at the same joint displacements.
    """
    coords = mech.coordinates
    pts = np.array(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != coords.dimension or pts.shape[0] < 2:
        raise ConfigError(
            f"{field}: shape {pts.shape}; expected at least 2 points [{', '.join(coords.names)}]"
        )
    label = list(labels) if labels is not None else [f"{field}[{k}]" for k in range(len(pts))]

    def named(row: Array) -> str:  # by name: the point may have been given in another order
        pairs = zip(coords.names, row, strict=True)
        return "{" + ", ".join(f"{n}: {float(v)!r}" for n, v in pairs) + "}"

    if not np.all(np.isfinite(pts)):
        k = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise ConfigError(f"{label[k]} = {named(pts[k])}; expected finite numbers")
    d = joint_displacements(mech, pts)
    chord = np.linalg.norm(np.diff(d, axis=0), axis=1)
    if np.any(chord <= 1e-12):
        k = int(np.flatnonzero(chord <= 1e-12)[0])
        raise ConfigError(
            f"{label[k + 1]} = {named(pts[k + 1])} repeats {label[k]}; "
            "expected consecutive waypoints at different poses"
        )
    knots = np.concatenate([[0.0], np.cumsum(chord)])
    knots /= knots[-1]
    knots[-1] = 1.0
    return WaypointPath(pts, knots, coords)


def path_from_expressions(
    *texts: str, coordinates: PoseCoordinates = Z_ALPHA_BETA, field: str = "path"
) -> ExpressionPath:
    """A path from expressions of ``s``, one per coordinate, in their order.

    See :class:`ExpressionPath`.

    Raises
    ------
    ConfigError
        If the number of expressions is not the coordinates' dimension.
    """
    if len(texts) != coordinates.dimension:
        raise ConfigError(
            f"{field}: {len(texts)} expressions; expected {coordinates.dimension}, "
            f"one for each of {' '.join(coordinates.names)}"
        )
    return ExpressionPath(dict(zip(coordinates.names, texts, strict=True)), coordinates, field)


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


def pose_names(via: int) -> list[str]:
    """``plan.start``, ``plan.via[0]`` … ``plan.goal``: the names of a rest-to-rest's poses."""
    return ["plan.start", *[f"plan.via[{i}]" for i in range(via)], "plan.goal"]


def check_pose_strokes(
    mech: Mechanism, limits: Limits, poses: NDArray[np.float64], names: list[str]
) -> None:
    """Refuse a pose whose joints leave a stroke, naming it, the joint and d, farthest first.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Its strokes.
    poses : ndarray, shape (P, dimension)
        Poses in the machine's coordinates.
    names : list of str
        What to call each (:func:`pose_names`).

    Raises
    ------
    ConfigError
        ``plan.goal = [1.62, 0.0, 0.0]: joint 1z would be at d = 1.38 m, outside its
        stroke [0.7, 1.3] m (see limits.stroke.1z); also 2z at …``.
    """
    d = joint_displacements(mech, poses)
    lo, hi = limits.stroke[:, 0], limits.stroke[:, 1]
    for k, name in enumerate(names):
        bad = np.flatnonzero((d[k] < lo - 1e-12) | (d[k] > hi + 1e-12))
        if bad.size:
            past = np.maximum(lo[bad] - d[k, bad], d[k, bad] - hi[bad])
            order = bad[np.argsort(-past, kind="stable")]  # the farthest out first
            j = int(order[0])
            joint = mech.joint_names[j]
            others = "".join(f"; also {mech.joint_names[i]} at d = {d[k, i]:.6g} m, outside "
                             f"[{lo[i]:g}, {hi[i]:g}] m" for i in order[1:])
            raise ConfigError(
                f"{name} = {poses[k].tolist()}: joint {joint} would be at d = {d[k, j]:.6g} m, "
                f"outside its stroke [{lo[j]:g}, {hi[j]:g}] m (see limits.stroke.{joint})"
                + others
            )


__all__ = [
    "ExpressionPath",
    "Path",
    "PathPoints",
    "WaypointPath",
    "check_path_strokes",
    "check_pose_strokes",
    "pose_names",
    "joint_displacements",
    "path_from_expressions",
    "path_from_waypoints",
]
