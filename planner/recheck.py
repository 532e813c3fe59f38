"""The dense re-check: every limit on the full model along a planned motion.

One check for every planner. toppra enforces its constraints at the grid
points only; between them a limit can be exceeded (toppra issues #56, #150,
#198), and friction was only folded in approximately. The optimal-control
planner holds its limits at the nodes (and the middle of every interval) with
a smooth friction model. So both plans are re-checked the same way: the full
model — kinematics, Newton–Euler with the case's friction (stateful friction
integrated along the planned time), the allocation — is evaluated on a
trajectory sampled at least 10 times more densely than the grid (or the
nodes), and every limit is measured by :func:`recheck`.

Excesses are relative: (|v| − v_max) / v_max for joint speeds, accelerations
and (when jerk limits are given) jerks, (drive − ub) / max(|lb|, |ub|) and
(lb − drive) / max(|lb|, |ub|) for drives, (‖f_int‖ − r) / r for the internal
force, and the distance outside a stroke over the stroke's length. Negative
values are margins.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.newton_euler import InverseDynamicsResult
from planner.constraints import GridLimits
from planner.retime import Retimed
from posture_align.errors import ConfigError

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: Limit kinds, in report order (``jerk`` only when jerk limits are given).
KINDS = ("velocity", "acceleration", "drive", "internal_force", "stroke", "jerk")
#: Allocations tried, in order, for the re-check of a ``free`` plan.
FREE_RECHECK = ("polygon", "qp", "dc")
#: Allocations that take the drive bounds and the internal-force bound as options.
LIMIT_AWARE = ("polygon", "qp", "minmax")


@dataclass(frozen=True)
class LimitCheck:
    """The worst sample of one kind of limit.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    name : str
        Joint or actuator (``"f_int"`` for the internal force).
    excess : float
        Relative excess over the bound (≤ 0: within, by that margin): of the
        drive's larger bound magnitude, a stroke's length, else the bound.
    beyond : float
        The same excess in the limit's unit: how far the value is beyond its
        bound (≤ 0: within, by that margin).
    value : float
        The value there (m/s, m/s², m/s³, N or m).
    bound : float
        The bound it is measured against.
    unit : str
        Unit of ``value`` and ``bound``.
    s, t : float
        Where: path parameter and time, s.
    """

    kind: str
    name: str
    excess: float
    beyond: float
    value: float
    bound: float
    unit: str
    s: float
    t: float

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready."""
        return {
            "name": self.name,
            "excess": self.excess,
            "beyond": self.beyond,
            "value": self.value,
            "bound": self.bound,
            "unit": self.unit,
            "s": self.s,
            "t": self.t,
        }


@dataclass(frozen=True)
class Recheck:
    """Excess of every limit, per joint or actuator, and the worst of each kind.

    Attributes
    ----------
    velocity, acceleration : ndarray, shape (n_joints,)
        Largest relative excess per joint.
    drive_upper, drive_lower : ndarray, shape (n_act,)
        Largest relative excess over the upper and under the lower bound.
    internal_force : float
        Largest relative excess of ‖f_int‖₂.
    stroke : ndarray, shape (n_joints,)
        Largest distance outside the stroke over its length.
    jerk : ndarray, shape (n_joints,), or None
        Largest relative excess of the joint jerk (−inf for a joint without a
        jerk limit); None when no jerk is limited.
    checks : tuple of LimitCheck
        The worst sample of each kind, in :data:`KINDS` order (``jerk`` only
        when jerk is limited).
    infeasible_samples : int
        Samples the allocation reported as not OK.
    sample_excess : dict of str to ndarray
        Per-sample relative excesses: ``velocity``, ``acceleration`` (k, n_joints),
        ``drive_upper``, ``drive_lower`` (k, n_act), ``internal_force`` (k,).
    allocation : str
        The allocation of the evaluation.
    samples : int
        Number of samples k.
    """

    velocity: Array
    acceleration: Array
    drive_upper: Array
    drive_lower: Array
    internal_force: float
    stroke: Array
    jerk: Array | None
    checks: tuple[LimitCheck, ...]
    infeasible_samples: int
    sample_excess: dict[str, Array]
    allocation: str
    samples: int

    @property
    def worst(self) -> LimitCheck:
        """The check with the largest relative excess."""
        return max(self.checks, key=lambda c: c.excess)

    @property
    def largest_excess(self) -> float:
        """Largest relative excess of any limit."""
        return self.worst.excess

    def by_kind(self) -> dict[str, LimitCheck]:
        """The worst sample of each kind of limit, by kind, in :data:`KINDS` order."""
        return {c.kind: c for c in self.checks}

    def ok(self, tol: float = 5e-3) -> bool:
        """Whether every limit holds to within ``tol`` (relative).

        A sample the allocation could not fit within its bounds counts through
        the excess of the forces it returned there (its least-violation point).
        """
        return self.largest_excess <= tol


