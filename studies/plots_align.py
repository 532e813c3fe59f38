"""The figures of ``posture-align align``: point deviations, and ``--simulate``'s convergence.

:func:`plot_points` shows each point's deviation before and after the move;
:func:`plot_convergence` the deviation per measure → move cycle.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from studies.plots import _pyplot, save
from studies.wording import count

if TYPE_CHECKING:
    from studies.align_simulate import Simulation
    from studies.alignment import Alignment


def plot_points(path: Path, alignment: Alignment, title: str = "") -> Any:
    """Bars per point: the deviation from its target before and predicted after, mm; the figure.

    The tolerance is a labelled horizontal line; the legend sits above the axes,
    clear of the bars; each bar is labelled with its value (log axis: values
    below a thousandth of the tolerance are drawn at that floor, a dotted line
    the legend names). A point dropped from the fit as an outlier, or not
    measured (its deviation predicted from the fitted pose), is named so under
    its bars, which are hatched. Points without a target are left out.
    """
    plt = _pyplot()
    before = 1e3 * alignment.deviation_before
    after = 1e3 * alignment.deviation_after
    keep = np.isfinite(before)
    outliers = {d.name for d in alignment.free.dropped}
    measured = np.isfinite(alignment.measured[:, 0])
    names, marked = [], []
    for n, k, m in zip(alignment.names, keep, measured, strict=True):
        if k:
            why = " (outlier)" if n in outliers else "" if m else " (not measured)"
            names.append(n + why)
            marked.append(bool(why))
    x = np.arange(len(names))
    tol = 1e3 * alignment.tolerance
    floor = tol * 1e-3  # log axis: smaller values are drawn at the floor and labelled
    fig, ax = plt.subplots(figsize=(max(7.0, 0.7 * len(names) + 3.0), 4.8))
    for shift, values, label, color in (
        (-0.2, before[keep], "before (measured pose)", "tab:gray"),
        (0.2, after[keep], "after (predicted)", "tab:blue"),
    ):
        bars = ax.bar(x + shift, np.maximum(values, floor), 0.4, label=label, color=color)
        for bar, odd in zip(bars, marked, strict=True):
            if odd:  # not a measured point of the fit: hatched
                bar.set_hatch("//")
                bar.set_edgecolor("black")
        for xi, v in zip(x + shift, values, strict=True):
            ax.annotate(f"{v:.2g}", (xi, max(v, floor)), textcoords="offset points",
                        xytext=(0, 2), ha="center", va="bottom", fontsize=7)
    ax.axhline(tol, color="tab:red", ls="--", lw=1.2, label=f"tolerance {tol:.3g} mm")
    if np.any(np.r_[before[keep], after[keep]] < floor):
        ax.axhline(floor, color="0.4", ls=":", lw=0.9,
                   label=f"values below {floor:.2g} mm drawn here (labels: the value)")
    ax.set_xticks(x, names, rotation=45 if len(names) > 8 or any(marked) else 0,
                  ha="right" if len(names) > 8 or any(marked) else "center")
    ax.set_xlabel("point")
    ax.set_ylabel("distance from the target (mm, log)")
    ax.set_yscale("log")
    top = max(float(np.nanmax(np.r_[before[keep], after[keep]])), tol)
    ax.set_ylim(floor / 2, top * 5)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=2, fontsize=8, frameon=False)
    fig.suptitle(title or "Point deviations", y=0.995)
    fig.tight_layout()
    return save(fig, path)  # written and closed (for tests)


def plot_convergence(path: Path, simulation: Simulation, title: str = "") -> Any:
    """The deviation per cycle of ``--simulate``, mm on a log axis.

    Against the number of moves made: the true largest and RMS deviation of
    the points from their targets (0: the start), the fitted deviation each
    measurement showed before its cycle's move, the tolerance, the floor
    (the reachable pose's deviation: what the machine cannot correct) and the
    noise level a move leaves (the fit covariance, RMS over the points).
    Values below a millionth of the tolerance are drawn at that floor, and
    the legend says so. Returns the figure (written and closed).
    """
    plt = _pyplot()
    cycles = simulation.cycles
    tol = 1e3 * simulation.tolerance
    clip = tol * 1e-6

    def big(v: np.ndarray) -> float:
        return float(np.nanmax(v)) if np.any(np.isfinite(v)) else np.nan

    def rms(v: np.ndarray) -> float:
        return float(np.sqrt(np.nanmean(v**2))) if np.any(np.isfinite(v)) else np.nan

    # state after j moves: j = 0 (start) ... ; a cycle that did not move adds no state
    states = [cycles[0].true_before, *(c.true_after for c in cycles if c.moved)]
    x = np.arange(len(states))
    true_max = 1e3 * np.array([big(v) for v in states])
    true_rms = 1e3 * np.array([rms(v) for v in states])
    moves_before = np.cumsum([0, *(int(c.moved) for c in cycles)])[:-1]
    measured = 1e3 * np.array([big(c.measured_before) for c in cycles])
    fig, ax = plt.subplots(figsize=(8.0, 6.0))
    ax.plot(x, np.maximum(true_max, clip), "o-", color="tab:blue", label="true, largest point")
    ax.plot(x, np.maximum(true_rms, clip), "o--", color="tab:blue", alpha=0.6, ms=4,
            label="true, RMS over the points")
    ax.plot(moves_before, np.maximum(measured, clip), "s", color="tab:orange", mfc="none",
            ms=8, label="measured (fit), largest point, before the move")
    ax.axhline(tol, color="tab:red", ls="--", lw=1.2, label=f"tolerance {tol:.3g} mm")
    floor = 1e3 * big(simulation.floor)
    drawn = "" if floor >= clip else f", drawn at {clip:.2g} mm"
    ax.axhline(max(floor, clip), color="black", ls=":", lw=1.2,
               label=f"floor: the machine cannot correct {floor:.3g} mm (reachable ≠ target)"
               + drawn)
    level = 1e3 * simulation.noise_level
    if np.isfinite(level):
        ax.axhline(max(level, clip), color="tab:gray", ls="-.", lw=1.0,
                   label=f"noise level after a move {level:.3g} mm (fit covariance, RMS)")
    for xi, v in zip(x, true_max, strict=True):
        ax.annotate(f"{v:.3g}", (xi, max(v, clip)), textcoords="offset points", xytext=(4, 4),
                    fontsize=7, color="tab:blue")
    if np.nanmin([*true_max, *true_rms, *measured, floor]) < clip:
        ax.axhspan(clip / 3.0, clip, color="0.9", lw=0,
                   label=f"values below {clip:.2g} mm drawn at {clip:.2g} mm (labels: the value)")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xlabel("moves made (0: the start, the pose fitted to MEASURED)")
    ax.set_ylabel("distance from the target (mm, log)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=7,
              frameon=False)
    sigma = 1e3 * float(np.max(simulation.noise))
    fig.suptitle(title or "Convergence", y=0.995)
    verdict = "converged" if simulation.converged else "not converged"
    ax.set_title(f"tracking: {simulation.tracking}; noise σ {sigma:.3g} mm; seed "
                 f"{simulation.options.seed}; {count(len(cycles), 'cycle')}, "
                 f"{count(simulation.moves, 'move')}; {verdict}",
                 fontsize=8)
    fig.tight_layout()
    return save(fig, path)
