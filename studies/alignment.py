"""From laser-tracker points to the pose to move to (MODEL.md §9), for ``posture-align align``.

:func:`align_case` reads a case's ``[align]`` files and the measured points,
and :func:`align_points` computes, in order: the free six-coordinate fit with
outliers (:mod:`verification.tracker`), the fit on the machine and its
distance from the free fit, the target pose (a best fit of nominal → target
points, or given), the reachable pose within the strokes and what remains
(:mod:`verification.machine_fit`). :meth:`Alignment.as_dict` is ``align.json``.

Deviations: ``deviation_before`` of point k is ‖P_m + R_m p_k − m*_k‖ at the
measured pose on the machine, ``deviation_after`` ‖P_r + R_r p_k − m*_k‖ at the
reachable pose (predicted), m; ``measured_deviation`` ‖m_k − m*_k‖ from the
measured coordinates themselves.
"""

from __future__ import annotations

import csv
import enum
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dynamics.pose import FULL_COORDINATES
from posture_align.errors import ConfigError, InfeasibleError
from studies.align_checks import check_scale, listed
from studies.wording import count
from verification.machine_fit import (
    MachineFit,
    Reach,
    StrokeExcess,
    also_beyond,
    fit_on_machine,
    full_pose,
    independent,
    joint_displacements,
    joint_jacobian,
    nearest_within_strokes,
    reachable_pose,
    stroke_excess,
    stroke_excess_of,
)
from verification.outliers import fit_with_outliers
from verification.tracker import (
    PointSet,
    PoseFit,
    fit_pose,
    match,
    point_residuals,
    point_uncertainty,
    read_points,
)

if TYPE_CHECKING:
    from dynamics.limits import Limits
    from dynamics.mechanism import Mechanism
    from studies.case import Case
    from studies.config import AlignConfig

__all__ = ["ALIGN_VERSION", "NO_MOTION", "AlignStatus", "Alignment", "align_case",
           "align_points", "motion_case", "pose_table", "read_inputs", "resolve_file",
           "start_goal", "target_from_pose"]

Array = NDArray[np.float64]

#: Version of the layout of ``align.json``.
ALIGN_VERSION = 1
#: A motion shorter than this in every independent coordinate is not planned (m, rad).
NO_MOTION = 1e-9


#: A measured pose is refused as beyond a stroke only by more than this many of the
#: joint's fitted σ (the fit's own noise, not a move the machine made).
START_SIGMAS = 3.0
#: A target angle beyond this (rad, 20°) or a tolerance beyond this (m) is noted as a
#: likely slip of units (degrees, mm): a positioner's strokes tilt a panel by degrees.
PLAUSIBLE_ANGLE = 0.35
PLAUSIBLE_TOLERANCE = 0.01
#: The measurement can tell the verdict when this many σ of every point's position
#: uncertainty (:func:`point_uncertainty`) lie within the tolerance.
UNCERTAINTY_SIGMAS = 3.0


class AlignStatus(enum.Enum):
    """Whether the reachable pose meets the tolerance, and if not, why."""

    WITHIN = "within tolerance"
    START_BEYOND = (
        "not alignable from this measurement: the measured pose puts a joint beyond its "
        "stroke, and no move is made from there"
    )
    STROKE = "beyond the tolerance: a joint's stroke stops the machine short of the target"
    MOBILITY = (
        "beyond the tolerance: the machine's independent coordinates cannot correct the "
        "deviation (not a stroke)"
    )


def pose_table(q6: Array) -> dict[str, float]:
    """The six coordinates by name (x y z alpha beta gamma), m and rad."""
    return {n: float(v) + 0.0 for n, v in zip(FULL_COORDINATES, q6, strict=True)}


