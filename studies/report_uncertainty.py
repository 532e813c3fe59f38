"""The report of a sampling study: how likely each limit is broken, and what drives it.

Per analysis, method (and grid point, when the sweep has grid keys too):

- the empirical probability that a case exceeds each limit — any drive bound,
  each actuator's drive bound (its own ``drive_excess_<actuator>``), the internal-force
  bound, and any limit or an infeasible allocation — with its exact
  (Clopper–Pearson) confidence interval;
- the ECDFs of the peak drives and the peak internal force, the limits drawn;
- Spearman's rank correlation of each metric with each sampled input.

Everything is computed from the summary rows (their ``status``,
``max_drive_violation``, ``max_f_int_violation`` and peak columns) and the
cases' resolved limits; no time series is read.
"""

from __future__ import annotations

import html
import json
import math
import re
from collections import Counter, defaultdict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from studies.report_rows import (
    LIMIT_RTOL,
    _number,
    _table,
    beyond,
    force_scale,
    grid_point,
    holds_limits,
)
from studies.report_sensitivity import (
    MAX_HEATMAPS,
    MIN_ROWS_FOR_CORRELATION,
    rank_correlations,
    sensitivity_section,
)
from studies.wording import count, verb

if TYPE_CHECKING:
    from studies.sampling import Distribution
    from studies.sweep import Study

__all__ = [
    "CONFIDENCE",
    "MAX_HEATMAPS",
    "MIN_ROWS_FOR_CORRELATION",
    "Exceedance",
    "describe_input",
    "exceedances",
    "groups",
    "proportion_ci",
    "rank_correlations",
    "uncertainty_html",
]

#: Confidence level of the intervals.
CONFIDENCE = 0.95
#: Statuses of rows whose figures were computed (a ``failed`` row has none).
COMPUTED = ("ok", "infeasible")
#: Values of a ``choice`` listed in the sampled-inputs table; the rest are counted.
MAX_CHOICES_SHOWN = 8
#: Characters of one listed choice (a long list or table is cut, with "…").
MAX_CHOICE_CHARS = 40
#: Characters of the error quoted for the cases without a value.
MAX_ERROR_CHARS = 120


@dataclass(frozen=True)
class Exceedance:
    """How often the cases of one group exceed one limit.

    Attributes
    ----------
    group : str
        ``analysis:method``, with the grid values when the sweep has grid keys.
    limit : str
        Which limit: ``drive bounds (any actuator)``, ``drive bound <actuator>``,
        ``internal-force bound``, ``any limit, or infeasible``.
    exceeded, cases : int
        Cases that exceed it, and cases counted: the computed rows of the group
        that have a value for this limit.
    probability : float
        ``exceeded / cases``.
    low, high : float
        The exact two-sided Clopper–Pearson interval at :data:`CONFIDENCE`.
    without_value : int
        Computed rows of the group with no value for this limit (an allocation
        infeasible at rest has no forces): not in ``cases``, counted in
        ``any limit, or infeasible``.
    at_most, at_most_high : float
        With the rows without a value counted as exceeding:
        ``(exceeded + without_value) / (cases + without_value)`` and the upper
        end of its interval — the most the data allow; equal to
        ``probability`` and ``high`` when every row has a value.
    """

    group: str
    limit: str
    exceeded: int
    cases: int
    probability: float
    low: float
    high: float
    without_value: int = 0
    at_most: float = math.nan
    at_most_high: float = math.nan


