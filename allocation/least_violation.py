"""The forces written at a sample no allocation can hold within its bounds, for any redundancy.

Where the drive bounds and the internal-force bound cannot all be met, a
limit-aware method (``qp``, ``minmax``, ``polygon``) reports the sample
``INFEASIBLE`` and writes the point of **least drive excess with the
internal force held**:

1. the largest drive margin δ* over the family f = f_mp + N λ with
   ‖λ‖ = ‖f_int‖₂ ≤ r: maximise δ subject to ub − drive ≥ δ and
   drive − lb ≥ δ, margins in N (δ* < 0: −δ* is the least possible largest
   drive excess);
2. the point nearest λ_ref whose largest drive excess is within
   :data:`EXCESS_RTOL` (0.1 %) of the sample's largest bound of the least,
   and never above ``mp``'s (λ = 0): minimise ‖λ − λ_ref‖² subject to every
   drive margin ≥ max(δ* − 1e-3 · scale, margin of λ = 0) and ‖λ‖ ≤ r. As
   ``minmax``'s tie-break does, this keeps the least excess from spending
   the whole internal-force budget on a fraction of a newton (3ppps with
   Cz ≤ 2350 N and no friction: 500 N of internal force for 1.2 N on Cz).

Why the internal force is held rather than traded against the drives in one
minimax (largest violation of any bound, in N): the least-norm solution
f_mp (λ = 0, ``mp``) holds the internal-force bound at every sample, so a
point that breaks it to gain on a drive breaks a limit ``mp`` keeps. On
3ppps with Cz ≤ 2350 N the minimax point equalised the two: Cz 52.5 N and
‖f_int‖ 52.5 N beyond their bounds, against ``mp``'s 51.6 N on Cz alone.
This point never exceeds a drive bound by more than ``mp``'s point does and
never exceeds the internal-force bound.

Both stages are small cone programmes (:mod:`allocation.cone_batch`), in the
scaled coordinates x = λ / r of :mod:`allocation.nullspace`. A sample where
Clarabel fails on either keeps λ = 0 (``mp``'s point).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocation.cone_batch import ConeBatch, solve
from allocation.nullspace import FEASIBILITY_RTOL, Family

__all__ = ["EXCESS_RTOL", "held_least_violation", "held_margin", "no_feasible_point"]

Array = NDArray[np.float64]

#: Stage 2 may give up this fraction of the sample's largest bound magnitude (drive
#: bounds and r) of the least drive excess to come nearer λ_ref (as ``minmax``'s
#: ``optimum_rtol``).
EXCESS_RTOL = 1e-3


def held_least_violation(fam: Family, lam_ref: Array) -> tuple[Array, Array]:
    """The least drive excess with ‖f_int‖₂ ≤ r, nearest λ_ref (the module docstring).

    Parameters
    ----------
    fam : Family
        The samples' solution families with their bounds (n samples, dimension d).
    lam_ref : ndarray, shape (n, d)
        Reference coordinates, N (the method's f_ref on the family).

    Returns
    -------
    lam : ndarray, shape (n, d)
        The point, N: ‖λ‖ ≤ r.
    excess : ndarray, shape (n,)
        Its largest drive excess, N (0 where every drive bound is met).
    """
    n, d = fam.n, fam.dim
    if n == 0:
        return np.zeros((0, d)), np.zeros(0)
    rho = fam.radius[:, None]
    H, h = fam.half_planes()
    hs = h / rho
    lam1, delta = held_margin(fam)
    # stage 2: nearest λ_ref with every drive margin ≥ the floor, within the ball
    tol = fam.tolerance
    scale = tol / FEASIBILITY_RTOL
    floor = np.maximum(np.minimum(delta, 0.0) - EXCESS_RTOL * scale,
                       _drive_margin(fam, np.zeros_like(lam1)))
    floor = np.minimum(floor, delta)  # stage 1's point meets it
    relaxed = hs - (floor - tol)[:, None] / rho
    P = np.broadcast_to(np.eye(d), (n, d, d)).copy()
    x_ref = lam_ref / rho
    x_ref = np.where(np.isfinite(x_ref), x_ref, 0.0)
    z2, _ = solve(ConeBatch(P, -x_ref, H, relaxed, np.zeros(d), d))
    lam2 = z2 * rho
    ok = np.all(np.isfinite(lam2), axis=1)
    ok[ok] &= _drive_margin(fam.take(ok), lam2[ok]) >= floor[ok] - 2 * tol[ok]
    lam = np.where(ok[:, None], lam2, lam1)
    return lam, np.maximum(-_drive_margin(fam, lam), 0.0)


def held_margin(fam: Family) -> tuple[Array, Array]:
    """Stage 1: the largest drive margin within ‖λ‖ ≤ r, and a point of it.

    Maximise δ subject to ub − drive ≥ δ, drive − lb ≥ δ and ‖λ‖ ≤ r (the
    ball fixed), margins in N. The bounds can all be met exactly where δ ≥ 0
    (to the family's tolerance): the screen of infeasible samples, too.

    Returns
    -------
    lam : ndarray, shape (n, d)
        A maximiser, N (λ = 0 where Clarabel's answer is not better than it).
    delta : ndarray, shape (n,)
        Its smallest drive margin, N.
    """
    n, d = fam.n, fam.dim
    rho = fam.radius[:, None]
    H, h = fam.half_planes()
    # maximise δ/r subject to H x + δ/r ≤ h/r, ‖x‖ ≤ 1 (x = λ / r)
    G = np.concatenate([H, np.ones((n, H.shape[1], 1))], axis=2)
    q = np.zeros((n, d + 1))
    q[:, d] = -1.0
    z, _ = solve(ConeBatch(np.zeros((n, d + 1, d + 1)), q, G, h / rho, np.zeros(d + 1), d))
    lam = _better_than_mp(fam, np.where(np.isfinite(z[:, :d]), z[:, :d], 0.0) * rho)
    return lam, _drive_margin(fam, lam)


def no_feasible_point(fam: Family) -> NDArray[np.bool_]:
    """Which samples have no point within every drive bound and the ball, shape (n,)."""
    if fam.n == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(held_margin(fam)[1] < -fam.tolerance)


def _drive_margin(fam: Family, lam: Array) -> Array:
    """The smallest drive margin at λ, shape (n,), N (negative: a drive beyond its bound)."""
    margins = fam.margins(lam)[:, :-1]  # the drive rows, not the ball
    return np.asarray(np.min(margins, axis=1, initial=np.inf))


def _better_than_mp(fam: Family, lam: Array) -> Array:
    """``lam`` where its drive margin is at least λ = 0's (``mp``), else λ = 0.

    Stage 1 is a maximisation from which λ = 0 is a feasible point: a solver
    answer below it (a failure, or within the solver's gap) gives way to it,
    so the result never exceeds a drive bound by more than ``mp``.
    """
    zero = np.zeros_like(lam)
    keep = _drive_margin(fam, lam) >= _drive_margin(fam, zero) - fam.tolerance
    keep &= np.linalg.norm(lam, axis=1) <= fam.radius * (1.0 + 1e-9)
    return np.where(keep[:, None], lam, zero)
