"""Planning from a case: its ``[path]`` and ``[plan]`` as a :class:`~planner.PlanProblem`, planned.

The command ``posture-align plan`` and the plan analyses of a study both go
through here, and through the one planner API (:func:`planner.plan`), for
either method: :func:`build_plan_problem` turns a case into the problem (a
fixed path, or rest-to-rest poses; the allocation; the shared settings and the
optimal control's options), :func:`plan_case` plans it, :func:`plan_summary`
is the JSON-ready summary of the result and :func:`compare_with_toppra` plans
the same problem with TOPPRA beside.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from posture_align.errors import ConfigError

if TYPE_CHECKING:
    from dynamics.mechanism import Mechanism
    from planner.ocp.problem import OcpOptions
    from planner.ocp.result import OcpResult
    from planner.path import Path
    from planner.problem import PlanProblem, PlanResult, ToppraDetails
    from studies.case import Case
    from studies.config import PathConfig, PlanConfig

log = logging.getLogger(__name__)

__all__ = [
    "DRIVE_STEP_NOTE",
    "build_path",
    "largest_drive_step",
    "warn_unread_resolution",
    "check_names",
    "plan_pose",
    "waypoint_rows",
    "build_plan_problem",
    "compare_with_toppra",
    "ocp_options",
    "plan_case",
    "plan_summary",
]


def build_path(cfg: PathConfig | None, mech: Mechanism) -> Path:
    """The ``[path]`` of a case.

    Raises
    ------
    ConfigError
        If the table is missing, a key its kind needs is missing, or a key of
        the other kind is given.
    """
    from planner.path import ExpressionPath, path_from_waypoints
    from studies.case_motion import coordinate_formulas

    coords = mech.coordinates
    if cfg is None:
        raise ConfigError(
            "path: required by 'posture-align plan'; give a [path] table (kind = "
            f"'waypoints' with points, or kind = 'expression' with {', '.join(coords.names)} of s)"
        )
    if cfg.kind == "waypoints":
        coordinate_formulas(cfg, "path", coords, used=False, variable="s")
        if cfg.points is None:
            raise ConfigError(
                "path.points: required when path.kind = 'waypoints' "
                f"(a list of [{', '.join(coords.names)}], m and rad, or in the order "
                "path.coordinates names)"
            )
        return path_from_waypoints(waypoint_rows(cfg, coords.names), mech)
    if cfg.points is not None:
        raise ConfigError("path.points: not used when path.kind = 'expression'")
    formulas = coordinate_formulas(cfg, "path", coords, used=True, variable="s")
    return ExpressionPath(formulas, coords)


def check_names(given: Any, names: tuple[str, ...], field: str) -> None:
    """Refuse coordinate names that are not exactly the machine's, naming the wrong one.

    Raises
    ------
    ConfigError
        ``<field>: ...`` naming a name that is not one of ``names``, one
        given twice or one missing, and listing ``names``.
    """
    given = list(given)
    listed = " ".join(names)
    for k, n in enumerate(given):
        if n not in names:
            raise ConfigError(
                f"{field}: {n!r} is not an independent coordinate of this machine; "
                f"its coordinates are {listed}"
            )
        if n in given[:k]:
            raise ConfigError(f"{field}: {n!r} is named twice; expected each of {listed} once")
    missing = [n for n in names if n not in given]
    if missing:
        raise ConfigError(
            f"{field}: {' '.join(missing)} missing; expected each of the machine's "
            f"coordinates {listed}"
        )


def waypoint_rows(cfg: PathConfig, names: tuple[str, ...]) -> list[list[float]]:
    """``[path] points`` in the machine's coordinate order (``names``).

    Each row is in the order ``[path] coordinates`` names, by default the
    machine's own.

    Raises
    ------
    ConfigError
        For ``path.coordinates`` that are not exactly the machine's
        coordinates (:func:`check_names`), or a row of another length.
    """
    points = cfg.points or []
    order = names if cfg.coordinates is None else tuple(cfg.coordinates)
    check_names(order, names, "path.coordinates")
    for k, row in enumerate(points):
        if len(row) != len(order):
            raise ConfigError(
                f"path.points[{k}]: {len(row)} values {row}; expected {len(order)}, "
                f"[{', '.join(order)}] (m and rad)"
            )
    return [[row[order.index(n)] for n in names] for row in points]


def plan_pose(value: Any, names: tuple[str, ...], field: str) -> Any:
    """A ``[plan]`` pose as a list in the machine's order: a table by name, or a list as is.

    Raises
    ------
    ConfigError
        For a table whose keys are not exactly the machine's coordinates
        (:func:`check_names`). A list is checked by the planner
        (:meth:`~dynamics.pose.PoseCoordinates.vector`).
    """
    if not isinstance(value, dict):
        return value
    check_names(value, names, field)
    return [value[n] for n in names]


def ocp_options(cfg: PlanConfig) -> OcpOptions:
    """The optimal control's options of a ``[plan]`` (its re-check is the problem's)."""
    from planner.ocp.problem import OcpOptions
    from planner.smooth_friction import FrictionSmoothing

    return OcpOptions(
        nodes=cfg.nodes,
        control=cfg.control,
        warm_start=cfg.warm_start,
        smoothing=FrictionSmoothing(velocity=cfg.friction_smoothing),
        jit=cfg.jit,
        recheck_density=cfg.recheck_density,
        recheck_allocation=cfg.recheck_allocation,
    )


def build_plan_problem(case: Case) -> PlanProblem:
    """The :class:`~planner.PlanProblem` of a case's ``[path]`` and ``[plan]``.

    Rest-to-rest when ``[plan] start`` and ``goal`` are given (TOPPRA then
    plans along the spline through start, vias and goal); otherwise along
    ``[path]``. The method is ``[plan] method``.

    Raises
    ------
    ConfigError
        For a missing or bad ``[path]``, a start without a goal, or both a
        path and poses.
    """
    from planner.problem import PlanProblem

    cfg = case.config.plan
    options: dict[str, Any] = {}
    if cfg.allocation == "wpinv" and case.config.allocation.weights is not None:
        options["weights"] = case.config.allocation.weights
    poses = cfg.start is not None or cfg.goal is not None or bool(cfg.via)
    ends: dict[str, Any]
    if poses and case.config.path is None:
        names = case.mechanism.coordinates.names
        ends = {
            "start": plan_pose(cfg.start, names, "plan.start"),
            "goal": plan_pose(cfg.goal, names, "plan.goal"),
            "via": [plan_pose(v, names, f"plan.via[{i}]") for i, v in enumerate(cfg.via)],
        }
    elif poses:
        raise ConfigError(
            "path: give either [path] or [plan] start/goal, not both (a path fixes its own ends)"
        )
    else:
        ends = {"path": build_path(case.config.path, case.mechanism)}
    return PlanProblem(
        mechanism=case.mechanism,
        limits=case.limits,
        **ends,
        method=cfg.method,
        allocation=cfg.allocation,
        options=options,
        objective=cfg.objective,
        weights=cfg.weights,
        duration=cfg.duration,
        jerk=cfg.jerk or None,
        ocp=ocp_options(cfg),
        grid=cfg.grid,
        start_velocity=cfg.start_velocity,
        end_velocity=cfg.end_velocity,
        friction_iterations=cfg.friction_iterations,
        friction_rtol=cfg.friction_rtol,
        recheck_density=cfg.recheck_density,
        violation_tol=cfg.violation_tol,
        backoff=cfg.backoff,
        polygon_sides=cfg.polygon_sides,
        recheck_allocation=cfg.recheck_allocation,
        friction_tol=case.friction_tol,
        max_iter=case.max_iter,
    )


def warn_unread_resolution(cfg: PlanConfig, compare: bool) -> None:
    """Warn when the case file sets the other planner's resolution (grid or nodes) only.

    Only a value other than the default is named: the ``case.json`` a plan
    writes holds every key, and feeding it back must not warn.

    ``[plan] grid`` is TOPPRA's (and that of ``--compare toppra``), ``nodes``
    the optimal control's; a study's analyses choose their planner, so a case
    of a study may set both and is not warned.
    """
    unread, read = ("grid", "nodes") if cfg.method == "ocp" else ("nodes", "grid")
    # set, and not to its default: a case.json the tool wrote holds both, at their defaults
    default = type(cfg).model_fields[unread].default
    changed = unread in cfg.model_fields_set and getattr(cfg, unread) != default
    if changed and not (compare and unread == "grid"):
        log.warning(
            "plan.%s = %s is for method %r, not used by %r (it plans on plan.%s = %s)",
            unread,
            getattr(cfg, unread),
            "toppra" if cfg.method == "ocp" else "ocp",
            cfg.method,
            read,
            getattr(cfg, read),
        )


def plan_case(case: Case) -> tuple[PlanProblem, PlanResult]:
    """Plan a case with its ``[plan] method``: the problem and its result.

    Raises
    ------
    ConfigError
        For a bad ``[path]`` or ``[plan]``.
    InfeasibleError
        If no motion meets the limits (or IPOPT fails).
    """
    from planner import plan

    problem = build_plan_problem(case)
    return problem, plan(problem)


def compare_with_toppra(problem: PlanProblem, result: PlanResult) -> dict[str, Any]:
    """Plan the same problem with TOPPRA: both durations and their difference.

    For a rest-to-rest problem TOPPRA plans along the spline through start,
    vias and goal (which the optimal control may leave). TOPPRA minimises the
    time without jerk limits, whatever the optimal control's objective.
    """
    from planner import plan

    toppra_problem = replace(
        problem, method="toppra", objective="time", weights={}, duration=None, jerk=None
    )
    toppra = plan(toppra_problem)
    rel = (result.duration - toppra.duration) / toppra.duration
    note = (
        "TOPPRA on the spline through start, vias and goal; ocp may leave it"
        if problem.rest_to_rest
        else "the same fixed path"
    )
    return {
        "toppra_duration": float(toppra.duration),
        "ocp_duration": float(result.duration),
        "relative_difference": float(rel),
        "note": note,
    }


#: A free plan's re-check drive that changes by more than this fraction of its bound range
#: between two samples is said (its allocation is chosen sample by sample).
DRIVE_STEP_NOTE = 0.5


def largest_drive_step(drive: Any, t: Any, names: tuple[str, ...], bounds: Any) -> dict[str, Any]:
    """The largest change of a drive between consecutive samples, against its bound range.

    Parameters
    ----------
    drive : ndarray, shape (n, n_act)
        Drives, N.
    t : ndarray, shape (n,)
        Sample times, s.
    names : tuple of str
        Actuator names.
    bounds : ndarray, shape (n_act, 2)
        [lower, upper] of each, N (an infinite range counts as none).

    Returns
    -------
    dict
        ``actuator``, ``step`` (N), ``range`` (N), ``fraction`` (of the range; 0 when
        no range is finite) and ``t`` (s, the later sample); JSON-ready.
    """
    import numpy as np

    d = np.asarray(drive, dtype=float)
    if d.shape[0] < 2:
        return {"actuator": "", "step": 0.0, "range": 0.0, "fraction": 0.0, "t": 0.0}
    steps = np.abs(np.diff(d, axis=0))
    span = np.asarray(bounds, dtype=float)[:, 1] - np.asarray(bounds, dtype=float)[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.isfinite(span) & (span > 0), steps / span, 0.0)
    frac = np.nan_to_num(frac, nan=0.0)
    k, a = np.unravel_index(int(np.argmax(frac)), frac.shape)
    return {
        "actuator": names[a],
        "step": float(steps[k, a]),
        "range": float(span[a]),
        "fraction": float(frac[k, a]),
        "t": float(np.asarray(t)[k + 1]),
    }


def plan_summary(result: PlanResult, case_name: str) -> dict[str, Any]:
    """The JSON-ready summary of a plan (durations in s, forces in N).

    Every summary has the case, planner, allocation, duration, the re-check
    (its allocation, samples and the worst sample of every limit,
    ``max_violation``); then what the planner adds (TOPPRA: grid, iterations,
    binding constraints, timings; optimal control: objective, effort, energy,
    IPOPT's statistics).
    """
    if result.ocp is not None:
        return _ocp_summary(result, result.ocp, case_name)
    if result.toppra is not None:
        return _toppra_summary(result, result.toppra, case_name)
    raise ValueError(f"plan_summary: a {result.planner} result without its details")


def _toppra_summary(result: PlanResult, details: ToppraDetails, case_name: str) -> dict[str, Any]:
    import numpy as np

    return {
        "case": case_name,
        "planner": result.planner,
        "allocation": result.allocation,
        "recheck_allocation": result.recheck_allocation,
        "duration": result.duration,
        "grid": result.grid,
        "recheck_samples": int(result.retimed.t.size),
        "iterations": {
            "friction": details.friction_iterations,
            "friction_converged": details.friction_converged,
            "friction_certified": details.friction_certified,
            "backoffs": details.backoffs,
            "durations": list(details.durations),
        },
        "max_violation": {c.kind: c.as_dict() for c in result.check.checks},
        "recheck_infeasible_samples": result.check.infeasible_samples,
        "friction_not_converged_samples": int(np.sum(~result.evaluation.converged)),
        "binding": [
            {"s_start": b.s_start, "s_end": b.s_end, "constraint": b.constraint}
            for b in details.binding
        ],
        "plan_seconds": result.seconds,
        "timings": result.timings,
    }


def _ocp_summary(result: PlanResult, ocp: OcpResult, case_name: str) -> dict[str, Any]:
    import numpy as np

    return {
        "case": case_name,
        "planner": result.planner,
        "allocation": result.allocation,
        "objective": str(ocp.objective),
        "duration": float(result.duration),
        "phase_durations": [float(x) for x in ocp.phase_durations],
        "nodes": int(ocp.t.size),
        "effort": float(ocp.effort),
        "energy": float(ocp.energy),
        "ipopt": {
            "status": result.solver_status,
            "iterations": int(ocp.iterations),
            "solve_seconds": float(ocp.solve_time),
            "setup_seconds": float(ocp.setup_time),
            "function_seconds": float(ocp.function_time),
            "initial_guess": ocp.guess,
        },
        "recheck_allocation": result.recheck_allocation,
        "recheck_samples": result.check.samples,
        "max_violation": {c.kind: c.as_dict() for c in result.check.checks},
        "recheck_infeasible_samples": result.check.infeasible_samples,
        "friction_not_converged_samples": int(np.sum(~result.evaluation.converged)),
    }