def proportion_ci(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper–Pearson) confidence interval of a binomial proportion k / n.

    It covers the true probability in at least ``confidence`` of repeated
    studies, whatever the probability (it is conservative); with k = 0 its
    upper end is 1 − (α/2)^(1/n) (≈ 3.7 / n at 95 %).
    """
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


def _peak_verdict(row: dict[str, Any], name: str, pair: list[float] | None) -> bool | None:
    """What the peak |drive| alone says: beyond both bound magnitudes, within both, or None."""
    peak = _number(row.get(f"peak_drive_{name}"))
    if peak is None or pair is None:
        return None
    tol = LIMIT_RTOL * force_scale(row)
    small, large = sorted((abs(pair[0]), abs(pair[1])))
    if peak > large + tol:
        return True
    if peak <= small + tol:
        return False
    return None


def _actuator_beyond(row: dict[str, Any], name: str, drive: dict[str, list[float]]) -> bool | None:
    """Whether the actuator's drive left its bounds; None when the summary cannot tell.

    Rows with ``drive_excess_<actuator>`` (the actuator's own largest excess
    over either bound, N) answer directly. For rows without it (older
    studies): the summary has the peak |drive| and the largest excess of any drive
    (``max_drive_violation``, v). A peak above both bound magnitudes is
    beyond, below both within. Between them (an asymmetric pair, the peak p
    above the smaller magnitude b) the sign decides: had the peak been on the
    side of b, the excess would be p − b, so v < p − b means it was on the
    other side, within; and when every other actuator is within by these two
    rules, v is this actuator's excess (beyond iff v > 0). Otherwise None.
    """
    if _number(row.get(f"drive_excess_{name}")) is not None:  # its own largest excess, N
        return beyond(row, f"drive_excess_{name}")
    v = _number(row.get("max_drive_violation"))
    verdict = _side_verdict(row, name, drive.get(name), v)
    if verdict is not None or v is None or drive.get(name) is None:
        return verdict
    others = [n for n in drive if n != name and f"peak_drive_{n}" in row]
    if all(_side_verdict(row, n, drive[n], v) is False for n in others):
        return beyond(row, "max_drive_violation")
    return None


def _side_verdict(
    row: dict[str, Any], name: str, pair: list[float] | None, v: float | None
) -> bool | None:
    """The peak's verdict, or within when the largest excess rules out the near side."""
    verdict = _peak_verdict(row, name, pair)
    peak = _number(row.get(f"peak_drive_{name}"))
    if verdict is not None or pair is None or v is None or peak is None:
        return verdict
    if v < peak - min(abs(pair[0]), abs(pair[1])) - LIMIT_RTOL * force_scale(row):
        return False
    return None


def describe_input(d: Distribution) -> str:
    """A sampled input's distribution as the report lists it.

    A ``choice`` lists its values with their probabilities (``choice of 3:
    0.00275 (p = 0.2), 0.004 (p = 0.3), 0.0055 (p = 0.5)``; ``equally likely``
    when all are), at most :data:`MAX_CHOICES_SHOWN` values, each cut to
    :data:`MAX_CHOICE_CHARS` characters; any other distribution as
    :meth:`~studies.sampling.Distribution.describe` writes it.
    """
    if d.kind != "choice":
        return d.describe()
    equal = bool(np.allclose(d.weights, d.weights[0], rtol=1e-12, atol=0.0))
    shown = [
        _choice_text(v) + ("" if equal else f" (p = {w:.3g})")
        for v, w in zip(d.choices[:MAX_CHOICES_SHOWN], d.weights, strict=False)
    ]
    rest = len(d.choices) - len(shown)
    if rest:
        shown.append(f"… {rest} more")
    return (
        f"choice of {len(d.choices)}"
        + (", equally likely" if equal else "")
        + ": "
        + (", ".join(shown))
    )


def _choice_text(v: Any) -> str:
    if isinstance(v, float):
        text = f"{v:.6g}"
    elif isinstance(v, str):
        text = v
    else:
        text = json.dumps(v, default=str)
    return text if len(text) <= MAX_CHOICE_CHARS else text[: MAX_CHOICE_CHARS - 1] + "…"


def grid_columns(study: Study, rows: list[dict[str, Any]]) -> list[str]:
    """The grid keys of a sampling study that vary among ``rows`` (each grid point a group)."""
    grid = [c for c in study.paths if c not in study.sampled and c != "sample"]
    return [c for c in grid if len({repr(r.get(c)) for r in rows}) > 1]


def group_key(row: dict[str, Any], grid: list[str]) -> str:
    """``analysis:method`` and the row's grid values: the population a probability is of."""
    where = grid_point(grid, row)
    return f"{row['analysis']}:{row['method']}" + (f" ({where})" if where else "")


def groups(
    rows: list[dict[str, Any]], grid: list[str], computed: bool = True
) -> dict[str, list[dict[str, Any]]]:
    """The rows by :func:`group_key`, in first-seen order: the computed ones, or all."""
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if not computed or r.get("status") in COMPUTED:
            out[group_key(r, grid)].append(r)
    return dict(out)


