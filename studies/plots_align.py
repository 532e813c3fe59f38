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
    clear of the bars. Points without a target are left out.
    """
    plt = _pyplot()
    before = 1e3 * alignment.deviation_before
    after = 1e3 * alignment.deviation_after
    keep = np.isfinite(before)
    names = [n for n, k in zip(alignment.names, keep, strict=True) if k]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(names) + 2.0), 4.5))
    ax.bar(x - 0.2, before[keep], 0.4, label="before the move (measured pose)", color="tab:gray")
    ax.bar(x + 0.2, after[keep], 0.4, label="after the move (predicted)", color="tab:blue")
    tol = 1e3 * alignment.tolerance
    ax.axhline(tol, color="tab:red", ls="--", lw=1.2, label=f"tolerance {tol:.3g} mm")
    ax.set_xticks(x, names, rotation=45 if len(names) > 8 else 0, ha="right" if len(names) > 8
                  else "center")
    ax.set_xlabel("point")
    ax.set_ylabel("distance from the target (mm)")
    ax.set_yscale("symlog", linthresh=max(tol / 10, 1e-3))
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title or "Point deviations", y=0.995)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
