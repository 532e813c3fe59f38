"""Planning analyses of a study: plan the case with a planner and an allocation."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from studies.store import StudyStore
from studies.wording import samples_exceed_limits

if TYPE_CHECKING:
    from studies.series_select import SeriesSetting


def plan_metrics(
    store: StudyStore,
    case: Any,
    case_id: str,
    label: str,
    planner: str,
    allocation: str,
    series: SeriesSetting = "all",
) -> tuple[dict[str, Any], str]:
    """Plan the case and return (metrics, status); records the series ``series`` keeps.

    The case is planned with ``planner`` (``[plan] method``) for
    ``allocation`` through the one planner API (:func:`studies.planning.plan_case`).
    The metrics are those of an inverse-dynamics row evaluated densely on the
    plan (peak and RMS drives, internal force, ...; its excesses at the plan's
    tolerance :func:`studies.limits_check.plan_tolerance`, recorded as
    ``limits_rel_tol``, so that they agree with its status), the ``duration`` (s),
    the largest relative excess of any limit on the re-check
    (``max_limit_excess``) and, for a solver that iterates, its iterations
    (``ipopt_iterations``). A plan whose re-check exceeds ``[plan]
    violation_tol``, or whose samples exceed the [limits]
    (:mod:`studies.limits_check`), is ``infeasible``. The time series stored
    are those the study's ``series`` setting keeps (:func:`studies.series_select.plan_series`);
    the metrics are computed from the whole result whatever it keeps.
    """
    from studies.compare import MethodRun, metrics
    from studies.limits_check import mark_limits, plan_tolerance
    from studies.planning import plan_case

    config = case.config.model_copy(
        update={
            "plan": case.config.plan.model_copy(
                update={"method": planner, "allocation": allocation}
            )
        }
    )
    case = replace(case, config=config)
    problem, result = plan_case(case)
    tol = plan_tolerance(problem.violation_tol)  # the excess the plan's re-check accepts
    evaluation = mark_limits(result.evaluation, problem.limits, tol)
    row = metrics(MethodRun(allocation, evaluation, result.seconds), case, tol)
    row.pop("method")
    row["duration"] = float(result.duration)
    row["max_limit_excess"] = float(result.check.largest_excess)
    if result.iterations is not None:
        row["ipopt_iterations"] = int(result.iterations)
    _write(store, case, case_id, f"{label}-{allocation}", result, series)
    if not result.ok(problem.violation_tol):
        worst = result.check.worst
        row["message"] = (
            f"the re-check finds {worst.kind} {worst.name} beyond its "
            f"bound by {100 * worst.excess:.3g} %"
        )
        return row, "infeasible"
    if row["exceeds_limits_samples"]:
        row["message"] = samples_exceed_limits(int(row["exceeds_limits_samples"]))
        return row, "infeasible"  # counted as an infeasible row
    return row, "ok"


def _write(
    store: StudyStore, case: Any, case_id: str, name: str, result: Any, setting: SeriesSetting
) -> None:
    from studies.series_select import plan_series

    series = plan_series(result, case.mechanism.closure, setting)
    if series is not None:
        store.write_series(case_id, name, series, case)
