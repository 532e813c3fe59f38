"""``minmax``'s second stage: the least internal force among the near-optimal forces.

With a redundancy, min max_k |drive_k| / s_k rarely has one minimiser. Where
the largest scaled drive barely depends on λ (the rods' vertical loads of
``3ppps`` are statically determined but for the platform's small tilt), the
optimum is a whole face, or is gained by a fraction of a newton at the
price of the whole internal-force budget; stage 1 returns some point of it,
often one on the ball ‖λ‖ = r. Stage 2 (MODEL.md §5, docs/model.md
"``minmax``: the tie-break") takes, of the forces whose largest scaled drive
is at most

    τ̄ = τ₁ (1 + :data:`OPTIMUM_RTOL`) + :data:`OPTIMUM_ATOL`

(τ₁ that of stage 1's point) within every bound, the one of least internal
force ‖f_int‖₂ = ‖λ‖₂: the projection of λ = 0 (``mp``) on

    {λ : max(lb_k, −τ̄ s_k) ≤ (A λ + b)_k ≤ min(ub_k, τ̄ s_k)}.

Its minimiser is unique, and no farther from 0 than stage 1's point, which
lies in the set, so ‖λ‖ ≤ r holds without being imposed and the internal
force never grows. Where ``mp`` itself is within τ̄ the answer is ``mp``.
The projection is exact for d = 2 (:func:`allocation.planar.project`) and
otherwise :func:`allocation.conic.shortcut` (the unconstrained point λ = 0,
one row, two rows), then Clarabel for the rest. A sample whose stage-2 answer
misses a bound, is not found, or is farther from 0 than stage 1's keeps
stage 1's point.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from allocation import conic
from allocation.nullspace import FEASIBILITY_RTOL, Family
from allocation.planar import project
from allocation.problem import Allocation, SampleStatus

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: Relative tolerance on the optimum: stage 2 may raise the largest scaled drive
#: by this fraction of stage 1's (0.1 %: 2.4 N on the 2402 N peak of 3ppps' rod Cz,
#: about the friction μ_c r = 0.005 × 500 N that a full internal force adds).
OPTIMUM_RTOL = 1e-3
#: Absolute tolerance on the optimum, in units of the scales s_k (1e-9 s_k: 4 µN
#: at 4000 N), for samples whose optimum is near zero.
OPTIMUM_ATOL = 1e-9


def objective(drive: Array, scale: Array) -> Array:
    """max_k |drive_k| / s_k, shape (n,), from drives (n, n_act) and scales (n_act,), both N."""
    return np.asarray(np.max(np.abs(drive) / scale, axis=-1))


def level(value: Array) -> Array:
    """τ̄ = τ₁ (1 + rtol) + atol: the largest scaled drive stage 2 accepts, shape (n,)."""
    return np.asarray(value * (1.0 + OPTIMUM_RTOL) + OPTIMUM_ATOL)


def near_optimal(fam: Family, lam: Array, scale: Array) -> Family:
    """``fam`` with its drive bounds tightened to ±τ̄ s_k, τ̄ from stage 1's points.

    Parameters
    ----------
    fam : Family
        The feasible sets, n samples.
    lam : ndarray, shape (n, d)
        Stage 1's points, N.
    scale : ndarray, shape (n_act,)
        Scales s_k, N.

    Returns
    -------
    Family
        The same samples with lower = max(lb, −τ̄ s), upper = min(ub, τ̄ s), N.
    """
    cap = level(objective(fam.drive(lam), scale))[:, None] * scale
    return replace(fam, lower=np.maximum(fam.lower, -cap), upper=np.minimum(fam.upper, cap))


def least_norm(fam: Family) -> tuple[Array, NDArray[np.bool_]]:
    """The point of least ‖λ‖ in each sample's feasible set, batched, any d.

    Returns
    -------
    lam : ndarray, shape (n, d)
        The points, N (meaningless where not ``found``).
    found : ndarray of bool, shape (n,)
        Where the point was found and meets every bound of ``fam`` to 1e-9 of
        its force scale (the acceptance of :mod:`allocation.conic`).
    """
    n, d = fam.n, fam.dim
    if d == 2:
        lam, found = project(fam, np.zeros((n, 2)))
    else:
        rho = fam.radius[:, None]
        P = np.broadcast_to(np.eye(d), (n, d, d)).copy()
        q = np.zeros((n, d))
        x, answered = conic.shortcut(fam, P, q)
        todo = np.flatnonzero(~answered)
        if todo.size:
            sub = fam.take(todo)
            H, h = sub.half_planes()
            batch = conic.ConeBatch(P[todo], q[todo], H, h / rho[todo], np.zeros(d), d)
            x[todo] = conic.solve(batch)[0]
        lam, found = x * rho, np.ones(n, dtype=bool)
    scale = fam.tolerance / FEASIBILITY_RTOL
    with np.errstate(invalid="ignore"):
        worst = np.min(fam.margins(lam), axis=1)
    return lam, np.asarray(found & (worst >= -conic.ACCEPT_RTOL * scale))


def least_internal(fam: Family, alloc: Allocation, scale: Array) -> Allocation:
    """Stage 2 on stage 1's allocation: at each ``OK`` sample, the least internal force within τ̄.

    Parameters
    ----------
    fam : Family
        The problem's family with its bounds, all n samples.
    alloc : Allocation
        Stage 1's answer (forces (n, m) N, statuses); samples not ``OK`` are kept.
    scale : ndarray, shape (n_act,)
        Scales s_k, N.

    Returns
    -------
    Allocation
        The same statuses and message; forces with ‖f_int‖₂ no larger than
        stage 1's and largest scaled drive at most τ̄ (:func:`level`).
    """
    idx = np.flatnonzero(alloc.status == SampleStatus.OK)
    if idx.size == 0 or fam.dim == 0:
        return alloc
    sub = fam.take(idx)
    lam1 = sub.coordinates(alloc.f[idx])
    lam2, found = least_norm(near_optimal(sub, lam1, scale))
    with np.errstate(invalid="ignore"):
        found &= np.linalg.norm(lam2, axis=1) <= np.linalg.norm(lam1, axis=1) + sub.tolerance
    if not found.all():
        log.debug("minmax: stage 2 kept stage 1's point at %d samples", int((~found).sum()))
    f = np.array(alloc.f, dtype=float)
    f[idx[found]] = sub.take(found).forces(lam2[found])
    return Allocation(f, alloc.status, alloc.message)


__all__ = ["OPTIMUM_ATOL", "OPTIMUM_RTOL", "least_internal", "least_norm", "level", "near_optimal"]
