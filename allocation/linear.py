"""The weighted pseudo-inverse kernel shared by the linear allocations."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocation import kernels
from allocation.platform_matrix import PlatformMatrix

Array = NDArray[np.float64]


def weighted_pinv_solve(G: Array, w: Array, k: Array) -> Array:
    """Minimise Σ f_c² / k_c subject to G f = w, batched.

    The solution is f = K Gᵀ (G K Gᵀ)⁻¹ w with K = diag(k).

    Parameters
    ----------
    G : ndarray, shape (n, r, m)
        Constraint matrices of full row rank r.
    w : ndarray, shape (n, r)
        Right-hand sides.
    k : ndarray, shape (m,) or (n, m)
        Positive diagonal of K (inverse weights; compliances for `dc`).

    Returns
    -------
    ndarray, shape (n, m)
        The minimiser at every sample.
    """
    GK = G * np.asarray(k)[..., None, :]
    A = GK @ np.swapaxes(G, -1, -2)
    y = np.linalg.solve(A, w[..., None])[..., 0]
    return np.asarray(np.einsum("nrm,nr->nm", GK, y))


def nullspace_projection(G: Array, f: Array) -> Array:
    """The internal force f_int = (I − G⁺ G) f, shape (n, m), batched (dense G)."""
    Gf = np.einsum("nrm,nm->nr", G, f)
    ones = np.ones(G.shape[-1])
    return f - weighted_pinv_solve(G, Gf, ones)


def internal_force_norm(matrix: PlatformMatrix, f: Array) -> Array:
    """‖f_int‖₂ = ‖(I − G⁺ G) f‖₂ per sample, shape (n,), from f of shape (n, m).

    Compiled (:func:`allocation.kernels.internal_force_norm`) unless
    :data:`allocation.kernels.COMPILED` is False; this numpy formula is the reference.
    """
    fT = np.ascontiguousarray(f.T)
    if kernels.compiled(fT.shape[1]):
        return kernels.internal_force_norm(matrix, fT)
    ones = np.ones((matrix.m, 1))
    d = fT - matrix.weighted_pinv_soa(matrix.matvec_soa(fT), ones)
    return np.asarray(np.sqrt(np.einsum("in,in->n", d, d)))


def weighted_pinv(problem_matrix: PlatformMatrix, w: Array, k: Array) -> Array:
    """:func:`weighted_pinv_solve` on the sparse-column G; w (n, 6), k (m,) or (n, m) → (n, m).

    Compiled (:func:`allocation.kernels.weighted_pinv`) unless
    :data:`allocation.kernels.COMPILED` is False; the reference is
    :meth:`PlatformMatrix.weighted_pinv_soa` (equal bit for bit: same operations, same order).
    The result is the (n, m) view of an (m, n) array.
    """
    kk = np.asarray(k, dtype=float)
    kT = kk[:, None] if kk.ndim == 1 else np.ascontiguousarray(kk.T)
    wT = np.ascontiguousarray(w.T)
    if kernels.compiled(wT.shape[1]):
        return kernels.weighted_pinv(problem_matrix, wT, kT).T
    return problem_matrix.weighted_pinv_soa(wT, kT).T
