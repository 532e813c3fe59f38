"""The exact kernels of the planar case d = 2: projection and largest margin, batched.

A specialisation of :mod:`allocation.nullspace` for the redundancy d = 2 (the
paper's machine): the feasible set in λ is a convex polygon (2 n_act
half-planes) cut by the disc ‖λ‖ ≤ r. This module finds, exactly and batched
over samples, the Euclidean projection onto it (:func:`project`) and the
point of largest margin (:func:`max_margin`; the set is empty where that
margin is negative), by enumerating the few candidate points where such
optima can lie and evaluating every candidate exactly. A candidate that is
not an optimum costs time, never correctness: each is a genuine point whose
objective and feasibility are computed, so the best one found is optimal as
long as the optimum is among the candidates. The kernels work on chunks of
samples with the sample axis last (:class:`Planar`), candidates as (C, n)
arrays. Every function here takes a :class:`~allocation.nullspace.Family`
with d = 2 (``family(..., dimension=2)``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from allocation.nullspace import FEASIBILITY_RTOL, Family, Index

Array = NDArray[np.float64]

#: Candidate elements (C × samples) per chunk: small enough to stay in cache.
_CHUNK_ELEMENTS = 1 << 17


@dataclass(frozen=True)
class Planar:
    """A chunk of feasible sets with the sample axis last, for the candidate kernels.

    Attributes
    ----------
    A0, A1 : ndarray, shape (a, n)
        Drive per unit λ_x and λ_y.
    b : ndarray, shape (a, n)
        Drive at λ = 0, N.
    lo, hi : ndarray, shape (a, n)
        Bounds on A λ: lb − b and ub − b, N.
    r : ndarray, shape (n,)
        Disc radius, N.
    tol : ndarray, shape (n,)
        Feasibility tolerance, N.
    """

    A0: Array
    A1: Array
    b: Array
    lo: Array
    hi: Array
    r: Array
    tol: Array

    @classmethod
    def of(cls, fam: Family, index: Index) -> Planar:
        """The samples ``index`` of ``fam``."""
        A = fam.A[index]
        b = fam.b[index].T
        lower, upper, r = fam.lower[index].T, fam.upper[index].T, fam.radius[index]
        scale = np.maximum(np.max(np.maximum(np.abs(lower), np.abs(upper)), axis=0), r)
        return cls(
            A0=np.ascontiguousarray(A[:, :, 0].T),
            A1=np.ascontiguousarray(A[:, :, 1].T),
            b=np.ascontiguousarray(b),
            lo=np.ascontiguousarray(lower - b),
            hi=np.ascontiguousarray(upper - b),
            r=r,
            tol=FEASIBILITY_RTOL * scale,
        )

    @property
    def a(self) -> int:
        """Number of actuators."""
        return int(self.A0.shape[0])

    def lines(self) -> tuple[Array, Array, Array]:
        """Boundary lines L·λ = c: upper lines then lower lines, each of shape (2a, n)."""
        return (
            np.concatenate([self.A0, self.A0]),
            np.concatenate([self.A1, self.A1]),
            np.concatenate([self.hi, self.lo]),
        )

    def cutting_lines(self) -> NDArray[np.intp]:
        """Lines (in :meth:`lines` order) that cut the disc at some sample of the chunk.

        A half-plane that contains the disc at every sample is implied by the
        disc and can never be active: its line is left out of the candidates
        (the feasibility test still checks every bound).
        """
        reach = self.r * np.sqrt(self.A0 * self.A0 + self.A1 * self.A1) * (1.0 + 1e-9) + self.tol
        cut = np.concatenate([np.any(self.hi < reach, axis=1), np.any(-self.lo < reach, axis=1)])
        return np.flatnonzero(cut)

    def margin_planes(self) -> NDArray[np.intp]:
        """Half-planes (in :meth:`lines` order) that can bound the largest margin.

        δ* ≥ δ₀ = min(r, h) (the margin at λ = 0) puts the maximiser within
        ‖λ‖ ≤ r − δ₀; a half-plane whose margin exceeds r ≥ δ* there at every
        sample is never the smallest margin at the maximiser.
        """
        norm = np.sqrt(self.A0 * self.A0 + self.A1 * self.A1)
        h = np.concatenate([self.hi, -self.lo])
        d0 = np.minimum(self.r, np.min(h, axis=0))
        low = h - np.concatenate([norm, norm]) * (self.r - d0) * (1.0 + 1e-9) - self.tol
        return np.flatnonzero(np.any(low <= self.r, axis=1))

    def feasible(self, X: Array, Y: Array) -> NDArray[np.bool_]:
        """Whether the points (X, Y), shape (C, n), meet every bound to within ``tol``."""
        tol = self.tol
        hi, lo = self.hi + tol, self.lo - tol
        t = X * X
        t += Y * Y
        ok = t <= (self.r + tol) ** 2
        u = np.empty_like(t)
        with np.errstate(invalid="ignore"):
            for k in range(self.a):
                np.multiply(self.A0[k], X, out=t)
                np.multiply(self.A1[k], Y, out=u)
                t += u
                ok &= t <= hi[k]
                ok &= t >= lo[k]
        return ok

    def margin(self, X: Array, Y: Array) -> Array:
        """Smallest margin δ at the points (X, Y), shape (C, n), N (−inf where not finite)."""
        with np.errstate(invalid="ignore"):
            delta = self.r - np.sqrt(X * X + Y * Y)
            for k in range(self.a):
                t = self.A0[k] * X + self.A1[k] * Y
                np.minimum(delta, self.hi[k] - t, out=delta)
                np.minimum(delta, t - self.lo[k], out=delta)
        return np.where(np.isfinite(delta), delta, -np.inf)


def chunks(n: int, per_sample: int) -> Iterator[slice]:
    """Slices of the sample axis so that a chunk holds about 1.3e5 candidate elements."""
    size = max(1, _CHUNK_ELEMENTS // max(per_sample, 1))
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


def meet(L0: Array, L1: Array, c: Array, M0: Array, M1: Array, d: Array) -> tuple[Array, Array]:
    """The points with L·λ = c and M·λ = d (Cramer), NaN or inf where the lines are parallel."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / (L0 * M1 - L1 * M0)
        return (c * M1 - d * L1) * inv, (L0 * d - M0 * c) * inv


