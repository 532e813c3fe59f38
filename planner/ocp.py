"""Optimal-control planning with CasADi and IPOPT (MODEL.md §6).

Two problems share one transcription:

- **rest-to-rest** between a start and a goal pose q = (z, α, β), through
  optional via poses: the states are q and q̇ (and q̈ when the jerk is the
  control), the path is free;
- **fixed path** q(s), s ∈ [0, 1] (a :class:`planner.path.Path`): the states
  are s and ṡ (and s̈), so that the time-optimal result can be compared with
  TOPPRA's on the same path and limits.

Transcription
-------------
Multiple shooting with exact integration. The control is piecewise constant
over the intervals of a uniform grid per phase (a phase runs between two
consecutive poses of start, vias, goal, and has its own duration T_i, a
decision variable): q̈ (or s̈) drives a double integrator, or the jerk q⃛ (s⃛)
a triple integrator. The integrators are linear, so the shooting equations
are exact polynomials and :meth:`OcpResult.to_trajectory` samples exactly the
motion the optimiser chose. (TOPPRA's discretisation is the same: s̈ constant
per segment.)

At every node, with the state and the control of the interval that starts
there (the last node takes the last interval's control), the decision
variables include the joint-force components: f itself (m = 8 for the paper's
machine) for ``allocation = "free"``, so that the optimiser chooses the
allocation subject to G(q) f = w(q, q̇, q̈); or λ (6) with f = K Gᵀ λ for
``dc`` (K = c_ref / c, the rod compliances of MODEL.md §5) and f = Gᵀ λ for
``mp`` — with G f = w, the closed forms of those allocations. The internal
force f_int = (I − G⁺G) f is lifted: f_int = f − Gᵀ μ with G f_int = 0 and μ
(6) a variable, which avoids a symbolic 6 × 6 inverse; the bound is the smooth
‖f_int‖² ≤ r². The path constraints at every node are the strokes, the joint
velocity and acceleration limits of all joints, the optional joint jerk
limits, the drive bounds and the internal-force bound. The control jumps at
the nodes, and on a curved path the joint rates peak between them, so the
joint accelerations (jerks, in jerk mode) are also bounded just before every
node (with the previous interval's control) and the joint speeds and
accelerations at the middle of every interval; the drives and the internal
force are bounded at the nodes. The dense re-check measures what happens in
between.

Friction is the smooth form of :mod:`planner.smooth_friction` (Coulomb with
tanh(v / ε), elastoplastic replaced by its steady-state Stribeck curve). After
a solve, :func:`recheck` evaluates the exact model (the stateful
elastoplastic friction integrated, :func:`dynamics.newton_euler.inverse_dynamics`)
at ``density`` samples per interval and measures every limit with
:func:`planner.recheck.recheck`.

Derivatives: every block of constraints (a node, an interval) is differentiated
symbolically on its own few variables and the results are assembled into the
sparse Jacobian and Hessian by a constant matrix (:class:`planner.nlp.StructuredNlp`);
CasADi's whole-problem Hessian took seconds to build (SX) or was five times
slower to evaluate (MX through ``map``).

Scaling: the force variables are in kN, every inequality row is divided by its
bound (so the bounds are ±1), and the objective by its value at the initial
guess.
"""

from __future__ import annotations

import ast
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocation.linear import weighted_pinv_solve
from dynamics.hermite import QUINTIC_HERMITE
from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from dynamics.trajectory import COORDINATES, Trajectory
from planner.casadi_model import CasadiModel
from planner.nlp import Block, StructuredNlp
from planner.path import (
    ExpressionPath,
    Path,
    check_path_strokes,
    joint_displacements,
    path_from_waypoints,
)
from planner.recheck import LimitCheck, Recheck
from planner.recheck import recheck as measure_limits
from planner.retime import Retimed
from planner.smooth_friction import FrictionSmoothing, smooth_abs
from posture_align.errors import ConfigError, InfeasibleError, PostureAlignError

__all__ = [
    "ALLOCATIONS",
    "DEFAULT_WEIGHTS",
    "Control",
    "InitialGuess",
    "Objective",
    "OcpOptions",
    "OcpProblem",
    "OcpRecheck",
    "OcpResult",
    "OcpSolver",
    "OcpStatus",
    "SymbolicPath",
    "polynomial_guess",
    "recheck",
    "solve_ocp",
    "toppra_guess",
]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: Scale of the force variables, N.
F_SCALE = 1000.0
#: Allocations of the optimal-control planner.
ALLOCATIONS = ("free", "dc", "mp")
#: Weights of the objective terms when not given: time (per s), effort (per N²·s)
#: and energy (per J). For the paper's machine 1 s of holding the platform costs
#: about 1.4e7 N²·s of effort, and lifting it by 6 cm about 330 J.
DEFAULT_WEIGHTS = {"time": 1.0, "effort": 1e-8, "energy": 1e-3}
#: IPOPT return statuses accepted as a solution.
_SOLVED = {"Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable"}
#: Peak speed and acceleration of the quintic 10u³ − 15u⁴ + 6u⁵ on u ∈ [0, 1].
_QUINTIC_SPEED, _QUINTIC_ACCEL = 15.0 / 8.0, 10.0 / math.sqrt(3.0)
#: Phase durations allowed to the optimiser, s.
_T_BOUNDS = (1e-4, 1e5)
#: Allocations tried, in order, for the re-check of a ``free`` plan (as for toppra).
FREE_RECHECK = ("polygon", "qp", "dc")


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


# --------------------------------------------------------------------------- paths


_CA_FUNCTIONS: dict[str, Callable[[Any], Any]] = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "exp": ca.exp,
    "log": ca.log,
    "sqrt": ca.sqrt,
}
_CA_OPERATORS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


