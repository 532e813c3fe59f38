"""The study report: ``report.html``, self-contained (plots embedded as PNG data).

This module assembles the page; the best strategy per metric is
:mod:`studies.report_rank`, the figures :mod:`studies.report_plots`, the
probabilities, ECDFs and rank correlations of a sampling study
:mod:`studies.report_uncertainty`.
"""

from __future__ import annotations

import html
import json
import platform
import shlex
from importlib import metadata
from typing import TYPE_CHECKING, Any

from studies.report_base import base_html
from studies.report_rank import (
    RANKED,
    TIE_RTOL,
    Ranking,
    best_strategies,
    ranked_metrics,
    ranking_html,
)
from studies.report_rows import LIMIT_RTOL, _number, _table, holds_limits, with_unit
from studies.wording import count

if TYPE_CHECKING:
    from studies.sweep import Study

__all__ = [
    "LIMIT_RTOL",
    "RANKED",
    "TIE_RTOL",
    "Ranking",
    "best_strategies",
    "holds_limits",
    "ranked_metrics",
    "render",
]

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


def metric_figures(
    rows: list[dict[str, Any]], paths: list[str], study: Study | None = None
) -> list[tuple[str, str]]:
    """(title, base64 PNG) of each metric against each swept column that varies.

    Rows that were computed are drawn — those beyond a limit too, beside the
    limit they break. In a sampling study only the grid columns are axes, and
    each point is the mean over the samples with a value, the others (failed,
    infeasible at rest) counted in the legend.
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
        # the means are over the cases with a value: every row is counted, a failed
        # case (one row, method '-') once for each method
        from studies.report_uncertainty import with_case_failures

        return metric_plots(with_case_failures(rows), columns, metrics, limits, averaged=True)
    return metric_plots(computed, columns, metrics, limits)


def friction_note(rows: list[dict[str, Any]]) -> str:
    """A paragraph on the rows whose friction fixed point did not converge, or ``""``.

    Per analysis and method: the rows with ``friction_not_converged`` above 0
    (of the rows of that strategy) and their samples in all. At those samples
    the forces are the fixed point's last iterate, not converged to
    ``[dynamics] friction_tol``; the rows' status is left as it is.
    """
    rows_of: dict[str, int] = {}
    hit: dict[str, list[int]] = {}
    for r in rows:
        key = f"{r['analysis']}:{r['method']}"
        n = _number(r.get("friction_not_converged"))
        if n is None:  # no motion computed (infeasible at rest, failed): nothing to say
            continue
        rows_of[key] = rows_of.get(key, 0) + 1
        if n > 0:
            hit.setdefault(key, []).append(int(n))
    if not hit:
        return ""
    lines = [
        f"{key}: {len(counts)} of the {rows_of[key]} rows with a motion, "
        f"{count(sum(counts), 'sample')} in all"
        for key, counts in hit.items()
    ]
    return (
        "<h2>Friction fixed point not converged</h2><p>"
        + html.escape(
            "Rows with samples where the friction–normal-load fixed point did not converge "
            "(summary column friction_not_converged): "
            + "; ".join(lines)
            + ". At those samples the forces are the iteration's last iterate, not converged "
            "to [dynamics] friction_tol within max_iter iterations; the rows' status is "
            "unchanged. More max_iter, or a looser friction_tol, may converge them."
        )
        + "</p>"
    )


def versions() -> dict[str, str]:
    """Installed versions of the packages that shape the results."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _written_by() -> str:
    """``Written <UTC> by posture-align <version>: <command line>`` (from Python: said so)."""
    from datetime import UTC, datetime

    from posture_align.version import version
    from studies.invocation import command_line

    line = command_line()
    run = (
        f"<code>{html.escape(shlex.join(line))}</code>"
        if line is not None
        else "from Python (no command line)"
    )
    when = datetime.now(UTC).isoformat(timespec="seconds")
    return f"<p>Written {when} by posture-align {html.escape(version())}: {run}.</p>"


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
    failed = [r for r in rows if r.get("status") != "ok"]
    grid: list[str] = []  # a sampling study's grid points are ranked one by one
    verdict, found = "", None
    if study is not None and study.sampling is not None:
        from studies.report_uncertainty import exceedances, grid_columns, with_case_failures
        from studies.report_verdict import study_verdict

        grid = grid_columns(study, rows)
        # the probabilities, once: the verdict and the uncertainty section both read them
        limits = {c.case_id: c.limits for c in study.cases}
        found = exceedances(with_case_failures(rows), grid, limits)
        verdict = study_verdict(rows, study, grid, found)
    parts = [
        f"<h1>Study {html.escape(name)}</h1>",
        f"<p>{count(len({r['case'] for r in rows}), 'case')}, {count(len(rows), 'row')}, "
        f"{len(failed)} not ok; run time {seconds:.1f} s (this invocation).</p>",
        _written_by(),
        _series_note(study),
        extra_html,
        base_html(study),
        verdict,
        ranking_html(rows, grid),
        friction_note(rows),
    ]
    if study is not None and study.sampling is not None:
        from studies.report_uncertainty import uncertainty_html

        parts.append(uncertainty_html(rows, study, found))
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
        "<p>Units in brackets; the same columns as <code>summary.csv</code>.</p>",
        _table([with_unit(c) for c in columns], [[r.get(c) for c in columns] for r in rows]),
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