#: The one drive bound a rest check's message names (``(limits.drive.2z)``).
_REST_BOUND = re.compile(r"\((?:see )?limits\.drive\.([^)\s]+)\)")
#: What a rest check's message says (planner.stage): the platform is not held still.
_AT_REST = ("at rest", "hold the platform")


def broken_limit(row: dict[str, Any]) -> str | None:
    """The one limit an infeasible row broke at rest, when the row names one (its path).

    A plan the machine cannot even hold still has no motion and so no metrics;
    its ``broken_limit`` column names the limit every motion breaks
    (``limits.drive.2z``, ``limits.internal_force``), as its error does
    (``drive 2z = 1830.61 N at rest is outside [-4000, 1745] N
    (limits.drive.2z)``): a known breach of it. An empty cell: no single limit
    is to blame. A row without the column (a summary written before it) is
    read from the error's text, drives only, where a drive named beside the
    internal-force bound (a ``free`` plan: the drive or that bound would
    break) is no single breach either.
    """
    if row.get("status") != "infeasible" or _number(row.get("max_drive_violation")) is not None:
        return None
    if "broken_limit" in row:  # the planner's own word
        return str(row.get("broken_limit") or "") or None
    error = str(row.get("error") or "")
    if "(limits.internal_force" in error or not any(w in error for w in _AT_REST):
        return None
    found = _REST_BOUND.findall(error)
    return f"limits.drive.{found[0]}" if len(set(found)) == 1 else None


def rest_breach(row: dict[str, Any]) -> str | None:
    """The actuator whose bound an infeasible row broke at rest (:func:`broken_limit`)."""
    limit = broken_limit(row) or ""
    return limit.removeprefix("limits.drive.") if limit.startswith("limits.drive.") else None


