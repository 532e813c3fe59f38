"""The study report: ``report.html``, self-contained (plots embedded as PNG data).

This module ranks the strategies and assembles the page; the figures are
:mod:`studies.report_plots`, the probabilities, ECDFs and rank correlations of
a sampling study :mod:`studies.report_uncertainty`.
"""

from __future__ import annotations

import html
import json
import platform
from collections import defaultdict
from importlib import metadata
from typing import TYPE_CHECKING, Any

from studies.report_rows import LIMIT_RTOL, _number, _table, holds_limits

if TYPE_CHECKING:
    from studies.sweep import Study

__all__ = ["LIMIT_RTOL", "TIE_RTOL", "best_strategies", "holds_limits", "ranked_metrics", "render"]

#: Metrics where lower is better, shown in the plots and the best-strategy table, besides
#: one ``peak_drive_<actuator>`` per actuator of the machine. Wall time is never ranked:
#: it measures the machine the study ran on, not the strategy.
RANKED = ("peak_f_int", "duration")
#: Two means within TIE_RTOL of each other (relative) are a tie, reported as one.
TIE_RTOL = 1e-6
PACKAGES = (
    "posture-align",
    "numpy",
    "scipy",
    "pydantic",
    "qpsolvers",
    "osqp",
    "toppra",
    "casadi",
    "dask",
    "distributed",
    "pyarrow",
    "matplotlib",
)


def ranked_metrics(rows: list[dict[str, Any]]) -> list[str]:
    """The metrics to plot and rank: each actuator's peak drive, then :data:`RANKED`."""
    drives = sorted({k for r in rows for k in r if k.startswith("peak_drive_")})
    return [*drives, *RANKED]


def metric_figures(
    rows: list[dict[str, Any]], paths: list[str], study: Study | None = None
) -> list[tuple[str, str]]:
    """(title, base64 PNG) of each metric against each swept column that varies.

    Rows that were computed are drawn — those beyond a limit too, beside the
    limit they break. In a sampling study only the grid columns are axes, and
    each point is the mean over the samples.
    """
    from studies.report_plots import metric_plots

    computed = [r for r in rows if r.get("status") in ("ok", "infeasible")]
    metrics = [
        m for m in ranked_metrics(computed) if any(_number(r.get(m)) is not None for r in computed)
    ]
    if not computed or not metrics:
        return []
    limits = {c.case_id: c.limits for c in study.cases} if study is not None else {}
    sampled = study is not None and study.sampling is not None
    columns = paths
    if sampled and study is not None:
        columns = [c for c in paths if c not in study.sampled and c != "sample"]
    return metric_plots(computed, columns, metrics, limits, averaged=sampled)


def _tied(values: dict[str, float]) -> list[str]:
    """The keys whose value is within TIE_RTOL of the smallest (relative to its size)."""
    low = min(values.values())
    tol = TIE_RTOL * max(abs(low), 1e-300)
    return sorted(k for k, v in values.items() if v - low <= tol)


def best_strategies(rows: list[dict[str, Any]]) -> list[tuple[str, str, float, int, int]]:
    """Per metric: (metric, best strategies, their mean, cases they are best in, cases).

    Only rows that hold every limit (:func:`holds_limits`) are ranked, so a
    strategy that breaks a limit is never crowned. Strategies whose means are
    within :data:`TIE_RTOL` are a tie and listed together ("dc = wpinv"); a
    case counts for a strategy when it is within TIE_RTOL of that case's best.
    Lower is better.
    """
    eligible = [r for r in rows if holds_limits(r)]
    out = []
    for metric in ranked_metrics(eligible):
        by_strategy: dict[str, list[float]] = defaultdict(list)
        by_case: dict[str, dict[str, float]] = defaultdict(dict)
        for r in eligible:
            y = _number(r.get(metric))
            if y is None:
                continue
            s = f"{r['analysis']}:{r['method']}"
            by_strategy[s].append(y)
            by_case[r["case"]][s] = y
        if not by_strategy:
            continue
        means = {s: sum(v) / len(v) for s, v in by_strategy.items()}
        best = _tied(means)
        wins = sum(1 for vals in by_case.values() if set(best) & set(_tied(vals)))
        out.append((metric, " = ".join(best), means[best[0]], wins, len(by_case)))
    return out


