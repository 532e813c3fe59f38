"""Compiled kernels of the linear allocations, one pass over the samples (numba).

The numpy formulas of :class:`~allocation.platform_matrix.PlatformMatrix`
(sample axis last, one array operation per scalar of the Gram matrix and of
its Cholesky factor) are the reference; the kernels here do the same
arithmetic sample by sample, in registers, so that each sample's inputs are
read once and its outputs written once. They follow the reference's order of
operations (the Gram entries summed column by column, the factor's and the
triangular solves' sums in increasing index, a singular sample all NaN), so
their results are the reference's to round-off; the tests compare the two
(tests/allocation/test_kernels.py, tests/dynamics/test_kernels.py).

numba is imported on the first call of a kernel, never at import (it takes
about 0.3 s): ``posture-align --help`` and every numpy-only path stay free
of it. Each kernel is compiled with ``cache=True``: the first call of a
process loads the machine code from ``__pycache__`` instead of compiling it
(a compile happens once per source change and machine).

:data:`COMPILED` chooses the path; the environment variable
``POSTURE_ALIGN_NUMPY=1`` sets it False at import (the numpy reference
everywhere), and tests set it to compare the two. Below
:data:`MIN_SAMPLES` samples the numpy path runs: there it is faster than
numba's one-off load.
"""

from __future__ import annotations

import inspect
import math
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation.platform_matrix import PlatformMatrix
from posture_align.errors import ConfigError

__all__ = [
    "COMPILED",
    "compiled",
    "compiled_from",
    "internal_force_norm",
    "jit",
    "matvec",
    "njit_cached",
    "residual_norm",
    "weighted_pinv",
]

Array = NDArray[np.float64]
Index = NDArray[np.intp]



def _numpy_only(value: str) -> bool:
    """Whether ``POSTURE_ALIGN_NUMPY`` asks for the numpy reference everywhere.

    ``1``/``true``/``yes``/``on`` do; empty, ``0``/``false``/``no``/``off`` do
    not (any case); any other value is refused, naming it, rather than read as
    either (a :class:`~posture_align.errors.ConfigError`: the command line's
    one line and exit 2).
    """
    word = value.strip().lower()
    if word in ("", "0", "false", "no", "off"):
        return False
    if word in ("1", "true", "yes", "on"):
        return True
    raise ConfigError(
        f"POSTURE_ALIGN_NUMPY = {value!r}: expected 1/true/yes/on (the numpy reference "
        "everywhere) or 0/false/no/off (the compiled kernels where they pay)"
    )


#: Whether the compiled kernels may run (True) or the numpy reference always
#: (False): the stateful friction's kernel (:mod:`dynamics.friction_engine`)
#: obeys it too.
COMPILED: bool = not _numpy_only(os.environ.get("POSTURE_ALIGN_NUMPY", ""))
#: Fewest samples for the compiled path. A process's first compiled call costs
#: about 1.4 s (numba's import, 0.4 s, and loading the kernels from the cache,
#: 1 s); below this size the numpy path takes under 0.15 s a call, and a small
#: run (the CLI's 2001-sample examples) never loads numba.
MIN_SAMPLES = 50_000


#: A thread's own fewest samples for the compiled path, set by :func:`compiled_from`.
_override = threading.local()


def compiled(n: int) -> bool:
    """Whether the compiled kernels run for ``n`` samples.

    :data:`COMPILED` and ``n`` ≥ :data:`MIN_SAMPLES`, or ≥ the threshold a
    :func:`compiled_from` block of this thread sets (read at each call).
    """
    least = getattr(_override, "min_samples", None)
    return COMPILED and n >= (MIN_SAMPLES if least is None else least)


@contextmanager
def compiled_from(min_samples: int | None) -> Iterator[None]:
    """Run this thread's calls in the block compiled from ``min_samples`` samples.

    For work whose size makes numba's one-off load pay although each call is
    small: a large study's cases (:mod:`studies.batch`). ``None`` leaves
    :data:`MIN_SAMPLES` in force. :data:`COMPILED` False (``POSTURE_ALIGN_NUMPY=1``)
    still wins. The block's calls give the numpy path's results to round-off,
    not bit for bit (the module docstring).
    """
    previous = getattr(_override, "min_samples", None)
    _override.min_samples = min_samples
    try:
        yield
    finally:
        _override.min_samples = previous


