"""Limits of the machine for checking and planning (MODEL.md §6; assumed defaults)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.mechanism import Mechanism
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Default rod strokes, m, and passive/x strokes |d| ≤ 0.15 m.
ROD_STROKE = (0.70, 1.30)
CARRIAGE_STROKE = (-0.15, 0.15)
#: Default |v| bounds, m/s: z axes and x/y axes.
VELOCITY = {"z": 0.10, "x": 0.05, "y": 0.05}
#: Default |a| bound, m/s².
ACCELERATION = 0.5
#: Default drive bounds, N.
DRIVE = {"z": (-4000.0, 4000.0), "x": (-1500.0, 1500.0)}
#: Default bound on ‖f_int‖₂, N.
INTERNAL_FORCE = 500.0


@dataclass(frozen=True)
class Limits:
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

    @classmethod
    def defaults(cls, mech: Mechanism) -> Limits:
        """MODEL.md §6 defaults for every joint and actuator of ``mech``."""
        dirs = [n[-1] for n in mech.joint_names]
        stroke = np.array([ROD_STROKE if d == "z" else CARRIAGE_STROKE for d in dirs])
        velocity = np.array([VELOCITY[d] for d in dirs])
        acceleration = np.full(len(dirs), ACCELERATION)
        drive = np.array([DRIVE.get(n[-1], DRIVE["z"]) for n in mech.actuator_names])
        return cls(
            stroke=stroke,
            velocity=velocity,
            acceleration=acceleration,
            drive=drive,
            internal_force=INTERNAL_FORCE,
        )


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
        f"see limits.stroke.{mech.joint_names[j]})"
    )
