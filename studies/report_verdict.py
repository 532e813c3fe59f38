"""Which strategy keeps the limits: a sampling study's strategies ordered by their risk.

The question a tolerance study asks first — with what probability does each
allocation break a limit on the parts drawn, and how much room does it keep —
answered in one table per analysis (and grid point): each strategy's
probability of exceeding any limit or being infeasible, with its
Clopper–Pearson interval in percent, and the margins it keeps to the drive
and internal-force bounds, worst and over 99 % of the cases. The order is by
that probability, then by the worst margin; nothing is named best (a
strategy that broke a limit in some case is never crowned: the best-strategy
table says which held every limit), so the line under the table says which
has the fewest cases beyond a limit and whether any held every limit.

The drive margin of a case is the smallest over its actuators: minus the
actuator's excess where it is beyond a bound (exact), else
min(|lower|, |upper|) − peak |drive| clipped at 0 — the summary keeps the
peak of |drive| only, not its sign, so the margin to the nearer bound
magnitude, a lower bound on the true one where the bounds are unequal. The
internal-force margin is the bound − the peak ‖f_int‖, N. A negative margin
is an excess, and only an excess is negative.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from studies.report_rows import LIMIT_RTOL, _number, _table, grid_point, holds_limits
from studies.report_uncertainty import (
    COMPUTED,
    CONFIDENCE,
    Exceedance,
    exceedances,
    groups,
    proportion_ci,
    with_case_failures,
)
from studies.wording import count

if TYPE_CHECKING:
    from studies.sweep import Study

__all__ = [
    "LEAST_CASES",
    "MARGIN_QUANTILE",
    "Margins",
    "least_margins",
    "margins",
    "percent",
    "study_verdict",
    "summary_line",
]

#: The share of cases that keep the margin of the "kept by 99 %" columns.
MARGIN_QUANTILE = 0.99

#: The limit of :func:`studies.report_uncertainty.exceedances` the verdict orders by.
ANY_LIMIT = "any limit, or infeasible"


def percent(p: float) -> str:
    """A probability as a percentage with the digits it needs: 20.3 %, 0.21 %, 0.0025 %, 0 %."""
    if not math.isfinite(p):
        return "—"
    if p == 0.0:
        return "0 %"
    v = 100.0 * p
    # one decimal from 1 %, else two significant digits (a CI's low end of 2.5e-6: 0.00025 %)
    digits = 1 if v >= 1.0 else 1 - math.floor(math.log10(v))
    return f"{v:.{digits}f} %"


class Margins:
    """The drive and internal-force margins of one group's cases, N.

    Attributes
    ----------
    drive, internal : ndarray, shape (k,)
        Per case with a value: the drive margin (the smallest over its
        actuators, to the nearer bound magnitude) and the internal-force
        margin, N; negative where the case exceeds.
    cases : list of str
        The case id of each drive margin.
    """

    def __init__(
        self, drive: Sequence[float], internal: Sequence[float], cases: Sequence[str] = ()
    ) -> None:
        self.drive = np.asarray(drive, dtype=float)
        self.internal = np.asarray(internal, dtype=float)
        self.cases = list(cases)  # the case of each drive margin

    def least(self, k: int) -> list[tuple[str, float]]:
        """The ``k`` cases of least drive margin, smallest first: (case id, margin in N)."""
        order = np.argsort(self.drive, kind="stable")[:k]
        return [(self.cases[i], float(self.drive[i])) for i in order]

    @staticmethod
    def _worst(values: np.ndarray) -> float:
        return float(values.min()) if values.size else math.nan

    @staticmethod
    def _kept(values: np.ndarray) -> float:
        """The largest margin at least MARGIN_QUANTILE of the cases keep, N.

        Of n cases, ⌈0.99 n⌉ keep at least the (n − ⌈0.99 n⌉ + 1)-th smallest
        margin: the 3rd smallest of 200, the smallest of fewer than 100.
        """
        if not values.size:
            return math.nan
        keep = math.ceil(MARGIN_QUANTILE * values.size - 1e-9)  # 0.99 × 200 is 198, not 198.0…03
        return float(np.sort(values)[values.size - keep])

    @property
    def worst_drive(self) -> float:
        """The smallest drive margin, N (NaN with no case)."""
        return self._worst(self.drive)

    @property
    def kept_drive(self) -> float:
        """The drive margin MARGIN_QUANTILE of the cases keep, N."""
        return self._kept(self.drive)

    @property
    def worst_internal(self) -> float:
        """The smallest internal-force margin, N."""
        return self._worst(self.internal)

    @property
    def kept_internal(self) -> float:
        """The internal-force margin MARGIN_QUANTILE of the cases keep, N."""
        return self._kept(self.internal)


def margins(members: list[dict[str, Any]], limits: dict[str, dict[str, Any]]) -> Margins:
    """The margins of a group's computed rows (``ok`` or ``infeasible`` with values).

    Parameters
    ----------
    members : list of dict
        The group's summary rows.
    limits : dict
        Case id → its resolved limits (``drive``: actuator → [lower, upper], N;
        ``internal_force``, N).

    Returns
    -------
    Margins
        A case beyond a drive bound has minus its excess (``drive_excess_<a>``,
        exact); one within has min(|lower|, |upper|) − peak |drive| clipped at
        0, a lower bound of its margin (the peak's sign is not kept).
    """
    drive, internal, cases = [], [], []
    for r in members:
        if r.get("status") not in COMPUTED:
            continue
        bounds = limits.get(str(r.get("case")), {})
        room = []
        for name, pair in bounds.get("drive", {}).items():
            peak = _number(r.get(f"peak_drive_{name}"))
            if peak is None or pair is None:
                continue
            lo, hi = abs(float(pair[0])), abs(float(pair[1]))
            excess = _number(r.get(f"drive_excess_{name}"))
            if excess is not None and excess > 0.0:  # beyond: the excess is exact
                room.append(-excess)
            elif excess is not None:  # within: -2000 N of [-4000, 1800] is not 200 N over
                room.append(max(_rounded(min(lo, hi) - peak, max(lo, hi)), 0.0))
            else:  # a summary without the excess columns: the peak alone
                room.append(_rounded(min(lo, hi) - peak, max(lo, hi)))
        if room and all(math.isfinite(x) for x in room):
            drive.append(min(room))
            cases.append(str(r.get("case")))
        peak_int, bound = _number(r.get("peak_f_int")), bounds.get("internal_force")
        if peak_int is not None and bound is not None and math.isfinite(peak_int):
            internal.append(_rounded(float(bound) - peak_int, float(bound)))
    return Margins(drive, internal, cases)


def _rounded(margin: float, scale: float) -> float:
    """0 for a margin within round-off of the bound (LIMIT_RTOL × its scale, ≥ 1e-9 N), N.

    A limit-aware allocation holding a drive at its bound leaves −3e-10 N: on it, not
    beyond. Only round-off is cleared: a plan over a bound within its ``violation_tol``
    keeps its negative margin.
    """
    return 0.0 if abs(margin) <= max(LIMIT_RTOL * scale, 1e-9) else margin


def _newtons(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.4g}"


class _Line(NamedTuple):
    """One strategy's line of the verdict table."""

    strategy: str
    beyond: int  # cases beyond a limit, infeasible or failed
    cases: int
    probability: float
    low: float
    high: float
    margins: Margins
    unconverged: int
    unconverged_beyond: int  # of the cases beyond a limit, those whose friction did not converge

    @property
    def order(self) -> tuple[float, float, str]:
        worst = self.margins.worst_drive
        return (self.probability, -worst if math.isfinite(worst) else math.inf, self.strategy)


def study_verdict(
    rows: list[dict[str, Any]],
    study: Study,
    grid: list[str],
    found: list[Exceedance] | None = None,
) -> str:
    """The section of a sampling study's report (empty for a grid or zip study).

    Parameters
    ----------
    rows : list of dict
        The summary rows.
    study : Study
        The study (its cases' resolved limits).
    grid : list of str
        Its grid keys that vary (:func:`studies.report_uncertainty.grid_columns`):
        each grid point is a population of its own.
    found : list of Exceedance, optional
        :func:`studies.report_uncertainty.exceedances` of these rows (with
        their failed cases) and grid, when the caller has them; else computed.

    Returns
    -------
    str
        The HTML: a heading, what the table shows, and per population its table
        and :func:`summary_line`.
    """
    if study.sampling is None:
        return ""
    limits = {c.case_id: c.limits for c in study.cases}
    rows = with_case_failures(rows)
    found = exceedances(rows, grid, limits) if found is None else found
    risk = {e.group: e for e in found if e.limit == ANY_LIMIT}
    populations: dict[str, list[_Line]] = {}
    for group, members in groups(rows, grid, computed=False).items():
        e = risk.get(group)
        if e is None or not members or members[0].get("method") in (None, "-"):
            continue  # "-": a case that failed whole, counted in each strategy's group
        first = members[0]
        where = grid_point(grid, first)
        population = str(first["analysis"]) + (f" ({where})" if where else "")
        # a failed case may have broken any limit: counted as beyond
        k, n = e.exceeded + e.without_value, e.cases + e.without_value
        low, high = proportion_ci(k, n) if n else (math.nan, math.nan)
        rubbing = [r for r in members if _number(r.get("friction_not_converged")) or 0]
        doubtful = sum(1 for r in rubbing if not holds_limits(r))
        share = k / n if n else math.nan
        margin = margins(members, limits)
        line = _Line(
            str(first["method"]), k, n, share, low, high, margin, len(rubbing), doubtful
        )
        populations.setdefault(population, []).append(line)
    if not populations:
        return ""
    pct = f"{100 * CONFIDENCE:.0f} %"
    kept = f"{100 * MARGIN_QUANTILE:.0f} %"
    parts = [
        "<h2>Which strategy keeps the limits</h2>",
        "<p>Per analysis: each strategy's cases beyond any limit or infeasible (a failed "
        "case counted as beyond, since it may have broken any), that probability with its "
        f"exact {pct} interval, and the margins it keeps, N: to the drive bounds (the "
        "smallest over the actuators: minus the excess of one beyond a bound, else "
        "min(|lower|, |upper|) − peak |drive|, at least 0 — a lower bound on the true "
        "margin where a drive's bounds are unequal, as the summary keeps the peak of "
        "|drive| only) and to the internal-force bound (bound − peak ‖f_int‖); 'kept by "
        f"{kept}' is the largest margin at least {kept} of the cases keep. Only an "
        "excess is negative. Ordered by the probability, then by "
        "the worst drive margin; none is named best here (the best-strategy table names "
        "only a strategy that held every limit). Cases whose friction fixed point did not "
        "converge within <code>[dynamics] max_iter</code> are counted like the others, and "
        "said beside the count: a limit-aware allocation bounds the drives at the friction "
        "of its last iteration, and the drives reported add that iteration's change, so "
        "such a case may exceed a bound by up to that change (a case's "
        "<code>case.json</code> rerun with a larger <code>max_iter</code> tells).</p>",
    ]
    for population, lines in populations.items():
        lines.sort(key=lambda line: line.order)
        parts += [
            f"<h3>{html.escape(population)}</h3>",
            _table(
                [
                    "strategy",
                    "cases beyond a limit or infeasible",
                    f"probability ({pct} CI)",
                    "worst drive margin [N]",
                    f"drive margin kept by {kept} [N]",
                    "worst internal-force margin [N]",
                    f"internal-force margin kept by {kept} [N]",
                    "cases with friction not converged",
                ],
                [
                    [
                        line.strategy,
                        f"{line.beyond} of {line.cases}"
                        + (
                            f" ({line.unconverged_beyond} with friction not converged)"
                            if line.unconverged_beyond
                            else ""
                        ),
                        f"{percent(line.probability)} ({percent(line.low)}–"
                        f"{percent(line.high)})",
                        _newtons(line.margins.worst_drive),
                        _newtons(line.margins.kept_drive),
                        _newtons(line.margins.worst_internal),
                        _newtons(line.margins.kept_internal),
                        line.unconverged or "",
                    ]
                    for line in lines
                ],
            ),
            f"<p><strong>{html.escape(summary_line(lines))}</strong></p>",
            least_margins(lines, rows, study.sampled, population),
        ]
    return "".join(parts)


#: Cases of least drive margin listed per strategy.
LEAST_CASES = 3


def least_margins(
    lines: list[_Line], rows: list[dict[str, Any]], inputs: list[str], population: str
) -> str:
    """Each strategy's :data:`LEAST_CASES` cases of least drive margin, with their inputs.

    Parameters
    ----------
    lines : list of _Line
        The population's strategies, in the table's order.
    rows : list of dict
        The study's summary rows (any population): a case's sampled inputs are read
        from its row.
    inputs : list of str
        The sampled inputs' summary columns.
    population : str
        The population's name, for the caption.

    Returns
    -------
    str
        A caption and a table: strategy, case, drive margin (N) and each
        input's value; ``""`` when no strategy has a drive margin.
    """
    from studies.dataset import summary_unit

    values = {str(r.get("case")): r for r in rows}
    body = [
        [line.strategy, case, _newtons(margin)]
        + [values.get(case, {}).get(name) for name in inputs]
        for line in lines
        for case, margin in line.margins.least(LEAST_CASES)
    ]
    if not body:
        return ""
    units = [summary_unit(name) for name in inputs]
    header = ["strategy", "case", "drive margin [N]"] + [
        f"{name} [{unit}]" if unit else name for name, unit in zip(inputs, units, strict=True)
    ]
    return (
        f"<p>{html.escape(population)}: each strategy's {LEAST_CASES} cases of least drive "
        "margin and the inputs drawn for them (the case ids of summary.csv and the "
        "dataset; a case's row config reruns it).</p>" + _table(header, body)
    )


def summary_line(lines: list[_Line]) -> str:
    """Which strategies held every limit, or which has the fewest cases beyond one.

    ``lines`` are ordered (:attr:`_Line.order`). Strategies tie when they have as
    many cases beyond a limit of as many cases; the worst margin given is the
    first one's.

    Returns
    -------
    str
        One sentence.
    """
    held = [line for line in lines if line.beyond == 0 and line.cases > 0]
    confidence = f"{100 * CONFIDENCE:.0f} %"
    if held:
        names = ", ".join(line.strategy for line in held)
        return (
            f"{names} held every limit in all {count(held[0].cases, 'case')}: the probability "
            f"of exceeding one is below {percent(held[0].high)} ({confidence} upper bound)."
        )
    first = lines[0]
    same = (first.beyond, first.cases)
    ties = [line.strategy for line in lines if (line.beyond, line.cases) == same]
    return (
        "No strategy held every limit in every case. Fewest beyond a limit: "
        f"{' = '.join(ties)}, {first.beyond} of {first.cases} ({percent(first.probability)}, "
        f"{confidence} CI {percent(first.low)}–{percent(first.high)}); worst drive margin "
        f"{_newtons(first.margins.worst_drive)} N."
    )
