"""The allocation-free bound for a redundancy other than 2: a certified inner polygon.

For any r the admissible (s̈, ṡ²) set at a grid point, the projection of
{(u, x, λ): lb ≤ a u + b x + c + E λ ≤ ub, ‖λ‖ ≤ r}, is convex (within the box
of the velocity and acceleration limits, without the drive rows that cannot
bind over it). :func:`inner_hull` brackets it between two polygons
(:mod:`planner.support`):

- inner: the hull of the vertices of slices at fixed λ — λ = 0, and the λ of
  support programmes (one Clarabel SOCP per direction, the exact cone, bounds
  tightened by :data:`SHRINK`) solved at every :data:`ANCHOR_STRIDE`-th grid
  point and interpolated between, the intervals halved in the directions
  that fall short where the gap is over — every vertex checked against every
  drive row and ‖λ‖ ≤ r with the λ that carries it;
- outer: the half-planes θ · w ≤ D(θ) that weak duality gives for the
  programmes' multipliers (refitted at the grid points between) and the box.

Directions where the λ = 0 slice already reaches the box need no programme.
Where the relative area gap between the polygons still exceeds :data:`GAP_RTOL`
the grid point gets its own programmes, refined as :func:`support_hull` does.
The gap reported (``free_hull_gap_max``) is that area gap: a bound on the
inner polygon's error, not an estimate. toppra gets the inner polygon's edges
as rows (:func:`hull_rows`). The planar case r = 2 is projected exactly in
:mod:`planner.free`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from planner.coefficients import PathCoefficients
from planner.constraints import GridLimits, Rows
from planner.hull import distinct_padded, padded_edges
from planner.support import (
    SELECT,
    LiveRows,
    box_bound,
    certified,
    certified_slices,
    compact,
    compact_points,
    dual_bound,
    ordered_hull,
    outer_area,
    polygon_area,
    refit,
    slice_vertices,
    solve_support,
)

Array = NDArray[np.float64]
G = TypeVar("G", bound=np.generic)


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
        Vertices (u, x) of the inner polygon at each grid point, counter-clockwise,
        shape (k, 2), 1/s², each one carried by a λ that meets every drive row
        and the cone; empty where no drive row can bind (the set is the box).
    gap : ndarray, shape (n,)
        Area between the inner hull and the certified outer polygon (dual
        bounds of the exact set, unshrunk) over the hull's area; 0 where
        nothing binds, inf where the hull is empty.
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
    """Area of a polygon given by its vertices in order, shape (V, 2) (shoelace)."""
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
    """Directions (rad) and their support points, both ordered by angle."""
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


#: Support programmes are solved first at every this many grid points (of those with
#: live rows); the points between reuse their λ (slices) and multipliers (bounds),
#: and intervals are halved where that leaves the gap over (:func:`_anchored`).
ANCHOR_STRIDE = 32
#: Clarabel's gap and feasibility tolerances at the anchors (the allocation's are
#: 1e-10). Only their λ and multipliers are used, and the slices and bounds made
#: from them are checked on their own; measured on 4ppps 'all' (stride 32), the
#: slices at λ interpolated between 1e-8 solutions fall short at 31 of 500 grid
#: points, between 1e-10 ones at 441 (the bounds are the same).
ANCHOR_TOL = 1e-8
#: A row is active at a support point where its multiplier exceeds this fraction of the largest.
ACTIVE_RTOL = 1e-6
#: Directions of the first round (equally spaced).
FIRST_DIRECTIONS = 8


def _angles(count: int) -> Array:
    """``count`` evenly spaced directions on [0, 2π), rad, shape (count,)."""
    return np.asarray(2 * np.pi * np.arange(count) / count)


def _unit(angles: Array) -> Array:
    """Unit vectors (cos, sin) of ``angles`` (rad), shape (..., 2)."""
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1)


Full = tuple[Array, Array, Array]


def _slices(
    rows: LiveRows, full: Full, lam: Array, select: NDArray[np.bool_] | None = None
) -> Array:
    """Certified vertices of the slices λ (n, m, d), NaN-padded, shape (n, V, 2).

    ``select`` (n, m, L): the rows each slice forms its vertices from
    (:func:`planner.support.slice_vertices`); all where None.
    """
    n, m, _ = lam.shape
    v = slice_vertices(rows, lam, select, check=False)  # checked exactly here
    ok = certified_slices(*full, rows.r, v, lam)
    w = np.where(ok[..., None], v, np.nan).reshape(n, -1, 2)
    return compact_points(w, w)[0]


def _relative(outer: Array, inner: Array) -> Array:
    """Relative area gap outer / inner − 1 (≥ 0), inf where the inner area is not positive."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(np.where(inner > 0, np.maximum(outer / inner - 1.0, 0.0), np.inf))


