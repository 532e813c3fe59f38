"""Certified inner and outer polygons of the free allocation's (s̈, ṡ²) set, any redundancy.

At a grid point the set is S = {w = (u, x) in the box: ∃λ, ‖λ‖ ≤ r,
P w + E λ ≤ h} (the drive rows that can bind; :mod:`planner.free_any`). Two
cheap facts make it unnecessary to solve a cone programme per direction:

- for a fixed λ with ‖λ‖ ≤ r the slice Q(λ) = {w in the box: P w ≤ h − E λ}
  is a polygon inside S, whose vertices are pairwise intersections of its
  lines (:func:`slice_vertices`, batched); the convex hull of the vertices of
  a few slices is an inner polygon, and every vertex carries the λ that
  certifies it (:func:`certified`);
- for any y ≥ 0 (one weight per drive row) weak duality gives, for every
  direction θ, θ · w ≤ yᵀh + r ‖Eᵀy‖ + ū |θ_u − (Pᵀy)_u| + x̄ |θ_x − (Pᵀy)_x|
  on S (ū, x̄ the box; :func:`dual_bound`), so the half-planes of a few y are
  an outer polygon (:func:`outer_area`).

The slices are λ = 0 and the λ of support programmes (Clarabel, the exact
cone, :func:`solve_support`, block-diagonal) solved at a few grid points and
reused at their neighbours; the y are those programmes' multipliers, refitted
to each neighbour (:func:`refit`). The area between the two polygons bounds
the error of the inner one whatever the solver did, so the gap reported is a
bound, not an estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from allocation.cone_batch import clarabel_settings
from planner.hull import hull_mask
from posture_align.errors import SolverError

try:
    import clarabel
except ImportError as exc:  # a core dependency; named if it is missing all the same
    raise SolverError(
        f"plan: the free allocation at a redundancy other than 2 needs the package "
        f"{exc.name!r}, which is not installed"
    ) from exc

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Clarabel's tolerances (those of :mod:`allocation.cone_batch`).
#: Support programmes per block-diagonal Clarabel programme (measured: larger
#: blocks take more iterations for all, smaller ones more calls).
BLOCK = 32
#: Drive rows a slice near a support point forms vertices from, at most.
SELECT = 6
#: Rounding allowed on a slice's own (already tightened) rows, relative.
_ROUNDING = 1e-12


@dataclass(frozen=True)
class LiveRows:
    """The drive rows that can bind at each grid point, compacted; padding rows are 0 ≤ 1.

    Attributes
    ----------
    P : ndarray, shape (n, L, 2)
        Coefficients of (u, x), N s².
    E : ndarray, shape (n, L, d)
        Coefficients of λ, 1.
    h : ndarray, shape (n, L)
        Right-hand sides tightened by the solver margin, N.
    h_exact : ndarray, shape (n, L)
        The exact right-hand sides, N (1 on padding).
    count : ndarray of int, shape (n,)
        Live rows of each grid point (the first ``count`` columns).
    box : ndarray, shape (n, 2)
        ū and x̄ of the box |u| ≤ ū, |x| ≤ x̄, 1/s².
    r : ndarray, shape (n,)
        The internal-force bound, N.
    r_inner : ndarray, shape (n,)
        The bound the slices use (tightened by the solver margin), N.
    """

    P: Array
    E: Array
    h: Array
    h_exact: Array
    count: NDArray[np.intp]
    box: Array
    r: Array
    r_inner: Array

    def take(self, idx: NDArray[np.intp]) -> LiveRows:
        """The rows of the grid points ``idx``."""
        return LiveRows(
            self.P[idx], self.E[idx], self.h[idx], self.h_exact[idx], self.count[idx],
            self.box[idx], self.r[idx], self.r_inner[idx],
        )  # fmt: skip


def compact(
    p: Array, e: Array, h: Array, h_exact: Array, live: Mask, box: Array, r: Array, shrink: float
) -> LiveRows:
    """Move each grid point's live rows to the front and drop the columns nobody uses."""
    order = np.argsort(~live, axis=1, kind="stable")
    width = max(int(live.sum(axis=1).max(initial=0)), 1)
    order = order[:, :width]
    keep = np.take_along_axis(live, order, axis=1)
    P = np.where(keep[..., None], np.take_along_axis(p, order[..., None], axis=1), 0.0)
    E = np.where(keep[..., None], np.take_along_axis(e, order[..., None], axis=1), 0.0)
    hs = np.where(keep, np.take_along_axis(h, order, axis=1), 1.0)
    hx = np.where(keep, np.take_along_axis(h_exact, order, axis=1), 1.0)
    count = keep.sum(axis=1).astype(np.intp)
    return LiveRows(P, E, hs, hx, count, box, r, r * (1 - shrink))


