"""``toppra`` — time-optimal path parameterisation by reachability analysis (TOPP-RA).

The planner hands toppra (seidel solver wrapper) custom constraints built from
the project's own model, batched over the grid (:mod:`planner.stage`):

- the joint velocity limits as a bound on ṡ² (:func:`planner.constraints.velocity_bound`);
- canonical linear constraints holding every other row A u + B x ≤ C (joint
  accelerations, the drives and internal force of a fixed allocation, or the
  exactly projected rows of the free allocation) in toppra's *interpolation*
  discretisation: each segment's (s̈_i, ṡ²_i) must satisfy the rows at both
  of its ends, with ṡ²_{i+1} = ṡ²_i + 2 Δs_i s̈_i. The rows go to toppra with
  F = I in chunks of :data:`ROWS_PER_CONSTRAINT`, which lets its seidel
  wrapper build its LPs with a few small matrix products instead of a Python
  loop per grid point. (toppra's ``SecondOrderConstraint`` with a per-point
  inverse-dynamics callback gives the same rows some 200 times slower; see
  ``benchmarks/plan_toppra.py``.)

Friction is not of the form a s̈ + b ṡ² + c. It is handled by iteration, not
bounded: plan the rigid model, evaluate the full model (friction of every
axis, stateful elastoplastic friction integrated along the retimed time) on
the result, fold the difference into c(s) at every grid point, plan again,
until the duration changes by less than ``friction_rtol`` (0.1 %), or until a
plan provably repeats on its own folded rows, which needs no further plan
(:mod:`planner.settled`: the fold moved only rows the plan leaves slack). Then a
dense re-check on the full model measures every limit; an excess above
``violation_tol`` (0.5 %) — toppra's overshoot between grid points — backs the
exceeded limits off at the grid points next to it
(:func:`planner.recheck.backed_off`) and plans again, at most ``backoff``
times; if it persists the plan is an :class:`~posture_align.errors.InfeasibleError`.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.friction import FrictionModel
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import inverse_dynamics
from planner.coefficients import LINEAR_ALLOCATIONS, path_coefficients
from planner.constraints import GridLimits, Rows
from planner.path import Path, check_path_strokes, check_pose_strokes, pose_names
from planner.problem import PhasePlane, PlanProblem, PlanResult, PlanStatus, ToppraDetails
from planner.recheck import backed_off, recheck, recheck_allocation
from planner.retime import retime, segment_accelerations
from planner.settled import fold_keeps_plan
from planner.stage import Stage, binding_stretches, build_rows, friction_fold
from planner.toppra_lib import AbstractGeometricPath, DiscretizationType, LinearConstraint, toppra
from posture_align.errors import ConfigError, InfeasibleError

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: Stroke samples per grid point (at least 2001 in all).
STROKE_DENSITY = 20


class _UnitPath(AbstractGeometricPath):
    """The project's path as toppra's geometric path on [0, S] (toppra reads its interval).

    toppra only checks the interval against the grid; the rows are computed
    here, so the path is never evaluated in toppra's parameter.
    """

    def __init__(self, path: Path, length: float = 1.0) -> None:
        self._path = path
        self._length = length

    def __call__(self, s: Any, order: int = 0) -> Array:
        p = self._path.evaluate(np.atleast_1d(np.asarray(s, dtype=float)))
        out = (p.q, p.dq, p.ddq)[order]
        return out if np.ndim(s) else out[0]

    @property
    def dof(self) -> int:
        return self._path.dimension

    @property
    def path_interval(self) -> Array:
        return np.array([0.0, self._length])

    @property
    def duration(self) -> float:
        return self._length

    def get_duration(self) -> float:
        return self._length


#: Rows per toppra constraint: seidel multiplies each constraint's rows by its
#: F (here an identity), so k rows in one constraint cost n k², in chunks n k c.
ROWS_PER_CONSTRAINT = 8


#: toppra's seidel solver clips ṡ² and s̈ at 1e4 (``toppra.constants.MAXX``,
#: ``MAXU``); a speed bound above that (a path of micrometres, an alignment's
#: last correction) leaves the last controllable set empty. Such a path is
#: solved in σ = S s with S chosen so that the largest ṡ_σ² bound is this.
SCALED_XMAX = 1e3


def parameter_scale(xmax: Array) -> float:
    """S of σ = S s so that S² max(xmax) ≤ :data:`SCALED_XMAX` (1 when it already holds).

    The time-optimal problem is the same in σ: ṡ_σ = S ṡ, s̈_σ = S s̈, and a
    row A s̈ + B ṡ² ≤ C is (A / S) s̈_σ + (B / S²) ṡ_σ² ≤ C.
    """
    top = float(np.max(xmax, initial=0.0))
    return 1.0 if top <= SCALED_XMAX else float(np.sqrt(SCALED_XMAX / top))


class _RowConstraint(LinearConstraint):
    """Rows A u + B x ≤ C as toppra's canonical linear constraint (F = I, g = 0)."""

    def __init__(self, A: Array, B: Array, C: Array, s: Array, dof: int) -> None:
        super().__init__()
        self.set_discretization_type(DiscretizationType.Interpolation)
        self.identical = True
        self.dof = dof
        delta = np.diff(s)[:, None]
        A2 = np.concatenate([A, np.concatenate([A[1:] + 2 * delta * B[1:], A[-1:]])], axis=1)
        B2 = np.concatenate([B, np.concatenate([B[1:], B[-1:]])], axis=1)
        C2 = np.concatenate([C, np.concatenate([C[1:], C[-1:]])], axis=1)
        k = A2.shape[1]
        self._params = (A2, B2, -C2, np.eye(k), np.zeros(k), None, None)
        self._format_string = f"    {k} rows\n"

    def compute_constraint_params(self, path: Any, gridpoints: Any, *args: Any, **kw: Any) -> Any:
        return self._params


