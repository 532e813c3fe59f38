"""Figures of a plan: the phase plane, joint rates and drives against their limits."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from studies.limits_check import REL_TOL
from studies.plots import (
    LINE_STYLES,
    Bounded,
    Series,
    _pyplot,
    bounded_panels,
    plot_drives,
    save,
)

if TYPE_CHECKING:
    from dynamics.limits import Limits
    from dynamics.newton_euler import InverseDynamicsResult
    from planner.problem import PlanProblem, PlanResult


def _save(fig: Any, path: Path) -> Any:
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    return save(fig, path)


def plot_phase(path: Path, result: PlanResult, title: str = "") -> Any:
    """The phase plane of a plan; returns the figure (written and closed).

    TOPPRA: the s–ṡ plane with the profile, the maximum-velocity curve and the
    controllable set. Optimal control along a path: the s–ṡ profile sampled
    exactly between the nodes, the nodes marked (there are no feasible sets to
    draw). Optimal control rest to rest (s = t / T): each pose coordinate's
    rate against the coordinate, nodes marked.
    """
    plt = _pyplot()
    if result.toppra is not None:
        details = result.toppra
        fig, ax = plt.subplots(figsize=(9, 4.8), layout="constrained")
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
        _phase_axes(ax, title or "Phase plane")
        return _save(fig, path)
    if result.ocp is None:
        raise ValueError(f"plot_phase: a {result.planner} plan has nothing to draw")
    ocp = result.ocp
    dense = ocp.dense(10)
    if ocp.path is not None:
        fig, ax = plt.subplots(figsize=(9, 4.8), layout="constrained")
        ax.plot(dense["s"], dense["sd"], color="tab:blue", lw=1.5, label="planned ṡ (exact)")
        ax.plot(result.s, result.sd, "o", ms=3, color="tab:blue", label="nodes")
        top = float(np.nanmax(dense["sd"])) if dense["sd"].size else 1.0
        ax.set_ylim(0, 1.15 * top if top > 0 else 1.0)
        _phase_axes(ax, (title or "Phase plane") + " — optimal control, no feasible sets drawn")
        return _save(fig, path)
    names = ocp.coordinates.names
    units = {"x": "m", "y": "m", "z": "m"}
    fig, axes = plt.subplots(
        1, len(names), figsize=(4 * len(names), 4.2), squeeze=False, layout="constrained"
    )
    nodes = ocp.t
    for i, (ax, name) in enumerate(zip(axes[0], names, strict=True)):
        unit = units.get(name, "rad")
        ax.plot(dense["q"][:, i], dense["qd"][:, i], color=f"C{i}", lw=1.4, label="planned")
        ax.plot(ocp.q[:, i], ocp.qd[:, i], "o", ms=3, color=f"C{i}", label="nodes")
        ax.set_xlabel(f"{name} ({unit})")
        ax.set_ylabel(f"rate of {name} ({unit}/s)")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{name}: {nodes.size} nodes", fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.15), ncol=2)
    fig.suptitle(
        (title or "Phase portraits")
        + " — rest to rest: each coordinate's rate against the coordinate"
    )
    return _save(fig, path)


def _phase_axes(ax: Any, title: str) -> None:
    ax.set_xlim(0, 1)
    ax.set_xlabel("path parameter s (1)")
    ax.set_ylabel("path speed ṡ (1/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(title, fontsize=10)


def plot_jerk(path: Path, problem: PlanProblem, result: PlanResult, title: str = "") -> Any:
    """Joint jerks of an optimal-control plan against its jerk limits; returns the figure.

    The jerks are evaluated exactly on the planned motion at the re-check's
    samples (``plan.recheck_density`` per interval), as the re-check measures
    them; one panel per joint, ±limit dashed where the joint has one.
    """
    if result.ocp is None or result.ocp.jerk_limits is None:
        raise ValueError("plot_jerk: only an optimal-control plan with jerk limits has jerks")
    from planner.casadi_model import CasadiModel

    ocp, mech = result.ocp, problem.mechanism
    d = ocp.dense(problem.recheck_density)
    joint_jerk = CasadiModel(mech, friction=False).joint_jerk.map(d["t"].size)
    jerk = np.array(joint_jerk(d["q"].T, d["qd"].T, d["qdd"].T, d["qddd"].T)).T
    limits = np.asarray(ocp.jerk_limits, float)
    panels = [
        Bounded(
            name,
            "m/s³",
            -float(limits[j]) if np.isfinite(limits[j]) else None,
            float(limits[j]) if np.isfinite(limits[j]) else None,
            j,
            f"jerk {name}",
        )
        for j, name in enumerate(mech.joint_names)
    ]
    fig = bounded_panels(
        [Series("planned", d["t"], jerk)],
        panels,
        title or "Joint jerks against their limits",
        rel_tol=problem.violation_tol,
    )
    return _save(fig, path)


def plot_joint_limits(
    path: Path, evaluation: InverseDynamicsResult, limits: Limits, title: str = ""
) -> Any:
    """Joint velocities and accelerations over time, each against its bound (dashed)."""
    plt = _pyplot()
    js, t = evaluation.joints, evaluation.t
    names = evaluation.joint_names
    fig, axes = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True, layout="constrained")
    for ax, values, bounds, unit, what in (
        (axes[0], js.v, limits.velocity, "m/s", "velocity"),
        (axes[1], js.a, limits.acceleration, "m/s²", "acceleration"),
    ):
        for j, name in enumerate(names):  # past 10 joints the colours repeat: the style does not
            style = LINE_STYLES[(j // 10) % len(LINE_STYLES)]
            ax.plot(t, values[:, j] / bounds[j], lw=1.0, ls=style, color=f"C{j % 10}", label=name)
        ax.axhline(1.0, color="k", ls="--", lw=0.8, label="±limit")
        ax.axhline(-1.0, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{what} / its limit (1)")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"joint {what} relative to its limit ({unit} over {unit})", fontsize=9)
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside lower center", fontsize=7, ncol=10
    )
    axes[1].set_xlabel("time t (s)")
    fig.suptitle(title or "Joint rates against their limits")
    return _save(fig, path)


def plot_drives_limits(
    path: Path,
    evaluation: InverseDynamicsResult,
    limits: Limits,
    title: str = "",
    rel_tol: float = REL_TOL,
) -> Any:
    """Driving forces and ‖f_int‖ of the re-check against their bounds; returns the figure.

    One panel per actuator and one for ‖f_int‖ (:func:`studies.plots.plot_drives`):
    bounds dashed and labelled, samples beyond a bound by more than ``rel_tol``
    of it (the plan's limits check) marked.
    """
    return plot_drives(
        path, evaluation, title or "Driving forces against their bounds", limits, rel_tol
    )


__all__ = ["plot_drives_limits", "plot_jerk", "plot_joint_limits", "plot_phase"]
