"""The mechanism as data: positioners, their prismatic axes, rods and the platform.

A positioner is a stack of prismatic axes from the ground up, each along a
global unit axis, ending in a rod that carries a spherical joint at a point of
the platform (MODEL.md §1). Directions that a positioner's stack lacks are
constrained: the spherical joint cannot move along them. This description is
general enough for other layouts; :mod:`dynamics.presets` holds the paper's.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from dynamics.friction import FrictionParams
from dynamics.frozen import ValueEquality, read_only
from dynamics.part_checks import (
    check_axis,
    check_inertia,
    check_number,
    check_rod,
    finite_array,
)
from dynamics.pose import Closure, PoseCoordinates
from posture_align.errors import ConfigError

#: Global unit axes by name (read-only).
UNIT = {
    "x": read_only(np.array([1.0, 0.0, 0.0])),
    "y": read_only(np.array([0.0, 1.0, 0.0])),
    "z": read_only(np.array([0.0, 0.0, 1.0])),
}
#: Index of a global axis by name.
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: A positioner name: letters, digits, ``_`` and ``-`` (it becomes part of joint,
#: column and file names), at most 32 characters.
POSITIONER_NAME = re.compile(r"[A-Za-z0-9_-]{1,32}")
#: Singular values of G below this fraction of the largest count as zero
#: (the rank test of :meth:`Mechanism.check_held`; G is O(1) in m).
RANK_RTOL = 1e-9
#: Layouts whose decomposition is remembered (:func:`_independent`, and those found
#: held by :meth:`Mechanism.check_held`); each memo is emptied when full. A study's
#: cases that differ in masses, friction, rods or the platform share a layout: each
#: machine's construction and holding check then cost no SVD.
LAYOUT_MEMO = 256
_SPLITS: dict[tuple[object, ...], tuple[str, ...]] = {}
_HELD: set[tuple[object, ...]] = set()


def _independent(closure: Closure, chosen: tuple[str, ...] | None) -> tuple[str, ...]:
    """``closure.split(chosen)``'s independent coordinates, remembered by geometry and choice.

    The split reads only the closure's arrays and constraints (the names are for its
    messages); a choice it refuses raises each time, never remembered.
    """
    key = (closure.origins.tobytes(), closure.anchors.tobytes(), closure.held, chosen)
    found = _SPLITS.get(key)
    if found is None:
        found = closure.split(chosen)[0]
        if len(_SPLITS) >= LAYOUT_MEMO:
            _SPLITS.clear()
        _SPLITS[key] = found
    return found


@dataclass(frozen=True)
class Axis:
    """One prismatic axis of a positioner.

    Attributes
    ----------
    direction : {"x", "y", "z"}
        Global axis it slides along.
    active : bool
        True for a motor-driven axis, False for a passive (follow-up) one.
    mass : float
        Mass of the carriage this axis moves, kg; for the top axis, the rod.
    friction : FrictionParams
        Friction model of the axis guide.
    servo_compliance : float
        Compliance of the axis's position loop, m/N, in series with the rod
        tip along this axis in `dc`. 0 (the default) holds the axis rigid, as
        MODEL.md §5 does; a forward simulation with PD servos of stiffness
        k_p is matched by 1 / k_p.
    """

    direction: str
    active: bool
    mass: float
    friction: FrictionParams = field(default_factory=FrictionParams)
    servo_compliance: float = 0.0


@dataclass(frozen=True)
class Rod:
    """The telescopic rod of a positioner as an elastic cantilever (MODEL.md §5).

    Attributes
    ----------
    E : float
        Young's modulus, Pa.
    A : float
        Cross-section area, m².
    I : float
        Second moment of area, m⁴.
    free_length : float
        Length above the guide at the home height, l_z^Fu, m.
    guide_span : float
        Guide span l_z^Fd, m.
    home_height : float
        Rod joint displacement d_iz at which ``free_length`` applies, m.
    cantilever_factor : float
        k in c_L = L_f³ / (k E I); 3 for a cantilever with a tip load.
    """

    E: float = 2.05e11
    A: float = 5.5e-3
    I: float = 4.0e-6  # noqa: E741 - the symbol of MODEL.md
    free_length: float = 0.3825
    guide_span: float = 0.308
    home_height: float = 1.000
    cantilever_factor: float = 3.0

    def compliance(
        self, d_rod: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Tip compliance across and along the rod.

        Parameters
        ----------
        d_rod : ndarray, shape (n,)
            Rod joint displacement d_iz, m.

        Returns
        -------
        c_lateral, c_axial : ndarray, shape (n,)
            c_L = L_f³ / (k E I) and c_A = (L_f + l_z^Fd) / (E A), m/N.
        """
        L_f = self.free_length + (d_rod - self.home_height)
        if np.any(L_f <= 0.0):
            k = int(np.argmax(L_f <= 0.0))
            raise ConfigError(
                f"rod free length L_f = {L_f[k]:.6g} m at sample {k} is not positive; "
                "the rod is retracted below its guide (check the strokes)"
            )
        c_lateral = L_f**3 / (self.cantilever_factor * self.E * self.I)
        c_axial = (L_f + self.guide_span) / (self.E * self.A)
        return c_lateral, c_axial


