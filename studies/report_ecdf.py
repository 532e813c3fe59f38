"""The ECDFs of a sampling study's peak forces: one step line per group, over all its cases.

A curve's fraction is over *every* sampled case of its group (analysis,
method and grid point), so the cases without a value — an allocation
infeasible at rest has no forces, a failed row none at all — keep the curve
below 1: it tops out at (cases with a value) / (all cases), and the legend or
the panel says how many have none and why. A curve that reached 1 left of a
bound would otherwise say that no case exceeds it.

Each panel draws the limits its metric is held to: one black line per bound
when every case has the same; each curve's own bound, in its colour and
labelled, when the bound differs between curves but not within one (a bound
swept as a grid key); a note instead only when a bound varies within a curve.
"""

from __future__ import annotations

import html
import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from studies.report_rows import _number

#: A bound line: its label and its value (N).
Bound = tuple[str, float]


#: A peak within this fraction of a bound's magnitude (at least 1 N × it) is at the bound:
#: held there by a limit-aware allocation (1e-6: a millinewton of 1 kN).
AT_BOUND_RTOL = 1e-6


@dataclass(frozen=True)
class EcdfCurve:
    """One group's step line in each panel.

    Attributes
    ----------
    values : dict
        Metric → the finite values of the rows that have one (N).
    cases : int
        All sampled cases of the group, whatever their status: the
        denominator of the fraction.
    missing : dict
        Metric → status → the number of cases without a value of it.
    bounds : dict
        Metric → the bound lines that are the same in every case of the
        curve (label, N).
    varying : dict
        Metric → the kinds of bound (``upper bound``, …) that differ between
        the curve's cases: not drawn.
    """

    values: dict[str, list[float]]
    cases: int
    missing: dict[str, dict[str, int]]
    bounds: dict[str, list[Bound]]
    varying: dict[str, list[str]]

    def reached(self, metric: str) -> float:
        """The height the curve of ``metric`` tops out at: (cases with a value) / cases."""
        return len(self.values.get(metric, [])) / self.cases if self.cases else 0.0


def missing_text(missing: dict[str, int]) -> str:
    """``4 infeasible, 1 failed``: the cases without a value, by status."""
    return ", ".join(f"{n} {status}" for status, n in sorted(missing.items()))


def curve_label(key: str, curve: EcdfCurve, metrics: list[str]) -> str:
    """The legend label: the group, and its cases without a value when all panels agree.

    ``plan-toppra:dc: 12 of 16 cases (4 infeasible: no value)``; when the
    count differs between metrics each panel says it instead.
    """
    counts = {len(curve.values.get(m, [])) for m in metrics}
    if len(counts) != 1:
        return f"{key} (cases without a value: in each panel)"
    (k,) = counts
    if k == curve.cases:
        return key
    why = missing_text(curve.missing[metrics[0]])
    return f"{key}: {k} of {curve.cases} cases ({why}: no value)"


def ecdf_curves(
    rows: list[dict[str, Any]],
    group_of: Any,
    metrics: list[str],
    limits: dict[str, dict[str, Any]],
) -> dict[str, EcdfCurve]:
    """The curves of one analysis: its rows by ``group_of(row)``, every status counted.

    Parameters
    ----------
    rows : list of dict
        The summary rows of the analysis (failed ones included).
    group_of : callable
        Row → its group label (:func:`studies.report_uncertainty.group_key`).
    limits : dict
        Case id → the case's resolved limits.
    """
    from studies.report_plots import bound_label, bound_of

    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(group_of(r), []).append(r)
    out = {}
    for key, members in by.items():
        values: dict[str, list[float]] = {}
        missing: dict[str, dict[str, int]] = {}
        bounds: dict[str, list[Bound]] = {}
        varying: dict[str, list[str]] = {}
        for m in metrics:
            got = [(r, _number(r.get(m))) for r in members]
            values[m] = [v for _, v in got if v is not None and math.isfinite(v)]
            missing[m] = dict(
                Counter(str(r.get("status")) for r, v in got if v is None or not math.isfinite(v))
            )
            by_kind: dict[str, set[float]] = {}
            for r in members:
                for kind, v in bound_of(m, limits.get(r["case"], {})):
                    by_kind.setdefault(kind, set()).add(v)
            bounds[m] = [
                (bound_label(kind, next(iter(vs))), next(iter(vs)))
                for kind, vs in by_kind.items()
                if len(vs) == 1
            ]
            varying[m] = [kind for kind, vs in by_kind.items() if len(vs) > 1]
        out[key] = EcdfCurve(values, len(members), missing, bounds, varying)
    return out


