"""The platform matrix G in sparse-column form, and batched SPD solves with the sample axis last.

Every unknown component c of a spherical-joint force is along a global axis
e_c, so its column of G (MODEL.md §4) is [e_c; r × e_c] with r = S_i − C:
three non-zeros, 1 at row e_c and r_b, −r_a at rows 3 + a, 3 + b, where
(e, a, b) is a cyclic permutation of (x, y, z). Working with these columns,
one (n,)-array per scalar, avoids materialising the (n, 6, m) matrix: the
Gram matrix G K Gᵀ and its Cholesky factor are built entry by entry over all
samples at once. This is the hot path of the linear allocations.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PlatformMatrix:
    """G (6 × m per sample) from the lever arms and the components' positioners and axes.

    Attributes
    ----------
    lever : ndarray, shape (n, n_pos, 3)
        r_i = S_i − C, from the platform's centre of mass to joint i, m.
    positioner : ndarray of int, shape (m,)
        Positioner (position in the mechanism) of each column's component.
    axis : ndarray of int, shape (m,)
        Global axis (0, 1, 2) of each column's component.
    """

    lever: Array
    positioner: NDArray[np.intp]
    axis: NDArray[np.intp]

    @cached_property
    def _entries(self) -> list[tuple[int, int, int, int]]:
        """Per column: (row e, row 3+a, row 3+b, positioner)."""
        return [
            (int(e), 3 + (int(e) + 1) % 3, 3 + (int(e) + 2) % 3, int(p))
            for p, e in zip(self.positioner, self.axis, strict=True)
        ]

    @cached_property
    def lever_soa(self) -> Array:
        """Lever arms as contiguous rows, shape (n_pos, 3, n)."""
        return np.ascontiguousarray(np.transpose(self.lever, (1, 2, 0)))

    def _values(self, c: int) -> tuple[Array, Array]:
        """The two moment-row values (r_b, −r_a) of column c, each shape (n,)."""
        e, _, _, p = self._entries[c]
        lev = self.lever_soa[p]
        return lev[(e + 2) % 3], -lev[(e + 1) % 3]

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.lever.shape[0])

    def take(self, index: NDArray[np.intp] | NDArray[np.bool_] | slice) -> PlatformMatrix:
        """The samples selected by ``index`` (integer, boolean or a slice)."""
        return PlatformMatrix(self.lever[index], self.positioner, self.axis)

    @property
    def m(self) -> int:
        """Number of columns (unknown components)."""
        return int(self.positioner.size)

    def dense(self) -> Array:
        """G as a dense array, shape (n, 6, m)."""
        G = np.zeros((self.n, 6, self.m))
        for c, (e, ra, rb, _) in enumerate(self._entries):
            va, vb = self._values(c)
            G[:, e, c] = 1.0
            G[:, ra, c] = va
            G[:, rb, c] = vb
        return G

    def matvec_soa(self, f: Array) -> Array:
        """G f with f of shape (m, n); returns shape (6, n)."""
        out = np.zeros((6, f.shape[1]))
        for c, (e, ra, rb, _) in enumerate(self._entries):
            va, vb = self._values(c)
            out[e] += f[c]
            out[ra] += va * f[c]
            out[rb] += vb * f[c]
        return out

    def rmatvec_soa(self, y: Array) -> Array:
        """Gᵀ y with y of shape (6, n); returns shape (m, n)."""
        out = np.empty((self.m, y.shape[1]))
        for c, (e, ra, rb, _) in enumerate(self._entries):
            va, vb = self._values(c)
            out[c] = y[e] + va * y[ra] + vb * y[rb]
        return out

    def gram_soa(self, k: Array) -> Array:
        """G K Gᵀ with K = diag(k), k of shape (m, n) or (m, 1); returns shape (6, 6, n)."""
        A = np.zeros((6, 6, self.n))
        for c, (e, ra, rb, _) in enumerate(self._entries):
            va, vb = self._values(c)
            kc = k[c]
            kva, kvb = kc * va, kc * vb
            A[e, e] += kc
            A[e, ra] += kva
            A[e, rb] += kvb
            A[ra, ra] += kva * va
            A[ra, rb] += kva * vb
            A[rb, rb] += kvb * vb
        # every off-diagonal pair was filled in exactly one triangle: symmetrise
        A = A + np.swapaxes(A, 0, 1)
        A[np.arange(6), np.arange(6)] *= 0.5
        return A

    def gram_lower_soa(self, k: Array) -> list[list[Array | None]]:
        """The lower triangle of G K Gᵀ, ``A[i][j]`` for j ≤ i, each (n,) or None where zero.

        The entries of :meth:`gram_soa`, summed in the same order (so equal
        bit for bit), without the structural zeros: every column has a single
        1 in the force rows, so the force block is diagonal, and no column
        has a moment about its own axis. k is (m, n) or (m, 1).
        """
        A: list[list[Array | None]] = [[None] * 6 for _ in range(6)]

        def add(i: int, j: int, value: Array) -> None:
            i, j = max(i, j), min(i, j)
            entry = A[i][j]
            if entry is None:
                A[i][j] = value
            else:
                entry += value

        for c, (e, ra, rb, _) in enumerate(self._entries):
            va, vb = self._values(c)
            kc = k[c]
            kva, kvb = kc * va, kc * vb
            add(e, e, kc.copy())
            add(e, ra, kva)
            add(e, rb, kvb)
            add(ra, ra, kva * va)
            add(ra, rb, kva * vb)
            add(rb, rb, kvb * vb)
        return A

    @cached_property
    def _held(self) -> dict[str, tuple[Array, CholeskyFactor]]:
        """While :meth:`keeping_factor` is open: the last factor of G K Gᵀ and its K."""
        return {}

    @contextmanager
    def keeping_factor(self) -> Iterator[None]:
        """Within this block :meth:`weighted_pinv_soa` keeps its factor of G K Gᵀ.

        A later call with an equal K (the friction fixed point solves the same
        G and K for a new w at every iteration) then substitutes only; the
        result is the same bit for bit. The factor (about 21 n floats) is
        dropped when the outermost block ends, so a result holding this matrix
        holds none; blocks may nest, and a copy made inside one is outside it.
        """
        depth = self.__dict__.get("_keeping", 0)
        if depth == 0:
            self._held.clear()
        self.__dict__["_keeping"] = depth + 1
        try:
            yield
        finally:
            self.__dict__["_keeping"] = depth
            if depth == 0:
                self._held.clear()

    def __getstate__(self) -> dict[str, object]:
        """A copy or pickle keeps no factor and is outside any :meth:`keeping_factor` block."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_held", "_keeping")}

    def weighted_pinv_soa(self, w: Array, k: Array) -> Array:
        """Minimise Σ f_c² / k_c subject to G f = w; w (6, n), k (m, n) or (m, 1); f (m, n).

        The same values as :func:`cholesky_solve_soa` of :meth:`gram_soa`,
        bit for bit, from :meth:`gram_lower_soa` and :func:`sparse_cholesky_solve_soa`,
        which skip the Gram matrix's structural zeros (about half the passes).
        Inside :meth:`keeping_factor` the factor is reused for an equal k.
        """
        keeping = self.__dict__.get("_keeping", 0) > 0
        held = self._held.get("factor") if keeping else None
        if held is not None and held[0].shape == k.shape and np.array_equal(held[0], k):
            factor = held[1]
        else:
            factor = sparse_cholesky_factor_soa(self.gram_lower_soa(k), self.n)
            if keeping:
                self._held["factor"] = (np.array(k, dtype=float), factor)
        return k * self.rmatvec_soa(sparse_cholesky_substitute_soa(factor, w))


