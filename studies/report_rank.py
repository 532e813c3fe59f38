"""The report's best strategy per metric: like for like, never a strategy beyond a limit.

The strategies of one analysis (``analysis:method``) are compared on the same
cases. A case where no strategy held every limit (a load none of them
carries) tells no strategy from another: it is left out of the limits
counted and of the means, and counted; a strategy that failed there still
failed. A strategy that broke a limit (a row not ``ok``, or an excess above
its tolerance: :func:`studies.report_rows.holds_limits`) or failed in any
case is *not eligible*: it is never named best, and the table says in how
many cases of how many it broke a limit or failed. The eligible strategies
held every limit in every case, so each is averaged over all the cases (those
where no strategy ran are left out, and counted): the means are over the same
cases. Leaving out instead the cases where some strategy broke a limit would
compare the others on the easier cases only.

Two values that differ by round-off only are a tie (:func:`tie_tolerance`):
each value is compared with the smallest, and ties it when the two differ by
at most :data:`TIE_RTOL` of the larger of them, or, for a force (N), by at
most :data:`ROUNDOFF_RTOL` of the largest force of the rows compared — the
peak internal force of a strategy with none (``mp``) is some 1e-13 N and that
of another (``wpinv``, ``qp``) 1e-12 N: both are zero, and neither wins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from studies.report_rows import (
    LIMIT_RTOL,
    _number,
    _table,
    force_scale,
    grid_point,
    holds_limits,
    with_unit,
)
from studies.units import metric_unit

__all__ = [
    "RANKED",
    "ROUNDOFF_RTOL",
    "TIE_RTOL",
    "Ranking",
    "best_strategies",
    "ranked_metrics",
    "ranking_html",
    "tie_tolerance",
]

#: Metrics where lower is better, shown in the plots and the best-strategy table, besides
#: one ``peak_drive_<actuator>`` per actuator of the machine. Wall time is never ranked:
#: it measures the machine the study ran on, not the strategy.
RANKED = ("peak_f_int", "duration")
#: Two values within TIE_RTOL of the larger of the two are a tie, reported as one.
TIE_RTOL = 1e-6
#: Round-off of a force (N): two forces within ROUNDOFF_RTOL × the largest force of the rows
#: compared (their peak drives and peak internal force, at least 1 N: so at least 1e-9 N) are
#: a tie. The rule the limits check and :func:`studies.report_rows.beyond` call round-off: a
#: force computed from kN drives carries some 1e-13 N of it, whatever its own size.
ROUNDOFF_RTOL = LIMIT_RTOL


class Ranking(NamedTuple):
    """One line of the best-strategy table: one metric of one analysis.

    Attributes
    ----------
    analysis : str
        The analysis label; its strategies are compared with each other only.
    metric : str
        The metric (lower is better).
    best : str
        The eligible strategies of lowest mean, ties joined by ``" = "``;
        ``""`` when no strategy is eligible or no case has a value of each.
    mean : float or None
        Their mean over the ``used`` cases.
    wins : int
        The used cases in which a best strategy ties (:func:`tie_tolerance`)
        the case's best eligible value.
    used : int
        The cases the means are over: every eligible strategy has a finite value.
    cases : int
        The cases of the analysis.
    idle : int
        Cases left out because no strategy ran there (every row failed).
    hopeless : int
        Cases left out because no strategy held every limit there (every row
        infeasible, beyond a limit or failed, not all failed): they tell no
        strategy from another, and counted against each they would leave none
        eligible.
    eligible : tuple of str
        The strategies that held every limit in every case where one held them
        and failed in none where some strategy ran (none when no case is such).
    flagged : dict
        Each strategy that is not eligible → (cases beyond a limit, of the
        cases where some strategy held every limit; cases failed or without a
        row, of the cases where some strategy ran).
    tie : float or None
        The tie tolerance of the means (:func:`tie_tolerance`, the metric's
        unit); None without means.
    """

    analysis: str
    metric: str
    best: str
    mean: float | None
    wins: int
    used: int
    cases: int
    idle: int
    eligible: tuple[str, ...]
    flagged: dict[str, tuple[int, int]]
    tie: float | None = None
    hopeless: int = 0


def ranked_metrics(rows: list[dict[str, Any]]) -> list[str]:
    """The metrics to plot and rank: each actuator's peak drive, then :data:`RANKED`."""
    drives = sorted({k for r in rows for k in r if k.startswith("peak_drive_")})
    return [*drives, *RANKED]


