"""Figure of a measured log against the model. matplotlib is imported here only, lazily."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from studies.limits_check import REL_TOL
from studies.plots import Bounded, Series, _pyplot, draw_bounded, save
from verification.align import MeasuredComparison


def plot_measured(
    path: str | PathLike[str],
    comparison: MeasuredComparison,
    title: str = "",
    bounds: NDArray[np.float64] | None = None,
) -> None:
    """Measured and model drives per actuator, and their deviation, as a PNG.

    One panel per actuator shows the raw log (light), the denoised log and
    the model against the compared time (model time base), with the
    actuator's drive bounds as every force plot draws them
    (:func:`studies.plots.draw_bounded`: a bound far from the data named as
    out of view, samples beyond it marked); a bottom panel shows the
    deviation denoised − model of every actuator, N.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG file to write; its folder is created.
    comparison : MeasuredComparison
        The comparison to draw.
    title : str, optional
        Figure title; a default naming the lag when empty.
    bounds : ndarray, shape (k, 2), optional
        Lower and upper drive bound of each actuator, N (default: none drawn).
    """
    plt = _pyplot()
    names = comparison.actuators
    k = len(names)
    fig, axes = plt.subplots(
        k + 1,
        1,
        figsize=(9, 1.9 * k + 2.2),
        sharex=True,
        squeeze=False,
        height_ratios=[2.0] * k + [1.6],
        layout="constrained",
    )
    t = comparison.t
    for a, (ax, name) in enumerate(zip(axes[:k, 0], names, strict=True)):
        ax.plot(t, comparison.raw[:, a], color="0.75", lw=0.5, label="measured (raw)")
        panel = Bounded(
            name=name,
            unit="N",
            lower=None if bounds is None else float(bounds[a, 0]),
            upper=None if bounds is None else float(bounds[a, 1]),
            column=a,
            what=f"drive {name}",
        )
        series = [
            Series("measured (denoised)", t, comparison.denoised),
            Series("model", t, comparison.model),
        ]
        draw_bounded(ax, series, panel, ["C0", "C1"], REL_TOL)
        pct = float(comparison.max_deviation_pct[a])
        suspect = " — does not follow its model drive (see the notes)" if (
            name in comparison.suspect
        ) else ""
        ax.set_title(
            f"{name}: max |deviation| {float(comparison.max_deviation[a]):.3g} N ({pct:.3g} %), "
            f"RMS {float(comparison.rms_deviation[a]):.3g} N{suspect}",
            fontsize=8,
            loc="left",
        )
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=6)
    bottom = axes[k, 0]
    for a, name in enumerate(names):
        bottom.plot(t, comparison.deviation[:, a], lw=0.8, label=name)
    bottom.axhline(0.0, color="0.3", lw=0.6)
    bottom.set_ylabel("deviation (N)")
    bottom.set_xlabel("time t on the model's time base (s)")
    bottom.grid(True, alpha=0.3)
    bottom.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7)
    fig.suptitle(title or f"Measured against model drives (lag {comparison.lag:+.4g} s)")
    save(fig, Path(path))