def _programmes(rows: LiveRows, theta: Array) -> tuple[Array, Array, Mask]:
    """Clarabel's A, b and row mask of max θ·w over S, one per row of ``rows``.

    Variables z = (λ / r_inner, u, x); rows: the live drive rows, the box, the
    cone (1, z[:d]) ∈ SOC. Shapes (k, R, d + 2), (k, R), (k, R).
    """
    k, L, d = rows.E.shape
    R = L + 4 + d + 1
    A = np.zeros((k, R, d + 2))
    b = np.zeros((k, R))
    A[:, :L, :d] = rows.E * rows.r_inner[:, None, None]
    A[:, :L, d:] = rows.P
    b[:, :L] = rows.h
    A[:, L : L + 4, d:] = [[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]]
    b[:, L : L + 4] = np.repeat(rows.box, 2, axis=1)
    A[:, L + 5 :, :d] = -np.eye(d)
    b[:, L + 4] = 1.0
    keep = np.ones((k, R), dtype=bool)
    keep[:, :L] = np.arange(L)[None, :] < rows.count[:, None]
    return A, b, keep


def _solve_block(
    A: Array, b: Array, keep: Mask, q: Array, count: NDArray[np.intp], d: int, settings: Any
) -> tuple[Array, Array] | str:
    """One block-diagonal Clarabel programme: (x, z) per programme, or its status if unsolved."""
    B, R, C = A.shape
    new_row = np.cumsum(keep.ravel()) - 1
    j, r, col = np.nonzero(A * keep[..., None])
    M = sp.csc_matrix(
        (A[j, r, col], (new_row[j * R + r], j * C + col)), shape=(int(keep.sum()), B * C)
    )
    cones: list[Any] = []
    soc = clarabel.SecondOrderConeT(d + 1)
    for c_j in count.tolist():
        cones += [clarabel.NonnegativeConeT(int(c_j) + 4), soc]
    P = sp.csc_matrix((B * C, B * C))
    sol = clarabel.DefaultSolver(P, q.ravel(), M, b[keep], cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return str(sol.status)
    x = np.asarray(sol.x).reshape(B, C)
    z = np.zeros((B, R))
    z[keep] = np.asarray(sol.z)
    return x, z


def solve_support(
    rows: LiveRows, theta: Array, block: int = BLOCK, tol: float | None = None
) -> tuple[Array, Array, Array]:
    """Support points of S in the directions θ, one Clarabel SOCP each (``block`` at a time).

    Parameters
    ----------
    rows : LiveRows
        One row per programme (k programmes).
    theta : ndarray, shape (k, 2)
        Unit directions.
    block : int
        Programmes per block-diagonal Clarabel call (1: one by one).
    tol : float, optional
        Clarabel's gap and feasibility tolerances instead of the allocation's
        (for programmes whose λ and y only seed slices and bounds that are
        checked on their own; the support points then meet the rows only to
        about this).

    Returns
    -------
    w : ndarray, shape (k, 2)
        The support points (u, x), 1/s² (meet the rows to Clarabel's
        tolerance); NaN where Clarabel finds the set empty.
    lam : ndarray, shape (k, d)
        Their internal forces, scaled into ‖λ‖ ≤ r_inner, N (0 where empty).
    y : ndarray, shape (k, L)
        Multipliers of the live rows (≥ 0, 0 on padding and where empty), 1/(N s²).

    Raises
    ------
    SolverError
        When Clarabel solves a programme neither in its block nor alone, and
        does not find it infeasible either.
    """
    k, L, d = rows.E.shape
    A, b, keep = _programmes(rows, theta)
    q = np.zeros((k, d + 2))
    q[:, d:] = -theta
    settings = clarabel_settings()  # the allocation's tolerances
    if tol is not None:
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    x, z = np.full((k, d + 2), np.nan), np.zeros((k, A.shape[1]))
    redo: list[int] = []
    for start in range(0, k, max(block, 1)):
        s = slice(start, min(start + max(block, 1), k))
        out = _solve_block(A[s], b[s], keep[s], q[s], rows.count[s], d, settings)
        if isinstance(out, str):
            redo += list(range(s.start, s.stop))
        else:
            x[s], z[s] = out
    for j in redo:
        s = slice(j, j + 1)
        out = _solve_block(A[s], b[s], keep[s], q[s], rows.count[s], d, settings)
        if out == "PrimalInfeasible":
            continue  # the set is empty here: no point, no bound beyond the box
        if isinstance(out, str) or not np.all(np.isfinite(out[0])):
            why = out if isinstance(out, str) else "a non-finite solution"
            raise SolverError(f"plan: free allocation support programme: Clarabel {why}")
        x[s], z[s] = out
    unit = np.where(np.isfinite(x[:, :d]), x[:, :d], 0.0)
    unit = unit / np.maximum(np.linalg.norm(unit, axis=1), 1.0)[:, None]
    return x[:, d:], unit * rows.r_inner[:, None], np.maximum(z[:, :L], 0.0)


def _clip(U: Array, X: Array, used: Mask, a: Array, b: Array) -> tuple[Array, Array, Mask]:
    """Convex polygons cut by one half-plane each (Sutherland–Hodgman), batched.

    ``U``, ``X`` (N, K): the u and x of counter-clockwise vertices, the first
    ``used`` (N, K) of each row; ``a`` (N, 2), ``b`` (N,): keep a · w ≤ b. A
    vertex on the line stays; where an edge crosses it the crossing is added.
    Returns the cut polygons' U, X and mask (N, K + 1), compacted the same way
    (order kept).
    """
    N, K = U.shape
    s = U * a[:, 0, None] + X * a[:, 1, None] - b[:, None]
    inside = used & (s <= 0)
    j = np.arange(K)[None, :]
    # Flat index of each vertex's successor (the first after the last used one).
    nxt = np.where(j + 1 < used.sum(axis=1)[:, None], j + 1, 0) + (np.arange(N) * K)[:, None]
    cross = used & (inside != inside.ravel()[nxt])
    t = np.where(cross, s / np.where(cross, s - s.ravel()[nxt], 1.0), 0.0)
    both_u, both_x = np.empty((N, K, 2)), np.empty((N, K, 2))
    both_u[..., 0], both_x[..., 0] = U, X
    both_u[..., 1] = U + t * (U.ravel()[nxt] - U)
    both_x[..., 1] = X + t * (X.ravel()[nxt] - X)
    pair = np.empty((N, K, 2), dtype=bool)
    pair[..., 0], pair[..., 1] = inside, cross
    keep = pair.reshape(N, 2 * K)
    # Compact in order: each kept point to its rank among its polygon's kept ones,
    # the dropped ones to a last column that is cut off.
    rank = np.cumsum(keep, axis=1) - 1
    keep &= rank < K + 1
    dest = (np.where(keep, rank, K + 1) + (np.arange(N) * (K + 2))[:, None]).ravel()
    out_u, out_x = np.zeros(N * (K + 2)), np.zeros(N * (K + 2))
    out_u[dest], out_x[dest] = both_u.ravel(), both_x.ravel()
    kept = np.arange(K + 1)[None, :] < keep.sum(axis=1)[:, None]
    return out_u.reshape(N, K + 2)[:, : K + 1], out_x.reshape(N, K + 2)[:, : K + 1], kept


def slice_vertices(
    rows: LiveRows, lam: Array, select: Mask | None = None, check: bool = True
) -> Array:
    """Vertices of the slices Q(λ), padded with NaN, shape (n, m, V, 2).

    ``lam`` has shape (n, m, d): m slices per grid point, each with
    ‖λ‖ ≤ r_inner. The box is cut by the slice's lines one after another
    (:func:`_clip`, batched); each vertex of the polygon that meets all of the
    slice's rows (to rounding, :data:`_ROUNDING`) is a vertex, NaN otherwise.
    Rows that hold over the whole box cut nothing and are left out. With
    ``select`` (n, m, L) only the selected drive rows (at most :data:`SELECT`
    of them, the first) cut the box — the vertices near a support point whose
    active rows they are. Every row is still checked — unless ``check`` is
    False, for a caller that checks every point exactly itself
    (:func:`certified`): then the polygon's vertices come unchecked.
    """
    n, L, _ = rows.P.shape
    m = lam.shape[1]
    eye = np.array([[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]])
    rhs = rows.h[:, None, :] - lam @ np.swapaxes(rows.E, 1, 2)
    # A row that holds over the whole box at this λ cuts nothing.
    binding = (np.abs(rows.P) @ rows.box[..., None])[:, None, :, 0] >= rhs
    if select is None:
        select, cap = binding, L
    else:
        select, cap = select & binding, SELECT
    width = min(max(int(select.sum(axis=2).max(initial=0)), 1), cap, L)
    order = np.argsort(~select, axis=2, kind="stable")[..., :width]
    on = np.take_along_axis(select, order, axis=2).reshape(n * m, width)
    Ps = np.take_along_axis(np.broadcast_to(rows.P[:, None], (n, m, L, 2)), order[..., None], 2)
    Ps = Ps.reshape(n * m, width, 2)
    hs = np.take_along_axis(rhs, order, axis=2).reshape(n * m, width)
    u, x = np.repeat(rows.box, m, axis=0).T
    U, X = np.stack([u, u, -u, -u], 1), np.stack([-x, x, x, -x], 1)
    used = np.ones((n * m, 4), dtype=bool)
    for k in range(width):
        # Rows not selected here are 0 · w ≤ 1: they cut nothing.
        a_k = np.where(on[:, k, None], Ps[:, k], 0.0)
        U, X, used = _clip(U, X, used, a_k, np.where(on[:, k], hs[:, k], 1.0))
        K = max(int(used.sum(axis=1).max(initial=0)), 1)
        U, X, used = U[:, :K], X[:, :K], used[:, :K]
    v = np.stack([U, X], axis=-1).reshape(n, m, -1, 2)
    ok = used.reshape(n, m, -1)
    if not check:
        return np.where(ok[..., None], v, np.nan)
    A = np.concatenate([rows.P, np.broadcast_to(eye, (n, 4, 2))], axis=1)
    box = np.broadcast_to(np.repeat(rows.box, 2, axis=1)[:, None], (n, m, 4))
    b = np.concatenate([rhs, box], 2)
    At = np.swapaxes(A, 1, 2)[:, None]
    lhs = v @ At
    tol = _ROUNDING * (np.abs(v) @ np.abs(At) + np.abs(b)[:, :, None])
    ok = ok & np.all(lhs <= b[:, :, None, :] + tol, axis=-1)
    return np.where(ok[..., None], v, np.nan)


def certified(p: Array, e: Array, h_exact: Array, r: Array, w: Array, lam: Array) -> Mask:
    """Whether each point w with its λ meets every drive row and the cone exactly.

    Parameters
    ----------
    p, e, h_exact : ndarray, shapes (n, c, 2), (n, c, d), (n, c)
        All drive rows p · w + e · λ ≤ h of each grid point (not only the live ones).
    r : ndarray, shape (n,)
        Internal-force bound, N.
    w, lam : ndarray, shapes (n, V, 2), (n, V, d)
        Points and their internal forces (NaN: no point).

    Returns
    -------
    ndarray of bool, shape (n, V)
        True where every row holds with no tolerance and ‖λ‖ ≤ r.
    """
    with np.errstate(invalid="ignore"):
        lhs = w @ np.swapaxes(p, 1, 2) + lam @ np.swapaxes(e, 1, 2)
        rows = np.all(lhs <= h_exact[:, None, :], axis=2)
        cone = np.linalg.norm(lam, axis=2) <= r[:, None]
    return np.asarray(rows & cone & np.all(np.isfinite(w), axis=2))


def certified_slices(p: Array, e: Array, h_exact: Array, r: Array, w: Array, lam: Array) -> Mask:
    """:func:`certified` for points grouped by slice: w (n, m, V, 2), one λ per slice (n, m, d).

    The same test (w · p + λ · e ≤ h with no tolerance, ‖λ‖ ≤ r), the λ term
    formed once per slice and w · p term by term. Returns (n, m, V).
    """
    with np.errstate(invalid="ignore"):
        lam_term = (lam @ np.swapaxes(e, 1, 2))[:, :, None, :]
        pu, px = p[:, None, None, :, 0], p[:, None, None, :, 1]
        lhs = w[..., 0, None] * pu + w[..., 1, None] * px + lam_term
        rows = np.all(lhs <= h_exact[:, None, None, :], axis=3)
        cone = np.linalg.norm(lam, axis=2) <= r[:, None]
    return np.asarray(rows & cone[:, :, None] & np.all(np.isfinite(w), axis=3))


def refit(rows: LiveRows, y: Array, theta: Array) -> Array:
    """Multipliers y moved within their support to make Pᵀy = θ (least norm), clipped at 0.

    ``y`` (k, L) from a neighbouring grid point; the result is still ≥ 0, so
    still gives a valid :func:`dual_bound`, and is tight when the active rows are.
    """
    active = y > 1e-9 * np.maximum(y.max(axis=1, keepdims=True), 1e-300)
    M = rows.P * active[..., None]
    res = theta - np.einsum("klc,kl->kc", rows.P, y)
    # Least-norm step: Mᵀ G⁺ res with the 2 x 2 Gram G = Mᵀ M (its pseudo-inverse in closed form).
    G = np.einsum("klc,kld->kcd", M, M)
    tr = G[:, 0, 0] + G[:, 1, 1]
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]
    full = det > 1e-12 * tr**2
    adj = np.stack(
        [np.stack([G[:, 1, 1], -G[:, 0, 1]], -1), np.stack([-G[:, 1, 0], G[:, 0, 0]], -1)], 1
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        Ginv = np.where(full[:, None, None], adj / det[:, None, None], G / tr[:, None, None] ** 2)
    Ginv = np.where((tr > 0)[:, None, None], Ginv, 0.0)
    step = np.einsum("klc,kcd,kd->kl", M, Ginv, res)
    return np.asarray(np.maximum(y + step * active, 0.0))


def dual_bound(rows: LiveRows, y: Array, theta: Array) -> Array:
    """Upper bound of max θ·w over the exact S (unshrunk), any y ≥ 0, shape (k,).

    yᵀh + r ‖Eᵀy‖ + ū |θ_u − (Pᵀy)_u| + x̄ |θ_x − (Pᵀy)_x| (weak duality, the
    box's multipliers chosen best for this y).
    """
    res = theta - np.einsum("klc,kl->kc", rows.P, y)
    lam_term = rows.r * np.linalg.norm(np.einsum("kld,kl->kd", rows.E, y), axis=1)
    return np.asarray(np.sum(y * rows.h_exact, 1) + lam_term + np.sum(np.abs(res) * rows.box, 1))


def box_bound(box: Array, theta: Array) -> Array:
    """The largest θ·w over the box, shape (k,) (``box`` (k, 2), θ (k, 2))."""
    return np.asarray(np.sum(np.abs(theta) * box, axis=1))


def compact_points(w: Array, lam: Array) -> tuple[Array, Array]:
    """Drop the columns of no point (NaN): w (n, V, 2), lam (n, V, d), NaN-padded after."""
    valid = np.all(np.isfinite(w), axis=2)
    width = max(int(valid.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(~valid, axis=1, kind="stable")[:, :width]
    return (
        np.take_along_axis(w, order[..., None], axis=1),
        np.take_along_axis(lam, order[..., None], axis=1),
    )


def ordered_hull(points: Array) -> tuple[Array, Mask]:
    """The convex hull of each point set, counter-clockwise from the right, NaN-padded.

    ``points`` (n, V, 2) with NaN for no point. Returns the hull vertices
    (n, K, 2) and which of them exist (n, K).
    """
    valid = np.all(np.isfinite(points), axis=2)
    pts = np.where(valid[..., None], points, 0.0)
    keep = hull_mask(pts, valid) if pts.shape[1] else valid
    count = np.maximum(keep.sum(axis=1), 1)
    centre = np.where(keep[..., None], pts, 0.0).sum(axis=1) / count[:, None]
    rel = pts - centre[:, None]
    angle = np.where(keep, np.mod(np.arctan2(rel[..., 1], rel[..., 0]), 2 * np.pi), np.inf)
    order = np.argsort(angle, axis=1)
    width = max(int(keep.sum(axis=1).max(initial=0)), 1)
    order = order[:, :width]
    out = np.take_along_axis(pts, order[..., None], axis=1)
    used = np.take_along_axis(keep, order, axis=1)
    return np.where(used[..., None], out, np.nan), used


def polygon_area(P: Array, used: Mask) -> Array:
    """Areas of counter-clockwise polygons padded at the end (shape (n, K, 2), (n, K))."""
    k = used.sum(axis=1)
    j = np.arange(P.shape[1])[None, :]
    nxt = np.where(j + 1 < k[:, None], j + 1, 0)
    Q = np.where(used[..., None], P, 0.0)
    R = np.take_along_axis(Q, nxt[..., None], axis=1)
    cross = np.where(used, Q[..., 0] * R[..., 1] - R[..., 0] * Q[..., 1], 0.0)
    return np.asarray(0.5 * np.abs(cross.sum(axis=1)))


def outer_area(theta: Array, D: Array) -> Array:
    """Area of {w: θ_j · w ≤ D_j for all j} per grid point; inf where it is not bounded.

    ``theta`` (n, M, 2) unit directions in any order (repeats allowed); ``D``
    (n, M). Where every D_j > 0 the non-redundant half-planes are the
    vertices of conv({θ_j / D_j} ∪ {0}) other than 0 (polar duality,
    :func:`planner.hull.hull_mask`), and consecutive ones (by angle) meet at
    the polygon's vertices; where 0 is not strictly inside that hull the
    polygon is unbounded (or does not hold 0 inside): inf.
    """
    n, M = D.shape
    pos = np.all(D > 0, axis=1)
    q = theta / np.where(D > 0, D, 1.0)[..., None]
    pts = np.concatenate([q, np.zeros((n, 1, 2))], axis=1)
    keep = hull_mask(pts, np.ones((n, M + 1), dtype=bool))
    inside = ~keep[:, M]
    keep = keep[:, :M]
    angle = np.where(keep, np.mod(np.arctan2(theta[..., 1], theta[..., 0]), 2 * np.pi), np.inf)
    width = max(int(keep.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(angle, axis=1)[:, :width]
    used = np.take_along_axis(keep, order, axis=1)
    k = used.sum(axis=1)
    j = np.arange(width)[None, :]
    nxt = np.take_along_axis(order, np.where(j + 1 < k[:, None], j + 1, 0), axis=1)
    t0 = np.take_along_axis(theta, order[..., None], axis=1)
    t1 = np.take_along_axis(theta, nxt[..., None], axis=1)
    d0, d1 = np.take_along_axis(D, order, axis=1), np.take_along_axis(D, nxt, axis=1)
    det = t0[..., 0] * t1[..., 1] - t0[..., 1] * t1[..., 0]
    det = np.where(np.abs(det) > 1e-300, det, 1.0)
    v = np.stack(
        [(d0 * t1[..., 1] - d1 * t0[..., 1]) / det, (t0[..., 0] * d1 - t1[..., 0] * d0) / det], -1
    )
    area = polygon_area(v, used)
    return np.asarray(np.where(pos & inside & (k >= 3), area, np.inf))


__all__ = [
    "BLOCK",
    "LiveRows",
    "box_bound",
    "certified",
    "certified_slices",
    "compact",
    "compact_points",
    "dual_bound",
    "ordered_hull",
    "outer_area",
    "polygon_area",
    "refit",
    "slice_vertices",
    "solve_support",
]
