"""The study report's figures: metrics against the swept values, ECDFs, sensitivity heat-maps.

Every figure has units on both axes, draws the limits where the metric is a
force, and keeps many lines apart by colour, line style and marker together
(:func:`line_style`); the legend sits beside the axes, never over the data.
matplotlib is imported lazily (:func:`studies.plots._pyplot`).
"""

from __future__ import annotations

import base64
import io
import math
from collections import defaultdict
from typing import Any

from studies.plots import _pyplot
from studies.report_rows import grid_point

#: The unit of a study column that is not a case-file field (a sampling study's index).
_COLUMN_UNITS = {"sample": "index"}
_COLOURS = 10
_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P")


def png(fig: Any) -> str:
    """The figure as base64 PNG, cropped to what it draws (legends outside included)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def line_style(i: int) -> dict[str, Any]:
    """The i-th line's colour, line style and marker, each cycling on its own.

    10 colours, 4 line styles and 6 markers: the first 60 lines differ in the
    three together, and two lines that coincide still show both (a dashed
    line over a solid one).
    """
    return {
        "color": f"C{i % _COLOURS}",
        "linestyle": _STYLES[i % len(_STYLES)],
        "marker": _MARKERS[i % len(_MARKERS)],
    }


def unit_of(column: str) -> str:
    """The unit of a swept column (``mechanism.platform.com[1]`` → ``m``), or ``""``.

    The field's unit from :mod:`studies.units`, as the validation messages
    and the dataset's metadata give it.
    """
    from studies.config import CaseConfig
    from studies.units import path_unit

    return _COLUMN_UNITS.get(column) or path_unit(CaseConfig, column)


def axis_label(column: str) -> str:
    """``column (unit)``; a column of unknown unit says so."""
    unit = unit_of(column)
    return f"{column} ({unit})" if unit else f"{column} (unit: docs/config.md)"


def metric_label(metric: str) -> str:
    """A metric's axis label with its unit."""
    if metric.startswith("peak_drive_"):
        return f"peak |drive| {metric.removeprefix('peak_drive_')} (N)"
    if metric.startswith("rms_drive_"):
        return f"RMS |drive| {metric.removeprefix('rms_drive_')} (N)"
    return {
        "peak_f_int": "peak internal force ‖f_int‖ (N)",
        "duration": "plan duration (s)",
        "peak_lateral_force": "peak rod lateral force (N)",
    }.get(metric, metric)


def bound_of(metric: str, limits: dict[str, Any]) -> list[tuple[str, float]]:
    """The limit lines of a metric: (kind, value in N) — none for a metric not a force.

    A peak |drive| is bounded by the upper bound and by the magnitude of the
    lower one (kinds ``upper bound``, ``|lower bound|``); a symmetric pair is
    one line (``bound ±``). The internal force's is ``internal-force bound``.
    """
    if not limits:
        return []
    if metric == "peak_f_int":
        return [("internal-force bound", float(limits["internal_force"]))]
    if metric.startswith("peak_drive_"):
        name = metric.removeprefix("peak_drive_")
        pair = limits.get("drive", {}).get(name)
        if pair is None:
            return []
        lo, hi = float(pair[0]), float(pair[1])
        if math.isclose(-lo, hi):
            return [("bound ±", hi)]
        return [("upper bound", hi), ("|lower bound|", -lo)]
    return []


def bound_label(kind: str, value: float) -> str:
    """``upper bound 1900 N``, ``bound ±4000 N``."""
    return f"{kind}{'' if kind.endswith('±') else ' '}{value:.6g} N"


def _in_view(value: float, data: list[float]) -> bool:
    """Whether a limit line drawn at ``value`` keeps the data readable.

    It is when it lies within one data span (at least 10 % of the largest
    value) of the data; a limit farther away is written as a note with its
    margin instead of squashing the data into a flat line.
    """
    if not data:
        return True
    lo, hi = min(data), max(data)
    span = max(hi - lo, 0.1 * max(abs(lo), abs(hi)), 1e-12)
    return lo - span <= value <= hi + span


def _off_view_note(label: str, value: float, data: list[float]) -> str:
    margin = value - max(data) if value >= max(data) else min(data) - value
    side = "above" if value >= max(data) else "below"
    return f"{label}: {side} the data by {margin:.4g} N (not drawn to scale)"


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


#: Characters of a panel's title line at fontsize 8 in a 4.4-inch panel: a longer note is
#: wrapped, so it never runs into the next panel's title.
TITLE_WIDTH = 62