def with_case_failures(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` with a case that failed whole (one row, method ``-``) given to each method.

    Such a case has one row per analysis; each method of that analysis (as
    the other rows give them) gets a copy, so that it is a case without a
    value of every method, not a group of its own.
    """
    methods: dict[str, list[str]] = {}
    for r in rows:
        if r.get("method") not in (None, "-"):
            methods.setdefault(str(r.get("analysis")), [])
            if r["method"] not in methods[str(r.get("analysis"))]:
                methods[str(r.get("analysis"))].append(r["method"])
    out = []
    for r in rows:
        listed = methods.get(str(r.get("analysis")))
        if r.get("method") in (None, "-") and listed:
            out += [{**r, "method": m} for m in listed]
        else:
            out.append(r)
    return out


def exceedances(
    rows: list[dict[str, Any]], grid: list[str], limits: dict[str, dict[str, Any]]
) -> list[Exceedance]:
    """The probability of exceeding each limit, per group, with its interval.

    A case exceeds a limit when its excess is beyond it by
    :func:`studies.report_rows.beyond`: above 0 for a row with
    ``limits_rel_tol`` (its excesses are the limits check's, at 1e-9 for an
    inverse dynamics and the plan's ``violation_tol`` for a plan, so they agree
    with the row's status), above ``LIMIT_RTOL`` × the row's largest force for
    an older summary; an excess that is not finite always. An actuator's own
    bound is listed only when every row of the group tells (see
    :func:`_actuator_beyond`).
    """
    out = []
    for key, members in groups(rows, grid, computed=False).items():
        # limit -> (the row's verdict, whether the row has a value for it); a failed row
        # has none; an infeasible one that names the bound it broke at rest has that
        breach = [rest_breach(r) for r in members]
        failed = [r.get("status") not in COMPUTED for r in members]
        events: dict[str, list[tuple[bool | None, bool]]] = {
            "drive bounds (any actuator)": [
                (True, True)
                if b
                else (beyond(r, "max_drive_violation"), _has_value(r, "max_drive_violation"))
                for r, b in zip(members, breach, strict=True)
            ],
        }
        names = sorted(
            {
                k.removeprefix("peak_drive_")
                for r in members
                for k in r
                if k.startswith("peak_drive_")
            }
        )
        for name in names:
            events[f"drive bound {name}"] = [
                (True, True)
                if b == name
                else (
                    _actuator_beyond(r, name, limits.get(r["case"], {}).get("drive", {})),
                    _has_value(r, f"drive_excess_{name}", f"peak_drive_{name}"),
                )
                for r, b in zip(members, breach, strict=True)
            ]
        events["internal-force bound"] = [
            (True, True)
            if broken_limit(r) == "limits.internal_force"
            else (beyond(r, "max_f_int_violation"), _has_value(r, "max_f_int_violation"))
            for r in members
        ]
        events["any limit, or infeasible"] = [(not holds_limits(r), True) for r in members]
        for limit, verdicts in events.items():
            # a failed row's values, if any, are not a result: a case without a value
            verdicts = [(None, False) if f else v for v, f in zip(verdicts, failed, strict=True)]
            found = _exceedance(key, limit, verdicts)
            if found is not None:
                out.append(found)
    return out


def _has_value(row: dict[str, Any], *keys: str) -> bool:
    """Whether the row has a number in any of ``keys`` (a row infeasible at rest has none)."""
    return any(_number(row.get(k)) is not None for k in keys)


def _exceedance(
    group: str, limit: str, verdicts: list[tuple[bool | None, bool]]
) -> Exceedance | None:
    """One limit's line from each row's (verdict, has a value).

    The rows without a value are left out of ``cases`` and counted in
    ``without_value``; a row with a value the summary cannot decide on (an
    older summary, see :func:`_actuator_beyond`) leaves the line out. When no
    row has a value the probability and its interval are NaN (nothing to
    estimate from) and ``at_most`` is 1.
    """
    known = [bool(f) for f, has in verdicts if has and f is not None]
    if any(has and f is None for f, has in verdicts) or not verdicts:
        return None
    k, n, m = sum(known), len(known), len(verdicts) - len(known)
    low, high = proportion_ci(k, n) if n else (math.nan, math.nan)
    at_most_high = proportion_ci(k + m, n + m)[1] if m else high
    p = k / n if n else math.nan
    return Exceedance(group, limit, k, n, p, low, high, m, (k + m) / (n + m), at_most_high)


def _peak_metrics(rows: list[dict[str, Any]]) -> list[str]:
    drives = sorted({k for r in rows for k in r if k.startswith("peak_drive_")})
    extra = [
        m for m in ("peak_f_int", "duration") if any(_number(r.get(m)) is not None for r in rows)
    ]
    return [*drives, *extra]


def uncertainty_html(
    rows: list[dict[str, Any]], study: Study, found: list[Exceedance] | None = None
) -> str:
    """The report section of a sampling study (empty for a grid or zip study).

    ``found``: :func:`exceedances` of these rows, when the caller has them.
    """
    from studies.dataset import summary_unit
    from studies.report_ecdf import ecdf_curves, ecdf_section

    plan = study.sampling
    if plan is None:
        return ""
    limits = {c.case_id: c.limits for c in study.cases}
    grid = grid_columns(study, rows)
    n_failed = sum(1 for r in rows if r.get("status") not in COMPUTED)
    points = list(dict.fromkeys(grid_point(grid, r) for r in rows)) if grid else []
    parts = [
        "<h2>Uncertainty: sampled inputs</h2>",
        f"<p>Mode <code>{html.escape(plan.mode)}</code>, {count(plan.samples, 'sample')}"
        + (
            f" at each of {len(study.cases) // plan.samples} grid points "
            f"({html.escape('; '.join(points))})"
            if grid
            else ""
        )
        + f", seed {plan.seed}. "
        + " ".join(html.escape(n) for n in plan.notes)
        + "</p>",
        _table(
            ["input", "unit", "distribution"],
            [[d.path, summary_unit(d.path), describe_input(d)] for d in plan.distributions],
        ),
    ]
    rows = with_case_failures(rows)
    found = exceedances(rows, grid, limits) if found is None else found
    parts += [
        "<h2>Probability of exceeding each limit</h2>",
        "<p>Per analysis and method: the fraction of the sampled cases whose motion exceeds "
        "the limit by more than the tolerance its status is set by, max(r × m, 1e-9 N), "
        "m a drive's larger bound magnitude max(|lower|, |upper|) (the internal force's "
        "bound), r the row's <code>limits_rel_tol</code> (1e-9 for an inverse "
        "dynamics, max(1e-9, <code>[plan] violation_tol</code>) for a plan; an excess that "
        "is not a finite number always counts), "
        "with its exact "
        f"Clopper–Pearson {100 * CONFIDENCE:.0f} % confidence interval — the true "
        "probability of the population the inputs are drawn from lies in it in at least "
        f"{100 * CONFIDENCE:.0f} % of such studies. With 0 of n exceeded the upper end "
        "(≈ 3.7/n) is what the study can promise; more samples narrow it. The "
        "interval assumes independent draws (mode <code>random</code>); for <code>lhs</code> "
        "and <code>sobol</code> it is usually conservative (docs/study.md). "
        "'any limit, or infeasible' counts a row that is not "
        "<code>ok</code>: a limit-aware allocation that cannot hold the limits too. An "
        "actuator's own bound counts the cases whose <code>drive_excess_&lt;actuator&gt;</code> "
        "(its largest excess over either bound) is above that tolerance."
        + (
            f" {n_failed} rows failed: each is a case without a value (not counted as "
            "within any limit)."
            if n_failed
            else ""
        )
        + " An infeasible plan whose error names the one drive bound it cannot hold "
        "still within counts as exceeding that bound."
        + "</p>",
        exceedance_table(found),
        without_value_note(groups(rows, grid, computed=False), found),
    ]
    for analysis in dict.fromkeys(str(r["analysis"]) for r in rows):
        of_analysis = [r for r in rows if r.get("analysis") == analysis]
        metrics = [m for m in _peak_metrics(of_analysis) if m != "duration"]
        if metrics:
            curves = ecdf_curves(of_analysis, lambda r: group_key(r, grid), metrics, limits)
            parts += ecdf_section(analysis, curves, metrics)
    inputs = [c for c in study.sampled if any(_number(r.get(c)) is not None for r in rows)]
    if inputs:
        every: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            every[group_key(r, grid)].append(r)
        parts += sensitivity_section(dict(every), inputs, _peak_metrics)
    return "".join(parts)


def exceedance_table(found: list[Exceedance]) -> str:
    """The probability table: a line per group and limit.

    A limit some rows have no value for gives its estimate over the rows with
    one, the count of those without, and the probability with them counted
    as exceeding, with the upper end of its interval.
    """
    pct = f"{100 * CONFIDENCE:.0f} %"
    return _table(
        [
            "analysis:method",
            "limit",
            "exceeded",
            "cases with a value",
            "probability",
            f"{pct} CI low",
            f"{pct} CI high",
            "cases without a value",
            "probability, those counted as exceeding",
            f"its {pct} CI high",
        ],
        [
            [
                e.group,
                e.limit,
                e.exceeded,
                e.cases,
                _finite(e.probability),
                _finite(e.low),
                _finite(e.high),
                e.without_value or "",
                e.at_most if e.without_value else "",
                e.at_most_high if e.without_value else "",
            ]
            for e in found
        ],
    )


def without_value_note(by_group: dict[str, list[dict[str, Any]]], found: list[Exceedance]) -> str:
    """A paragraph per group some of whose rows have no value for a limit: how many, and why."""
    lines = []
    for key, members in by_group.items():
        if not any(e.without_value for e in found if e.group == key):
            continue
        missing = [
            r
            for r in members
            if not (_has_value(r, "max_drive_violation") and _has_value(r, "max_f_int_violation"))
        ]
        m = len(missing)
        statuses = ", ".join(
            f"{c} {s}" for s, c in sorted(Counter(str(r.get("status")) for r in missing).items())
        )
        error = next((str(r["error"]) for r in missing if r.get("error")), "")
        if len(error) > MAX_ERROR_CHARS:
            error = error[: MAX_ERROR_CHARS - 1] + "…"
        lines.append(
            f"{key}: {m} of {len(members)} cases {verb(m, 'has', 'have')} no value ({statuses}"
            + (f"; e.g. “{error}”" if error else "")
            + "). Each limit's line estimates over the cases with a value; "
            "the last two columns count the others as exceeding it — the most the data allow, "
            "since a case without a value may have broken any limit; 'any limit, or infeasible' "
            "counts them."
        )
    return "".join(f"<p><strong>{html.escape(t)}</strong></p>" for t in lines)


def _finite(v: float) -> float | str:
    """A number for the table, or "—" where there is nothing to estimate from (NaN)."""
    return v if math.isfinite(v) else "—"
