"""The weighted pseudo-inverse kernel shared by the linear allocations."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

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
    """The internal force f_int = (I − G⁺ G) f, shape (n, m), batched."""
    Gf = np.einsum("nrm,nm->nr", G, f)
    ones = np.ones(G.shape[-1])
    return f - weighted_pinv_solve(G, Gf, ones)
