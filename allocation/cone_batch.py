"""Independent small cone programmes, solved by Clarabel a block of samples at a time.

The solver machinery of :mod:`allocation.conic` (``qp`` and ``minmax`` for any
redundancy) and of :mod:`allocation.least_violation`: a :class:`ConeBatch` of
per-sample programmes in variables z whose first d entries x lie in a ball,
solved :data:`BLOCK_SAMPLES` at a time as one block-diagonal programme
(:func:`solve`), every answer checked against its own rows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import SolverError

try:
    import clarabel
    import scipy.sparse as sp
except ImportError as exc:  # a core dependency; named if it is missing all the same
    raise SolverError(
        f"allocation: qp and minmax with a redundancy other than 2, and the forces of an "
        f"infeasible sample there, need the package {exc.name!r}, which is not installed"
    ) from exc

Array = NDArray[np.float64]

#: Clarabel's tolerances (those of ``qp``'s Clarabel backend).
SETTINGS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "tol_ktratio": 1e-8}
#: An answer may miss a bound by at most 1e-9 of the force scale (as in ``qp``).
ACCEPT_RTOL = 1e-9
#: Samples per block-diagonal Clarabel programme (1: one programme per sample).
BLOCK_SAMPLES = 64
#: A row the unit ball implies with this relative margin is left out of the blocks.
IMPLIED_RTOL = 1e-6


@dataclass(frozen=True)
class ConeBatch:
    """Independent cone programmes, one per sample, in variables z (the first d are x).

    minimise ½ zᵀ P z + qᵀ z subject to G z ≤ h and ‖z[:d]‖ ≤ 1 − tᵀ z.

    Attributes
    ----------
    P : ndarray, shape (n, v, v)
        Symmetric positive semidefinite Hessians.
    q : ndarray, shape (n, v)
        Linear terms.
    G : ndarray, shape (n, c, v)
        Inequality matrices.
    h : ndarray, shape (n, c)
        Inequality right-hand sides.
    t : ndarray, shape (v,)
        How the ball's radius shrinks with z (0 for a fixed unit ball).
    d : int
        Dimension of x.
    """

    P: Array
    q: Array
    G: Array
    h: Array
    t: Array
    d: int


def clarabel_settings() -> clarabel.DefaultSettings:
    """Clarabel's settings for every conic programme here: quiet, :data:`SETTINGS` tolerances."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in SETTINGS.items():
        setattr(settings, key, value)
    return settings


def _ball(batch: ConeBatch) -> tuple[Array, Array]:
    """Rows and right-hand side of the cone ‖z[:d]‖ ≤ 1 − tᵀ z in Clarabel's A z + s = b."""
    d, v = batch.d, batch.q.shape[1]
    ball = np.zeros((d + 1, v))
    ball[0] = batch.t
    ball[1:, :d] = -np.eye(d)
    b_ball = np.zeros(d + 1)
    b_ball[0] = 1.0
    return ball, b_ball


def _held(batch: ConeBatch, k: NDArray[np.intp], z: Array) -> NDArray[np.bool_]:
    """Which samples' z meet their bounds to :data:`ACCEPT_RTOL` (of 1 and of |h|)."""
    tol = ACCEPT_RTOL * np.maximum(1.0, np.abs(batch.h[k]).max(axis=1))
    lin = np.max(np.einsum("ncv,nv->nc", batch.G[k], z) - batch.h[k], axis=1) <= tol
    cone = np.linalg.norm(z[:, : batch.d], axis=1) <= 1.0 - z @ batch.t + tol
    return np.asarray(lin & cone & np.all(np.isfinite(z), axis=1))


def _block_diagonal(M: Array) -> sp.csc_matrix:
    """The block-diagonal sparse matrix of the blocks M, shape (B, R, C) -> (B R, B C)."""
    B, R, C = M.shape
    j, r, c = np.nonzero(M)
    shape = (B * R, B * C)
    return sp.csc_matrix((M[j, r, c], (j * R + r, j * C + c)), shape=shape)


def _live_rows(batch: ConeBatch) -> NDArray[np.bool_]:
    """Which rows of G z ≤ h can bind, shape (n, c): all but those the unit ball implies.

    A row in x = z[:d] alone with ‖G_k‖ (1 + :data:`IMPLIED_RTOL`) ≤ h_k holds
    for every ‖x‖ ≤ 1 (Cauchy–Schwarz), so leaving it out changes nothing; only
    when the ball is fixed (t = 0). Every answer is checked on all rows after.
    """
    G, h, d = batch.G, batch.h, batch.d
    if np.any(batch.t != 0.0):
        return np.ones(h.shape, dtype=bool)
    x_only = ~np.any(G[:, :, d:] != 0.0, axis=2)
    implied = np.linalg.norm(G[:, :, :d], axis=2) * (1.0 + IMPLIED_RTOL) <= h
    return np.asarray(~(x_only & implied))