def jit(namespace: dict[str, Any]) -> None:
    """Compile a module's kernels with ``numba.njit(cache=True)``, in place.

    Every global ``_name_c`` bound to a plain Python function (the module
    binds ``_name_c = _name`` at its end) is rebound to its compiled
    dispatcher. numba compiles at a dispatcher's first call, once all are
    rebound, so a kernel calling ``_helper_c`` finds it compiled. numba is
    imported here, lazily; with ``cache=True`` a later process loads the
    machine code from ``__pycache__``.

    Parameters
    ----------
    namespace : dict
        The module's ``globals()``; marked, so that a later call returns at once.
    """
    if namespace.get(_COMPILED_MARK):
        return
    for name, value in list(namespace.items()):
        if name.startswith("_") and name.endswith("_c") and inspect.isfunction(value):
            namespace[name] = njit_cached(value, error_model="numpy")
    namespace[_COMPILED_MARK] = True


#: The key :func:`jit` sets in a module's namespace once its kernels are compiled.
_COMPILED_MARK = "__kernels_compiled__"


def njit_cached(fn: Callable[..., Any], **options: Any) -> Any:
    """``numba.njit(cache=True, **options)(fn)``, or uncached where no cache can be written.

    numba caches beside the source (``__pycache__``), else in the user's
    cache folder (``NUMBA_CACHE_DIR`` chooses another); where none is
    writable (a read-only install and home) it refuses ``cache=True``. The
    kernel is then compiled in every process instead of failing.
    """
    import numba  # lazily: about 0.3 s, only for the compiled path

    try:
        return numba.njit(cache=True, **options)(fn)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if "cannot cache" not in str(exc):
            raise
        return numba.njit(**options)(fn)


def _ready() -> None:
    """Compile (or load from the cache) this module's kernels, once per process."""
    jit(globals())


def _layout(matrix: PlatformMatrix) -> tuple[Array, Index, Index]:
    """The kernels' view of G: lever arms (n_pos, 3, n), positioners and axes (m,)."""
    return (
        np.ascontiguousarray(matrix.lever_soa, dtype=np.float64),
        np.ascontiguousarray(matrix.positioner, dtype=np.intp),
        np.ascontiguousarray(matrix.axis, dtype=np.intp),
    )


def weighted_pinv(matrix: PlatformMatrix, w: Array, k: Array) -> Array:
    """:meth:`PlatformMatrix.weighted_pinv_soa`, compiled: min Σ f_c² / k_c s.t. G f = w.

    Parameters
    ----------
    matrix : PlatformMatrix
        G, n samples, m columns.
    w : ndarray, shape (6, n)
        Right-hand sides, N and N·m.
    k : ndarray, shape (m, n) or (m, 1)
        Positive diagonal of K.

    Returns
    -------
    ndarray, shape (m, n)
        f, N; all NaN at a sample whose G K Gᵀ is not positive definite.
    """
    _ready()
    out = np.empty((matrix.m, w.shape[1]))
    _weighted_pinv_c(
        *_layout(matrix), np.ascontiguousarray(w, float), np.ascontiguousarray(k, float), out
    )
    return out


def matvec(matrix: PlatformMatrix, f: Array) -> Array:
    """:meth:`PlatformMatrix.matvec_soa`, compiled (bit for bit): G f, (6, n), from f (m, n)."""
    _ready()
    out = np.empty((6, f.shape[1]))
    _matvec_c(*_layout(matrix), np.ascontiguousarray(f, float), out)
    return out


def internal_force_norm(matrix: PlatformMatrix, f: Array) -> Array:
    """‖(I − G⁺ G) f‖₂ per sample, compiled, shape (n,), from f of shape (m, n), N."""
    _ready()
    out = np.empty(f.shape[1])
    _internal_force_norm_c(*_layout(matrix), np.ascontiguousarray(f, float), out)
    return out


def residual_norm(matrix: PlatformMatrix, f: Array, w: Array) -> Array:
    """‖G f − w‖₂ per sample, compiled, shape (n,), from f (m, n) and w (6, n), N."""
    _ready()
    out = np.empty(f.shape[1])
    _residual_norm_c(
        *_layout(matrix), np.ascontiguousarray(f, float), np.ascontiguousarray(w, float), out
    )
    return out


#: Samples per block. The kernels run a block's samples in their innermost
#: loops (independent lanes, which the compiler may vectorise) and keep its
#: working arrays in L1 (the Gram matrices of 64 samples: 18 kB).
BLOCK = 64


