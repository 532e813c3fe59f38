"""When the friction iteration may stop: the next plan is known to repeat the last one.

The friction iteration (:mod:`planner.toppra_`) plans the rigid model, folds
what the full model adds (friction) into the rows, and plans again until the
duration settles. When the fold changes only rows that the plan leaves well
slack, the next plan's ṡ² is known without solving it: it is the same.

Why. toppra's plan is its forward pass. From x_0 = ṡ²(0), step i takes the
largest s̈_i that satisfies the segment's rows at (s̈_i, x_i) and keeps
x_{i+1} = x_i + 2 Δs_i s̈_i inside the controllable set K_{i+1}. Planned again
on the folded rows from the same x_i, step i takes the same s̈*_i when

- s̈*_i is still admissible: every changed row holds at the plan, the others
  are as before, so the plan satisfies every folded row on every segment and
  reaches the end speed; each x*_{i+1} is therefore in the folded rows'
  K_{i+1}, by that set's definition; and
- whatever bounded it still bounds it. That is either a row active at
  (s̈*_i, x*_i), which is unchanged because every changed entry is slack
  there by at least :data:`CERTIFICATE_SLACK`, or the upper end of K_{i+1},
  which x*_{i+1} then touches. That end is the optimum of a linear programme
  over segment i + 1, and (complementary slackness) its dual certificate uses
  only constraints active at the plan's own point of that programme: rows of
  segment i + 1 active at (s̈*_{i+1}, x*_{i+1}), unchanged by the same check,
  and, recursively, the upper end of K_{i+2}, down to the end condition both
  plans share. So the folded K_{i+1} reaches no higher, and the step is the
  same.

By induction from x_0 the whole ṡ² is the same, and so is the duration: the
settle test passes with a change of 0.

(The discretised problem is convex, but toppra's greedy pass is its optimum
only where the feasible set is closed under the componentwise maximum; the
argument above is about the pass toppra makes, not about optimality.)

:func:`fold_keeps_plan` checks the rows as toppra holds them (each
segment's rows at both of its ends, at the segment's own s̈): every entry
(grid point, row) whose A, B or C the fold changed is finite, has a positive
scale and a relative slack of at least :data:`CERTIFICATE_SLACK` at the plan,
before and after the fold; the row sets and the speed bound are otherwise
the same. The margin keeps the argument clear of toppra's own tolerance (its
LPs are solved to about 1e-9).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.stage import Stage, segment_slacks

Array = NDArray[np.float64]

#: Least relative slack, at the plan, of every row the friction fold changes.
CERTIFICATE_SLACK = 1e-3


def fold_keeps_plan(before: Stage, after: Stage, s: Array, x: Array) -> bool:
    """Whether toppra, planning ``after``'s rows, provably returns ``x``, its plan of ``before``'s.

    Parameters
    ----------
    before : Stage
        The rows ``x`` was planned on (toppra's plan of them).
    after : Stage
        The same plan's rows with the friction folded in.
    s : ndarray, shape (n,)
        The grid.
    x : ndarray, shape (n,)
        toppra's ṡ² at the grid on ``before``'s rows, 1/s².

    Returns
    -------
    bool
        True when the row sets have the same shape, scales, labels and speed
        bound, and every entry the fold changed is finite, of positive scale and
        slack by at least :data:`CERTIFICATE_SLACK` (relative) at ``x`` in both;
        False otherwise (plan again).
    """
    a, b = before.rows, after.rows
    if a.A.shape != b.A.shape or not np.array_equal(before.xmax, after.xmax):
        return False
    if not (np.array_equal(a.scale, b.scale) and np.array_equal(a.label, b.label)):
        return False
    changed = (a.A != b.A) | (a.B != b.B) | (a.C != b.C)
    if not changed.any():
        return True
    finite = np.isfinite(a.A) & np.isfinite(a.B) & np.isfinite(a.C)
    finite &= np.isfinite(b.A) & np.isfinite(b.B) & np.isfinite(b.C)
    if not np.all((finite & (a.scale > 0.0))[changed]):
        return False  # NaN compares as changed; a zero scale makes any slack look large
    near0, far0 = segment_slacks(a, s, x)
    near1, far1 = segment_slacks(b, s, x)
    for slack, moved in (
        (near0, changed[:-1]),
        (near1, changed[:-1]),
        (far0, changed[1:]),
        (far1, changed[1:]),
    ):
        if not np.all(slack[moved] >= CERTIFICATE_SLACK):  # NaN fails too
            return False
    return True


__all__ = ["CERTIFICATE_SLACK", "fold_keeps_plan"]
