"""Figures of a plan: the phase plane, joint rates and drives against their limits."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from studies.plots import _pyplot

if TYPE_CHECKING:
    from dynamics.limits import Limits
    from dynamics.newton_euler import InverseDynamicsResult
    from planner.problem import PlanResult


def _save(fig: object, path: Path) -> None:
    plt = _pyplot()
    fig.tight_layout()  # type: ignore[attr-defined]
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)  # type: ignore[attr-defined]
    plt.close(fig)


def plot_phase(path: Path, result: PlanResult, title: str = "") -> None:
    """The s–ṡ phase plane: the profile, the maximum-velocity curve, the controllable set.

    Needs TOPPRA's feasible and controllable sets (``result.toppra``).
    """
    if result.toppra is None:
        raise ValueError(f"plot_phase: a {result.planner} plan has no feasible sets to draw")
    details = result.toppra
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    mvc = np.where(details.max_velocity > 0, details.max_velocity, np.nan)
    ax.plot(result.s, mvc, color="tab:red", lw=1.2, label="maximum-velocity curve (feasible)")
    ax.plot(
        result.s,
        details.controllable[:, 1],
        color="tab:orange",
        lw=1.0,
        ls="--",
        label="controllable upper bound",
    )
    ax.plot(result.retimed.s, result.retimed.sd, color="tab:blue", lw=1.5, label="planned ṡ")
    top = np.nanmax(result.sd) if result.sd.size else 1.0
    ax.set_ylim(0, 1.6 * top if top > 0 else 1.0)
    ax.set_xlim(0, 1)
    ax.set_xlabel("path parameter s")
    ax.set_ylabel("path speed ṡ (1/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "Phase plane")
    _save(fig, path)


def plot_joint_limits(
    path: Path, evaluation: InverseDynamicsResult, limits: Limits, title: str = ""
) -> None:
    """Joint velocities and accelerations over time, each against its bound (dashed)."""
    plt = _pyplot()
    js, t = evaluation.joints, evaluation.t
    names = evaluation.joint_names
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for ax, values, bounds, unit, what in (
        (axes[0], js.v, limits.velocity, "m/s", "velocity"),
        (axes[1], js.a, limits.acceleration, "m/s²", "acceleration"),
    ):
        for j, name in enumerate(names):
            ax.plot(t, values[:, j] / bounds[j], lw=1.0, label=name)
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.axhline(-1.0, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{what} / its limit")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"joint {what} relative to its limit ({unit} over {unit})", fontsize=9)
    axes[0].legend(loc="upper right", fontsize=7, ncol=5)
    axes[1].set_xlabel("time t (s)")
    fig.suptitle(title or "Joint rates against their limits")
    _save(fig, path)


def plot_drives_limits(
    path: Path, evaluation: InverseDynamicsResult, limits: Limits, title: str = ""
) -> None:
    """Driving forces over time against their bounds, and the internal force against its bound."""
    plt = _pyplot()
    ev, t = evaluation, evaluation.t
    names = ev.problem.actuator_names
    fig, axes = plt.subplots(len(names) + 1, 1, figsize=(9, 1.7 * (len(names) + 1)), sharex=True)
    for k, name in enumerate(names):
        ax = axes[k]
        ax.plot(t, ev.drive[:, k], lw=1.2, label=f"drive {name}")
        for bound in limits.drive[k]:
            ax.axhline(bound, color="tab:red", ls="--", lw=0.8)
        ax.set_ylabel(f"{name} (N)")
        ax.grid(True, alpha=0.3)
        lo, hi = ev.drive[:, k].min(), ev.drive[:, k].max()
        pad = max(0.1 * (hi - lo), 1.0)
        show_lo = (
            min(lo - pad, limits.drive[k, 0]) if lo - limits.drive[k, 0] < 3 * pad else lo - pad
        )
        show_hi = (
            max(hi + pad, limits.drive[k, 1]) if limits.drive[k, 1] - hi < 3 * pad else hi + pad
        )
        ax.set_ylim(show_lo, show_hi)
    ax = axes[-1]
    ax.plot(t, ev.internal_force, lw=1.2, color="tab:green")
    ax.axhline(limits.internal_force, color="tab:red", ls="--", lw=0.8)
    ax.set_ylabel("‖f_int‖ (N)")
    ax.set_xlabel("time t (s)")
    ax.grid(True, alpha=0.3)
    fig.suptitle(title or "Driving forces against their bounds (dashed, shown when near)")
    _save(fig, path)


__all__ = ["plot_drives_limits", "plot_joint_limits", "plot_phase"]
