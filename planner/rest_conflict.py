"""Which drive bounds keep a `free` plan from holding the platform at rest.

At rest at a grid point the drives of any allocation are ``c + D λ``: ``c``
(n_act,) N the drives of the least-norm allocation, ``D`` (n_act, r) the
drive per unit of internal force in an orthonormal basis, so that
‖λ‖ = ‖f_int‖ ≤ r_int (:class:`planner.coefficients.PathCoefficients`). When
no λ meets every drive's bounds the planner refuses the path; these helpers
name what to relax:

- one drive whose whole reach ``c_a ± r_int ‖D_a‖`` misses a bound
  (:func:`single_drive_conflict`), for any redundancy;
- otherwise a minimal set of drives whose bounds cannot hold together
  (:func:`conflicting_drives`): a deletion filter over second-order-cone
  programmes (Clarabel) of the largest margin to every bound of the set.
  Dropping any one drive of the set makes the rest feasible; when the drives
  left out still conflict, a second set is named, and so on.

Only the failure path runs them (a few small cone programmes).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from planner.coefficients import PathCoefficients
from planner.constraints import GridLimits

__all__ = ["conflicting_drives", "rest_conflict_message", "single_drive_conflict"]

Array = NDArray[np.float64]

#: Margin (N, relative to the largest drive value or bound at the point) below
#: which a set of drive bounds counts as not holding together at rest.
MARGIN_RTOL = 1e-9


def _out_of_reach(coef: PathCoefficients, limits: GridLimits, i: int) -> tuple[int, str] | None:
    """The first drive whose whole reach at rest at point ``i`` misses a bound, and which one."""
    r = limits.internal_force[i]
    for a in range(len(coef.actuator_names)):
        norm = np.linalg.norm(coef.drive_per_lambda[i, a])
        best = r * norm if norm > 0.0 else 0.0  # a drive no internal force moves: 0, r = inf too
        c = coef.drive_c[i, a]
        if c - best > limits.drive_upper[i, a]:
            return a, "upper"
        if c + best < limits.drive_lower[i, a]:
            return a, "lower"
    return None


def single_drive_conflict(coef: PathCoefficients, limits: GridLimits, i: int) -> str | None:
    """The message naming one drive that no allocation at rest brings within its bounds.

    Parameters
    ----------
    coef : PathCoefficients
        The path's coefficients (``drive_c`` (n, n_act) N, ``drive_per_lambda``
        (n, n_act, r) N per N).
    limits : GridLimits
        The grid's drive bounds (n, n_act) N and internal-force bound (n,) N.
    i : int
        The grid point.

    Returns
    -------
    str or None
        The first drive whose span ``c_a ± r ‖D_a‖`` misses one of its bounds,
        with the bound and the drive's least (or largest) value there, and
        the most the whole path asks of it when that is more (so that a bound
        relaxed to the value named holds along the path); None if every
        drive alone can be brought within its bounds.
    """
    found = _out_of_reach(coef, limits, i)
    if found is None:
        return None
    a, side = found
    name, s, r = coef.actuator_names[a], coef.s[i], limits.internal_force[i]
    norm = np.linalg.norm(coef.drive_per_lambda[:, a], axis=1)
    safe = np.where(norm > 0.0, norm, 1.0)
    reach = np.where(norm > 0.0, limits.internal_force * safe, 0.0)
    if side == "upper":  # the least drive any allocation gives, point by point
        need, bound, word = coef.drive_c[:, a] - reach, limits.drive_upper[i, a], "at least"
        k = int(np.argmax(need))
    else:
        need, bound, word = coef.drive_c[:, a] + reach, limits.drive_lower[i, a], "at most"
        k = int(np.argmin(need))
    text = (
        f"no allocation can hold the platform at s = {s:.6g}: drive {name} is {word} "
        f"{need[i]:.6g} N for every allocation with ‖f_int‖ ≤ {r:g} N (limits.internal_force), "
        f"beyond its {side} bound {bound:g} N (limits.drive.{name})"
    )
    if abs(need[k] - need[i]) > 1e-9 * max(1.0, abs(need[i])):
        text += f"; along the path it must reach {need[k]:.6g} N (at s = {coef.s[k]:.6g})"
    return text


def rest_margin(
    c: Array, D: Array, lower: Array, upper: Array, radius: float | None, members: list[int]
) -> float:
    """The largest margin t (N) of drives ``members`` to their bounds at rest.

    max t such that ``lower_a + t ≤ c_a + D_a λ ≤ upper_a − t`` for every member a
    (infinite bounds left out) and ‖λ‖ ≤ ``radius`` (None: no bound on λ);
    inf when no member has a finite bound, -inf when the programme is infeasible.
    """
    import clarabel
    from scipy import sparse

    r_dim = D.shape[1]
    rows: list[Array] = []
    rhs: list[float] = []
    for a in members:
        if np.isfinite(upper[a]):  # D λ + t ≤ upper − c
            rows.append(np.append(D[a], 1.0))
            rhs.append(float(upper[a] - c[a]))
        if np.isfinite(lower[a]):  # −D λ + t ≤ c − lower
            rows.append(np.append(-D[a], 1.0))
            rhs.append(float(c[a] - lower[a]))
    if not rows:
        return float("inf")
    A = np.array(rows)
    b = np.array(rhs)
    cones = [clarabel.NonnegativeConeT(len(rows))]
    if radius is not None:  # (radius, λ) in the second-order cone: s = b − A x
        cone_rows = np.zeros((r_dim + 1, r_dim + 1))
        cone_rows[1:, :r_dim] = -np.eye(r_dim)
        A = np.vstack([A, cone_rows])
        b = np.concatenate([b, [radius], np.zeros(r_dim)])
        cones.append(clarabel.SecondOrderConeT(r_dim + 1))
    q = np.zeros(r_dim + 1)
    q[-1] = -1.0  # maximise t
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    n_var = r_dim + 1
    solver = clarabel.DefaultSolver(
        sparse.csc_matrix((n_var, n_var)), q, sparse.csc_matrix(A), b, cones, settings
    )
    solution = solver.solve()
    status = str(solution.status)
    # t is free and λ = 0 meets the cone, so the programme is always feasible: solved, or
    # unbounded (no row binds λ's direction); anything else is the solver's failure
    if status in ("Solved", "AlmostSolved"):
        return float(solution.x[-1])
    if status in ("DualInfeasible", "AlmostDualInfeasible"):
        return float("inf")
    raise RuntimeError(f"Clarabel: {status}")


def _tolerance(c: Array, lower: Array, upper: Array) -> float:
    """The margin (N) below which bounds count as not holding together: round-off of the point."""
    values = [np.abs(c), np.abs(lower[np.isfinite(lower)]), np.abs(upper[np.isfinite(upper)])]
    return MARGIN_RTOL * float(np.max(np.concatenate([*values, [1.0]])))


def conflicting_drives(
    coef: PathCoefficients,
    limits: GridLimits,
    i: int,
    radius: float | None = None,
    drop: Iterable[int] = (),
) -> list[list[int]] | None:
    """Minimal sets of drives whose bounds cannot hold together at rest at point ``i``.

    Parameters
    ----------
    coef, limits, i
        As :func:`single_drive_conflict`.
    radius : float, optional
        Bound on ‖f_int‖, N (default the grid's internal-force bound at ``i``;
        an infinite one is no bound).
    drop : iterable of int, optional
        Actuators left out (a drive already named, whose bounds are to be relaxed).

    Returns
    -------
    list of list of int, or None
        Disjoint sets of actuator indices. The first is found by a deletion
        filter over every drive: together its bounds leave no margin, and
        dropping any one of them leaves some (minimal, not necessarily the
        smallest such set). The next is found the same way among the drives
        left out of the sets before it, as long as those still conflict: one
        bound relaxed in each set is needed. None if every drive's bounds hold
        together (the hull's verdict not confirmed).

    Raises
    ------
    RuntimeError
        When Clarabel fails on one of the programmes.
    """
    c, D = coef.drive_c[i], coef.drive_per_lambda[i]
    lower, upper = limits.drive_lower[i], limits.drive_upper[i]
    r: float | None = float(limits.internal_force[i]) if radius is None else radius
    if r is not None and not np.isfinite(r):
        r = None
    tol = _tolerance(c, lower, upper)
    dropped = set(drop)
    left = [
        a
        for a in range(c.size)
        if a not in dropped and (np.isfinite(lower[a]) or np.isfinite(upper[a]))
    ]
    sets: list[list[int]] = []
    while left and rest_margin(c, D, lower, upper, r, left) < tol:
        members = list(left)
        for a in list(members):
            trial = [m for m in members if m != a]
            if rest_margin(c, D, lower, upper, r, trial) < tol:
                members = trial
        sets.append(members)
        left = [a for a in left if a not in members]
    return sets or None


def _set_text(coef: PathCoefficients, limits: GridLimits, i: int, members: list[int]) -> str:
    """One conflicting set: its drives, their bounds, whether internal force would free it."""
    names = [coef.actuator_names[a] for a in members]
    bounds = ", ".join(
        f"{coef.actuator_names[a]} [{limits.drive_lower[i, a]:g}, {limits.drive_upper[i, a]:g}]"
        for a in members
    )
    c, D = coef.drive_c[i], coef.drive_per_lambda[i]
    lower, upper = limits.drive_lower[i], limits.drive_upper[i]
    free = rest_margin(c, D, lower, upper, None, members) >= _tolerance(c, lower, upper)
    r = float(limits.internal_force[i])
    ball = (
        f"with ‖f_int‖ ≤ {r:g} N (limits.internal_force; a larger bound would let them)"
        if free
        else "whatever the internal force"
    )
    if len(members) == 1:
        return f"drive {names[0]} cannot be within its bounds (limits.drive: {bounds} N) {ball}"
    rest = "either alone can" if len(members) == 2 else f"any {len(members) - 1} of them can"
    return (
        f"drives {' '.join(names)} cannot all be within their bounds (limits.drive: {bounds} N) "
        f"{ball}; {rest}"
    )


def rest_conflict_message(coef: PathCoefficients, limits: GridLimits, i: int) -> str:
    """What keeps the platform from being held at rest at point ``i``, naming what to relax."""
    single = single_drive_conflict(coef, limits, i)
    if single is not None:
        found = _out_of_reach(coef, limits, i)
        assert found is not None
        try:  # the other drives may conflict too: relaxing the one named would not do
            others = conflicting_drives(coef, limits, i, drop=[found[0]])
        except RuntimeError:
            others = None
        if not others:
            return single
        texts = [_set_text(coef, limits, i, m) for m in others]
        return (
            single
            + "; and, that drive's bounds relaxed, "
            + "; and ".join(texts)
            + (
                ": relax that bound and one of these"
                if len(others) == 1
                else f": relax that bound and one in each of these {len(others)} sets"
            )
        )
    s, r = coef.s[i], float(limits.internal_force[i])
    try:
        sets = conflicting_drives(coef, limits, i)
    except RuntimeError:  # a solver failure: the verdict stands, without a culprit
        sets = None
    if not sets:
        return (
            f"no allocation found to hold the platform at s = {s:.6g}: the drives "
            f"{' '.join(coef.actuator_names)} within limits.drive and ‖f_int‖ ≤ {r:g} N "
            f"(limits.internal_force) leave no margin at rest"
        )
    texts = [_set_text(coef, limits, i, m) for m in sets]
    relax = (
        "relax one of these bounds"
        if len(sets) == 1
        else f"relax one bound in each of these {len(sets)} sets"
    )
    return f"no allocation can hold the platform at s = {s:.6g}: " + "; and ".join(texts) + (
        f": {relax}"
    )