@dataclass(frozen=True)
class CholeskyFactor:
    """A batched Cholesky factor L Lᵀ of a sparse lower triangle, the samples last.

    Attributes
    ----------
    L : list of list of ndarray or None
        ``L[i][j]`` for j < i, shape (n,), None where the pattern makes it zero.
    inv : list of ndarray
        1 / L[j][j], each shape (n,).
    singular : ndarray of bool, shape (n,), or None
        Samples with a pivot that is not positive.
    """

    L: list[list[Array | None]]
    inv: list[Array]
    singular: NDArray[np.bool_] | None


def sparse_cholesky_factor_soa(A: list[list[Array | None]], n: int) -> CholeskyFactor:
    """The factor of :func:`sparse_cholesky_solve_soa`'s A, its operations in their order.

    Parameters
    ----------
    A : list of list of ndarray or None
        ``A[i][j]`` for j ≤ i, shape (n,) (or broadcastable), None for an exact zero.
    n : int
        Number of samples.
    """
    r = len(A)

    def full(entry: Array) -> Array:
        """A copy of ``entry`` at shape (n,) (a weight of shape (1,) broadcast)."""
        return entry.copy() if entry.shape == (n,) else np.broadcast_to(entry, (n,)).copy()

    L: list[list[Array | None]] = [[None] * r for _ in range(r)]
    inv: list[Array] = []
    singular: NDArray[np.bool_] | None = None
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(r):
            diag = A[j][j]
            s = full(diag) if diag is not None else np.zeros(n)
            for k in range(j):
                ljk = L[j][k]
                if ljk is not None:
                    s -= ljk * ljk
            inv.append(1.0 / np.sqrt(s))
            singular = ~(s > 0.0) if singular is None else singular | ~(s > 0.0)
            for i in range(j + 1, r):
                a = A[i][j]
                t = full(a) if a is not None else None
                for k in range(j):
                    lik, ljk = L[i][k], L[j][k]
                    if lik is not None and ljk is not None:
                        if t is None:
                            t = np.zeros(n)
                        t -= lik * ljk
                L[i][j] = None if t is None else t * inv[j]
    return CholeskyFactor(L, inv, singular)


