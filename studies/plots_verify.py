"""Figures of a verification: simulated and model drives (Fig. 5), tracking, internal force."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from studies.limits_check import REL_TOL
from studies.plots import Bounded, Series, _pyplot, bounded_panels, draw_bounded, save
from verification.compare import (
    DESIGN_ANGLE_ACCURACY,
    DESIGN_POSITION_ACCURACY,
    SimulationComparison,
)

#: Most actuators side by side in ``sim_drives.png``; more wrap to another row.
SIM_COLUMNS = 6


def plot_sim_drives(
    path: Path,
    cmp: SimulationComparison,
    title: str,
    compliant: SimulationComparison | None = None,
    bounds: np.ndarray | None = None,
) -> Any:
    """Per actuator: model and simulated drive with its bounds, and below it their difference in N.

    With ``compliant`` (every axis position-controlled: ``dc`` with the servo
    compliance 1/k_p in series with the rods, the model of the machine that
    is simulated), its drive is drawn beside the rigid model's, and its
    difference from the simulation beside the rigid one's. ``bounds``
    (n_actuators, 2), N, in ``cmp.actuators`` order (the case's
    ``limits.drive``): each is drawn, named and shaded beyond, and samples
    beyond it are marked (:func:`studies.plots.draw_bounded`).
    Returns the figure (written and closed).
    """
    plt = _pyplot()
    k = len(cmp.actuators)
    cols = min(k, SIM_COLUMNS)  # more actuators wrap to further rows of panels
    blocks = -(-k // cols)
    fig, axes = plt.subplots(
        2 * blocks,
        cols,
        figsize=(3.4 * cols, 6.0 * blocks),
        sharex=True,
        squeeze=False,
        height_ratios=[2, 1] * blocks,
        layout="constrained",
    )
    for a in range(k, blocks * cols):  # the empty places of the last row
        axes[2 * (a // cols), a % cols].set_visible(False)
        axes[2 * (a // cols) + 1, a % cols].set_visible(False)
    for a, name in enumerate(cmp.actuators):
        top, bottom = axes[2 * (a // cols), a % cols], axes[2 * (a // cols) + 1, a % cols]
        mode = "force" if name in cmp.force_controlled else "position"
        curves, colours = [Series(f"rigid model ({cmp.method})", cmp.t, cmp.model_drive)], ["C0"]
        if compliant is not None:
            curves.append(Series("servo-compliant model (dc)", compliant.t, compliant.model_drive))
            colours.append("C2")
        curves.append(Series("MuJoCo", cmp.t, cmp.sim_drive))
        colours.append("C1")
        lower, upper = (None, None) if bounds is None else (bounds[a, 0], bounds[a, 1])
        panel = Bounded(name, "N", lower, upper, a, "driving force")
        draw_bounded(top, curves, panel, colours, REL_TOL)
        if a % cols:
            top.set_ylabel("")
        handles = zip(*top.get_legend_handles_labels(), strict=True)
        marks = [(h, lab) for h, lab in handles if "bound" in lab]  # this actuator's own
        if marks:
            top.legend(*zip(*marks, strict=True), fontsize=6, loc="best")
        top.set_title(f"{name} ({mode} control)", fontsize=9)
        dev = cmp.deviations[a]
        pct = "" if dev.max_pct is None else f", {dev.max_pct:.3g} %"
        bottom.plot(
            cmp.t,
            cmp.sim_drive[:, a] - cmp.model_drive[:, a],
            lw=1.0,
            color="C3",
            label="MuJoCo − rigid model",
        )
        text = f"rigid: max {dev.max_abs:.3g} N{pct}"
        if compliant is not None:
            cdev = compliant.deviations[a]
            bottom.plot(
                compliant.t,
                compliant.sim_drive[:, a] - compliant.model_drive[:, a],
                lw=1.0,
                ls="-.",
                color="C2",
                label="MuJoCo − servo-compliant model",
            )
            text += f"\ncompliant: max {cdev.max_abs:.3g} N"
        bottom.set_title(text, fontsize=8)
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
        bottom.set_xlabel("time t (s)")
        bottom.tick_params(labelbottom=True)  # every row of panels has its time axis
    for b in range(blocks):
        axes[2 * b + 1, 0].set_ylabel("simulated − model (N)")
    shared = [
        (h, lab)
        for ax in (axes[0, 0], axes[1, 0])
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True)
        if "bound" not in lab
    ]
    fig.legend(*zip(*shared, strict=True), loc="outside lower center", ncol=5, fontsize=8)
    fig.suptitle(title)
    return save(fig, path, dpi=110)


def plot_tracking(path: Path, cmp: SimulationComparison, title: str = "") -> Any:
    """Position and orientation error of the platform on a log scale, with the design accuracy."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, layout="constrained")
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
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle(title or "Platform tracking error in simulation")
    return save(fig, path, dpi=110)


def plot_sim_internal_force(
    path: Path,
    cmp: SimulationComparison,
    bound: float | None = None,
    compliant: SimulationComparison | None = None,
    title: str = "",
) -> Any:
    """‖f_int‖ of the simulated and the model's joint forces against time, and its bound.

    With ``bound`` (the case's r_int, N) the bound is drawn and labelled and
    samples beyond it are marked (:func:`studies.plots.bounded_panels`). With
    ``compliant`` (the comparison with ``dc`` with the servo compliance in
    series with the rods, which the simulated servos have) its model's
    ‖f_int‖ too, as ``sim_drives.png`` draws its drives. Returns the figure
    (written and closed).
    """
    series = [Series(f"model ({cmp.method})", cmp.t, cmp.internal_force_model)]
    if compliant is not None:
        series.append(Series("dc with the servo compliance", compliant.t,
                             compliant.internal_force_model))
    series.append(Series("MuJoCo", cmp.t, cmp.internal_force_sim))
    panel = Bounded("‖f_int‖", "N", None, bound, None, "internal force ‖f_int‖", tuple(series))
    fig = bounded_panels(series, [panel], title or "Internal force of the spherical-joint forces")
    return save(fig, path, dpi=110)
