"""``qp`` and ``minmax`` for a redundancy of any dimension: one cone programme per sample.

With d = m − 6 ≠ 2 (``3ppps``: 3, ``4ppps``: 6, or the paper's machine with
3y driven: 3) the exact planar kernels of :mod:`allocation.planar` do not
apply. In the coordinates x = λ / r of :mod:`allocation.nullspace` the
internal-force bound is the unit ball ‖x‖ ≤ 1, a second-order cone, so each
sample is a small second-order cone programme solved by Clarabel directly
(not through qpsolvers, whose QPs have no cones), :data:`BLOCK_SAMPLES` at a
time as one block-diagonal programme (a block that fails, or a sample whose
answer misses a bound, is solved again alone):

- ``qp``: minimise ½ xᵀ (Nᵀ W N) x + xᵀ Nᵀ W (f_mp − f_ref) / r subject to
  [A; −A] x ≤ [ub − b; b − lb] / r and ‖x‖ ≤ 1. Samples whose unconstrained
  minimiser keeps every bound are answered first, without a null-space
  basis (:func:`allocation.nullspace.free_answer`: two 6 × 6 solves, no
  eigendecomposition); the family is built for the others only. Of these,
  samples answered exactly by a small active set (the most violated drive
  row; it and the row its point violates most; the ball alone when W ∝ I:
  :func:`shortcut`) skip the solver;
- rows the unit ball implies (‖row‖ ≤ right-hand side) are left out of the
  block programmes (:func:`_live_rows`); every answer is checked on all rows;
- ``minmax``: the same constraints with the epigraph variable τ,
  minimise τ + (ε/2) ‖x − x_ref‖² subject to ±(A r x + b)_k / s_k ≤ τ; the
  epigraph rows of drives that cannot reach the least possible τ over the
  ball are left out too (:func:`_quiet_drives`). That is stage 1; stage 2,
  the least internal force near its optimum, is :mod:`allocation.minmax_tiebreak`;
- a sample Clarabel reports primal infeasible is ``INFEASIBLE``, with f there
  the point of least drive excess with the internal force held, nearest
  f_ref (:mod:`allocation.least_violation`);
- a sample it fails on, or whose answer misses a bound by more than 1e-9 of
  the force scale, is ``SOLVER_FAILED``, with the largest-margin point.

The options ``solver``, ``solver_options`` and ``layout`` choose the QP
backend of the planar case only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocation.bounds import Bounds, DriveScales, ScaleLike
from allocation.cone_batch import ACCEPT_RTOL, IMPLIED_RTOL, ConeBatch, solve
from allocation.least_violation import (
    StageOneScreen,
    held_least_violation,
    infeasible_message,
)
from allocation.nullspace import (
    FEASIBILITY_RTOL,
    Family,
    family,
    free_answer,
    reference_basis,
)
from allocation.problem import Allocation, AllocationProblem, SampleStatus, status_array

Array = NDArray[np.float64]

#: The two-row shortcut needs det(A P⁻¹ Aᵀ) above this fraction of the product
#: of its diagonal (the sine² of the rows' angle in the P⁻¹ metric).
TWO_ROWS_MIN = 1e-10
#: Weight of ``minmax``'s regulariser toward f_ref (as in :mod:`allocation.minmax`).
REGULARISATION = 1e-6


def max_margin(fam: Family) -> tuple[Array, Array]:
    """The point of largest margin to every bound, and that margin (N), for any d.

    Returns
    -------
    lam : ndarray, shape (n, d)
        A maximiser (zeros where Clarabel fails).
    delta : ndarray, shape (n,)
        The largest margin, N: negative where the bounds cannot be met.
    """
    n, d = fam.n, fam.dim
    rho = fam.radius[:, None]
    H, h = fam.half_planes()
    G = np.concatenate([H, np.ones((n, H.shape[1], 1))], axis=2)
    t = np.zeros(d + 1)
    t[d] = 1.0
    q = np.zeros((n, d + 1))
    q[:, d] = -1.0
    z, _ = solve(ConeBatch(np.zeros((n, d + 1, d + 1)), q, G, h / rho, t, d))
    z = np.where(np.isfinite(z), z, 0.0)
    lam = z[:, :d] * rho
    return lam, np.min(fam.margins(lam), axis=1)


def finish(
    problem: AllocationProblem,
    fam: Family,
    z: Array,
    status: list[str],
    method: str,
    samples: NDArray[np.intp] | None = None,
    f: Array | None = None,
    lam_ref: Array | None = None,
    screen: StageOneScreen | None = None,
) -> Allocation:
    """The allocation from the solved x = z[:, :d] (scaled by r), statuses checked and reported.

    Parameters
    ----------
    problem : AllocationProblem
        The problem.
    fam : Family
        The family of the solved samples.
    z : ndarray, shape (n_fam, v)
        Their solutions (NaN where unsolved).
    status : list of str
        Clarabel's status per solved sample.
    method : str
        For messages.
    samples : ndarray of int, optional
        The samples of ``problem`` that ``fam`` holds (default all).
    f : ndarray, shape (n, m), optional
        The joint forces of the other samples, N (all OK).
    lam_ref : ndarray, shape (n_fam, d), optional
        The reference's coordinates on the family, for the points of the
        infeasible samples (:func:`allocation.least_violation.held_least_violation`;
        default 0, ``mp``'s point).
    screen : StageOneScreen, optional
        The screen of ``fam``'s samples the solve used: the stage 1 it kept
        is not solved again for the infeasible samples' points.
    """
    d = fam.dim
    idx = np.arange(problem.n) if samples is None else samples
    lam = z[:, :d] * fam.radius[:, None]
    infeasible = np.array([s == "PrimalInfeasible" for s in status], dtype=bool)
    solved = np.all(np.isfinite(lam), axis=1) & ~infeasible
    scale = fam.tolerance / FEASIBILITY_RTOL
    worst = np.min(fam.margins(np.where(solved[:, None], lam, 0.0)), axis=1)
    failed = ~infeasible & (~solved | (worst < -ACCEPT_RTOL * scale))
    out = status_array(problem.n)
    out[idx[infeasible]] = SampleStatus.INFEASIBLE
    out[idx[failed]] = SampleStatus.SOLVER_FAILED
    parts = []
    if failed.any():  # a feasible sample: the point of largest margin
        lam[failed] = max_margin(fam.take(failed))[0]
    if infeasible.any():
        ref = np.zeros((fam.n, d)) if lam_ref is None else lam_ref
        known = None if screen is None else screen.stage_one(infeasible)
        lam[infeasible] = held_least_violation(
            fam.take(infeasible), ref[infeasible], stage_one=known
        )[0]
    if infeasible.any():
        parts.append(infeasible_message(problem, fam, infeasible, lam, samples))
    if failed.any():
        k = int(np.flatnonzero(failed)[0])
        why = (
            f"Clarabel status {status[k]!r}"
            if not solved[k]
            else f"the solution misses a bound by {-worst[k]:.3g} N"
        )
        parts.append(
            f"{method} (Clarabel, redundancy {d}) failed at {int(failed.sum())} of "
            f"{problem.n} samples; first at sample {idx[k]} (t = {problem.t[idx[k]]:.6g} s): "
            f"{why}; the largest-margin point is returned there"
        )
    if samples is None:
        return Allocation(fam.forces(lam), out, "; ".join(parts))
    forces = np.array(f, dtype=float)
    forces[samples] = fam.forces(lam)
    return Allocation(forces, out, "; ".join(parts))


def shortcut(fam: Family, P: Array, q: Array) -> tuple[Array, NDArray[np.bool_]]:
    """``qp``'s answer where one of four small active sets gives it, exactly.

    The minimiser of ½ xᵀ P x + qᵀ x over a subset of the constraints that meets
    every constraint is the optimum over all of them. Tried in order: no
    constraint (x = −P⁻¹ q, as in the planar case); the drive row x₀ violates
    most (by its distance), active (closed form; the minimiser over that
    half-space only where x₀ violates it, its multiplier ≥ 0: a row x₀ meets,
    made active, gives a point that is not the optimum); that row and the one
    the point so found violates most, both active (:func:`_two_rows`, where
    both multipliers are ≥ 0); the unit ball alone, where P is a multiple of
    I (x₀ / ‖x₀‖, the default W = I). Feasible means every margin
    ≥ −``fam.tolerance`` (:meth:`Family.margins`), as for the planar kernels.

    Returns
    -------
    x : ndarray, shape (n, d)
        The answers (meaningless where not ``answered``), x = λ / r.
    answered : ndarray of bool, shape (n,)
        Where a shortcut gave the optimum; the other samples need the solver.
    """
    rho = fam.radius[:, None]
    tol = fam.tolerance[:, None]
    if fam.dim == 0:  # no redundancy: the one point, answered when it meets the bounds
        return np.zeros(q.shape), feasible_sub(fam, np.zeros(q.shape), rho, tol)
    try:
        x0 = np.asarray(-np.linalg.solve(P, q[..., None])[..., 0], dtype=np.float64)
    except np.linalg.LinAlgError:  # a singular weight: every sample to the solver
        return np.zeros(q.shape), np.zeros(q.shape[0], dtype=bool)
    x = x0.copy()
    answered = feasible_sub(fam, x0, rho, tol)
    rest = np.flatnonzero(~answered)
    if rest.size:
        sub = fam.take(rest)
        H, h = sub.half_planes()
        h = h / rho[rest]
        x0r, Pr, each = x0[rest], P[rest], np.arange(rest.size)
        norms = np.linalg.norm(H, axis=2).clip(1e-300)
        over = np.einsum("ncd,nd->nc", H, x0r) - h
        k1 = np.argmax(over / norms, axis=1)
        a1 = H[each, k1]
        Pa1 = np.linalg.solve(Pr, a1[..., None])[..., 0]
        m11 = np.sum(a1 * Pa1, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mu1 = over[each, k1] / m11
        x1 = x0r - mu1[:, None] * Pa1
        ok = (mu1 >= 0.0) & feasible_sub(sub, x1, rho[rest], tol[rest])
        x[rest[ok]], answered[rest[ok]] = x1[ok], True
        two = np.flatnonzero(~ok & (mu1 >= 0.0))
        if two.size:
            rows = (H[two], h[two], norms[two], k1[two])
            x12, ok2 = _two_rows(
                sub.take(two), Pr[two], x0r[two], x1[two], *rows, Pa1[two], m11[two]
            )
            x[rest[two[ok2]]], answered[rest[two[ok2]]] = x12[ok2], True
    rest = np.flatnonzero(~answered)
    if rest.size:
        Pr = P[rest]
        diag = Pr[:, 0, 0]
        off = np.abs(Pr - diag[:, None, None] * np.eye(P.shape[1]))
        iso = np.all(off <= 1e-12 * np.abs(diag)[:, None, None], axis=(1, 2))
        norm = np.linalg.norm(x0[rest], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            x2 = x0[rest] / norm[:, None]
        ok = iso & (norm > 1.0) & feasible_sub(fam.take(rest), x2, rho[rest], tol[rest])
        x[rest[ok]], answered[rest[ok]] = x2[ok], True
    return x, answered


def _two_rows(
    fam: Family,
    P: Array,
    x0: Array,
    x1: Array,
    H: Array,
    h: Array,
    norms: Array,
    k1: NDArray[np.intp],
    Pa1: Array,
    m11: Array,
) -> tuple[Array, NDArray[np.bool_]]:
    """The shortcut's two-row step: rows k1 and the one x1 violates most, both active.

    x = x₀ − P⁻¹ Aᵀ μ with A the two rows and μ = (A P⁻¹ Aᵀ)⁻¹ (A x₀ − h_A)
    (a 2 × 2 solve). Where μ ≥ 0 that is the minimiser over the two
    half-spaces (the KKT conditions of that relaxation), so the optimum where
    it meets every bound. Rows nearly parallel (A P⁻¹ Aᵀ within
    :data:`TWO_ROWS_MIN` of singular) are left to the solver.

    Parameters
    ----------
    fam : Family
        The samples tried (n of them).
    P : ndarray, shape (n, d, d)
        Hessians.
    x0, x1 : ndarray, shape (n, d)
        The unconstrained minimisers and the one-row points.
    H, h : ndarray, shapes (n, c, d), (n, c)
        Drive rows and right-hand sides (scaled by r), :meth:`Family.half_planes`.
    norms : ndarray, shape (n, c)
        ‖H_k‖.
    k1 : ndarray of int, shape (n,)
        The first row.
    Pa1 : ndarray, shape (n, d)
        P⁻¹ H_k1.
    m11 : ndarray, shape (n,)
        H_k1ᵀ P⁻¹ H_k1.

    Returns
    -------
    x : ndarray, shape (n, d)
        The two-row points (meaningless where not ``ok``).
    ok : ndarray of bool, shape (n,)
        Where that is the optimum.
    """
    each = np.arange(x0.shape[0])
    over1 = np.einsum("ncd,nd->nc", H, x1) - h
    k2 = np.argmax(over1 / norms, axis=1)
    a2 = H[each, k2]
    Pa2 = np.linalg.solve(P, a2[..., None])[..., 0]
    m12 = np.sum(H[each, k1] * Pa2, axis=1)
    m22 = np.sum(a2 * Pa2, axis=1)
    r1 = np.einsum("nd,nd->n", H[each, k1], x0) - h[each, k1]
    r2 = np.einsum("nd,nd->n", a2, x0) - h[each, k2]
    det = m11 * m22 - m12 * m12
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        mu1 = (m22 * r1 - m12 * r2) / det
        mu2 = (m11 * r2 - m12 * r1) / det
        # where det = 0 (not ``regular``) x is inf or NaN: meaningless, never ``ok``
        x = x0 - mu1[:, None] * Pa1 - mu2[:, None] * Pa2
    regular = (k2 != k1) & (det > TWO_ROWS_MIN * m11 * m22)
    ok = regular & (mu1 >= 0.0) & (mu2 >= 0.0)
    ok &= feasible_sub(fam, x, fam.radius[:, None], fam.tolerance[:, None])
    return x, ok


def feasible_sub(fam: Family, x: Array, rho: Array, tol: Array) -> NDArray[np.bool_]:
    """Whether x = λ / r meets every bound of ``fam`` to ``tol`` (N), shape (n,)."""
    with np.errstate(invalid="ignore"):
        return np.asarray(np.all(fam.margins(x * rho) >= -tol, axis=1))


def qp(problem: AllocationProblem, bounds: Bounds, f_ref: Array, W: Array) -> Allocation:
    """``qp`` for any redundancy: the nearest feasible f to f_ref in the W-norm.

    Samples whose unconstrained minimiser keeps every bound are answered by
    :func:`allocation.nullspace.free_answer`; the family is built for the
    others only, which go to :func:`shortcut` and then to Clarabel.

    Parameters
    ----------
    problem : AllocationProblem
        The problem.
    bounds : Bounds
        Its drive and internal-force bounds.
    f_ref : ndarray, shape (n, m)
        Reference joint forces, N.
    W : ndarray, shape (m,) or (n, m)
        Diagonal of the objective's weight (positive).

    Raises
    ------
    ConfigError
        When G has rank < 6 at the first sample (the platform is not held).
    """
    reference_basis(problem.matrix)  # the platform is held, or a ConfigError
    f, free = free_answer(problem, bounds, f_ref, W)
    # a singular pose (G loses rank at a later sample: the unconstrained
    # answer is not finite) is that sample's failure, not the layout's
    singular = ~free & ~np.all(np.isfinite(f), axis=1)
    rest = np.flatnonzero(~free & ~singular)
    if rest.size == 0:
        return _singular_failed(problem, Allocation.ok(f), singular)
    fam = family(problem, bounds, "qp", samples=rest)
    Wr = W if W.ndim == 1 else W[rest]
    rho = fam.radius[:, None]
    WN = Wr[..., None] * fam.N
    P = np.swapaxes(fam.N, 1, 2) @ WN
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    q = np.einsum("nmd,nm->nd", WN, fam.f_mp - f_ref[rest]) / rho
    z, answered = shortcut(fam, P, q)
    todo = np.flatnonzero(~answered)
    status = ["Solved"] * fam.n
    screen = StageOneScreen(fam, todo)
    if todo.size:
        sub = fam.take(todo)
        H, h = sub.half_planes()
        batch = ConeBatch(P[todo], q[todo], H, h / rho[todo], np.zeros(fam.dim), fam.dim)
        z[todo], st = solve(batch, screen=screen)
        for i, k in enumerate(todo):
            status[k] = st[i]
    return _singular_failed(
        problem,
        finish(problem, fam, z, status, "qp", samples=rest, f=f,
               lam_ref=fam.coordinates(f_ref[rest]), screen=screen),
        singular,
    )


def _singular_failed(
    problem: AllocationProblem, alloc: Allocation, singular: NDArray[np.bool_]
) -> Allocation:
    """``alloc`` with the ``singular`` samples (shape (n,)) failed: NaN forces, a message."""
    if not singular.any():
        return alloc
    f, status = np.array(alloc.f, dtype=float), alloc.status.copy()
    f[singular] = np.nan
    status[singular] = SampleStatus.SOLVER_FAILED
    k = int(np.flatnonzero(singular)[0])
    why = (
        f"qp: G is singular at {int(singular.sum())} of {problem.n} samples (the components "
        f"no longer hold the platform there); first at sample {k} "
        f"(t = {problem.t[k]:.6g} s): no joint forces"
    )
    return Allocation(f, status, "; ".join(m for m in (why, alloc.message) if m))


def minmax(problem: AllocationProblem, fam: Family, f_ref: Array, scale: ScaleLike) -> Allocation:
    """``minmax``'s stage 1 for any redundancy: the least largest scaled drive, near f_ref.

    Parameters
    ----------
    problem : AllocationProblem
        The problem.
    fam : Family
        Its solution family with the bounds.
    f_ref : ndarray, shape (n, m)
        Reference joint forces, N.
    scale : DriveScales or ndarray, shape (n_act,)
        Scales s⁻_k and s⁺_k (or one s_k for both signs), N.
    """
    n, a = fam.b.shape
    d = fam.dim
    rho = fam.radius[:, None]
    eps = REGULARISATION
    P = np.zeros((n, d + 1, d + 1))
    P[:, np.arange(d), np.arange(d)] = eps
    q = np.concatenate([-eps * fam.coordinates(f_ref) / rho, np.ones((n, 1))], axis=1)
    s = DriveScales.of(scale)  # rows drive / s⁺ ≤ τ, then −drive / s⁻ ≤ τ
    H, h = fam.half_planes()
    G = np.zeros((n, 4 * a, d + 1))
    G[:, :a, :d] = fam.A * (rho / s.positive)[..., None]
    G[:, a : 2 * a, :d] = -fam.A * (rho / s.negative)[..., None]
    G[:, : 2 * a, d] = -1.0
    G[:, 2 * a :, :d] = H
    hc = np.concatenate([-fam.b / s.positive, fam.b / s.negative, h / rho], axis=1)
    quiet = _quiet_drives(fam, s)
    implied = np.concatenate([quiet, quiet, np.zeros((n, 2 * a), dtype=bool)], axis=1)
    screen = StageOneScreen(fam)
    z, status = solve(ConeBatch(P, q, G, hc, np.zeros(d + 1), d), implied=implied,
                      screen=screen)
    return finish(problem, fam, z, status, "minmax", lam_ref=fam.coordinates(f_ref),
                  screen=screen)


def _quiet_drives(fam: Family, scale: ScaleLike) -> NDArray[np.bool_]:
    """The drives whose epigraph rows ±drive_k / s_k ≤ τ of ``minmax`` cannot bind, (n, n_act).

    Over the ball drive_k spans b_k ± R_k (R_k = r ‖A_k‖): its scaled value lies in [lo_k, hi_k],
    lo_k = max((b_k − R_k) / s⁺_k, (−b_k − R_k) / s⁻_k), hi_k = max((b_k + R_k) / s⁺_k,
    (R_k − b_k) / s⁻_k), so τ ≥ max_j lo_j at every feasible point (the rows of the drive j that
    attains it are kept: its hi_j ≥ lo_j). A drive with hi_k below that floor
    (by :data:`IMPLIED_RTOL`) meets its rows wherever the others hold: leaving
    them out changes neither the feasible set nor the optimum.
    """
    reach, s = fam.radius[:, None] * np.linalg.norm(fam.A, axis=2), DriveScales.of(scale)
    lo = np.maximum((fam.b - reach) / s.positive, (-fam.b - reach) / s.negative)
    hi = np.maximum((fam.b + reach) / s.positive, (reach - fam.b) / s.negative)
    floor = np.max(lo, axis=1, keepdims=True)
    return np.asarray((floor > 0.0) & (hi <= floor * (1.0 - IMPLIED_RTOL)))


# ConeBatch and solve re-exported from allocation.cone_batch
__all__ = ["ConeBatch", "finish", "max_margin", "minmax", "qp", "solve"]
