"""Running a case: the stroke check, the inverse dynamics, then the limits check."""

from __future__ import annotations

import weakref
from typing import Any

from dynamics.kinematics import JointState, PlatformState, joint_state, platform_state
from dynamics.limits import check_strokes
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from studies.case import Case
from studies.limits_check import mark_limits

#: The machine, motion and limits last found within the strokes in this process, with
#: the motion's platform and joint states (at most one entry): the methods of one case,
#: each run on the same three immutable objects, check them and compute the states
#: once. The motion is held by a weak reference whose end drops the entry, so the
#: states live no longer than the case's trajectory.
_WITHIN: list[tuple[Any, ...]] = []


def _forget(_: object) -> None:
    _WITHIN.clear()


def case_kinematics(case: Case) -> tuple[PlatformState, JointState]:
    """The case motion's platform and joint states, once it is found within the strokes.

    Computed unless this very machine, motion and limits (the same objects,
    all immutable) were the last found within the strokes; then the states
    found then are returned. :func:`run_inverse_dynamics` hands them to every
    method of a case, so a case's kinematics are computed once, not once per
    method.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    for mech, motion, limits, ps, js in _WITHIN[:1]:  # a copy: another thread may clear it
        if mech is case.mechanism and motion() is case.trajectory and limits is case.limits:
            return ps, js
    _WITHIN.clear()
    ps = platform_state(case.mechanism, case.trajectory)
    js = joint_state(case.mechanism, ps)
    check_strokes(case.mechanism, case.limits, js.d, case.trajectory.t)
    motion = weakref.ref(case.trajectory, _forget)
    _WITHIN[:] = [(case.mechanism, motion, case.limits, ps, js)]
    return ps, js


def check_case_strokes(case: Case) -> None:
    """Refuse a motion that leaves the strokes (:func:`case_kinematics`, its states kept).

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    case_kinematics(case)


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
    kinematics = case_kinematics(case)
    result = inverse_dynamics(
        case.mechanism,
        case.trajectory,
        case.method,
        case.options,
        tol=case.friction_tol,
        max_iter=case.max_iter,
        kinematics=kinematics,
    )
    return mark_limits(result, case.limits)