def row_constraints(rows: Rows, s: Array, dof: int, scale: float = 1.0) -> list[_RowConstraint]:
    """Toppra constraints holding ``rows``, :data:`ROWS_PER_CONSTRAINT` rows each.

    ``dof`` is the path's number of coordinates (toppra's degrees of freedom);
    with ``scale`` S the rows are in σ = S s (:func:`parameter_scale`) on the
    grid S s.
    """
    A, B = (rows.A, rows.B) if scale == 1.0 else (rows.A / scale, rows.B / scale**2)
    out = []
    for k in range(0, rows.count, ROWS_PER_CONSTRAINT):
        cut = slice(k, k + ROWS_PER_CONSTRAINT)
        out.append(_RowConstraint(A[:, cut], B[:, cut], rows.C[:, cut], scale * s, dof))
    return out


class _SpeedBound(LinearConstraint):
    """0 ≤ ṡ² ≤ xmax at the grid points."""

    def __init__(self, xmax: Array, dof: int) -> None:
        super().__init__()
        self.dof = dof
        self._xbound = np.stack([np.zeros_like(xmax), xmax], axis=1)
        self._format_string = "    path speed bound\n"

    def compute_constraint_params(self, path: Any, gridpoints: Any, *args: Any, **kw: Any) -> Any:
        return None, None, None, None, None, None, self._xbound


def has_friction(mech: Mechanism) -> bool:
    """Whether any axis of ``mech`` has friction."""
    return any(
        a.friction.model is not FrictionModel.NONE for p in mech.positioners for a in p.axes
    )


# --------------------------------------------------------------------------- toppra


def _diagnose(
    stage: Stage, s: Array, sd_start: float, sd_end: float, code: Any, scale: float = 1.0
) -> str:
    X = stage.instance.compute_feasible_sets() / scale**2
    K = stage.K
    if sd_end**2 > X[-1, 1] * (1 + 1e-9) + 1e-12:
        return (
            f"plan.end_velocity = {sd_end:g} 1/s exceeds the largest feasible path speed at "
            f"s = 1, {np.sqrt(X[-1, 1]):.6g} 1/s"
        )
    if K is not None and K.size and not np.isnan(K[0]).any() and sd_start**2 > K[0, 1]:
        return (
            f"plan.start_velocity = {sd_start:g} 1/s is too fast: from s = 0 the end state is "
            f"reachable only for ṡ ≤ {np.sqrt(K[0, 1]):.6g} 1/s"
        )
    if K is not None and np.isnan(K).any():
        i = int(np.flatnonzero(np.isnan(K).any(axis=1))[-1])
        return (
            f"toppra: the path cannot be traversed; no admissible path acceleration leads on "
            f"from s = {s[i]:.6g} ({code})"
        )
    return f"toppra failed: {code}"


