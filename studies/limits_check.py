"""The limits check: every sample's drives and internal force against the case's ``[limits]``.

One place for every command and study: whatever the allocation (the fixed
ones, ``dc``, ``mp``, ``wpinv``, ``dc-full``, included), a sample allocated
``ok`` whose drive or ‖f_int‖₂ leaves its bound is marked
``exceeds-limits`` (:attr:`SampleStatus.EXCEEDS_LIMITS`); an ``infeasible``
or ``solver-failed`` sample keeps its status.

Round-off is not a violation: a value counts as beyond a bound only by more
than :func:`tolerance` of its scale (``REL_TOL`` × m, at least ``ABS_TOL`` N;
m a drive's larger bound magnitude max(|lower|, |upper|), :func:`bound_scale`,
and the internal force's bound), so a bound equal to the peak drive, or
4.55e-13 N over it, is not flagged. A
plan is checked with its ``[plan] violation_tol`` as the relative tolerance
when that is larger (:func:`plan_tolerance`): the excess its re-check accepts.

A value that is not a finite number (NaN, ±inf) is never within a bound: its
excess is inf, and an ``ok`` sample with one is marked ``exceeds-limits``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocation.problem import SampleStatus
from dynamics.limits import Limits
from dynamics.newton_euler import InverseDynamicsResult
from studies.wording import count, samples_exceed_limits

#: Relative tolerance on a bound (of its magnitude) and its floor, N.
REL_TOL = 1e-9
ABS_TOL = 1e-9


def tolerance(bound: NDArray[np.float64] | float, rel_tol: float = REL_TOL) -> NDArray[np.float64]:
    """How far past ``bound`` (N) a value may lie: max(rel_tol |b|, ABS_TOL), N.

    ``rel_tol`` is :data:`REL_TOL` (round-off) for an inverse dynamics; a plan
    passes its own ``[plan] violation_tol`` (the relative excess its re-check
    accepts) when larger, so that its statuses and its exit code agree.
    """
    return np.maximum(rel_tol * np.abs(np.asarray(bound, dtype=float)), ABS_TOL)


def bound_scale(lower: ArrayLike, upper: ArrayLike) -> NDArray[np.float64]:
    """The magnitude a pair of bounds is measured against: max(|lower|, |upper|), N.

    The planner's re-check (:func:`planner.recheck.recheck`) takes a drive's
    relative excess over this larger magnitude, so a bound near 0 (``[-4000,
    0]``) is not held to 0 N; the limits check takes its tolerance over it
    too, so that both say *beyond* of the same drives. An infinite bound (none)
    counts as 0.
    """
    a, b = np.abs(np.asarray(lower, dtype=float)), np.abs(np.asarray(upper, dtype=float))
    return np.maximum(np.where(np.isfinite(a), a, 0.0), np.where(np.isfinite(b), b, 0.0))


def plan_tolerance(violation_tol: float) -> float:
    """The relative tolerance of a plan's limits check: max(REL_TOL, ``violation_tol``)."""
    return max(REL_TOL, float(violation_tol))


def drive_excess(
    drive: NDArray[np.float64], limits: Limits, rel_tol: float = REL_TOL
) -> NDArray[np.float64]:
    """By how much each drive lies beyond its bounds, shape (n, n_act), N (0 within).

    Within the :func:`tolerance` of the drive's :func:`bound_scale` (its
    larger bound magnitude) counts as 0; a drive that is not finite (NaN,
    ±inf) is beyond by inf.
    """
    drive = np.asarray(drive, dtype=float)
    lo, hi = limits.drive[:, 0], limits.drive[:, 1]
    allowed = tolerance(bound_scale(lo, hi), rel_tol)
    with np.errstate(invalid="ignore"):
        # lo <= hi: at most one side is beyond, so the larger of the two is its excess;
        # a NaN drive (or ±inf against the bound of its own sign) gives NaN here
        beyond = np.maximum(drive - hi, lo - drive)
        excess = np.where(beyond > allowed, beyond, 0.0)
    excess[~np.isfinite(drive)] = np.inf
    return excess


def internal_force_excess(
    internal_force: NDArray[np.float64], limits: Limits, rel_tol: float = REL_TOL
) -> NDArray[np.float64]:
    """By how much ‖f_int‖₂ lies beyond its bound, shape (n,), N.

    0 within the :func:`tolerance`; inf where ‖f_int‖₂ is not finite.
    """
    internal_force = np.asarray(internal_force, dtype=float)
    b = limits.internal_force
    with np.errstate(invalid="ignore"):
        ex = internal_force - b
        beyond = np.where(ex > tolerance(b, rel_tol), ex, 0.0)
    return np.asarray(np.where(np.isfinite(internal_force), beyond, np.inf), dtype=float)


def exceeding(
    result: InverseDynamicsResult, limits: Limits, rel_tol: float = REL_TOL
) -> NDArray[np.bool_]:
    """Samples whose drives or internal force leave ``limits``, shape (n,)."""
    return np.asarray(
        (drive_excess(result.drive, limits, rel_tol) > 0).any(axis=1)
        | (internal_force_excess(result.internal_force, limits, rel_tol) > 0)
    )


