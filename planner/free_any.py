"""The allocation-free bound for a redundancy other than 2: an inner hull of support points.

For any r the admissible (s̈, ṡ²) set at a grid point, the projection of
{(u, x, λ): lb ≤ a u + b x + c + E λ ≤ ub, ‖λ‖ ≤ r}, is convex. :func:`inner_hull`
computes support points of it in directions of the (u, x) plane — one
Clarabel SOCP each (:func:`allocation.conic.solve`, all grid points and
directions of a refinement round at once), with the exact cone ‖λ‖ ≤ r and
bounds tightened by :data:`SHRINK`, without the drive rows that cannot bind
over the box of the velocity and acceleration limits — refined until the area
between their convex hull (inner: the set is convex) and the tangent lines
through them (outer) is at most :data:`GAP_RTOL` of the hull's area; toppra
gets the hull's edges as rows (:func:`hull_rows`). The planar case r = 2 is
projected exactly in :mod:`planner.free`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from allocation.conic import ConeBatch
from allocation.conic import solve as solve_cones
from planner.coefficients import PathCoefficients
from planner.constraints import GridLimits, Rows
from posture_align.errors import SolverError

Array = NDArray[np.float64]


def acceleration_box(coef: PathCoefficients, limits: GridLimits, xmax: Array) -> Array:
    """Bound on |s̈| implied by the joint accelerations at ṡ² ≤ xmax, shape (n,), 1/s²."""
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (limits.acceleration + np.abs(coef.h) * xmax[:, None]) / np.abs(coef.J)
    bound = np.where(np.abs(coef.J) > 0, bound, np.inf)
    return np.asarray(np.min(bound, axis=1))


#: Refinement stops when the area between the inner hull and the outer bound is
#: below this fraction of the inner hull's area (at every grid point).
GAP_RTOL = 1e-3
#: Directions of the (s̈, ṡ²) plane at most, per grid point.
MAX_DIRECTIONS = 96
#: Support points are computed with bounds tightened by this fraction (Clarabel
#: meets its constraints to ~1e-10; the hull stays inside the exact set).
SHRINK = 1e-7
#: Support points closer than this fraction of the set's extent are one vertex.
DISTINCT_RTOL = 1e-7


@dataclass(frozen=True)
class InnerHull:
    """Inner approximation of the free allocation's (s̈, ṡ²) set, any redundancy.

    Attributes
    ----------
    points : tuple of ndarray, length n
        Support points (u, x) at each grid point, counter-clockwise, shape (k, 2),
        1/s²; empty where no drive row can bind (the set is the box).
    gap : ndarray, shape (n,)
        Area between the inner hull and the outer bound (the tangent lines at
        the support points) over the hull's area; 0 where nothing binds.
    rest_margin : ndarray, shape (n,)
        Smallest normalised margin of the rest state (u = x = 0) to a hull edge
        (inf where nothing binds); ≤ :data:`planner.free.STATIC_TOL` fails at rest.
    """

    points: tuple[Array, ...]
    gap: Array
    rest_margin: Array


def _gaps(theta: Array, pts: Array) -> Array:
    """Area of each triangle between the chord p_k p_k+1 and the tangent lines at both ends."""
    n0, n1 = theta, np.roll(theta, -1, axis=0)
    p0, p1 = pts, np.roll(pts, -1, axis=0)
    h0, h1 = np.sum(n0 * p0, axis=1), np.sum(n1 * p1, axis=1)
    det = n0[:, 0] * n1[:, 1] - n0[:, 1] * n1[:, 0]
    v = np.stack([h0 * n1[:, 1] - h1 * n0[:, 1], n0[:, 0] * h1 - n1[:, 0] * h0], axis=1)
    v = v / np.where(np.abs(det) > 1e-300, det, 1.0)[:, None]
    a, b = p1 - p0, v - p0
    return np.asarray(0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))


def _area(pts: Array) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return float(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def _next_angles(angles: Array, P: Array, gap_rtol: float) -> tuple[float, list[float]]:
    """The relative area gap of sorted directions' support points, and bisectors to add."""
    theta = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    gaps, area = _gaps(theta, P), _area(P)
    rel = float(gaps.sum() / max(area, 1e-300))
    if rel <= gap_rtol or angles.size >= MAX_DIRECTIONS:
        return rel, []
    nxt = np.append(angles[1:], angles[0] + 2 * np.pi)
    worst = gaps > gap_rtol * area / angles.size
    return rel, list(0.5 * (angles + nxt)[worst])


