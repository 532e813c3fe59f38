"""Planning analyses of a study (filled in when the planners land)."""

from __future__ import annotations

from typing import Any

from dynamics.errors import ConfigError
from studies.store import StudyStore


def plan_metrics(
    store: StudyStore, case: Any, case_id: str, label: str, planner: str, allocation: str
) -> tuple[dict[str, Any], str]:
    """Plan the case's path and return (metrics, status)."""
    raise ConfigError(
        f"analysis {label}: planning analyses need the {planner} planner, "
        "which is not available in this version"
    )
