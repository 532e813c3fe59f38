"""What a study computes on one case: runs its analyses and records rows and time series.

:func:`run_case` is what a worker process (local or Dask) executes for each
case of its batch (:mod:`studies.batch`); the worker writes the batch's files
itself, so that the results of a finished batch survive whatever happens to
the process that scheduled it.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from posture_align.errors import InfeasibleError, PostureAlignError
from studies.running import running_row
from studies.store import StudyStore, series_name

if TYPE_CHECKING:
    from studies.series_select import SeriesSetting

#: Methods of a ``compare`` analysis that names none.
COMPARE_METHODS = ("dc", "mp", "qp", "minmax", "polygon")
#: The metric columns every inverse-dynamics row carries.
DRIVE_METRICS = ("peak_drive", "rms_drive")


def runs_motion(analyses: Sequence[Any]) -> bool:
    """Whether one of a study's analyses runs its cases' ``[trajectory]`` (all but plans).

    ``analyses`` are :class:`~studies.config.AnalysisConfig` or their mappings.
    """
    return any(
        (a["kind"] if isinstance(a, Mapping) else a.kind) != "plan" for a in analyses
    )


def analysis_labels(analyses: list[dict[str, Any]]) -> list[str]:
    """A unique label per analysis: its ``label``, else its kind (numbered if repeated)."""
    base = [
        a.get("label") or a["kind"] + (f"-{a['method']}" if a.get("method") else "")
        for a in analyses
    ]
    return [b if base.count(b) == 1 else f"{b}-{i}" for i, b in enumerate(base)]


def run_case(payload: dict[str, Any], store: StudyStore | None = None) -> list[dict[str, Any]]:
    """Run every analysis of one case and record its outputs; returns its summary rows.

    Parameters
    ----------
    payload : dict
        ``root`` (study directory), ``case_id``, ``values`` (swept path →
        value), ``data`` (the case mapping), ``base_dir``, ``analyses`` (list of
        dicts) and ``series``, the time series to store (``[study] series``,
        :mod:`studies.series_select`; default ``"all"``).
    store : StudyStore, optional
        Collects the case's rows, configuration and time series until its
        batch is written (:mod:`studies.batch`); default a new one.

    Returns
    -------
    list of dict
        One row per analysis × method, with ``status`` ``ok``, ``infeasible``
        or ``failed`` and the ``error`` message when not ok.
    """
    from studies.case import build_case
    from studies.config import validate_case
    from studies.provenance import resolved_config, with_absolute_files

    store = store if store is not None else StudyStore(Path(payload["root"]))
    case_id, values = payload["case_id"], payload["values"]
    rows: list[dict[str, Any]] = []
    labels = analysis_labels(payload["analyses"])
    try:
        case = build_case(
            validate_case(payload["data"], case_id),
            Path(payload["base_dir"]),
            name=case_id,
            motion=runs_motion(payload["analyses"]),
            compare_file=False,  # compared once, at load (its notes are said there)
        )
    except PostureAlignError as exc:
        rows = [_row(case_id, lab, "-", values, {}, 0.0, "failed", str(exc)) for lab in labels]
        store.write_rows(case_id, rows)
        return rows
    # its files absolute: a row's config reruns it from any folder (the dataset's `config`)
    config = with_absolute_files(resolved_config(case), Path(payload["base_dir"]))
    store.write_config(case_id, config)
    series = payload.get("series", "all")
    for label, analysis in zip(labels, payload["analyses"], strict=True):
        done = _run_analysis(store, case, case_id, label, analysis, values, series)
        for r in done:  # each row's config reruns that row: its method selected
            own = row_config(config, analysis, r["method"])
            if own != config:  # else the case's, written once above, is the row's
                store.write_config(case_id, own, series_name(label, r["method"]))
        rows += done
    store.write_rows(case_id, rows)
    return rows


def row_config(config: dict[str, Any], analysis: dict[str, Any], method: str) -> dict[str, Any]:
    """The resolved case configuration that reruns one row of an analysis.

    Parameters
    ----------
    config : dict
        The case's resolved configuration (:func:`studies.provenance.resolved_config`).
    analysis : dict
        The analysis (``kind``; ``method``, the planner, for a plan).
    method : str
        The row's method: an allocation (``"polygon:center"`` names its rule),
        or for a plan its ``[plan] allocation`` (``"free"`` too).

    Returns
    -------
    dict
        A copy of ``config``: for a plan with ``[plan] method`` and
        ``allocation`` the row's (``posture-align plan``); otherwise with
        ``[allocation] method`` the row's and, as the study ran it, the
        ``[allocation]`` keys :func:`studies.allocation_keys.allocation_keys`
        passes to that method, the rule given (``posture-align
        inverse-dynamics``).
    """
    from studies.allocation_keys import allocation_keys

    if analysis["kind"] == "plan":
        return {
            **config,
            "plan": {**config["plan"], "method": analysis["method"], "allocation": method},
        }
    name, _, rule = method.partition(":")
    # as the run's options were built (studies.case.allocation_options): the keys the
    # row's method was not given are left out
    allocation = {"method": name, **allocation_keys(config["allocation"], name)}
    if rule:
        allocation["rule"] = rule
    return {**config, "allocation": allocation}


def _row(
    case_id: str,
    label: str,
    method: str,
    values: dict[str, Any],
    metrics: dict[str, Any],
    seconds: float,
    status: str,
    error: str,
) -> dict[str, Any]:
    return {
        "case": case_id,
        "analysis": label,
        "method": method,
        **values,
        **metrics,
        "seconds": seconds,
        "status": status,
        "error": error,
    }


def _methods(analysis: dict[str, Any], case: Any) -> list[str]:
    if analysis.get("allocations"):
        return list(analysis["allocations"])
    if analysis["kind"] == "compare":
        return list(COMPARE_METHODS)
    return [case.method]


def _run_analysis(
    store: StudyStore,
    case: Any,
    case_id: str,
    label: str,
    analysis: dict[str, Any],
    values: dict[str, Any],
    series: SeriesSetting = "all",
) -> list[dict[str, Any]]:
    rows = []
    shared: dict[str, Any] = {}  # the case's set-up, made by its first method, for the rest
    for method in _methods(analysis, case):
        start = time.perf_counter()
        try:
            with running_row(f"{label} {method}"):  # named in the log records it makes
                if analysis["kind"] == "plan":
                    metrics, status = _plan(store, case, case_id, label, analysis, method, series)
                else:
                    metrics, status = _inverse_dynamics(
                        store, case, case_id, label, method, series, shared
                    )
            error = "" if status == "ok" else metrics.pop("message", "")
        except InfeasibleError as exc:
            # the one limit every motion breaks, when the planner knows it (the report counts it)
            metrics, status, error = {"broken_limit": exc.limit or ""}, "infeasible", str(exc)
        except PostureAlignError as exc:
            metrics, status, error = {}, "failed", str(exc)
        except Exception as exc:  # noqa: BLE001 - a study records a case's bug and goes on
            metrics, status = {}, "failed"
            error = f"{type(exc).__name__}: {exc} ({traceback.format_exc(limit=-1).strip()})"
        rows.append(
            _row(
                case_id, label, method, values, metrics, time.perf_counter() - start, status, error
            )
        )
    return rows


def _inverse_dynamics(
    store: StudyStore,
    case: Any,
    case_id: str,
    label: str,
    method: str,
    series: SeriesSetting = "all",
    shared: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], str]:
    """One method's row; ``shared`` keeps the case's set-up for its next methods."""
    from dataclasses import replace

    from allocation import SampleStatus
    from allocation.problem import status_count, status_not
    from studies.case import allocation_options
    from studies.compare import MethodRun, metrics
    from studies.limits_check import limits_summary, worst_excess
    from studies.run import case_motion, run_inverse_dynamics
    from studies.series_select import inverse_dynamics_series
    from studies.wording import count, samples_exceed_limits, verb

    name, _, rule = method.partition(":")
    options = allocation_options(
        case.config, case.limits, name, **({"rule": rule} if rule else {})
    )
    c = replace(case, method=name, options=options)
    shared = {} if shared is None else shared
    if "motion" not in shared:  # once per analysis, outside every seconds_per_sample
        shared["motion"] = case_motion(c)
    start = time.perf_counter()
    result = run_inverse_dynamics(c, shared["motion"])
    seconds = time.perf_counter() - start
    row = metrics(MethodRun(method, result, seconds), c)
    row.pop("method")
    row["duration"] = None
    stored = inverse_dynamics_series(result, series)  # only the columns kept are made
    if stored is not None:
        store.write_series(case_id, f"{label}-{method.replace(':', '-')}", stored, case)
    bad = np.flatnonzero(status_not(result.status, SampleStatus.OK))
    if bad.size:
        beyond = status_count(result.status, SampleStatus.EXCEEDS_LIMITS)
        note = samples_exceed_limits(beyond)
        worst = worst_excess(limits_summary(result, c.limits)) if beyond else ""
        if not beyond:
            what = f"{count(int(bad.size), 'sample')} infeasible"
        elif beyond == bad.size:
            what = f"{note}, {worst}"
        else:
            exceed = verb(beyond, "exceeds", "exceed")
            what = (
                f"{count(int(bad.size), 'sample')} not ok ({beyond} {exceed} the [limits], "
                f"{worst})"
            )
        # the limits check's note (studies.limits_check.mark_limits) is said once, above
        rest = result.message.removesuffix(note).rstrip("; ") if beyond else result.message
        row["message"] = f"{what}; first at t = {result.t[bad[0]]:.6g} s" + (
            f": {rest}" if rest else ""
        )
        return row, "infeasible"  # an exceeds-limits row counts as an infeasible one
    return row, "ok"


def _plan(
    store: StudyStore,
    case: Any,
    case_id: str,
    label: str,
    analysis: dict[str, Any],
    method: str,
    series: SeriesSetting = "all",
) -> tuple[dict[str, Any], str]:
    from studies.plan_study import plan_metrics

    return plan_metrics(store, case, case_id, label, analysis["method"], method, series)