@dataclass(frozen=True, eq=False)
class Alignment:
    """Everything ``posture-align align`` computes.

    Attributes
    ----------
    names : tuple of str
        Every point reported: nominal points that are measured or have a
        target, in the nominal file's order.
    nominal : numpy.ndarray, shape (N, 3)
        Their p_k, platform frame, m.
    measured : numpy.ndarray, shape (N, 3)
        m_k, global frame, m (NaN for a point not measured).
    target : numpy.ndarray, shape (N, 3)
        m*_k, global frame, m (NaN for a point without a target).
    free, machine : PoseFit, MachineFit
        The free fit (with outliers dropped) and the fit on the machine.
    target_q6 : numpy.ndarray, shape (6,)
        The target pose.
    reach : Reach
        The reachable pose and what remains.
    tolerance : float
        m.
    joint_names : tuple of str
        The machine's joints.
    stroke : numpy.ndarray, shape (n_joints, 2)
        Their strokes, m.
    measured_d : numpy.ndarray, shape (n_joints,)
        Joint displacements at the measured pose on the machine, m.
    measured_d_sigma : numpy.ndarray, shape (n_joints,)
        Their standard uncertainty from the fit, √diag(J_d C J_dᵀ) (C the
        machine fit's covariance of the six coordinates), m.
    coordinates : tuple of str
        The machine's independent coordinates.
    start_q6 : numpy.ndarray, shape (6,)
        Where the motion starts: the measured pose on the machine, or, when it
        puts a joint past a stroke by no more than :data:`START_SIGMAS` fitted
        σ (a machine on its end stop, measured past it), the nearest pose
        within the strokes (:func:`~verification.machine_fit.nearest_within_strokes`).
    start_d : numpy.ndarray, shape (n_joints,)
        Joint displacements there, m.
    notes : tuple of str
        Points in one file only, and other remarks.
    """

    names: tuple[str, ...]
    nominal: Array
    measured: Array
    target: Array
    free: PoseFit
    machine: MachineFit
    target_q6: Array
    reach: Reach
    tolerance: float
    joint_names: tuple[str, ...]
    stroke: Array
    measured_d: Array
    measured_d_sigma: Array
    coordinates: tuple[str, ...]
    start_q6: Array
    start_d: Array
    notes: tuple[str, ...] = ()

    # ------------------------------------------------------------------ per point

    def _at(self, q6: Array) -> Array:
        """P + R p_k of every point, shape (N, 3), m."""
        return point_residuals(q6, self.nominal, np.zeros_like(self.nominal)).reshape(-1, 3)

    @property
    def deviation_before(self) -> Array:
        """‖P_m + R_m p_k − m*_k‖ at the measured pose on the machine, (N,), m; NaN: no target."""
        return np.linalg.norm(self._at(self.machine.q6) - self.target, axis=1)

    @property
    def deviation_after(self) -> Array:
        """‖P_r + R_r p_k − m*_k‖ at the reachable pose, shape (N,), m (NaN: no target)."""
        return np.linalg.norm(self._at(self.reach.q6) - self.target, axis=1)

    @property
    def residual(self) -> Array:
        """‖P_f + R_f p_k − m_k‖ at the free fit (outliers too), (N,), m; NaN: not measured."""
        return np.linalg.norm(self._at(self.free.q6) - self.measured, axis=1)

    @property
    def free_vs_machine(self) -> Array:
        """‖(P_f + R_f p_k) − (P_m + R_m p_k)‖, shape (N,), m: free against machine fit."""
        return np.linalg.norm(self._at(self.free.q6) - self._at(self.machine.q6), axis=1)

    @property
    def worst_after(self) -> float:
        """The largest predicted deviation after the move, m."""
        dev = self.deviation_after
        return float(np.nanmax(dev))

    @property
    def start_beyond(self) -> tuple[StrokeExcess, ...]:
        """The joints the measured pose puts beyond their strokes, beyond the fit's noise.

        By more than :data:`START_SIGMAS` of their fitted σ: a machine parked
        on an end stop, measured a few µm past it, is not refused for its noise.
        """
        beyond = stroke_excess_of(self.joint_names, self.stroke, self.measured_d)
        sigma = dict(zip(self.joint_names, self.measured_d_sigma, strict=True))
        return tuple(b for b in beyond if b.excess > START_SIGMAS * sigma[b.joint])

    @property
    def status(self) -> AlignStatus:
        """Within tolerance, or why not.

        Not movable from the measurement (a joint beyond its stroke there), else
        within tolerance after the move, else stopped by a stroke, else beyond
        the machine's mobility.
        """
        if self.start_beyond:  # whatever the reachable pose would give: no move from here
            return AlignStatus.START_BEYOND
        if self.worst_after <= self.tolerance:
            return AlignStatus.WITHIN
        free = np.linalg.norm(self.reach.free_deviation, axis=1).max()
        if self.reach.excess and free < self.worst_after:
            return AlignStatus.STROKE
        return AlignStatus.MOBILITY

    def message(self) -> str:
        """The status in words: the joint that stops it and by how much, or what remains."""
        worst = self.names[int(np.nanargmax(self.deviation_after))]
        head = (f"point {worst} stays {1e3 * self.worst_after:.4g} mm from its target after the "
                f"move (tolerance {1e3 * self.tolerance:.4g} mm)")
        if self.status is AlignStatus.START_BEYOND:
            beyond = self.start_beyond
            x = max(beyond, key=lambda b: b.excess)
            return (f"the measured pose puts joint {x.joint} at d = {x.needed:.6g} m, "
                    f"{1e3 * x.excess:.3g} mm beyond its stroke bound {x.bound:g} m"
                    f"{also_beyond(beyond, x)}: no move is made from there (check the "
                    "measurement, or limits.stroke)")
        if self.status is AlignStatus.WITHIN:
            return f"every point within {1e3 * self.tolerance:.4g} mm of its target after the move"
        if self.status is AlignStatus.STROKE:
            joints = "; ".join(
                f"joint {x.joint} would need d = {x.needed:.6g} m, {1e3 * x.excess:.4g} mm "
                f"beyond its stroke bound {x.bound:g} m" for x in self.reach.excess
            )
            free = 1e3 * np.linalg.norm(self.reach.free_deviation, axis=1).max()
            return (f"{head}: stopped by a stroke ({joints}; without strokes the worst point "
                    f"would be {free:.4g} mm off; see limits.stroke)")
        return (f"{head}: this machine ({' '.join(self.coordinates)} independent) cannot "
                "correct it; the target's other coordinates follow from its closure")

    def require_within_tolerance(self) -> None:
        """Raise unless every point meets the tolerance after the move.

        Raises
        ------
        InfeasibleError
            With :meth:`message`: the joint and its excess for a stroke, or the
            remaining deviation for the machine's mobility.
        """
        if self.status is not AlignStatus.WITHIN:
            raise InfeasibleError(self.message())

    # ------------------------------------------------------------------ output

    def as_dict(self) -> dict[str, Any]:
        """``align.json`` without the version and the config (the command adds them)."""

        def num(v: float) -> float | None:
            return None if not np.isfinite(v) else float(v)

        out = {d.name for d in self.free.dropped}
        before, after = self.deviation_before, self.deviation_after
        spread = point_uncertainty(self.machine.q6, self.machine.covariance, self.nominal)
        raw = np.linalg.norm(self.measured - self.target, axis=1)
        resid, gap = self.residual, self.free_vs_machine
        points = [
            {"point": n, "measured": bool(np.isfinite(self.measured[k, 0])),
             "outlier": n in out, "residual": num(resid[k]),
             "free_vs_machine": num(gap[k]), "deviation_before": num(before[k]),
             "measured_deviation": num(raw[k]), "deviation_after": num(after[k]),
             "uncertainty": num(spread[k])}
            for k, n in enumerate(self.names)
        ]
        d_meas, d_start = self.measured_d, self.start_d
        joints = [
            {"joint": j, "stroke": [float(v) for v in self.stroke[i]],
             "measured": float(d_meas[i]), "measured_std": float(self.measured_d_sigma[i]),
             "start": float(d_start[i]), "reachable": float(self.reach.d[i]),
             "without_strokes": float(self.reach.free_d[i])}
            for i, j in enumerate(self.joint_names)
        ]
        return {
            "coordinates": list(self.coordinates),
            "measured_pose_free": pose_table(self.free.q6),
            "measured_pose": pose_table(self.machine.q6),
            "start_pose": pose_table(self.start_q6),
            "target_pose": pose_table(self.target_q6),
            "reachable_pose": pose_table(self.reach.q6),
            "reachable_pose_without_strokes": pose_table(self.reach.free_q6),
            "outliers": [{"point": d.name, "residual": d.residual, "ratio": d.ratio}
                         for d in self.free.dropped],
            "rms_fit": self.free.rms,
            "rms_machine": self.machine.rms,
            "rms_free_vs_machine": float(np.sqrt(np.nanmean(gap[np.isfinite(resid)] ** 2))),
            "covariance": self.machine.covariance.tolist(),
            "covariance_free": self.free.covariance.tolist(),
            "std": pose_table(np.sqrt(np.clip(np.diag(self.machine.covariance), 0, None))),
            "points": points,
            "joints": joints,
            "active_strokes": list(self.reach.active),
            "tolerance": self.tolerance,
            "max_deviation_before": float(np.nanmax(before)),
            "max_deviation_after": self.worst_after,
            "within_tolerance": self.status is AlignStatus.WITHIN,
            "max_uncertainty": num(float(spread.max())),
            "uncertainty_within_tolerance": bool(
                UNCERTAINTY_SIGMAS * spread.max() <= self.tolerance),
            "status": self.status.value,
            "message": self.message(),
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- the target


def target_from_pose(mech: Mechanism, value: dict[str, float], field: str) -> Array:
    """A ``target_pose`` table as six coordinates: the independent ones, or all six.

    Raises
    ------
    ConfigError
        For keys that are neither exactly the machine's independent coordinates
        nor all six, naming them.
    """
    names = mech.coordinates.names
    keys = set(value)
    if keys == set(FULL_COORDINATES):
        return np.array([float(value[n]) for n in FULL_COORDINATES])
    if keys == set(names):
        return full_pose(mech, [float(value[n]) for n in names])
    unknown = sorted(keys - set(FULL_COORDINATES))
    what = f"unknown {', '.join(unknown)}; " if unknown else ""
    raise ConfigError(
        f"{field}: {what}got {' '.join(sorted(keys))}; expected the machine's independent "
        f"coordinates {' '.join(names)}, or all six {' '.join(FULL_COORDINATES)} (m, rad)"
    )


# --------------------------------------------------------------------------- files


def _has_sigma(path: Path) -> bool:
    """Whether the header of a point file has a ``sigma`` column."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            for line in fh:
                text = line.strip()
                if text and not text.startswith("#"):
                    return "sigma" in [c.strip().lower() for c in next(csv.reader([line]))]
    except (OSError, UnicodeDecodeError, csv.Error):
        return False  # read_points names the problem
    return False


def resolve_file(base: Path, value: str | None, field: str) -> Path:
    """An ``[align]`` file relative to the case file's folder ``base``.

    Raises
    ------
    ConfigError
        If ``value`` is not given.
    """
    if not value:
        raise ConfigError(f"{field}: required by 'posture-align align'; expected a CSV point file "
                          "(columns point, x, y, z, m) relative to the case file")
    p = Path(value)
    return p if p.is_absolute() else base / p


def align_case(case: Case, measured: str | Path, base_dir: Path) -> Alignment:
    """Read the ``[align]`` files of a case and the measured points, and align.

    Parameters
    ----------
    case : Case
        The loaded case (its machine, strokes and ``[align]``).
    measured : path-like
        The tracker's points (``point, x, y, z`` and optionally ``sigma``, m).
    base_dir : Path
        The case file's folder: ``nominal`` and ``target`` are relative to it.

    Raises
    ------
    ConfigError
        For a missing key or file, a bad file (naming file, line and column),
        fewer than 3 common points, collinear points, ``target`` and
        ``target_pose`` both or neither.
    """
    cfg = case.config.align
    nominal, meas, target = read_inputs(case, measured, base_dir)
    return align_points(case.mechanism, case.limits, cfg, nominal, meas, target,
                        files=(str(measured), cfg.nominal or "", cfg.target or ""))


def read_inputs(case: Case, measured: str | Path,
                base_dir: Path) -> tuple[PointSet, PointSet, PointSet | None]:
    """The nominal, measured and target point sets of a case (target None: ``target_pose``).

    Raises
    ------
    ConfigError
        As :func:`align_case`, for the files and the ``target``/``target_pose`` choice.
    """
    cfg = case.config.align
    nominal = read_points(resolve_file(base_dir, cfg.nominal, "align.nominal"), "align.nominal")
    mpath = Path(measured)
    meas = read_points(mpath, "--measured", with_sigma=_has_sigma(mpath))
    if (cfg.target is None) == (cfg.target_pose is None):
        raise ConfigError("align: give either target (a point file) or target_pose (a pose "
                          "table), " + ("not both" if cfg.target else "one of them"))
    target = None
    if cfg.target is not None:
        target = read_points(resolve_file(base_dir, cfg.target, "align.target"), "align.target")
    return nominal, meas, target


def align_points(mech: Mechanism, limits: Limits, cfg: AlignConfig, nominal: PointSet,
                 measured: PointSet, target: PointSet | None,
                 files: tuple[str, str, str] = ("measured", "nominal", "target")) -> Alignment:
    """The whole of MODEL.md §9 before the motion, from point sets.

    Raises
    ------
    ConfigError
        Fewer than 3 common points (naming the files and the points), or
        collinear ones; a bad ``target_pose``.
    """
    notes: list[str] = []
    names, i_nom, i_meas, only_nom, only_meas = match(nominal, measured)
    if only_meas:
        notes.append(f"{files[0]}: points not in {files[1]}, not used: {', '.join(only_meas)}")
    if len(names) < 3:
        theirs = f"; {files[0]} has {listed(only_meas)}" if only_meas else ""
        raise ConfigError(
            f"align: {files[0]} and {files[1]} have {count(len(names), 'point')} in common "
            f"({', '.join(names) or 'none'}){theirs}; expected at least 3 non-collinear points"
        )
    check_scale(nominal.xyz[i_nom], measured.xyz[i_meas], files[0], files[1])
    sigma = measured.sigma[i_meas] if measured.sigma is not None else None
    free = fit_with_outliers(nominal.xyz[i_nom], measured.xyz[i_meas], sigma, cfg.sigma,
                             outlier_sigma=cfg.outlier_sigma, names=names, field="align")
    kept = i_nom[free.kept]
    machine = fit_on_machine(mech, nominal.xyz[kept], measured.xyz[i_meas[free.kept]],
                             free.sigma, free.q6)
    # the target: points by name, or a pose applied to every nominal point
    tgt: Array = np.full(nominal.xyz.shape, np.nan)
    if target is not None:
        t_names, t_nom, t_tgt, no_target, only_tgt = match(nominal, target)
        if only_tgt:
            notes.append(f"{files[2]}: points not in {files[1]}, not used: {', '.join(only_tgt)}")
        if no_target:
            notes.append(f"{files[1]}: points without a target: {', '.join(no_target)}")
        if len(t_names) < 3:
            theirs = f"; {files[2]} has {listed(only_tgt)}" if only_tgt else ""
            raise ConfigError(
                f"align: {files[2]} and {files[1]} have {count(len(t_names), 'point')} in common "
                f"({', '.join(t_names) or 'none'}){theirs}; expected at least 3 non-collinear "
                "points"
            )
        check_scale(nominal.xyz[t_nom], target.xyz[t_tgt], files[2], files[1])
        tfit = fit_pose(nominal.xyz[t_nom], target.xyz[t_tgt], sigma_default=cfg.sigma,
                        names=t_names, field="align.target")
        target_q6 = tfit.q6
        tgt[t_nom] = target.xyz[t_tgt]
    else:
        target_q6 = target_from_pose(mech, cfg.target_pose or {}, "align.target_pose")
        tgt = point_residuals(target_q6, nominal.xyz, np.zeros_like(nominal.xyz)).reshape(-1, 3)
        notes += [f"align.target_pose.{n} = {v:g} rad ({np.degrees(v):.4g} deg): in degrees? "
                  f"expected rad ({v:g} deg = {np.radians(v):.4g} rad)"
                  for n, v in (cfg.target_pose or {}).items()
                  if n in ("alpha", "beta", "gamma") and abs(v) > PLAUSIBLE_ANGLE]
    if cfg.tolerance > PLAUSIBLE_TOLERANCE:
        notes.append(f"align.tolerance = {cfg.tolerance:g} m ({1e3 * cfg.tolerance:g} mm): in "
                     f"mm? expected m ({cfg.tolerance:g} mm = {1e-3 * cfg.tolerance:g} m)")
    has = np.isfinite(tgt[:, 0])
    reach = reachable_pose(mech, limits.stroke, nominal.xyz[has], tgt[has], target_q6,
                           scale=cfg.tolerance, within=machine.q6)
    meas_all = np.full(nominal.xyz.shape, np.nan)
    meas_all[i_nom] = measured.xyz[i_meas]
    shown = np.isfinite(meas_all[:, 0]) | has
    if not np.all(shown):
        notes.append(f"{files[1]}: neither measured nor targeted: "
                     + ", ".join(n for n, s in zip(nominal.names, shown, strict=True) if not s))
    gap = np.linalg.norm(
        point_residuals(free.q6, nominal.xyz[kept], np.zeros((kept.size, 3)))
        - point_residuals(machine.q6, nominal.xyz[kept], np.zeros((kept.size, 3))))
    gap_rms = float(gap / np.sqrt(kept.size))
    if gap_rms > cfg.outlier_sigma * float(np.median(free.sigma)):
        notes.append(
            f"the free and the machine fit differ by {1e3 * gap_rms:.3g} mm RMS at the points "
            f"(more than outlier_sigma x sigma): a calibration error, or a point on the wrong "
            "part?")
    measured_d = joint_displacements(mech, machine.q6)
    jd = joint_jacobian(mech, machine.q6)
    d_sigma = np.sqrt(np.clip(np.einsum("jk,kl,jl->j", jd, machine.covariance, jd), 0, None))
    stroke = np.asarray(limits.stroke, dtype=float)
    excess = stroke_excess(mech, stroke, measured_d)
    noise = dict(zip(mech.joint_names, START_SIGMAS * d_sigma, strict=True))
    for x in excess:
        within = x.excess <= noise[x.joint]
        notes.append(
            f"the measured pose puts joint {x.joint} at d = {x.needed:.6g} m, "
            f"{1e3 * x.excess:.3g} mm beyond its stroke bound {x.bound:g} m"
            + (f", within {START_SIGMAS:g} fitted sigma of d ({1e3 * noise[x.joint]:.3g} mm): "
               "the tracker's noise, the machine taken to be on its stop" if within else
               ": check the measurement or limits.stroke (the motion from there is refused)"))
    start_q6 = machine.q6
    past = bool(np.any((measured_d > stroke[:, 1]) | (measured_d < stroke[:, 0])))
    if past and all(x.excess <= noise[x.joint] for x in excess):  # past by any amount
        try:
            start_q6 = nearest_within_strokes(mech, stroke, nominal.xyz, machine.q6).q6
        except InfeasibleError as exc:  # kept: the motion from it is refused by the planner
            notes.append(f"no pose within the strokes found near the measured pose ({exc})")
        if excess:  # not for a round-off past a bound
            moved = point_residuals(start_q6, nominal.xyz, np.zeros_like(nominal.xyz))
            moved -= point_residuals(machine.q6, nominal.xyz, np.zeros_like(nominal.xyz))
            notes.append(
                "the motion starts from the nearest pose within the strokes, "
                f"{1e3 * float(np.abs(moved).max()):.3g} mm from the measured pose at the points")
    dropped = [d.name for d in free.dropped]
    used = f"{free.kept.size} of {free.kept.size + len(dropped)} points"
    if dropped:
        notes.append(f"outliers dropped from the fit: {', '.join(dropped)}")
    if free.kept.size == 3:
        notes.append(f"the fit uses {used}: a bad point among three barely shows (a rigid "
                     "motion takes up most of its error); measure more points")
    elif 3 * len(dropped) > free.kept.size + len(dropped):
        notes.append(f"the fit uses only {used}: more than a third were outliers (a "
                     "moved part, a wrong reference or nominal file?)")
    spread = point_uncertainty(machine.q6, machine.covariance, nominal.xyz[shown])
    worst = int(np.argmax(spread))
    if UNCERTAINTY_SIGMAS * spread[worst] > cfg.tolerance:
        notes.append(
            f"the measured pose is uncertain by up to {1e3 * spread[worst]:.3g} mm (1 sigma) "
            f"at point {np.array(nominal.names)[shown][worst]}: its {UNCERTAINTY_SIGMAS:g} "
            "sigma exceeds the "
            f"tolerance {1e3 * cfg.tolerance:.3g} mm, so the verdict cannot be trusted; "
            "measure more points, spread wider")
    result = Alignment(
        names=tuple(n for n, s in zip(nominal.names, shown, strict=True) if s),
        nominal=nominal.xyz[shown], measured=meas_all[shown], target=tgt[shown],
        free=free, machine=machine, target_q6=target_q6, reach=reach,
        tolerance=cfg.tolerance, joint_names=mech.joint_names, stroke=stroke,
        measured_d=measured_d, measured_d_sigma=d_sigma, coordinates=mech.coordinates.names,
        start_q6=start_q6, start_d=joint_displacements(mech, start_q6), notes=tuple(notes),
    )
    return result


def start_goal(alignment: Alignment, mech: Mechanism) -> tuple[Array, Array]:
    """The motion's ends in the machine's independent coordinates: its start and reachable.

    The start is :attr:`Alignment.start_q6`: the measured pose on the machine, or
    the nearest one within the strokes when the noise puts it past an end stop.
    """
    return independent(mech, alignment.start_q6), independent(mech, alignment.reach.q6)


def motion_case(case: Case, alignment: Alignment) -> Case:
    """The case planning from the measured pose on the machine to the reachable pose.

    ``[plan] start`` and ``goal`` are their independent coordinates, no via and
    no ``[path]``; every other ``[plan]`` key (method, allocation, grid, …) and
    every limit is the case's.
    """
    from dataclasses import replace

    mech = case.mechanism
    start, goal = start_goal(alignment, mech)
    names = mech.coordinates.names
    plan = case.config.plan.model_copy(update={
        "start": {n: float(v) for n, v in zip(names, start, strict=True)},
        "goal": {n: float(v) for n, v in zip(names, goal, strict=True)},
        "via": [],
    })
    return replace(case, config=case.config.model_copy(update={"plan": plan, "path": None}))