def recheck_allocation(
    allocation: str,
    limits: Limits,
    name: str | None = None,
    options: Mapping[str, Any] | None = None,
    allocation_options: Mapping[str, Any] | None = None,
    redundancy: int = 2,
) -> tuple[str, Mapping[str, Any]]:
    """The allocation (and options) the dense re-check of a plan runs.

    A plan for a fixed allocation re-checks itself (with its
    ``allocation_options``). A ``free`` plan is re-checked with ``name``, else
    the first of :data:`FREE_RECHECK` registered in
    :data:`allocation.ALLOCATORS` that fits the machine's redundancy
    (``polygon`` only for r = 2); the limit-aware ones (:data:`LIMIT_AWARE`)
    get the drive bounds and the internal-force bound unless ``options`` are
    given.

    Parameters
    ----------
    allocation : str
        The allocation planned for.
    limits : Limits
        The limits (for the options of a limit-aware allocation).
    name : str, optional
        The re-check's allocation of a ``free`` plan.
    options : mapping, optional
        Its options.
    allocation_options : mapping, optional
        Options of a fixed ``allocation``.
    redundancy : int
        The machine's r = m − 6, which decides whether ``polygon`` fits.

    Returns
    -------
    tuple of (str, mapping)

    Raises
    ------
    ConfigError
        If ``name`` is not a registered allocation.
    """
    from allocation import ALLOCATORS

    if allocation != "free":
        return allocation, allocation_options if allocation_options is not None else {}
    fits = [m for m in FREE_RECHECK if m in ALLOCATORS and (m != "polygon" or redundancy == 2)]
    chosen = name or fits[0]
    if chosen == "dc" and name is None:
        log.warning(
            "no limit-aware allocation (polygon, qp) is registered: the free plan is "
            "re-checked with dc, which need not carry it"
        )
    if chosen not in ALLOCATORS:
        raise ConfigError(
            f"plan.recheck_allocation: unknown method {chosen!r}; known: {', '.join(ALLOCATORS)}"
        )
    if options is not None:
        return chosen, options
    if chosen in LIMIT_AWARE:
        return chosen, {"drive_bounds": limits.drive, "internal_force": limits.internal_force}
    return chosen, {}


def _worst(
    kind: str,
    excess: Array,
    value: Array,
    bound: Array,
    names: tuple[str, ...],
    unit: str,
    s: Array,
    t: Array,
    scale: Array | float | None = None,
) -> LimitCheck:
    """The sample of largest relative ``excess`` (k, n); ``scale``: what it is relative to.

    ``scale`` (default ``bound``) turns the relative excess back into the
    limit's unit (``beyond``).
    """
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    per = np.abs(np.broadcast_to(bound if scale is None else scale, excess.shape)[k, j])
    return LimitCheck(
        kind=kind,
        name=names[j],
        excess=float(excess[k, j]),
        beyond=float(excess[k, j] * per),
        value=float(value[k, j]),
        bound=float(bound[k, j]),
        unit=unit,
        s=float(s[k]),
        t=float(t[k]),
    )


def recheck(
    result: InverseDynamicsResult,
    limits: Limits,
    retimed: Retimed,
    jerk: Array | None = None,
    jerk_limits: Array | None = None,
) -> Recheck:
    """Measure every limit on a dense evaluation of the full model.

    Parameters
    ----------
    result : InverseDynamicsResult
        The full model on the planned trajectory (``retimed.t``).
    limits : Limits
        The limits to hold (not the backed-off ones).
    retimed : Retimed
        The samples (for s).
    jerk : ndarray, shape (k, n_joints), optional
        Joint jerks at the samples, m/s³ (needed with ``jerk_limits``).
    jerk_limits : ndarray, shape (n_joints,), optional
        Joint jerk limits, m/s³ (``inf``: none). The jerk term is checked only
        when some limit is finite.

    Returns
    -------
    Recheck
    """
    from allocation import SampleStatus

    s, t = retimed.s, retimed.t
    js = result.joints
    joints = result.joint_names
    actuators = result.problem.actuator_names
    v_ex = np.abs(js.v) / limits.velocity - 1.0
    a_ex = np.abs(js.a) / limits.acceleration - 1.0
    lb, ub = limits.drive[:, 0], limits.drive[:, 1]
    mag = np.maximum(np.abs(lb), np.abs(ub))
    up_ex = (result.drive - ub) / mag
    lo_ex = (lb - result.drive) / mag
    f_ex = result.internal_force / limits.internal_force - 1.0
    lo_d, hi_d = limits.stroke[:, 0], limits.stroke[:, 1]
    st_ex = np.maximum(js.d - hi_d, lo_d - js.d) / (hi_d - lo_d)
    n = s.size
    drive_ex = np.maximum(up_ex, lo_ex)
    drive_bound = np.where(up_ex >= lo_ex, ub, lb)
    stroke_bound = np.where(js.d - hi_d >= lo_d - js.d, hi_d, lo_d)
    checks = [
        _worst(
            "velocity",
            v_ex,
            js.v,
            np.broadcast_to(limits.velocity, (n, len(joints))),
            joints,
            "m/s",
            s,
            t,
        ),
        _worst(
            "acceleration",
            a_ex,
            js.a,
            np.broadcast_to(limits.acceleration, (n, len(joints))),
            joints,
            "m/s²",
            s,
            t,
        ),
        _worst("drive", drive_ex, result.drive, drive_bound, actuators, "N", s, t, mag),
        _worst(
            "internal_force",
            f_ex[:, None],
            result.internal_force[:, None],
            np.full((n, 1), limits.internal_force),
            ("f_int",),
            "N",
            s,
            t,
        ),
        _worst("stroke", st_ex, js.d, stroke_bound, joints, "m", s, t, hi_d - lo_d),
    ]
    jerk_max = None
    if jerk_limits is not None and np.any(np.isfinite(jerk_limits)):
        if jerk is None:
            raise ValueError("recheck: jerk limits need the joint jerks at the samples")
        finite = np.flatnonzero(np.isfinite(jerk_limits))
        bound = np.asarray(jerk_limits, float)[finite]
        j_ex = np.abs(jerk[:, finite]) / bound - 1.0
        checks.append(
            _worst(
                "jerk",
                j_ex,
                jerk[:, finite],
                np.broadcast_to(bound, j_ex.shape),
                tuple(joints[j] for j in finite),
                "m/s³",
                s,
                t,
            )
        )
        jerk_max = np.full(len(joints), -np.inf)
        jerk_max[finite] = j_ex.max(axis=0)
    return Recheck(
        velocity=v_ex.max(axis=0),
        acceleration=a_ex.max(axis=0),
        drive_upper=up_ex.max(axis=0),
        drive_lower=lo_ex.max(axis=0),
        internal_force=float(f_ex.max()),
        stroke=st_ex.max(axis=0),
        jerk=jerk_max,
        checks=tuple(checks),
        infeasible_samples=int(np.sum(result.status != SampleStatus.OK)),
        sample_excess={
            "velocity": v_ex,
            "acceleration": a_ex,
            "drive_upper": up_ex,
            "drive_lower": lo_ex,
            "internal_force": f_ex,
        },
        allocation=result.method,
        samples=int(n),
    )