@dataclass(frozen=True, eq=False)
class Positioner(ValueEquality):
    """A numerically controlled positioner.

    Attributes
    ----------
    name : str
        Positioner name (letters, digits, ``_``, ``-``): joint names are the
        name followed by the direction (``"3x"``, ``"Az"``), force components
        ``F`` + joint name (``"F3x"``). The paper's machine uses ``"1"`` .. ``"4"``.
    axes : tuple of Axis
        Prismatic axes from the ground up, at least one, each global direction
        at most once; the last one carries the rod.
    origin : ndarray, shape (3,)
        Joint-zero position O_i in the global frame, m.
    anchor : ndarray, shape (3,)
        Spherical joint centre λ_i in the platform frame, m.
    rod : Rod
        Elastic data of the rod.

    ``origin`` and ``anchor`` are stored as read-only float64 copies; equality
    compares every field by value.

    Raises
    ------
    ConfigError
        On construction, for a name that is not plain, no axis, a direction
        that is not x, y or z, a direction twice in the stack, or an array of
        the wrong shape; the message names the positioner.
    """

    name: str
    axes: tuple[Axis, ...]
    origin: NDArray[np.float64]
    anchor: NDArray[np.float64]
    rod: Rod = field(default_factory=Rod)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not POSITIONER_NAME.fullmatch(self.name):
            raise ConfigError(
                f"mechanism.positioners: name {self.name!r}; expected 1 to 32 letters, "
                "digits, '_' or '-' (it becomes part of joint and file names)"
            )
        where = f"mechanism.positioners.{self.name}"
        object.__setattr__(self, "axes", tuple(self.axes))
        if not self.axes:
            raise ConfigError(f"{where}.axes: empty; expected at least one axis")
        seen: list[str] = []
        for axis in self.axes:
            if axis.direction not in AXIS_INDEX:
                raise ConfigError(
                    f"{where}.axes: direction {axis.direction!r}; expected 'x', 'y' or 'z'"
                )
            if axis.direction in seen:
                raise ConfigError(
                    f"{where}.axes: direction {axis.direction!r} twice in one stack "
                    f"({' '.join(a.direction for a in self.axes)}); expected each of "
                    "x, y, z at most once"
                )
            seen.append(axis.direction)
        for k, axis in enumerate(self.axes):
            check_axis(axis, f"{where}.axes[{k}]")
        check_rod(self.rod, f"{where}.rod")
        for name in ("origin", "anchor"):
            value = finite_array(getattr(self, name), (3,), f"{where}.{name}")
            object.__setattr__(self, name, value)

    def joint_name(self, axis: Axis) -> str:
        """Name of an axis of this positioner, e.g. ``"3x"``."""
        return f"{self.name}{axis.direction}"

    @property
    def constrained(self) -> tuple[str, ...]:
        """Global directions the spherical joint cannot move along."""
        have = {a.direction for a in self.axes}
        return tuple(d for d in "xyz" if d not in have)


@dataclass(frozen=True, eq=False)
class Platform(ValueEquality):
    """The moving platform (bracket with the panel).

    Attributes
    ----------
    mass : float
        m_t, kg.
    com : ndarray, shape (3,)
        Centre of mass c in the platform frame, m.
    inertia : ndarray, shape (3, 3)
        Inertia about the centre of mass in the platform frame, kg·m².

    The arrays are stored as read-only float64 copies; equality compares by
    value.
    """

    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]

    def __post_init__(self) -> None:
        check_number(self.mass, "mechanism.platform.mass", "kg")
        object.__setattr__(self, "com", finite_array(self.com, (3,), "mechanism.platform.com"))
        inertia = finite_array(self.inertia, (3, 3), "mechanism.platform.inertia")
        check_inertia(inertia)
        object.__setattr__(self, "inertia", inertia)