def _gram(
    lever: Array, positioner: Index, axis: Index, k: Array, s0: int, nb: int, A: Array
) -> None:
    """Lower triangle of G K Gᵀ at samples s0 … s0 + nb − 1 into ``A`` (6, 6, BLOCK).

    Column c of G is e_e in the force rows and r_b, −r_a at rows 3 + a, 3 + b,
    (e, a, b) cyclic (MODEL.md §4); the columns are summed in order, as in
    :meth:`PlatformMatrix.gram_lower_soa`. ``k`` is (m, n) or (m, 1).
    """
    for i in range(6):
        for j in range(6):
            for s in range(nb):
                A[i, j, s] = 0.0
    per_sample = k.shape[1] > 1
    for c in range(positioner.shape[0]):
        e = axis[c]
        a, b = (e + 1) % 3, (e + 2) % 3
        ra, rb = 3 + a, 3 + b
        hi, lo = max(ra, rb), min(ra, rb)
        # rows held in locals: the compiler cannot tell that they do not alias
        row_a, row_b = lever[positioner[c], a][s0:], lever[positioner[c], b][s0:]
        k_c = k[c, s0:] if per_sample else k[c, :1]
        A_ee, A_ae, A_be = A[e, e], A[ra, e], A[rb, e]
        A_aa, A_ab, A_bb = A[ra, ra], A[hi, lo], A[rb, rb]
        for s in range(nb):
            kc = k_c[s] if per_sample else k_c[0]
            va, vb = row_b[s], -row_a[s]
            kva, kvb = kc * va, kc * vb
            A_ee[s] += kc
            A_ae[s] += kva
            A_be[s] += kvb
            A_aa[s] += kva * va
            A_ab[s] += kva * vb
            A_bb[s] += kvb * vb


def _block_solve(A: Array, nb: int, y: Array, inv: Array, t: Array, ok: NDArray[np.bool_]) -> None:
    """Solve A y = y in place for a block: A (6, 6, BLOCK) becomes its Cholesky factor.

    The operations of :func:`sparse_cholesky_solve_soa` in its order (the
    zeros it skips are exact zeros here); ``inv`` (6, BLOCK) receives the
    reciprocals of the factor's diagonal, ``t`` (BLOCK,) is scratch, ``ok``
    (BLOCK,) is False at a sample whose pivot is not positive (singular).
    """
    for s in range(nb):
        ok[s] = True
    for j in range(6):
        for s in range(nb):
            t[s] = A[j, j, s]
        for q in range(j):
            for s in range(nb):
                t[s] -= A[j, q, s] * A[j, q, s]
        for s in range(nb):
            ok[s] = ok[s] and t[s] > 0.0
            inv[j, s] = 1.0 / math.sqrt(t[s])
        for i in range(j + 1, 6):
            for s in range(nb):
                t[s] = A[i, j, s]
            for q in range(j):
                for s in range(nb):
                    t[s] -= A[i, q, s] * A[j, q, s]
            for s in range(nb):
                A[i, j, s] = t[s] * inv[j, s]
    for i in range(6):
        for q in range(i):
            for s in range(nb):
                y[i, s] -= A[i, q, s] * y[q, s]
        for s in range(nb):
            y[i, s] *= inv[i, s]
    for i in range(5, -1, -1):
        for q in range(i + 1, 6):
            for s in range(nb):
                y[i, s] = y[i, s] - A[q, i, s] * y[q, s]
        for s in range(nb):
            y[i, s] *= inv[i, s]


def _block_matvec(
    lever: Array, positioner: Index, axis: Index, f: Array, s0: int, nb: int, g: Array
) -> None:
    """G f at samples s0 … s0 + nb − 1 into ``g`` (6, BLOCK), in :meth:`matvec_soa`'s order."""
    for i in range(6):
        for s in range(nb):
            g[i, s] = 0.0
    for c in range(positioner.shape[0]):
        e = axis[c]
        a, b = (e + 1) % 3, (e + 2) % 3
        row_a, row_b, f_c = lever[positioner[c], a][s0:], lever[positioner[c], b][s0:], f[c, s0:]
        g_e, g_a, g_b = g[e], g[3 + a], g[3 + b]
        for s in range(nb):
            fc = f_c[s]
            g_e[s] += fc
            g_a[s] += row_b[s] * fc
            g_b[s] += -row_a[s] * fc


