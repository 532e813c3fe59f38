"""Trajectory planning along a geometric path: one module per planner behind a registry.

Every planner is a callable ``plan(problem: PlanProblem) -> PlanResult``
(:mod:`planner.problem`); :data:`PLANNERS` maps method names to them, and
:func:`get_planner` refuses an unknown name with the known ones. A planner
whose dependencies are missing is simply not registered.
"""

from __future__ import annotations

from collections.abc import Callable

from planner.problem import PLAN_ALLOCATIONS, PlanProblem, PlanResult, Stretch
from posture_align.errors import ConfigError

Planner = Callable[[PlanProblem], PlanResult]

#: Method name → planner.
PLANNERS: dict[str, Planner] = {}

try:
    from planner.toppra_ import plan as _toppra_plan
except ImportError:  # toppra not installed
    pass
else:
    PLANNERS["toppra"] = _toppra_plan


def get_planner(name: str) -> Planner:
    """The planner registered as ``name``; an unknown name lists the known ones."""
    try:
        return PLANNERS[name]
    except KeyError:
        raise ConfigError(
            f"plan.method: unknown or unavailable planner {name!r}; known: {', '.join(PLANNERS)}"
        ) from None


__all__ = [
    "PLANNERS",
    "PLAN_ALLOCATIONS",
    "PlanProblem",
    "PlanResult",
    "Planner",
    "Stretch",
    "get_planner",
]
