"""The sensitivity part of a sampling study's report: Spearman's ρ of each metric with each input.

ρ of a metric is computed over the cases of a group that have a value of it
(an allocation infeasible at rest has no forces, a failed row none at all):
the table and each heat-map give the n actually used and how many cases
were left out, and why, so |ρ| can be read against 2/√n of that n.
"""

from __future__ import annotations

import html
import math
from collections import Counter
from typing import Any

from studies.report_rows import _number, _table, holds_limits

#: Fewest rows of a group for a rank correlation.
MIN_ROWS_FOR_CORRELATION = 5
#: Heat-maps drawn at most (groups beyond are in the table only).
MAX_HEATMAPS = 12
#: The 0/1 column correlated beside the metrics: 1 where a case holds every limit.
HOLDS = "holds every limit (1/0)"


def _pairs(members: list[dict[str, Any]], metric: str, column: str) -> list[tuple[float, float]]:
    """(input, metric) of each row with a finite number in both."""
    out = []
    for r in members:
        x, y = _number(r.get(column)), _number(r.get(metric))
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y):
            out.append((x, y))
    return out


def rank_correlations(
    members: list[dict[str, Any]], metrics: list[str], inputs: list[str]
) -> list[list[float]]:
    """Spearman's ρ of each metric (rows) with each sampled input (columns).

    NaN where either column is constant, or fewer than
    :data:`MIN_ROWS_FOR_CORRELATION` rows have both numbers.
    """
    from scipy.stats import spearmanr

    out = []
    for metric in metrics:
        line = []
        for column in inputs:
            pairs = _pairs(members, metric, column)
            xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
            if len(pairs) < MIN_ROWS_FOR_CORRELATION or len(set(xs)) < 2 or len(set(ys)) < 2:
                line.append(math.nan)
            else:
                line.append(float(spearmanr(xs, ys).statistic))
        out.append(line)
    return out


def correlation_counts(
    members: list[dict[str, Any]], metrics: list[str], inputs: list[str]
) -> list[list[int]]:
    """The rows each ρ of :func:`rank_correlations` is over: shape (len(metrics), len(inputs))."""
    return [[len(_pairs(members, m, c)) for c in inputs] for m in metrics]


def n_text(counts: list[int]) -> str:
    """``12``, or ``10–12`` when the inputs of one metric are over different rows."""
    lo, hi = min(counts), max(counts)
    return f"{lo}" if lo == hi else f"{lo}–{hi}"


def left_out_text(members: list[dict[str, Any]], metric: str, used: int) -> str:
    """``4 of 16 (4 infeasible: no value)``, or ``""`` when every case is used."""
    if used >= len(members):
        return ""
    missing = Counter(
        str(r.get("status"))
        for r in members
        if (v := _number(r.get(metric))) is None or not math.isfinite(v)
    )
    why = ", ".join(f"{n} {s}" for s, n in sorted(missing.items()))
    return f"{len(members) - used} of {len(members)}" + (f" ({why}: no value)" if why else "")


def sensitivity_section(
    by_group: dict[str, list[dict[str, Any]]], inputs: list[str], metrics_of: Any
) -> list[str]:
    """The HTML of the sensitivity part: heat-maps (at most :data:`MAX_HEATMAPS`) and the table.

    Parameters
    ----------
    by_group : dict
        Group label → all its rows, whatever their status (the cases a ρ
        leaves out are counted against them).
    inputs : list of str
        The sampled input columns.
    metrics_of : callable
        Rows → the metric columns to correlate.
    """
    from studies.report_plots import sensitivity_heatmap

    parts = [
        "<h2>Sensitivity: rank correlation with the sampled inputs</h2>",
        "<p>Spearman's ρ of each metric with each sampled input over the cases of a "
        "group that have a value of the metric: +1 the metric rises with the input, −1 it "
        "falls, 0 no monotone relation. n is the number of cases ρ is over; with n cases, "
        "|ρ| below about 2/√n is indistinguishable from 0 (95 %). A case without a value "
        "(infeasible at rest, failed) is left out and counted under 'cases left out': ρ "
        "then describes the cases that have one, which need not be like the others. "
        f"'{HOLDS}' is 1 for a case that is ok within every limit, 0 otherwise (infeasible, "
        "failed, beyond a bound); its ρ tells which inputs decide that. "
        "Blank: a constant column, or fewer than "
        f"{MIN_ROWS_FOR_CORRELATION} cases.</p>",
    ]
    table_rows, maps, notes = [], 0, []
    for key, members in by_group.items():
        metrics = metrics_of(members)
        notes += constant_where_valued(key, members, metrics, inputs)
        held = [1.0 if holds_limits(r) else 0.0 for r in members]
        if len(set(held)) > 1:  # which inputs decide whether a case holds its limits at all
            members = [{**r, HOLDS: h} for r, h in zip(members, held, strict=True)]
            metrics = [*metrics, HOLDS]
        rho = rank_correlations(members, metrics, inputs)
        counts = correlation_counts(members, metrics, inputs)
        used = [min(c) for c in counts]
        for m, line, c in zip(metrics, rho, counts, strict=True):
            table_rows.append(
                [key, m, n_text(c), left_out_text(members, m, min(c)), *[_rho(v) for v in line]]
            )
        if maps < MAX_HEATMAPS and any(math.isfinite(v) for line in rho for v in line):
            title = heatmap_title(key, used, len(members))
            png = sensitivity_heatmap(title, rho, metrics, inputs, used)
            parts.append(f'<img alt="{html.escape(title)}" src="data:image/png;base64,{png}">')
            maps += 1
    parts.append(_table(["analysis:method", "metric", "n", "cases left out", *inputs], table_rows))
    if notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")
    return parts


def constant_where_valued(
    key: str, members: list[dict[str, Any]], metrics: list[str], inputs: list[str]
) -> list[str]:
    """A note for each input that is one value over the cases with a value, not over all.

    Its ρ is blank (a constant column), yet it may be what decides whether a
    case has a value at all: every case with other values of it has none.
    """
    valued = [
        r
        for r in members
        if any((v := _number(r.get(m))) is not None and math.isfinite(v) for m in metrics)
    ]
    out = []
    for column in inputs:
        seen = {_number(r.get(column)) for r in valued} - {None}
        every = {_number(r.get(column)) for r in members} - {None}
        if len(seen) == 1 and len(every) > 1:
            (value,) = seen
            others = sum(_number(r.get(column)) != value for r in members)
            out.append(
                f"{key}: {column} is {value:.6g} in every case with a value, and other values "
                f"only in cases without one ({others} of {len(members)}): its ρ is blank, yet "
                "it may decide whether a case has a value at all"
            )
    return out


def heatmap_title(key: str, used: list[int], cases: int) -> str:
    """``Spearman ρ: dc (n = 12 of 16: 4 without a value)``; ``(n = 16)`` when all are used."""
    n = n_text(used) if used else "0"
    if not used or min(used) >= cases:
        return f"Spearman ρ: {key} (n = {n})"
    if min(used) == max(used):
        return f"Spearman ρ: {key} (n = {n} of {cases}: {cases - used[0]} without a value)"
    return f"Spearman ρ: {key} (n = {n} of {cases} by metric: the others without a value)"


def _rho(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:+.3f}"
