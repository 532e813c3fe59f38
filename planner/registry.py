"""The planner registry: method name → ``plan(problem: PlanProblem) -> PlanResult``.

Lazy (:class:`allocation.registry.LazyRegistry`): the names are known up
front and a planner's module — with toppra or CasADi — is imported when the
planner is first looked up, so ``import planner`` loads neither.
"""

from __future__ import annotations

from collections.abc import Callable

from allocation.registry import LazyRegistry
from planner.problem import PLANNER_TARGETS, PlanProblem, PlanResult

Planner = Callable[[PlanProblem], PlanResult]

#: Method name → planner: ``toppra`` (time-optimal path parameterisation,
#: :mod:`planner.toppra_`) and ``ocp`` (optimal control, :mod:`planner.ocp`).
PLANNERS: LazyRegistry[Planner] = LazyRegistry(PLANNER_TARGETS, "plan.method")

__all__ = ["PLANNERS", "Planner"]