def _solve_block(
    batch: ConeBatch, k: NDArray[np.intp], settings: Any, live: NDArray[np.bool_]
) -> Array | None:
    """The samples k as one block-diagonal programme; None unless Clarabel solves it.

    Only the rows ``live`` (shape (n, c)) of each sample enter, with its ball.
    """
    d = batch.d
    ball, b_ball = _ball(batch)
    M = np.concatenate([batch.G[k], np.broadcast_to(ball, (k.size, *ball.shape))], axis=1)
    B, R, C = M.shape
    keep = np.concatenate([live[k], np.ones((B, d + 1), dtype=bool)], axis=1)
    new_row = np.cumsum(keep.ravel()) - 1
    j, r, col = np.nonzero(M * keep[..., None])
    A = sp.csc_matrix(
        (M[j, r, col], (new_row[j * R + r], j * C + col)), shape=(int(keep.sum()), B * C)
    )
    P = _block_diagonal(np.triu(batch.P[k]))
    rhs = np.concatenate([batch.h[k], np.broadcast_to(b_ball, (B, b_ball.size))], axis=1)
    count = live[k].sum(axis=1)
    soc = clarabel.SecondOrderConeT(d + 1)
    cones: list[Any] = []
    for c_j in count.tolist():
        if c_j:
            cones.append(clarabel.NonnegativeConeT(c_j))
        cones.append(soc)
    sol = clarabel.DefaultSolver(P, batch.q[k].ravel(), A, rhs[keep], cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    return np.asarray(sol.x).reshape(B, -1)


def solve(
    batch: ConeBatch,
    block: int | None = None,
    implied: NDArray[np.bool_] | None = None,
    screen: Callable[[NDArray[np.intp]], NDArray[np.bool_]] | None = None,
) -> tuple[Array, list[str]]:
    """Solve every sample; the solutions (NaN where unsolved) and Clarabel's statuses.

    With ``block`` > 1 (default :data:`BLOCK_SAMPLES`), samples are solved
    ``block`` at a time as one block-diagonal programme, without the rows the
    ball implies (:func:`_live_rows`) nor those ``implied`` (shape (n, c):
    rows the caller knows the other rows and the ball imply); a block Clarabel
    does not solve, and a sample whose answer misses a bound (any row) by more
    than :data:`ACCEPT_RTOL`, is solved again alone with every row (so
    statuses are per sample). With ``screen`` (sample indices (k,) -> which of
    them have no feasible point, (k,) bool), a block Clarabel does not solve
    is screened first: those samples are ``PrimalInfeasible`` without a
    solve of their own, and the others are solved again as one block (a
    block of infeasible samples otherwise costs one programme per sample).
    """
    n, v = batch.q.shape
    c, d = batch.h.shape[1], batch.d
    ball, b_ball = _ball(batch)
    cones = [clarabel.NonnegativeConeT(c), clarabel.SecondOrderConeT(d + 1)]
    settings = clarabel_settings()
    x = np.full((n, v), np.nan)
    status = ["Unsolved"] * n
    size = BLOCK_SAMPLES if block is None else block
    alone = np.arange(n)
    if size > 1:
        live = _live_rows(batch) if implied is None else _live_rows(batch) & ~implied
        redo = []
        for start in range(0, n, size):
            k = np.arange(start, min(start + size, n))
            z = _solve_block(batch, k, settings, live)
            if z is None and screen is not None and k.size > 1:
                empty = screen(k)  # samples with no feasible point, told apart in one block
                for j in k[empty]:
                    status[j] = "PrimalInfeasible"
                k = k[~empty]
                z = _solve_block(batch, k, settings, live) if k.size else np.zeros((0, v))
            if z is None:
                redo.append(k)
                continue
            ok = _held(batch, k, z)
            x[k[ok]] = z[ok]
            for j in k[ok]:
                status[j] = "Solved"
            redo.append(k[~ok])
        alone = np.concatenate(redo) if redo else np.zeros(0, dtype=np.intp)
    for j in alone:
        A = sp.csc_matrix(np.vstack([batch.G[j], ball]))
        P = sp.triu(sp.csc_matrix(batch.P[j])).tocsc()
        rhs = np.concatenate([batch.h[j], b_ball])
        sol = clarabel.DefaultSolver(P, batch.q[j], A, rhs, cones, settings).solve()
        status[j] = str(sol.status)
        if status[j] in ("Solved", "AlmostSolved"):
            x[j] = np.asarray(sol.x)
    return x, status


__all__ = [
    "ACCEPT_RTOL", "BLOCK_SAMPLES", "IMPLIED_RTOL", "SETTINGS", "ConeBatch",
    "clarabel_settings", "solve",
]