def common_bounds(metric: str, curves: dict[str, EcdfCurve]) -> tuple[list[Bound], str | None]:
    """The bound lines every curve shares (drawn black), and a note on those not drawn.

    A bound a curve has on its own (the same in all its cases, not in every
    curve: a bound swept as a grid key) is drawn in the curve's colour; the
    note names each kind of bound that varies within a curve, and the curve.
    """
    own = [c.bounds.get(metric, []) for c in curves.values()]
    shared = [b for b in own[0] if all(b in o for o in own[1:])] if own else []
    varying = [
        f"{kind} varies within {key}"
        for key, c in curves.items()
        for kind in c.varying.get(metric, [])
    ]
    return shared, ("; ".join(varying) + ": not drawn") if varying else None


def ecdf_plot(
    title: str,
    curves: dict[str, EcdfCurve],
    metrics: list[str],
) -> str:
    """ECDFs of the peak metrics: a panel per metric, a step line per curve, limits as lines.

    Parameters
    ----------
    title : str
        The figure's title.
    curves : dict
        Group label → its :class:`EcdfCurve`; the fraction at x is the
        number of its cases with a peak at most x over all its cases.
    metrics : list of str
        The peak columns, a panel each.

    Returns
    -------
    str
        The figure as base64 PNG.
    """
    from studies.plots import _pyplot
    from studies.report_plots import _legend, png

    plt = _pyplot()
    cols = min(3, len(metrics))
    nrow = -(-len(metrics) // cols)
    fig, axes = plt.subplots(nrow, cols, figsize=(4.4 * cols, 3.3 * nrow), squeeze=False)
    names = coinciding_curves(curves, metrics)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        _ecdf_axis(ax, curves, metric, metrics, names)
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    _legend(fig, list(axes.flat)[: len(metrics)])
    fig.tight_layout()
    # above the figure's top edge, so never over a panel's own title (the crop keeps it)
    fig.suptitle(title, fontsize=10, y=1.0, va="bottom")
    out = png(fig)
    plt.close(fig)
    return out


def coinciding_curves(curves: dict[str, EcdfCurve], metrics: list[str]) -> dict[str, str]:
    """Each curve's legend name, marked where another hides it: ``compare:wpinv (= compare:mp)``.

    A curve drawn under an earlier one in every panel
    (:func:`studies.plots.coinciding_labels` of the sorted values of all the
    metrics) is named, never hidden without a word.

    Parameters
    ----------
    curves : dict
        Group label → its :class:`EcdfCurve`.
    metrics : list of str
        The panels' metrics.

    Returns
    -------
    dict
        Group label → its legend name.
    """
    import numpy as np

    from studies.plots import coinciding_labels

    keys = list(curves)
    values = [
        np.concatenate([np.sort(np.asarray(curves[k].values.get(m, []), float)) for m in metrics]
                       + [np.array([float(curves[k].cases)])])
        for k in keys
    ]
    return dict(zip(keys, coinciding_labels(keys, values), strict=True))


def _ecdf_axis(
    ax: Any,
    curves: dict[str, EcdfCurve],
    metric: str,
    metrics: list[str],
    names: dict[str, str] | None = None,
) -> None:
    """One panel: each curve's steps, its cases without a value, and the limits.

    ``names`` (curve → legend name, default the curve's key) marks coinciding curves.
    """
    import numpy as np

    from studies.report_plots import (
        _in_view,
        _off_view_note,
        line_style,
        metric_label,
        panel_title,
    )

    text: list[str] = []
    data = [v for c in curves.values() for v in c.values.get(metric, [])]
    shared, note = common_bounds(metric, curves)
    # a bound several curves share (the methods at one grid point) is one line
    own_lines: dict[tuple[str, float], list[tuple[str, str]]] = {}
    if note:
        text.append(note)
    for i, (key, curve) in enumerate(curves.items()):
        style = line_style(i)
        x = np.sort(np.asarray(curve.values.get(metric, []), float))
        label = curve_label((names or {}).get(key, key), curve, metrics)
        if x.size:
            y = np.arange(1, x.size + 1) / curve.cases
            ax.step(
                x,
                y,
                where="post",
                color=style["color"],
                linestyle=style["linestyle"],
                lw=1.3,
                label=label,
            )
        missing = curve.missing.get(metric, {})
        if missing and (not x.size or label.endswith("in each panel)")):
            text.append(
                f"{key}: {x.size} of {curve.cases} cases ({missing_text(missing)}: no value)"
            )
        for bound, value in curve.bounds.get(metric, []):
            # cases held at a bound rise as one step under its line: said, not hidden
            at = int(np.sum(np.abs(x - value) <= AT_BOUND_RTOL * max(1.0, abs(value))))
            if at:
                text.append(f"{key}: {at} of {curve.cases} cases at {bound}")
        for bound, value in (b for b in curve.bounds.get(metric, []) if b not in shared):
            own_lines.setdefault((bound, value), []).append((key, style["color"]))
    for j, ((bound, value), owners) in enumerate(own_lines.items()):
        whose = owners_text([k for k, _ in owners])
        if not _in_view(value, data):
            text.append(_off_view_note(f"{whose}: {bound}", value, data))
            continue
        # one curve: in its colour; several: grey, the legend naming them
        colour = owners[0][1] if len(owners) == 1 else "dimgray"
        _bound_line(ax, value, f"{whose}: {bound}", colour, j, bound)
    for j, (bound, value) in enumerate(shared):
        if not _in_view(value, data):
            text.append(_off_view_note(bound, value, data))
            continue
        _bound_line(ax, value, bound, "black", j, bound)
    if text:  # above the panel, never over the data
        ax.set_title(panel_title(text), fontsize=8)
    ax.set_xlabel(metric_label(metric))
    ax.set_ylabel("fraction of all sampled cases ≤ x")
    ax.set_ylim(0.0, 1.02)
    ax.grid(True, alpha=0.3)


def owners_text(keys: list[str]) -> str:
    """The curves a bound line is for, short: what their labels share when they are several.

    ``inverse-dynamics:dc (limits.drive.Cz[1]=2450.0)``, ``…:mp (…=2450.0)``, … →
    ``the 4 curves of limits.drive.Cz[1]=2450.0``: the grid point they share, not
    every label again (a legend entry as wide as the figure).

    Parameters
    ----------
    keys : list of str
        The curves' labels.

    Returns
    -------
    str
        Their name in the bound's legend entry.
    """
    if len(keys) <= 1:
        return ", ".join(keys)
    tails = {
        k.rsplit(" (", 1)[1].rstrip(")") if k.endswith(")") and " (" in k else "" for k in keys
    }
    if len(tails) == 1 and "" not in tails:
        return f"the {len(keys)} curves of {tails.pop()}"
    return ", ".join(keys) if len(keys) <= 2 else f"{len(keys)} curves ({keys[0]}, …)"


def _bound_line(ax: Any, value: float, label: str, colour: str, j: int, note: str | None) -> None:
    """A vertical dashed (or, the second bound, dotted) limit line, ``note`` written along it.

    The note stands from the foot of the panel: left of a bound near the data
    the curves are high (most cases within), so the foot is where they are not.
    """
    ax.axvline(value, color=colour, linestyle=("--", ":")[j % 2], lw=1.0, label=label)
    if note is None:
        return
    ax.annotate(
        note,
        (value, 0.02),
        rotation=90,
        fontsize=7,
        ha="right",
        va="bottom",
        color=colour,
        xycoords=("data", "axes fraction"),
    )


def ecdf_section(
    analysis: str,
    curves: dict[str, EcdfCurve],
    metrics: list[str],
) -> list[str]:
    """The HTML of one analysis's ECDF figure: heading, what it shows, the image."""
    title = f"ECDF of the peak forces: {analysis}"
    short = [
        f"{key}: {len(c.values.get(metrics[0], []))} of {c.cases} "
        f"({missing_text(c.missing[metrics[0]])})"
        for key, c in curves.items()
        if c.missing.get(metrics[0])
    ]
    text = (
        "Fraction of all the sampled cases of each curve whose peak is at most x; the "
        "dashed lines are the limits (a peak |drive| is bounded by the upper bound and by "
        "the magnitude of the lower one; a curve's own bound is in its colour). A case "
        "without a value (an allocation infeasible at rest has no forces, a failed row "
        "none) keeps its curve below 1: the curve tops out at the fraction of cases with "
        "a value, and such a case may have broken any limit."
    )
    if short:
        text += " Cases with a value: " + "; ".join(short) + "."
    png = ecdf_plot(title, curves, metrics)
    return [
        f"<h2>{html.escape(title)}</h2>",
        f"<p>{html.escape(text)}</p>",
        f'<img alt="{html.escape(title)}" src="data:image/png;base64,{png}">',
    ]