def tie_tolerance(metric: str, values: list[float], rows: list[dict[str, Any]]) -> float:
    """How far apart two values of ``metric`` may be and still tie: their round-off.

    Parameters
    ----------
    metric : str
        The metric compared (its unit from :func:`studies.units.metric_unit`).
    values : list of float
        The finite values compared (the strategies' means, or one case's values).
    rows : list of dict
        The summary rows they come from (their forces give a force's round-off).

    Returns
    -------
    float
        :data:`TIE_RTOL` × the largest ``|value|``; for a force (N) at least
        :data:`ROUNDOFF_RTOL` × the largest force of ``rows``
        (:func:`studies.report_rows.force_scale`, at least 1 N).
    """
    tol = TIE_RTOL * max((abs(v) for v in values), default=0.0)
    if metric_unit(metric) == "N":
        scale = max((force_scale(r) for r in rows), default=1.0)
        tol = max(tol, ROUNDOFF_RTOL * scale)
    return tol


def _lowest(
    metric: str, values: dict[str, float], rows: list[dict[str, Any]]
) -> tuple[list[str], float]:
    """The keys whose value ties the smallest, and the largest tolerance that tied one.

    Each value is compared with the smallest alone (:func:`tie_tolerance` of the
    two): a third strategy's value, however large, widens no tie.
    """
    low = min(values.values())
    tied, tol = [], tie_tolerance(metric, [low], rows)
    for k, v in values.items():
        pair = tie_tolerance(metric, [v, low], rows)
        if v - low <= pair:
            tied.append(k)
            tol = max(tol, pair)
    return sorted(tied), tol


def _finite(v: Any) -> float | None:
    y = _number(v)
    return y if y is not None and math.isfinite(y) else None


def _by_analysis(
    rows: list[dict[str, Any]], grid: Sequence[str] = ()
) -> dict[str, dict[str, dict[str, dict[str, Any]]]]:
    """Rows by analysis (and grid point), case and strategy.

    A failed case's ``-`` rows register the case only. With ``grid`` (the
    grid keys of a sampling study) each grid point is ranked on its own:
    ``plan-toppra (limits.drive.2z=[-4000.0, 1745.0])``.
    """
    out: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for r in rows:
        label = str(r.get("analysis", "-"))
        if label == "-":  # a case with no result recorded: no analysis to rank it in
            continue
        where = grid_point(list(grid), r)
        group = label + (f" ({where})" if where else "")
        cases = out.setdefault(group, {}).setdefault(str(r["case"]), {})
        if r.get("method") not in (None, "-"):
            cases[f"{label}:{r['method']}"] = r
    return out


