"""A validated optimal-control problem: poses or a symbolic path, objective, control, jerk."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from planner.ocp.problem import (
    ALLOCATIONS,
    DEFAULT_WEIGHTS,
    Control,
    Objective,
    OcpOptions,
    OcpProblem,
    positive_int,
)
from planner.ocp.symbolic_path import SymbolicPath
from planner.path import (
    Path,
    check_path_strokes,
    check_pose_strokes,
    path_from_waypoints,
    pose_names,
)
from posture_align.errors import ConfigError

__all__ = ["Spec", "jerk_limits", "validate"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Spec:
    """A validated problem: the poses, the path, the objective, the control."""

    poses: Array  # (P + 1, dimension): start, vias, goal (or the ends of the path)
    path: SymbolicPath | None
    guide: Path  # the fixed path, or a spline through the poses (guesses)
    objective: Objective
    weights: dict[str, float]
    duration: float | None
    allocation: str
    jerk: Array | None  # (n_joints,) m/s³, or None
    control: Control

    @property
    def fixed_path(self) -> bool:
        """Whether the path is fixed (the states are s, ṡ[, s̈])."""
        return self.path is not None


def validate(mech: Mechanism, limits: Limits, problem: OcpProblem, options: OcpOptions) -> Spec:
    """Check a problem and its options against the machine and its limits.

    Raises
    ------
    ConfigError
        Naming the field: an unknown objective or allocation, a duration
        where none applies (or missing for ``effort``), a pose out of its
        stroke, both a path and poses, bad jerk limits.
    """
    try:
        objective = Objective(problem.objective)
    except ValueError:
        raise ConfigError(
            f"plan.objective: {problem.objective!r}; expected one of "
            f"{', '.join(o.value for o in Objective)}"
        ) from None
    if problem.allocation not in ALLOCATIONS:
        raise ConfigError(
            f"plan.allocation: {problem.allocation!r} is not an allocation of the ocp "
            f"planner; expected one of {', '.join(ALLOCATIONS)}"
        )
    weights = dict(DEFAULT_WEIGHTS)
    for key, value in problem.weights.items():
        if key not in DEFAULT_WEIGHTS:
            raise ConfigError(
                f"plan.weights.{key}: unknown term; known: {', '.join(DEFAULT_WEIGHTS)}"
            )
        number = float(value) if isinstance(value, int | float) else math.nan
        if isinstance(value, bool) or not (math.isfinite(number) and number >= 0.0):
            raise ConfigError(f"plan.weights.{key}: expected a finite weight >= 0, got {value!r}")
        weights[key] = number
    duration = problem.duration
    if objective is Objective.EFFORT:
        if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
            raise ConfigError(
                f"plan.duration: objective 'effort' needs a fixed duration > 0 in s, "
                f"got {duration!r}"
            )
        duration = float(duration)
    elif duration is not None:
        raise ConfigError(
            f"plan.duration: {duration!r} s applies to objective 'effort' only; the "
            f"duration of objective {objective.value!r} is what it optimises"
        )
    positive_int(options.nodes, "plan.nodes", 3)
    positive_int(options.friction_passes, "plan.friction_passes", 1)
    if options.warm_start not in ("auto", "toppra", "polynomial"):
        raise ConfigError(
            f"plan.warm_start: {options.warm_start!r}; expected auto, toppra or polynomial"
        )
    jerk = jerk_limits(mech, problem.jerk)
    try:
        control = Control(
            options.control
            if options.control is not None
            else (Control.JERK if jerk is not None else Control.ACCELERATION)
        )
    except ValueError:
        raise ConfigError(
            f"plan.control: {options.control!r}; expected acceleration or jerk"
        ) from None
    if jerk is not None and control is not Control.JERK:
        raise ConfigError("plan.jerk: jerk limits need the jerk as the control (plan.control)")
    common = (objective, weights, duration, problem.allocation, jerk, control)
    if problem.path is not None:
        if problem.start is not None or problem.goal is not None or len(problem.via):
            raise ConfigError(
                "plan: give either a path or start/goal/via poses, not both (a path "
                "fixes its own ends)"
            )
        check_path_strokes(mech, limits, problem.path)
        ends = problem.path.evaluate(np.array([0.0, 1.0])).q
        return Spec(ends, SymbolicPath(problem.path), problem.path, *common)
    if problem.start is None or problem.goal is None:
        raise ConfigError("plan.start, plan.goal: a rest-to-rest problem needs both poses")
    coords = mech.coordinates
    poses = [coords.vector(problem.start, "plan.start")]
    poses += [coords.vector(v, f"plan.via[{i}]") for i, v in enumerate(problem.via)]
    poses.append(coords.vector(problem.goal, "plan.goal"))
    arr = np.array(poses)
    names = pose_names(len(problem.via))
    check_pose_strokes(mech, limits, arr, names)
    guide = path_from_waypoints(arr, mech, "plan.start/via/goal", labels=names)
    return Spec(arr, None, guide, *common)


def jerk_limits(mech: Mechanism, raw: Any) -> Array | None:
    """Jerk limits per joint, m/s³ (``inf`` where none), or None when none is finite."""
    if raw is None:
        return None
    n = len(mech.joint_names)
    if isinstance(raw, Mapping):
        out = np.full(n, np.inf)
        for name, value in raw.items():
            if name not in mech.joint_names:
                raise ConfigError(
                    f"plan.jerk.{name}: unknown joint; the joints are {' '.join(mech.joint_names)}"
                )
            out[mech.joint_index(name)] = float(value)
    else:
        out = np.array(raw, dtype=float)
        if out.shape != (n,):
            raise ConfigError(
                f"plan.jerk: expected {n} limits (joints {' '.join(mech.joint_names)}), "
                f"got shape {out.shape}"
            )
    bad = np.flatnonzero(np.isnan(out) | (out <= 0.0))
    if bad.size:
        said = "; ".join(
            f"plan.jerk.{mech.joint_names[k]} = {float(out[k])!r}" for k in bad
        )
        raise ConfigError(f"{said}: expected a jerk limit > 0 in m/s³")
    return out if np.any(np.isfinite(out)) else None
