"""Measure → move cycles on the shop floor, simulated: ``posture-align align --simulate N``.

Each cycle k starts from the part's true pose T_k (the first: the pose on the
machine fitted to the real measurement) and

1. **measures**: the tracker sees every point measured in ``MEASURED.csv``
   at m_k = P_k + R_k p_k + σ_k ε_k, ε_k ~ N(0, I₃) independent per point and
   cycle (seeded: the same seed gives the same run);
2. **fits** as ``align`` does (:func:`studies.alignment.align_points`: the
   free fit with outliers, the fit on the machine, the reachable pose); if
   the fitted deviation is within ``[align] tolerance`` the cycle stops the
   run without moving (unless every cycle is asked for);
3. **plans** the move from the fitted pose to the reachable pose with the
   case's ``[plan]`` (:func:`studies.alignment.motion_case`);
4. **moves**: the machine changes its actuated joints by the planned
   increments, from where the part truly is — the actual final pose is the
   pose whose actuated joint displacements are d(T_k) + d(planned end) −
   d(planned start) (the *ideal machine*: exactly the planned final pose when
   the measurement was exact). With MuJoCo tracking, the planned motion (held
   at its goal for ``[verify] settle`` s) is simulated as ``verify`` does and
   the platform's deviation from the plan at the end, less its deviation at
   the start (the sag the measurement already saw), is applied on top.

The actual final pose is T_{k+1}. What the machine cannot correct (the
reachable pose's deviation from the target) is the floor of convergence.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import ConfigError, InfeasibleError
from studies.align_tracking import TRACKING, compose, joint_move, resolve_tracking, simulate_motion
from studies.alignment import NO_MOTION, align_points, motion_case, pose_table, start_goal
from studies.wording import count
from verification.machine_fit import also_beyond, full_pose, independent
from verification.tracker import PointSet, match, point_jacobian, point_residuals

if TYPE_CHECKING:
    from studies.alignment import Alignment
    from studies.case import Case
    from verification.options import SimulationOptions

__all__ = ["CSV_COLUMNS", "DEFAULT_SEED", "SIMULATE_VERSION", "Cycle", "SimulateOptions",
           "Simulation", "simulate_alignment"]

Array = NDArray[np.float64]

#: Version of the layout of ``simulate.json``.
SIMULATE_VERSION = 1
#: The seed of the measurement noise when none is given.
DEFAULT_SEED = 14


@dataclass(frozen=True)
class SimulateOptions:
    """How ``--simulate`` runs.

    Attributes
    ----------
    cycles : int
        The largest number of measure → move cycles, ≥ 1.
    seed : int
        Seed of the measurement noise (≥ 0).
    noise : float or None
        σ of every coordinate of every point, m; None: the measurement's own
        (its ``sigma`` column, else ``[align] sigma``).
    tracking : {"auto", "mujoco", "ideal"}
        How the machine executes a motion.
    all_cycles : bool
        Run every cycle, also after a measurement within tolerance.
    plan : bool
        Plan each motion (False: the ideal machine moves straight to the
        reachable pose, nothing planned).
    """

    cycles: int
    seed: int = DEFAULT_SEED
    noise: float | None = None
    tracking: str = "auto"
    all_cycles: bool = False
    plan: bool = True

    def validate(self) -> None:
        """Refuse a bad option, naming it.

        Raises
        ------
        ConfigError
            For cycles < 1 or not an integer, a negative seed, a noise that is
            not a finite number > 0, an unknown tracking.
        """
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or self.cycles < 1:
            raise ConfigError(f"--simulate: {self.cycles!r}; expected a whole number of "
                              "measure-move cycles >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"--seed: {self.seed!r}; expected a whole number >= 0")
        if self.noise is not None and not (math.isfinite(self.noise) and self.noise > 0):
            raise ConfigError(f"--noise: {self.noise!r}; expected the tracker's standard "
                              "uncertainty per coordinate, a number > 0 (m)")
        if self.tracking not in TRACKING:
            raise ConfigError(f"--tracking: {self.tracking!r}; expected one of "
                              f"{', '.join(TRACKING)}")


@dataclass(frozen=True, eq=False)
class Cycle:
    """One measure → move cycle.

    Attributes
    ----------
    index : int
        1, 2, …
    true_q6, measured_q6, after_q6 : numpy.ndarray, shape (6,)
        The true pose before, the pose on the machine fitted to this cycle's
        measurement, and the true pose after the move (= before when not
        moved), m and rad.
    true_before, measured_before, measured_points, predicted_after, true_after : numpy.ndarray
        Per reported point, shape (N,), m (NaN: no target or not measured):
        the true deviation from the target before; at the fitted pose (the
        ``before`` of ``align``); ‖m_k − m*_k‖ from the measured coordinates;
        predicted after the move (at the reachable pose); the true deviation
        after the move.
    fit_rms : float
        RMS of the free fit's residuals, m.
    outliers : tuple of str
        Points the fit dropped.
    fit_chi2 : float
        (q_true − q_fit)ᵀ C_q⁻¹ (q_true − q_fit) in the machine's independent
        coordinates, C_q the fit's covariance: ~ χ² with ``dimension`` degrees
        of freedom when the covariance describes the error.
    moved : bool
        Whether the machine moved in this cycle.
    tracking : str
        ``mujoco``, ``ideal`` or ``none`` (not moved).
    action : str
        What the cycle did, in words.
    motion : dict or None
        ``planner``, ``duration`` (s), ``status`` of the plan.
    tracking_error : dict or None
        MuJoCo only: ``points_max`` (m) — the largest distance by which the
        simulated machine put a point away from where the ideal machine
        would; ``position_max`` (m) and ``angle_max`` (rad) — the largest
        deviation from the plan during the move; ``accuracy`` (``verify``'s
        0.5 mm / 0.5° verdict).
    seconds : float
        Wall time of the cycle, s.
    """

    index: int
    true_q6: Array
    measured_q6: Array
    after_q6: Array
    true_before: Array
    measured_before: Array
    measured_points: Array
    predicted_after: Array
    true_after: Array
    fit_rms: float
    outliers: tuple[str, ...]
    fit_chi2: float
    moved: bool
    tracking: str
    action: str
    motion: dict[str, Any] | None = None
    tracking_error: dict[str, Any] | None = None
    seconds: float = 0.0

    def as_row(self, tolerance: float) -> dict[str, Any]:
        """The row of ``simulate.csv`` (m; flags 1/0)."""
        err = self.tracking_error
        return {
            "cycle": self.index,
            "moved": int(self.moved),
            "true_max_before": _max(self.true_before),
            "true_rms_before": _rms(self.true_before),
            "measured_max_before": _max(self.measured_before),
            "measured_rms_before": _rms(self.measured_before),
            "measured_points_max": _max(self.measured_points),
            "fit_rms": self.fit_rms,
            "outliers": len(self.outliers),
            "fit_chi2": self.fit_chi2,
            "predicted_max_after": _max(self.predicted_after),
            "true_max_after": _max(self.true_after),
            "true_rms_after": _rms(self.true_after),
            "within_tolerance_measured": int(_max(self.measured_before) <= tolerance),
            "within_tolerance_after": int(_max(self.true_after) <= tolerance),
            "motion_duration": math.nan if self.motion is None else self.motion["duration"],
            "tracking_error": math.nan if err is None else err["points_max"],
            "tracking": self.tracking,
            "action": self.action,
        }


#: Columns of ``simulate.csv`` in order.
CSV_COLUMNS = ("cycle", "moved", "true_max_before", "true_rms_before", "measured_max_before",
               "measured_rms_before", "measured_points_max", "fit_rms", "outliers", "fit_chi2",
               "predicted_max_after", "true_max_after", "true_rms_after",
               "within_tolerance_measured", "within_tolerance_after", "motion_duration",
               "tracking_error", "tracking", "action")


def _max(v: Array) -> float:
    return float(np.nanmax(v)) if np.any(np.isfinite(v)) else math.nan


def _rms(v: Array) -> float:
    return float(np.sqrt(np.nanmean(v**2))) if np.any(np.isfinite(v)) else math.nan


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class Simulation:
    """The run of ``--simulate``: its settings, every cycle and how it ended.

    Attributes
    ----------
    names : tuple of str
        The reported points (as ``align``).
    tolerance : float
        m.
    cycles : tuple of Cycle
        In order.
    floor : numpy.ndarray, shape (N,)
        The reachable pose's deviation from the target per point, m: what
        the machine cannot correct (NaN: no target).
    measured_names : tuple of str
        The points the simulated tracker measures.
    noise : numpy.ndarray, shape (K,)
        Their σ, m.
    noise_source : str
        Where σ came from.
    noise_level : float
        The expected RMS over the points of the deviation a move leaves from
        the measurement noise alone, sqrt(mean_k tr(J_k C J_kᵀ)), from the
        first cycle's fit covariance C at the reachable pose, m.
    options : SimulateOptions
        As asked.
    tracking : str
        ``mujoco`` or ``ideal``: the tracking used.
    tracking_reason : str
        Why that one.
    stop : str
        Why the run ended.
    converged : bool
        True when a measurement within tolerance ended the run.
    initial_q6, reachable_q6 : numpy.ndarray, shape (6,)
        The start (the fit of the real measurement on the machine) and the
        reachable pose, m and rad.
    """

    names: tuple[str, ...]
    tolerance: float
    cycles: tuple[Cycle, ...]
    floor: Array
    measured_names: tuple[str, ...]
    noise: Array
    noise_source: str
    noise_level: float
    options: SimulateOptions
    tracking: str
    tracking_reason: str
    stop: str
    converged: bool
    initial_q6: Array
    reachable_q6: Array

    @property
    def final(self) -> Array:
        """The true deviation per point after the last cycle, shape (N,), m."""
        return self.cycles[-1].true_after

    @property
    def within_tolerance(self) -> bool:
        """Whether every point truly is within the tolerance after the last cycle."""
        return _max(self.final) <= self.tolerance

    @property
    def moves(self) -> int:
        """How many cycles moved the machine."""
        return sum(c.moved for c in self.cycles)

    def message(self) -> str:
        """The outcome in words: where it ended and why it is or is not within tolerance."""
        tol, last = 1e3 * self.tolerance, 1e3 * _max(self.final)
        head = (f"after {count(len(self.cycles), 'cycle')} and {count(self.moves, 'move')} "
                f"the largest true "
                f"deviation is {last:.4g} mm (tolerance {tol:.4g} mm)")
        if self.within_tolerance:
            return f"{head}: within tolerance"
        floor = 1e3 * _max(self.floor)
        if floor > tol:
            return (f"{head}: beyond it; the machine cannot correct {floor:.4g} mm (the "
                    "reachable pose is not the target: see align.json)")
        if self.noise_level > self.tolerance:
            return (f"{head}: beyond it; the deviation a move leaves from the measurement noise "
                    f"alone, {1e3 * self.noise_level:.4g} mm RMS, is above the tolerance (a "
                    "more accurate tracker, or more points)")
        if self.converged:
            return (f"{head}: beyond it although the measurement was within it (noise "
                    f"{1e3 * float(np.max(self.noise)):.3g} mm per coordinate)")
        return f"{head}: beyond it; {self.stop}"

    def as_dict(self) -> dict[str, Any]:
        """``simulate.json`` without the version, config and files (the command adds them)."""
        opt = self.options
        cycles = []
        for c in self.cycles:
            row = c.as_row(self.tolerance)
            entry = {k: (_num(v) if isinstance(v, float) else v) for k, v in row.items()}
            entry.update({
                "true_pose_before": pose_table(c.true_q6),
                "measured_pose": pose_table(c.measured_q6),
                "true_pose_after": pose_table(c.after_q6),
                "outlier_points": list(c.outliers),
                "points": [{"point": n, "true_before": _num(c.true_before[i]),
                            "measured_before": _num(c.measured_before[i]),
                            "true_after": _num(c.true_after[i])}
                           for i, n in enumerate(self.names)],
                "motion": c.motion,
                "tracking_errors": c.tracking_error,
                "seconds": c.seconds,
            })
            cycles.append(entry)
        return {
            "settings": {
                "cycles": opt.cycles, "seed": opt.seed, "all_cycles": opt.all_cycles,
                "planned": opt.plan, "tracking_asked": opt.tracking,
                "noise": {n: float(s) for n, s in zip(self.measured_names, self.noise,
                                                      strict=True)},
                "noise_source": self.noise_source,
            },
            "tracking": self.tracking,
            "tracking_reason": self.tracking_reason,
            "tolerance": self.tolerance,
            "initial_pose": pose_table(self.initial_q6),
            "reachable_pose": pose_table(self.reachable_q6),
            "floor": {"max": _num(_max(self.floor)), "rms": _num(_rms(self.floor)),
                      "points": {n: _num(v) for n, v in zip(self.names, self.floor,
                                                             strict=True)}},
            "noise_level": _num(self.noise_level),
            "columns": list(CSV_COLUMNS),
            "cycles": cycles,
            "cycles_run": len(self.cycles),
            "moves": self.moves,
            "converged": self.converged,
            "stop": self.stop,
            "final_max": _num(_max(self.final)),
            "final_rms": _num(_rms(self.final)),
            "within_tolerance": self.within_tolerance,
            "message": self.message(),
        }

    def csv_text(self) -> str:
        """``simulate.csv``: a header and one row per cycle (m, s; flags 1/0; full precision)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for c in self.cycles:
            row = c.as_row(self.tolerance)
            writer.writerow([repr(v) if isinstance(v, float) else v
                             for v in (row[k] for k in CSV_COLUMNS)])
        return buf.getvalue()