def _gap(pts: Array, theta: Array, D: Array) -> tuple[Array, Array, NDArray[np.bool_], Array]:
    """Relative area gap of the points' hull to the outer polygon θ · w ≤ D; hull; outer area.

    ``pts`` (n, V, 2) NaN-padded; ``theta`` (n, M, 2) and ``D`` (n, M), any order.
    """
    hull, used = ordered_hull(pts)
    outer = outer_area(theta, D)
    return _relative(outer, polygon_area(hull, used)), hull, used, outer


def _bounds(rows: LiveRows, theta: Array, y: Array) -> Array:
    """min(box, dual bound of each y, raw and refitted) per grid point and direction, (n, M).

    ``y`` (n, M, c, L): c candidate multipliers per direction (0 gives the box).
    """
    n, M, c, L = y.shape
    D = np.broadcast_to((rows.box @ np.abs(theta).T)[..., None], (n, M, c)).copy()
    i, j, k = np.nonzero(y.any(axis=3))
    if i.size:
        sub, th, yy = rows.take(i), theta[j], y[i, j, k]
        D[i, j, k] = np.minimum(dual_bound(sub, refit(sub, yy, th), th), dual_bound(sub, yy, th))
    return np.minimum(D.min(axis=2), rows.box @ np.abs(theta).T)


def _between(
    have: NDArray[np.bool_], lam: Array, y: Array, q: NDArray[np.intp], r_inner: Array
) -> tuple[Array, NDArray[np.bool_], Array]:
    """One direction's λ (k, d), slice rows (k, L) and multipliers y (k, 1, L) at grid points q.

    ``have`` (m,): the grid points whose own programme solved this direction,
    ``lam`` (m, d) and ``y`` (m, L) its λ and multipliers there. λ: linear in
    the index between the nearest solved points on either side (the one side's
    where there is one), put on the sphere ‖λ‖ = r_inner where both are on it;
    0 with no rows where none solved. Rows: those active (y > 0) at either, the
    largest y first. y: their interpolation (refitted by :func:`_bounds`).
    """
    a = np.flatnonzero(have)
    k, L = q.size, y.shape[1]
    if a.size == 0:
        return np.zeros((k, lam.shape[1])), np.zeros((k, L), dtype=bool), np.zeros((k, 1, L))
    right = np.minimum(np.searchsorted(a, q), a.size - 1)
    left = np.where(a[right] <= q, right, right - 1)
    has_l, has_r = left >= 0, a[right] >= q
    al, ar = a[np.maximum(left, 0)], a[right]
    t = np.where(has_l & has_r, (q - al) / np.maximum(ar - al, 1), np.where(has_l, 0.0, 1.0))
    lam_q = (1 - t)[:, None] * lam[al] + t[:, None] * lam[ar]
    rim = r_inner * (1 - 1e-6)
    on = np.linalg.norm(lam[al], axis=1) >= rim[al]
    on &= np.linalg.norm(lam[ar], axis=1) >= rim[ar]
    norm = np.linalg.norm(lam_q, axis=1)
    scale = np.where(on & (norm > 0), r_inner[q] / np.where(norm > 0, norm, 1.0), 1.0)
    yl, yr = y[al], y[ar]
    weight = np.maximum(yl, yr)
    active = weight > ACTIVE_RTOL * np.maximum(weight.max(axis=1, keepdims=True), 1e-300)
    rank = np.argsort(np.argsort(-np.where(active, weight, -1.0), axis=1), axis=1)
    ym = (1 - t)[:, None] * yl + t[:, None] * yr
    return lam_q * scale[:, None], active & (rank < SELECT), ym[:, None]


