"""One null-space basis of the redundancy, of any dimension, and the bounds in its coordinates.

Every f with G f = w is (MODEL.md §4, §5, §8)

    f = f_mp + N λ ,   f_mp = G⁺ w ,   N an orthonormal basis of null(G), λ ∈ R^d

with d = m − rank(G) the redundancy (m − 6 when the platform is held: 2 for
the paper's machine, 3 for ``3ppps``, 6 for ``4ppps``). Because
f_mp ⊥ null(G), the internal force f_int = (I − G⁺ G) f is N λ and
‖f_int‖₂ = ‖λ‖₂ exactly. The driving forces are affine in λ, drive = A λ + b
with A = D N and b = D f_mp + d0, so the drive bounds are 2 n_act half-spaces
in λ (in pairs of parallel ones, lower and upper of one actuator) and the
internal-force bound is the ball ‖λ‖ ≤ r. Their intersection is the feasible
set that ``qp``, ``minmax`` and ``polygon`` choose from.

This module is the one place the basis is built: the allocations
(:class:`Family`) and the planner's path coefficients
(:mod:`planner.coefficients`, whose λ are these coordinates) use
:func:`nullspace_basis`. The exact planar kernels of the d = 2 case
(projection, largest margin) are :mod:`allocation.planar`.

Constraints are numbered c = 0 … 2 n_act: c < n_act is the upper drive bound
of actuator c, n_act ≤ c < 2 n_act the lower bound of actuator c − n_act,
c = 2 n_act the internal-force bound. :meth:`Family.margins` returns the
margins in that order, all in N (ub − drive, drive − lb, r − ‖λ‖).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
#: Singular values of G below this fraction of the largest count as zero (rank).
RANK_RTOL = 1e-10
#: Smallest eigenvalue of YᵀY (Y the projected reference basis) below which a
#: sample takes its own SVD basis instead of the aligned one.
ALIGN_MIN = 1e-6
#: (YᵀY)^{-1/2} by Newton–Schulz where ‖I − YᵀY‖_F is at most this (every
#: eigenvalue in [0.5, 1.5]: at most 6 steps), else by ``eigh``.
NEWTON_START = 0.5
#: A Newton–Schulz step taken at ‖I − Z Y‖_F ≤ this is the last (error ≤ 4e-17).
NEWTON_DONE = 1e-8
#: Newton–Schulz steps before a sample falls back to ``eigh``.
NEWTON_STEPS = 8


# --------------------------------------------------------------------------- the basis


def reference_basis(matrix: PlatformMatrix) -> Array:
    """The SVD basis E of null(G) at the first sample, shape (m, d), checked to hold the platform.

    Raises
    ------
    ConfigError
        When G has rank < 6 at the first sample: the components do not span
        every wrench direction, so the platform is not held.
    """
    G0 = matrix.take(slice(0, 1)).dense()[0]
    _, sv, Vt = np.linalg.svd(G0)
    rank = int(np.sum(sv > RANK_RTOL * max(float(sv[0]), 1e-300))) if sv.size else 0
    if rank < 6:
        raise ConfigError(
            f"mechanism: the unknown joint-force components span only {rank} of the 6 "
            "wrench directions (G has rank < 6), so the platform is not held; make another "
            "axis active or add a positioner"
        )
    return np.ascontiguousarray(Vt[rank:].T)


def nullspace_basis(matrix: PlatformMatrix, w: Array) -> tuple[Array, Array]:
    """An orthonormal basis of null(G) and the least-norm solution G⁺ w, batched.

    The basis at each sample is the orthonormal basis of null(G) closest, in
    the Frobenius norm (orthogonal Procrustes), to the SVD basis E of the
    first sample: N = Y (Yᵀ Y)^{-1/2} with Y = P E, P = I − Gᵀ (G Gᵀ)⁻¹ G. It
    is continuous along a trajectory, so λ-coordinates of nearby samples are
    comparable. Where null(G) is nearly orthogonal to E (an eigenvalue of
    Yᵀ Y below :data:`ALIGN_MIN`) the sample's own SVD basis is used instead.
    For d = 2, (Yᵀ Y)^{-1/2} is in closed form; otherwise by Newton–Schulz
    where Yᵀ Y is near I, else from ``eigh`` (:func:`_align`).

    Parameters
    ----------
    matrix : PlatformMatrix
        G, 6 × m per sample.
    w : ndarray, shape (n, 6)
        Right-hand sides, N and N·m.

    Returns
    -------
    N : ndarray, shape (n, m, d)
        Orthonormal columns spanning null(G), d = m − rank(G) (0 when G is
        square).
    f_mp : ndarray, shape (n, m)
        G⁺ w, N.

    Raises
    ------
    ConfigError
        When G has rank < 6 at the first sample: the components do not span
        every wrench direction, so the platform is not held.
    """
    n, m = matrix.n, matrix.m
    E = reference_basis(matrix)
    d = E.shape[1]
    gram = matrix.gram_soa(np.ones((m, 1)))
    rhs = np.stack(
        [matrix.matvec_soa(np.broadcast_to(E[:, j, None], (m, n))) for j in range(d)]
        + [np.ascontiguousarray(w.T)],
        axis=1,
    )
    y = cholesky_solve_soa(gram, rhs)
    f_mp = np.ascontiguousarray(matrix.rmatvec_soa(y[:, d]).T)
    Y = [E[:, j, None] - matrix.rmatvec_soa(y[:, j]) for j in range(d)]  # each (m, n)
    if d == 2:
        N, bad = _align_planar(Y[0], Y[1])
    elif d == 0:  # G square (r = 0): the family is the one point f_mp
        N, bad = np.zeros((n, m, 0)), np.zeros(n, dtype=bool)
    else:
        N, bad = _align(np.stack(Y, axis=2).transpose(1, 0, 2))
    if np.any(bad):
        G = matrix.take(bad).dense()
        N[bad] = np.swapaxes(np.linalg.svd(G)[2][:, 6:, :], 1, 2)
    return N, f_mp


def _align_planar(Y0: Array, Y1: Array) -> tuple[Array, NDArray[np.bool_]]:
    """N = Y (YᵀY)^{-1/2} for d = 2 in closed form; Y0, Y1 of shape (m, n)."""
    # S = YᵀY; S^{-1/2} = adj(S + sI) / (s t), s = sqrt(det S), t = sqrt(tr S + 2 s).
    S00, S01, S11 = (Y0 * Y0).sum(0), (Y0 * Y1).sum(0), (Y1 * Y1).sum(0)
    det = S00 * S11 - S01 * S01
    tr = S00 + S11
    bad = tr - np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0)) < 2.0 * ALIGN_MIN
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(det)
        scale = 1.0 / (s * np.sqrt(tr + 2.0 * s))
    N = np.empty((Y0.shape[1], Y0.shape[0], 2))
    N[:, :, 0] = ((Y0 * (S11 + s) - Y1 * S01) * scale).T
    N[:, :, 1] = ((Y1 * (S00 + s) - Y0 * S01) * scale).T
    return N, bad


def _align(Y: Array) -> tuple[Array, NDArray[np.bool_]]:
    """N = Y (YᵀY)^{-1/2} for any d, Y of shape (n, m, d).

    S = YᵀY; where ‖I − S‖_F ≤ :data:`NEWTON_START`, (the usual case along a
    motion, S near I) S^{-1/2} by :func:`_inverse_sqrt_newton`, a few batched
    d × d products; elsewhere, and where that has not converged, by the
    symmetric eigendecomposition (:func:`_align_eigh`). Both give S^{-1/2}
    to rounding.
    """
    n, m, d = Y.shape
    if d == 0:
        return np.zeros((n, m, 0)), np.zeros(n, dtype=bool)
    S = np.swapaxes(Y, 1, 2) @ Y
    off = S - np.eye(d)
    near = np.einsum("nij,nij->n", off, off) <= NEWTON_START**2
    Z = np.empty_like(S)
    done = np.zeros(n, dtype=bool)
    if near.all():
        Z, done = _inverse_sqrt_newton(S)
    elif near.any():
        Z[near], done[near] = _inverse_sqrt_newton(S[near])
    N = np.asarray(Y @ Z) if done.all() else np.empty_like(Y)
    bad = np.zeros(n, dtype=bool)
    if not done.all():
        N[done] = Y[done] @ Z[done]
        N[~done], bad[~done] = _align_eigh(Y[~done], S[~done])
    return N, bad


def _inverse_sqrt_newton(S: Array) -> tuple[Array, NDArray[np.bool_]]:
    """S^{-1/2} by the coupled Newton–Schulz iteration, S of shape (n, d, d), ‖I − S‖₂ < 1.

    Y₀ = S, Z₀ = I, T = (3 I − Z Y) / 2, Y ← Y T, Z ← T Z: Z → S^{-1/2}
    quadratically (Higham, Functions of Matrices, §6.3; the coupled form is
    stable), each step 3 products. With ε = ‖I − Z Y‖_F the step leaves Z
    within (3/8) ε² (relative) of S^{-1/2}, so a sample stops after the step
    taken at ε ≤ :data:`NEWTON_DONE` (below 1e-16), which needs Z only. From
    ‖I − S‖_F ≤ :data:`NEWTON_START` that is at most 6 steps.

    Returns
    -------
    Z : ndarray, shape (n, d, d)
        S^{-1/2} where ``done``.
    done : ndarray of bool, shape (n,)
        Converged within :data:`NEWTON_STEPS` steps.
    """
    n, d, _ = S.shape
    Z = np.empty_like(S)
    done = np.zeros(n, dtype=bool)
    live = np.arange(n)
    R, Yk, Zk = S.copy(), S, None  # R = Z Y at Z = I, Y = S
    for _ in range(NEWTON_STEPS):
        diag = R.reshape(-1, d * d)[:, :: d + 1]  # a view of the diagonals
        diag -= 1.0  # R is now E = Z Y − I
        stop = np.einsum("nij,nij->n", R, R) <= NEWTON_DONE**2  # ‖E‖_F
        R *= -0.5
        diag += 1.0  # R is now T = I − E / 2
        Zk = R if Zk is None else R @ Zk
        if stop.all():  # the usual case: every sample at the same step
            Z[live], done[live] = Zk, True
            break
        if stop.any():
            Z[live[stop]], done[live[stop]] = Zk[stop], True
            keep = ~stop
            live, R, Yk, Zk = live[keep], R[keep], Yk[keep], Zk[keep]
        Yk = Yk @ R
        R = Zk @ Yk
    return Z, done


def _align_eigh(Y: Array, S: Array) -> tuple[Array, NDArray[np.bool_]]:
    """N = Y S^{-1/2} from the eigendecomposition of S = YᵀY; Y (n, m, d), S (n, d, d).

    Also flags the samples with an eigenvalue below :data:`ALIGN_MIN`.
    """
    e, V = np.linalg.eigh(S)
    bad = e[:, 0] < ALIGN_MIN
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_sqrt = (V / np.sqrt(np.where(bad[:, None], 1.0, e))[:, None, :]) @ np.swapaxes(V, 1, 2)
    return np.asarray(Y @ inv_sqrt), bad


def nearest_solution(
    matrix: PlatformMatrix, w: Array, f_ref: Array, W: Array
) -> tuple[Array, Array]:
    """The solution of G f = w nearest f_ref in the W-norm, and its internal force, batched.

    f = f_ref + K Gᵀ (G K Gᵀ)⁻¹ (w − G f_ref) with K = W⁻¹: the minimiser of
    ½ (f − f_ref)ᵀ W (f − f_ref) over the whole family, no bound. It is
    f_mp + N λ₀ with λ₀ = −(Nᵀ W N)⁻¹ Nᵀ W (f_mp − f_ref) for every orthonormal
    basis N of null(G), but needs none: two 6 × 6 solves per sample. Its
    internal force is f − f_mp ∈ null(G), so ‖f_int‖₂ = ‖f − f_mp‖₂ = ‖λ₀‖₂.

    Parameters
    ----------
    matrix : PlatformMatrix
        G, 6 × m per sample.
    w : ndarray, shape (n, 6)
        Right-hand sides, N and N·m.
    f_ref : ndarray, shape (n, m)
        Reference joint forces, N.
    W : ndarray, shape (m,) or (n, m)
        Positive diagonal of the weight.

    Returns
    -------
    f : ndarray, shape (n, m)
        The nearest solution, N (non-finite where G G ᵀ is singular).
    internal : ndarray, shape (n,)
        ‖f_int‖₂ of it, N.
    """
    fT, wT = np.ascontiguousarray(f_ref.T), np.ascontiguousarray(w.T)
    k = 1.0 / (W[:, None] if W.ndim == 1 else np.ascontiguousarray(W.T))
    f = fT + matrix.weighted_pinv_soa(wT - matrix.matvec_soa(fT), k)
    f_int = f - matrix.weighted_pinv_soa(wT, np.ones((matrix.m, 1)))
    return np.ascontiguousarray(f.T), np.sqrt(np.einsum("in,in->n", f_int, f_int))


# --------------------------------------------------------------------------- the family


@dataclass(frozen=True)
class Family:
    """The solutions f = f_mp + N λ with their drive bounds and internal-force ball (any d).

    Attributes
    ----------
    N : ndarray, shape (n, m, d)
        Orthonormal basis of null(G) (:func:`nullspace_basis`).
    f_mp : ndarray, shape (n, m)
        Least-norm solution G⁺ w, N.
    A : ndarray, shape (n, n_act, d)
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

    @property
    def dim(self) -> int:
        """Dimension d of the redundancy (of λ)."""
        return int(self.N.shape[2])

    def forces(self, lam: Array) -> Array:
        """Joint forces f = f_mp + N λ, shape (n, m), N, from λ of shape (n, d)."""
        return np.asarray(self.f_mp + np.einsum("nmd,nd->nm", self.N, lam))

    def coordinates(self, f: Array) -> Array:
        """λ = Nᵀ (f − f_mp), shape (n, d): the coordinates of f's projection on the family."""
        return np.asarray(np.einsum("nmd,nm->nd", self.N, f - self.f_mp))

    def drive(self, lam: Array) -> Array:
        """Driving forces A λ + b, shape (n, n_act), N."""
        return np.asarray(np.einsum("nad,nd->na", self.A, lam) + self.b)

    def half_planes(self) -> tuple[Array, Array]:
        """The drive bounds as H λ ≤ h.

        Returns
        -------
        H : ndarray, shape (n, 2 n_act, d)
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


def family(
    problem: AllocationProblem,
    bounds: Bounds,
    method: str = "",
    *,
    dimension: int | None = None,
    samples: NDArray[np.intp] | None = None,
) -> Family:
    """The solution family of ``problem`` with ``bounds`` (at ``samples``, default all).

    Parameters
    ----------
    problem : AllocationProblem
        The problem.
    bounds : Bounds
        Drive and internal-force bounds.
    method : str
        The method that asks, for messages.
    dimension : int, optional
        The redundancy the method needs (2 for the planar kernels of
        :mod:`allocation.planar`); another is refused by name.
    samples : ndarray of int, optional
        Only these samples, in this order (the basis is aligned to the
        first of them).

    Raises
    ------
    ConfigError
        When the redundancy m − 6 is not ``dimension``, or G has rank < 6.
    """
    if dimension is not None and problem.m - 6 != dimension:
        raise ConfigError(
            f"allocation.method: {method} needs a redundancy m - 6 = {dimension}; this machine "
            f"has {problem.m - 6} (components {' '.join(problem.component_names)})"
        )
    matrix, w, offset = problem.matrix, problem.w, problem.drive_offset
    if samples is not None:
        matrix, w, offset = matrix.take(samples), w[samples], offset[samples]
    N, f_mp = nullspace_basis(matrix, w)
    n, a = matrix.n, len(problem.actuator_names)
    return Family(
        N=N,
        f_mp=f_mp,
        A=np.asarray(problem.drive_matrix @ N),
        b=np.asarray(f_mp @ problem.drive_matrix.T + offset),
        lower=np.broadcast_to(bounds.lower, (n, a)).copy(),
        upper=np.broadcast_to(bounds.upper, (n, a)).copy(),
        radius=np.full(n, bounds.internal_force),
        actuator_names=problem.actuator_names,
    )


def free_answer(
    problem: AllocationProblem, bounds: Bounds, f_ref: Array, W: Array
) -> tuple[Array, NDArray[np.bool_]]:
    """``qp``'s answer where its unconstrained minimiser keeps every bound, without a basis.

    The point of G f = w nearest f_ref in the W-norm (:func:`nearest_solution`)
    is the optimum wherever it meets every bound to the tolerance of
    :attr:`Family.tolerance` (the test of the first step of
    :func:`allocation.conic.shortcut`, on the same margins). No null-space
    basis is built for these samples.

    Parameters
    ----------
    problem : AllocationProblem
        The problem.
    bounds : Bounds
        Its drive and internal-force bounds.
    f_ref : ndarray, shape (n, m)
        Reference joint forces, N.
    W : ndarray, shape (m,) or (n, m)
        Positive diagonal of the weight.

    Returns
    -------
    f : ndarray, shape (n, m)
        The unconstrained minimisers, N (meaningless where not ``answered``).
    answered : ndarray of bool, shape (n,)
        Where that is the optimum.
    """
    f, internal = nearest_solution(problem.matrix, problem.w, f_ref, W)
    drive = problem.drive(f)
    reach = float(np.max(np.maximum(np.abs(bounds.lower), np.abs(bounds.upper))))
    tol = FEASIBILITY_RTOL * max(reach, bounds.internal_force)
    with np.errstate(invalid="ignore"):
        answered = (
            np.all(bounds.upper - drive >= -tol, axis=1)
            & np.all(drive - bounds.lower >= -tol, axis=1)
            & (bounds.internal_force - internal >= -tol)
        )
    return f, np.asarray(answered)
