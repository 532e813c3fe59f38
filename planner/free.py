"""The allocation-free bound: drive limits with the redundancy left free.

At a grid point every joint-force solution is f = f_mp(w) + N λ with λ ∈ R²
(MODEL.md §4–§5; N the orthonormal basis of null(G) of
:func:`allocation.nullspace.nullspace_basis`, carried by the path
coefficients, so ‖f_int‖₂ = ‖λ‖₂ and λ are the coordinates ``polygon`` uses).
The elimination below is the planar case (:func:`project` refuses another
redundancy by name). For any other r, :func:`planner.free_any.inner_hull`
computes a certified inner polygon whose area gap to a certified outer one is
bounded (at most :data:`planner.free_any.GAP_RTOL`) and reported; its names
are re-exported here.
The drives are then affine in (u, x, λ), u = s̈, x = ṡ²,

    drive_k = a_k u + b_k x + c_k + e_kᵀ λ ,   e_k = (D N)_k ,

and the limits are a polytope in (u, x, λ): 2 n_act drive rows and the K-gon
n_jᵀ λ ≤ r cos(π/K) inscribed in ‖λ‖ ≤ r (sufficient for the disc). Its
projection onto (u, x) — the states some allocation can carry — is computed
exactly by Fourier–Motzkin elimination of λ₁, λ₂ with Chernikov's rule (after
k eliminations a combination of more than k + 1 original rows is redundant).
For two eliminated variables the surviving combinations are those of at most
three rows i, j, k whose λ-parts cancel with non-negative weights, and the
weights are closed-form,

    y = (det(e_j, e_k), det(e_k, e_i), det(e_i, e_j)) ,

used when all three have one sign (Farkas: these are the extreme rays of
{y ≥ 0 : Σ yᵣ eᵣ = 0}, so the rows are exact, not an approximation). One
drive row with two K-gon rows reduces to that drive row shifted by the K-gon's
support (the tightest of those parallel combinations); combinations of K-gon
rows alone are constants and always hold. The rest — pairs of drive rows with
one K-gon row and triples of drive rows — are enumerated for all grid points
at once. Redundant rows are pruned soundly in two steps: against the box the
velocity and acceleration limits already impose, then exactly by the polar
dual (the non-redundant rows of p · z ≤ p₀ with z = 0 inside are the vertices
of conv({p / p₀} ∪ {0})), see :mod:`planner.hull`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from planner.coefficients import PathCoefficients
from planner.constraints import GridLimits, Rows, inscribed_radius, polygon_normals
from planner.free_any import (
    GAP_RTOL,
    InnerHull,
    acceleration_box,
    free_rows_any,
    hull_rows,
    inner_hull,
    support_hull,
)
from planner.hull import hull_mask
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Weights below this fraction of the largest weight of a triple count as zero.
_ZERO_WEIGHT = 1e-12
#: A projected row whose rest margin (normalised) is below this fails at rest.
STATIC_TOL = 1e-9


@dataclass(frozen=True)
class Projection:
    """The projected rows at every grid point, before pruning.

    Attributes
    ----------
    P : ndarray, shape (n, C, 2)
        Coefficients (of u, of x) of each candidate row, normalised.
    p0 : ndarray, shape (n, C)
        Right-hand side: the margin at rest (u = x = 0), normalised to the bounds.
    valid : ndarray of bool, shape (n, C)
        Which candidates are combinations at that grid point.
    names : tuple of str, length C
        What each candidate combines (the single drive rows first).
    """

    P: Array
    p0: Array
    valid: NDArray[np.bool_]
    names: tuple[str, ...]


def _pairs(n_drive: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    i, j = np.triu_indices(n_drive, k=1)
    return i.astype(np.intp), j.astype(np.intp)


def _triples(n_drive: int) -> NDArray[np.intp]:
    return np.array(list(combinations(range(n_drive), 3)), dtype=np.intp).reshape(-1, 3)


@cache
def candidate_names(actuators: tuple[str, ...], sides: int) -> tuple[str, ...]:
    """What each candidate row of :func:`project` combines, in its column order."""
    base = [f"{a} upper" for a in actuators] + [f"{a} lower" for a in actuators]
    names = [f"drive {b} (free allocation, internal force within bound)" for b in base]
    pi, pj = _pairs(len(base))
    for i, j in zip(pi, pj, strict=True):
        names += [f"drive {base[i]} + {base[j]} (free allocation, internal-force bound)"] * sides
    for i, j, k in _triples(len(base)):
        names.append(f"drive {base[i]} + {base[j]} + {base[k]} (free allocation)")
    return tuple(names)


def _det(a: Array, b: Array) -> Array:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def _signed(y0: Array, y1: Array, y2: Array) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
    """Weights made non-negative where all three share one sign; which ones do.

    Weights below :data:`_ZERO_WEIGHT` of the largest count as zero (both signs).
    """
    top = np.maximum(np.maximum(np.abs(y0), np.abs(y1)), np.abs(y2))
    tol = _ZERO_WEIGHT * top
    pos = (y0 >= -tol) & (y1 >= -tol) & (y2 >= -tol)
    neg = (y0 <= tol) & (y1 <= tol) & (y2 <= tol)
    sign = np.where(neg & ~pos, -1.0, 1.0)
    out = [np.where(np.abs(y) <= tol, 0.0, sign * y) for y in (y0, y1, y2)]
    return out[0], out[1], out[2], (pos | neg) & (top > 0)


def _pair_rows(
    p: Array, e: Array, h: Array, mag: Array, r: Array, sides: int
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Two drive rows i < j with K-gon row k: y = (det(e_j, n_k), det(n_k, e_i), det(e_i, e_j))."""
    n = p.shape[0]
    U = polygon_normals(sides)
    pi, pj = _pairs(p.shape[1])
    ei, ej = e[:, pi, None, :], e[:, pj, None, :]
    yi, yj, yk, ok = _signed(
        _det(ej, U), -_det(ei, U), np.broadcast_to(_det(ei, ej), (n, pi.size, sides))
    )
    rr = r[:, None, None]
    norm = np.maximum(yi * mag[pi, None] + yj * mag[pj, None] + yk * rr, 1e-300)
    yi, yj, yk = yi / norm, yj / norm, yk / norm
    P = yi[..., None] * p[:, pi, None, :] + yj[..., None] * p[:, pj, None, :]
    p0 = yi * h[:, pi, None] + yj * h[:, pj, None] + yk * inscribed_radius(rr, sides)
    width = pi.size * sides
    return P.reshape(n, width, 2), p0.reshape(n, width), ok.reshape(n, width)


