"""The slices' vertices by clipping equal the brute-force pairwise enumeration.

:func:`planner.support.slice_vertices` cuts the box by the slice's lines one
after another; a vertex of the slice polygon is, equally, an intersection of
two of its lines that meets every row. Random slices (many rows, some
redundant, some cutting the polygon away entirely) must give the same vertex
sets both ways, with and without ``select``.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.support import SELECT, LiveRows, slice_vertices


def pairwise(A: np.ndarray, b: np.ndarray, pairs_of: np.ndarray) -> set[tuple[float, ...]]:
    """Intersections of two lines of ``pairs_of`` (indices into A, b) meeting every row."""
    out = set()
    for i in pairs_of:
        for j in pairs_of:
            if j <= i:
                continue
            M = np.array([A[i], A[j]])
            if abs(np.linalg.det(M)) < 1e-9:
                continue
            v = np.linalg.solve(M, [b[i], b[j]])
            if np.all(A @ v <= b + 1e-9 * (np.abs(A) @ np.abs(v) + np.abs(b))):
                out.add(tuple(np.round(v, 7)))
    return out


def rows_of(rng: np.random.Generator, n: int, L: int, d: int) -> LiveRows:
    """Random live rows about the origin in the box |u| ≤ 3, |x| ≤ 2."""
    P = rng.normal(size=(n, L, 2))
    E = rng.normal(size=(n, L, d))
    h = rng.uniform(0.2, 4.0, size=(n, L))
    box = np.broadcast_to([3.0, 2.0], (n, 2)).copy()
    count = np.full(n, L, dtype=np.intp)
    return LiveRows(P, E, h, h.copy(), count, box, np.ones(n), np.ones(n))


@pytest.mark.parametrize("use_select", [False, True])
def test_clipped_slices_have_the_pairwise_vertices(use_select):
    rng = np.random.default_rng(7)
    n, m, L, d = 12, 3, 9, 3
    rows = rows_of(rng, n, L, d)
    lam = 0.5 * rng.normal(size=(n, m, d))
    select = rng.random((n, m, L)) < 0.5 if use_select else None
    if select is not None:
        # Only the first SELECT selected rows are used: keep it within the cap.
        select &= np.cumsum(select, axis=2) <= SELECT
    v = slice_vertices(rows, lam, select)
    eye = np.array([[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]])
    empty = 0
    for i in range(n):
        A = np.concatenate([rows.P[i], eye])
        for k in range(m):
            b = np.concatenate([rows.h[i] - rows.E[i] @ lam[i, k], [3.0, 3.0, 2.0, 2.0]])
            chosen = np.arange(L) if select is None else np.flatnonzero(select[i, k])
            expected = pairwise(A, b, np.concatenate([chosen, L + np.arange(4)]))
            got = v[i, k][np.all(np.isfinite(v[i, k]), axis=1)]
            assert {tuple(np.round(p, 7)) for p in got} == expected, (i, k)
            empty += not expected
    assert empty < n * m  # the test saw polygons, not only empty slices


def test_unchecked_slices_are_the_clipped_polygons_superset_of_the_checked():
    """check=False adds only the selected rows' polygon vertices that break another row."""
    rng = np.random.default_rng(11)
    n, m, L, d = 10, 3, 9, 3
    rows = rows_of(rng, n, L, d)
    lam = 0.5 * rng.normal(size=(n, m, d))
    select = rng.random((n, m, L)) < 0.5
    select &= np.cumsum(select, axis=2) <= SELECT
    extra = 0
    for sel in (None, select):
        checked = slice_vertices(rows, lam, sel)
        loose = slice_vertices(rows, lam, sel, check=False)
        for i in range(n):
            for k in range(m):
                a = {tuple(np.round(p, 9)) for p in checked[i, k] if np.all(np.isfinite(p))}
                b = {tuple(np.round(p, 9)) for p in loose[i, k] if np.all(np.isfinite(p))}
                assert a <= b
                if sel is None:
                    assert a == b  # every row cut the polygon: nothing to drop
                extra += len(b - a)
    assert extra > 0  # the selected case did have vertices to drop


def test_certified_slices_is_certified_with_one_lambda_per_slice():
    """Points grouped by slice pass exactly where certified() passes them one by one.

    Half the rows are made active at a third of the points (h = their
    left-hand side, then one step inside or beyond), so the test decides at
    the boundary; points beyond the cone and NaN fail too.
    """
    from planner.support import certified, certified_slices

    rng = np.random.default_rng(5)
    n, m, V, c, d = 4, 3, 5, 7, 3
    p, e = rng.normal(size=(n, c, 2)), rng.normal(size=(n, c, d))
    lam = 0.3 * rng.normal(size=(n, m, d))
    w = rng.normal(size=(n, m, V, 2))
    w[0, 0, 0] = np.nan
    lhs = np.einsum("nmvc,nrc->nmvr", w, p) + np.einsum("nmd,nrd->nmr", lam, e)[:, :, None]
    h = np.nanmax(lhs, axis=(1, 2)) * rng.uniform(0.7, 1.0, size=(n, c))
    h[:, ::2] = lhs[:, 1, 2, ::2] + rng.choice([-1e-9, 1e-9], size=(n, (c + 1) // 2))
    r = np.linalg.norm(lam, axis=2).max(axis=1) * 0.95
    got = certified_slices(p, e, h, r, w, lam)
    flat = np.broadcast_to(lam[:, :, None], (n, m, V, d)).reshape(n, m * V, d)
    want = certified(p, e, h, r, w.reshape(n, m * V, 2), flat).reshape(n, m, V)
    assert np.array_equal(got, want)
    assert 0 < got.sum() < got.size  # both outcomes occur
