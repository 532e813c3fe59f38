"""Batched exact 2-D convex hulls (for pruning redundant constraint rows) and padded polygons.

A set of half-planes pᵣ · z ≤ 1 (with z = 0 strictly inside) has, as its
non-redundant members, the vertices of conv({pᵣ} ∪ {0}) other than 0 (polar
duality). :func:`hull_mask` finds those vertices for many point sets at once:
sort the points by angle about an interior point, then repeatedly delete every
reflex vertex of the star-shaped polygon. A reflex vertex lies inside the
triangle of the centre and its two neighbours, so it is not a hull vertex and
all of them can go at once; when none is left the polygon is the hull.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Sets of more points than this are thinned by :func:`_outside_extremes` first.
_EXTREMES_ABOVE = 32
#: Turns below this fraction of the product of the edge lengths count as straight.
_COLLINEAR = 1e-13


def _cross(a: Array, b: Array) -> Array:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def _outside_extremes(points: Array, valid: Mask, directions: int = 16) -> Mask:
    """Drop points strictly inside the polygon of the extreme points in a few directions.

    The Akl–Toussaint heuristic: extreme points are hull vertices, so every
    point strictly inside their convex polygon is not. Cheap (n m D) and it
    leaves few points for the exact pass.
    """
    theta = 2.0 * np.pi * np.arange(directions) / directions
    D = np.stack([np.cos(theta), np.sin(theta)])
    proj = np.where(valid[..., None], points @ D, -np.inf)
    ext = np.argmax(proj, axis=1)
    V = np.take_along_axis(points, ext[..., None], axis=1)
    edge = np.roll(V, -1, axis=1) - V
    side = _cross(edge[:, None, :, :], points[:, :, None, :] - V[:, None, :, :])
    length = np.hypot(edge[..., 0], edge[..., 1])[:, None, :]
    scale = np.abs(points).max(axis=(1, 2))[:, None, None] + 1e-300
    degenerate = length <= 1e-12 * scale
    inside = np.all((side > 1e-9 * length * scale) | degenerate, axis=2)
    inside &= ~np.all(degenerate, axis=2)
    return valid & ~inside


def hull_mask(points: Array, valid: Mask) -> Mask:
    """Which points are vertices of the convex hull of their set, batched.

    Parameters
    ----------
    points : ndarray, shape (n, m, 2)
        n sets of m points.
    valid : ndarray of bool, shape (n, m)
        Which points belong to each set.

    Returns
    -------
    ndarray of bool, shape (n, m)
        True at hull vertices. Points strictly inside, on an edge between two
        vertices, or repeating another point are False. Sets of fewer than 3
        valid points keep all of them.
    """
    n, m, _ = points.shape
    points = np.where(valid[..., None], points, 0.0)
    if m > _EXTREMES_ABOVE:  # for a few points the exact pass alone is cheaper
        valid = _outside_extremes(points, valid)
    # Compact the survivors to the front and drop the columns nobody uses.
    first = np.argsort(~valid, axis=1, kind="stable")
    width = max(int(valid.sum(axis=1).max(initial=0)), 1)
    first = first[:, :width]
    sub = _hull_mask(
        np.take_along_axis(points, first[..., None], axis=1),
        np.take_along_axis(valid, first, axis=1),
    )
    out = np.zeros((n, m), dtype=bool)
    rows = np.broadcast_to(np.arange(n)[:, None], first.shape)
    out[rows[sub], first[sub]] = True
    return out


def _hull_mask(points: Array, valid: Mask) -> Mask:
    n, m, _ = points.shape
    count = valid.sum(axis=1)
    centre = np.where(valid[..., None], points, 0.0).sum(axis=1) / np.maximum(count, 1)[:, None]
    rel = points - centre[:, None, :]
    angle = np.where(valid, np.arctan2(rel[..., 1], rel[..., 0]), np.inf)
    radius = np.hypot(rel[..., 0], rel[..., 1])
    order = np.lexsort((radius, angle), axis=1)
    P = np.take_along_axis(points, order[..., None], axis=1)
    idx = np.broadcast_to(np.arange(m), (n, m))
    alive = np.take_along_axis(valid, order, axis=1)
    rows = np.arange(n)[:, None]
    # Repeated points: keep the last of each run of equal points.
    nxt = np.where(idx + 1 < count[:, None], idx + 1, 0)
    scale = np.abs(P).max(axis=(1, 2), keepdims=True)[..., 0] + 1e-300
    same = np.all(np.abs(P[rows, nxt] - P) <= 1e-14 * scale[..., None], axis=2)
    alive &= ~(same & (count[:, None] > 1) & (nxt != idx))
    perm = np.array(idx)
    active = np.flatnonzero(count >= 3)
    for _ in range(m):
        if active.size == 0:
            break
        # Compact the live points of the sets still changing, and trim the width.
        sub_alive = alive[active]
        k = sub_alive.sum(axis=1)
        pos = np.argsort(~sub_alive, axis=1, kind="stable")
        w = max(int(k.max()), 1)
        sub_perm = np.take_along_axis(perm[active], pos, axis=1)[:, :w]
        sub_alive = np.arange(w)[None, :] < k[:, None]
        Q = P[active[:, None], sub_perm]
        kk = np.maximum(k, 1)[:, None]
        j = np.arange(w)[None, :]
        sub_rows = np.arange(active.size)[:, None]
        prev = Q[sub_rows, (j - 1) % kk]
        after = Q[sub_rows, (j + 1) % kk]
        e1, e2 = Q - prev, after - Q
        turn = _cross(e1, e2)
        size = np.hypot(e1[..., 0], e1[..., 1]) * np.hypot(e2[..., 0], e2[..., 1])
        reflex = sub_alive & (k[:, None] >= 3) & (turn <= _COLLINEAR * size)
        perm[active, :w] = sub_perm
        alive[active] = False
        alive[active, :w] = sub_alive & ~reflex
        active = active[reflex.any(axis=1)]
    out = np.zeros((n, m), dtype=bool)
    kept = np.take_along_axis(order, perm, axis=1)
    out[np.broadcast_to(rows, (n, m))[alive], kept[alive]] = True
    return out


def following(used: Mask) -> NDArray[np.intp]:
    """Index of each point's successor in padded cyclic polygons (used first), shape (n, K)."""
    k = used.sum(axis=1)[:, None]
    j = np.arange(used.shape[1])[None, :]
    return np.asarray(np.where(j + 1 < k, j + 1, 0))


