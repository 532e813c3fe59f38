"""Planning analyses of a study: plan the case's [path] with a planner and an allocation."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from posture_align.errors import InfeasibleError
from studies.store import StudyStore


def plan_metrics(
    store: StudyStore, case: Any, case_id: str, label: str, planner: str, allocation: str
) -> tuple[dict[str, Any], str]:
    """Plan the case's path and return (metrics, status); writes the trajectory as Parquet.

    The metrics are those of an inverse-dynamics row evaluated densely on the
    plan (peak and RMS drives, internal force, ...), the ``duration`` (s),
    the plan time and the largest relative excess of any limit on the
    re-check (``max_limit_excess``).
    """
    from planner import get_planner
    from studies.commands.plan import build_plan_problem
    from studies.compare import MethodRun, metrics

    config = case.config.model_copy(
        update={
            "plan": case.config.plan.model_copy(
                update={"method": planner, "allocation": allocation}
            )
        }
    )
    case = replace(case, config=config)
    if planner == "ocp":
        return _ocp_metrics(store, case, case_id, label, allocation)
    problem = build_plan_problem(case)
    result = get_planner(planner)(problem)
    row = metrics(MethodRun(allocation, result.evaluation, result.seconds), case)
    row.pop("method")
    row["duration"] = float(result.duration)
    row["max_limit_excess"] = float(max((c.excess for c in result.check.checks), default=0.0))
    r, tr = result.retimed, result.trajectory
    values = np.column_stack([r.t, r.s, r.sd, r.sdd, tr.q, tr.qd, tr.qdd])
    _write(store, case_id, f"{label}-{allocation}", values, result.evaluation)
    return row, "ok"


def _write(
    store: StudyStore, case_id: str, name: str, values: np.ndarray, evaluation: Any
) -> None:
    from studies.commands.plan import TRAJECTORY_COLUMNS
    from studies.output import forces_columns

    series: dict[str, Any] = {n: values[:, k] for k, n in enumerate(TRAJECTORY_COLUMNS)}
    names, cols = forces_columns(evaluation)
    series.update({f"force_{n}" if n in series else n: cols[:, k] for k, n in enumerate(names)})
    store.write_series(case_id, name, series)


def _ocp_metrics(
    store: StudyStore, case: Any, case_id: str, label: str, allocation: str
) -> tuple[dict[str, Any], str]:
    from planner.ocp import solve_ocp
    from studies.commands.plan_ocp import ocp_options, ocp_problem
    from studies.compare import MethodRun, metrics

    problem, _ = ocp_problem(case)
    result = solve_ocp(case.mechanism, case.limits, problem, ocp_options(case))
    rc = result.recheck
    if rc is None:  # pragma: no cover - solve_ocp always re-checks
        raise InfeasibleError("the optimal-control plan was not re-checked")
    seconds = result.setup_time + result.solve_time
    row = metrics(MethodRun(allocation, rc.evaluation, seconds), case)
    row.pop("method")
    row["duration"] = float(result.T)
    row["max_limit_excess"] = float(rc.worst.excess)
    row["ipopt_iterations"] = int(result.iterations)
    d = result.dense(case.config.plan.recheck_density)
    values = np.column_stack([d["t"], d["s"], d["sd"], d["sdd"], d["q"], d["qd"], d["qdd"]])
    _write(store, case_id, f"{label}-{allocation}", values, rc.evaluation)
    if not rc.ok(case.config.plan.violation_tol):
        row["message"] = (
            f"the re-check finds {rc.worst.kind} {rc.worst.name} beyond its "
            f"bound by {100 * rc.worst.excess:.3g} %"
        )
        return row, "infeasible"
    return row, "ok"