def _per_grid_point(excess: Array, retimed: Retimed) -> Array:
    """Largest excess on the segments next to each grid point, shape (n, ...)."""
    idx = retimed.grid_index
    segments, density = idx.size - 1, int(idx[1] - idx[0])
    flat = excess.reshape(excess.shape[0], -1)
    seg = flat[:-1].reshape(segments, density, -1).max(axis=1)
    seg = np.maximum(seg, flat[idx[1:]])
    grid = np.full((idx.size, flat.shape[1]), -np.inf)
    grid[:-1] = seg
    grid[1:] = np.maximum(grid[1:], seg)
    return grid.reshape((idx.size,) + excess.shape[1:])


def backed_off(
    planning: GridLimits, check: Recheck, retimed: Retimed, limits: Limits, safety: float = 1.1
) -> GridLimits:
    """Planning limits tightened where the re-check found them exceeded.

    At the two grid points of every segment on which a limit was exceeded by
    e > 0 (relative to the true limit), the planning bound is scaled by
    1 − safety · e (a drive bound moves inwards by safety · e times its
    magnitude); an excess e of any joint speed caps the path speed there at
    the planned ṡ / (1 + safety · e), since all joint speeds scale with ṡ.
    Elsewhere nothing changes, so a local overshoot between grid points costs
    only local speed.

    Parameters
    ----------
    planning : GridLimits
        The planning limits of the attempt that was re-checked.
    check : Recheck
        Its re-check.
    retimed : Retimed
        Its samples (which segment each belongs to).
    limits : Limits
        The true limits (for the drive magnitudes).
    safety : float
        Factor on the excess.

    Returns
    -------
    GridLimits
    """

    def cut(key: str) -> Array:
        e = _per_grid_point(check.sample_excess[key], retimed)
        return np.asarray(safety * np.clip(e, 0.0, 0.5))

    mag = np.maximum(np.abs(limits.drive[:, 0]), np.abs(limits.drive[:, 1]))
    # The joint speeds bound ṡ alone: where any joint was too fast by e, cap the
    # path speed at the planned one over (1 + safety e) (the joint that
    # overshoots between grid points need not be the one binding at them).
    e = _per_grid_point(check.sample_excess["velocity"], retimed).max(axis=1)
    x = retimed.sd[retimed.grid_index] ** 2
    cap = np.where(e > 0, x / (1.0 + safety * np.clip(e, 0.0, 0.5)) ** 2, np.inf)
    return replace(
        planning,
        speed_cap=np.minimum(planning.speed_cap, cap),
        acceleration=planning.acceleration * (1.0 - cut("acceleration")),
        drive_upper=planning.drive_upper - cut("drive_upper") * mag,
        drive_lower=planning.drive_lower + cut("drive_lower") * mag,
        internal_force=planning.internal_force * (1.0 - cut("internal_force")),
    )


__all__ = [
    "FREE_RECHECK",
    "KINDS",
    "LIMIT_AWARE",
    "LimitCheck",
    "Recheck",
    "backed_off",
    "recheck",
    "recheck_allocation",
]
