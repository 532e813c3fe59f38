"""The solution family of G f = w in null-space coordinates, and the bounds in them.

Every f with G f = w is (MODEL.md §4, §5)

    f = f_mp + N λ ,   f_mp = G⁺ w ,   N an orthonormal basis of null(G), λ ∈ R²

(the redundancy m − 6 is 2 for the paper's machine). Because f_mp ⊥ null(G),
the internal force f_int = (I − G⁺ G) f is N λ and ‖f_int‖₂ = ‖λ‖₂ exactly.
The driving forces are affine in λ, drive = A λ + b with A = D N and
b = D f_mp + d0, so the drive bounds are 2 n_act half-planes in λ (in pairs of
parallel lines, lower and upper of one actuator) and the internal-force bound
is the disc ‖λ‖ ≤ r. Their intersection is the feasible set that ``qp``,
``minmax`` and ``polygon`` choose from.

Constraints are numbered c = 0 … 2 n_act: c < n_act is the upper drive bound
of actuator c, n_act ≤ c < 2 n_act the lower bound of actuator c − n_act,
c = 2 n_act the internal-force bound. :meth:`Family.margins` returns the
margins in that order, all in N (ub − drive, drive − lb, r − ‖λ‖).

This module also finds, exactly and batched over samples, the Euclidean
projection onto the feasible set (:func:`project`) and the point of largest
margin (:func:`max_margin`; the set is empty where that margin is negative),
by enumerating the few candidate points where such optima can lie and
evaluating every candidate exactly. A candidate that is not an optimum costs
time, never correctness: each is a genuine point whose objective and
feasibility are computed, so the best one found is optimal as long as the
optimum is among the candidates. The kernels work on chunks of samples with
the sample axis last (:class:`Planar`), candidates as (C, n) arrays.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from allocation.bounds import Bounds
from allocation.platform_matrix import PlatformMatrix, cholesky_solve_soa
from allocation.problem import AllocationProblem
from posture_align.errors import ConfigError

Array = NDArray[np.float64]
Index = NDArray[np.intp] | NDArray[np.bool_] | slice

#: Feasibility tolerance relative to the force scale max(|lb|, |ub|, r): a
#: candidate point counts as feasible when no margin is below −1e-10 of the
#: scale (4e-7 N for the default bounds), well above the rounding of a 2 × 2
#: solve (about 1e-12 of the scale) and well below any physical significance.
FEASIBILITY_RTOL = 1e-10
#: Candidate elements (C × samples) per chunk: small enough to stay in cache.
_CHUNK_ELEMENTS = 1 << 17


# --------------------------------------------------------------------------- the family


def nullspace_basis(matrix: PlatformMatrix, w: Array) -> tuple[Array, Array]:
    """An orthonormal basis of null(G) and the least-norm solution G⁺ w, batched.

    The basis at each sample is the orthonormal basis of null(G) closest, in
    the Frobenius norm (orthogonal Procrustes), to the SVD basis E of the
    first sample: N = P E (Eᵀ P E)^{-1/2} with P = I − Gᵀ (G Gᵀ)⁻¹ G. It is
    continuous along a trajectory, so λ-coordinates of nearby samples are
    comparable. Where null(G) is nearly orthogonal to E the sample's own SVD
    basis is used instead.

    Parameters
    ----------
    matrix : PlatformMatrix
        G, 6 × m per sample, m = 8 (redundancy 2).
    w : ndarray, shape (n, 6)
        Right-hand sides.

    Returns
    -------
    N : ndarray, shape (n, m, 2)
        Orthonormal columns spanning null(G).
    f_mp : ndarray, shape (n, m)
        G⁺ w, N.
    """
    n, m = matrix.n, matrix.m
    first = PlatformMatrix(matrix.lever[:1], matrix.positioner, matrix.axis).dense()[0]
    E = np.linalg.svd(first)[2][6:].T
    gram = matrix.gram_soa(np.ones((m, 1)))
    rhs = np.stack(
        [matrix.matvec_soa(np.broadcast_to(E[:, j, None], (m, n))) for j in range(2)]
        + [np.ascontiguousarray(w.T)],
        axis=1,
    )
    y = cholesky_solve_soa(gram, rhs)
    Y0 = E[:, 0, None] - matrix.rmatvec_soa(y[:, 0])
    Y1 = E[:, 1, None] - matrix.rmatvec_soa(y[:, 1])
    f_mp = matrix.rmatvec_soa(y[:, 2]).T
    # S = YᵀY; S^{-1/2} = adj(S + sI) / (s t), s = sqrt(det S), t = sqrt(tr S + 2 s).
    S00, S01, S11 = (Y0 * Y0).sum(0), (Y0 * Y1).sum(0), (Y1 * Y1).sum(0)
    det = S00 * S11 - S01 * S01
    tr = S00 + S11
    bad = tr - np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0)) < 2e-6
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(det)
        scale = 1.0 / (s * np.sqrt(tr + 2.0 * s))
    N = np.empty((n, m, 2))
    N[:, :, 0] = ((Y0 * (S11 + s) - Y1 * S01) * scale).T
    N[:, :, 1] = ((Y1 * (S00 + s) - Y0 * S01) * scale).T
    if np.any(bad):
        G = PlatformMatrix(matrix.lever[bad], matrix.positioner, matrix.axis).dense()
        N[bad] = np.swapaxes(np.linalg.svd(G)[2][:, 6:, :], 1, 2)
    return N, np.ascontiguousarray(f_mp)


@dataclass(frozen=True)
class Family:
    """The solutions f = f_mp + N λ with their drive bounds and internal-force disc.

    Attributes
    ----------
    N : ndarray, shape (n, m, 2)
        Orthonormal basis of null(G).
    f_mp : ndarray, shape (n, m)
        Least-norm solution G⁺ w, N.
    A : ndarray, shape (n, n_act, 2)
        D N: drive per unit λ.
    b : ndarray, shape (n, n_act)
        D f_mp + d0: drive at λ = 0, N.
    lower, upper : ndarray, shape (n, n_act)
        Drive bounds, N.
    radius : ndarray, shape (n,)
        Bound r on ‖λ‖ = ‖f_int‖₂, N.
    actuator_names : tuple of str
        Actuator names, for messages.
    """

    N: Array
    f_mp: Array
    A: Array
    b: Array
    lower: Array
    upper: Array
    radius: Array
    actuator_names: tuple[str, ...]

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.b.shape[0])

    def forces(self, lam: Array) -> Array:
        """Joint forces f = f_mp + N λ, shape (n, m), N, from λ of shape (n, 2)."""
        return np.asarray(self.f_mp + np.einsum("nmd,nd->nm", self.N, lam))

    def coordinates(self, f: Array) -> Array:
        """λ = Nᵀ (f − f_mp), shape (n, 2): the coordinates of f's projection on the family."""
        return np.asarray(np.einsum("nmd,nm->nd", self.N, f - self.f_mp))

    def drive(self, lam: Array) -> Array:
        """Driving forces A λ + b, shape (n, n_act), N."""
        return np.asarray(np.einsum("nad,nd->na", self.A, lam) + self.b)

    def half_planes(self) -> tuple[Array, Array]:
        """The drive bounds as H λ ≤ h.

        Returns
        -------
        H : ndarray, shape (n, 2 n_act, 2)
            Rows [A; −A] (upper bounds, then lower bounds).
        h : ndarray, shape (n, 2 n_act)
            [ub − b; b − lb], N.
        """
        H = np.concatenate([self.A, -self.A], axis=1)
        h = np.concatenate([self.upper - self.b, self.b - self.lower], axis=1)
        return H, h

    def margins(self, lam: Array) -> Array:
        """Margins to every bound, shape (n, 2 n_act + 1), N (negative: violated)."""
        d = self.drive(lam)
        disc = self.radius - np.linalg.norm(lam, axis=1)
        return np.concatenate([self.upper - d, d - self.lower, disc[:, None]], axis=1)

    @property
    def tolerance(self) -> Array:
        """Absolute feasibility tolerance per sample, shape (n,), N."""
        scale = np.maximum(
            np.max(np.maximum(np.abs(self.lower), np.abs(self.upper)), axis=1), self.radius
        )
        return np.asarray(FEASIBILITY_RTOL * scale)

    def take(self, index: Index) -> Family:
        """The samples selected by ``index`` (integer, boolean or a slice)."""
        return replace(
            self,
            N=self.N[index],
            f_mp=self.f_mp[index],
            A=self.A[index],
            b=self.b[index],
            lower=self.lower[index],
            upper=self.upper[index],
            radius=self.radius[index],
        )

    def constraint_label(self, k: int, c: int) -> str:
        """Readable name of constraint ``c`` at sample ``k``, e.g. ``"drive 3z upper 1500 N"``."""
        a = len(self.actuator_names)
        if c < a:
            return f"drive {self.actuator_names[c]} upper {self.upper[k, c]:g} N"
        if c < 2 * a:
            return f"drive {self.actuator_names[c - a]} lower {self.lower[k, c - a]:g} N"
        return f"the internal-force bound {self.radius[k]:g} N"