def line_circle(L0: Array, L1: Array, c: Array, r: Array) -> tuple[Array, Array]:
    """The two points of each line L·λ = c on the circle ‖λ‖ = r, stacked: shape (2 C, n).

    Where a line misses the circle both points are its point nearest the
    origin, outside the disc, so a feasibility test rejects them (and a
    tangency pushed just outside by rounding is kept).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / (L0 * L0 + L1 * L1)
        p0, p1 = c * L0 * inv, c * L1 * inv
        h = np.sqrt(np.maximum(r * r - (p0 * p0 + p1 * p1), 0.0) * inv)
    return np.concatenate([p0 - h * L1, p0 + h * L1]), np.concatenate([p1 + h * L0, p1 - h * L0])


def vertex_pairs(lines: NDArray[np.intp], a: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pairs of positions in ``lines`` (indices of :meth:`Planar.lines`) of different actuators.

    Lines of one actuator are parallel and never meet.
    """
    pairs = [(i, j) for i, j in combinations(range(lines.size), 2) if lines[i] % a != lines[j] % a]
    arr = np.array(pairs, dtype=np.intp).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def projection_candidates(
    pl: Planar, xr: Array, yr: Array, lines: NDArray[np.intp]
) -> tuple[Array, Array]:
    """Every point where the projection of (xr, yr) on the feasible set can lie, (C, n).

    The point itself; its projections on each boundary line; the pairwise
    vertices of lines of different actuators; its radial projection on the
    circle; the points where each line crosses the circle. With all 2a lines
    C = 2 + 6a + 2a(a − 1) (72 for a = 5); ``lines`` selects the lines that
    cut the disc (:meth:`Planar.cutting_lines`).
    """
    L0, L1, c = (x[lines] for x in pl.lines())
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (L0 * xr + L1 * yr - c) / (L0 * L0 + L1 * L1)
        norm = np.sqrt(xr * xr + yr * yr)
        radial = np.where(norm > 0.0, pl.r / norm, 1.0)
    i, j = vertex_pairs(lines, pl.a)
    vx, vy = meet(L0[i], L1[i], c[i], L0[j], L1[j], c[j])
    cx, cy = line_circle(L0, L1, c, pl.r)
    X = np.concatenate([xr[None], xr - t * L0, vx, (xr * radial)[None], cx])
    Y = np.concatenate([yr[None], yr - t * L1, vy, (yr * radial)[None], cy])
    return X, Y