def _to_casadi(node: ast.AST, s: Any) -> Any:
    """Translate an expression tree that :func:`~dynamics.expression.parse_expression` accepted."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return float(node.value)
    if isinstance(node, ast.Name):
        return math.pi if node.id == "pi" else s
    if isinstance(node, ast.UnaryOp):
        value = _to_casadi(node.operand, s)
        return -value if isinstance(node.op, ast.USub) else value
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        return _CA_FUNCTIONS[node.func.id](_to_casadi(node.args[0], s))
    if isinstance(node, ast.BinOp):
        return _CA_OPERATORS[type(node.op)](_to_casadi(node.left, s), _to_casadi(node.right, s))
    raise ConfigError(f"path: expression construct {type(node).__name__} is not supported")


class SymbolicPath:
    """A :class:`planner.path.Path` for use inside CasADi.

    An :class:`~planner.path.ExpressionPath` is translated exactly: its
    (validated) expression tree becomes a CasADi expression of s, and CasADi
    differentiates it. Any other path is represented by quintic Hermite
    pieces matching q, q' and q'' at breakpoints: 64 equal pieces merged with
    the path's ``knots`` when it has them (a :class:`~planner.path.WaypointPath`
    does), which reproduces a spline of degree ≤ 5 exactly, since its knots
    are among the waypoints' parameters.

    Parameters
    ----------
    path : Path
        The path, s ∈ [0, 1].
    pieces : int
        Number of equal Hermite pieces (before merging the knots).
    """

    def __init__(self, path: Path, pieces: int = 64) -> None:
        self.path = path
        self.exact = isinstance(path, ExpressionPath)
        s = ca.SX.sym("s")
        if self.exact:
            assert isinstance(path, ExpressionPath)
            q = ca.vertcat(
                *[_to_casadi(ast.parse(t.strip(), mode="eval").body, s) for t in path.texts]
            )
        else:
            grid = np.linspace(0.0, 1.0, pieces + 1)
            knots = getattr(path, "knots", None)
            if knots is not None:
                grid = np.union1d(grid, np.clip(np.asarray(knots, float), 0.0, 1.0))
            self.breakpoints = grid
            q = self._hermite(s, grid)
        jet = [q]
        for _ in range(3):
            jet.append(ca.jacobian(jet[-1], s))
        self._jet = jet
        self._s = s
        self._numeric = ca.Function("path_jet", [s], jet)

    def _hermite(self, s: Any, grid: Array) -> Any:
        p = self.path.evaluate(grid)
        delta = np.diff(grid)[:, None]
        ends = np.stack(
            [
                p.q[:-1],
                p.dq[:-1] * delta,
                p.ddq[:-1] * delta**2,
                p.q[1:],
                p.dq[1:] * delta,
                p.ddq[1:] * delta**2,
            ],
            axis=1,
        )  # (M, 6, 3)
        coefficients = np.einsum("mrc,rk->mkc", ends, QUINTIC_HERMITE)  # (M, 6 powers, 3)
        inner = ca.DM(grid[1:-1])
        start = ca.pw_const(s, inner, ca.DM(grid[:-1]))
        u = (s - start) / ca.pw_const(s, inner, ca.DM(np.diff(grid)))
        q = []
        for c in range(3):
            k = [ca.pw_const(s, inner, ca.DM(coefficients[:, i, c])) for i in range(6)]
            value = k[5]
            for i in range(4, -1, -1):
                value = value * u + k[i]
            q.append(value)
        return ca.vertcat(*q)

    def symbolic(self, s: Any) -> list[Any]:
        """q(s), q'(s), q''(s), q'''(s) as CasADi column vectors (3,)."""
        return list(ca.Function("path", [self._s], self._jet)(s))

    def jet(self, s: ArrayLike) -> Array:
        """Q … q''' of the CasADi form at s, shape (4, n, 3)."""
        s = np.atleast_1d(np.asarray(s, float))
        out = self._numeric.map(s.size)(s.reshape(1, -1))
        return np.stack([np.array(o).T for o in out])


# --------------------------------------------------------------------------- problem


@dataclass(frozen=True)
class OcpProblem:
    """What to plan.

    Give either ``start`` and ``goal`` (rest-to-rest, optional ``via``) or a
    ``path`` (rest to rest along a fixed path).

    Attributes
    ----------
    start, goal : array_like, shape (3,), optional
        Poses (z m, α rad, β rad).
    via : sequence of array_like, shape (3,) each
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
        of :data:`FREE_RECHECK`.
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


@dataclass(frozen=True)
class InitialGuess:
    """A motion to start IPOPT from (it need not be feasible).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Times from 0, s, increasing.
    q, qd, qdd : ndarray, shape (n, 3)
        Pose and its derivatives.
    s, sd, sdd : ndarray, shape (n,), optional
        Path parameter and its derivatives, for a fixed-path problem (without
        them such a problem starts from the polynomial guess).
    f : ndarray, shape (n, m), optional
        Joint-force components, N; default the ``dc`` allocation of the
        smooth model.
    source : str
        What produced it (reported in the result).
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    s: Array | None = None
    sd: Array | None = None
    sdd: Array | None = None
    f: Array | None = None
    source: str = "user"

    def slowed(self, factor: float) -> InitialGuess:
        """The same motion ``factor`` times slower (t·c, q̇/c, q̈/c²): inside the limits."""
        c = float(factor)
        return replace(
            self,
            t=self.t * c,
            qd=self.qd / c,
            qdd=self.qdd / c**2,
            sd=None if self.sd is None else self.sd / c,
            sdd=None if self.sdd is None else self.sdd / c**2,
        )

    @classmethod
    def from_trajectory(cls, traj: Trajectory, source: str = "trajectory") -> InitialGuess:
        """A guess from a sampled trajectory (times shifted to start at 0)."""
        return cls(t=traj.t - traj.t[0], q=traj.q, qd=traj.qd, qdd=traj.qdd, source=source)


@dataclass(frozen=True)
class _Spec:
    """A validated problem."""

    poses: Array  # (P + 1, 3): start, vias, goal (or the ends of the path)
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
        return self.path is not None


def _pose(value: Any, name: str) -> Array:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(
            f"{name}: expected a pose [z m, alpha rad, beta rad] of 3 finite numbers, "
            f"got {value!r}"
        )
    return arr


def _positive_int(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


def _validate(mech: Mechanism, limits: Limits, problem: OcpProblem, options: OcpOptions) -> _Spec:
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
    _positive_int(options.nodes, "plan.nodes", 3)
    _positive_int(options.friction_passes, "plan.friction_passes", 1)
    if options.warm_start not in ("auto", "toppra", "polynomial"):
        raise ConfigError(
            f"plan.warm_start: {options.warm_start!r}; expected auto, toppra or polynomial"
        )
    jerk = _jerk_limits(mech, problem.jerk)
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
        return _Spec(ends, SymbolicPath(problem.path), problem.path, *common)
    if problem.start is None or problem.goal is None:
        raise ConfigError("plan.start, plan.goal: a rest-to-rest problem needs both poses")
    poses = [_pose(problem.start, "plan.start")]
    poses += [_pose(v, f"plan.via[{i}]") for i, v in enumerate(problem.via)]
    poses.append(_pose(problem.goal, "plan.goal"))
    arr = np.array(poses)
    names = ["plan.start", *[f"plan.via[{i}]" for i in range(len(problem.via))], "plan.goal"]
    d = joint_displacements(mech, arr)
    lo, hi = limits.stroke[:, 0], limits.stroke[:, 1]
    for k, name in enumerate(names):
        bad = np.flatnonzero((d[k] < lo - 1e-12) | (d[k] > hi + 1e-12))
        if bad.size:
            j = int(bad[0])
            joint = mech.joint_names[j]
            raise ConfigError(
                f"{name} = {arr[k].tolist()}: joint {joint} would be at d = {d[k, j]:.6g} m, "
                f"outside its stroke [{lo[j]:g}, {hi[j]:g}] m (see limits.stroke.{joint})"
            )
    guide = path_from_waypoints(arr, mech, "plan.start/via/goal")
    return _Spec(arr, None, guide, *common)


def _jerk_limits(mech: Mechanism, raw: Any) -> Array | None:
    if raw is None:
        return None
    n = len(mech.joint_names)
    if isinstance(raw, Mapping):
        out = np.full(n, np.inf)
        for name, value in raw.items():
            out[mech.joint_index(name)] = float(value)
    else:
        out = np.array(raw, dtype=float)
        if out.shape != (n,):
            raise ConfigError(
                f"plan.jerk: expected {n} limits (joints {' '.join(mech.joint_names)}), "
                f"got shape {out.shape}"
            )
    if np.any(np.isnan(out)) or np.any(out <= 0.0):
        raise ConfigError(f"plan.jerk: expected limits > 0 in m/s³, got {out.tolist()}")
    return out if np.any(np.isfinite(out)) else None


# --------------------------------------------------------------------------- guesses


def _quintic(u: Array) -> tuple[Array, Array, Array]:
    """The rest-to-rest law σ(u) = 10u³ − 15u⁴ + 6u⁵ and its derivatives."""
    u = np.clip(u, 0.0, 1.0)
    return (
        u**3 * (10 - 15 * u + 6 * u**2),
        30 * u**2 * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


def polynomial_guess(
    mech: Mechanism, limits: Limits, problem: OcpProblem, samples: int = 201
) -> InitialGuess:
    """A smooth rest-to-rest guess: the quintic time law along the path.

    Rest-to-rest problems follow the straight line between start and goal (a
    C² spline through start, vias and goal, :func:`planner.path.path_from_waypoints`);
    fixed-path problems the path. The duration is the shortest for which the
    law keeps every joint velocity within its limit, and the joint
    accelerations within theirs to first order.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Velocity and acceleration limits, shape (n_joints,).
    problem : OcpProblem
        The problem.
    samples : int
        Number of samples.

    Returns
    -------
    InitialGuess
        With ``s``, ``sd``, ``sdd`` the parameter of the followed path.
    """
    spec = _validate(mech, limits, problem, OcpOptions())
    return _polynomial_guess(mech, limits, spec.guide, samples)


def _polynomial_guess(mech: Mechanism, limits: Limits, path: Path, samples: int) -> InitialGuess:
    model = CasadiModel(mech, friction=False)
    p = path.evaluate(np.linspace(0.0, 1.0, 401))
    _, v, a = model.kinematics.map(p.q.shape[0])(p.q.T, p.dq.T, p.ddq.T)
    speed = float(np.max(np.abs(np.array(v)) / limits.velocity[:, None]))
    curvature = float(np.max(np.abs(np.array(a)) / limits.acceleration[:, None]))
    T = max(
        _QUINTIC_SPEED * speed,
        math.sqrt(_QUINTIC_ACCEL * speed + _QUINTIC_SPEED**2 * curvature),
        1e-3,
    )
    t = np.linspace(0.0, T, samples)
    u, du, ddu = _quintic(t / T)
    du, ddu = du / T, ddu / T**2
    p = path.evaluate(u)
    return InitialGuess(
        t=t,
        q=p.q,
        qd=p.dq * du[:, None],
        qdd=p.ddq * du[:, None] ** 2 + p.dq * ddu[:, None],
        s=u,
        sd=du,
        sdd=ddu,
        source="polynomial",
    )


def toppra_guess(
    mech: Mechanism, limits: Limits, problem: OcpProblem, grid: int = 100
) -> InitialGuess:
    """TOPPRA's time-optimal motion on the straight (or fixed) path, as a guess.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        The limits.
    problem : OcpProblem
        The problem: its path (or the spline through its poses) and allocation.
    grid : int
        TOPPRA grid points.

    Returns
    -------
    InitialGuess
        The re-checked TOPPRA motion with its path parameter.

    Raises
    ------
    ConfigError
        If the TOPPRA planner is not available (toppra not installed).
    PostureAlignError
        What TOPPRA raises (an infeasible path, for example).
    """
    from planner import PLANNERS, PlanProblem

    if "toppra" not in PLANNERS:
        raise ConfigError("plan.warm_start: 'toppra' needs the toppra package, not installed")
    spec = _validate(mech, limits, problem, OcpOptions())
    result = PLANNERS["toppra"](
        PlanProblem(
            mechanism=mech,
            limits=limits,
            path=spec.guide,
            allocation=spec.allocation,
            grid=grid,
            recheck_density=1,
            backoff=0,
            violation_tol=1e9,  # a guess: no back-off, whatever the re-check says
        )
    )
    r, traj = result.retimed, result.trajectory
    return InitialGuess(
        t=r.t, q=traj.q, qd=traj.qd, qdd=traj.qdd, s=r.s, sd=r.sd, sdd=r.sdd, source="toppra"
    )


# --------------------------------------------------------------------------- transcription


def _shoot(X: Any, U: Any, h: Any, order: int) -> Any:
    """Exact step of a chain of ``order`` integrators driven by a constant control."""
    nq = U.shape[0]
    blocks = [X[i * nq : (i + 1) * nq, :] for i in range(order)]
    out = []
    for i in range(order):
        value = 0
        factorial = 1.0
        for j in range(i, order):
            value = value + blocks[j] * h ** (j - i) / factorial
            factorial *= j - i + 1
        value = value + U * h ** (order - i) / factorial
        out.append(value)
    return ca.vertcat(*out)


@dataclass
class _Layout:
    """Where everything sits in the decision vector and in the constraint vector."""

    nx: int
    nu: int
    nf: int
    intervals: int
    phases: tuple[int, ...]
    row_names: list[str]
    row_nodes: NDArray[np.intp]
    row_scale: Array
    lbg: Array
    ubg: Array

    def split(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """X (nx, N+1), U (nu, N), F (nf, N+1), T (P,) from the decision vector."""
        N = self.intervals
        a = self.nx * (N + 1)
        b = a + self.nu * N
        c = b + self.nf * (N + 1)
        return (
            x[:a].reshape(N + 1, self.nx).T,
            x[a:b].reshape(N, self.nu).T,
            x[b:c].reshape(N + 1, self.nf).T,
            x[c:],
        )

    def join(self, X: Array, U: Array, F: Array, T: Array) -> Array:
        """The decision vector from its parts (the inverse of :meth:`split`)."""
        return np.concatenate([X.T.ravel(), U.T.ravel(), F.T.ravel(), np.asarray(T, float)])

    def steps(self, T: Array) -> Array:
        """The step h_k of every interval, s, from the phase durations."""
        return np.repeat(np.asarray(T, float) / np.array(self.phases), self.phases)


class OcpSolver:
    """The transcribed problem, built once and solved from any initial guess.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Strokes, joint velocity and acceleration limits, drive bounds and the
        internal-force bound.
    problem : OcpProblem
        What to plan.
    options : OcpOptions, optional
        How.

    Attributes
    ----------
    setup_time : float
        Wall time of building the NLP and its derivative functions, s.
    """

    def __init__(
        self,
        mech: Mechanism,
        limits: Limits,
        problem: OcpProblem,
        options: OcpOptions | None = None,
    ) -> None:
        start = time.perf_counter()
        self.mech, self.limits, self.problem = mech, limits, problem
        self.options = options or OcpOptions()
        self.spec = _validate(mech, limits, problem, self.options)
        self.model = CasadiModel(
            mech,
            self.options.smoothing,
            friction=self.options.friction,
            friction_passes=self.options.friction_passes,
        )
        self._check_rest()
        self._polynomial = _polynomial_guess(mech, limits, self.spec.guide, 201)
        self.layout = self._build()
        self.setup_time = time.perf_counter() - start
        log.debug("ocp: %d constraints, built in %.3f s", self.layout.lbg.size, self.setup_time)

    # ------------------------------------------------------------------ building

    def _phases(self) -> tuple[int, ...]:
        """Intervals per phase, in proportion to the phase durations of the polynomial guess."""
        intervals = self.options.nodes - 1
        P = self.spec.poses.shape[0] - 1
        if self.spec.fixed_path or P == 1:
            return (intervals,)
        if intervals < 2 * P:
            raise ConfigError(
                f"plan.nodes: {self.options.nodes} nodes are too few for {P} phases "
                f"(start, {P - 1} via poses, goal); expected at least {2 * P + 1}"
            )
        share = np.diff(self._via_times(self._polynomial))
        share = share / share.sum()
        counts = np.maximum(2, np.round(share * intervals)).astype(int)
        while counts.sum() > intervals:
            counts[np.argmax(counts)] -= 1
        while counts.sum() < intervals:
            counts[np.argmin(counts / share)] += 1
        return tuple(int(c) for c in counts)

    def _via_times(self, guess: InitialGuess) -> Array:
        """Times of start, vias and goal along a guess: the nearest samples, in order."""
        times = [0.0]
        k0 = 0
        for pose in self.spec.poses[1:-1]:
            k = k0 + int(np.argmin(np.linalg.norm(guess.q[k0:] - pose, axis=1)))
            times.append(float(guess.t[k] - guess.t[0]))
            k0 = k
        times.append(float(guess.t[-1] - guess.t[0]))
        out = np.array(times)
        if np.any(np.diff(out) <= 0.0):
            raise ConfigError("initial guess: it does not pass the via poses in order")
        return out

    def _motion(self, x: Any, u: Any, jerk_mode: bool) -> tuple[Any, Any, Any, Any]:
        """q, q̇, q̈, q⃛ at a node from the state and the control."""
        if self.spec.path is None:
            if jerk_mode:
                return x[0:3], x[3:6], x[6:9], u
            return x[0:3], x[3:6], u, ca.DM.zeros(3)
        s, sd = x[0], x[1]
        sdd, sddd = (x[2], u[0]) if jerk_mode else (u[0], 0.0)
        p0, p1, p2, p3 = self.spec.path.symbolic(s)
        return (
            p0,
            p1 * sd,
            p2 * sd**2 + p1 * sdd,
            p3 * sd**3 + 3 * p2 * sd * sdd + p1 * sddd,
        )

    def _control_scale(self) -> Array:
        """Typical size of the control of every coordinate, from the polynomial guess."""
        guess = self._polynomial
        assert guess.sdd is not None
        series = guess.sdd[:, None] if self.spec.fixed_path else guess.qdd
        if self.spec.control is Control.JERK:
            series = np.diff(series, axis=0) / np.diff(guess.t)[:, None]
        peak = np.max(np.abs(series), axis=0)
        return np.asarray(np.maximum(peak, 1e-3 * float(peak.max()) + 1e-12))

    def _build(self) -> _Layout:
        spec, limits, model, opts = self.spec, self.limits, self.model, self.options
        phases = self._phases()
        P = len(phases)
        N = sum(phases)
        jerk_mode = spec.control is Control.JERK
        order = 3 if jerk_mode else 2
        nq = 1 if spec.fixed_path else 3
        nx, nu = nq * order, nq
        dyn = model.allocated_dynamics(spec.allocation)
        n_alloc = model.m if spec.allocation == "free" else 6
        lifted = spec.allocation != "mp"  # f_int = f − Gᵀμ with G f_int = 0
        nf = n_alloc + (6 if lifted else 0)
        names = self.mech.joint_names
        act = self.mech.actuator_names
        active = np.flatnonzero(self.mech.active_mask).tolist()
        jerk_rows = (
            np.flatnonzero(np.isfinite(spec.jerk)).tolist() if spec.jerk is not None else []
        )
        ones = np.ones(len(names))

        # One node: the joint-space motion from the state and control, then every row.
        xk, uk, fk = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("f", nf)
        q, qd, qdd, qddd = self._motion(xk, uk, jerk_mode)
        out = dyn(q=q, qd=qd, qdd=qdd, x=F_SCALE * fk[:n_alloc])
        drive_scale = np.max(np.abs(limits.drive), axis=1)
        r = float(limits.internal_force)
        rows = [out["d"], out["v"] / limits.velocity, out["a"] / limits.acceleration]
        row_names = [f"stroke {n}" for n in names] + [f"velocity {n}" for n in names]
        row_names += [f"acceleration {n}" for n in names]
        row_scale = [ones, limits.velocity, limits.acceleration]
        lo = [limits.stroke[:, 0], -ones, -ones]
        hi = [limits.stroke[:, 1], ones, ones]
        jerk_expr = None
        if jerk_rows:
            assert spec.jerk is not None
            jerk_limit = spec.jerk[jerk_rows]
            jerk_expr = model.joint_jerk(q, qd, qdd, qddd)[jerk_rows] / jerk_limit
            rows.append(jerk_expr)
            row_names += [f"jerk {names[j]}" for j in jerk_rows]
            row_scale.append(jerk_limit)
            lo.append(-np.ones(len(jerk_rows)))
            hi.append(np.ones(len(jerk_rows)))
        wrench = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
        rows += [out["residual"] / F_SCALE, out["drive"] / drive_scale]
        row_names += [f"equilibrium {c}" for c in wrench] + [f"drive {n}" for n in act]
        row_scale += [np.full(6, F_SCALE), drive_scale]
        lo += [np.zeros(6), limits.drive[:, 0] / drive_scale]
        hi += [np.zeros(6), limits.drive[:, 1] / drive_scale]
        fint: Any = 0.0
        if lifted:
            f_int = out["f"] / F_SCALE - ca.mtimes(out["G"].T, fk[n_alloc:])
            fint = ca.sumsqr(f_int) * (F_SCALE / r) ** 2
            rows += [ca.mtimes(out["G"], f_int), fint]
            row_names += [f"internal force projection {c}" for c in wrench]
            row_names.append("internal force (squared, per r²)")
            row_scale += [np.full(6, F_SCALE), np.ones(1)]
            lo += [np.zeros(6), np.array([-np.inf])]
            hi += [np.zeros(6), np.ones(1)]
        v_act = out["v"][active]
        self._nodes_fn = ca.Function(
            "nodes",
            [xk, uk, fk],
            [q, qd, qdd, qddd, out["f"], out["drive"], out["internal_force_sq"], v_act],
        ).map(N + 1)

        # Objective parameters: 1/J_ref, weights of time, effort, energy, regularisation.
        p = ca.SX.sym("p", 5)
        Ta, Tb = ca.SX.sym("Ta"), ca.SX.sym("Tb")
        coef = ca.SX.sym("coef", 2)  # trapezoid weights of the node: h_{k−1}/2, h_k/2 per T
        rate: Any = 0.0
        if spec.objective in (Objective.TIME_EFFORT, Objective.EFFORT):
            rate = rate + p[2] * ca.sumsqr(out["drive"])
        if spec.objective is Objective.TIME_ENERGY:
            power = ca.sum1(smooth_abs(out["drive"] * v_act, opts.energy_width))
            rate = rate + p[3] * power
        node_obj = p[0] * rate * (coef[0] * Ta + coef[1] * Tb)
        if spec.allocation == "free":
            node_obj = node_obj + p[4] * fint / (N + 1)

        # Indices of the decision vector: X, U, F node-major, then T.
        iX = np.arange(nx * (N + 1)).reshape(N + 1, nx)
        iU = nx * (N + 1) + np.arange(nu * N).reshape(N, nu)
        iF = nx * (N + 1) + nu * N + np.arange(nf * (N + 1)).reshape(N + 1, nf)
        iT = nx * (N + 1) + nu * N + nf * (N + 1) + np.arange(P)
        n_x = int(iT[-1]) + 1
        phase_of = np.repeat(np.arange(P), phases)  # phase of every interval
        inv_n = 1.0 / np.array(phases, float)
        k_all = np.arange(N + 1)
        before = phase_of[np.maximum(k_all - 1, 0)]
        after = phase_of[np.minimum(k_all, N - 1)]
        node_const = np.column_stack(
            [
                np.where(k_all > 0, 0.5 * inv_n[before], 0.0),
                np.where(k_all < N, 0.5 * inv_n[after], 0.0),
            ]
        )
        blocks = [
            Block(
                name="node",
                z=ca.vertcat(xk, uk, fk, Ta, Tb),
                c=coef,
                rows=ca.vertcat(*rows),
                obj=node_obj,
                index=np.hstack(
                    [iX, iU[np.minimum(k_all, N - 1)], iF, iT[before, None], iT[after, None]]
                ),
                const=node_const,
                lo=np.concatenate(lo),
                hi=np.concatenate(hi),
                row_names=row_names,
                row_scale=np.concatenate(row_scale),
                nodes=k_all,
            )
        ]
        # The other side of every inner node: the joint accelerations (jerks) with the
        # previous interval's control (q̈ or q⃛ jumps at a node; on a curved path so does
        # the joint acceleration).
        left_rows = jerk_expr if jerk_mode else out["a"] / limits.acceleration
        if left_rows is not None and N > 1:
            if jerk_mode:
                assert spec.jerk is not None
                left_names = [f"jerk {names[j]} (left of node)" for j in jerk_rows]
                left_scale = spec.jerk[jerk_rows]
            else:
                left_names = [f"acceleration {n} (left of node)" for n in names]
                left_scale = limits.acceleration
            inner = np.arange(1, N)
            blocks.append(
                Block(
                    name="left",
                    z=ca.vertcat(xk, uk),
                    c=ca.SX.sym("none", 0),
                    rows=left_rows,
                    obj=ca.SX(0.0),
                    index=np.hstack([iX[inner], iU[inner - 1]]),
                    const=np.zeros((N - 1, 0)),
                    lo=-np.ones(len(left_names)),
                    hi=np.ones(len(left_names)),
                    row_names=left_names,
                    row_scale=np.asarray(left_scale, float),
                    nodes=inner,
                )
            )
        # Shooting: exact integration over every interval; the time and smoothness terms.
        xk1, Tk, inv = ca.SX.sym("x1", nx), ca.SX.sym("T"), ca.SX.sym("inv_n")
        h = Tk * inv
        u_scale = self._control_scale()
        defect = xk1 - _shoot(xk, uk, h, order)
        # Joint speeds and accelerations at the middle of the interval too: on a curved
        # path (or with the jerk as control) they peak between the nodes.
        q_mid, qd_mid, qdd_mid, _ = self._motion(_shoot(xk, uk, h / 2, order), uk, jerk_mode)
        _, v_mid, a_mid = model.kinematics(q_mid, qd_mid, qdd_mid)
        mid = ca.vertcat(v_mid / limits.velocity, a_mid / limits.acceleration)
        interval_obj = p[0] * p[1] * h + p[4] * ca.sumsqr(uk / u_scale) / N
        state_names = (
            ["s", "ds", "dds"][:nx]
            if spec.fixed_path
            else [f"{d} {c}" for d in ("q", "qd", "qdd")[:order] for c in COORDINATES]
        )
        k_int = np.arange(N)
        blocks.append(
            Block(
                name="interval",
                z=ca.vertcat(xk, xk1, uk, Tk),
                c=inv,
                rows=ca.vertcat(defect, mid),
                obj=interval_obj,
                index=np.hstack([iX[:-1], iX[1:], iU, iT[phase_of, None]]),
                const=inv_n[phase_of, None],
                lo=np.concatenate([np.zeros(nx), -ones, -ones]),
                hi=np.concatenate([np.zeros(nx), ones, ones]),
                row_names=[f"continuity {n}" for n in state_names]
                + [f"velocity {n} (middle of interval)" for n in names]
                + [f"acceleration {n} (middle of interval)" for n in names],
                row_scale=np.concatenate([np.ones(nx), limits.velocity, limits.acceleration]),
                nodes=k_int + 1,
            )
        )
        if spec.objective is Objective.EFFORT and P > 1:
            assert spec.duration is not None
            T_all = ca.SX.sym("T", P)
            blocks.append(
                Block(
                    name="duration",
                    z=T_all,
                    c=ca.SX.sym("none", 0),
                    rows=ca.sum1(T_all),
                    obj=ca.SX(0.0),
                    index=iT[None, :],
                    const=np.zeros((1, 0)),
                    lo=np.array([spec.duration]),
                    hi=np.array([spec.duration]),
                    row_names=["total duration"],
                    row_scale=np.ones(1),
                    nodes=np.array([N]),
                )
            )
        nlp = StructuredNlp(blocks, n_x, p, jit=opts.jit)
        self._nlp = nlp
        self._solvers: dict[bool, Any] = {}
        return _Layout(
            nx=nx,
            nu=nu,
            nf=nf,
            intervals=N,
            phases=phases,
            row_names=[n for b in blocks for _ in range(b.n) for n in b.row_names],
            row_nodes=np.concatenate([np.repeat(b.nodes, len(b.row_names)) for b in blocks]),
            row_scale=np.concatenate([np.tile(b.row_scale, b.n) for b in blocks]),
            lbg=np.concatenate([np.tile(b.lo, b.n) for b in blocks]),
            ubg=np.concatenate([np.tile(b.hi, b.n) for b in blocks]),
        )

    # ------------------------------------------------------------------ solving

    def initial_point(self, guess: InitialGuess | None = None) -> Array:
        """The decision vector of a guess, interpolated on this problem's grid.

        Parameters
        ----------
        guess : InitialGuess, optional
            Default: the polynomial guess. A fixed-path problem needs ``s``,
            ``sd`` and ``sdd`` in the guess (else the polynomial one is used).

        Returns
        -------
        ndarray
            Node states, interval controls (q̈ at the interval's midpoint, or
            the jerk that joins the node accelerations), the force variables
            of the ``dc`` allocation of the smooth model (or the guess's f) and
            the phase durations.
        """
        spec, lay = self.spec, self.layout
        if guess is None or (spec.fixed_path and guess.sdd is None):
            guess = self._polynomial
        phases = lay.phases
        via_t = self._via_times(guess)
        t0 = guess.t - guess.t[0]
        T = np.diff(via_t)
        node_t = np.concatenate(
            [via_t[i] + T[i] * np.arange(n) / n for i, n in enumerate(phases)] + [via_t[-1:]]
        )
        mid_t = 0.5 * (node_t[:-1] + node_t[1:])

        def at(values: Any, times: Array) -> Array:
            v = np.asarray(values, float).reshape(t0.size, -1)
            return np.column_stack([np.interp(times, t0, v[:, c]) for c in range(v.shape[1])])

        states = (
            [guess.s, guess.sd, guess.sdd] if spec.fixed_path else [guess.q, guess.qd, guess.qdd]
        )
        order = lay.nx // lay.nu
        X = np.hstack([at(v, node_t) for v in states[:order]]).T
        if order == 2:
            U = at(states[2], mid_t).T
        else:
            U = (np.diff(at(states[2], node_t), axis=0) / np.diff(node_t)[:, None]).T
        X[:, 0], X[:, -1] = self._endpoint(0), self._endpoint(-1)
        f = None if guess.f is None else at(guess.f, node_t).T
        return lay.join(X, U, self._force_guess(X, U, f), T)

    def _endpoint(self, which: int) -> Array:
        """The state at rest at the start (0) or the goal (−1)."""
        out = np.zeros(self.layout.nx)
        if self.spec.fixed_path:
            out[0] = 0.0 if which == 0 else 1.0
        else:
            out[:3] = self.spec.poses[which]
        return out

    def _force_guess(self, X: Array, U: Array, f: Array | None) -> Array:
        """Force variables at the nodes, shape (nf, N + 1), from f (m, N + 1) N or dc."""
        N = self.layout.intervals
        m = self.model.m
        U_nodes = np.hstack([U, U[:, -1:]])
        q, qd, qdd = (
            np.array(a) for a in self._nodes_fn(X, U_nodes, np.zeros((self.layout.nf, N + 1)))[:3]
        )
        dyn = self.model.dynamics.map(N + 1)

        def blocks(out: Mapping[str, Any]) -> tuple[Array, Array, Array]:
            G = np.array(out["G"]).reshape(6, N + 1, m).transpose(1, 0, 2)  # (N+1, 6, m)
            return G, np.array(out["w"]).T, np.array(out["compliance"]).T

        if f is None:
            f = np.zeros((m, N + 1))
            for _ in range(2):  # dc, with the friction of the previous pass
                G, w, c = blocks(dyn(q=q, qd=qd, qdd=qdd, x=f))
                f = weighted_pinv_solve(G, w, 1.0 / c).T
        G, w, c = blocks(dyn(q=q, qd=qd, qdd=qdd, x=f))
        if self.spec.allocation == "free":
            alloc = f / F_SCALE
        else:
            k = (
                self.model.reference_compliance / c
                if self.spec.allocation == "dc"
                else np.ones_like(c)
            )
            GK = G * k[:, None, :]
            lam = np.linalg.solve(GK @ np.swapaxes(G, 1, 2), w[..., None])[..., 0]
            f = np.einsum("nrm,nr->mn", GK, lam).astype(float)
            alloc = np.asarray(lam.T / F_SCALE, dtype=float)
        if self.spec.allocation == "mp":
            return alloc
        Gf = np.einsum("nrm,mn->nr", G, f)
        mu = np.linalg.solve(G @ np.swapaxes(G, 1, 2), Gf[..., None])[..., 0]
        return np.vstack([alloc, mu.T / F_SCALE])

    def bounds(self) -> tuple[Array, Array]:
        """lbx, ubx: rest at the ends, the poses at the phase boundaries, s ∈ [0, 1], ṡ ≥ 0."""
        spec, lay = self.spec, self.layout
        N = lay.intervals
        X_lo = np.full((lay.nx, N + 1), -np.inf)
        X_hi = np.full((lay.nx, N + 1), np.inf)
        if spec.fixed_path:
            X_lo[0], X_hi[0] = 0.0, 1.0
            X_lo[1] = 0.0
        X_lo[:, 0] = X_hi[:, 0] = self._endpoint(0)
        X_lo[:, N] = X_hi[:, N] = self._endpoint(-1)
        for i, k in enumerate(np.cumsum(lay.phases)[:-1]):
            X_lo[:3, k] = X_hi[:3, k] = spec.poses[i + 1]
        U_inf = np.full((lay.nu, N), np.inf)
        F_inf = np.full((lay.nf, N + 1), np.inf)
        T_lo = np.full(len(lay.phases), _T_BOUNDS[0])
        T_hi = np.full(len(lay.phases), _T_BOUNDS[1])
        if spec.objective is Objective.EFFORT and len(lay.phases) == 1:
            assert spec.duration is not None
            T_lo[:] = T_hi[:] = spec.duration
        return lay.join(X_lo, -U_inf, -F_inf, T_lo), lay.join(X_hi, U_inf, F_inf, T_hi)

    def _weights(self) -> Array:
        """Weights of time, effort and energy in the objective J."""
        w, kind = self.spec.weights, self.spec.objective
        if kind is Objective.TIME:
            return np.array([1.0, 0.0, 0.0])
        if kind is Objective.EFFORT:
            return np.array([0.0, 1.0, 0.0])
        if kind is Objective.TIME_EFFORT:
            return np.array([w["time"], w["effort"], 0.0])
        return np.array([w["time"], 0.0, w["energy"]])

    def solve(self, guess: InitialGuess | None = None) -> OcpResult:
        """Solve from a guess.

        Parameters
        ----------
        guess : InitialGuess, optional
            The motion to start from; default per ``options.warm_start``:
            TOPPRA on the straight (or fixed) path, else the polynomial guess.

        Returns
        -------
        OcpResult
            Without the re-check (see :func:`recheck`, or :func:`solve_ocp`).

        Raises
        ------
        InfeasibleError
            If IPOPT does not report success; the message gives its status and
            the largest constraint violation at the last iterate, by name and node.
        """
        if guess is None and self.options.warm_start != "polynomial":
            guess = self._toppra_guess()
        if guess is not None and self.spec.fixed_path and guess.sdd is None:
            log.info("ocp: the guess has no path parameter; using the polynomial guess")
            guess = None
        warm = guess is not None and guess.source != "polynomial"
        if warm and self.options.guess_slowdown > 0.0:
            assert guess is not None
            guess = guess.slowed(1.0 + self.options.guess_slowdown)
        x0 = self.initial_point(guess)
        source = guess.source if guess is not None else "polynomial"
        lbx, ubx = self.bounds()
        x0 = np.clip(x0, lbx, ubx)
        weights = self._weights()
        J0 = float(self._nlp.objective(x0, np.r_[1.0, weights, 0.0]))
        p = np.r_[1.0 / J0 if J0 > 0.0 else 1.0, weights, self.options.regularization]
        solver = self._ipopt(warm)
        start = time.perf_counter()
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self.layout.lbg, ubg=self.layout.ubg)
        wall = time.perf_counter() - start
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", -1))
        x = np.array(sol["x"]).ravel()
        if status not in _SOLVED:
            g = np.array(sol["g"]).ravel()
            raise InfeasibleError(
                f"plan (ocp): IPOPT stopped with status {status} after {iterations} iterations "
                f"({wall:.2f} s); {self._worst_violation(x, g)}"
            )
        log.info("ocp: %s in %d iterations, %.3f s (guess: %s)", status, iterations, wall, source)
        timing = {
            key[len("t_wall_") :]: float(value)
            for key, value in stats.items()
            if key.startswith("t_wall_nlp") and float(value) > 0.0
        }
        timing["total"] = wall
        return self._result(x, status, iterations, timing, source, weights)

    def _toppra_guess(self) -> InitialGuess | None:
        """TOPPRA's motion on the straight (or fixed) path, None when it cannot give one."""
        try:
            return toppra_guess(
                self.mech,
                self.limits,
                self.problem,
                self.options.toppra_grid or self.options.nodes,
            )
        except PostureAlignError as error:
            if self.options.warm_start == "toppra":
                raise
            log.info("ocp: no TOPPRA guess (%s); using the polynomial guess", error)
            return None

    def _worst_violation(self, x: Array, g: Array) -> str:
        """What blocks, in words: the worst violations at the last iterate and the active limits.

        When IPOPT gives up on feasibility, its last iterate holds the limits
        (inequalities) and violates equations; the limits at their bounds there
        are the ones that block.
        """
        lay = self.layout
        with np.errstate(invalid="ignore"):
            excess = np.maximum(lay.lbg - g, g - lay.ubg)
        excess = np.where(np.isfinite(excess), excess, -np.inf)
        times = np.concatenate([[0.0], np.cumsum(lay.steps(lay.split(x)[3]))])
        equation = lay.lbg == lay.ubg
        parts = []
        for kind, mask in (("limit", ~equation), ("equation", equation)):
            masked = np.where(mask, excess, -np.inf)
            k = int(np.argmax(masked))
            if masked[k] <= 1e-6:
                continue
            node = int(lay.row_nodes[k])
            bound = lay.ubg[k] if g[k] > lay.ubg[k] else lay.lbg[k]
            parts.append(
                f"largest {kind} violation {lay.row_names[k]} at node {node} "
                f"(t = {times[min(node, lay.intervals)]:.4g} s): {g[k] * lay.row_scale[k]:.6g} "
                f"against {bound * lay.row_scale[k]:.6g}"
            )
        active = ~equation & (excess > -1e-6)
        if np.any(active):
            names, counts = np.unique(
                [lay.row_names[k].split(" (")[0] for k in np.flatnonzero(active)],
                return_counts=True,
            )
            order = np.argsort(-counts)[:4]
            parts.append(
                "limits at their bounds (what blocks): "
                + ", ".join(f"{names[i]} at {counts[i]} nodes" for i in order)
            )
        if not parts:
            return "no constraint is violated at the last iterate (it stopped short of optimal)"
        return "at the last iterate, " + "; ".join(parts)

    def _ipopt(self, warm: bool) -> Any:
        """IPOPT on the structured NLP: the cold settings, or those for a near-optimal guess."""
        if warm not in self._solvers:
            opts = self.options
            ipopt: dict[str, Any] = {
                "print_level": 0,
                "sb": "yes",
                "tol": opts.tol,
                "max_iter": opts.max_iter,
                "mu_strategy": "adaptive",
                "mumps_pivot_order": 0,  # AMD: 3-5x faster factorisations here than the default
            }
            if warm:
                ipopt.update(opts.warm_ipopt)
            ipopt.update(opts.ipopt)
            nlp = self._nlp
            problem: dict[str, Any] = {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}
            settings: dict[str, Any] = {
                "ipopt": ipopt,
                "print_time": False,
                "error_on_fail": False,
                "grad_f": nlp.grad_f,
                "jac_g": nlp.jac_g,
                "hess_lag": nlp.hess_lag,
            }
            self._solvers[warm] = ca.nlpsol("ocp", "ipopt", problem, settings)
        return self._solvers[warm]

    def _check_rest(self) -> None:
        """Refuse a problem whose start or goal cannot be held at rest within the limits."""
        from allocation import ALLOCATORS

        spec, lim = self.spec, self.limits
        poses = spec.poses[[0, -1]]
        zeros = np.zeros_like(poses)
        traj = Trajectory.from_arrays([0.0, 1.0], poses, zeros, zeros, "plan")
        method, options = spec.allocation, {}
        if method == "free":
            method = next(m for m in FREE_RECHECK if m in ALLOCATORS)
            if method in ("polygon", "qp", "minmax"):
                options = {"drive_bounds": lim.drive, "internal_force": lim.internal_force}
        res = inverse_dynamics(self.mech, traj, method, options)
        tol = 1e-9 * np.max(np.abs(lim.drive))
        for k, which in enumerate(("start", "goal")):
            low = lim.drive[:, 0] - res.drive[k]
            high = res.drive[k] - lim.drive[:, 1]
            j = int(np.argmax(np.maximum(low, high)))
            where = f"the platform cannot be held at rest at the {which} pose {poses[k].tolist()}"
            if max(low[j], high[j]) > tol:
                name = self.mech.actuator_names[j]
                raise InfeasibleError(
                    f"plan: {where}: drive {name} = {res.drive[k, j]:.6g} N is outside "
                    f"[{lim.drive[j, 0]:g}, {lim.drive[j, 1]:g}] N with the {method} allocation "
                    f"(see limits.drive.{name})"
                )
            if res.internal_force[k] > lim.internal_force * (1 + 1e-9):
                raise InfeasibleError(
                    f"plan: {where}: the {method} allocation needs an internal force of "
                    f"{res.internal_force[k]:.6g} N > limits.internal_force = "
                    f"{lim.internal_force:g} N"
                )

    def _result(
        self,
        x: Array,
        status: str,
        iterations: int,
        timing: dict[str, float],
        source: str,
        weights: Array,
    ) -> OcpResult:
        spec = self.spec
        X, U, F, T = self.layout.split(x)
        h = self.layout.steps(T)
        U_nodes = np.hstack([U, U[:, -1:]])
        q, qd, qdd, _, f, drive, fint2, v_act = (
            np.array(a).T for a in self._nodes_fn(X, U_nodes, F)
        )

        def trapezoid(y: Array) -> float:
            return float(np.sum(h * 0.5 * (y[:-1] + y[1:])))

        T_total = float(np.sum(T))
        effort = trapezoid(np.sum(drive**2, axis=1))
        width = self.options.energy_width
        energy = trapezoid(np.sum(np.sqrt((drive * v_act) ** 2 + width**2) - width, axis=1))
        return OcpResult(
            t=np.concatenate([[0.0], np.cumsum(h)]),
            q=q,
            qd=qd,
            qdd=qdd,
            f=f,
            drive=drive,
            internal_force=np.sqrt(np.maximum(fint2[:, 0], 0.0)),
            T=T_total,
            phase_durations=np.asarray(T, float),
            states=X.T.copy(),
            controls=U.T.copy(),
            control=spec.control,
            allocation=spec.allocation,
            objective=spec.objective,
            objective_value=float(np.dot(weights, [T_total, effort, energy])),
            effort=effort,
            energy=energy,
            status=OcpStatus(_SOLVED[status]),
            ipopt_status=status,
            iterations=iterations,
            solve_time=timing["total"],
            setup_time=self.setup_time,
            timing=timing,
            guess=source,
            path=spec.path,
            jerk_limits=spec.jerk,
        )


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class OcpRecheck:
    """The exact model evaluated densely on a planned motion, every limit measured.

    Attributes
    ----------
    check : planner.recheck.Recheck
        Velocity, acceleration, drive, internal-force and stroke excesses
        (relative; negative values are margins), with the worst sample of
        each. For a rest-to-rest plan its ``s`` is the normalised time t / T.
    jerk : planner.recheck.LimitCheck or None
        The worst joint jerk against the jerk limits, when there are any.
    allocation : str
        The allocation the re-check used.
    evaluation : InverseDynamicsResult
        The exact model at the samples.
    """

    check: Recheck
    jerk: LimitCheck | None
    allocation: str
    evaluation: InverseDynamicsResult

    @property
    def checks(self) -> tuple[LimitCheck, ...]:
        """The worst sample of every kind of limit."""
        return self.check.checks + ((self.jerk,) if self.jerk is not None else ())

    @property
    def worst(self) -> LimitCheck:
        """The check with the largest relative excess."""
        return max(self.checks, key=lambda c: c.excess)

    @property
    def samples(self) -> int:
        """Number of samples."""
        return self.evaluation.n

    def ok(self, tolerance: float = 5e-3) -> bool:
        """Whether every limit holds to ``tolerance`` (relative).

        A sample the allocation could not fit within its bounds counts through
        the excess of the forces it returned there (its least-violation
        point), as in :meth:`planner.recheck.Recheck.ok`.
        """
        return self.worst.excess <= tolerance


@dataclass(frozen=True)
class OcpResult:
    """A solved optimal-control problem, at the nodes.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Node times, s (n = nodes).
    q, qd, qdd : ndarray, shape (n, 3)
        Pose and its derivatives at the nodes; in acceleration mode q̈ is the
        value just after the node (the control of the interval it starts).
    f : ndarray, shape (n, m)
        Joint-force components, N (``mech.component_names``).
    drive : ndarray, shape (n, n_act)
        Driving forces of the smooth model, N.
    internal_force : ndarray, shape (n,)
        ‖f_int‖₂, N.
    T : float
        Duration, s.
    phase_durations : ndarray, shape (P,)
        Duration of every phase between consecutive poses, s.
    states : ndarray, shape (n, nx)
        Shooting states at the nodes: (q, q̇[, q̈]) or (s, ṡ[, s̈]).
    controls : ndarray, shape (n − 1, nu)
        The piecewise-constant control of every interval.
    control : Control
        Which derivative the control is.
    allocation : str
        ``free``, ``dc`` or ``mp``.
    objective : Objective
        What was minimised.
    objective_value : float
        Its value: weights · (T s, effort N²·s, energy J).
    effort : float
        ∫ Σ drive² dt, N²·s (trapezoid on the nodes).
    energy : float
        ∫ Σ |drive · v| dt, J (smooth absolute value, trapezoid).
    status : OcpStatus
        ``optimal`` or ``acceptable``.
    ipopt_status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    solve_time : float
        Wall time of the IPOPT solve, s.
    setup_time : float
        Wall time of building the problem, s.
    timing : dict of str to float
        ``total`` (= ``solve_time``) and CasADi's wall time per function, s:
        ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``.
        The rest of the total is IPOPT itself, mostly its linear solves.
    guess : str
        Source of the initial guess (``toppra``, ``polynomial``, ``user``, ...).
    path : SymbolicPath or None
        The fixed path.
    jerk_limits : ndarray, shape (n_joints,), or None
        Joint jerk limits, m/s³.
    recheck : OcpRecheck or None
        The dense re-check with the exact model (filled by :func:`solve_ocp`).
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    f: Array
    drive: Array
    internal_force: Array
    T: float
    phase_durations: Array
    states: Array
    controls: Array
    control: Control
    allocation: str
    objective: Objective
    objective_value: float
    effort: float
    energy: float
    status: OcpStatus
    ipopt_status: str
    iterations: int
    solve_time: float
    setup_time: float
    timing: dict[str, float]
    guess: str
    path: SymbolicPath | None = None
    jerk_limits: Array | None = None
    recheck: OcpRecheck | None = None

    @property
    def function_time(self) -> float:
        """Wall time of CasADi's function and derivative evaluations in the solve, s."""
        return float(sum(v for k, v in self.timing.items() if k.startswith("nlp_")))

    def dense(self, density: int = 10) -> dict[str, Array]:
        """Exact samples of the planned motion: ``density`` per interval, and the end.

        Parameters
        ----------
        density : int
            Samples per interval, >= 1.

        Returns
        -------
        dict of str to ndarray
            ``t`` (k,) s; ``q``, ``qd``, ``qdd``, ``qddd`` (k, 3); and for a
            fixed path ``s``, ``sd``, ``sdd`` (k,); otherwise ``s`` = t / T.
        """
        _positive_int(density, "density", 1)
        order = 3 if self.control is Control.JERK else 2
        nq = self.controls.shape[1]
        h = np.diff(self.t)
        tau = (h[:, None] * (np.arange(density) / density)[None, :]).ravel()
        k = np.repeat(np.arange(h.size), density)
        t = np.concatenate([self.t[k] + tau, self.t[-1:]])
        tau = np.concatenate([tau, h[-1:]])
        k = np.concatenate([k, [h.size - 1]])
        X, u = self.states[k], self.controls[k]
        blocks = [X[:, i * nq : (i + 1) * nq] for i in range(order)] + [u]
        # The Taylor polynomial of the chain of integrators, exact within an interval.
        derivatives = []
        for i in range(order + 1):
            value = np.zeros_like(u)
            factorial = 1.0
            for j in range(i, order + 1):
                value = value + blocks[j] * tau[:, None] ** (j - i) / factorial
                factorial *= j - i + 1
            derivatives.append(value)
        derivatives += [np.zeros_like(u)] * (4 - len(derivatives))
        if self.path is None:
            q, qd, qdd, qddd = derivatives
            return {
                "t": t,
                "s": t / t[-1],
                "sd": np.full(t.size, 1.0 / t[-1]),
                "sdd": np.zeros(t.size),
                "q": q,
                "qd": qd,
                "qdd": qdd,
                "qddd": qddd,
            }
        s, sd, sdd, sddd = (np.asarray(d[:, 0]) for d in derivatives)
        s = np.clip(s, 0.0, 1.0)
        p = self.path.jet(s)
        return {
            "t": t,
            "s": s,
            "sd": sd,
            "sdd": sdd,
            "q": p[0],
            "qd": p[1] * sd[:, None],
            "qdd": p[2] * (sd**2)[:, None] + p[1] * sdd[:, None],
            "qddd": p[3] * (sd**3)[:, None]
            + 3 * p[2] * (sd * sdd)[:, None]
            + p[1] * sddd[:, None],
        }

    def to_trajectory(self, density: int = 10) -> Trajectory:
        """The planned motion sampled exactly, ``density`` samples per interval and the end."""
        d = self.dense(density)
        return Trajectory.from_arrays(d["t"], d["q"], d["qd"], d["qdd"], "plan")


# --------------------------------------------------------------------------- re-check


def recheck(
    mech: Mechanism,
    limits: Limits,
    result: OcpResult,
    density: int = 10,
    allocation: str | None = None,
) -> OcpRecheck:
    """Evaluate the exact model densely on a planned motion and measure every limit.

    Parameters
    ----------
    mech : Mechanism
        The machine, with its exact friction models (the elastoplastic bristle
        states are integrated along the motion).
    limits : Limits
        The limits the plan must hold.
    result : OcpResult
        The plan.
    density : int
        Samples per interval, >= 10.
    allocation : str, optional
        Allocation of the re-check. Default: the plan's for ``dc`` and
        ``mp``; for ``free`` the first registered of :data:`FREE_RECHECK`
        (``polygon`` and ``qp`` get the drive and internal-force bounds).

    Returns
    -------
    OcpRecheck
    """
    from allocation import ALLOCATORS

    _positive_int(density, "plan.recheck_density", 10)
    if allocation is None:
        allocation = (
            next(m for m in FREE_RECHECK if m in ALLOCATORS)
            if result.allocation == "free"
            else result.allocation
        )
    options: dict[str, Any] = {}
    if allocation in ("polygon", "qp", "minmax"):
        options = {"drive_bounds": limits.drive, "internal_force": limits.internal_force}
    d = result.dense(density)
    traj = Trajectory.from_arrays(d["t"], d["q"], d["qd"], d["qdd"], "plan")
    evaluation = inverse_dynamics(mech, traj, allocation, options)
    retimed = Retimed(
        t=d["t"],
        s=d["s"],
        sd=d["sd"],
        sdd=d["sdd"],
        grid_index=np.arange(result.t.size, dtype=np.intp) * density,
    )
    jerk = None
    if result.jerk_limits is not None:
        model = CasadiModel(mech, friction=False)
        n = d["t"].size
        value = np.array(model.joint_jerk.map(n)(d["q"].T, d["qd"].T, d["qdd"].T, d["qddd"].T)).T
        finite = np.flatnonzero(np.isfinite(result.jerk_limits))
        bound = result.jerk_limits[finite]
        excess = np.abs(value[:, finite]) / bound - 1.0
        i, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
        jerk = LimitCheck(
            kind="jerk",
            name=mech.joint_names[finite[j]],
            excess=float(excess[i, j]),
            value=float(value[i, finite[j]]),
            bound=float(bound[j]),
            unit="m/s³",
            s=float(d["s"][i]),
            t=float(d["t"][i]),
        )
    return OcpRecheck(
        check=measure_limits(evaluation, limits, retimed),
        jerk=jerk,
        allocation=allocation,
        evaluation=evaluation,
    )


# --------------------------------------------------------------------------- entry point


def solve_ocp(
    mech: Mechanism,
    limits: Limits,
    problem: OcpProblem,
    options: OcpOptions | None = None,
    guess: InitialGuess | None = None,
) -> OcpResult:
    """Plan a motion by optimal control, then re-check it densely with the exact model.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Strokes, velocity, acceleration, drive and internal-force limits.
    problem : OcpProblem
        Rest-to-rest poses or a fixed path, objective, allocation, jerk limits.
    options : OcpOptions, optional
        Nodes, smoothing, IPOPT settings, warm start, re-check density.
    guess : InitialGuess, optional
        The initial motion; default per ``options.warm_start``.

    Returns
    -------
    OcpResult
        With ``recheck`` filled unless ``options.recheck_density`` is None.

    Raises
    ------
    ConfigError
        For a bad problem (a pose out of its stroke, an unknown objective, ...).
    InfeasibleError
        If IPOPT fails; the message names its status and the worst constraint.
    """
    options = options or OcpOptions()
    result = OcpSolver(mech, limits, problem, options).solve(guess)
    if options.recheck_density is None:
        return result
    report = recheck(mech, limits, result, options.recheck_density, options.recheck_allocation)
    return replace(result, recheck=report)
