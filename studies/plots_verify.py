"""Figures of a verification: simulated and model drives (Fig. 5), tracking, internal force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from studies.plots import _pyplot
from verification.compare import (
    DESIGN_ANGLE_ACCURACY,
    DESIGN_POSITION_ACCURACY,
    SimulationComparison,
)


def plot_sim_drives(path: Path, cmp: SimulationComparison, title: str) -> None:
    """Per actuator: model and simulated drive, and below it their difference in N."""
    plt = _pyplot()
    k = len(cmp.actuators)
    fig, axes = plt.subplots(
        2, k, figsize=(3.2 * k, 5.5), sharex=True, squeeze=False, height_ratios=[2, 1]
    )
    for a, name in enumerate(cmp.actuators):
        top, bottom = axes[0, a], axes[1, a]
        mode = "force" if name in cmp.force_controlled else "position"
        top.plot(cmp.t, cmp.model_drive[:, a], lw=1.4, label=f"model ({cmp.method})")
        top.plot(cmp.t, cmp.sim_drive[:, a], lw=1.0, ls="--", label="MuJoCo")
        top.set_title(f"{name} ({mode} control)", fontsize=9)
        bottom.plot(cmp.t, cmp.sim_drive[:, a] - cmp.model_drive[:, a], lw=1.0, color="C3")
        dev = cmp.deviations[a]
        pct = "" if dev.max_pct is None else f", {dev.max_pct:.3g} %"
        bottom.set_title(f"max |diff| {dev.max_abs:.3g} N{pct}", fontsize=8)
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
        bottom.set_xlabel("time t (s)")
    axes[0, 0].set_ylabel("driving force (N)")
    axes[1, 0].set_ylabel("simulated − model (N)")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tracking(path: Path, cmp: SimulationComparison) -> None:
    """Position and orientation error of the platform on a log scale, with the design accuracy."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    floor = 1e-9
    axes[0].semilogy(cmp.t, np.maximum(1e3 * cmp.position_error, floor), lw=1.1)
    axes[0].axhline(
        1e3 * DESIGN_POSITION_ACCURACY,
        color="k",
        ls="--",
        lw=0.8,
        label=f"design accuracy {1e3 * DESIGN_POSITION_ACCURACY:g} mm",
    )
    axes[0].set_ylabel("|O_t − planned| (mm)")
    axes[1].semilogy(cmp.t, np.maximum(np.degrees(cmp.angle_error), floor), lw=1.1, color="C1")
    axes[1].axhline(
        math.degrees(DESIGN_ANGLE_ACCURACY),
        color="k",
        ls="--",
        lw=0.8,
        label=f"design accuracy {math.degrees(DESIGN_ANGLE_ACCURACY):g}°",
    )
    axes[1].set_ylabel("orientation error (°)")
    axes[1].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("Platform tracking error in simulation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sim_internal_force(path: Path, cmp: SimulationComparison) -> None:
    """‖f_int‖ of the simulated and the model's joint forces against time."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(cmp.t, cmp.internal_force_model, lw=1.4, label=f"model ({cmp.method})")
    ax.plot(cmp.t, cmp.internal_force_sim, lw=1.0, ls="--", label="MuJoCo")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("internal force ‖f_int‖ (N)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle("Internal force of the spherical-joint forces")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