def panel_title(notes: list[str]) -> str:
    """The notes above a panel, one per line, each wrapped at :data:`TITLE_WIDTH`."""
    import textwrap

    return "\n".join(
        line
        for note in notes
        for line in textwrap.wrap(  # a strategy's name (plan-toppra:dc) is never split
            note, TITLE_WIDTH, break_on_hyphens=False, break_long_words=False
        )
    )


def _legend(fig: Any, axes: Any) -> None:
    """One legend for the figure, below the axes (never over the data).

    Below rather than beside: long labels beside the panels widened the
    image until the panels took half of it. As many columns as labels of the
    longest one fit across the figure (about 1.3 mm a character at 7 pt).
    """
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    if handles:
        width_chars = fig.get_figwidth() * 25.4 / 1.3
        longest = max(len(label) for label in handles) + 6  # the line sample
        ncol = int(max(1, min(len(handles), 4, width_chars // longest)))
        fig.legend(
            list(handles.values()),
            list(handles),
            loc="upper center",
            bbox_to_anchor=(0.5, 0.0),
            fontsize=7,
            ncol=ncol,
            frameon=False,
        )


def metric_plots(
    rows: list[dict[str, Any]],
    columns: list[str],
    metrics: list[str],
    limits: dict[str, dict[str, Any]],
    averaged: bool = False,
) -> list[tuple[str, str]]:
    """(title, base64 PNG) per swept column that varies: each metric against it.

    One line per strategy (analysis:method) and value of the other swept
    columns; with ``averaged`` (a sampling study) each point is the mean over
    the samples of that grid point that have a value, a band their range, and
    the legend counts the cases without a value. The limits of the force metrics are drawn
    (dashed, black) from ``limits`` (case id → the case's limits): a bound
    swept along the axis follows it. A column whose value is the same in
    every row (a constant element of a vector) is not plotted.
    """
    plt = _pyplot()
    out = []
    varying = [c for c in columns if len({repr(r.get(c)) for r in rows}) > 1]
    for column in varying:
        if not all(_number(r.get(column)) is not None for r in rows):
            continue
        others = [c for c in varying if c != column]
        cols = min(3, len(metrics))
        nrow = -(-len(metrics) // cols)
        fig, axes = plt.subplots(nrow, cols, figsize=(4.4 * cols, 3.3 * nrow), squeeze=False)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            _metric_axis(ax, rows, column, others, metric, limits, averaged)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        _legend(fig, list(axes.flat)[: len(metrics)])
        fig.tight_layout()
        what = "means over the samples against " if averaged else "metrics against "
        out.append((what + column, png(fig)))
        plt.close(fig)
    return out


def _metric_axis(
    ax: Any,
    rows: list[dict[str, Any]],
    column: str,
    others: list[str],
    metric: str,
    limits: dict[str, dict[str, Any]],
    averaged: bool,
) -> None:
    lines: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    cases: dict[str, dict[float, int]] = defaultdict(lambda: defaultdict(int))
    # each bound by the values of the other swept columns: a bound another column sweeps
    # is drawn once per value of it, not left out
    bounds: dict[str, dict[str, dict[float, set[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(set))
    )
    for r in rows:
        x, y = _number(r.get(column)), _number(r.get(metric))
        if x is None:
            continue
        where = "".join(", " + grid_point([o], r) for o in others)
        for kind, value in bound_of(metric, limits.get(r["case"], {})):
            bounds[kind][where][x].add(value)
        key = f"{r['analysis']}:{r['method']}" + where
        cases[key][x] += 1
        if y is None:
            continue
        lines[key][x].append(y)
    missing: list[float] = []
    for i, key in enumerate(sorted(cases)):
        pts = lines.get(key, {})
        xs = sorted(pts)
        label = key
        used, every = sum(len(v) for v in pts.values()), sum(cases[key].values())
        if used < every:  # a case without a value (infeasible, failed) is counted, not hidden
            label += f" ({every - used} of {every} cases without a value)"
            missing += [x for x, n in cases[key].items() if len(pts.get(x, ())) < n]
        if not xs:  # no value anywhere: in the legend all the same, with its count
            ax.plot([], [], ms=3, lw=1.2, label=label, **line_style(i))
            continue
        ys = [sum(pts[x]) / len(pts[x]) for x in xs]
        if averaged:  # the mean of the cases with a value; the band their range
            lo, hi = [min(pts[x]) for x in xs], [max(pts[x]) for x in xs]
            ax.fill_between(xs, lo, hi, color=line_style(i)["color"], alpha=0.15, lw=0)
        ax.plot(xs, ys, ms=3, lw=1.2, label=label, **line_style(i))
    if missing:  # at the foot of the panel, where the value would be
        ax.plot(sorted(set(missing)), [0.03] * len(set(missing)), ls="none", marker="x",
                color="red", ms=6, transform=ax.get_xaxis_transform(), clip_on=False,
                label="a case without a value here (infeasible, failed)")
    data = [v for pts in lines.values() for vals in pts.values() for v in vals]
    notes = []
    for j, (kind, by_where) in enumerate(sorted(bounds.items())):
        style = "--" if j == 0 else ":"
        same = all(by == next(iter(by_where.values())) for by in by_where.values())
        groups = [("", next(iter(by_where.values())))] if same else sorted(by_where.items())
        for g, (where, by_x) in enumerate(groups):
            if not all(len(v) == 1 for v in by_x.values()):
                notes.append(f"{kind}{where}: differs between rows at one value: not drawn")
                continue
            xs = sorted(by_x)
            ys = [next(iter(by_x[x])) for x in xs]
            label = bound_label(kind, ys[0]) if len(set(ys)) == 1 else f"{kind} (swept)"
            label += where
            if all(not _in_view(y, data) for y in ys):
                notes.append(_off_view_note(label, ys[0], data))
                continue
            shade = str(0.55 * g / max(1, len(groups) - 1))  # black to grey, one per group
            ax.plot(xs, ys, color=shade, linestyle=style, lw=1.0, label=label)
    if notes:  # above the panel, never over the data
        ax.set_title(panel_title(notes), fontsize=8)
    ax.set_xlabel(axis_label(column))
    ax.set_ylabel(metric_label(metric) + (" (mean; band: range)" if averaged else ""))
    ax.grid(True, alpha=0.3)


def sensitivity_heatmap(
    title: str,
    rho: Any,
    metrics: list[str],
    inputs: list[str],
    counts: list[int] | None = None,
) -> str:
    """A heat-map of Spearman's ρ (metrics × sampled inputs), each cell annotated, as base64 PNG.

    Parameters
    ----------
    rho : ndarray, shape (len(metrics), len(inputs))
        Rank correlations in [-1, 1]; NaN (a constant column) is left blank.
    counts : list of int, optional
        The cases each metric's ρ is over, shown beside its name (``n = 12``).
    """
    plt = _pyplot()
    fig = sensitivity_figure(title, rho, metrics, inputs, counts)
    out = png(fig)
    plt.close(fig)
    return out


def sensitivity_figure(
    title: str,
    rho: Any,
    metrics: list[str],
    inputs: list[str],
    counts: list[int] | None = None,
) -> Any:
    """The figure of :func:`sensitivity_heatmap` (the caller closes it)."""
    import numpy as np

    plt = _pyplot()
    rho = np.asarray(rho, float)
    labels = [metric_label(m) for m in metrics]
    if counts is not None:
        labels = [f"{label}, n = {n}" for label, n in zip(labels, counts, strict=True)]
    from studies.dataset import summary_unit

    def with_unit(c: str) -> str:
        unit = summary_unit(c)
        return c.removeprefix("mechanism.") + (f" ({unit})" if unit else "")

    names = [with_unit(c) for c in inputs]
    # the metric labels' width (about 0.055 in a character at 7 pt) beside the cells and bar,
    # and the inputs' below them, at 30°: half their width in height
    label_width = 0.055 * max((len(label) for label in labels), default=0)
    name_height = 0.5 * 0.055 * max((len(name) for name in names), default=0)
    fig, ax = plt.subplots(
        figsize=(
            1.2 + label_width + 1.1 * len(inputs),
            0.9 + name_height + 0.42 * len(metrics),
        ),
    )
    image = ax.imshow(np.ma.masked_invalid(rho), cmap="RdBu_r", vmin=-1.0, vmax=1.0, aspect="auto")
    for i in range(len(metrics)):
        for j in range(len(inputs)):
            if np.isfinite(rho[i, j]):
                ax.text(
                    j,
                    i,
                    f"{rho[i, j]:+.2f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if abs(rho[i, j]) > 0.6 else "black",
                )
    ax.set_xticks(
        range(len(inputs)),
        names,
        rotation=30,
        ha="right",
        fontsize=7,
    )
    ax.set_yticks(range(len(metrics)), labels, fontsize=7)
    ax.set_xlabel("sampled input")
    fig.colorbar(image, ax=ax, label="Spearman ρ (1)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig
