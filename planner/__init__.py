"""Trajectory planning: one problem type in, one result type out, planners behind a registry.

Every planner is a callable ``plan(problem: PlanProblem) -> PlanResult``
(:mod:`planner.problem`): ``toppra`` (time-optimal along a path,
:mod:`planner.toppra_`) and ``ocp`` (optimal control in CasADi/IPOPT,
:mod:`planner.ocp`). :data:`PLANNERS` maps the method names to them and imports
a planner on first use, so importing this package loads neither toppra nor
CasADi. :func:`plan` runs the problem's ``method``; :func:`get_planner`
refuses an unknown name with the known ones.

Examples
--------
>>> from planner import PlanProblem, plan                          # doctest: +SKIP
>>> result = plan(PlanProblem(mechanism=mech, limits=lim, path=path))
>>> result.duration, result.check.worst
>>> from planner.ocp import OcpOptions
>>> plan(PlanProblem(mechanism=mech, limits=lim, start=a, goal=b, method="ocp",
...                  allocation="free", ocp=OcpOptions(nodes=60)))
"""

from __future__ import annotations

from planner.problem import (
    PLAN_ALLOCATIONS,
    PlanProblem,
    PlanResult,
    PlanStatus,
    Stretch,
    ToppraDetails,
)
from planner.recheck import LimitCheck, Recheck
from planner.registry import PLANNERS, Planner


def get_planner(name: str) -> Planner:
    """The planner registered as ``name``.

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the known ones).
    SolverError
        If the planner's package (toppra, casadi) is not installed.
    """
    return PLANNERS[name]


def plan(problem: PlanProblem) -> PlanResult:
    """Plan ``problem`` with the planner of its ``method``; see :class:`PlanProblem`."""
    return get_planner(problem.method)(problem)


__all__ = [
    "PLANNERS",
    "PLAN_ALLOCATIONS",
    "LimitCheck",
    "PlanProblem",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "Recheck",
    "Stretch",
    "ToppraDetails",
    "get_planner",
    "plan",
]