def _instance(stage: Stage, path: Path, s: Array) -> tuple[Any, float]:
    """A toppra instance holding a stage's rows (set as ``stage.instance``), and its S."""
    dof, S = path.dimension, parameter_scale(stage.xmax)
    constraints = [
        _SpeedBound(S**2 * stage.xmax, dof),
        *row_constraints(stage.rows, s, dof, scale=S),
    ]
    grid = s
    if S != 1.0:
        grid = S * s
        grid[-1] = S  # toppra compares the grid's ends with the interval exactly
    stage.instance = toppra.algorithm.TOPPRA(
        constraints, _UnitPath(path, S), gridpoints=grid, solver_wrapper="seidel"
    )
    return stage.instance, S


def solve(stage: Stage, path: Path, s: Array, sd_start: float, sd_end: float) -> Stage:
    """Run toppra on a stage's rows; fills ``stage.x`` (ṡ² at the grid) and ``stage.K``.

    Raises
    ------
    InfeasibleError
        With toppra's reason translated (start or end speed, or the s from
        which the path cannot be traversed).
    """
    instance, S = _instance(stage, path, s)
    sdd, sd, _, K = instance.compute_parameterization(S * sd_start, S * sd_end, return_data=True)
    stage.K = K / S**2 if S != 1.0 and K is not None else K
    code = instance.problem_data.return_code
    stage.return_code = code
    if code != toppra.algorithm.ParameterizationReturnCode.Ok or sd is None:
        raise InfeasibleError(_diagnose(stage, s, sd_start, sd_end, code, S))
    stage.x = (np.asarray(sd, dtype=float) / S) ** 2
    return stage


def settle_without_plan(planned: Stage, folded: Stage, path: Path, s: Array) -> bool:
    """Whether ``planned``'s ṡ² is provably the plan of ``folded``'s rows; if so, hand it on.

    The proof is :func:`planner.settled.fold_keeps_plan`. On success ``folded``
    takes the plan (``x``, its return code and a toppra instance of its own
    rows, whose controllable sets ``K`` are left to be computed when read:
    :class:`planner.problem.PhasePlane`), as if toppra had solved it.
    """
    if not fold_keeps_plan(planned, folded, s, planned.x):
        return False
    _instance(folded, path, s)  # for the phase plane, computed when read
    folded.x, folded.K, folded.return_code = planned.x.copy(), None, planned.return_code
    return True


# --------------------------------------------------------------------------- the planner


def _remedy(free: bool, method: str, kind: str) -> str:
    """What to change when the back-offs do not bring the re-check within the limits."""
    if free and method in LINEAR_ALLOCATIONS and kind in ("drive", "internal_force"):
        # the motion needs the redundancy chosen per instant; a finer grid plans the same one
        return (
            f"the free plan's motion needs the redundancy chosen at every instant, which the "
            f"re-check's fixed allocation {method} does not do: plan with plan.allocation = "
            f"{method!r} for a motion {method} carries, or re-check with a limit-aware one "
            "(plan.recheck_allocation = 'qp' or 'minmax')"
        )
    return "refine plan.grid"


