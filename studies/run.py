"""Running a case: the stroke check, the inverse dynamics, then the limits check."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from dynamics.kinematics import joint_state, platform_state
from dynamics.limits import Limits, check_strokes
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import InverseDynamicsResult, MotionDynamics, inverse_dynamics
from dynamics.trajectory import Trajectory
from studies.case import Case
from studies.limits_check import mark_limits

#: The machine, motion and limits last found within the strokes in this process (at
#: most one entry): the methods of one case, each run on the same three immutable
#: objects, check them once.
_WITHIN: list[tuple[Any, ...]] = []


def check_case_strokes(case: Case) -> None:
    """Refuse a motion that leaves the strokes.

    The joints' motion is computed and checked unless this very machine,
    motion and limits (the same objects, all immutable) were the last found
    within the strokes.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    checked = (case.mechanism, case.trajectory, case.limits)
    last = _WITHIN[0] if _WITHIN else ()
    if len(last) == 3 and all(a is b for a, b in zip(checked, last, strict=True)):
        return
    js = joint_state(case.mechanism, platform_state(case.mechanism, case.trajectory))
    check_strokes(case.mechanism, case.limits, js.d, case.trajectory.t)
    _WITHIN[:] = [checked]


def case_motion(case: Case) -> MotionDynamics:
    """The case motion's kinematics and Newton–Euler set-up, once it is found within the strokes.

    For several methods of one case (a study's analysis, the ``compare``
    command): handed to :func:`run_inverse_dynamics` for each, it is computed
    once, not once per method. Its arrays are read-only, and so are the
    results' that share them (platform and joint states, the allocation
    problem's), so no result can change another; it lives as long as its
    caller or a result holds it.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    ps = platform_state(case.mechanism, case.trajectory)
    js = joint_state(case.mechanism, ps)
    check_strokes(case.mechanism, case.limits, js.d, case.trajectory.t)
    return MotionDynamics(case.mechanism, case.trajectory, (ps, js), read_only=True)


def run_inverse_dynamics(
    case: Case, motion: MotionDynamics | None = None
) -> InverseDynamicsResult:
    """Refuse a motion that leaves the strokes, then compute its inverse dynamics.

    ``motion`` is :func:`case_motion` of this case (its strokes checked
    there), when the caller runs several methods on it; default the case's
    own set-up.

    Samples whose drives or internal force leave the case's ``[limits]`` are
    marked ``exceeds-limits`` (:func:`studies.limits_check.mark_limits`),
    whatever the allocation.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time).
    """
    if motion is None:
        check_case_strokes(case)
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


def machine_inverse_dynamics(
    mech: Mechanism,
    traj: Trajectory,
    method: str = "dc",
    options: Any = None,
    limits: Limits | None = None,
    **kwargs: Any,
) -> InverseDynamicsResult:
    """A machine's inverse dynamics along a trajectory, checked as a case's is.

    What :func:`run_inverse_dynamics` does for a case file, for a machine and
    a motion built in Python: the motion is refused when a joint leaves its
    stroke, and the samples beyond the drive or internal-force bounds are
    marked ``exceeds-limits``.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    traj : Trajectory
        Its independent coordinates with derivatives, shape (n, dimension).
    method : str
        Allocation method.
    options : mapping or typed options, optional
        The method's options.
    limits : Limits, optional
        Strokes and bounds; default :meth:`dynamics.limits.Limits.defaults`
        of the machine, as a case without ``[limits]`` has.
    **kwargs
        ``tol`` (N) and ``max_iter`` of the friction fixed point.

    Raises
    ------
    ConfigError
        If a joint leaves its stroke (naming the joint and the time), or for
        an unknown method or bad options.
    """
    from allocation import OPTIONS
    from posture_align.errors import ConfigError

    unknown = sorted(set(kwargs) - {"tol", "max_iter"})
    if unknown:
        raise ConfigError(
            f"inverse_dynamics: {', '.join(unknown)}: not taken with a machine; expected "
            "limits, tol, max_iter"
        )
    mech.check_held()  # a platform nothing holds is named first, as load_case names it
    given = dict(options or {})  # a typed options object is a mapping too
    limits = _limits_of(mech, given) if limits is None else limits
    # as a case's: a limit-aware method holds the limits that its samples are checked against
    reads = OPTIONS.get(method, ())
    for key, value in (("drive_bounds", limits.drive), ("internal_force", limits.internal_force)):
        if key in reads and given.get(key) is None:
            given[key] = value
    ps = platform_state(mech, traj)
    js = joint_state(mech, ps)
    check_strokes(mech, limits, js.d, traj.t)
    motion = MotionDynamics(mech, traj, (ps, js), read_only=True)
    result = inverse_dynamics(mech, traj, method, given, motion=motion, **kwargs)
    return mark_limits(result, limits)


def _limits_of(mech: Mechanism, given: dict[str, Any]) -> Limits:
    """The machine's default limits with the bounds the options give (the samples' check).

    The drive bounds are resolved as the allocation resolves them
    (:func:`allocation.bounds.resolve_drive_bounds`, naming a bad entry); an
    internal-force bound that is not a number is left to the allocation to refuse.
    """
    from allocation.bounds import resolve_drive_bounds

    limits = Limits.defaults(mech)
    drive = resolve_drive_bounds(mech.actuator_names, limits.drive, given.get("drive_bounds"))
    bound = given.get("internal_force")
    try:
        internal = limits.internal_force if bound is None else float(bound)
    except (TypeError, ValueError):
        internal = limits.internal_force
    return replace(limits, drive=drive, internal_force=internal)
