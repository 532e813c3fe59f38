"""One plan's rows, and what is read off a plan: rest feasibility, friction, binding.

:func:`build_rows` gathers every constraint row of a plan (joint speeds as a
bound on ṡ², joint accelerations, and the drive and internal-force rows of a
fixed allocation or the projected rows of the free one) after refusing a path
the machine cannot even hold still: at ṡ = 0 and s̈ = 0 the rows reduce to the
static load c(s) against the drive bounds (fixed allocations) or to the
projected rows at rest (free), and the first grid point where they fail is
named with the actuator, the bound and s.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.newton_euler import InverseDynamicsResult
from planner.coefficients import PathCoefficients
from planner.constraints import (
    GridLimits,
    Rows,
    acceleration_rows,
    drive_rows,
    inscribed_radius,
    internal_force_rows,
    planar_internal_force,
    polygon_normals,
    velocity_bound,
)
from planner.free import STATIC_TOL, Projection, free_rows, free_rows_any, static_failure
from planner.problem import Stretch
from planner.rest_conflict import rest_conflict_message, single_drive_conflict
from planner.retime import Retimed, segment_accelerations
from posture_align.errors import InfeasibleError

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: A constraint counts as binding on a segment when its relative slack is below this.
BINDING_SLACK = 5e-3


class Stage:
    """Rows of one plan and what toppra made of them.

    Attributes
    ----------
    rows : Rows
        Every row A u + B x ≤ C at the grid points.
    xmax : ndarray, shape (n,)
        Bound on ṡ² from the joint speeds (and the back-off's cap), 1/s².
    vjoint : ndarray of int, shape (n,)
        The joint that sets ``xmax``.
    instance : toppra.algorithm.TOPPRA or None
        The solver instance, once solved.
    return_code : toppra.algorithm.ParameterizationReturnCode or None
        toppra's return code, once solved.
    x : ndarray, shape (n,)
        Planned ṡ² at the grid, 1/s², once solved.
    K : ndarray, shape (n, 2), or None
        toppra's controllable sets of ṡ², once solved; None where the friction
        certificate settled the plan without a solve (computed when read).
    hull_gap : ndarray, shape (n,), or None
        ``free``: relative area gap of the inner hull at each grid point (0 where
        exact, as r = 2's projection); None for a fixed allocation.
    """

    def __init__(self, rows: Rows, xmax: Array, vjoint: NDArray[np.intp]) -> None:
        self.hull_gap: Array | None = None
        self.rows = rows
        self.xmax = xmax
        self.vjoint = vjoint
        self.instance: Any = None
        self.return_code: Any = None
        self.x = np.empty(0)
        self.K: Array | None = np.empty((0, 2))


def _fixed_rest_check(
    coef: PathCoefficients,
    limits: GridLimits,
    sides: int,
    fold: Array | None,
    lam_fold: Array | None,
) -> None:
    """Refuse a fixed allocation that cannot hold the platform still somewhere on the path."""
    c = coef.drive_c if fold is None else coef.drive_c + fold
    lb, ub = limits.drive_lower, limits.drive_upper
    bad = (c > ub) | (c < lb)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        name = coef.actuator_names[k]
        friction = 0.0 if fold is None else float(fold[i, k])
        # with friction the rows' constant term is the load at rest and the friction the
        # motion meets there (the fold): say which, so that a breakaway is not read as weight
        at_rest = abs(friction) <= 1e-9 * max(1.0, abs(float(c[i, k])))
        head, what = (
            (f"cannot hold the platform at s = {coef.s[i]:.6g}", "at rest")
            if at_rest
            else (
                f"cannot move the platform past s = {coef.s[i]:.6g}, even slowly",
                f"there ({float(coef.drive_c[i, k]):.6g} N to hold it at rest, "
                f"{friction:+.6g} N the friction of the motion)",
            )
        )
        raise InfeasibleError(
            f"the {coef.allocation} allocation {head}: "
            f"drive {name} = {c[i, k]:.6g} N {what} is outside [{lb[i, k]:g}, {ub[i, k]:g}] N "
            f"(limits.drive.{name}); first of {int(bad.any(axis=1).sum())} grid points",
            limit=f"limits.drive.{name}",
        )
    if coef.allocation == "mp":
        return
    lc = coef.lam_c if lam_fold is None else coef.lam_c + lam_fold
    plane = planar_internal_force(coef, limits.internal_force, lam_fold)
    worst = (plane[2] @ polygon_normals(sides).T).max(axis=1)
    rho = inscribed_radius(plane[3], sides)
    if np.any(worst > rho):
        i = int(np.flatnonzero(worst > rho)[0])
        norm = float(np.linalg.norm(lc[i]))
        raise InfeasibleError(
            f"the {coef.allocation} allocation cannot hold the platform at s = {coef.s[i]:.6g}: "
            f"the internal force at rest ‖f_int‖ = {norm:.6g} N exceeds the "
            f"bound r = {limits.internal_force[i]:g} N (limits.internal_force; the planner keeps "
            f"f_int in the {sides}-gon inscribed in the disc, {rho[i]:.6g} N from the centre)",
            # beyond the disc itself, a breach whatever the polygon; else the planner's own
            limit="limits.internal_force" if norm > limits.internal_force[i] else None,
        )


#: Largest static drive (N) the cone programmes of a ``free`` plan are given: far above
#: any machine's (kN), far below where their floating-point arithmetic fails (1e300 kg).
REPRESENTABLE_DRIVE = 1e100


def _refuse_unrepresentable(coef: PathCoefficients) -> None:
    """Refuse a ``free`` path whose drives at rest are beyond floating-point arithmetic."""
    big = float(np.max(np.abs(coef.drive_c), initial=0.0))
    if not np.isfinite(big) or big > REPRESENTABLE_DRIVE:
        raise InfeasibleError(
            f"no allocation can hold the platform: its drives at rest reach {big:.6g} N, "
            f"beyond {REPRESENTABLE_DRIVE:g} N, where the free allocation's cone programmes "
            "lose their floating-point arithmetic: check the case's inputs (masses, loads, "
            "geometry)"
        )


def _folded(coef: PathCoefficients, fold: Array | None) -> PathCoefficients:
    """The coefficients with the friction fold in the drives at rest, as the rows hold them."""
    return coef if fold is None else dataclasses.replace(coef, drive_c=coef.drive_c + fold)


def _free_rest_message(
    coef: PathCoefficients, limits: GridLimits, proj: Projection, i: int, k: int
) -> str:
    single = single_drive_conflict(coef, limits, i) if k < 2 * len(coef.actuator_names) else None
    if single is not None:
        return single
    return (
        f"no allocation can hold the platform at s = {coef.s[i]:.6g}: {proj.names[k]} cannot be "
        f"met together (limits.drive, limits.internal_force = {limits.internal_force[i]:g} N)"
    )


def build_rows(
    coef: PathCoefficients,
    limits: GridLimits,
    free: bool,
    sides: int,
    fold: Array | None = None,
    lam_fold: Array | None = None,
) -> Stage:
    """Every row of a plan, after refusing a path the machine cannot even hold still.

    Raises
    ------
    InfeasibleError
        Naming the actuator (or the internal force), the bound and the s where
        no state at rest satisfies the limits.
    """
    xmax, vjoint = velocity_bound(coef, limits)
    parts = [acceleration_rows(coef, limits)]
    gap = None
    if free:
        _refuse_unrepresentable(coef)
    if free and coef.drive_per_lambda.shape[2] != 2:
        rows, hull = free_rows_any(coef, limits, xmax, fold)
        bad = np.flatnonzero(hull.rest_margin <= STATIC_TOL)
        if bad.size:
            raise InfeasibleError(rest_conflict_message(_folded(coef, fold), limits, int(bad[0])))
        log.info(
            "free allocation (r = %d): inner hull area gap at most %.3g of its area",
            coef.drive_per_lambda.shape[2],
            float(hull.gap.max(initial=0.0)),
        )
        parts.append(rows)
        gap = hull.gap
    elif free:
        rows, proj = free_rows(coef, limits, sides, xmax, fold)
        failed = static_failure(proj)
        if failed is not None:
            raise InfeasibleError(_free_rest_message(_folded(coef, fold), limits, proj, *failed))
        parts.append(rows)
        gap = np.zeros(coef.s.size)  # the exact projection
    else:
        _fixed_rest_check(coef, limits, sides, fold, lam_fold)
        parts.append(drive_rows(coef, limits, fold))
        if coef.allocation != "mp":
            parts.append(internal_force_rows(coef, limits, sides, lam_fold))
    stage = Stage(Rows.concat(parts), xmax, vjoint)
    stage.hull_gap = gap
    return stage


# --------------------------------------------------------------------------- friction fold


def friction_fold(
    coef: PathCoefficients, result: InverseDynamicsResult, retimed: Retimed, free: bool
) -> tuple[Array, Array | None]:
    """What the full model adds to the rigid coefficients at the grid points.

    Returns
    -------
    drive_fold : ndarray, shape (n, n_act)
        Full-model drive minus a s̈ + b ṡ² + c, N (of the ``mp`` forces for free).
    lam_fold : ndarray, shape (n, d) or None
        Full-model λ minus the rigid model's (fixed allocations), N.
    """
    from allocation.linear import weighted_pinv_solve

    idx = retimed.grid_index
    u, x = retimed.sdd[idx], retimed.sd[idx] ** 2
    rigid = coef.drive(u, x)
    prob = result.problem
    if free:
        G = prob.G[idx]
        f_mp = weighted_pinv_solve(G, prob.w[idx], np.ones(G.shape[-1]))
        return f_mp @ prob.drive_matrix.T + prob.drive_offset[idx] - rigid, None
    lam = np.einsum("nmd,nm->nd", coef.null_basis, result.f[idx])
    return result.drive[idx] - rigid, lam - coef.lam(u, x)


# --------------------------------------------------------------------------- binding


def segment_slacks(rows: Rows, s: Array, x: Array) -> tuple[Array, Array]:
    """Relative slacks of the rows at each segment's two ends, as toppra holds them.

    Segment i's s̈ is (x_{i+1} − x_i) / (2 Δs_i); its rows are those of grid
    point i at (s̈_i, x_i) and of grid point i + 1 at (s̈_i, x_{i+1}).

    Returns
    -------
    near, far : ndarray, shape (n − 1, R)
        (C − A s̈ − B ṡ²) / scale at each segment's near and far end; < 0 is a violation.
    """
    u = segment_accelerations(s, x)
    near = Rows(
        rows.A[:-1], rows.B[:-1], rows.C[:-1], rows.scale[:-1], rows.label[:-1], rows.names
    )
    far = Rows(rows.A[1:], rows.B[1:], rows.C[1:], rows.scale[1:], rows.label[1:], rows.names)
    return near.slack(u, x[:-1]), far.slack(u, x[1:])


def binding_stretches(
    stage: Stage, s: Array, x: Array, joints: tuple[str, ...]
) -> tuple[Stretch, ...]:
    """The active constraint on each segment, merged into stretches of s.

    A segment's constraints are its rows at both ends (at its own s̈) and the
    speed bounds at both ends; the one with the least relative slack is
    reported when that slack is below :data:`BINDING_SLACK`, else the segment
    is limited by what comes later (toppra's controllable set).
    """
    rows = stage.rows
    both = np.concatenate(segment_slacks(rows, s, x), axis=1)
    labels = np.concatenate([rows.label[:-1], rows.label[1:]], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        v0 = 1.0 - np.sqrt(x[:-1] / stage.xmax[:-1])
        v1 = 1.0 - np.sqrt(x[1:] / stage.xmax[1:])
    k = np.argmin(both, axis=1)
    row_slack = both[np.arange(k.size), k]
    names = []
    for i in range(k.size):
        best, name = row_slack[i], rows.names[labels[i, k[i]]]
        for v, j in ((v0[i], stage.vjoint[i]), (v1[i], stage.vjoint[i + 1])):
            if v < best:
                best, name = v, f"velocity {joints[j]}"
        names.append(name if best < BINDING_SLACK else "braking for a later limit")
    out: list[Stretch] = []
    start = 0
    for i in range(1, len(names) + 1):
        if i == len(names) or names[i] != names[start]:
            out.append(Stretch(float(s[start]), float(s[i]), names[start]))
            start = i
    return tuple(out)


__all__ = [
    "BINDING_SLACK",
    "Stage",
    "binding_stretches",
    "build_rows",
    "friction_fold",
    "segment_slacks",
]
