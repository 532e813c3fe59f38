"""Scalar figures of an inverse-dynamics result: what a person compares first."""

from __future__ import annotations

from typing import Any

import numpy as np

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import InverseDynamicsResult


def machine_facts(mech: Mechanism) -> dict[str, Any]:
    """The machine's mobility for a summary: DOF, coordinates, actuators, r (MODEL.md §8).

    ``mobility`` is :meth:`Mechanism.mobility`'s one line; the other keys are
    its figures, JSON-ready.
    """
    return {
        "mobility": mech.mobility(),
        "dof": mech.dof,
        "coordinates": list(mech.coordinates.names),
        "actuators": list(mech.actuator_names),
        "redundancy": mech.redundancy,
    }


def summarize(
    result: InverseDynamicsResult, seconds: float, limits: Limits | None = None
) -> dict[str, Any]:
    """Peak and RMS |drive| per actuator, peak internal force, max residual and timing.

    Parameters
    ----------
    result : InverseDynamicsResult
        The computed case.
    seconds : float
        Wall time of the computation, s.
    limits : Limits, optional
        The case's limits: adds ``exceeds_limits``
        (:func:`studies.limits_check.limits_summary`).

    Returns
    -------
    dict
        JSON-ready: forces in N, times in s.
    """
    names = result.problem.actuator_names
    drive = np.abs(result.drive)
    bad = np.flatnonzero(~result.converged)
    out: dict[str, Any] = {
        "method": result.method,
        "samples": result.n,
        "peak_drive": {n: float(v) for n, v in zip(names, drive.max(axis=0), strict=True)},
        "rms_drive": {  # a drive near the float range squares to inf: that rms is inf
            n: float(v) for n, v in zip(names, _rms(drive), strict=True)
        },
        "peak_internal_force": float(result.internal_force.max()),
        "peak_lateral_force": float(result.lateral_force.max()),
        "max_residual": float(result.residual.max()),
        "friction_iterations": result.iterations,
        "friction_not_converged": int(bad.size),
        "friction_not_converged_times": [float(result.t[k]) for k in bad[:20]],
        "seconds": seconds,
        "seconds_per_sample": seconds / result.n,
    }
    if limits is not None:
        from studies.limits_check import limits_summary

        out["exceeds_limits"] = limits_summary(result, limits)
    return out


def format_table(summary: dict[str, Any]) -> str:
    """The summary as a terminal table: one row per actuator, then the scalars."""
    rows = [f"{'actuator':<10}{'peak |drive| N':>16}{'RMS |drive| N':>16}"]
    for name, peak in summary["peak_drive"].items():
        rows.append(f"{name:<10}{peak:>16.3f}{summary['rms_drive'][name]:>16.3f}")
    rows.append("")
    if "machine" in summary:
        rows.append(f"machine               {summary['machine']['mobility']}")
    rows += [
        f"method                {summary['method']}",
        f"samples               {summary['samples']}",
        f"peak internal force   {summary['peak_internal_force']:.6g} N",
        f"peak rod lateral force {summary['peak_lateral_force']:.6g} N",
        f"max residual          {summary['max_residual']:.3g}",
        f"friction iterations   {summary['friction_iterations']}"
        + (
            f" ({summary['friction_not_converged']} samples NOT converged)"
            if summary["friction_not_converged"]
            else ""
        ),
        f"time                  {summary['seconds']:.4g} s "
        f"({per_sample(summary['seconds_per_sample'])} per sample)",
    ]
    if summary.get("exceeds_limits", {}).get("count"):
        from studies.limits_check import format_limits

        rows.append(format_limits(summary["exceeds_limits"]))
    return "\n".join(rows)


def per_sample(seconds: float) -> str:
    """A time per sample in the unit that reads best: ``39.7 µs``, ``3.68 ms``, ``1.2 s``."""
    seconds = float(f"{seconds:.3g}")  # rounded first: 9.996e-4 s is 1 ms, not 1e+03 µs
    if seconds >= 1.0:
        return f"{seconds:.3g} s"
    if seconds >= 1e-3:
        return f"{1e3 * seconds:.3g} ms"
    return f"{1e6 * seconds:.3g} µs"


def _rms(values: np.ndarray) -> np.ndarray:
    """Root mean square of each column, without numpy's overflow warning (inf stays inf)."""
    with np.errstate(over="ignore"):
        return np.asarray(np.sqrt((values**2).mean(axis=0)))
