"""When the friction iteration may stop: a plan proven optimal for its own folded rows.

The friction iteration (:mod:`planner.toppra_`) plans the rigid model, folds
what the full model adds (friction) into the rows, and plans again until the
duration settles. When the fold changes only rows that the first plan leaves
well slack, the second plan's answer is known without solving it:

The discretised time-optimal problem is convex — the duration
Σ 2 Δs_i / (√x_i + √x_{i+1}) is a convex function of the squared path
speeds x = ṡ² (1 / (√a + √b) is the reciprocal of a positive concave
function), and every row A u + B x ≤ C with u_i = (x_{i+1} − x_i) / (2 Δs_i)
is linear in x. toppra's x* is the optimum of the first plan's rows P₀. Drop
from P₀ the rows D the fold changes: where they are strictly slack at x*, x*
is still a local, hence (convexity) the global, optimum of P₀ − D. The folded
rows are P₁ = (P₀ − D) ∪ D₁ with D₁ the changed rows' new values; if x*
satisfies D₁, then x* ∈ P₁ ⊆ P₀ − D, so x* is optimal for P₁ too: a second
plan would return the same duration (the settle test passes with a change
of 0).

:func:`fold_leaves_optimum` checks exactly that on the rows as toppra sees
them (each segment's rows at both of its ends, at the segment's own s̈):
every entry (grid point, row) whose A, B or C the fold changed has a relative
slack of at least :data:`CERTIFICATE_SLACK` at x*, before and after the fold,
and the row sets and the speed bound are otherwise the same. The margin
keeps the argument clear of toppra's own tolerance (its LPs are solved to
about 1e-9). The caller then confirms x* inside toppra's controllable sets of
the folded rows, a second, independent check of feasibility.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.stage import Stage, segment_slacks

Array = NDArray[np.float64]

#: Least relative slack, at the plan, of every row the friction fold changes.
CERTIFICATE_SLACK = 1e-3


def fold_leaves_optimum(before: Stage, after: Stage, s: Array, x: Array) -> bool:
    """Whether ``x``, optimal for ``before``'s rows, is provably optimal for ``after``'s.

    Parameters
    ----------
    before : Stage
        The rows ``x`` was planned on (toppra's optimum of them).
    after : Stage
        The same plan's rows with the friction folded in.
    s : ndarray, shape (n,)
        The grid.
    x : ndarray, shape (n,)
        The planned ṡ² at the grid, 1/s².

    Returns
    -------
    bool
        True when the row sets have the same shape and speed bound, and every
        entry the fold changed is slack by at least :data:`CERTIFICATE_SLACK`
        (relative) at ``x`` in both; False otherwise (plan again).
    """
    a, b = before.rows, after.rows
    if a.A.shape != b.A.shape or not np.array_equal(before.xmax, after.xmax):
        return False
    if not (np.array_equal(a.scale, b.scale) and np.array_equal(a.label, b.label)):
        return False
    changed = (a.A != b.A) | (a.B != b.B) | (a.C != b.C)
    if not changed.any():
        return True
    near0, far0 = segment_slacks(a, s, x)
    near1, far1 = segment_slacks(b, s, x)
    for slack, moved in ((near0, changed[:-1]), (near1, changed[:-1])):
        if np.any(slack[moved] < CERTIFICATE_SLACK):
            return False
    for slack, moved in ((far0, changed[1:]), (far1, changed[1:])):
        if np.any(slack[moved] < CERTIFICATE_SLACK):
            return False
    return True


__all__ = ["CERTIFICATE_SLACK", "fold_leaves_optimum"]
