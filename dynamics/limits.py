"""Limits of the machine for checking and planning (MODEL.md §6, §8; assumed defaults).

This module is the one source of the default limits: every default is keyed
on the axis (its direction, and whether it carries the rod), never on a joint
name. The Newton–Euler driver hands the default drive and internal-force
bounds to the allocation (``AllocationProblem.default_drive_bounds``), so the
limit-aware strategies and :meth:`Limits.defaults` agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.frozen import frozen_array
from dynamics.mechanism import Axis, Mechanism, ValueEquality
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Default stroke of a z rod, m, and of every other axis, |d| ≤ 0.15 m.
ROD_STROKE = (0.70, 1.30)
CARRIAGE_STROKE = (-0.15, 0.15)
#: Default |v| bounds, m/s: z axes and x/y axes.
VELOCITY = {"z": 0.10, "x": 0.05, "y": 0.05}
#: Default |a| bound, m/s².
ACCELERATION = 0.5
#: Default drive bounds by axis direction, N (MODEL.md §8: ±4000 N for a z
#: axis, ±1500 N for an x or y axis).
DRIVE = {"z": (-4000.0, 4000.0), "x": (-1500.0, 1500.0), "y": (-1500.0, 1500.0)}
#: Default bound on ‖f_int‖₂, N.
INTERNAL_FORCE = 500.0


@dataclass(frozen=True, eq=False)
class Limits(ValueEquality):
    """Limits per joint and actuator.

    Attributes
    ----------
    stroke : ndarray, shape (n_joints, 2)
        Lower and upper joint displacement, m.
    velocity : ndarray, shape (n_joints,)
        Bound on |v|, m/s.
    acceleration : ndarray, shape (n_joints,)
        Bound on |a|, m/s².
    drive : ndarray, shape (n_act, 2)
        Lower and upper driving force, N.
    internal_force : float
        Bound on ‖f_int‖₂, N.
    """

    stroke: Array
    velocity: Array
    acceleration: Array
    drive: Array
    internal_force: float

    def __post_init__(self) -> None:
        # Read-only copies, compared by value (as the machine's arrays are).
        n_joints = np.shape(self.stroke)[0] if np.ndim(self.stroke) == 2 else -1
        n_act = np.shape(self.drive)[0] if np.ndim(self.drive) == 2 else -1
        object.__setattr__(
            self, "stroke", frozen_array(self.stroke, (n_joints, 2), "limits.stroke")
        )
        for name in ("velocity", "acceleration"):
            value = frozen_array(getattr(self, name), (n_joints,), f"limits.{name}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "drive", frozen_array(self.drive, (n_act, 2), "limits.drive"))
        object.__setattr__(self, "internal_force", float(self.internal_force))

    @classmethod
    def defaults(cls, mech: Mechanism) -> Limits:
        """MODEL.md §6, §8 defaults for every joint and actuator of ``mech``, by axis."""
        stroke = []
        for p, k in mech.joints:
            axes = mech.positioners[p].axes
            rod = k == len(axes) - 1 and axes[k].direction == "z"
            stroke.append(ROD_STROKE if rod else CARRIAGE_STROKE)
        dirs = [axis.direction for axis in joint_axes(mech)]
        return cls(
            stroke=np.array(stroke),
            velocity=np.array([VELOCITY[d] for d in dirs]),
            acceleration=np.full(len(dirs), ACCELERATION),
            drive=default_drive_bounds(mech),
            internal_force=INTERNAL_FORCE,
        )


def joint_axes(mech: Mechanism) -> list[Axis]:
    """The axis of every joint of ``mech``, in :attr:`Mechanism.joint_names` order."""
    return [mech.positioners[p].axes[k] for p, k in mech.joints]


def default_drive_bounds(mech: Mechanism) -> Array:
    """Default drive bounds of every actuator, by its axis direction (:data:`DRIVE`).

    Parameters
    ----------
    mech : Mechanism
        The machine.

    Returns
    -------
    ndarray, shape (n_act, 2)
        [lower, upper] per actuator, N, in :attr:`Mechanism.actuator_names` order.
    """
    drive = [DRIVE[axis.direction] for axis in joint_axes(mech) if axis.active]
    return np.array(drive, dtype=float).reshape(len(drive), 2)


def check_strokes(
    mech: Mechanism, limits: Limits, d: Array, t: Array, variable: str = "t"
) -> None:
    """Refuse a motion whose joints leave their strokes.

    Parameters
    ----------
    mech : Mechanism
        The machine (for joint names).
    limits : Limits
        Strokes, shape (n_joints, 2), m.
    d : ndarray, shape (n, n_joints)
        Joint displacements, m.
    t : ndarray, shape (n,)
        Time (or path parameter) of each sample.
    variable : str
        Name of ``t`` in the message (``"t"`` in s, or ``"s"``).

    Raises
    ------
    ConfigError
        Naming the first joint to leave its stroke, the sample and the value.
    """
    lo, hi = limits.stroke[:, 0], limits.stroke[:, 1]
    bad = (d < lo - 1e-12) | (d > hi + 1e-12)
    if not bad.any():
        return
    k, j = np.argwhere(bad)[0]
    unit = " s" if variable == "t" else ""
    raise ConfigError(
        f"joint {mech.joint_names[j]} leaves its stroke [{lo[j]:g}, {hi[j]:g}] m at "
        f"{variable} = {t[k]:.6g}{unit} (sample {k}): d = {d[k, j]:.6g} m "
        f"({int(bad[:, j].sum())} samples out of stroke on this joint; "
        f"see limits.stroke.{mech.joint_names[j]})" + _others_out(mech, bad, j)
    )


def _others_out(mech: Mechanism, bad: NDArray[np.bool_], first: int) -> str:
    """``; also out of stroke: 2z 3z`` — the other joints that leave theirs, or ``""``."""
    others = [mech.joint_names[j] for j in np.flatnonzero(bad.any(axis=0)) if j != first]
    return f"; also out of stroke: {' '.join(others)}" if others else ""
