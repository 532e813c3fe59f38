"""The dense re-check: every limit on the full model along the retimed motion.

toppra enforces its constraints at the grid points only; between them a
limit can be exceeded (toppra issues #56, #150, #198), and friction was only
folded in approximately. The re-check evaluates the full model — kinematics,
Newton–Euler with the case's friction (stateful friction integrated along the
retimed time), the allocation — on a trajectory sampled at least 10 times more
densely than the grid, and measures every limit.

Excesses are relative: (|v| − v_max) / v_max for joint speeds and
accelerations, (drive − ub) / max(|lb|, |ub|) and (lb − drive) / max(|lb|, |ub|)
for drives, (‖f_int‖ − r) / r for the internal force, and the distance outside
a stroke over the stroke's length. Negative values are margins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.newton_euler import InverseDynamicsResult
from planner.constraints import GridLimits
from planner.retime import Retimed

Array = NDArray[np.float64]

#: Limit kinds, in report order.
KINDS = ("velocity", "acceleration", "drive", "internal_force", "stroke")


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
        Relative excess over the bound (≤ 0: within, by that margin).
    value : float
        The value there (m/s, m/s², N or m).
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
    checks : tuple of LimitCheck
        The worst sample of each kind, in :data:`KINDS` order.
    infeasible_samples : int
        Samples the allocation reported as not OK.
    sample_excess : dict of str to ndarray
        Per-sample relative excesses: ``velocity``, ``acceleration`` (k, n_joints),
        ``drive_upper``, ``drive_lower`` (k, n_act), ``internal_force`` (k,).
    """

    velocity: Array
    acceleration: Array
    drive_upper: Array
    drive_lower: Array
    internal_force: float
    stroke: Array
    checks: tuple[LimitCheck, ...]
    infeasible_samples: int
    sample_excess: dict[str, Array]

    @property
    def worst(self) -> float:
        """Largest relative excess of any limit."""
        return max(c.excess for c in self.checks)

    def ok(self, tol: float) -> bool:
        """Whether every limit holds to within ``tol`` (relative)."""
        return self.worst <= tol


def _worst(
    kind: str,
    excess: Array,
    value: Array,
    bound: Array,
    names: tuple[str, ...],
    unit: str,
    s: Array,
    t: Array,
) -> LimitCheck:
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return LimitCheck(
        kind=kind,
        name=names[j],
        excess=float(excess[k, j]),
        value=float(value[k, j]),
        bound=float(bound[k, j]),
        unit=unit,
        s=float(s[k]),
        t=float(t[k]),
    )


def recheck(result: InverseDynamicsResult, limits: Limits, retimed: Retimed) -> Recheck:
    """Measure every limit on a dense evaluation of the full model.

    Parameters
    ----------
    result : InverseDynamicsResult
        The full model on the retimed trajectory (``retimed.t``).
    limits : Limits
        The limits to hold (not the backed-off ones).
    retimed : Retimed
        The samples (for s).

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
    checks = (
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
        _worst("drive", drive_ex, result.drive, drive_bound, actuators, "N", s, t),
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
        _worst("stroke", st_ex, js.d, stroke_bound, joints, "m", s, t),
    )
    return Recheck(
        velocity=v_ex.max(axis=0),
        acceleration=a_ex.max(axis=0),
        drive_upper=up_ex.max(axis=0),
        drive_lower=lo_ex.max(axis=0),
        internal_force=float(f_ex.max()),
        stroke=st_ex.max(axis=0),
        checks=checks,
        infeasible_samples=int(np.sum(result.status != SampleStatus.OK)),
        sample_excess={
            "velocity": v_ex,
            "acceleration": a_ex,
            "drive_upper": up_ex,
            "drive_lower": lo_ex,
            "internal_force": f_ex,
        },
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
    from dataclasses import replace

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


__all__ = ["KINDS", "LimitCheck", "Recheck", "backed_off", "recheck"]
