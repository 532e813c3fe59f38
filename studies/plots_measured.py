"""Figure of a measured log against the model. matplotlib is imported here only, lazily."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from studies.plots import _pyplot
from verification.align import MeasuredComparison


def plot_measured(
    path: str | PathLike[str], comparison: MeasuredComparison, title: str = ""
) -> None:
    """Measured and model drives per actuator, and their deviation, as a PNG.

    One panel per actuator shows the raw log (light), the denoised log and
    the model against the compared time (model time base); a bottom panel
    shows the deviation denoised − model of every actuator, N.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG file to write; its folder is created.
    comparison : MeasuredComparison
        The comparison to draw.
    title : str, optional
        Figure title; a default naming the lag when empty.
    """
    plt = _pyplot()
    names = comparison.actuators
    k = len(names)
    fig, axes = plt.subplots(
        k + 1,
        1,
        figsize=(8, 1.9 * k + 2.2),
        sharex=True,
        squeeze=False,
        height_ratios=[2.0] * k + [1.6],
        layout="constrained",
    )
    t = comparison.t
    for a, (ax, name) in enumerate(zip(axes[:k, 0], names, strict=True)):
        ax.plot(t, comparison.raw[:, a], color="0.75", lw=0.5, label="measured (raw)")
        ax.plot(t, comparison.denoised[:, a], color="C0", lw=1.0, label="measured (denoised)")
        ax.plot(t, comparison.model[:, a], color="C3", lw=1.0, ls="--", label="model")
        ax.set_ylabel(f"drive {name} (N)")
        ax.grid(True, alpha=0.3)
        pct = float(comparison.max_deviation_pct[a])
        ax.set_title(
            f"{name}: max |deviation| {float(comparison.max_deviation[a]):.3g} N ({pct:.3g} %), "
            f"RMS {float(comparison.rms_deviation[a]):.3g} N",
            fontsize=8,
            loc="left",
        )
    fig.legend(
        *axes[0, 0].get_legend_handles_labels(), loc="outside lower center", fontsize=7, ncol=3
    )
    bottom = axes[k, 0]
    for a, name in enumerate(names):
        bottom.plot(t, comparison.deviation[:, a], lw=0.8, label=name)
    bottom.axhline(0.0, color="0.3", lw=0.6)
    bottom.set_ylabel("deviation (N)")
    bottom.set_xlabel("time t on the model's time base (s)")
    bottom.grid(True, alpha=0.3)
    bottom.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7)
    fig.suptitle(title or f"Measured against model drives (lag {comparison.lag:+.4g} s)")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=120)
    plt.close(fig)
