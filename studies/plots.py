"""Figures of a run. matplotlib is imported here only, lazily, with a file backend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dynamics.newton_euler import InverseDynamicsResult


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_drives(path: Path, result: InverseDynamicsResult, title: str = "") -> None:
    """Driving forces against time, like the paper's Fig. 5(b).

    The vertical actuators (about 1.7 kN each) and the horizontal ones (a few
    N) are drawn on separate axes so that neither is flattened.
    """
    plt = _pyplot()
    names = result.problem.actuator_names
    vertical = [k for k, n in enumerate(names) if n.endswith("z")]
    horizontal = [k for k, n in enumerate(names) if not n.endswith("z")]
    rows = 2 if horizontal else 1
    fig, axes = plt.subplots(
        rows,
        1,
        figsize=(8, 6 if rows == 2 else 4),
        sharex=True,
        squeeze=False,
        height_ratios=[2, 1][:rows],
    )
    for ax, group in zip(axes[:, 0], (vertical, horizontal), strict=False):
        for k in group:
            ax.plot(result.t, result.drive[:, k], label=f"drive {names[k]}", lw=1.2)
        ax.set_ylabel("driving force (N)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncol=len(group))
    axes[-1, 0].set_xlabel("time t (s)")
    fig.suptitle(title or f"Driving forces ({result.method})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