def _sorted(angles: list[float], pts: list[Array]) -> tuple[Array, Array]:
    order = np.argsort(angles)
    return np.asarray(angles)[order], np.asarray(pts)[order]


def support_hull(
    solve: Callable[[Array], Array], gap_rtol: float = GAP_RTOL
) -> tuple[Array, float]:
    """Support points in refined directions until the relative area gap ≤ gap_rtol.

    Returns the points (counter-clockwise, by direction) and the relative gap.
    """
    angles = list(2 * np.pi * np.arange(8) / 8)
    pts = [solve(np.array([np.cos(t), np.sin(t)])) for t in angles]
    while True:
        A, P = _sorted(angles, pts)
        rel, new = _next_angles(A, P, gap_rtol)
        if not new:
            return P, rel
        angles += new
        pts += [solve(np.array([np.cos(t), np.sin(t)])) for t in new]


def _support_points(p: Array, e: Array, h: Array, box: Array, r: Array, angles: Array) -> Array:
    """Max θ·(u, x) over drive rows, ‖λ‖ ≤ r and the box, one SOCP per (point, direction).

    Inputs are per pair, shape (k, ...); z = (λ / r, u, x), :func:`allocation.conic.solve`.
    """
    k, c, d = e.shape
    G = np.zeros((k, c + 4, d + 2))
    G[:, :c, :d], G[:, :c, d:] = e * r[:, None, None], p
    G[:, c:, d:] = [[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]]
    q = np.zeros((k, d + 2))
    q[:, d], q[:, d + 1] = -np.cos(angles), -np.sin(angles)
    batch = ConeBatch(
        np.zeros((k, d + 2, d + 2)), q, G, np.concatenate([h, box], 1), np.zeros(d + 2), d
    )
    z, status = solve_cones(batch)
    bad = [s for s in status if s not in ("Solved", "AlmostSolved")]
    if bad or not np.all(np.isfinite(z)):
        raise SolverError(f"plan: free allocation support programme: Clarabel {bad[:1]}")
    return z[:, d:]


def inner_hull(
    coef: PathCoefficients,
    limits: GridLimits,
    xmax: Array,
    umax: Array,
    fold: Array | None = None,
    gap_rtol: float = GAP_RTOL,
) -> InnerHull:
    """Support points of the projected drive/internal-force set at every grid point (any r).

    The exact set {(u, x): ∃λ, lb ≤ a u + b x + c + E λ ≤ ub, ‖λ‖ ≤ r} within the
    box |u| ≤ umax, |x| ≤ xmax is convex; its support points in any directions
    span an inner approximation, the tangent lines through them an outer one.
    Grid points where no drive row can bind over the box are skipped.
    """
    n, n_act = coef.drive_a.shape
    c = coef.drive_c if fold is None else coef.drive_c + fold
    lb, ub = limits.drive_lower, limits.drive_upper
    mag = limits.drive_magnitude
    r = limits.internal_force
    p = np.stack(
        [
            np.concatenate([coef.drive_a, -coef.drive_a], axis=1),
            np.concatenate([coef.drive_b, -coef.drive_b], axis=1),
        ],
        axis=2,
    )
    e = np.concatenate([coef.drive_per_lambda, -coef.drive_per_lambda], axis=1)
    h = np.concatenate([ub - c, c - lb], axis=1) - SHRINK * np.concatenate([mag, mag], axis=1)
    cap = np.where(np.isfinite(umax), umax, 1e3 * np.maximum(xmax, 1.0))
    worst = np.abs(p[..., 0]) * cap[:, None] + np.abs(p[..., 1]) * xmax[:, None]
    live = ~(worst + r[:, None] * np.linalg.norm(e, axis=2) < h)
    # Rows that cannot bind become 0 ≤ 1, which the cone solver leaves out.
    e_live, p_live = np.where(live[..., None], e, 0.0), np.where(live[..., None], p, 0.0)
    h_live = np.where(live, h, 1.0)
    gap, rest = np.zeros(n), np.full(n, np.inf)
    points = [np.zeros((0, 2))] * n
    box = np.stack([cap, cap, xmax, xmax], axis=1)
    rr = r * (1 - SHRINK)
    todo = {int(i): list(2 * np.pi * np.arange(8) / 8) for i in np.flatnonzero(live.any(axis=1))}
    state: dict[int, tuple[list[float], list[Array]]] = {i: ([], []) for i in todo}
    while todo:
        idx = np.array([i for i, t in todo.items() for _ in t], dtype=np.intp)
        ang = np.array([a for t in todo.values() for a in t])
        z = _support_points(p_live[idx], e_live[idx], h_live[idx], box[idx], rr[idx], ang)
        for i, t, pt in zip(idx, ang, z, strict=True):
            state[int(i)][0].append(float(t))
            state[int(i)][1].append(pt)
        todo = {}
        for i in {int(i) for i in idx}:
            A, P = _sorted(*state[i])
            gap[i], new = _next_angles(A, P, gap_rtol)
            if new:
                todo[i] = new
            else:
                points[i] = P = _distinct(P)
                nrm, c0 = _edges(P)
                scale = np.linalg.norm(nrm, axis=1) * max(float(np.abs(P).max()), 1e-300)
                ok = scale > 0
                rest[i] = float(np.min(c0[ok] / scale[ok])) if ok.any() else -np.inf
    return InnerHull(tuple(points), gap, rest)


