"""Running a case: the stroke check, the inverse dynamics, then the limits check."""

from __future__ import annotations

import threading
import weakref
from typing import Any

from dynamics.kinematics import JointState, PlatformState, joint_state, platform_state
from dynamics.limits import check_strokes
from dynamics.newton_euler import InverseDynamicsResult, MotionDynamics, inverse_dynamics
from studies.case import Case
from studies.limits_check import mark_limits

#: Per thread (by its ident): the machine, motion and limits last found within the
#: strokes, with the motion's platform state, joint state and MotionDynamics (or
#: None). The methods of one case, each run on the same three immutable objects,
#: check them and compute the states and the dynamics set-up once. The motion is held
#: by a weak reference whose callback drops its entry, whatever thread collects it,
#: so they live no longer than the case's trajectory; each thread (a Dask worker's)
#: has its own entry, so no two threads share a set-up.
_LAST: dict[int, tuple[Any, ...]] = {}


def _last(case: Case) -> tuple[Any, ...] | None:
    entry = _LAST.get(threading.get_ident())
    if entry is None:
        return None
    mech, motion, limits = entry[:3]
    if mech is case.mechanism and motion() is case.trajectory and limits is case.limits:
        return entry
    return None


def _forget_when_gone(owner: int) -> Any:
    """The weak reference callback that drops ``owner``'s entry if it still holds that motion."""

    def forget(ref: weakref.ref[Any]) -> None:
        entry = _LAST.get(owner)
        if entry is not None and entry[1] is ref:
            _LAST.pop(owner, None)

    return forget


def case_kinematics(case: Case) -> tuple[PlatformState, JointState]:
    """The case motion's platform and joint states, once it is found within the strokes.

    Computed unless this very machine, motion and limits (the same objects,
    all immutable) were the last found within the strokes in this thread
    (:data:`_LAST`); then the states found then are returned.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    entry = _last(case)
    if entry is not None:
        return entry[3], entry[4]
    owner = threading.get_ident()
    _LAST.pop(owner, None)
    ps = platform_state(case.mechanism, case.trajectory)
    js = joint_state(case.mechanism, ps)
    check_strokes(case.mechanism, case.limits, js.d, case.trajectory.t)
    motion = weakref.ref(case.trajectory, _forget_when_gone(owner))
    _LAST[owner] = (case.mechanism, motion, case.limits, ps, js, None)
    return ps, js


def case_motion(case: Case) -> MotionDynamics:
    """The case motion's method-independent dynamics, once it is found within the strokes.

    :func:`run_inverse_dynamics` hands it to every method of a case, so the
    kinematics and the Newton–Euler set-up of a case are computed once, not
    once per method (:class:`dynamics.newton_euler.MotionDynamics`).

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    ps, js = case_kinematics(case)
    entry = _last(case)
    if entry is not None and entry[5] is not None:
        return entry[5]
    prepared = MotionDynamics(case.mechanism, case.trajectory, (ps, js))
    if entry is not None:
        _LAST[threading.get_ident()] = (*entry[:5], prepared)
    return prepared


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
    motion = case_motion(case)
    result = inverse_dynamics(
        case.mechanism,
        case.trajectory,
        case.method,
        case.options,
        tol=case.friction_tol,
        max_iter=case.max_iter,
        motion=motion,
    )
    return mark_limits(result, case.limits)