def family(problem: AllocationProblem, bounds: Bounds, method: str) -> Family:
    """The solution family of ``problem`` with ``bounds``.

    Raises
    ------
    ConfigError
        When the redundancy m − 6 is not 2 (the geometry is planar).
    """
    if problem.m - 6 != 2:
        raise ConfigError(
            f"allocation.method: {method} needs a redundancy m - 6 = 2; this machine has "
            f"{problem.m - 6} (components {' '.join(problem.component_names)})"
        )
    N, f_mp = nullspace_basis(problem.matrix, problem.w)
    n, a = problem.n, len(problem.actuator_names)
    return Family(
        N=N,
        f_mp=f_mp,
        A=np.asarray(problem.drive_matrix @ N),
        b=problem.drive(f_mp),
        lower=np.broadcast_to(bounds.lower, (n, a)).copy(),
        upper=np.broadcast_to(bounds.upper, (n, a)).copy(),
        radius=np.full(n, bounds.internal_force),
        actuator_names=problem.actuator_names,
    )


# --------------------------------------------------------------------------- planar kernels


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


def infeasible_message(
    problem: AllocationProblem, fam: Family, infeasible: NDArray[np.bool_], lam: Array
) -> str:
    """Describe the infeasible samples: how many, the first, and the bounds that conflict.

    Parameters
    ----------
    problem : AllocationProblem
        For the sample times.
    fam : Family
        The feasible sets, all samples.
    infeasible : ndarray of bool, shape (n,)
        Samples whose set is empty.
    lam : ndarray, shape (n, 2)
        The least-violation points (:func:`least_violation`) at those samples.
    """
    idx = np.flatnonzero(infeasible)
    if idx.size == 0:
        return ""
    k = int(idx[0])
    one = fam.take(np.array([k]))
    marg = one.margins(lam[k : k + 1])[0]
    worst = float(np.min(marg))
    conflict = np.flatnonzero(marg <= worst + max(1e-6 * abs(worst), float(one.tolerance[0])))
    disc = 2 * len(fam.actuator_names)
    drives = [fam.constraint_label(k, int(c)) for c in conflict if c != disc]
    if disc in conflict:
        what = (
            fam.constraint_label(k, disc)
            + " excludes every point meeting "
            + (" and ".join(drives) if drives else "the drive bounds")
        )
    elif len(drives) == 1:
        what = f"{drives[0]} cannot hold"
    else:
        verb = "both" if len(drives) == 2 else "all"
        what = f"{', '.join(drives[:-1])} and {drives[-1]} cannot {verb} hold"
    return (
        f"infeasible at {idx.size} of {fam.n} samples; first at sample {k} "
        f"(t = {problem.t[k]:.6g} s): {what}; the least-violation point (returned there) "
        f"misses them by {-worst:.6g} N"
    )