@dataclass(frozen=True, eq=False)
class Mechanism(ValueEquality):
    """A posture alignment mechanism: positioners carrying one platform.

    Attributes
    ----------
    positioners : tuple of Positioner
        The positioners, at least one, with distinct names, in the machine's
        order (the paper's: 1, 2, 3, 4). This order is the order of the joints
        and of the force components.
    platform : Platform
        The moving platform.
    gravity : float
        Magnitude of gravity along −z, m/s².
    external_force : ndarray, shape (3,)
        Force at O_t in the global frame, N (drilling/riveting load).
    external_moment : ndarray, shape (3,)
        Free moment in the global frame, N·m.
    coordinates : PoseCoordinates
        The independent pose coordinates of a trajectory on this machine
        (MODEL.md §8). By default the closure's default choice
        (:meth:`~dynamics.closure.Closure.split`: the paper's machine gets
        z, alpha, beta, a 6-DOF one all six), marked ``derived`` so that a
        machine built from this one by :func:`dataclasses.replace` chooses
        anew; a given choice is validated against the layout and kept.

    Every array, here and in the parts, is a read-only float64 copy, so the
    cached derived values (:attr:`origins`, :attr:`joints`, ...) cannot go
    stale; :func:`dataclasses.replace` builds a new mechanism. Equality
    compares every field by value.

    Raises
    ------
    ConfigError
        On construction, for an array of the wrong shape, no positioner, two
        positioners of the same name, or coordinates that do not fit the
        layout (:meth:`~dynamics.closure.Closure.split`: their number is not the
        DOF, J_d is singular for them, or the constraints are dependent).
        Whether the platform is held is checked by :meth:`check_held` (a case
        does it when it builds the machine).
    """

    positioners: tuple[Positioner, ...]
    platform: Platform
    gravity: float = 9.8
    external_force: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    external_moment: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    coordinates: PoseCoordinates = field(default_factory=lambda: PoseCoordinates((), True))

    def __post_init__(self) -> None:
        object.__setattr__(self, "positioners", tuple(self.positioners))
        for name in ("external_force", "external_moment"):
            value = finite_array(getattr(self, name), (3,), f"mechanism.{name}")
            object.__setattr__(self, name, value)
        if not self.positioners:
            raise ConfigError("mechanism.positioners: empty; expected at least one positioner")
        names = [pos.name for pos in self.positioners]
        folded = [n.casefold() for n in names]
        twice = [n for k, n in enumerate(names) if n.casefold() in folded[:k]]
        if twice:
            first = names[folded.index(twice[0].casefold())]
            raise ConfigError(
                f"mechanism.positioners: name {twice[0]!r} occurs twice"
                + ("" if first == twice[0] else f" (as {first!r}: letter case aside)")
                + "; expected distinct positioner names, also regardless of letter case (they "
                f"name the columns of a measured log, read without it) (given: {' '.join(names)})"
            )
        check_number(self.gravity, "mechanism.gravity", "m/s²", strict=False)
        chosen = None if self.coordinates.derived else self.coordinates.names
        independent = _independent(self.closure, chosen)
        object.__setattr__(self, "coordinates", PoseCoordinates(independent, chosen is None))

    @cached_property
    def joints(self) -> tuple[tuple[int, int], ...]:
        """(positioner position, axis position in its stack) per joint, in joint order.

        Joint order: positioners in the machine's order, then, within one,
        the global directions x, y, z (not the stack order: MODEL.md §1 lists
        3x before 3y while positioner 3's stack is y, x, z). Never by the
        text of the name, which would put ``10z`` before ``2x``.
        """
        return tuple(
            (p, k)
            for p, pos in enumerate(self.positioners)
            for k in sorted(range(len(pos.axes)), key=lambda k: AXIS_INDEX[pos.axes[k].direction])
        )

    def _name(self, p: int, k: int) -> str:
        pos = self.positioners[p]
        return pos.joint_name(pos.axes[k])

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, e.g. ``("1z", "2x", ...)``: positioner, then direction."""
        return tuple(self._name(p, k) for p, k in self.joints)

    @cached_property
    def actuator_names(self) -> tuple[str, ...]:
        """Names of the active joints, in joint-name order."""
        return tuple(
            n
            for n, (p, k) in zip(self.joint_names, self.joints, strict=True)
            if self.positioners[p].axes[k].active
        )

    @cached_property
    def active_mask(self) -> NDArray[np.bool_]:
        """Shape (n_joints,): True where the joint is active."""
        return read_only(np.array([self.positioners[p].axes[k].active for p, k in self.joints]))

    @cached_property
    def joint_direction(self) -> NDArray[np.intp]:
        """Shape (n_joints,): global axis index (0, 1, 2) of each joint."""
        return read_only(
            np.array([AXIS_INDEX[self.positioners[p].axes[k].direction] for p, k in self.joints])
        )

    @cached_property
    def joint_positioner(self) -> NDArray[np.intp]:
        """Shape (n_joints,): position of each joint's positioner in ``positioners``."""
        return read_only(np.array([p for p, _ in self.joints]))

    @cached_property
    def components(self) -> tuple[tuple[int, int], ...]:
        """(positioner position, global axis) of the unknown spherical-joint force components.

        Every component of F_i except those along passive axes, whose value is
        fixed by friction and carriage inertia (MODEL.md §4).
        """
        out = []
        for p, pos in enumerate(self.positioners):
            passive = {AXIS_INDEX[a.direction] for a in pos.axes if not a.active}
            out += [(p, e) for e in range(3) if e not in passive]
        return tuple(out)

    @cached_property
    def component_names(self) -> tuple[str, ...]:
        """Names of the unknown components, e.g. ``("F1x", ..., "F4z")``."""
        return tuple(f"F{self.positioners[p].name}{'xyz'[e]}" for p, e in self.components)

    # ------------------------------------------------------------- mobility

    @property
    def positioner_names(self) -> tuple[str, ...]:
        """The positioners' names, in the machine's order."""
        return tuple(pos.name for pos in self.positioners)

    @property
    def n_constraints(self) -> int:
        """c: the closure constraints, one per direction a stack lacks (MODEL.md §8)."""
        return sum(len(pos.constrained) for pos in self.positioners)

    @property
    def dof(self) -> int:
        """Degrees of freedom of the platform, 6 − c (construction checks the c independent)."""
        return 6 - self.n_constraints

    @property
    def n_unknowns(self) -> int:
        """m: the unknown spherical-joint force components (:attr:`components`)."""
        return len(self.components)

    @property
    def redundancy(self) -> int:
        """The redundancy r = m − 6: the dimension of the family of joint forces (MODEL.md §8)."""
        return self.n_unknowns - 6

    def mobility(self) -> str:
        """One line for a reader: DOF, independent coordinates, actuators, redundancy.

        E.g. ``"3 DOF (6 - 3 constraints); coordinates z alpha beta; 5 actuators
        1z 2x 2z 3z 4z; 8 unknown force components; redundancy r = 2"``.
        """
        return (
            f"{self.dof} DOF (6 - {self.n_constraints} constraints); "
            f"coordinates {' '.join(self.coordinates.names)}; "
            f"{len(self.actuator_names)} actuators "
            f"{' '.join(self.actuator_names)}; {self.n_unknowns} unknown force components; "
            f"redundancy r = {self.redundancy}"
        )

    def home_wrench_matrix(self) -> NDArray[np.float64]:
        """G at the home orientation, shape (6, m): columns [e; λ_i × e] (platform frame, O_t).

        The columns of :attr:`components`; with R = I the spherical-joint
        centres are the λ_i. Its rank is the number of wrench directions the
        unknown components can hold (:meth:`check_held`).
        """
        G = np.zeros((6, self.n_unknowns))
        for k, (p, e) in enumerate(self.components):
            unit = UNIT["xyz"[e]]
            G[:3, k] = unit
            G[3:, k] = np.cross(self.anchors[p], unit)
        return G

    def check_held(self) -> None:
        """Refuse a layout whose platform is not held in every direction (MODEL.md §8).

        The unknown components must span all six wrench directions: G of
        :meth:`home_wrench_matrix` has rank 6. A left null vector (u_F, u_M)
        of G is a small platform motion (translation u_F, rotation u_M about
        O_t) that no unknown component resists, i.e. a free direction.

        Raises
        ------
        ConfigError
            Naming the free direction(s): a translation along x, y or z (with
            the passive axes that leave it free), a rotation about one of them,
            or the motion's six numbers.
        """
        key = (self.anchors.tobytes(), self.components)  # all that G is made of
        if key in _HELD:
            return
        G = self.home_wrench_matrix()
        U, s, _ = np.linalg.svd(G, full_matrices=True)
        scale = s.max() if s.size else 1.0
        rank = int(np.sum(s > RANK_RTOL * scale))
        if rank == 6:
            if len(_HELD) >= LAYOUT_MEMO:
                _HELD.clear()
            _HELD.add(key)
            return
        null = U[:, rank:]  # orthonormal basis of the free motions
        free = []
        for k in range(6):
            unit = np.eye(6)[k]
            if np.linalg.norm(unit - null @ (null.T @ unit)) < 1e-9:
                free.append(k)
        found = len(free)
        causes = []
        for k in free:
            d = "xyz"[k % 3]
            if k < 3:
                passive = [
                    pos.joint_name(a)
                    for pos in self.positioners
                    for a in pos.axes
                    if a.direction == d and not a.active
                ]
                causes.append(
                    f"every {d} axis is passive ({' '.join(passive)}): nothing holds the "
                    f"platform along {d}"
                )
            else:
                causes.append(f"nothing holds the platform in rotation about {d} (through O_t)")
        if found < 6 - rank:
            # the free motions not along a unit direction: one of them, for the message
            basis = np.eye(6)[:, free]
            residual = null - basis @ (basis.T @ null)
            v = np.linalg.svd(residual)[0][:, 0]
            v = v / v[np.argmax(np.abs(v))]
            more = 6 - rank - found
            causes.append(
                f"nothing holds the platform in {more} "
                f"{'motion' if more == 1 else 'independent motions'}, e.g. "
                f"translation {np.round(v[:3], 6).tolist()} with rotation "
                f"{np.round(v[3:], 6).tolist()} about O_t"
            )
        raise ConfigError(
            f"mechanism: the platform is not held: {'; '.join(causes)}. The unknown force "
            f"components {' '.join(self.component_names)} hold {rank} of the 6 wrench "
            "directions; expected 6 (drive or constrain the free direction)"
        )

    @cached_property
    def origins(self) -> NDArray[np.float64]:
        """Shape (n_positioners, 3): O_i in the global frame, m."""
        return read_only(np.array([p.origin for p in self.positioners], dtype=float))

    @cached_property
    def anchors(self) -> NDArray[np.float64]:
        """Shape (n_positioners, 3): λ_i in the platform frame, m."""
        return read_only(np.array([p.anchor for p in self.positioners], dtype=float))

    @cached_property
    def closure(self) -> Closure:
        """The constraints (S_p − O_p)·e = 0 along the directions stacks lack (MODEL.md §8)."""
        held = tuple(
            (p, AXIS_INDEX[d]) for p, pos in enumerate(self.positioners) for d in pos.constrained
        )
        return Closure(self.origins, self.anchors, held, self.positioner_names)

    @property
    def gravity_vector(self) -> NDArray[np.float64]:
        """Shape (3,): g in the global frame, m/s²."""
        return np.array([0.0, 0.0, -self.gravity])

    def joint_index(self, name: str) -> int:
        """Position of a joint in :attr:`joint_names`."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ConfigError(
                f"unknown joint {name!r}; the joints are {' '.join(self.joint_names)}"
            ) from None


def replace_axes(mech: Mechanism, **changes_by_joint: Mapping[str, object]) -> Mechanism:
    """A copy of ``mech`` with fields of some axes replaced, keyed by joint name.

    Example: ``replace_axes(m, **{"3x": {"mass": 80.0}})``.
    """
    positioners = []
    for pos in mech.positioners:
        axes = tuple(
            replace(a, **changes_by_joint.get(pos.joint_name(a), {}))  # type: ignore[arg-type]
            for a in pos.axes
        )
        positioners.append(replace(pos, axes=axes))
    return replace(mech, positioners=tuple(positioners))


def without_friction(mech: Mechanism) -> Mechanism:
    """A copy of ``mech`` with friction ``none`` on every axis."""
    return replace_axes(mech, **{n: {"friction": FrictionParams()} for n in mech.joint_names})