def mark_limits(
    result: InverseDynamicsResult, limits: Limits, rel_tol: float = REL_TOL
) -> InverseDynamicsResult:
    """``result`` with its ``ok`` samples beyond ``limits`` marked ``exceeds-limits``.

    ``infeasible`` and ``solver-failed`` samples keep their status.
    """
    beyond = exceeding(result, limits, rel_tol)
    if not beyond.any():  # no status compared: the common case costs no pass over them
        return result
    beyond &= result.status == SampleStatus.OK
    if not beyond.any():
        return result
    status = result.status.copy()
    for k in np.flatnonzero(beyond):
        status[k] = SampleStatus.EXCEEDS_LIMITS
    note = samples_exceed_limits(int(beyond.sum()))
    return replace(
        result, status=status, message="; ".join(m for m in (result.message, note) if m)
    )


def limits_summary(
    result: InverseDynamicsResult, limits: Limits, rel_tol: float = REL_TOL
) -> dict[str, Any]:
    """The ``exceeds_limits`` entry of a summary, JSON-ready (N and s).

    ``count`` samples beyond the limits, ``drive`` the worst excess per
    actuator, ``internal_force`` the worst excess of ‖f_int‖₂ (0 within),
    ``first_time`` the first such sample's time (None if none), the bounds
    and the tolerance used.
    """
    dex = drive_excess(result.drive, limits, rel_tol)
    fex = internal_force_excess(result.internal_force, limits, rel_tol)
    bad = np.flatnonzero((dex > 0).any(axis=1) | (fex > 0))
    names = result.problem.actuator_names
    return {
        "count": int(bad.size),
        "drive": {n: float(v) for n, v in zip(names, dex.max(axis=0), strict=True)},
        "internal_force": float(fex.max()) if fex.size else 0.0,
        "first_time": float(result.t[bad[0]]) if bad.size else None,
        "drive_bounds": {
            n: [float(lo), float(hi)] for n, (lo, hi) in zip(names, limits.drive, strict=True)
        },
        "internal_force_bound": float(limits.internal_force),
        "tolerance": f"max({rel_tol:g} x |bound|, {ABS_TOL:g} N)",
    }


def log_limits_summary(
    comparison: Any, limits: Limits, rel_tol: float = REL_TOL
) -> dict[str, Any]:
    """Where a measured log's denoised drives leave the drive bounds, JSON-ready (N and s).

    Parameters
    ----------
    comparison : MeasuredComparison
        The log against the model (:func:`verification.align.compare_measured`):
        its ``t`` (n,), s, on the model's clock, and ``denoised`` (n, k), N, in
        the order of ``limits.drive``.
    limits : Limits
        The case's limits.
    rel_tol : float, optional
        The tolerance of the limits check (:func:`tolerance`).

    Returns
    -------
    dict
        ``count`` samples beyond a bound, ``first_t_s`` (None if none),
        ``drive`` the largest excess per actuator, N, and ``worst``: the
        ``actuator``, ``value_N``, ``side`` (``lower``/``upper``),
        ``bound_N``, ``excess_N`` and ``t_s`` of the largest (None if none).
    """
    drive = np.asarray(comparison.denoised, dtype=float)
    dex = drive_excess(drive, limits, rel_tol)
    beyond = np.flatnonzero((dex > 0).any(axis=1))
    names = tuple(comparison.actuators)
    worst = None
    if beyond.size:
        i, a = np.unravel_index(int(np.argmax(dex)), dex.shape)
        upper = drive[i, a] > limits.drive[a, 1]
        worst = {
            "actuator": names[a],
            "value_N": float(drive[i, a]),
            "side": "upper" if upper else "lower",
            "bound_N": float(limits.drive[a, 1 if upper else 0]),
            "excess_N": float(dex[i, a]),
            "t_s": float(comparison.t[i]),
        }
    return {
        "count": int(beyond.size),
        "first_t_s": float(comparison.t[beyond[0]]) if beyond.size else None,
        "drive": {n: float(v) for n, v in zip(names, dex.max(axis=0, initial=0.0), strict=True)},
        "worst": worst,
    }


def format_limits(entry: dict[str, Any]) -> str:
    """One terminal line on an ``exceeds_limits`` entry ('' when every sample is within)."""
    if not entry["count"]:
        return ""
    return (
        f"exceeds limits: {count(entry['count'], 'sample')} "
        f"(first at t = {entry['first_time']:.6g} s); {worst_excess(entry)}"
    )


def worst_excess(entry: dict[str, Any]) -> str:
    """``worst excess 2z +33.9 N, f_int +2 N`` of an ``exceeds_limits`` entry ('' within)."""
    worst = [f"{n} +{v:.6g} N" for n, v in entry["drive"].items() if v > 0]
    if entry["internal_force"] > 0:
        worst.append(f"f_int +{entry['internal_force']:.6g} N")
    return f"worst excess {', '.join(worst)}" if worst else ""
