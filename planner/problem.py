"""A validated planning problem in, a self-checking plan out (shared by the planners)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import FRICTION_TOL, InverseDynamicsResult
from dynamics.trajectory import Trajectory
from planner.coefficients import LINEAR_ALLOCATIONS
from planner.constraints import GridLimits
from planner.path import Path
from planner.recheck import Recheck
from planner.retime import Retimed
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Allocations a plan can assume: the fixed linear ones, or the redundancy left free.
PLAN_ALLOCATIONS = (*LINEAR_ALLOCATIONS, "free")


@dataclass(frozen=True)
class PlanProblem:
    """What to plan: a path, the machine and its limits, and the planner's settings.

    Attributes
    ----------
    mechanism : Mechanism
        The machine, with its friction (used in the iteration and the re-check).
    limits : Limits
        Velocity, acceleration, drive, internal-force (and stroke) limits.
    path : Path
        q(s) on [0, 1].
    allocation : str
        A fixed linear allocation (``dc``, ``dc-full``, ``mp``, ``wpinv``) or
        ``free`` (any allocation: the fastest motion any could carry).
    options : mapping
        Options of the allocation (``weights`` for ``wpinv``).
    grid : int
        Number of grid points (≥ 2).
    start_velocity, end_velocity : float
        ṡ at s = 0 and s = 1, 1/s (≥ 0; 0 is rest).
    friction_iterations : int
        Largest number of plans in the friction iteration (≥ 1).
    friction_rtol : float
        The iteration stops when the duration changes by less than this (relative).
    recheck_density : int
        Re-check samples per grid segment (≥ 1; the configuration asks ≥ 10).
    violation_tol : float
        Largest relative excess of any limit accepted after the re-check.
    backoff : int
        Largest number of re-plans with backed-off limits (≥ 0).
    polygon_sides : int
        K of the K-gon inscribed in the internal-force disc (≥ 3).
    recheck_allocation : str or None
        Allocation of the re-check for ``free``; None chooses ``polygon``,
        ``qp`` or ``dc``, the first registered.
    recheck_options : mapping or None
        Its options; None gives the drive bounds and internal-force bound.
    friction_tol : float
        Fixed-point tolerance of the friction coupling, N.
    max_iter : int
        Fixed-point iteration cap of the friction coupling.
    """

    mechanism: Mechanism
    limits: Limits
    path: Path
    allocation: str = "dc"
    options: Mapping[str, Any] = field(default_factory=dict)
    grid: int = 200
    start_velocity: float = 0.0
    end_velocity: float = 0.0
    friction_iterations: int = 10
    friction_rtol: float = 1e-3
    recheck_density: int = 10
    violation_tol: float = 5e-3
    backoff: int = 3
    polygon_sides: int = 16
    recheck_allocation: str | None = None
    recheck_options: Mapping[str, Any] | None = None
    friction_tol: float = FRICTION_TOL
    max_iter: int = 50

    def __post_init__(self) -> None:
        if self.allocation not in PLAN_ALLOCATIONS:
            raise ConfigError(
                f"plan.allocation: {self.allocation!r} is not a fixed linear allocation or "
                f"'free'; expected one of {', '.join(PLAN_ALLOCATIONS)}"
            )
        ints: dict[str, tuple[int, int]] = {
            "grid": (self.grid, 2),
            "friction_iterations": (self.friction_iterations, 1),
            "recheck_density": (self.recheck_density, 1),
            "backoff": (self.backoff, 0),
            "polygon_sides": (self.polygon_sides, 3),
        }
        for name, (value, low) in ints.items():
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ConfigError(f"plan.{name}: expected an integer >= {low}, got {value!r}")
        floats: dict[str, tuple[float, float, bool]] = {
            "start_velocity": (self.start_velocity, 0.0, True),
            "end_velocity": (self.end_velocity, 0.0, True),
            "friction_rtol": (self.friction_rtol, 0.0, False),
            "violation_tol": (self.violation_tol, 0.0, True),
        }
        for name, (number, floor, closed) in floats.items():
            ok = isinstance(number, int | float) and not isinstance(number, bool)
            ok = ok and math.isfinite(number) and (number >= floor if closed else number > floor)
            if not ok:
                op = ">=" if closed else ">"
                raise ConfigError(
                    f"plan.{name}: expected a finite number {op} {floor}, got {number!r}"
                )


@dataclass(frozen=True)
class Stretch:
    """A stretch of the path on which one constraint is active.

    Attributes
    ----------
    s_start, s_end : float
        Path parameter interval.
    constraint : str
        What binds there, e.g. ``"velocity 1z"``, ``"acceleration 2z (min)"``.
    """

    s_start: float
    s_end: float
    constraint: str


@dataclass(frozen=True)
class PlanResult:
    """A time-optimal parameterisation, re-checked on the full model.

    Attributes
    ----------
    planner : str
        ``"toppra"``.
    allocation : str
        The allocation planned for.
    recheck_allocation : str
        The allocation of the dense re-check (for ``free``: ``polygon``, ``qp`` or ``dc``).
    s : ndarray, shape (N + 1,)
        Grid of the path parameter.
    sd : ndarray, shape (N + 1,)
        ṡ at the grid, 1/s.
    sdd : ndarray, shape (N,)
        s̈ on each segment, 1/s².
    t_grid : ndarray, shape (N + 1,)
        Time at the grid points, s.
    max_velocity : ndarray, shape (N + 1,)
        Largest feasible ṡ at each grid point (the maximum-velocity curve,
        from toppra's feasible sets), 1/s.
    controllable : ndarray, shape (N + 1, 2)
        Controllable ṡ range at each grid point (toppra's controllable sets), 1/s.
    retimed : Retimed
        The dense samples in time (grid points among them).
    trajectory : Trajectory
        q, q̇, q̈ at the dense samples.
    evaluation : InverseDynamicsResult
        The full model on the dense samples.
    check : Recheck
        Every limit on the dense samples.
    binding : tuple of Stretch
        The active constraint along the path.
    friction_iterations : int
        Plans made in the friction iteration (1 when the machine has no friction).
    friction_converged : bool
        Whether the duration settled to within ``friction_rtol``.
    backoffs : int
        Re-plans with backed-off limits.
    durations : tuple of float
        Duration of every plan made, s.
    planning_limits : GridLimits
        The limits of the last plan at each grid point (backed off where needed).
    seconds : float
        Wall time of the whole plan, s.
    timings : dict of str to float
        Wall time of its stages, s.
    """

    planner: str
    allocation: str
    recheck_allocation: str
    s: Array
    sd: Array
    sdd: Array
    t_grid: Array
    max_velocity: Array
    controllable: Array
    retimed: Retimed
    trajectory: Trajectory
    evaluation: InverseDynamicsResult
    check: Recheck
    binding: tuple[Stretch, ...]
    friction_iterations: int
    friction_converged: bool
    backoffs: int
    durations: tuple[float, ...]
    planning_limits: GridLimits
    seconds: float
    timings: dict[str, float]

    @property
    def duration(self) -> float:
        """Motion time, s."""
        return float(self.t_grid[-1])

    @property
    def grid(self) -> int:
        """Number of grid points."""
        return int(self.s.size)


__all__ = ["PLAN_ALLOCATIONS", "PlanProblem", "PlanResult", "Stretch"]