def padded_edges(P: Array, used: Mask) -> tuple[Array, Array]:
    """:func:`planner.free_any._edges` of padded polygons (n, K, 2), points first; 0 on padding."""
    Q = np.where(used[..., None], P, 0.0)
    d = np.take_along_axis(Q, following(used)[..., None], axis=1) - Q
    nrm = np.where(used[..., None], np.stack([d[..., 1], -d[..., 0]], axis=-1), 0.0)
    return nrm, np.sum(nrm * Q, axis=2)


def distinct_padded(P: Array, used: Mask, rtol: float) -> tuple[Array, Mask]:
    """:func:`planner.free_any._distinct` of padded polygons (n, K, 2), compacted again.

    A point closer than ``rtol`` of its polygon's extent to its successor is dropped.
    """
    Q = np.where(used[..., None], P, 0.0)
    step = np.linalg.norm(np.take_along_axis(Q, following(used)[..., None], axis=1) - Q, axis=2)
    lo = np.where(used[..., None], P, np.inf).min(axis=1)
    hi = np.where(used[..., None], P, -np.inf).max(axis=1)
    extent = np.where(used.any(axis=1), (hi - lo).max(axis=1), 0.0)
    keep = used & (step > rtol * np.maximum(extent, 1e-300)[:, None])
    first = np.zeros_like(used)
    first[:, 0] = used[:, 0]
    keep = np.where(keep.any(axis=1)[:, None], keep, first)
    order = np.argsort(~keep, axis=1, kind="stable")
    out = np.take_along_axis(P, order[..., None], axis=1)
    kept = np.take_along_axis(keep, order, axis=1)
    return np.where(kept[..., None], out, np.nan), kept


__all__ = ["distinct_padded", "following", "hull_mask", "padded_edges"]
