"""Entry points of the optimal control: :func:`solve_ocp`, and :func:`plan` for the registry."""

from __future__ import annotations

import time

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from planner.ocp.guess import InitialGuess
from planner.ocp.problem import OcpOptions, OcpProblem
from planner.ocp.result import OcpResult, evaluate_plan
from planner.ocp.solver import OcpSolver
from planner.problem import PlanProblem, PlanResult, PlanStatus
from posture_align.errors import InfeasibleError

__all__ = ["ocp_problem", "plan", "solve_ocp"]


def solve_ocp(
    mech: Mechanism,
    limits: Limits,
    problem: OcpProblem,
    options: OcpOptions | None = None,
    guess: InitialGuess | None = None,
) -> OcpResult:
    """Plan a motion by optimal control, then re-check it densely with the exact model.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Strokes, velocity, acceleration, drive and internal-force limits.
    problem : OcpProblem
        Rest-to-rest poses or a fixed path, objective, allocation, jerk limits.
    options : OcpOptions, optional
        Nodes, smoothing, IPOPT settings, warm start, re-check density.
    guess : InitialGuess, optional
        The initial motion; default per ``options.warm_start``.

    Returns
    -------
    OcpResult
        With ``recheck`` and ``evaluation`` filled unless
        ``options.recheck_density`` is None.

    Raises
    ------
    ConfigError
        For a bad problem (a pose out of its stroke, an unknown objective, ...).
    InfeasibleError
        If IPOPT fails; the message names its status and the worst constraint.
    """
    options = options or OcpOptions()
    result = OcpSolver(mech, limits, problem, options).solve(guess)
    if options.recheck_density is None:
        return result
    return evaluate_plan(mech, limits, result, options.recheck_density, options.recheck_allocation)


def ocp_problem(problem: PlanProblem) -> OcpProblem:
    """The optimal-control problem of a planning problem (its poses or path, objective, jerk)."""
    return OcpProblem(
        start=problem.start,
        goal=problem.goal,
        via=list(problem.via),
        path=problem.path,
        objective=problem.objective,
        weights=problem.weights,
        duration=problem.duration,
        allocation=problem.allocation,
        jerk=problem.jerk,
    )


def plan(problem: PlanProblem) -> PlanResult:
    """The ``ocp`` planner: solve by optimal control, re-check densely, as a :class:`PlanResult`.

    The options are ``problem.ocp`` (default :class:`OcpOptions`), with the
    re-check at ``problem.recheck_density`` samples per interval (>= 10) and,
    for ``free``, with ``problem.recheck_allocation``. A plan whose re-check
    exceeds ``problem.violation_tol`` is returned (``result.ok(tol)`` is then
    False) for the caller to report; a solve that fails raises.

    Raises
    ------
    ConfigError
        For a bad problem (see :class:`OcpProblem`).
    InfeasibleError
        If the start or goal cannot be held, or IPOPT fails.
    """
    start = time.perf_counter()
    options = problem.ocp or OcpOptions()
    solver = OcpSolver(problem.mechanism, problem.limits, ocp_problem(problem), options)
    solved = solver.solve()
    now = time.perf_counter()
    density = problem.recheck_density
    result = evaluate_plan(
        problem.mechanism, problem.limits, solved, density, problem.recheck_allocation
    )
    if result.recheck is None or result.evaluation is None:  # pragma: no cover
        raise InfeasibleError("the optimal-control plan was not re-checked")
    retimed = result.retimed(density)
    grid = retimed.grid_index
    timings = {
        "setup": result.setup_time,
        **{k: v for k, v in result.timing.items() if k != "total"},
        "solve": result.solve_time,
        "recheck": time.perf_counter() - now,
        "total": time.perf_counter() - start,
    }
    return PlanResult(
        planner="ocp",
        allocation=result.allocation,
        recheck_allocation=result.recheck.allocation,
        duration=float(result.T),
        s=retimed.s[grid],
        sd=retimed.sd[grid],
        sdd=retimed.sdd[grid[:-1]],
        t_grid=result.t,
        retimed=retimed,
        trajectory=result.to_trajectory(density),
        evaluation=result.evaluation,
        check=result.recheck,
        status=PlanStatus(result.status.value),
        solver_status=result.ipopt_status,
        iterations=result.iterations,
        seconds=result.setup_time + result.solve_time,
        timings=timings,
        ocp=result,
    )