def versions() -> dict[str, str]:
    """Installed versions of the packages that shape the results."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _series_note(study: Study | None) -> str:
    """A paragraph on the time series the dataset holds, when not all of them."""
    from studies.series_select import describe

    text = describe(study.series) if study is not None else ""
    return f"<p>{html.escape(text)}</p>" if text else ""


def render(
    name: str,
    rows: list[dict[str, Any]],
    columns: list[str],
    paths: list[str],
    source: dict[str, Any],
    seconds: float,
    extra_html: str = "",
    study: Study | None = None,
) -> str:
    """The whole report as one HTML string.

    Given the ``study``, the force plots draw each case's limits and a
    sampling study gets its uncertainty section (probabilities of exceeding
    each limit, ECDFs, rank correlations).
    """
    plots = metric_figures(rows, paths, study)
    best = best_strategies(rows)
    failed = [r for r in rows if r.get("status") != "ok"]
    breaking = sum(1 for r in rows if r.get("status") == "ok" and not holds_limits(r))
    parts = [
        f"<h1>Study {html.escape(name)}</h1>",
        f"<p>{len({r['case'] for r in rows})} cases, {len(rows)} rows, "
        f"{len(failed)} not ok; run time {seconds:.1f} s (this invocation).</p>",
        _series_note(study),
        extra_html,
        "<h2>Best strategy per metric</h2>",
        "<p>Lower is better; the mean over the cases where the strategy ran without error "
        "<em>and held every drive and internal-force limit</em> (within the tolerance "
        "its status is set by: max(r × |bound|, 1e-9 N), r the row's "
        "<code>limits_rel_tol</code>, 1e-9 for an inverse dynamics and the plan's "
        "<code>violation_tol</code> for a plan; in a summary without that column an "
        f"excess below {LIMIT_RTOL:g} of the row's largest force). Means within a relative "
        f"{TIE_RTOL:g} are a tie, listed as <code>a = b</code>. Wall time is not ranked."
        + (f" {breaking} rows break a limit and are not ranked." if breaking else "")
        + "</p>",
        _table(
            ["metric", "best strategy (ties joined by =)", "mean", "cases it is best in", "cases"],
            [list(b) for b in best],
        ),
    ]
    if study is not None and study.sampling is not None:
        from studies.report_uncertainty import uncertainty_html

        parts.append(uncertainty_html(rows, study))
    for title, png in plots:
        parts += [
            f"<h2>{html.escape(title)}</h2>",
            f'<img alt="{html.escape(title)}" src="data:image/png;base64,{png}">',
        ]
    if failed:
        parts += [
            "<h2>Rows not ok</h2>",
            _table(
                ["case", "analysis", "method", "status", "error"],
                [[r["case"], r["analysis"], r["method"], r["status"], r["error"]] for r in failed],
            ),
        ]
    parts += [
        "<h2>Summary</h2>",
        _table(columns, [[r.get(c) for c in columns] for r in rows]),
        "<h2>Study configuration</h2>",
        f"<pre>{html.escape(json.dumps(source, indent=2, default=str))}</pre>",
        "<h2>Versions</h2>",
        _table(["package", "version"], [[k, v] for k, v in versions().items()]),
    ]
    style = (
        "body{font-family:sans-serif;margin:2em;max-width:1400px}"
        "table{border-collapse:collapse;font-size:12px}"
        "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
        "img{max-width:100%}pre{background:#f6f6f6;padding:1em}"
    )
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(name)}"
        f"</title><style>{style}</style></head><body>{''.join(parts)}</body></html>\n"
    )
