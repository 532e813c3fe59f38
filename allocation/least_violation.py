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

At a redundancy of 2 both stages are exact planar kernels (candidate points,
as :func:`allocation.planar.max_margin`, and :func:`allocation.planar.project`);
at any other, small cone programmes (:mod:`allocation.cone_batch`) in the
scaled coordinates x = λ / r of :mod:`allocation.nullspace`. Where stage 1
fails λ = 0 (``mp``'s point) is its answer; where stage 2 fails, λ = 0 if it
meets stage 2's floor, else stage 1's point. "Nearest" is the Euclidean
distance in λ = the internal-force coordinates (``qp``'s weights W do not
enter).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from allocation.cone_batch import ConeBatch, solve
from allocation.nullspace import FEASIBILITY_RTOL, Family
from allocation.problem import AllocationProblem

__all__ = [
    "EXCESS_RTOL", "StageOneScreen", "held_least_violation", "held_margin", "infeasible_message",
    "internal_force_to_hold", "no_feasible_point",
]

Array = NDArray[np.float64]

#: Stage 2 may give up this fraction of the sample's largest bound magnitude (drive
#: bounds and r) of the least drive excess to come nearer λ_ref (as ``minmax``'s
#: ``optimum_rtol``).
EXCESS_RTOL = 1e-3


def held_least_violation(
    fam: Family,
    lam_ref: Array,
    force_cones: bool = False,
    stage_one: tuple[Array, Array] | None = None,
) -> tuple[Array, Array]:
    """The least drive excess with ‖f_int‖₂ ≤ r, nearest λ_ref (the module docstring).

    Parameters
    ----------
    fam : Family
        The samples' solution families with their bounds (n samples, dimension d).
    lam_ref : ndarray, shape (n, d)
        Reference coordinates, N (the method's f_ref on the family).
    force_cones : bool, optional
        Solve d = 2 by the cone programmes too, not by the exact planar
        kernels (:func:`held_margin_planar` and
        :func:`allocation.planar.project`): the tests' second path.
    stage_one : tuple of ndarray, shapes (n, d) and (n,), optional
        Stage 1's point and margin where already known (NaN where not), as a
        :class:`StageOneScreen` keeps them: stage 1 is solved only where not.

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
    planar = d == 2 and not force_cones
    if planar:
        lam1, delta = held_margin_planar(fam)
    else:
        lam1, delta = _stage_one(fam, stage_one)
    # stage 2: nearest λ_ref with every drive margin ≥ the floor, within the ball
    tol = fam.tolerance
    scale = tol / FEASIBILITY_RTOL
    floor = np.maximum(np.minimum(delta, 0.0) - EXCESS_RTOL * scale,
                       _drive_margin(fam, np.zeros_like(lam1)))
    floor = np.minimum(floor, delta)  # stage 1's point meets it
    ref = np.where(np.isfinite(lam_ref), lam_ref, 0.0)
    if planar:  # the exact projection on the half-planes moved by the floor and the disc
        from allocation.planar import project

        moved = replace(fam, lower=fam.lower + floor[:, None], upper=fam.upper - floor[:, None])
        lam2, found = project(moved, ref)
        lam2 = np.where(found[:, None], lam2, np.nan)
    else:
        rho = fam.radius[:, None]
        H, h = fam.half_planes()
        relaxed = (h - (floor - tol)[:, None]) / rho
        P = np.broadcast_to(np.eye(d), (n, d, d)).copy()
        z2, _ = solve(ConeBatch(P, -ref / rho, H, relaxed, np.zeros(d), d))
        lam2 = z2 * rho
    ok = np.all(np.isfinite(lam2), axis=1)
    ok[ok] &= _drive_margin(fam.take(ok), lam2[ok]) >= floor[ok] - 2 * tol[ok]
    # where stage 2 fails: λ = 0 (mp) if it meets the floor, else stage 1's point
    zero_ok = _drive_margin(fam, np.zeros_like(lam1)) >= floor - 2 * tol
    fallback = np.where(zero_ok[:, None], 0.0, lam1)
    lam = np.where(ok[:, None], lam2, fallback)
    return lam, np.maximum(-_drive_margin(fam, lam), 0.0)


def held_margin(fam: Family) -> tuple[Array, Array, NDArray[np.bool_]]:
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
    solved : ndarray of bool, shape (n,)
        Where Clarabel solved the programme (elsewhere ``lam`` is 0).
    """
    n, d = fam.n, fam.dim
    rho = fam.radius[:, None]
    H, h = fam.half_planes()
    # maximise δ/r subject to H x + δ/r ≤ h/r, ‖x‖ ≤ 1 (x = λ / r)
    G = np.concatenate([H, np.ones((n, H.shape[1], 1))], axis=2)
    q = np.zeros((n, d + 1))
    q[:, d] = -1.0
    z, status = solve(ConeBatch(np.zeros((n, d + 1, d + 1)), q, G, h / rho, np.zeros(d + 1), d))
    lam = _better_than_mp(fam, np.where(np.isfinite(z[:, :d]), z[:, :d], 0.0) * rho)
    solved = np.array([st in ("Solved", "AlmostSolved") for st in status], dtype=bool)
    return lam, _drive_margin(fam, lam), solved


def held_margin_planar(fam: Family) -> tuple[Array, Array]:
    """:func:`held_margin` for d = 2, exactly: the largest drive margin over the disc.

    The margin δ(λ) = min_k (h_k − H_k λ) over the 2a half-planes H λ ≤ h is
    concave and piecewise linear, so its maximum over ‖λ‖ ≤ r lies where three
    half-plane margins are equal (a 2 × 2 solve, inside the disc), where two
    are equal on the circle (:func:`allocation.planar.line_circle`), or where
    one is largest on the circle (λ = −r H_k / ‖H_k‖); every candidate is
    evaluated and the best kept, batched over the samples as
    :func:`allocation.planar.max_margin` does (it also weighs the disc's own margin).

    Returns
    -------
    lam : ndarray, shape (n, 2)
        A maximiser, N.
    delta : ndarray, shape (n,)
        Its smallest drive margin, N.
    """
    from itertools import combinations

    from allocation.planar import Planar, chunks, line_circle, meet

    lam = np.zeros((fam.n, 2))
    if fam.n == 0:
        return lam, np.zeros(0)
    whole = Planar.of(fam, slice(None))
    H0a, H1a = np.concatenate([whole.A0, -whole.A0]), np.concatenate([whole.A1, -whole.A1])
    ha = np.concatenate([whole.hi, -whole.lo])
    # a half-plane can be the smallest margin at the maximiser only if its least margin over
    # the disc, h − ‖H‖ r, is at most the least of the largest ones, min (h + ‖H‖ r) ≥ δ*
    reach = np.sqrt(H0a * H0a + H1a * H1a) * whole.r
    top = np.min(ha + reach, axis=0)
    live = np.flatnonzero(np.any(ha - reach <= top + whole.tol, axis=1))
    p = live.size
    per = p * (p - 1) * (p - 2) // 6 + p * (p - 1) + p + 1
    tri = np.array(list(combinations(range(p), 3)), dtype=np.intp).reshape(-1, 3)
    pair = np.array(list(combinations(range(p), 2)), dtype=np.intp).reshape(-1, 2)
    for s in chunks(fam.n, per):
        H0, H1, h = H0a[live][:, s], H1a[live][:, s], ha[live][:, s]
        r = whole.r[s]
        i, j, k = tri.T
        tx, ty = meet(H0[i] - H0[j], H1[i] - H1[j], h[i] - h[j],
                      H0[i] - H0[k], H1[i] - H1[k], h[i] - h[k])
        i, j = pair.T
        cx, cy = line_circle(H0[i] - H0[j], H1[i] - H1[j], h[i] - h[j], r)
        with np.errstate(divide="ignore", invalid="ignore"):
            unit = r / np.sqrt(H0 * H0 + H1 * H1)
        X = np.concatenate([tx, cx, -unit * H0, np.zeros((1, r.size))])
        Y = np.concatenate([ty, cy, -unit * H1, np.zeros((1, r.size))])
        # every half-plane's margin (the pruned ones too), one at a time in place
        value = np.full(X.shape, np.inf)
        with np.errstate(invalid="ignore", over="ignore"):
            for q in range(ha.shape[0]):
                np.minimum(value, ha[q, s] - H0a[q, s] * X - H1a[q, s] * Y, out=value)
            inside = X * X + Y * Y <= (r * (1.0 + 1e-12)) ** 2
        value = np.where(inside & np.isfinite(value), value, -np.inf)
        best = np.argmax(value, axis=0)
        cols = np.arange(best.size)
        lam[s, 0], lam[s, 1] = X[best, cols], Y[best, cols]
    lam = np.where(np.isfinite(lam), lam, 0.0)
    norm = np.linalg.norm(lam, axis=1)
    lam *= np.minimum(1.0, fam.radius / np.where(norm > 0, norm, 1.0))[:, None]  # on the disc
    lam = _better_than_mp(fam, lam)
    return lam, _drive_margin(fam, lam)


def _stage_one(fam: Family, known: tuple[Array, Array] | None) -> tuple[Array, Array]:
    """Stage 1's point and margin: ``known``'s where finite, :func:`held_margin`'s elsewhere."""
    if known is None:
        return held_margin(fam)[:2]
    lam, delta = np.array(known[0], dtype=float), np.array(known[1], dtype=float)
    todo = ~(np.isfinite(delta) & np.all(np.isfinite(lam), axis=1))
    if todo.any():
        lam[todo], delta[todo] = held_margin(fam.take(todo))[:2]
    return lam, delta


class StageOneScreen:
    """The infeasible-sample screen of :func:`allocation.cone_batch.solve` that keeps stage 1.

    Called with a block's sample indices k (the batch's sample j is the
    family's sample ``rows[j]``), it tells which have no feasible point, as
    :func:`no_feasible_point`, and keeps stage 1's point and margin of every
    sample Clarabel solved there: the point then written at an infeasible
    sample (:func:`held_least_violation` with :meth:`stage_one`) does not
    solve stage 1 a second time.

    Parameters
    ----------
    fam : Family
        The samples' families with their bounds (n samples, dimension d).
    rows : ndarray of int, shape (n_batch,), optional
        The family's sample of each of the batch's samples (default all, in order).
    """

    def __init__(self, fam: Family, rows: NDArray[np.intp] | None = None) -> None:
        self.fam = fam
        self.rows = np.arange(fam.n) if rows is None else np.asarray(rows, dtype=np.intp)
        self.lam = np.full((fam.n, fam.dim), np.nan)
        self.delta = np.full(fam.n, np.nan)

    def __call__(self, k: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Which of the batch's samples ``k`` (shape (b,)) have no feasible point, (b,) bool."""
        rows = self.rows[k]
        sub = self.fam.take(rows)
        lam, delta, solved = held_margin(sub)
        self.lam[rows[solved]] = lam[solved]
        self.delta[rows[solved]] = delta[solved]
        return np.asarray((delta < -sub.tolerance) & solved)

    def stage_one(self, samples: NDArray[np.bool_] | NDArray[np.intp]) -> tuple[Array, Array]:
        """Stage 1's point (shape (k, d), N) and margin ((k,), N) of the family's ``samples``.

        NaN where the screen did not solve it.
        """
        return self.lam[samples], self.delta[samples]


def no_feasible_point(fam: Family) -> NDArray[np.bool_]:
    """Which samples have no point within every drive bound and the ball.

    Parameters
    ----------
    fam : Family
        The samples' families with their bounds (n samples).

    Returns
    -------
    ndarray of bool, shape (n,)
        True where stage 1 (:func:`held_margin`) was solved and its largest
        drive margin is below −tolerance; a sample Clarabel did not solve is
        never called infeasible (the caller solves it on its own).
    """
    if fam.n == 0:
        return np.zeros(0, dtype=bool)
    _, delta, solved = held_margin(fam)
    return np.asarray((delta < -fam.tolerance) & solved)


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


def infeasible_message(
    problem: AllocationProblem,
    fam: Family,
    infeasible: NDArray[np.bool_],
    lam: Array,
    samples: NDArray[np.intp] | None = None,
) -> str:
    """Describe the infeasible samples: how many, the first, and the bounds that conflict.

    At the first, it says too whether a larger internal-force bound would let
    every drive bound hold there (and from what ‖f_int‖₂ on), or whether no
    internal force would and a drive bound must be relaxed
    (:func:`internal_force_to_hold`).

    Parameters
    ----------
    problem : AllocationProblem
        For the sample times.
    fam : Family
        The feasible sets, all samples.
    infeasible : ndarray of bool, shape (n,)
        Samples whose set is empty.
    lam : ndarray, shape (n, d)
        The points returned at those samples (:func:`held_least_violation`).
    samples : ndarray of int, optional
        The samples of ``problem`` that ``fam`` holds (:func:`family`'s
        ``samples``), for the sample numbers, times and count; default all.
    """
    idx = np.flatnonzero(infeasible)
    if idx.size == 0:
        return ""
    k = int(idx[0])
    k_all, total = (k, fam.n) if samples is None else (int(samples[k]), problem.n)
    head = (
        f"infeasible at {idx.size} of {total} samples; first at sample {k_all} "
        f"(t = {problem.t[k_all]:.6g} s): "
    )
    one = fam.take(np.array([k]))
    with np.errstate(invalid="ignore", over="ignore"):
        marg = one.margins(lam[k : k + 1])[0]
    if not np.all(np.isfinite(marg)):  # NaN or inf: no bound can be told from another
        load = float(np.max(np.abs(problem.w[k_all])))
        return head + (
            f"the margins of its bounds are not finite numbers ({_count_non_finite(marg)}); "
            f"its platform load (largest |w| = {load:.6g}) is too large for floating-point "
            "arithmetic or not a number: check the case's inputs (masses, loads, geometry)"
        )
    worst = float(np.min(marg))
    conflict = np.flatnonzero(marg <= worst + max(1e-6 * abs(worst), float(one.tolerance[0])))
    disc = 2 * len(fam.actuator_names)
    drives = [fam.constraint_label(k, int(c)) for c in conflict if c != disc]
    if disc in conflict:
        what = (
            fam.constraint_label(k, disc)
            + " excludes every point meeting "
            + (" and ".join(drives) if drives else "the drive bounds")
        )
    elif not drives:
        what = "no bound can be named"
    elif len(drives) == 1:
        what = f"{drives[0]} cannot hold"
    else:
        verb = "both" if len(drives) == 2 else "all"
        what = f"{', '.join(drives[:-1])} and {drives[-1]} cannot {verb} hold"
    if disc not in conflict and fam.dim > 0:  # r = 0: one point, no internal force
        what += f" within {fam.constraint_label(k, disc)}"
    if fam.dim > 0:
        what += _what_would_hold(one)
    return (
        head + f"{what}; the point returned there (the least drive excess, the internal "
        f"force held: allocation.least_violation) misses them by {-worst:.6g} N at that sample"
    )


def _count_non_finite(values: Array) -> str:
    """``"2 NaN, 1 inf"``: how many of ``values`` are NaN and how many ±inf."""
    nan, inf = int(np.isnan(values).sum()), int(np.isinf(values).sum())
    return ", ".join(f"{n} {what}" for n, what in ((nan, "NaN"), (inf, "inf")) if n)


def _what_would_hold(one: Family) -> str:
    """What would let the drive bounds of the one sample of ``one`` hold: a clause."""
    need = float(internal_force_to_hold(one)[0])
    if need == np.inf:
        return " (no internal force lets the drive bounds all hold there: relax a drive bound)"
    if np.isfinite(need) and need > one.radius[0] + one.tolerance[0]:
        return (
            f" (every drive bound holds there from ‖f_int‖₂ = {need:.6g} N on: a larger "
            "internal-force bound would do)"
        )
    return ""  # unknown (the solver failed), or within the bound to the tolerance


def internal_force_to_hold(fam: Family) -> Array:
    """The least ‖f_int‖₂ at which every drive bound holds, shape (n,), N.

    minimise ‖λ‖ subject to H λ ≤ h (:meth:`Family.half_planes`), as the
    cone programme in z = (x, u), x = λ / r: minimise u subject to
    H x ≤ h / r and ‖x‖ ≤ 1 + u, so ‖λ‖ = r (1 + u). The internal-force
    bound does not enter.

    Returns
    -------
    ndarray, shape (n,)
        The least ‖λ‖ = ‖f_int‖₂, N; inf where no λ meets the drive bounds,
        NaN where Clarabel solved neither.
    """
    n, d = fam.n, fam.dim
    rho = fam.radius[:, None]
    H, h = fam.half_planes()
    G = np.concatenate([H, np.zeros((n, H.shape[1], 1))], axis=2)
    q = np.zeros((n, d + 1))
    q[:, d] = 1.0
    t = np.zeros(d + 1)
    t[d] = -1.0
    z, status = solve(ConeBatch(np.zeros((n, d + 1, d + 1)), q, G, h / rho, t, d), block=1)
    out = fam.radius * (1.0 + z[:, d])
    infeasible = np.array([st == "PrimalInfeasible" for st in status], dtype=bool)
    return np.asarray(np.where(infeasible, np.inf, out))
