"""``minmax``'s second stage: the least internal force among the near-optimal forces.

With a redundancy, the least largest scaled drive (max_k max(drive_k / s⁺_k, −drive_k /
s⁻_k), :class:`allocation.bounds.DriveScales`) rarely has one minimiser. Where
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

    {λ : max(lb_k, −τ̄ s⁻_k) ≤ (A λ + b)_k ≤ min(ub_k, τ̄ s⁺_k)}.

Its minimiser is unique, and no farther from 0 than stage 1's point, which
lies in the set, so ‖λ‖ ≤ r holds without being imposed and the internal
force never grows. Where ``mp`` itself is within τ̄ the answer is ``mp``.
The projection is exact for d = 2 (:func:`allocation.planar.project`) and
otherwise by an active set (:func:`active_rows`, from λ = 0), then
Clarabel for the samples it does not answer. A sample whose stage-2 answer
misses a bound, is not found, or is farther from 0 than stage 1's keeps
stage 1's point.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from allocation import conic
from allocation.bounds import DriveScales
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
#: :func:`active_rows` leaves to the solver an active set whose Gram matrix has a
#: determinant below this fraction of the product of its diagonal (rows nearly
#: dependent; as :data:`allocation.conic.TWO_ROWS_MIN`).
DET_MIN = 1e-10
#: :func:`active_rows` leaves to the solver a sample not answered in this many
#: steps per dimension of λ.
ACTIVE_STEPS = 3


def objective(drive: Array, scale: DriveScales | Array) -> Array:
    """The largest scaled drive, shape (n,), from drives (n, n_act), N.

    max_k max(drive_k / s⁺_k, −drive_k / s⁻_k) (:class:`allocation.bounds.DriveScales`);
    max_k |drive_k| / s_k for one scale per actuator (n_act,), N.
    """
    return np.asarray(np.max(DriveScales.of(scale).scaled(drive), axis=-1))


def level(value: Array, rtol: float | None = None) -> Array:
    """τ̄ = τ₁ (1 + rtol) + atol: the largest scaled drive stage 2 accepts, shape (n,).

    ``rtol`` defaults to :data:`OPTIMUM_RTOL` (the ``optimum_rtol`` option).
    """
    r = OPTIMUM_RTOL if rtol is None else rtol
    return np.asarray(value * (1.0 + r) + OPTIMUM_ATOL)


def near_optimal(
    fam: Family, lam: Array, scale: DriveScales | Array, rtol: float | None = None
) -> Family:
    """``fam`` with its drive bounds tightened to [−τ̄ s⁻_k, τ̄ s⁺_k], τ̄ from stage 1's points.

    Parameters
    ----------
    fam : Family
        The feasible sets, n samples.
    lam : ndarray, shape (n, d)
        Stage 1's points, N.
    scale : DriveScales or ndarray, shape (n_act,)
        Scales s⁻_k and s⁺_k (or one s_k for both signs), N.

    Returns
    -------
    Family
        The same samples with lower = max(lb, −τ̄ s⁻), upper = min(ub, τ̄ s⁺), N.
    """
    s = DriveScales.of(scale)
    cap = level(objective(fam.drive(lam), s), rtol)[:, None]
    return replace(
        fam,
        lower=np.maximum(fam.lower, -cap * s.negative),
        upper=np.minimum(fam.upper, cap * s.positive),
    )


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
        lam, answered = active_rows(fam)
        scale = fam.tolerance / FEASIBILITY_RTOL
        with np.errstate(invalid="ignore"):  # an answer acceptance would refuse goes on too
            answered &= np.min(fam.margins(lam), axis=1) >= -conic.ACCEPT_RTOL * scale
        todo = np.flatnonzero(~answered)
        if todo.size:
            sub = fam.take(todo)
            rho = sub.radius[:, None]
            H, h = sub.half_planes()
            eye = np.broadcast_to(np.eye(d), (todo.size, d, d)).copy()
            batch = conic.ConeBatch(eye, np.zeros((todo.size, d)), H, h / rho, np.zeros(d), d)
            lam[todo] = conic.solve(batch)[0] * rho
        found = np.ones(n, dtype=bool)
    scale = fam.tolerance / FEASIBILITY_RTOL
    with np.errstate(invalid="ignore"):
        worst = np.min(fam.margins(lam), axis=1)
    return lam, np.asarray(found & (worst >= -conic.ACCEPT_RTOL * scale))


def active_rows(fam: Family) -> tuple[Array, NDArray[np.bool_]]:
    """Least ‖λ‖ over the drive bounds of ``fam`` by an active set, where that is exact.

    A primal active-set iteration, batched: from λ = 0 and no row, drop the
    row of the most negative multiplier if there is one, else add the row the
    point violates most (by its distance), and put λ at the least-norm point
    of the rows taken as equalities, λ = H_Sᵀ ν with (H_S H_Sᵀ) ν = h_S and
    multipliers −ν. A point that meets every bound (to ``fam.tolerance``)
    with every multiplier ≥ −``fam.tolerance`` satisfies the optimality
    conditions of this convex programme, so it is the answer. A sample whose
    set would exceed d rows or repeat a row, whose Gram matrix is nearly
    singular (:data:`DET_MIN`), or that is not answered in
    :data:`ACTIVE_STEPS` · d steps is left to the solver. Each step is one
    d × d solve per sample (the set's rows in d slots, empty ones padded with
    the identity). The ball is not imposed: see the module docstring.

    Returns
    -------
    lam : ndarray, shape (n, d)
        The answers, N (meaningless where not ``answered``).
    answered : ndarray of bool, shape (n,)
        Where the active set gave the optimum.
    """
    H, h = fam.half_planes()
    n, _, d = H.shape
    tol = fam.tolerance
    norms = np.linalg.norm(H, axis=2).clip(1e-300)
    lam = np.zeros((n, d))
    nu = np.zeros((n, d))  # per slot; a slot holds a row index, or −1 when empty
    slots = np.full((n, d), -1, dtype=np.intp)
    answered = np.zeros(n, dtype=bool)
    live = np.arange(n)
    for _ in range(ACTIVE_STEPS * d + 1):
        each = np.arange(live.size)
        over = np.einsum("ncd,nd->nc", H[live], lam[live]) - h[live]
        worst = np.argmax(over / norms[live], axis=1)
        violated = over[each, worst] > tol[live]
        drop = np.max(nu[live], axis=1) > tol[live]  # a multiplier −ν below −tol
        answered[live[~violated & ~drop]] = True
        add = violated & ~drop
        free = slots[live] < 0
        give_up = add & (np.any(slots[live] == worst[:, None], axis=1) | ~free.any(axis=1))
        add &= ~give_up
        slots[live[drop], np.argmax(nu[live[drop]], axis=1)] = -1
        slots[live[add], np.argmax(free[add], axis=1)] = worst[add]
        live = live[(violated | drop) & ~give_up]
        if live.size == 0:
            break
        taken = slots[live] >= 0
        HS = np.where(taken[..., None], H[live[:, None], slots[live].clip(0)], 0.0)
        M = HS @ np.swapaxes(HS, 1, 2) + np.eye(d) * ~taken[:, None, :]
        ok = np.linalg.det(M) > DET_MIN * np.prod(np.diagonal(M, axis1=1, axis2=2), axis=1)
        live, taken, HS, M = live[ok], taken[ok], HS[ok], M[ok]
        rhs = np.where(taken, h[live[:, None], slots[live].clip(0)], 0.0)
        nu[live] = np.linalg.solve(M, rhs[..., None])[..., 0]
        lam[live] = np.einsum("nkd,nk->nd", HS, nu[live])
    return lam, answered


def least_internal(
    fam: Family, alloc: Allocation, scale: DriveScales | Array, rtol: float | None = None
) -> Allocation:
    """Stage 2 on stage 1's allocation: at each ``OK`` sample, the least internal force within τ̄.

    Parameters
    ----------
    fam : Family
        The problem's family with its bounds, all n samples.
    alloc : Allocation
        Stage 1's answer (forces (n, m) N, statuses); samples not ``OK`` are kept.
    scale : DriveScales or ndarray, shape (n_act,)
        Scales s⁻_k and s⁺_k (or one s_k for both signs), N.
    rtol : float, optional
        Relative tolerance on the optimum (``optimum_rtol``); default
        :data:`OPTIMUM_RTOL`.

    Returns
    -------
    Allocation
        The same statuses and message (with a note where stage 1's point is
        kept); forces with ‖f_int‖₂ no larger than stage 1's and largest scaled
        drive at most τ̄ (:func:`level`).
    """
    idx = np.flatnonzero(alloc.status == SampleStatus.OK)
    if idx.size == 0 or fam.dim == 0:
        return alloc
    sub = fam.take(idx)
    lam1 = sub.coordinates(alloc.f[idx])
    lam2, found = least_norm(near_optimal(sub, lam1, scale, rtol))
    with np.errstate(invalid="ignore"):
        found &= np.linalg.norm(lam2, axis=1) <= np.linalg.norm(lam1, axis=1) + sub.tolerance
    message = alloc.message
    if not found.all():
        kept = int((~found).sum())
        log.warning("minmax: the tie-break kept stage 1's point at %d samples", kept)
        note = (
            f"minmax: at {kept} samples the least internal force within the optimum's "
            "tolerance was not found; the optimum's own point is kept there"
        )
        message = f"{message}; {note}" if message else note
    f = np.array(alloc.f, dtype=float)
    f[idx[found]] = sub.take(found).forces(lam2[found])
    return Allocation(f, alloc.status, message)


__all__ = ["OPTIMUM_ATOL", "OPTIMUM_RTOL", "least_internal", "least_norm", "level", "near_optimal"]
