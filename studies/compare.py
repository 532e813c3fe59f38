"""Allocation strategies side by side on one case: the figures users compare them by."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from allocation import SampleStatus, get_allocator
from allocation.problem import status_count
from dynamics.newton_euler import InverseDynamicsResult
from posture_align.errors import ConfigError, PostureAlignError
from studies.allocation_keys import method_and_rule
from studies.case import Case, allocation_options
from studies.limits_check import REL_TOL, drive_excess, internal_force_excess
from studies.run import case_motion, run_inverse_dynamics


@dataclass(frozen=True)
class MethodRun:
    """One strategy's result on the case.

    Attributes
    ----------
    label : str
        As given on the command line, e.g. ``"polygon:center"``.
    result : InverseDynamicsResult
        The computed case.
    seconds : float
        Wall time of the whole inverse dynamics with this strategy, s.
    """

    label: str
    result: InverseDynamicsResult
    seconds: float


def parse_methods(text: str) -> list[tuple[str, str, dict[str, Any]]]:
    """``"dc,qp,polygon:center"`` → [(label, method, extra options)], validated.

    A ``:rule`` suffix selects the rule of ``polygon``.
    """
    out = []
    for raw in (m.strip() for m in text.split(",")):
        if not raw:
            continue
        method, rule = method_and_rule(raw, "--methods")
        try:  # its backend too (a missing package), before any method runs
            get_allocator(method)
        except PostureAlignError as exc:
            raise type(exc)(f"--methods: {raw}: {exc}") from None
        out.append((raw, method, {} if rule is None else {"rule": rule}))
    if not out:
        raise ConfigError(f"--methods: {text!r} names no method")
    labels = [label for label, _, _ in out]
    dup = {x for x in labels if labels.count(x) > 1}
    if dup:
        raise ConfigError(f"--methods: {', '.join(sorted(dup))} given twice")
    return out


def run_methods(case: Case, methods: list[tuple[str, str, dict[str, Any]]]) -> list[MethodRun]:
    """Run the case once per strategy (stroke check included).

    The motion's kinematics, stroke check and Newton–Euler set-up are
    computed once, before the strategies and outside their timings: every
    strategy's seconds are its own allocation and friction fixed point on them
    (:func:`studies.run.case_motion`).
    """
    motion = case_motion(case)
    runs = []
    for label, method, extra in methods:
        options = allocation_options(case.config, case.limits, method, **extra)
        c = replace(case, method=method, options=options)
        start = time.perf_counter()
        result = run_inverse_dynamics(c, motion)
        runs.append(MethodRun(label, result, time.perf_counter() - start))
    return runs


def metrics(run: MethodRun, case: Case, rel_tol: float = REL_TOL) -> dict[str, Any]:
    """One row of the comparison table.

    Its excesses (``drive_excess_<act>``, ``max_drive_violation``,
    ``max_f_int_violation``) are the limits check's at the relative tolerance
    ``rel_tol`` (:data:`~studies.limits_check.REL_TOL` for an inverse
    dynamics, :func:`~studies.limits_check.plan_tolerance` for a plan), which
    the row records as ``limits_rel_tol``: they are above 0 exactly when a
    sample is beyond the limits, as its statuses say.
    """
    r = run.result
    names = r.problem.actuator_names
    drive = np.abs(r.drive)
    # the largest excesses as the limits check counts them: within the tolerance
    # max(rel_tol × the drive's larger bound magnitude, ABS_TOL) 0, a value that is not
    # finite beyond by inf
    excess = drive_excess(r.drive, case.limits, rel_tol).max(axis=0, initial=0.0)
    v_drive = float(np.max(excess, initial=0.0))
    internal = internal_force_excess(r.internal_force, case.limits, rel_tol)
    v_int = float(np.max(internal, initial=0.0))
    row: dict[str, Any] = {"method": run.label}
    statuses = r.status.tolist()  # counted by list.count (allocation.problem.status_count)
    exceeding = statuses.count(SampleStatus.EXCEEDS_LIMITS)
    peak = drive.max(axis=0)
    for k, name in enumerate(names):
        row[f"peak_drive_{name}"] = float(peak[k])
    with np.errstate(over="ignore"):  # a drive near the float range: its rms is inf, no warning
        # each actuator's column a contiguous row: numpy's pairwise sum of each, as of
        # the column alone (a reduction down the sample axis would add row by row)
        rms = np.sqrt(np.mean(np.ascontiguousarray(drive.T) ** 2, axis=1))
    for k, name in enumerate(names):
        row[f"rms_drive_{name}"] = float(rms[k])
    for k, name in enumerate(names):  # signed bounds: the peak |drive| alone cannot tell
        row[f"drive_excess_{name}"] = float(excess[k])
    row.update(
        peak_f_int=float(r.internal_force.max()),
        peak_lateral_force=float(r.lateral_force.max()),
        max_residual=float(r.residual.max()),
        max_drive_violation=v_drive,
        max_f_int_violation=v_int,
        limits_rel_tol=float(rel_tol),
        infeasible_samples=r.n - statuses.count(SampleStatus.OK) - exceeding,
        exceeds_limits_samples=exceeding,
        friction_not_converged=r.n - status_count(r.friction_status, SampleStatus.OK),
        seconds=run.seconds,
        seconds_per_sample=run.seconds / r.n,
    )
    return row


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """The comparison as a terminal table: one row per method."""
    if not rows:
        return ""
    acts = [k.removeprefix("peak_drive_") for k in rows[0] if k.startswith("peak_drive_")]
    head = (
        f"{'method':<16}"
        + "".join(f"{'peak ' + a:>11}" for a in acts)
        + f"{'peak f_int':>12}{'lateral':>10}{'residual':>10}{'violation':>11}"
        f"{'infeas.':>8}{'exceeds':>8}{'µs/sample':>11}"
    )
    lines = [head, "-" * len(head)]
    for row in rows:
        viol = max(row["max_drive_violation"], row["max_f_int_violation"])
        lines.append(
            f"{row['method']:<16}"
            + "".join(f"{row['peak_drive_' + a]:>11.2f}" for a in acts)
            + f"{row['peak_f_int']:>12.3f}{row['peak_lateral_force']:>10.2f}"
            f"{row['max_residual']:>10.1e}{viol:>11.3g}{row['infeasible_samples']:>8d}"
            f"{row['exceeds_limits_samples']:>8d}{1e6 * row['seconds_per_sample']:>11.2f}"
        )
    lines.append(
        "forces N; violation = largest excess over a drive or internal-force bound, N; "
        "infeas. = samples no allocation of the method could hold, exceeds = samples "
        "beyond the [limits]"
    )
    return "\n".join(lines)
