"""A validated planning problem in, a self-checking plan out: one of each for every planner.

:class:`PlanProblem` says what to plan — along a fixed path, or rest to rest
between poses (through optional via poses) — for which allocation, and how
(the shared settings, and the options of one method, e.g.
:class:`planner.ocp.OcpOptions`). :class:`PlanResult` is what every planner
returns: the duration, the motion densely sampled, the full model on it and the
dense re-check (:class:`planner.recheck.Recheck`, the largest excess of every
limit), timings and the solver's status; what only one planner produces is in
its section (``toppra``: :class:`ToppraDetails`, ``ocp``:
:class:`planner.ocp.OcpResult`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import FRICTION_TOL, InverseDynamicsResult
from dynamics.trajectory import Trajectory
from planner.coefficients import LINEAR_ALLOCATIONS
from planner.constraints import GridLimits
from planner.path import Path, path_from_waypoints
from planner.recheck import Recheck
from planner.retime import Retimed
from posture_align.errors import ConfigError

if TYPE_CHECKING:
    from planner.ocp.problem import OcpOptions
    from planner.ocp.result import OcpResult

Array = NDArray[np.float64]

#: Planner name → ``"module:attribute"`` of its ``plan(problem) -> PlanResult``
#: (the entries of :data:`planner.PLANNERS`, which imports them on first use).
PLANNER_TARGETS = {"toppra": "planner.toppra_:plan", "ocp": "planner.ocp.solve:plan"}
#: Allocations a plan can assume: the fixed linear ones, or the redundancy left free.
PLAN_ALLOCATIONS = (*LINEAR_ALLOCATIONS, "free")


@dataclass(frozen=True)
class PlanProblem:
    """What to plan: the machine and its limits, a path or poses, and the planner's settings.

    Give either ``path`` or ``start`` and ``goal`` (with optional ``via``).
    TOPPRA plans along ``path``, or along the C² spline through start, vias
    and goal (:meth:`geometric_path`); the optimal control moves rest to rest
    along ``path``, or freely between the poses.

    Attributes
    ----------
    mechanism : Mechanism
        The machine, with its friction (used in the iteration and the re-check).
    limits : Limits
        Velocity, acceleration, drive, internal-force (and stroke) limits.
    path : Path, optional
        q(s) on [0, 1].
    start, goal : array_like, shape (dimension,), or mapping, optional
        Poses of a rest-to-rest problem in the mechanism's coordinates
        (:attr:`Mechanism.coordinates`; the paper's z m, α rad, β rad), in
        their order or by name.
    via : sequence of poses
        Poses to pass through, in order, like ``start``.
    method : str
        The planner :func:`planner.plan` runs: a name of :data:`planner.PLANNERS`
        (``toppra`` or ``ocp``).
    allocation : str
        A fixed linear allocation (``dc``, ``dc-full``, ``mp``, ``wpinv``) or
        ``free`` (any allocation: the fastest motion any could carry).
    options : mapping
        Options of the allocation (``weights`` for ``wpinv``).
    objective : str
        ``time`` (both planners), or — optimal control only — ``time+effort``,
        ``time+energy``, ``effort`` (at ``duration``).
    weights : mapping of str to float
        Weights of the objective terms (optimal control; see
        :class:`planner.ocp.OcpProblem`).
    duration : float, optional
        The fixed duration of ``effort``, s (optimal control).
    jerk : array_like of shape (n_joints,) or mapping of joint name to limit, optional
        Joint jerk limits, m/s³ (optimal control; the re-check then measures
        the jerk too).
    ocp : OcpOptions, optional
        Options of the optimal control (nodes, control, warm start, IPOPT, ...);
        None: the defaults. Its own re-check settings give way to
        ``recheck_density`` and ``recheck_allocation`` here.
    grid : int
        Number of grid points (≥ 2; toppra).
    start_velocity, end_velocity : float
        ṡ at s = 0 and s = 1, 1/s (≥ 0; 0 is rest; toppra — the optimal
        control is rest to rest).
    friction_iterations : int
        Largest number of plans in the friction iteration (≥ 1).
    friction_rtol : float
        The iteration stops when the duration changes by less than this (relative).
    recheck_density : int
        Re-check samples per grid segment or per interval between nodes (≥ 1;
        the configuration and the optimal control ask ≥ 10).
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
    path: Path | None = None
    start: ArrayLike | None = None
    goal: ArrayLike | None = None
    via: Sequence[ArrayLike] = ()
    method: str = "toppra"
    allocation: str = "dc"
    options: Mapping[str, Any] = field(default_factory=dict)
    objective: str = "time"
    weights: Mapping[str, float] = field(default_factory=dict)
    duration: float | None = None
    jerk: ArrayLike | Mapping[str, float] | None = None
    ocp: OcpOptions | None = None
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
        if self.method not in PLANNER_TARGETS:
            raise ConfigError(
                f"plan.method: unknown planner {self.method!r}; "
                f"known: {', '.join(PLANNER_TARGETS)}"
            )
        self._check_ends()
        if self.allocation not in PLAN_ALLOCATIONS:
            raise ConfigError(
                f"plan.allocation: {self.allocation!r} is not a fixed linear allocation or "
                f"'free'; expected one of {', '.join(PLAN_ALLOCATIONS)}"
            )
        self._check_redundancy()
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
        for name in ("start_velocity", "end_velocity"):  # never silently planned from rest
            if self.method == "ocp" and getattr(self, name) != 0.0:
                raise ConfigError(
                    f"plan.{name}: {getattr(self, name)!r}, but method 'ocp' plans rest to "
                    "rest (ṡ = 0 at both ends); a moving start or end is for method 'toppra'"
                )

    def _check_redundancy(self) -> None:
        """Refuse what needs the planar redundancy (r = 2) on a machine with another r."""
        mech = self.mechanism
        r = mech.redundancy
        if r == 2:
            return
        machine = (
            f"this machine has r = {len(mech.components)} - 6 = {r} "
            f"({len(mech.actuator_names)} actuators {' '.join(mech.actuator_names)})"
        )
        if self.recheck_allocation == "polygon":
            raise ConfigError(
                "plan.recheck_allocation: 'polygon' needs a redundancy r = m - 6 = 2; "
                f"{machine}; expected qp or minmax, which take any r"
            )

    def _check_ends(self) -> None:
        """Refuse a problem without a path or both poses, or with both."""
        poses = self.start is not None or self.goal is not None
        if (self.start is None) != (self.goal is None):
            missing, given = ("goal", "start") if self.goal is None else ("start", "goal")
            names = ", ".join(self.mechanism.coordinates.names)
            raise ConfigError(
                f"plan.{missing}: required with plan.{given} (a pose [{names}], m and rad)"
            )
        if len(self.via) and not poses:
            raise ConfigError("plan.via: only with plan.start and plan.goal")
        if poses and self.path is not None:
            raise ConfigError(
                "path: give either a path ([path]) or start/goal poses ([plan] start, goal), "
                "not both (a path fixes its own ends)"
            )
        if not poses and self.path is None:
            raise ConfigError(
                "path: required; give a path ([path]) or start and goal poses ([plan] start, goal)"
            )

    @property
    def rest_to_rest(self) -> bool:
        """Whether the problem is between poses (else along a fixed path)."""
        return self.path is None

    @property
    def poses(self) -> Array:
        """Start, vias and goal, shape (P + 1, dimension) (empty (0, dimension) for a fixed path).

        Raises
        ------
        ConfigError
            For a pose that is not the mechanism's coordinates (by name or in
            order), naming it.
        """
        coords = self.mechanism.coordinates
        if self.start is None or self.goal is None:
            return np.empty((0, coords.dimension))
        poses = [coords.vector(self.start, "plan.start")]
        poses += [coords.vector(v, f"plan.via[{i}]") for i, v in enumerate(self.via)]
        poses.append(coords.vector(self.goal, "plan.goal"))
        return np.array(poses)

    def geometric_path(self) -> Path:
        """The fixed path, or the C² spline through start, vias and goal."""
        if self.path is not None:
            return self.path
        return path_from_waypoints(self.poses, self.mechanism, "plan.start/via/goal")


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


class PlanStatus(StrEnum):
    """How a plan ended (a plan that fails raises InfeasibleError instead)."""

    OPTIMAL = "optimal"
    ACCEPTABLE = "acceptable"


class PhasePlane:
    """toppra's feasible and controllable sets of a plan, computed when first read.

    Only the phase-plane plot reads them. The feasible sets take a pass of
    LPs over the grid (≈ 2.6 ms at grid 500), and so do the controllable sets
    of a plan the friction certificate settled without solving (≈ 5 ms), so
    a plan made without plots, as in a study, does not pay for them.

    Parameters
    ----------
    instance : toppra.algorithm.TOPPRA
        The last plan's solver instance (its rows).
    scale : float
        S of the parameter σ = S s the instance works in (:func:`planner.toppra_.parameter_scale`).
    end_velocity : float
        ṡ at s = 1, 1/s (the controllable sets end there).
    K : ndarray, shape (N + 1, 2), optional
        The controllable sets of ṡ², 1/s², when the plan's solve computed them.
    """

    def __init__(
        self, instance: Any, scale: float, end_velocity: float, K: NDArray[np.float64] | None
    ) -> None:
        self._instance, self._scale, self._end, self._K = instance, scale, end_velocity, K
        self._max_velocity: NDArray[np.float64] | None = None
        self._controllable: NDArray[np.float64] | None = None

    @property
    def max_velocity(self) -> NDArray[np.float64]:
        """Largest feasible ṡ at each grid point, shape (N + 1,), 1/s."""
        if self._max_velocity is None:
            X = self._instance.compute_feasible_sets() / self._scale**2
            self._max_velocity = np.sqrt(np.maximum(X[:, 1], 0.0))
            self._release()
        return self._max_velocity

    @property
    def controllable(self) -> NDArray[np.float64]:
        """Controllable ṡ range at each grid point, shape (N + 1, 2), 1/s."""
        if self._controllable is None:
            K = self._K
            if K is None:
                S = self._scale
                K = self._instance.compute_controllable_sets(S * self._end, S * self._end) / S**2
            self._controllable = np.sqrt(np.maximum(K, 0.0))
            self._release()
        return self._controllable

    def _release(self) -> None:
        """Drop the solver instance once both sets are known."""
        if self._max_velocity is not None and self._controllable is not None:
            self._instance = self._K = None

    def __getstate__(self) -> dict[str, Any]:
        """Both sets, computed, without the solver instance (which does not pickle)."""
        self.max_velocity, self.controllable  # noqa: B018 - computed for the copy
        return dict(self.__dict__)


@dataclass(frozen=True)
class ToppraDetails:
    """What only TOPPRA produces: the phase plane, the binding limits, its iterations.

    Attributes
    ----------
    max_velocity : ndarray, shape (N + 1,)
        Largest feasible ṡ at each grid point (the maximum-velocity curve,
        from toppra's feasible sets), 1/s; computed when first read (:class:`PhasePlane`).
    controllable : ndarray, shape (N + 1, 2)
        Controllable ṡ range at each grid point (toppra's controllable sets),
        1/s; computed when first read where the plan's solve did not.
    binding : tuple of Stretch
        The active constraint along the path.
    friction_iterations : int
        Plans made in the friction iteration (1 when the machine has no friction).
    friction_converged : bool
        Whether the duration settled to within ``friction_rtol``.
    friction_certified : bool
        Whether it settled without a further plan: the friction fold changed
        only rows the last plan leaves slack, which proves that toppra would
        return the same plan on the folded rows (:mod:`planner.settled`).
    backoffs : int
        Re-plans with backed-off limits.
    durations : tuple of float
        Duration of every plan made, s.
    planning_limits : GridLimits
        The limits of the last plan at each grid point (backed off where needed).
    free_hull_gap : ndarray, shape (N + 1,), or None
        ``free`` allocation: the relative area gap of the (s̈, ṡ²) set's inner
        hull at each grid point of the last plan (0 where exact: r = 2's
        projection, or no drive row can bind); None for a fixed allocation.
    """

    phase: PhasePlane
    binding: tuple[Stretch, ...]
    friction_iterations: int
    friction_converged: bool
    backoffs: int
    durations: tuple[float, ...]
    planning_limits: GridLimits
    free_hull_gap: Array | None = None
    friction_certified: bool = False

    @property
    def max_velocity(self) -> Array:
        """Largest feasible ṡ at each grid point, shape (N + 1,), 1/s."""
        return self.phase.max_velocity

    @property
    def controllable(self) -> Array:
        """Controllable ṡ range at each grid point, shape (N + 1, 2), 1/s."""
        return self.phase.controllable


@dataclass(frozen=True)
class PlanResult:
    """A planned motion, re-checked densely on the full model — the result of every planner.

    Attributes
    ----------
    planner : str
        ``"toppra"`` or ``"ocp"``.
    allocation : str
        The allocation planned for.
    recheck_allocation : str
        The allocation of the dense re-check (for ``free``: ``polygon``, ``qp`` or ``dc``).
    duration : float
        Motion time, s.
    s : ndarray, shape (N + 1,)
        The path parameter at the grid points (toppra) or the nodes (optimal
        control; s = t / T when rest-to-rest).
    sd : ndarray, shape (N + 1,)
        ṡ there, 1/s.
    sdd : ndarray, shape (N,)
        s̈ on each segment, 1/s².
    t_grid : ndarray, shape (N + 1,)
        Time at the grid points (nodes), s.
    retimed : Retimed
        The dense samples in time (grid points among them).
    trajectory : Trajectory
        q, q̇, q̈ at the dense samples.
    evaluation : InverseDynamicsResult
        The full model on the dense samples.
    check : Recheck
        Every limit on the dense samples, with the largest excess of each
        (``check.by_kind()``; ``jerk`` when jerk is limited).
    status : PlanStatus
        ``optimal`` or ``acceptable``.
    solver_status : str
        The solver's own word for it (toppra's return code, IPOPT's status).
    iterations : int or None
        Solver iterations (IPOPT's; None for toppra, which does not iterate).
    seconds : float
        Wall time of planning, s (for the optimal control: set-up and solve).
    timings : dict of str to float
        Wall time of its stages, s.
    toppra : ToppraDetails or None
        What only TOPPRA produces.
    ocp : OcpResult or None
        The optimal-control solution at the nodes (objective, effort, energy,
        IPOPT's statistics).
    """

    planner: str
    allocation: str
    recheck_allocation: str
    duration: float
    s: Array
    sd: Array
    sdd: Array
    t_grid: Array
    retimed: Retimed
    trajectory: Trajectory
    evaluation: InverseDynamicsResult
    check: Recheck
    status: PlanStatus
    solver_status: str
    iterations: int | None
    seconds: float
    timings: dict[str, float]
    toppra: ToppraDetails | None = None
    ocp: OcpResult | None = None

    @property
    def grid(self) -> int:
        """Number of grid points (nodes)."""
        return int(self.s.size)

    def ok(self, tol: float = 5e-3) -> bool:
        """Whether every limit holds on the re-check to within ``tol`` (relative)."""
        return self.check.ok(tol)


__all__ = [
    "PLANNER_TARGETS",
    "PLAN_ALLOCATIONS",
    "PlanProblem",
    "PlanResult",
    "PlanStatus",
    "Stretch",
    "ToppraDetails",
]