def _triple_rows(
    p: Array, e: Array, h: Array, mag: Array
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Three drive rows a < b < c: y = (det(e_b, e_c), det(e_c, e_a), det(e_a, e_b))."""
    T = _triples(p.shape[1])
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    ya, yb, yc, ok = _signed(
        _det(e[:, b], e[:, c]), _det(e[:, c], e[:, a]), _det(e[:, a], e[:, b])
    )
    norm = np.maximum(ya * mag[a] + yb * mag[b] + yc * mag[c], 1e-300)
    ya, yb, yc = ya / norm, yb / norm, yc / norm
    P = ya[..., None] * p[:, a] + yb[..., None] * p[:, b] + yc[..., None] * p[:, c]
    return P, ya * h[:, a] + yb * h[:, b] + yc * h[:, c], ok


def project(
    coef: PathCoefficients,
    limits: GridLimits,
    sides: int,
    fold: Array | None = None,
    box: tuple[Array, Array] | None = None,
) -> Projection:
    """Project the (u, x, λ) polytope of the drive and internal-force limits onto (u, x).

    Parameters
    ----------
    coef : PathCoefficients
        Coefficients of the ``mp`` allocation (λ measured from it).
    limits : GridLimits
        Drive bounds and the internal-force bound r at the grid points, N.
    sides : int
        K of the inscribed K-gon.
    fold : ndarray, shape (n, n_act), optional
        Friction folded into c(s), N.
    box : (xmax, umax), optional
        Bounds 0 ≤ ṡ² ≤ xmax and |s̈| ≤ umax (shape (n,) each, 1/s²) that the
        other limits impose anyway. A drive row that holds on the whole box for
        every λ of the K-gon cannot bind and is left out before the
        elimination (sound, and in the common case of drive bounds far from
        binding it leaves nothing to eliminate).

    Returns
    -------
    Projection
        Every candidate row (columns: the 2 n_act single drive rows, then the
        pairs of drive rows with each K-gon row, then the triples of drive
        rows); ``valid`` marks the ones that apply at each grid point. Rows are
        scaled so that their weights times the bounds sum to 1.

    Raises
    ------
    ConfigError
        When the redundancy is not 2.
    """
    n, n_act = coef.drive_a.shape
    if coef.drive_per_lambda.shape[2] != 2:
        raise ConfigError(
            f"plan.allocation: free needs a redundancy m - 6 = 2 (the exact planar "
            f"projection); this machine has {coef.drive_per_lambda.shape[2]}"
        )
    c = coef.drive_c if fold is None else coef.drive_c + fold
    lb, ub = limits.drive_lower, limits.drive_upper
    # Row scaling (any positive weights would do): the largest bound magnitudes.
    mag = np.concatenate([limits.drive_magnitude.max(axis=0)] * 2)
    r = limits.internal_force
    # Drive rows over (u, x | λ): p · (u, x) + e · λ ≤ h, upper then lower.
    p = np.stack(
        [
            np.concatenate([coef.drive_a, -coef.drive_a], axis=1),
            np.concatenate([coef.drive_b, -coef.drive_b], axis=1),
        ],
        axis=2,
    )
    e = np.concatenate([coef.drive_per_lambda, -coef.drive_per_lambda], axis=1)
    h = np.concatenate([ub - c, c - lb], axis=1)
    # One drive row and the K-gon: shift by the K-gon's support (its vertices at radius r).
    angle = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    ev = (e @ np.stack([np.cos(angle), np.sin(angle)])) * r[:, None, None]
    single_P = p / mag[:, None]
    single_p0 = (h - ev.min(axis=2)) / mag
    live = np.ones((n, 2 * n_act), dtype=bool)
    if box is not None:
        xmax, umax = box
        worst = np.abs(p[..., 0]) * umax[:, None] + np.maximum(p[..., 1], 0) * xmax[:, None]
        live = ~(worst + ev.max(axis=2) < h)
    count = live.sum(axis=1)
    names = candidate_names(coef.actuator_names, sides)
    pi, pj = _pairs(2 * n_act)
    T = _triples(2 * n_act)
    n_pair = pi.size * sides
    blocks = {
        2: (slice(2 * n_act, 2 * n_act + n_pair), np.repeat(live[:, pi] & live[:, pj], sides, 1)),
        3: (
            slice(2 * n_act + n_pair, None),
            live[:, T[:, 0]] & live[:, T[:, 1]] & live[:, T[:, 2]],
        ),
    }
    parts_P, parts_p0, parts_ok = [single_P], [single_p0], [live]
    kept = list(names[: 2 * n_act])
    for need in (2, 3):
        sel = np.flatnonzero(count >= need)
        if sel.size == 0:  # no grid point has enough live rows: the block is empty
            continue
        if need == 2:
            Ps, p0s, oks = _pair_rows(p[sel], e[sel], h[sel], mag, r[sel], sides)
        else:
            Ps, p0s, oks = _triple_rows(p[sel], e[sel], h[sel], mag)
        width = oks.shape[1]
        P_full = np.zeros((n, width, 2))
        p0_full = np.ones((n, width))
        ok_full = np.zeros((n, width), dtype=bool)
        P_full[sel], p0_full[sel], ok_full[sel] = Ps, p0s, oks
        cut, involved = blocks[need]
        parts_P.append(P_full)
        parts_p0.append(p0_full)
        # A combination that involves a row left out is left out too.
        parts_ok.append(ok_full & involved)
        kept += names[cut]
    return Projection(
        P=np.concatenate(parts_P, axis=1),
        p0=np.concatenate(parts_p0, axis=1),
        valid=np.concatenate(parts_ok, axis=1),
        names=tuple(kept),
    )


def static_failure(proj: Projection) -> tuple[int, int] | None:
    """The first grid point where no allocation holds the platform at rest, and its row.

    Returns
    -------
    tuple of int or None
        (grid index, candidate index) of the most violated row at the first
        grid point whose rest state (u = x = 0) violates a valid row, or None.
    """
    margin = np.where(proj.valid, proj.p0, np.inf)
    bad = margin.min(axis=1) < STATIC_TOL
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    return i, int(np.argmin(margin[i]))


def prune(proj: Projection, xmax: Array, umax: Array) -> Rows:
    """The non-redundant projected rows, padded to a common count.

    Parameters
    ----------
    proj : Projection
        Candidate rows; the rest state must be strictly feasible
        (:func:`static_failure` is None).
    xmax : ndarray, shape (n,)
        Upper bound on ṡ² from the velocity limits, 1/s².
    umax : ndarray, shape (n,)
        Bound on |s̈| from the acceleration limits (inf if none), 1/s².

    Returns
    -------
    Rows
        A u + B x ≤ C with C = 1 (rows scaled by their rest margin), scale 1;
        padding rows are 0 ≤ 1 labelled ``"none"``.
    """
    P, p0 = proj.P, proj.p0
    # Redundant on the box |u| <= umax, 0 <= x <= xmax: drop.
    worst = np.abs(P[..., 0]) * umax[:, None] + np.maximum(P[..., 1], 0.0) * xmax[:, None]
    worst = np.where(np.isfinite(worst), worst, np.inf)
    keep = proj.valid & ~(worst < p0)
    # Compact the survivors (few: the box drops most rows) before the exact pass.
    width = max(int(keep.sum(axis=1).max(initial=0)), 1)
    first = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    keep = np.take_along_axis(keep, first, axis=1)
    P = np.take_along_axis(P, first[..., None], axis=1)
    p0 = np.take_along_axis(p0, first, axis=1)
    q = P / np.where(keep, p0, 1.0)[..., None]
    # Add the origin as a point of every set; it is never a row.
    pts = np.concatenate([q, np.zeros((q.shape[0], 1, 2))], axis=1)
    mask = np.concatenate([keep, np.ones((q.shape[0], 1), dtype=bool)], axis=1)
    many = np.flatnonzero(keep.sum(axis=1) >= 3)
    keep[many] = hull_mask(pts[many], mask[many])[:, :-1]
    width = max(int(keep.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    used = np.take_along_axis(keep, order, axis=1)
    Q = np.take_along_axis(q, order[..., None], axis=1)
    n = P.shape[0]
    none = len(proj.names)
    return Rows(
        A=np.where(used, Q[..., 0], 0.0),
        B=np.where(used, Q[..., 1], 0.0),
        C=np.ones((n, width)),
        scale=np.ones((n, width)),
        label=np.where(used, np.take_along_axis(first, order, axis=1), none),
        names=(*proj.names, "none"),
    )


def free_rows(
    coef: PathCoefficients,
    limits: GridLimits,
    sides: int,
    xmax: Array,
    fold: Array | None = None,
) -> tuple[Rows, Projection]:
    """Exact projected drive/internal-force rows of the free allocation, pruned.

    Returns
    -------
    rows : Rows
        For toppra (see :func:`prune`).
    projection : Projection
        The unpruned candidates (for messages and tests).
    """
    umax = acceleration_box(coef, limits, xmax)
    proj = project(coef, limits, sides, fold, box=(xmax, umax))
    return prune(proj, xmax, umax), proj


__all__ = [
    "GAP_RTOL",
    "STATIC_TOL",
    "InnerHull",
    "Projection",
    "acceleration_box",
    "free_rows",
    "free_rows_any",
    "hull_rows",
    "inner_hull",
    "project",
    "prune",
    "static_failure",
    "support_hull",
]