def _asked(have: NDArray[np.bool_], short: NDArray[np.bool_], bad: NDArray[np.intp]) -> Array:
    """Where to solve next for one direction: the middle of each interval holding a short point.

    ``have`` (m,): solved grid points; ``short`` (k,): which of the grid
    points ``bad`` fall short in this direction. An interval between two
    solved points gets its middle; a point outside all of them or next to
    one's ends (nothing between) its own. Returns the grid points (sorted,
    unique), none already solved.
    """
    i = bad[short & ~have[bad]]
    a = np.flatnonzero(have)
    if a.size == 0:
        return np.unique(i)
    right = np.minimum(np.searchsorted(a, i), a.size - 1)
    left = right - 1
    inside = (left >= 0) & (a[right] > i)
    mid = np.where(inside, (a[np.maximum(left, 0)] + a[right]) // 2, i)
    return np.unique(np.where(have[mid], i, mid))


def _anchored(
    rows: LiveRows, full: Full, theta: Array, pts0: Array, need: NDArray[np.bool_], gap_rtol: float
) -> tuple[Array, Array, tuple[Array, Array, NDArray[np.bool_], Array]]:
    """Slices and bounds from programmes at anchors, halving intervals where the gap is over.

    The directions θ (M, 2) that ``need`` (m, M) marks (λ = 0 does not reach
    the box) are solved at every :data:`ANCHOR_STRIDE`-th grid point; every
    grid point gets slices at the interpolated λ (:func:`_between`) and the
    dual bounds of the interpolated and refitted multipliers. Where its gap
    exceeds ``gap_rtol``, each direction its slices fall short in (reach below
    (1 − gap_rtol) of the bound) is solved in the middle of the interval
    around it, and such points are redone (the others are already within the
    gap) — until no interval is left to halve. Returns the points (m, V, 2)
    (``pts0`` (m, V0, 2) and the slices' vertices, NaN-padded), the bounds
    (m, M) and what :func:`_gap` gives for them (gap, hull, its mask, outer
    area).
    """
    m, L, d = rows.E.shape
    M = theta.shape[0]
    have = np.zeros((m, M), dtype=bool)
    lam_s, y_s = np.zeros((m, M, d)), np.zeros((m, M, L))
    ask = np.zeros((m, M), dtype=bool)
    first = np.unique(np.append(np.arange(0, m, ANCHOR_STRIDE), m - 1))
    ask[first] = need[first]
    pts, D = pts0, rows.box @ np.abs(theta).T
    redo = np.ones(m, dtype=bool)
    thetas = np.broadcast_to(theta, (m, M, 2))
    g, outer = np.zeros(m), np.zeros(m)
    hull, used_h = np.zeros((m, 0, 2)), np.zeros((m, 0), dtype=bool)
    while True:
        i, j = np.nonzero(ask)
        if i.size:
            _, lam_s[i, j], y_s[i, j] = solve_support(rows.take(i), theta[j], tol=ANCHOR_TOL)
            have |= ask
        q = np.flatnonzero(redo)
        used = np.flatnonzero(have.any(axis=0))  # the directions with a slice
        parts = [_between(have[:, k], lam_s[:, k], y_s[:, k], q, rows.r_inner) for k in used]
        y = np.zeros((q.size, M, 1, L))
        sub, new = rows.take(q), pts0[q]
        if parts:
            lam = np.stack([p[0] for p in parts], axis=1)
            sel = np.stack([p[1] for p in parts], axis=1)
            y[:, used] = np.stack([p[2] for p in parts], axis=1)
            new = np.concatenate([new, _slices(sub, _full_of(full, q), lam, sel)], axis=1)
        D[q] = np.minimum(D[q], _bounds(sub, theta, y))  # all of them bound S
        width = max(new.shape[1], pts.shape[1])
        pts = _pad(pts, width, np.nan)
        pts[q] = _pad(new, width, np.nan)
        g[q], hull_q, used_q, outer[q] = _gap(pts[q], thetas[q], D[q])
        width = max(hull_q.shape[1], hull.shape[1])
        hull, used_h = _pad(hull, width, np.nan), _pad(used_h, width, False)
        hull[q], used_h[q] = _pad(hull_q, width, np.nan), _pad(used_q, width, False)
        bad = q[g[q] > gap_rtol]
        with np.errstate(invalid="ignore"):
            reach = np.nanmax(pts[bad] @ theta.T, axis=1, initial=-np.inf)
        short = reach < (1.0 - gap_rtol) * D[bad]
        ask[:] = False
        for k in range(M):
            ask[_asked(have[:, k], short[:, k], bad), k] = True
        # The points already within the gap keep their slices and bounds.
        redo[:] = False
        redo[bad] = True
        if not ask.any():
            return pts, D, (g, hull, used_h, outer)


def _refine(rows: LiveRows, full: Full, pts: Array, gap_rtol: float) -> tuple[Array, Array, Array]:
    """Own support programmes at these grid points, refined as :func:`support_hull` does.

    Every round solves the pending directions of all the grid points at once;
    a grid point stops when the tangent lines through its support points are
    within ``gap_rtol`` of their hull (or at :data:`MAX_DIRECTIONS`). Returns
    the points (n, V, 2) with the certified support points added, and each
    grid point's directions (n, M, 2) with their dual bounds (n, M), padded by
    repeating the last.
    """
    n, _, d = rows.E.shape
    todo = {i: list(_angles(FIRST_DIRECTIONS)) for i in range(n)}
    angles: dict[int, list[float]] = {i: [] for i in todo}
    found: dict[int, list[Array]] = {i: [] for i in todo}
    bounds: dict[int, list[float]] = {i: [] for i in todo}
    lams: dict[int, list[Array]] = {i: [] for i in todo}
    while todo:
        k = np.array([i for i, t in todo.items() for _ in t], dtype=np.intp)
        ang = np.array([a for t in todo.values() for a in t])
        theta = _unit(ang)
        sub = rows.take(k)
        w, lam, y = solve_support(sub, theta)
        bound = np.minimum(dual_bound(sub, y, theta), box_bound(sub.box, theta))
        for j, i in enumerate(k.tolist()):
            angles[i].append(float(ang[j]))
            found[i].append(w[j])
            bounds[i].append(float(bound[j]))
            lams[i].append(lam[j])
        todo = {}
        for i in {int(i) for i in k}:
            if not np.all(np.isfinite(found[i])):
                continue  # Clarabel finds the set empty: nothing to refine
            A, P = _sorted(angles[i], found[i])
            _, new = _next_angles(A, P, gap_rtol)
            if new:
                todo[i] = new
    width = max(len(a) for a in angles.values())
    theta_all, D = np.zeros((n, width, 2)), np.zeros((n, width))
    own_w, own_lam = np.full((n, width, 2), np.nan), np.zeros((n, width, d))
    for i, a_i in angles.items():
        pad = width - len(a_i)
        theta_all[i] = _unit(np.asarray(a_i + [a_i[-1]] * pad))
        D[i] = bounds[i] + [bounds[i][-1]] * pad
        own_w[i, : len(a_i)], own_lam[i, : len(a_i)] = found[i], lams[i]
    ok = certified(*full, rows.r, own_w, own_lam)
    return np.concatenate([pts, np.where(ok[..., None], own_w, np.nan)], axis=1), theta_all, D


def _full_of(full: Full, idx: NDArray[np.intp]) -> Full:
    """All drive rows (p, e, h_exact) of the grid points ``idx``."""
    return full[0][idx], full[1][idx], full[2][idx]


def _pad(a: NDArray[G], width: int, fill: float | bool) -> NDArray[G]:
    """``a`` (m, K, ...) padded with ``fill`` along axis 1 to ``width`` columns."""
    extra = np.full((a.shape[0], width - a.shape[1], *a.shape[2:]), fill, dtype=a.dtype)
    return np.concatenate([a, extra], axis=1)


def support_rows(
    coef: PathCoefficients,
    limits: GridLimits,
    xmax: Array,
    umax: Array,
    fold: Array | None = None,
) -> tuple[NDArray[np.intp], LiveRows, Full]:
    """The grid points where a drive row can bind, their live rows and all their drive rows.

    Returns
    -------
    idx : ndarray of int, shape (m,)
        Grid points where some drive row can bind over the box |u| ≤ umax
        (1e3 max(xmax, 1) where umax is inf), |x| ≤ xmax for some ‖λ‖ ≤ r.
    rows : LiveRows
        Their live rows (bounds tightened by :data:`SHRINK`) and box.
    full : tuple of ndarray
        All drive rows p · w + e · λ ≤ h at them, shapes (m, 2 n_act, 2),
        (m, 2 n_act, d), (m, 2 n_act), N (exact bounds; upper rows then lower).
    """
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
    h_exact = np.concatenate([ub - c, c - lb], axis=1)
    h = h_exact - SHRINK * np.concatenate([mag, mag], axis=1)
    cap = np.where(np.isfinite(umax), umax, 1e3 * np.maximum(xmax, 1.0))
    worst = np.abs(p[..., 0]) * cap[:, None] + np.abs(p[..., 1]) * xmax[:, None]
    live = ~(worst + r[:, None] * np.linalg.norm(e, axis=2) < h)
    idx = np.flatnonzero(live.any(axis=1))
    box = np.stack([cap, xmax], axis=1)[idx]
    rows = compact(p[idx], e[idx], h[idx], h_exact[idx], live[idx], box, r[idx], SHRINK)
    return idx, rows, (p[idx], e[idx], h_exact[idx])


def inner_hull(
    coef: PathCoefficients,
    limits: GridLimits,
    xmax: Array,
    umax: Array,
    fold: Array | None = None,
    gap_rtol: float = GAP_RTOL,
) -> InnerHull:
    """Certified inner polygon of the projected drive/internal-force set at every grid point.

    The exact set {(u, x): ∃λ, lb ≤ a u + b x + c + E λ ≤ ub, ‖λ‖ ≤ r} within
    the box |u| ≤ umax, |x| ≤ xmax is convex. Its inner polygon is the hull of
    the vertices of slices at fixed λ (λ = 0 and the λ of support programmes
    at anchors, interpolated between them, :func:`_anchored`),
    each vertex checked against every row and the cone; its outer polygon the
    half-planes of the programmes' multipliers (:mod:`planner.support`). Where
    their area gap still exceeds ``gap_rtol`` the grid point gets its own support
    programmes, refined as :func:`support_hull` does. Grid points where no
    drive row can bind over the box are skipped (:func:`support_rows`).
    """
    n = coef.drive_a.shape[0]
    gap, rest = np.zeros(n), np.full(n, np.inf)
    points = [np.zeros((0, 2))] * n
    idx, rows, full = support_rows(coef, limits, xmax, umax, fold)
    if idx.size == 0:
        return InnerHull(tuple(points), gap, rest)
    m, L, d = rows.E.shape
    theta = _unit(_angles(FIRST_DIRECTIONS))
    M = theta.shape[0]
    # Slice λ = 0 everywhere; where it reaches the box's support that is exact.
    pts = _slices(rows, full, np.zeros((m, 1, d)))
    with np.errstate(invalid="ignore"):
        reach = np.nanmax(pts @ theta.T, axis=1, initial=-np.inf)
    need = ~(reach >= (rows.box @ np.abs(theta).T) * (1 - 1e-12))
    pts, D, (g, hull, used, outer) = _anchored(rows, full, theta, pts, need, gap_rtol)
    thetas = np.broadcast_to(theta, (m, M, 2))
    bad = np.flatnonzero(g > gap_rtol)
    if bad.size:
        pb, theta_b, Db = _refine(rows.take(bad), _full_of(full, bad), pts[bad], gap_rtol)
        # The first round's bounds still hold: all of them bound the outer polygon.
        both = np.concatenate([thetas[bad], theta_b], axis=1), np.concatenate([D[bad], Db], 1)
        g[bad], hb, ub_, outer[bad] = _gap(pb, *both)
        width = max(hb.shape[1], hull.shape[1])
        hull, used = _pad(hull, width, np.nan), _pad(used, width, False)
        hull[bad], used[bad] = np.nan, False
        hull[bad, : hb.shape[1]], used[bad, : hb.shape[1]] = hb, ub_
    hull, used = distinct_padded(hull, used, DISTINCT_RTOL)
    gap[idx] = _relative(outer, polygon_area(hull, used))  # of the polygon handed on
    nrm, c0 = padded_edges(hull, used)
    top = np.abs(np.where(used[..., None], hull, 0.0)).max(axis=(1, 2))
    scale = np.linalg.norm(nrm, axis=2) * np.maximum(top, 1e-300)[:, None]
    ok = used & (scale > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rest[idx] = np.where(ok, c0 / np.where(ok, scale, 1.0), np.inf).min(axis=1, initial=np.inf)
    rest[idx] = np.where(ok.any(axis=1), rest[idx], -np.inf)
    count = used.sum(axis=1)
    for k, i in enumerate(idx):
        points[i] = hull[k, : count[k]]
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
    count = np.array([P.shape[0] for P in hull.points], dtype=np.intp)
    P = np.zeros((n, max(int(count.max(initial=0)), 1), 2))
    for i, Pi in enumerate(hull.points):
        P[i, : count[i]] = Pi
    used = np.arange(P.shape[1])[None, :] < count[:, None]
    nr, c0 = padded_edges(P, used)
    top = np.where(used, np.abs(c0), 0.0).max(axis=1, initial=0.0)
    ok = used & (c0 > 0) & (np.linalg.norm(nr, axis=2) > 1e-12 * np.maximum(top, 1e-300)[:, None])
    width = max(int(ok.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(~ok, axis=1, kind="stable")[:, :width]
    on = np.take_along_axis(ok, order, axis=1)
    nr = np.take_along_axis(nr, order[..., None], axis=1)
    c0 = np.where(on, np.take_along_axis(c0, order, axis=1), 1.0)
    A, B = np.where(on, nr[..., 0] / c0, 0.0), np.where(on, nr[..., 1] / c0, 0.0)
    label = np.where(on, 0, 1).astype(np.intp)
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
    "support_rows",
]