# --------------------------------------------------------------------------- the cycles


def _points(q6: Array, p: Array) -> Array:
    return point_residuals(q6, p, np.zeros_like(p)).reshape(-1, 3)


def _noise(options: SimulateOptions, measured: PointSet, i_meas: NDArray[np.intp],
           default: float) -> tuple[Array, str]:
    if options.noise is not None:
        return np.full(i_meas.size, options.noise), f"--noise {options.noise:g} m"
    if measured.sigma is not None:
        return np.asarray(measured.sigma[i_meas], dtype=float), "the sigma column of MEASURED"
    return np.full(i_meas.size, default), f"[align] sigma = {default:g} m"


def _noise_level(a: Alignment) -> float:
    """sqrt(mean_k tr(J_k C J_kᵀ)) at the reachable pose over the points with a target, m."""
    has = np.isfinite(a.target[:, 0])
    C = a.machine.covariance
    if not np.all(np.isfinite(C)):
        return math.nan
    J = point_jacobian(a.reach.q6, a.nominal[has]).reshape(-1, 3, 6)
    var = np.einsum("kij,jl,kil->k", J, C, J)
    return float(np.sqrt(np.mean(var)))


def simulate_alignment(case: Case, alignment: Alignment, nominal: PointSet, measured: PointSet,
                       target: PointSet | None, options: SimulateOptions,
                       progress: Callable[[Cycle, int], None] | None = None) -> Simulation:
    """Run up to ``options.cycles`` measure → move cycles from the fitted pose of the part.

    Parameters
    ----------
    case : Case
        The case (machine, limits, ``[align]``, ``[plan]``, ``[verify]``).
    alignment : Alignment
        ``align`` of the real measurement: its pose on the machine is the
        first true pose.
    nominal, measured, target : PointSet
        The case's point files and the real measurement (its points and σ);
        ``target`` None for ``target_pose``.
    options : SimulateOptions
        Cycles, seed, noise, tracking.
    progress : callable, optional
        Called with each finished cycle and the number asked.

    Returns
    -------
    Simulation

    Raises
    ------
    ConfigError
        For bad options, or MuJoCo asked where it cannot run.
    SolverError
        If the MuJoCo simulation goes unstable.
    """
    options.validate()
    mech, cfg = case.mechanism, case.config.align
    tracking, reason, sim_options = resolve_tracking(case, options.tracking, options.plan)
    names_m, i_nom, i_meas, _, _ = match(nominal, measured)
    p = nominal.xyz[i_nom]
    sigma, source = _noise(options, measured, i_meas, cfg.sigma)
    meas_at = np.array([alignment.names.index(n) for n in names_m], dtype=np.intp)
    tol = alignment.tolerance

    def deviation(q6: Array) -> Array:
        return np.asarray(np.linalg.norm(_points(q6, alignment.nominal) - alignment.target,
                                         axis=1))

    rng = np.random.default_rng(options.seed)
    q_true = np.array(alignment.machine.q6, dtype=float)
    cycles: list[Cycle] = []
    stop, converged, level = "", False, math.nan
    files = ("the simulated measurement", "nominal", "target")
    for k in range(1, options.cycles + 1):
        start_time = time.perf_counter()
        m = _points(q_true, p) + sigma[:, None] * rng.standard_normal((p.shape[0], 3))
        a = align_points(mech, case.limits, cfg, nominal,
                         PointSet(names=names_m, xyz=m, sigma=sigma), target, files=files)
        if k == 1:
            level = _noise_level(a)
        raw = np.full(len(alignment.names), np.nan)
        raw[meas_at] = np.linalg.norm(m - alignment.target[meas_at], axis=1)
        dq = independent(mech, q_true) - a.machine.q
        try:
            chi2 = float(dq @ np.linalg.solve(a.machine.covariance_q, dq))
        except np.linalg.LinAlgError:
            chi2 = math.nan
        before = deviation(q_true)
        common = {"index": k, "true_q6": q_true, "measured_q6": a.machine.q6,
                  "true_before": before, "measured_before": a.deviation_before,
                  "measured_points": raw, "predicted_after": a.deviation_after,
                  "fit_rms": a.free.rms, "outliers": tuple(d.name for d in a.free.dropped),
                  "fit_chi2": chi2}

        worst = float(np.nanmax(a.deviation_before))
        cycle: Cycle | None = None
        if worst <= tol and not options.all_cycles:
            cycle = _unmoved(common, start_time, "within tolerance: not moved")
            stop = (f"cycle {k}: the measured deviation {1e3 * worst:.4g} mm is within the "
                    f"tolerance {1e3 * tol:.4g} mm; stopped after {count(k - 1, 'move')}")
            converged = True
        beyond = a.start_beyond if cycle is None else ()  # within the noise: from the stop
        if beyond:
            x = max(beyond, key=lambda b: b.excess)
            cycle = _unmoved(common, start_time, "not moved: the measured pose is beyond a stroke")
            stop = (f"cycle {k}: the measured pose puts joint {x.joint} {1e3 * x.excess:.3g} mm "
                    f"beyond its stroke{also_beyond(beyond, x)}; no motion from there")
        start, goal = start_goal(a, mech)
        if cycle is None and np.max(np.abs(goal - start)) < NO_MOTION:
            cycle = _unmoved(common, start_time,
                             "not moved: the measured pose is the reachable pose")
            stop = f"cycle {k}: the measured pose is the reachable pose; nothing left to move"
        if cycle is None:
            cycle, stop = _move(case, a, q_true, tracking, sim_options, options.plan, common,
                                start_time, k)
        cycles.append(cycle)
        if progress is not None:
            progress(cycle, options.cycles)
        q_true = cycle.after_q6
        if stop:
            break
    if not stop:
        every = count(options.cycles, "cycle")
        stop = (f"ran all {every}" if options.all_cycles else
                f"ran all {every} without a measurement within tolerance")
    return Simulation(
        names=alignment.names, tolerance=tol, cycles=tuple(cycles),
        floor=deviation(alignment.reach.q6),
        measured_names=names_m, noise=sigma, noise_source=source, noise_level=level,
        options=options, tracking=tracking, tracking_reason=reason, stop=stop,
        converged=converged, initial_q6=np.array(alignment.machine.q6),
        reachable_q6=np.array(alignment.reach.q6))