def plan(problem: PlanProblem) -> PlanResult:
    """Plan the time-optimal motion along a path and re-check it on the full model.

    Parameters
    ----------
    problem : PlanProblem
        The path, the machine, its limits and the settings.

    Returns
    -------
    PlanResult
        Every limit re-checked on the full model to within ``violation_tol``.

    Raises
    ------
    ConfigError
        If the path leaves a stroke (naming the joint and s) or does not move.
    InfeasibleError
        If no motion satisfies the limits (naming what fails and where), or a
        limit is still exceeded after ``backoff`` re-plans.
    """
    start = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str, since: float) -> float:
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - since
        return now

    mech, lim = problem.mechanism, problem.limits
    path = problem.geometric_path()
    if problem.jerk is not None:
        log.warning("toppra plans without jerk limits: plan.jerk is for method 'ocp', not used")
    if problem.objective != "time":
        log.info("toppra minimises the time: plan.objective = %r is not used", problem.objective)
    free = problem.allocation == "free"
    s = np.linspace(0.0, 1.0, problem.grid)
    if problem.path is None:  # the poses first: a goal out of stroke is named as the goal
        check_pose_strokes(mech, lim, problem.poses, pose_names(len(problem.via)))
    check_path_strokes(mech, lim, path, STROKE_DENSITY * problem.grid)
    points = path.evaluate(s)
    coef = path_coefficients(mech, points, "mp" if free else problem.allocation, problem.options)
    if not np.any(np.abs(coef.J) > 1e-12):
        raise ConfigError("path: no joint moves along it (q'(s) = 0); expected a path that moves")
    method, options = recheck_allocation(
        problem.allocation,
        lim,
        problem.recheck_allocation,
        problem.recheck_options,
        problem.options,
        mech.redundancy,
    )
    now = lap("coefficients", start)
    friction = has_friction(mech)
    fold: Array | None = None
    lam_fold: Array | None = None
    planning = GridLimits.of(lim, s.size)
    durations: list[float] = []
    plans = backoffs = 0
    settled = not friction
    certified = False
    pending: Stage | None = None  # the next plan's rows, when already built
    while True:
        if pending is None:
            stage = build_rows(coef, planning, free, problem.polygon_sides, fold, lam_fold)
            now = lap("constraints", now)
        else:
            stage, pending = pending, None
        solve(stage, path, s, problem.start_velocity, problem.end_velocity)
        now = lap("toppra", now)
        retimed = retime(s, stage.x, problem.recheck_density)
        traj = retimed.trajectory(path)
        result = inverse_dynamics(
            mech, traj, method, options, tol=problem.friction_tol, max_iter=problem.max_iter
        )
        now = lap("evaluation", now)
        durations.append(retimed.duration)
        plans += 1
        if friction and not settled:
            settled = len(durations) >= 2 and abs(durations[-1] - durations[-2]) <= (
                problem.friction_rtol * durations[-1]
            )
            if not settled and plans < problem.friction_iterations:
                fold, lam_fold = friction_fold(coef, result, retimed, free)
                log.info("friction iteration %d: duration %.6g s", plans, durations[-1])
                folded = build_rows(coef, planning, free, problem.polygon_sides, fold, lam_fold)
                now = lap("constraints", now)
                certified = settle_without_plan(stage, folded, path, s)
                now = lap("certificate", now)
                if not certified:
                    pending = folded
                    continue
                # toppra on the folded rows would return this plan again: it is
                # re-checked as theirs (a back-off after it plans anew)
                log.info("friction iteration settled: the fold moves only slack rows")
                stage, settled = folded, True
        check = recheck(result, lim, retimed)
        now = lap("recheck", now)
        if check.ok(problem.violation_tol):
            break
        worst = check.worst
        if backoffs >= problem.backoff:
            raise InfeasibleError(
                f"after {backoffs} back-offs the re-checked motion still exceeds "
                f"{worst.kind} {worst.name}: {worst.value:.6g} {worst.unit} against "
                f"{worst.bound:.6g} {worst.unit} ({worst.beyond:.3g} {worst.unit} beyond it) at "
                f"s = {worst.s:.6g}, t = {worst.t:.6g} s; {_remedy(free, method, worst.kind)}"
            )
        log.info(
            "re-check: %s %s exceeded by %.3g %%; backing off",
            worst.kind,
            worst.name,
            100 * worst.excess,
        )
        planning = backed_off(planning, check, retimed, lim)
        backoffs += 1
        if friction:
            fold, lam_fold = friction_fold(coef, result, retimed, free)
    if friction and not settled:
        log.warning(
            "friction iteration did not settle to %.3g %% in %d plans (durations %s)",
            100 * problem.friction_rtol,
            plans,
            durations,
        )
    phase = PhasePlane(stage.instance, parameter_scale(stage.xmax), problem.end_velocity, stage.K)
    binding = binding_stretches(stage, s, stage.x, mech.joint_names)
    timings["total"] = time.perf_counter() - start
    return PlanResult(
        planner="toppra",
        allocation=problem.allocation,
        recheck_allocation=method,
        duration=float(retimed.t[retimed.grid_index][-1]),
        s=s,
        sd=np.sqrt(stage.x),
        sdd=segment_accelerations(s, stage.x),
        t_grid=retimed.t[retimed.grid_index],
        retimed=retimed,
        trajectory=traj,
        evaluation=result,
        check=check,
        status=PlanStatus.OPTIMAL,
        solver_status=str(stage.return_code),
        iterations=None,
        seconds=timings["total"],
        timings=timings,
        toppra=ToppraDetails(
            phase=phase,
            binding=binding,
            friction_iterations=plans - backoffs,
            friction_converged=settled,
            friction_certified=certified,
            backoffs=backoffs,
            durations=tuple(durations),
            planning_limits=planning,
            free_hull_gap=stage.hull_gap,
        ),
    )


__all__ = ["has_friction", "plan", "solve"]
