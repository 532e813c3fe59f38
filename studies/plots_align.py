"""The figure of ``posture-align align``: each point's deviation before and after the move."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from studies.plots import _pyplot

if TYPE_CHECKING:
    from studies.alignment import Alignment


def plot_points(path: Path, alignment: Alignment, title: str = "") -> None:
    """Bars per point: the deviation from its target before and predicted after, mm.

    The tolerance is a labelled horizontal line; the legend sits above the axes,
    clear of the bars; each bar is labelled with its value (log axis: values
    below a thousandth of the tolerance are drawn at that floor). Points
    without a target are left out.
    """
    plt = _pyplot()
    before = 1e3 * alignment.deviation_before
    after = 1e3 * alignment.deviation_after
    keep = np.isfinite(before)
    names = [n for n, k in zip(alignment.names, keep, strict=True) if k]
    x = np.arange(len(names))
    tol = 1e3 * alignment.tolerance
    floor = tol * 1e-3  # log axis: smaller values are drawn at the floor and labelled
    fig, ax = plt.subplots(figsize=(max(7.0, 0.7 * len(names) + 3.0), 4.8))
    for shift, values, label, color in (
        (-0.2, before[keep], "before (measured pose)", "tab:gray"),
        (0.2, after[keep], "after (predicted)", "tab:blue"),
    ):
        ax.bar(x + shift, np.maximum(values, floor), 0.4, label=label, color=color)
        for xi, v in zip(x + shift, values, strict=True):
            ax.annotate(f"{v:.2g}", (xi, max(v, floor)), textcoords="offset points",
                        xytext=(0, 2), ha="center", va="bottom", fontsize=7)
    ax.axhline(tol, color="tab:red", ls="--", lw=1.2, label=f"tolerance {tol:.3g} mm")
    ax.set_xticks(x, names, rotation=45 if len(names) > 8 else 0,
                  ha="right" if len(names) > 8 else "center")
    ax.set_xlabel("point")
    ax.set_ylabel("distance from the target (mm, log)")
    ax.set_yscale("log")
    top = max(float(np.nanmax(np.r_[before[keep], after[keep]])), tol)
    ax.set_ylim(floor / 2, top * 5)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title or "Point deviations", y=0.995)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