def _matvec(lever: Array, positioner: Index, axis: Index, f: Array, out: Array) -> None:
    """G f into ``out`` (6, n); see :func:`matvec`."""
    g = np.empty((6, BLOCK))
    for s0 in range(0, f.shape[1], BLOCK):
        nb = min(BLOCK, f.shape[1] - s0)
        _block_matvec_c(lever, positioner, axis, f, s0, nb, g)
        for i in range(6):
            for s in range(nb):
                out[i, s0 + s] = g[i, s]


def _weighted_pinv(
    lever: Array, positioner: Index, axis: Index, w: Array, k: Array, out: Array
) -> None:
    """Write f = K Gᵀ (G K Gᵀ)⁻¹ w into ``out`` (m, n); see :func:`weighted_pinv`."""
    n = w.shape[1]
    A, y, inv = np.empty((6, 6, BLOCK)), np.empty((6, BLOCK)), np.empty((6, BLOCK))
    t, ok = np.empty(BLOCK), np.empty(BLOCK, dtype=np.bool_)
    per_sample = k.shape[1] > 1
    for s0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - s0)
        _gram_c(lever, positioner, axis, k, s0, nb, A)
        for i in range(6):
            for s in range(nb):
                y[i, s] = w[i, s0 + s]
        _block_solve_c(A, nb, y, inv, t, ok)
        for c in range(positioner.shape[0]):
            e = axis[c]
            a, b = (e + 1) % 3, (e + 2) % 3
            row_a, row_b = lever[positioner[c], a], lever[positioner[c], b]
            for s in range(nb):
                kc = k[c, s0 + s] if per_sample else k[c, 0]
                Gty = y[e, s] + row_b[s0 + s] * y[3 + a, s] + -row_a[s0 + s] * y[3 + b, s]
                out[c, s0 + s] = kc * Gty if ok[s] else math.nan


def _internal_force_norm(
    lever: Array, positioner: Index, axis: Index, f: Array, out: Array
) -> None:
    """‖(I − G⁺ G) f‖₂ into ``out`` (n,); see :func:`internal_force_norm`."""
    m, n = f.shape
    A, y, inv = np.empty((6, 6, BLOCK)), np.empty((6, BLOCK)), np.empty((6, BLOCK))
    t, ok, total = np.empty(BLOCK), np.empty(BLOCK, dtype=np.bool_), np.empty(BLOCK)
    ones = np.ones((m, 1))
    for s0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - s0)
        _block_matvec_c(lever, positioner, axis, f, s0, nb, y)
        _gram_c(lever, positioner, axis, ones, s0, nb, A)
        _block_solve_c(A, nb, y, inv, t, ok)
        for s in range(nb):
            total[s] = 0.0
        for c in range(m):
            e = axis[c]
            a, b = (e + 1) % 3, (e + 2) % 3
            row_a, row_b = lever[positioner[c], a], lever[positioner[c], b]
            for s in range(nb):
                Gty = y[e, s] + row_b[s0 + s] * y[3 + a, s] + -row_a[s0 + s] * y[3 + b, s]
                d = f[c, s0 + s] - Gty
                total[s] += d * d
        for s in range(nb):
            out[s0 + s] = math.sqrt(total[s]) if ok[s] else math.nan


def _residual_norm(
    lever: Array, positioner: Index, axis: Index, f: Array, w: Array, out: Array
) -> None:
    """‖G f − w‖₂ into ``out`` (n,); see :func:`residual_norm`."""
    n = f.shape[1]
    g, total = np.empty((6, BLOCK)), np.empty(BLOCK)
    for s0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - s0)
        _block_matvec_c(lever, positioner, axis, f, s0, nb, g)
        for s in range(nb):
            total[s] = 0.0
        for i in range(6):
            g_i, w_i = g[i], w[i, s0:]
            for s in range(nb):
                r = g_i[s] - w_i[s]
                total[s] += r * r
        for s in range(nb):
            out[s0 + s] = math.sqrt(total[s])


# The kernels' compiled names, the Python functions until :func:`_ready` compiles them.
_gram_c: Callable[..., Any] = _gram
_block_solve_c: Callable[..., Any] = _block_solve
_block_matvec_c: Callable[..., Any] = _block_matvec
_matvec_c: Callable[..., Any] = _matvec
_weighted_pinv_c: Callable[..., Any] = _weighted_pinv
_internal_force_norm_c: Callable[..., Any] = _internal_force_norm
_residual_norm_c: Callable[..., Any] = _residual_norm
