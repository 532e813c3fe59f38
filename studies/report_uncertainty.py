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
from collections import defaultdict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from studies.report_rows import LIMIT_RTOL, _number, _table, beyond, force_scale, holds_limits

if TYPE_CHECKING:
    from studies.sampling import Distribution
    from studies.sweep import Study

#: Confidence level of the intervals.
CONFIDENCE = 0.95
#: Fewest rows of a group for a rank correlation.
MIN_ROWS_FOR_CORRELATION = 5
#: Heat-maps drawn at most (groups beyond are in the table only).
MAX_HEATMAPS = 12
#: Statuses of rows whose figures were computed (a ``failed`` row has none).
COMPUTED = ("ok", "infeasible")
#: Values of a ``choice`` listed in the sampled-inputs table; the rest are counted.
MAX_CHOICES_SHOWN = 8
#: Characters of one listed choice (a long list or table is cut, with "…").
MAX_CHOICE_CHARS = 40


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
        Cases that exceed it, and cases counted (computed rows of the group).
    probability : float
        ``exceeded / cases``.
    low, high : float
        The exact two-sided Clopper–Pearson interval at :data:`CONFIDENCE`.
    """

    group: str
    limit: str
    exceeded: int
    cases: int
    probability: float
    low: float
    high: float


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


def group_key(row: dict[str, Any], grid: list[str]) -> str:
    """``analysis:method`` and the row's grid values: the population a probability is of."""
    where = ", ".join(f"{c.removeprefix('mechanism.')}={row.get(c)}" for c in grid)
    return f"{row['analysis']}:{row['method']}" + (f" ({where})" if where else "")


def groups(rows: list[dict[str, Any]], grid: list[str]) -> dict[str, list[dict[str, Any]]]:
    """The computed rows by :func:`group_key`, in first-seen order."""
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("status") in COMPUTED:
            out[group_key(r, grid)].append(r)
    return dict(out)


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
    for key, members in groups(rows, grid).items():
        events: dict[str, list[bool | None]] = {
            "drive bounds (any actuator)": [beyond(r, "max_drive_violation") for r in members],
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
                _actuator_beyond(r, name, limits.get(r["case"], {}).get("drive", {}))
                for r in members
            ]
        events["internal-force bound"] = [beyond(r, "max_f_int_violation") for r in members]
        events["any limit, or infeasible"] = [not holds_limits(r) for r in members]
        for limit, flags in events.items():
            if any(f is None for f in flags) or not flags:
                continue
            k, n = sum(bool(f) for f in flags), len(flags)
            low, high = proportion_ci(k, n)
            out.append(Exceedance(key, limit, k, n, k / n, low, high))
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
            pairs = [
                (x, y)
                for x, y in ((_number(r.get(column)), _number(r.get(metric))) for r in members)
                if x is not None and y is not None
            ]
            xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
            if len(pairs) < MIN_ROWS_FOR_CORRELATION or len(set(xs)) < 2 or len(set(ys)) < 2:
                line.append(math.nan)
            else:
                line.append(float(spearmanr(xs, ys).statistic))
        out.append(line)
    return out


def _peak_metrics(rows: list[dict[str, Any]]) -> list[str]:
    drives = sorted({k for r in rows for k in r if k.startswith("peak_drive_")})
    extra = [
        m for m in ("peak_f_int", "duration") if any(_number(r.get(m)) is not None for r in rows)
    ]
    return [*drives, *extra]


def _common_bounds(
    metric: str, members: list[dict[str, Any]], limits: dict[str, dict[str, Any]]
) -> tuple[list[tuple[str, float]], str | None]:
    """The limit lines of a metric when every case has the same, else a note why none."""
    from studies.report_plots import bound_label, bound_of

    seen = {tuple(bound_of(metric, limits.get(r["case"], {}))) for r in members}
    if len(seen) == 1:
        return [(bound_label(kind, v), v) for kind, v in next(iter(seen))], None
    return [], "the limit differs between cases: not drawn"


