"""What the optimal-control planner solves and how: the problem, its options, their enums.

Nothing here needs CasADi: a case or a :class:`planner.PlanProblem` can carry
:class:`OcpOptions` without loading the solver.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from planner.path import Path
from planner.smooth_friction import FrictionSmoothing
from posture_align.errors import ConfigError

__all__ = [
    "ALLOCATIONS",
    "DEFAULT_WEIGHTS",
    "Control",
    "Objective",
    "OcpOptions",
    "OcpProblem",
    "OcpStatus",
    "positive_int",
]

#: Allocations of the optimal-control planner.
ALLOCATIONS = ("free", "dc", "mp")
#: Weights of the objective terms when not given: time (per s), effort (per N²·s)
#: and energy (per J). For the paper's machine 1 s of holding the platform costs
#: about 1.4e7 N²·s of effort, and lifting it by 6 cm about 330 J.
DEFAULT_WEIGHTS = {"time": 1.0, "effort": 1e-8, "energy": 1e-3}


class Objective(StrEnum):
    """What the planner minimises."""

    TIME = "time"
    TIME_EFFORT = "time+effort"
    TIME_ENERGY = "time+energy"
    EFFORT = "effort"


class Control(StrEnum):
    """The piecewise-constant control: q̈ (s̈) or the jerk q⃛ (s⃛)."""

    ACCELERATION = "acceleration"
    JERK = "jerk"


class OcpStatus(StrEnum):
    """Outcome of a successful solve (a failed one raises InfeasibleError)."""

    OPTIMAL = "optimal"
    ACCEPTABLE = "acceptable"


@dataclass(frozen=True)
class OcpProblem:
    """What to plan.

    Give either ``start`` and ``goal`` (rest-to-rest, optional ``via``) or a
    ``path`` (rest to rest along a fixed path).

    Attributes
    ----------
    start, goal : array_like, shape (dimension,), or mapping, optional
        Poses in the machine's coordinates (the paper's z m, α rad, β rad), in
        their order or by name (:meth:`dynamics.pose.PoseCoordinates.vector`).
    via : sequence of poses
        Poses to pass through, in order (the velocity there is free).
    path : planner.path.Path, optional
        A fixed path q(s), s ∈ [0, 1].
    objective : Objective or str
        ``time``, ``time+effort``, ``time+energy`` or ``effort`` (which needs
        ``duration``).
    weights : mapping of str to float
        Weights of ``time`` (per s), ``effort`` (per N²·s; effort =
        ∫ Σ drive² dt) and ``energy`` (per J; energy = ∫ Σ |drive · v| dt) in
        the objectives that combine them; defaults :data:`DEFAULT_WEIGHTS`.
    duration : float, optional
        The fixed duration of ``effort``, s.
    allocation : {"free", "dc", "mp"}
        The optimiser chooses the joint forces (``free``), or a fixed linear map.
    jerk : array_like of shape (n_joints,) or mapping of joint name to limit, optional
        Joint jerk limits, m/s³ (``inf``, or a name left out: none). With jerk
        limits the control is the jerk.
    """

    start: ArrayLike | None = None
    goal: ArrayLike | None = None
    via: Sequence[ArrayLike] = ()
    path: Path | None = None
    objective: Objective | str = Objective.TIME
    weights: Mapping[str, float] = field(default_factory=dict)
    duration: float | None = None
    allocation: str = "dc"
    jerk: ArrayLike | Mapping[str, float] | None = None


@dataclass(frozen=True)
class OcpOptions:
    """How to solve it.

    Attributes
    ----------
    nodes : int
        Number of time nodes (intervals + 1), >= 3.
    control : Control or str, optional
        Default: ``jerk`` when jerk limits are given, else ``acceleration``.
    friction : bool
        False plans with the rigid model (the re-check keeps the friction).
    smoothing : FrictionSmoothing
        Widths of the smooth friction.
    friction_passes : int
        Unrolled passes of the passive-friction fixed point (each pass
        contracts the error by about mu_c).
    energy_width : float
        Width of the smooth |drive · v| in the energy, W.
    regularization : float
        Weight, against the objective scaled to 1 at the guess, of the mean
        squared control (over its typical size) and, for ``free``, of the mean
        (‖f_int‖ / r)²: a tie-break among motions of equal cost, which makes
        the optimum unique (the coordinates that do not bind, and the
        internal force, are otherwise free).
    max_iter : int
        IPOPT iteration limit.
    tol : float
        IPOPT tolerance (on the scaled problem).
    ipopt : mapping
        Further IPOPT options; they override the defaults (and ``warm_ipopt``).
    warm_ipopt : mapping
        IPOPT options used when the guess is not the polynomial one (TOPPRA's
        or the user's, presumably near the optimum): a monotone barrier that
        starts small. Measured on four problems of 100 nodes: 13–23
        iterations against 18–24 with the cold settings.
    guess_slowdown : float
        Such a guess is first slowed down by this fraction, so that it starts
        strictly inside the limits it saturates (0 to leave it).
    jit : bool
        Compile the derivative functions with the system C compiler (CasADi
        ``jit``): about 10× faster evaluations for ~10 s of compilation.
    recheck_density : int or None
        Samples per interval of the dense re-check (>= 10); None skips it.
    recheck_allocation : str, optional
        Allocation of the re-check for ``free``; default the first registered
        of :data:`planner.recheck.FREE_RECHECK`.
    warm_start : {"auto", "toppra", "polynomial"}
        The initial guess when none is given: ``auto`` and ``toppra`` use
        TOPPRA on the straight (or fixed) path (``auto`` falls back to the
        polynomial guess when TOPPRA fails or is not installed), ``polynomial``
        the smooth rest-to-rest polynomial.
    toppra_grid : int, optional
        Grid points of the TOPPRA guess; default ``nodes``.
    """

    nodes: int = 100
    control: Control | str | None = None
    friction: bool = True
    smoothing: FrictionSmoothing = field(default_factory=FrictionSmoothing)
    friction_passes: int = 2
    energy_width: float = 1.0
    regularization: float = 1e-6
    max_iter: int = 500
    tol: float = 1e-8
    ipopt: Mapping[str, Any] = field(default_factory=dict)
    warm_ipopt: Mapping[str, Any] = field(
        default_factory=lambda: {"mu_strategy": "monotone", "mu_init": 1e-4}
    )
    guess_slowdown: float = 0.03
    jit: bool = False
    recheck_density: int | None = 10
    recheck_allocation: str | None = None
    warm_start: str = "auto"
    toppra_grid: int | None = None


def positive_int(value: Any, name: str, low: int) -> int:
    """``value`` as an int, refused unless it is an integer ≥ ``low`` (naming ``name``)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)