def _rank_analysis(label: str, by_case: dict[str, dict[str, dict[str, Any]]]) -> list[Ranking]:
    strategies = sorted({s for rows in by_case.values() for s in rows})
    some_ran = [
        c for c, rows in by_case.items() if any(r.get("status") != "failed" for r in rows.values())
    ]
    # a case where no strategy held every limit tells none from another: it is left out of
    # the limits counted and of the means; a strategy that failed there still failed
    hopeless = [c for c in some_ran if not any(holds_limits(r) for r in by_case[c].values())]
    ran = [c for c in some_ran if c not in hopeless]
    flagged: dict[str, tuple[int, int]] = {}
    for s in strategies:
        broke = failed = 0
        for c in some_ran:
            r = by_case[c].get(s)
            if r is None or r.get("status") == "failed":
                failed += 1
            elif c in ran and not holds_limits(r):
                broke += 1
        if broke or failed:
            flagged[s] = (broke, failed)
    # with no case where one held, none is eligible (nothing to compare them on)
    eligible = [s for s in strategies if s not in flagged] if ran else []
    computed = [r for c in some_ran for r in by_case[c].values() if r.get("status") != "failed"]
    out = []
    for metric in ranked_metrics(computed):
        if not any(_finite(r.get(metric)) is not None for r in computed):
            continue
        table = {c: {s: _finite(by_case[c][s].get(metric)) for s in eligible} for c in ran}
        used = {
            c: {s: y for s, y in vals.items() if y is not None}
            for c, vals in table.items()
            if eligible and all(y is not None for y in vals.values())
        }
        best, mean, wins, tie = "", None, 0, None
        if used:
            means = {s: sum(used[c][s] for c in used) / len(used) for s in eligible}
            tied, tie = _lowest(metric, means, [by_case[c][s] for c in used for s in eligible])
            best, mean = " = ".join(tied), means[tied[0]]
            wins = sum(
                1
                for c, vals in used.items()
                if set(tied) & set(_lowest(metric, vals, [by_case[c][s] for s in vals])[0])
            )
        out.append(
            Ranking(
                analysis=label,
                metric=metric,
                best=best,
                mean=mean,
                wins=wins,
                used=len(used),
                cases=len(by_case),
                idle=len(by_case) - len(ran) - len(hopeless),
                eligible=tuple(eligible),
                flagged=flagged,
                tie=tie,
                hopeless=len(hopeless),
            )
        )
    return out


def best_strategies(rows: list[dict[str, Any]], grid: Sequence[str] = ()) -> list[Ranking]:
    """Per analysis and metric, the best eligible strategy over the same cases.

    Parameters
    ----------
    rows : list of dict
        Summary rows (``case``, ``analysis``, ``method``, ``status``, the metrics
        and the limit excesses).
    grid : sequence of str
        The grid keys of a sampling study: each grid point is ranked on its
        own (a swept bound's tightest point would otherwise make every
        strategy ineligible for all of them). Default none: all cases together.

    Returns
    -------
    list of Ranking
        One per analysis (in the order of the rows) and metric that some
        computed row of it has. Only strategies that held every limit
        (:func:`studies.report_rows.holds_limits`) in every case where some
        strategy ran are eligible; their means are over the same cases, those
        where each has a finite value. Means that differ by round-off only
        (:func:`tie_tolerance`) are a tie, listed together (``"id:dc =
        id:wpinv"``). Lower is better.
    """
    out = []
    for label, by_case in _by_analysis(rows, grid).items():
        out += _rank_analysis(label, by_case)
    return out


def _flag_text(
    flagged: dict[str, tuple[int, int]], held: int, ran: int | None = None
) -> str:
    """``s: beyond a limit in 3 of 10, failed in 1 of 12``, each strategy's counts.

    Limits are counted of the ``held`` cases, where some strategy held every
    limit; failures of the ``ran``, where some strategy ran (default the same).
    """
    parts = []
    for s, (broke, failed) in flagged.items():
        what = [f"beyond a limit in {broke} of {held}"] if broke else []
        what += [f"failed in {failed} of {held if ran is None else ran}"] if failed else []
        parts.append(f"{s}: {', '.join(what)}")
    return "; ".join(parts) or "none"