def uncertainty_html(rows: list[dict[str, Any]], study: Study) -> str:
    """The report section of a sampling study (empty for a grid or zip study)."""
    from studies.report_plots import ecdf_plot, sensitivity_heatmap

    plan = study.sampling
    if plan is None:
        return ""
    limits = {c.case_id: c.limits for c in study.cases}
    grid = [c for c in study.paths if c not in study.sampled and c != "sample"]
    grid = [c for c in grid if len({repr(r.get(c)) for r in rows}) > 1]
    n_failed = sum(1 for r in rows if r.get("status") not in COMPUTED)
    parts = [
        "<h2>Uncertainty: sampled inputs</h2>",
        f"<p>Mode <code>{html.escape(plan.mode)}</code>, {plan.samples} samples"
        + (f" at each of {len(study.cases) // plan.samples} grid points" if grid else "")
        + f", seed {plan.seed}. "
        + " ".join(html.escape(n) for n in plan.notes)
        + "</p>",
        _table(
            ["input", "distribution"], [[d.path, describe_input(d)] for d in plan.distributions]
        ),
    ]
    found = exceedances(rows, grid, limits)
    parts += [
        "<h2>Probability of exceeding each limit</h2>",
        "<p>Per analysis and method: the fraction of the sampled cases whose motion exceeds "
        "the limit by more than the tolerance its status is set by, max(r × |bound|, "
        "1e-9 N) with r the row's <code>limits_rel_tol</code> (1e-9 for an inverse "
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
        + (f" {n_failed} rows failed and are not counted." if n_failed else "")
        + "</p>",
        _table(
            [
                "analysis:method",
                "limit",
                "exceeded",
                "cases",
                "probability",
                f"{100 * CONFIDENCE:.0f} % CI low",
                f"{100 * CONFIDENCE:.0f} % CI high",
            ],
            [[e.group, e.limit, e.exceeded, e.cases, e.probability, e.low, e.high] for e in found],
        ),
    ]
    by_group = groups(rows, grid)
    by_analysis: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for key, members in by_group.items():
        by_analysis[members[0]["analysis"]][key] = members
    for analysis, members_by in by_analysis.items():
        members = [r for m in members_by.values() for r in m]
        metrics = [m for m in _peak_metrics(members) if m != "duration"]
        if not metrics:
            continue
        bounds, notes = {}, {}
        for m in metrics:
            bounds[m], note = _common_bounds(m, members, limits)
            if note:
                notes[m] = note
        values = {
            key: {m: [v for r in ms if (v := _number(r.get(m))) is not None] for m in metrics}
            for key, ms in members_by.items()
        }
        title = f"ECDF of the peak forces: {analysis}"
        parts += [
            f"<h2>{html.escape(title)}</h2>",
            "<p>Fraction of the sampled cases whose peak is at most x; the dashed lines "
            "are the limits (a peak |drive| is bounded by the upper bound and by the "
            "magnitude of the lower one).</p>",
            _img(title, ecdf_plot(title, values, metrics, bounds, notes)),
        ]
    inputs = [c for c in study.sampled if any(_number(r.get(c)) is not None for r in rows)]
    if inputs:
        parts += [
            "<h2>Sensitivity: rank correlation with the sampled inputs</h2>",
            "<p>Spearman's ρ of each metric with each sampled input over the cases of a "
            "group: +1 the metric rises with the input, −1 it falls, 0 no monotone "
            "relation. With n cases, |ρ| below about 2/√n is indistinguishable from 0 "
            "(95 %). Blank: a constant column.</p>",
        ]
        table_rows, maps = [], 0
        for key, members in by_group.items():
            metrics = _peak_metrics(members)
            rho = rank_correlations(members, metrics, inputs)
            for m, line in zip(metrics, rho, strict=True):
                table_rows.append([key, m, len(members), *[_rho(v) for v in line]])
            if maps < MAX_HEATMAPS and any(math.isfinite(v) for line in rho for v in line):
                title = f"Spearman ρ: {key} (n = {len(members)})"
                parts.append(_img(title, sensitivity_heatmap(title, rho, metrics, inputs)))
                maps += 1
        parts.append(_table(["analysis:method", "metric", "n", *inputs], table_rows))
    return "".join(parts)


def _rho(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:+.3f}"


def _img(title: str, png: str) -> str:
    return f'<img alt="{html.escape(title)}" src="data:image/png;base64,{png}">'
