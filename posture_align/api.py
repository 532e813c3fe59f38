"""The facade's entry points: each hands its arguments to the library function doing the work."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynamics.mechanism import Mechanism
    from dynamics.newton_euler import InverseDynamicsResult
    from dynamics.trajectory import Trajectory
    from planner import PlanProblem, PlanResult
    from studies.case import Case

__all__ = ["inverse_dynamics", "plan"]


def inverse_dynamics(
    case: Case | Mechanism,
    trajectory: Trajectory | None = None,
    method: str | None = None,
    options: Mapping[str, Any] | Any | None = None,
    **kwargs: Any,
) -> InverseDynamicsResult:
    """The inverse dynamics of a case, or of a machine along a trajectory.

    Parameters
    ----------
    case : Case or Mechanism
        A loaded case (:func:`posture_align.load_case`), or a machine.
    trajectory : Trajectory, optional
        The motion; required with a machine, refused with a case.
    method : str, optional
        Allocation method (``"dc"``, ``"qp"``, …); default the case's, or ``"dc"``.
    options : mapping or typed options, optional
        The method's options; with a case they are read from its config.
    **kwargs
        With a machine: ``limits`` (:class:`dynamics.limits.Limits`, default
        the machine's own, as a case without ``[limits]``), and ``tol`` (N)
        and ``max_iter`` of the friction fixed point.

    Returns
    -------
    InverseDynamicsResult
        ``t`` (n,), s; ``drive`` (n, n_actuators), N; ``internal_force`` (n,), N;
        ``status`` (n,); and the kinematics, joint forces and friction.

    Raises
    ------
    ConfigError
        For bad arguments (naming them), an unknown method or a motion out of
        stroke: a machine's motion is checked against its limits' strokes, and
        its samples beyond their bounds are marked, as a case's are.
    """
    from dynamics.mechanism import Mechanism
    from posture_align.errors import ConfigError

    if isinstance(case, Mechanism):
        if trajectory is None:
            raise ConfigError("inverse_dynamics: a machine needs a trajectory")
        from studies.run import machine_inverse_dynamics

        return machine_inverse_dynamics(case, trajectory, method or "dc", options, **kwargs)
    if trajectory is not None or options is not None or kwargs:
        raise ConfigError(
            "inverse_dynamics: a case carries its own trajectory, options and tolerances; "
            "pass a machine and a trajectory instead, or change the case file"
        )
    from studies.entry import with_method
    from studies.run import run_inverse_dynamics

    return run_inverse_dynamics(case if method is None else with_method(case, method))


def plan(case: Case | PlanProblem) -> PlanResult:
    """Plan a case with its ``[plan] method`` (``toppra`` or ``ocp``), or plan a problem.

    Parameters
    ----------
    case : Case or PlanProblem
        A loaded case with ``[plan]`` (and ``[path]`` or start and goal), or a
        problem built in Python.

    Returns
    -------
    PlanResult
        ``duration`` (s), the planned ``trajectory``, the dense re-check with
        the largest excess per limit, timings and the solver's status; the same
        type for both planners.

    Raises
    ------
    ConfigError
        For a bad ``[path]`` or ``[plan]``, naming the field.
    InfeasibleError
        If no motion meets the limits.
    """
    from planner import PlanProblem
    from planner import plan as run

    if isinstance(case, PlanProblem):
        return run(case)
    from studies.planning import plan_case

    return plan_case(case)[1]