def _distinct(P: Array) -> Array:
    """The points without (near-)repeats of their successor: a vertex hit by several directions."""
    step = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    keep = step > DISTINCT_RTOL * max(float(np.ptp(P, axis=0).max()), 1e-300)
    return P[keep] if keep.any() else P[:1]


def _edges(P: Array) -> tuple[Array, Array]:
    """Outward normals and right-hand sides n·z ≤ c0 of a counter-clockwise polygon's edges."""
    d = np.roll(P, -1, axis=0) - P
    nrm = np.stack([d[:, 1], -d[:, 0]], axis=1)
    return nrm, np.sum(nrm * P, axis=1)


def hull_rows(hull: InnerHull, actuators: tuple[str, ...]) -> Rows:
    """The inner hull's edges as rows A u + B x ≤ 1 (scaled by their rest margin)."""
    n = len(hull.points)
    edges = [_edges(P) if P.shape[0] else (np.zeros((0, 2)), np.zeros(0)) for P in hull.points]
    keep = []
    for nr, c0 in edges:
        ok = (c0 > 0) & (np.linalg.norm(nr, axis=1) > 1e-12 * np.abs(c0).max(initial=1e-300))
        keep.append((nr[ok], c0[ok]))
    width = max(max((k[1].size for k in keep), default=0), 1)
    A, B = np.zeros((n, width)), np.zeros((n, width))
    label = np.ones((n, width), dtype=np.intp)
    for i, (nr, c0) in enumerate(keep):
        A[i, : c0.size], B[i, : c0.size] = nr[:, 0] / c0, nr[:, 1] / c0
        label[i, : c0.size] = 0
    name = f"drive {' '.join(actuators)} (free allocation, inner hull, internal-force bound)"
    return Rows(A, B, np.ones((n, width)), np.ones((n, width)), label, (name, "none"))


def free_rows_any(
    coef: PathCoefficients,
    limits: GridLimits,
    xmax: Array,
    fold: Array | None = None,
    gap_rtol: float = GAP_RTOL,
) -> tuple[Rows, InnerHull]:
    """Inner-hull rows of the free allocation for any redundancy (see :func:`inner_hull`)."""
    umax = acceleration_box(coef, limits, xmax)
    hull = inner_hull(coef, limits, xmax, umax, fold, gap_rtol)
    return hull_rows(hull, coef.actuator_names), hull


__all__ = [
    "GAP_RTOL",
    "InnerHull",
    "acceleration_box",
    "free_rows_any",
    "hull_rows",
    "inner_hull",
    "support_hull",
]
