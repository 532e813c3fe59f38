"""What a forward simulation is set up with and what it records, and the gains that follow.

The options of a run (:class:`SimulationOptions`), its recorded result
(:class:`SimulationResult`), and what the options and the mechanism give
together: the servo damping gains, the rod-tip spring stiffness, the
position loops' compliance. :mod:`verification.session` (one MuJoCo run) and
:mod:`verification.simulate` (the driver) both build on this module, which
imports neither: the dependency runs simulate → session → options.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dynamics.mechanism import AXIS_INDEX, Mechanism, replace_axes
from posture_align.errors import ConfigError

__all__ = [
    "MIN_SIMULATED_MASS",
    "PAPER_FORCE_CONTROLLED",
    "SimulationOptions",
    "SimulationResult",
    "held_rank",
    "holding_set",
    "moved_mass",
    "servo_damping_gain",
    "tip_stiffness",
    "with_servo_compliance",
]

Array = NDArray[np.float64]

#: The paper's experimental mode: these axes are force-controlled.
PAPER_FORCE_CONTROLLED = ("2x", "4z")
#: Smallest carriage or rod mass the simulation accepts, kg.
MIN_SIMULATED_MASS = 0.1


def held_rank(mech: Mechanism, force_controlled: tuple[str, ...]) -> int:
    """Rank of the platform directions held by the ground and the position-held axes.

    A spherical-joint force component is held when its positioner has no axis
    in that direction (the ground holds it) or an active axis in position
    control; passive and force-controlled axes only pass a known force. The
    columns [e; (S_i − C) × e] of the held components at the home pose must
    span the platform's 6 directions.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    force_controlled : tuple of str
        Names of the actuators in force control.

    Returns
    -------
    int
        The rank, 0 … 6; below 6 the platform is not held in some direction.
    """
    columns = []
    for pos in mech.positioners:
        lever = pos.anchor - mech.platform.com
        along = {AXIS_INDEX[a.direction]: a for a in pos.axes}
        for e in range(3):
            axis = along.get(e)
            if axis is None or (axis.active and pos.joint_name(axis) not in force_controlled):
                unit = np.eye(3)[e]
                columns.append(np.concatenate([unit, np.cross(lever, unit)]))
    return int(np.linalg.matrix_rank(np.array(columns).T)) if columns else 0


def holding_set(mech: Mechanism) -> tuple[str, ...]:
    """A largest force-controlled set that still holds the platform, for messages.

    The paper's (:data:`PAPER_FORCE_CONTROLLED`) where it fits the machine,
    else actuators taken greedily in name order while :func:`held_rank` stays 6.
    """
    if set(PAPER_FORCE_CONTROLLED) <= set(mech.actuator_names):
        if held_rank(mech, PAPER_FORCE_CONTROLLED) == 6:
            return PAPER_FORCE_CONTROLLED
    chosen: tuple[str, ...] = ()
    for name in mech.actuator_names:
        if held_rank(mech, (*chosen, name)) == 6:
            chosen = (*chosen, name)
    return chosen


@dataclass(frozen=True)
class SimulationOptions:
    """How the forward simulation is set up.

    Attributes
    ----------
    force_controlled : tuple of str
        Active joints driven by force setpoints; the others track the planned
        joint trajectory with PD servos. ``()`` puts all five in position
        control.
    servo_stiffness : float
        k_p of every position loop, N/m.
    servo_damping : float
        Damping ratio of each loop against the mass it moves (its carriages,
        the rod and a 1 / n_pos share of the platform); sets k_v.
    spring_damping : float
        Damping ratio of the rod-tip springs against the rod's mass.
    timestep : float or None
        Integration step, s; None: :meth:`Simulator.auto_timestep`. Rounded
        down so that a whole number of steps spans every sample interval.
    settle : float
        Time held at the start pose, at rest, before the motion starts, s: the
        springs take up the static load there instead of in the first samples.
    progress : bool
        Show a progress bar on a terminal.
    """

    force_controlled: tuple[str, ...] = PAPER_FORCE_CONTROLLED
    servo_stiffness: float = 1e9
    servo_damping: float = 1.0
    spring_damping: float = 1.0
    timestep: float | None = None
    settle: float = 0.2
    progress: bool = False

    def validate(self, mech: Mechanism, field: str = "verify") -> None:
        """Refuse options that do not fit ``mech``, naming the field.

        Raises
        ------
        ConfigError
            For an unknown or passive joint in ``force_controlled``, more than
            the redundancy forced, or a non-positive number.
        """
        actuators = mech.actuator_names
        for name in self.force_controlled:
            if name not in actuators:
                raise ConfigError(
                    f"{field}.force_controlled: {name!r} is not an actuator; "
                    f"expected some of {' '.join(actuators)}"
                )
        repeated = sorted({n for n in self.force_controlled if self.force_controlled.count(n) > 1})
        if repeated:
            raise ConfigError(
                f"{field}.force_controlled: {', '.join(repeated)} named more than once; "
                "expected each actuator at most once"
            )
        redundancy = len(actuators) - mech.coordinates.dimension
        if len(self.force_controlled) > redundancy:
            raise ConfigError(
                f"{field}.force_controlled: {list(self.force_controlled)} force-controls "
                f"{len(self.force_controlled)} axes; at most the redundancy ({redundancy}) can "
                "be, or the platform is not held in position"
            )
        rank = held_rank(mech, self.force_controlled)
        if rank < len(mech.coordinates.full_names):
            raise ConfigError(
                f"{field}.force_controlled: with {' '.join(self.force_controlled)} "
                f"force-controlled the position-held axes and the ground hold the platform in "
                f"only {rank} of its 6 directions (it would drift); expected a set such as "
                f"{' '.join(holding_set(mech)) or '() (every axis in position control)'}"
            )
        for pos in mech.positioners:
            for axis in pos.axes:
                if axis.mass < MIN_SIMULATED_MASS:
                    raise ConfigError(
                        f"mechanism.masses.{pos.joint_name(axis)}: {axis.mass} kg cannot be "
                        f"simulated; expected at least {MIN_SIMULATED_MASS} kg for every "
                        "carriage and rod in verify (the step would shrink without bound)"
                    )
        for key in ("servo_stiffness", "servo_damping", "spring_damping"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{field}.{key}: {value!r}; expected a finite number > 0")
        if self.timestep is not None and not (math.isfinite(self.timestep) and self.timestep > 0):
            raise ConfigError(f"{field}.timestep: {self.timestep!r}; expected a number > 0 s")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ConfigError(f"{field}.settle: {self.settle!r}; expected a number >= 0 s")

    @property
    def position_controlled_compliance(self) -> float:
        """1 / k_p, m/N: the compliance a position loop adds in series with its rod."""
        return 1.0 / self.servo_stiffness


@dataclass(frozen=True)
class SimulationResult:
    """What the simulation recorded at the trajectory's sample times.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times, s.
    drive : ndarray, shape (n, n_act)
        Actuator forces, N: the servo force of a position-controlled axis, the
        setpoint of a force-controlled one; in ``actuators`` order.
    joint_force : ndarray, shape (n, n_pos, 3)
        Force of each spherical joint on the platform (the tip springs), N.
    position : ndarray, shape (n, 3)
        Simulated O_t, m.
    rotation : ndarray, shape (n, 3, 3)
        Simulated platform orientation.
    joint_displacement : ndarray, shape (n, n_joints)
        Simulated joint readings, m, in joint-name order.
    actuators : tuple of str
        Actuator names.
    force_controlled : tuple of str
        The force-controlled ones.
    timestep : float
        Largest integration step used, s.
    steps : int
        Number of integration steps of the motion (the settling phase excluded).
    wall_time : float
        Seconds spent simulating.
    options : SimulationOptions
        The options of the run.
    positioners : tuple of str
        Name of each positioner (its index, ``"1"`` ...), in the order of
        ``joint_force``'s second axis; ``()`` when not recorded.
    """

    t: Array
    drive: Array
    joint_force: Array
    position: Array
    rotation: Array
    joint_displacement: Array
    actuators: tuple[str, ...]
    force_controlled: tuple[str, ...]
    timestep: float
    steps: int
    wall_time: float
    options: SimulationOptions = field(default_factory=SimulationOptions)
    positioners: tuple[str, ...] = ()

    @property
    def position_controlled(self) -> tuple[str, ...]:
        """Actuators in position control."""
        return tuple(a for a in self.actuators if a not in self.force_controlled)


def with_servo_compliance(mech: Mechanism, options: SimulationOptions) -> Mechanism:
    """``mech`` with the simulation's servo compliance on its position-controlled axes.

    `dc` on this mechanism is the deformation-compatible allocation of the
    simulated machine: rods in series with the position loops.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    options : SimulationOptions
        The servo modes and the position loops' stiffness k_p, N/m.

    Returns
    -------
    Mechanism
        A copy whose position-controlled actuators carry the servo compliance
        1/k_p, m/N, in series with their rods.
    """
    c = options.position_controlled_compliance
    return replace_axes(
        mech,
        **{
            name: {"servo_compliance": c}
            for name in mech.actuator_names
            if name not in options.force_controlled
        },
    )


def moved_mass(mech: Mechanism, name: str) -> float:
    """Mass a loop on joint ``name`` moves: its stack from that axis up, a platform share, kg."""
    p, k = mech.joints[mech.joint_index(name)]
    pos = mech.positioners[p]
    return sum(a.mass for a in pos.axes[k:]) + mech.platform.mass / len(mech.positioners)


def servo_damping_gain(mech: Mechanism, options: SimulationOptions, name: str) -> float:
    """k_v of the loop on ``name`` from the damping ratio and its moved mass, N·s/m."""
    kp, zeta = options.servo_stiffness, options.servo_damping
    return 2 * zeta * math.sqrt(kp * moved_mass(mech, name))


def tip_stiffness(mech: Mechanism, d_rod: Array) -> tuple[Array, Array]:
    """Tip spring stiffness across and along each rod, N/m, shape (n_pos,) each.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    d_rod : ndarray, shape (n_pos,)
        Rod joint displacements, m, in positioner order.

    Raises
    ------
    ConfigError
        If a rod is retracted below its guide.
    """
    lat, ax = [], []
    for p, pos in enumerate(mech.positioners):
        c_lat, c_ax = pos.rod.compliance(np.array([d_rod[p]]))
        lat.append(1.0 / c_lat[0])
        ax.append(1.0 / c_ax[0])
    return np.array(lat), np.array(ax)