def _unmoved(common: dict[str, Any], start_time: float, action: str,
             motion: dict[str, Any] | None = None) -> Cycle:
    """A cycle that did not move: the true pose and deviation after are those before."""
    return Cycle(after_q6=common["true_q6"], true_after=common["true_before"], moved=False,
                 tracking="none", action=action, motion=motion,
                 seconds=time.perf_counter() - start_time, **common)


def _move(case: Case, a: Alignment, q_true: Array, tracking: str,
          sim_options: SimulationOptions | None, plan: bool, common: dict[str, Any],
          start_time: float, k: int) -> tuple[Cycle, str]:
    """Plan (or not) and execute one move: the cycle and, if the run must stop, why."""
    from studies.planning import plan_case

    mech = case.mechanism
    motion = None
    error_info = None

    def stay(action: str, why: str) -> tuple[Cycle, str]:
        return _unmoved(common, start_time, action, motion), f"cycle {k}: {why}"

    simulated = None
    if not plan:
        start6, end6 = a.start_q6, a.reach.q6
        used = "ideal"
    else:
        mcase = motion_case(case, a)
        try:
            _, result = plan_case(mcase)
        except InfeasibleError as exc:
            return stay("not moved: no motion meets the limits", f"no motion meets the limits "
                        f"({exc})")
        ok = result.ok(case.config.plan.violation_tol)
        motion = {"planner": result.planner, "duration": float(result.duration),
                  "status": "ok" if ok else "beyond a limit"}
        if not ok:
            w = result.check.worst
            return stay("not moved: the plan breaks a limit",
                        f"the plan's re-check finds {w.kind} {w.name} beyond its bound by "
                        f"{100 * w.excess:.3g} %")
        traj = result.trajectory
        start6 = full_pose(mech, traj.q[0], a.start_q6)
        end6 = full_pose(mech, traj.q[-1], a.reach.q6)
        used = tracking
        if tracking == "mujoco" and sim_options is not None:
            simulated = (mcase, result, sim_options)
    after = joint_move(mech, q_true, start6, end6)
    if simulated is not None:
        has = np.isfinite(a.target[:, 0])
        error, error_info = simulate_motion(*simulated, _points(end6, a.nominal[has]))
        after = compose(error, after)
    dev = np.linalg.norm(_points(after, a.nominal) - a.target, axis=1)
    cyc = Cycle(after_q6=after, true_after=dev, moved=True, tracking=used,
                action=f"moved ({used})", motion=motion, tracking_error=error_info,
                seconds=time.perf_counter() - start_time, **common)
    return cyc, ""
