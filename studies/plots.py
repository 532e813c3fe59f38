"""Figures of a run. matplotlib is imported here only, lazily, with a file backend.

Every force plot draws its limits the same way (:func:`bounded_panels`): one
panel per actuator (and one for ‖f_int‖), each bound a dashed line labelled
with the actuator and its value in the panel's legend, the region beyond a
bound shaded, and every sample beyond a bound by more than the limits
check's tolerance (:mod:`studies.limits_check`) marked with a red ×.
Legends sit outside the axes (constrained layout), so they never cover data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from studies.limits_check import REL_TOL, bound_scale, tolerance

if TYPE_CHECKING:
    from dynamics.limits import Limits
    from dynamics.newton_euler import InverseDynamicsResult

#: Colour of the markers of samples beyond a bound, and of the shaded region beyond it.
BEYOND_COLOUR = "red"
#: Line styles of several series on one panel, so curves that coincide stay visible.
LINE_STYLES = ("-", "--", "-.", ":", (0, (6, 2, 1, 2)))
#: Markers of the samples beyond a bound, one per series of a panel (all red), so that
#: the legend tells whose samples they are.
BEYOND_MARKERS = ("x", "+", "1", "2", "3", "4")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, path: Path, dpi: int = 120) -> Any:
    """Write ``fig`` to ``path`` (its folder created), close it and return it (for tests).

    The PNG's ``Software`` text chunk names what drew it (``posture-align 0.1.0``), and
    its ``Title`` the figure's title: a plot handed on alone still says where it came from.
    """
    plt = _pyplot()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, metadata=png_metadata(fig))
    plt.close(fig)
    return fig


def png_metadata(fig: Any) -> dict[str, str]:
    """The PNG text chunks of a figure: ``Software`` (this tool and its version), ``Title``."""
    from posture_align.version import version

    title = fig._suptitle.get_text() if getattr(fig, "_suptitle", None) is not None else ""
    out = {"Software": f"posture-align {version()} (matplotlib)"}
    if title:
        out["Title"] = title
    return out


@dataclass(frozen=True)
class Series:
    """One curve of a bounded panel: a label, its times (n,), s, and its values (n, k) or (n,)."""

    label: str
    t: NDArray[np.float64]
    values: NDArray[np.float64]


@dataclass(frozen=True)
class Bounded:
    """One panel: a name, its unit, its bounds (``None``: none on that side) and its column."""

    name: str
    unit: str
    lower: float | None
    upper: float | None
    column: int | None  # column of each series' values; None: the values are (n,)
    what: str  # y-axis text, e.g. "drive 1z"
    series: tuple[Series, ...] | None = None  # this panel's own curves (default: the figure's)


def _finite(b: float | None) -> float | None:
    return None if b is None or not np.isfinite(b) else float(b)


def draw_bounded(
    ax: Any, series: Sequence[Series], panel: Bounded, colours: Sequence[str], rel_tol: float
) -> int:
    """Draw the series and the panel's bounds on ``ax``; return the samples marked beyond.

    Each bound is a dashed line labelled ``"upper bound <name> <value> <unit>"``
    (or ``lower``), always drawn; the view is the data's range, widened to a
    bound that lies near it — a bound far from the data is named in the
    legend as out of view rather than flattening the curves. The region beyond a
    bound is shaded; samples beyond it by more than the tolerance are red × (with several
    series, a marker of its own each: ×, +, …).
    """
    lo, hi = _finite(panel.lower), _finite(panel.upper)
    ys: list[NDArray[np.float64]] = []
    marked = 0
    for k, (s, colour) in enumerate(zip(series, colours, strict=True)):
        y = s.values if panel.column is None else s.values[:, panel.column]
        style = LINE_STYLES[len(ys) % len(LINE_STYLES)] if len(series) > 1 else "-"
        ax.plot(s.t, y, color=colour, ls=style, lw=1.2, label=s.label, zorder=3)
        ys.append(y)
        beyond = np.zeros(y.shape, bool)
        # as the limits check: the tolerance is of the larger bound magnitude
        scale = bound_scale(np.inf if lo is None else lo, np.inf if hi is None else hi)
        allowed = tolerance(scale, rel_tol)
        if hi is not None:
            beyond |= y - hi > allowed
        if lo is not None:
            beyond |= lo - y > allowed
        if beyond.any():
            marked += int(beyond.sum())
            ax.plot(
                s.t[beyond],
                y[beyond],
                ls="none",
                marker=BEYOND_MARKERS[k % len(BEYOND_MARKERS)],
                ms=3.5 if len(series) == 1 else 4.5,
                mew=0.8,
                zorder=2,
                color=BEYOND_COLOUR,
                label=f"beyond a bound of {panel.name}"
                + ("" if len(series) == 1 else f" ({s.label})"),
            )
    data = np.concatenate([np.ravel(y) for y in ys]) if ys else np.zeros(1)
    data = data[np.isfinite(data)]
    d_lo, d_hi = (float(data.min()), float(data.max())) if data.size else (0.0, 1.0)
    pad = max(0.08 * (d_hi - d_lo), 0.02 * max(abs(d_lo), abs(d_hi)), 1e-9)
    view_lo, view_hi = d_lo - pad, d_hi + pad
    near = 0.75 * (view_hi - view_lo)  # a bound this close to the data is brought into view
    for side, b in (("lower", lo), ("upper", hi)):
        if b is None:
            continue
        shown = view_lo - near <= b <= view_hi + near
        if shown:
            view_lo, view_hi = min(view_lo, b - 0.5 * pad), max(view_hi, b + 0.5 * pad)
        where = "" if shown else (" (below view)" if b < view_lo else " (above view)")
        ax.axhline(
            b,
            color="k",
            ls="--",
            lw=0.9,
            label=f"{side} bound {panel.name} {b:g} {panel.unit}{where}",
        )
    ax.set_ylim(view_lo, view_hi)
    if hi is not None and hi < view_hi:
        ax.axhspan(hi, view_hi, color=BEYOND_COLOUR, alpha=0.07, lw=0)
    if lo is not None and lo > view_lo:
        ax.axhspan(view_lo, lo, color=BEYOND_COLOUR, alpha=0.07, lw=0)
    ax.set_ylabel(f"{panel.what} ({panel.unit})")
    ax.grid(True, alpha=0.3)
    return marked


def bounded_panels(
    series: Sequence[Series],
    panels: Sequence[Bounded],
    title: str,
    rel_tol: float = REL_TOL,
    xlabel: str = "time t (s)",
) -> Any:
    """A figure of small multiples, one bounded panel each (:func:`draw_bounded`).

    Each panel has its own legend to its right (its bounds and marks; the
    curves too when there is one series); with several series they share a
    legend below the panels. Returns the figure (not yet saved).
    """
    plt = _pyplot()
    n = len(panels)
    cols = 1 if n <= 6 else 2
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(10 if cols == 1 else 16, 1.9 * rows + 1.6),
        sharex=True,
        squeeze=False,
        layout="constrained",
    )
    colours = [f"C{i % 10}" for i in range(len(series))]
    total = 0
    for i, panel in enumerate(panels):
        ax = axes[i % rows, i // rows]
        own = [f"C{i % 10}"] if len(series) == 1 else colours
        total += draw_bounded(ax, panel.series or series, panel, own, rel_tol)
        handles, labels = ax.get_legend_handles_labels()
        if len(series) > 1:
            keep = [k for k, lab in enumerate(labels) if lab not in {s.label for s in series}]
            handles, labels = [handles[k] for k in keep], [labels[k] for k in keep]
        ax.legend(handles, labels, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7)
    for j in range(n, rows * cols):
        axes[j % rows, j // rows].set_visible(False)
    for c in range(cols):
        last = min(rows, n - c * rows) - 1
        if last >= 0:
            axes[last, c].set_xlabel(xlabel)
            axes[last, c].tick_params(labelbottom=True)
    if len(series) > 1:
        first = {ln.get_label(): ln for ln in axes[0, 0].get_lines()}
        lines = [first[s.label] for s in series]
        fig.legend(
            lines,
            coinciding_labels([s.label for s in series], [s.values for s in series]),
            loc="outside lower center",
            ncol=min(len(series), 6),
            fontsize=8,
        )
    note = f"; red ×: {total} values beyond a bound" if total else ""
    fig.suptitle(f"{title}\n(dashed: bounds, shaded beyond{note})", fontsize=10)
    return fig


def coinciding_labels(labels: Sequence[str], values: Sequence[NDArray[np.float64]]) -> list[str]:
    """``labels``, each whose values equal an earlier one's marked ``"qp (= minmax)"``.

    Equal to within 1e-6 of the later one's largest magnitude (round-off of
    solvers that find the same forces): a curve drawn under another is named,
    never silently hidden.
    """
    out = []
    for k, (label, v) in enumerate(zip(labels, values, strict=True)):
        same = next(
            (
                labels[j]
                for j in range(k)
                if np.shape(values[j]) == np.shape(v)
                and np.allclose(
                    values[j],
                    v,
                    rtol=0.0,
                    atol=1e-6 * max(float(np.nanmax(np.abs(v), initial=0.0)), 1e-12),
                    equal_nan=True,
                )
            ),
            None,
        )
        out.append(label if same is None else f"{label} (= {same})")
    return out


def drive_panels(names: Sequence[str], bounds: NDArray[np.float64]) -> list[Bounded]:
    """One bounded panel per actuator, bounds (n_act, 2), N."""
    return [
        Bounded(name, "N", float(bounds[k, 0]), float(bounds[k, 1]), k, f"drive {name}")
        for k, name in enumerate(names)
    ]


def internal_force_panel(bound: float, series: Sequence[Series]) -> Bounded:
    """The panel of ‖f_int‖₂ (``series`` of shape (n,), N) with its bound r_int, N."""
    return Bounded(
        "‖f_int‖", "N", None, float(bound), None, "internal force ‖f_int‖", tuple(series)
    )


def plot_drives(
    path: Path,
    result: InverseDynamicsResult,
    title: str = "",
    limits: Limits | None = None,
    rel_tol: float = REL_TOL,
) -> Any:
    """Driving forces against time (the paper's Fig. 5(b)), each against its bounds.

    One panel per actuator (the vertical drives of about 1.7 kN and the
    horizontal ones of a few N are never on one axis); with ``limits`` each
    panel draws its bounds and marks the samples beyond them, and a last
    panel draws ‖f_int‖₂ against r_int. Returns the figure (written and closed).
    """
    names = result.problem.actuator_names
    nan = np.full((len(names), 2), np.nan, dtype=float)
    panels = drive_panels(names, limits.drive if limits is not None else nan)
    if limits is not None:
        own = [Series(result.method, result.t, result.internal_force)]
        panels.append(internal_force_panel(limits.internal_force, own))
    series = [Series(result.method, result.t, result.drive)]
    fig = bounded_panels(series, panels, title or f"Driving forces ({result.method})", rel_tol)
    return save(fig, path)