def sparse_cholesky_substitute_soa(factor: CholeskyFactor, b: Array) -> Array:
    """Solve L Lᵀ x = b by forward and back substitution; b (r, n) → x (r, n).

    A singular sample (see :func:`sparse_cholesky_solve_soa`) gets NaN in every entry.
    """
    L, inv = factor.L, factor.inv
    r, n = len(inv), b.shape[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        z: list[Array] = []
        for i in range(r):
            s = b[i].copy()
            for k in range(i):
                lik = L[i][k]
                if lik is not None:
                    s -= lik * z[k]
            z.append(s * inv[i])
        x = np.empty((r, n))
        for i in reversed(range(r)):
            s = z[i]
            for k in range(i + 1, r):
                lki = L[k][i]
                if lki is not None:
                    s = s - lki * x[k]
            np.multiply(s, inv[i], out=x[i])
    if factor.singular is not None and factor.singular.any():
        x[:, factor.singular] = np.nan  # a skipped zero would have spread the pivot's inf or nan
    return x


def sparse_cholesky_solve_soa(A: list[list[Array | None]], b: Array) -> Array:
    """:func:`cholesky_solve_soa` of a lower triangle given entry by entry, None where zero.

    The factor's zeros (those the pattern of A implies) are skipped, not
    multiplied: every other operation is that of :func:`cholesky_solve_soa`,
    in its order, so the solution is the same bit for bit. A sample with a
    pivot that is not positive (a singular A) gets NaN in every entry (the
    dense factor spreads non-finite values through the zeros it multiplies).

    Parameters
    ----------
    A : list of list of ndarray or None
        ``A[i][j]`` for j ≤ i, shape (n,) (or broadcastable), None for an exact zero.
    b : ndarray, shape (r, n)
        Right-hand sides.

    Returns
    -------
    ndarray, shape (r, n)
    """
    return sparse_cholesky_substitute_soa(sparse_cholesky_factor_soa(A, b.shape[1]), b)


def cholesky_solve_soa(A: Array, b: Array) -> Array:
    """Solve A x = b for symmetric positive-definite A, batched with the sample axis last.

    Parameters
    ----------
    A : ndarray, shape (r, r, n)
        Symmetric positive-definite matrices (only the lower triangle is read).
    b : ndarray, shape (r, n)
        Right-hand sides.

    Returns
    -------
    ndarray, shape (r, n)
        The solutions. Non-positive pivots (a singular A) give non-finite values.
    """
    r = A.shape[0]
    L: list[list[Array]] = [[np.empty(0)] * r for _ in range(r)]
    inv = []
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(r):
            s = A[j, j].copy()
            for k in range(j):
                s -= L[j][k] * L[j][k]
            d = np.sqrt(s)
            inv.append(1.0 / d)
            for i in range(j + 1, r):
                s = A[i, j].copy()
                for k in range(j):
                    s -= L[i][k] * L[j][k]
                L[i][j] = s * inv[j]
        z: list[Array] = []
        for i in range(r):
            s = b[i].copy()
            for k in range(i):
                s -= L[i][k] * z[k]
            z.append(s * inv[i])
        x: list[Array] = [np.empty(0)] * r
        for i in reversed(range(r)):
            s = z[i]
            for k in range(i + 1, r):
                s = s - L[k][i] * x[k]
            x[i] = s * inv[i]
    return np.stack(x)
