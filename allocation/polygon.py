"""``polygon`` — exact planar geometry of the feasible joint forces, batched over samples.

With f = f_mp + N λ (:mod:`allocation.nullspace`) the forces that hold the
platform within the bounds are the λ of a convex polygon (10 half-planes for
5 actuators, lb ≤ A λ + b ≤ ub) cut by the disc ‖λ‖ ≤ r. Each rule picks a
point of that set by enumerating the few candidate points where its optimum
can lie, evaluating every candidate exactly and keeping the best feasible one;
the work is numpy over all samples at once (loops run over candidate
combinations and over chunks of samples, never over single samples).

Rules (option ``rule``)
-----------------------
``nearest`` (default)
    The Euclidean projection of λ_ref = Nᵀ (f_ref − f_mp): the feasible f
    nearest f_ref, which is ``qp`` with W = I. Unique.
``minmax``
    Minimise the largest scaled drive max_k max(drive_k / s⁺_k, −drive_k / s⁻_k) (as
    ``minmax``). The minimiser is often not
    unique on this machine (see :mod:`allocation.minmax`); the one returned is
    the point nearest λ_ref among those whose objective is within the
    feasibility tolerance of the optimum (stage 2: a projection onto the
    optimal level set). Compare objective values, not points, with ``minmax``.
``center``
    The point of largest margin δ to every bound in N (ub − drive ≥ δ,
    drive − lb ≥ δ, r − ‖λ‖ ≥ δ), the nearest λ_ref among such points.

Where the set is empty the sample is ``INFEASIBLE`` and f there is, for
every rule, the point of least drive excess with the internal-force bound
held, nearest λ_ref (:mod:`allocation.least_violation`).

Bound lines that cannot cut the disc at any sample, and signed pieces that
cannot be the largest anywhere in the disc, are left out of the candidates
(the feasibility test and the objective still use every bound and actuator).

Speed (``benchmarks/qp_layout.py``, 1e5 samples, one core, seconds and
samples/s): on the paper case with the default bounds nearest 0.34 (3.0e5),
center 0.45 (2.2e5), minmax 1.07 (9.4e4); on the tight case (rod 3 at half
section, 2z, 4z ≤ 1900 N, every sample on the disc) nearest 0.45 (2.2e5),
center 0.49 (2.0e5), minmax 1.33 (7.5e4), against 535 samples/s for ``qp``
solved per sample (500 times slower than nearest) and 1.9e4 for ``qp`` in
blocks. The times include the null-space basis and the ``dc`` reference.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation.bounds import DriveScales, bounds_from_options, reference_forces, scales
from allocation.least_violation import held_least_violation, infeasible_message
from allocation.nullspace import Family, family
from allocation.options import PolygonOptions
from allocation.planar import (
    Planar,
    chunks,
    least_violation,
    line_circle,
    meet,
    project,
    vertex_pairs,
)
from allocation.problem import Allocation, AllocationProblem, SampleStatus, status_array

Array = NDArray[np.float64]


def minmax_candidates(
    pl: Planar, scale: DriveScales | Array, pieces: NDArray[np.intp], lines: NDArray[np.intp]
) -> tuple[Array, Array]:
    """Every point where the largest scaled drive can attain its minimum on the set, (C, n).

    With the signed pieces σ (A_k λ + b_k) / s_k: where three pieces are
    equal; where two are equal on a bound line, and on the circle; the
    vertices of the bound lines; a piece's minimum on the circle (tangency);
    the bound lines on the circle. ``pieces`` (k for +, a + k for −) and
    ``lines`` select the ones that can matter; with all of them C = 730 for
    5 actuators.
    """
    s = DriveScales.of(scale)
    sp, sn = s.positive[:, None], s.negative[:, None]  # pieces k: + (s⁺), a + k: − (s⁻)
    P0 = np.concatenate([pl.A0 / sp, -pl.A0 / sn])[pieces]
    P1 = np.concatenate([pl.A1 / sp, -pl.A1 / sn])[pieces]
    q = np.concatenate([pl.b / sp, -pl.b / sn])[pieces]
    L0, L1, c = (x[lines] for x in pl.lines())
    r = pl.r
    p = pieces.size
    i, j, k = np.array(list(combinations(range(p), 3)), dtype=np.intp).reshape(-1, 3).T
    tx, ty = meet(
        P0[i] - P0[j], P1[i] - P1[j], q[j] - q[i], P0[i] - P0[k], P1[i] - P1[k], q[k] - q[i]
    )
    i, j = np.array(list(combinations(range(p), 2)), dtype=np.intp).reshape(-1, 2).T
    B0, B1, bc = P0[i] - P0[j], P1[i] - P1[j], q[j] - q[i]
    nb, nl = B0.shape[0], L0.shape[0]
    bi, li = np.repeat(np.arange(nb), nl), np.tile(np.arange(nl), nb)
    ox, oy = meet(B0[bi], B1[bi], bc[bi], L0[li], L1[li], c[li])
    vi, vj = vertex_pairs(lines, pl.a)
    vx, vy = meet(L0[vi], L1[vi], c[vi], L0[vj], L1[vj], c[vj])
    with np.errstate(divide="ignore", invalid="ignore"):
        tangent = r / np.sqrt(P0 * P0 + P1 * P1)
    bx, by = line_circle(B0, B1, bc, r)
    cx, cy = line_circle(L0, L1, c, r)
    X = np.concatenate([tx, ox, vx, -tangent * P0, bx, cx])
    Y = np.concatenate([ty, oy, vy, -tangent * P1, by, cy])
    return X, Y


def signed_pieces(pl: Planar) -> NDArray[np.intp]:
    """Signed pieces that can be the largest somewhere in the disc (k: +, a + k: −).

    Where drive_k > 0 on the whole disc at every sample, −drive_k / s_k < 0 is
    never the maximum, and likewise for drive_k < 0.
    """
    reach = pl.r * np.sqrt(pl.A0 * pl.A0 + pl.A1 * pl.A1) * (1.0 + 1e-9) + pl.tol
    positive = np.all(pl.b > reach, axis=1)
    negative = np.all(pl.b < -reach, axis=1)
    return np.flatnonzero(np.concatenate([~negative, ~positive]))


def minmax_value(
    fam: Family, scale: DriveScales | Array
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """The exact minimum of the largest scaled drive over the feasible set, batched.

    Parameters
    ----------
    fam : Family
        Feasible sets.
    scale : DriveScales or ndarray, shape (n_act,)
        s⁻_k and s⁺_k (or one s_k for both signs), N.

    Returns
    -------
    lam : ndarray, shape (n, 2)
        A minimiser (not unique in general; zeros where the set is empty).
    value : ndarray, shape (n,)
        The minimum (inf where the set is empty).
    found : ndarray of bool, shape (n,)
        Whether the set is non-empty.
    """
    lam = np.zeros((fam.n, 2))
    value = np.full(fam.n, np.inf)
    if fam.n == 0:
        return lam, value, np.isfinite(value)
    a, s = fam.A.shape[1], DriveScales.of(scale)
    whole = Planar.of(fam, slice(None))
    pieces, lines = signed_pieces(whole), whole.cutting_lines()
    p, nl = pieces.size, lines.size
    pairs = p * (p - 1) // 2
    per = pairs * max(p - 2, 0) // 3 + pairs * (nl + 2) + nl * nl + p + 2 * nl
    for sl in chunks(fam.n, per):
        pl = Planar.of(fam, sl)
        X, Y = minmax_candidates(pl, s, pieces, lines)
        with np.errstate(invalid="ignore"):
            obj = np.zeros_like(X)
            for k in range(a):
                drive = pl.A0[k] * X + pl.A1[k] * Y + pl.b[k]
                np.maximum(obj, drive / s.positive[k], out=obj)
                np.maximum(obj, -drive / s.negative[k], out=obj)
        obj = np.where(pl.feasible(X, Y) & np.isfinite(obj), obj, np.inf)
        best = np.argmin(obj, axis=0)
        cols = np.arange(best.size)
        value[sl] = obj[best, cols]
        hit = np.isfinite(value[sl])
        lam[sl, 0] = np.where(hit, X[best, cols], 0.0)
        lam[sl, 1] = np.where(hit, Y[best, cols], 0.0)
    return lam, value, np.isfinite(value)


def minmax_point(
    fam: Family, lam_ref: Array, scale: DriveScales | Array
) -> tuple[Array, NDArray[np.bool_]]:
    """The minimiser of the largest scaled drive nearest λ_ref, batched.

    Stage 1 is :func:`minmax_value`; stage 2 projects λ_ref on the level set
    {λ : −value · s⁻_k ≤ drive_k ≤ value · s⁺_k} within the bounds.

    Returns
    -------
    lam : ndarray, shape (n, 2)
        The point (λ_ref where the set is empty).
    found : ndarray of bool, shape (n,)
        Whether the set is non-empty.
    """
    lam1, value, found = minmax_value(fam, scale)
    level, s = np.where(found, value, 0.0)[:, None], DriveScales.of(scale)
    moved = replace(
        fam,
        lower=np.maximum(fam.lower, -level * s.negative),
        upper=np.minimum(fam.upper, level * s.positive),
    )
    lam2, found2 = project(moved, lam_ref)
    lam = np.where(found2[:, None], lam2, lam1)
    return np.where(found[:, None], lam, lam_ref), found


def allocate(
    problem: AllocationProblem, options: PolygonOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces chosen in the planar feasible set by the rule of ``options``."""
    opts = PolygonOptions.coerce(options)
    bounds = bounds_from_options(problem, opts)
    how = opts.rule
    f_ref = reference_forces(problem, opts.f_ref)
    fam = family(problem, bounds, "polygon", dimension=2)
    lam_ref = fam.coordinates(f_ref)
    if how == "nearest":
        lam, feasible = project(fam, lam_ref)
    elif how == "minmax":
        lam, feasible = minmax_point(fam, lam_ref, scales(problem, opts, bounds))
    else:
        lam, delta = least_violation(fam, lam_ref)
        feasible = delta >= -fam.tolerance
    status = status_array(problem.n)
    message = ""
    if not feasible.all():
        bad = ~feasible
        lam[bad] = held_least_violation(fam.take(bad), lam_ref[bad])[0]
        status[bad] = SampleStatus.INFEASIBLE
        message = infeasible_message(problem, fam, bad, lam)
    return Allocation(fam.forces(lam), status, message)