def ranking_html(rows: list[dict[str, Any]], grid: Sequence[str] = ()) -> str:
    """The report's section "Best strategy per metric": its rule and its table.

    ``grid``: a sampling study's grid keys, each grid point ranked on its own.
    """
    best = best_strategies(rows, grid)
    lines = []
    for b in best:
        ran = b.cases - b.idle - b.hopeless
        left = [f"{b.idle} where no strategy ran"] if b.idle else []
        if b.hopeless:
            left.append(f"{b.hopeless} where no strategy held every limit")
        if b.used < ran and b.eligible:
            left.append(f"{ran - b.used} without a value of every eligible strategy")
        compared = f"{b.used} of {b.cases}" + (f" (left out: {', '.join(left)})" if left else "")
        if not b.eligible:  # nothing to compare: no count of cases "without a value" of none
            compared = f"none of {b.cases}: no strategy eligible" + (
                f" (left out: {', '.join(left)})" if left else ""
            )
        if b.best:
            name = b.best
            if b.hopeless:  # held every limit where one held: not where none did
                they = "they too are" if " = " in b.best else "it too is"
                name += (
                    f" — {they} beyond a limit in {b.hopeless} of {ran + b.hopeless} cases: "
                    "those where no strategy held every limit"
                )
        elif not ran:
            name = "none: no strategy held every limit in any case"
        elif not b.eligible:
            name = "none eligible: each strategy broke a limit or failed in some case"
        else:
            name = "none: no case has a value of every eligible strategy"
        tie = "" if b.tie is None else f"{b.tie:.3g}"
        lines.append(  # the metric with its unit, which its mean and tie are in
            [
                with_unit(b.metric),
                b.analysis,
                name,
                b.mean,
                tie,
                b.wins,
                compared,
                _flag_text(b.flagged, ran, ran + b.hopeless),
            ]
        )
    return "".join(
        [
            "<h2>Best strategy per metric</h2>",
            "<p>Lower is better. The strategies of each analysis are compared like for like: "
            "a strategy that broke a drive or internal-force limit (or was infeasible) "
            "in any case, or failed in any case, is <strong>not eligible</strong> — never "
            "named best; the last column says in how many cases. A plan row with samples "
            "its re-check found infeasible (<code>infeasible_samples</code>) is not eligible "
            "either, even within its <code>violation_tol</code>. A case where no strategy "
            "held every limit (a load no strategy carries) tells none from another: it is "
            "left out and counted, and the strategy named best is said to be beyond a limit "
            "there too (the probability table gives each strategy's chance of exceeding a "
            "limit over every case). The eligible strategies "
            "held every limit in every other case, and each mean is over the same cases: every "
            "case where some strategy ran and one held the limits. A limit is broken beyond "
            "the tolerance its "
            "status is set by: max(r × m, 1e-9 N), m a drive's larger bound magnitude "
            "max(|lower|, |upper|) (the internal force's bound), r the row's "
            "<code>limits_rel_tol</code>, 1e-9 for an inverse dynamics and the plan's "
            "<code>violation_tol</code> for a plan; in a summary without that column an "
            f"excess above {LIMIT_RTOL:g} of the row's largest force. Values that differ by "
            "round-off only are a tie, listed as <code>a = b</code>, never a win: each value "
            f"against the smallest, by at most {TIE_RTOL:g} of the larger of the two or, for a "
            "force (N), by at most "
            f"{ROUNDOFF_RTOL:g} of the largest force of the rows compared (peak drives and "
            "internal force, at least 1 N) — a peak internal force of 3e-13 N does not beat one "
            "of 1e-12 N: both are zero to round-off. The column <em>tie within</em> gives that "
            "tolerance for the means, in the metric's unit; a case counts as one a strategy is "
            "best in by the same rule. Wall time is not ranked.</p>",
            _table(
                [
                    "metric",
                    "analysis",
                    "best eligible strategy (ties joined by =)",
                    "mean [the metric's unit]",
                    "tie within [the metric's unit]",
                    "cases it is best in",
                    "cases compared",
                    "not eligible (cases beyond a limit, of those where one held; failed, "
                    "of the cases run)",
                ],
                lines,
            ),
        ]
    )