def project(fam: Family, lam_ref: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Euclidean projection of λ_ref on {λ : lb ≤ A λ + b ≤ ub, ‖λ‖ ≤ r}, batched.

    Equivalent to minimising ‖f − f_ref‖₂ over the feasible joint forces
    (``qp`` with W = I). Samples where λ_ref is feasible are answered at once.

    Parameters
    ----------
    fam : Family
        The feasible set per sample.
    lam_ref : ndarray, shape (n, 2)
        Point to project.

    Returns
    -------
    lam : ndarray, shape (n, 2)
        The nearest feasible point (λ_ref where the set is empty).
    found : ndarray of bool, shape (n,)
        False where no candidate is feasible: the set is empty.
    """
    lam = lam_ref.copy()
    whole = Planar.of(fam, slice(None))
    found = whole.feasible(lam_ref[None, :, 0], lam_ref[None, :, 1])[0]
    todo = np.flatnonzero(~found)
    if todo.size == 0:
        return lam, found
    lines = Planar.of(fam, todo).cutting_lines()
    for s in chunks(todo.size, 2 + 3 * lines.size + 2 * lines.size**2):
        idx = todo[s]
        pl = Planar.of(fam, idx)
        xr, yr = lam_ref[idx, 0], lam_ref[idx, 1]
        X, Y = projection_candidates(pl, xr, yr, lines)
        with np.errstate(invalid="ignore"):
            dist = (X - xr) ** 2 + (Y - yr) ** 2
        dist = np.where(pl.feasible(X, Y) & np.isfinite(dist), dist, np.inf)
        best = np.argmin(dist, axis=0)
        cols = np.arange(idx.size)
        hit = np.isfinite(dist[best, cols])
        found[idx] = hit
        lam[idx[hit], 0] = X[best, cols][hit]
        lam[idx[hit], 1] = Y[best, cols][hit]
    return lam, found


def margin_candidates(pl: Planar, planes: NDArray[np.intp]) -> tuple[Array, Array]:
    """Every point where the largest margin can be attained, shape (C, n).

    With H λ + δ ≤ h for the 2a half-planes and ‖λ‖ + δ ≤ r, the margin
    δ(λ) is concave and its maximiser lies where three half-plane margins are
    equal (a 2 × 2 solve), where two are equal to the disc margin (a
    quadratic on a line), where one equals the disc margin with opposed
    gradients (λ = −ρ H_i/‖H_i‖), or at λ = 0.
    With all 2a half-planes C = C(2a, 3) + 2 C(2a, 2) + 2a + 1 (221 for
    a = 5); ``planes`` selects those that can matter (:meth:`Planar.margin_planes`).
    """
    H0 = np.concatenate([pl.A0, -pl.A0])[planes]
    H1 = np.concatenate([pl.A1, -pl.A1])[planes]
    h = np.concatenate([pl.hi, -pl.lo])[planes]
    p = H0.shape[0]
    r = pl.r
    tri = np.array(list(combinations(range(p), 3)), dtype=np.intp).reshape(-1, 3)
    i, j, k = tri.T
    tx, ty = meet(
        H0[i] - H0[j], H1[i] - H1[j], h[i] - h[j], H0[i] - H0[k], H1[i] - H1[k], h[i] - h[k]
    )
    i, j = np.array(list(combinations(range(p), 2)), dtype=np.intp).reshape(-1, 2).T
    # On the line (H_i − H_j)·λ = h_i − h_j, with δ = h_i − H_i·λ = r − ‖λ‖:
    # λ = p + s e, and ‖p‖² + s² = (κ + g s)² is a quadratic in s.
    a0, a1, ac = H0[i] - H0[j], H1[i] - H1[j], h[i] - h[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.sqrt(a0 * a0 + a1 * a1)
        e0, e1 = -a1 * inv, a0 * inv
        p0, p1 = ac * a0 * inv * inv, ac * a1 * inv * inv
        kappa = r - h[i] + H0[i] * p0 + H1[i] * p1
        g = H0[i] * e0 + H1[i] * e1
        qa, qb, qc = 1.0 - g * g, -2.0 * kappa * g, p0 * p0 + p1 * p1 - kappa * kappa
        root = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        linear = np.abs(qa) < 1e-12
        s1 = np.where(linear, -qc / qb, (-qb + root) / (2.0 * qa))
        s2 = np.where(linear, -qc / qb, (-qb - root) / (2.0 * qa))
        norms = np.sqrt(H0 * H0 + H1 * H1)
        rho = (r - h) / (1.0 + norms) / norms
    zero = np.zeros((1, r.size))
    X = np.concatenate([tx, p0 + s1 * e0, p0 + s2 * e0, -rho * H0, zero])
    Y = np.concatenate([ty, p1 + s1 * e1, p1 + s2 * e1, -rho * H1, zero])
    return X, Y


def max_margin(fam: Family) -> tuple[Array, Array]:
    """The point of largest margin to every bound, batched (a Chebyshev-centre-like problem).

    Maximises δ subject to ub − drive ≥ δ, drive − lb ≥ δ and r − ‖λ‖ ≥ δ,
    margins in N. The feasible set is empty exactly where δ < 0, and there
    the point minimises the largest violation. The maximiser need not be
    unique (:func:`least_violation` makes a unique choice).

    Returns
    -------
    lam : ndarray, shape (n, 2)
        A maximiser.
    delta : ndarray, shape (n,)
        The largest margin, N.
    """
    lam = np.zeros((fam.n, 2))
    delta = np.empty(fam.n)
    if fam.n == 0:
        return lam, delta
    planes = Planar.of(fam, slice(None)).margin_planes()
    p = planes.size
    for s in chunks(fam.n, p * (p - 1) * (p - 2) // 6 + p * (p - 1) + p + 1):
        pl = Planar.of(fam, s)
        X, Y = margin_candidates(pl, planes)
        value = pl.margin(X, Y)
        best = np.argmax(value, axis=0)
        cols = np.arange(best.size)
        lam[s, 0], lam[s, 1] = X[best, cols], Y[best, cols]
        delta[s] = value[best, cols]
    return lam, delta


def least_violation(fam: Family, lam_ref: Array) -> tuple[Array, Array]:
    """The point of largest margin nearest λ_ref: unique, and the least violation if infeasible.

    Stage 1 finds the largest margin δ* (:func:`max_margin`); stage 2 projects
    λ_ref on the set where every margin is at least δ* (the bounds moved
    inwards by δ*, or outwards when δ* < 0).

    Returns
    -------
    lam : ndarray, shape (n, 2)
        The point.
    delta : ndarray, shape (n,)
        δ*, N: ≥ 0 where the bounds can be met, else minus the least possible
        largest violation.
    """
    lam1, delta = max_margin(fam)
    moved = replace(
        fam,
        lower=fam.lower + delta[:, None],
        upper=fam.upper - delta[:, None],
        radius=np.maximum(fam.radius - delta, 0.0),
    )
    lam2, found = project(moved, lam_ref)
    return np.where(found[:, None], lam2, lam1), delta
