"""Running a case: the stroke check, the inverse dynamics, then the limits check."""

from __future__ import annotations

from dynamics.kinematics import joint_state, platform_state
from dynamics.limits import check_strokes
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from studies.case import Case
from studies.limits_check import mark_limits


def check_case_strokes(case: Case) -> None:
    """Refuse a motion that leaves the strokes.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    js = joint_state(case.mechanism, platform_state(case.mechanism, case.trajectory))
    check_strokes(case.mechanism, case.limits, js.d, case.trajectory.t)


def run_inverse_dynamics(case: Case) -> InverseDynamicsResult:
    """Refuse a motion that leaves the strokes, then compute its inverse dynamics.

    Samples whose drives or internal force leave the case's ``[limits]`` are
    marked ``exceeds-limits`` (:func:`studies.limits_check.mark_limits`),
    whatever the allocation.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    check_case_strokes(case)
    result = inverse_dynamics(
        case.mechanism,
        case.trajectory,
        case.method,
        case.options,
        tol=case.friction_tol,
        max_iter=case.max_iter,
    )
    return mark_limits(result, case.limits)
