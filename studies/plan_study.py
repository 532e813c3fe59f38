"""Planning analyses of a study: plan the case's [path] with a planner and an allocation."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from studies.store import StudyStore


def plan_metrics(store: StudyStore, case: Any, case_id: str, label: str, planner: str,
                 allocation: str) -> tuple[dict[str, Any], str]:
    """Plan the case's path and return (metrics, status); writes the trajectory as Parquet.

    The metrics are those of an inverse-dynamics row evaluated densely on the
    plan (peak and RMS drives, internal force, ...), the ``duration`` (s),
    the plan time and the largest relative excess of any limit on the
    re-check (``max_limit_excess``).
    """
    from planner import get_planner
    from studies.commands.plan import TRAJECTORY_COLUMNS, build_plan_problem
    from studies.compare import MethodRun, metrics
    from studies.output import forces_columns

    config = case.config.model_copy(
        update={"plan": case.config.plan.model_copy(update={"method": planner,
                                                             "allocation": allocation})})
    problem = build_plan_problem(replace(case, config=config))
    result = get_planner(planner)(problem)
    row = metrics(MethodRun(allocation, result.evaluation, result.seconds), case)
    row.pop("method")
    row["duration"] = float(result.duration)
    row["max_limit_excess"] = float(max((c.excess for c in result.check.checks), default=0.0))
    r, tr = result.retimed, result.trajectory
    values = np.column_stack([r.t, r.s, r.sd, r.sdd, tr.q, tr.qd, tr.qdd])
    series: dict[str, Any] = {n: values[:, k] for k, n in enumerate(TRAJECTORY_COLUMNS)}
    names, cols = forces_columns(result.evaluation)
    series.update({f"force_{n}" if n in series else n: cols[:, k]
                   for k, n in enumerate(names)})
    store.write_series(case_id, f"{label}-{allocation}", series)
    return row, "ok"
