"""From a validated case configuration to the objects the library computes with."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.friction import FrictionParams
from dynamics.limits import Limits
from dynamics.mechanism import Axis, Mechanism, Platform, Positioner, Rod
from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates
from dynamics.presets import default_friction, preset
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError
from studies.case_motion import build_trajectory
from studies.config import (
    CaseConfig,
    FrictionAxisConfig,
    MechanismConfig,
    PositionerConfig,
)
from studies.memo import BuiltMemo, canonical
from studies.sanity import first_time

if TYPE_CHECKING:
    from allocation.options import MethodOptions


@dataclass(frozen=True)
class Case:
    """Everything one run needs.

    Attributes
    ----------
    name : str
        Case name (from the config, or the file's stem).
    mechanism : Mechanism
        The machine.
    motion : Trajectory or None
        The motion; None for a case without ``[trajectory]`` on a machine whose
        coordinates are not the paper's (a planning case: ``[path]`` or
        ``[plan]`` poses give its motion), see :attr:`trajectory`.
    method : str
        Allocation strategy.
    options : MethodOptions
        Typed options of the strategy (:mod:`allocation.options`; also a
        read-only mapping of its fields).
    limits : Limits
        Limits per joint and actuator.
    friction_tol : float
        Fixed-point tolerance, N.
    max_iter : int
        Fixed-point iteration cap.
    config : CaseConfig
        The validated configuration (for provenance).
    notes : tuple of str
        What building it found worth telling the user, not an error (a CSV
        motion's rate columns not used or not fitting its positions); said
        once by the command or study that loads it (:func:`studies.sanity.note_case`).
    """

    name: str
    mechanism: Mechanism
    motion: Trajectory | None
    method: str
    options: MethodOptions
    limits: Limits
    friction_tol: float
    max_iter: int
    config: CaseConfig
    notes: tuple[str, ...] = ()

    @property
    def trajectory(self) -> Trajectory:
        """The case's motion (:attr:`motion`).

        Raises
        ------
        ConfigError
            For a case without one: no ``[trajectory]`` on a machine whose
            coordinates are not z, alpha, beta (the built-in paper motion's),
            or one built with ``motion=False`` (:func:`build_case`).
        """
        if self.motion is None and (
            "trajectory" in self.config.model_fields_set
            or self.mechanism.coordinates.names == Z_ALPHA_BETA.names
        ):
            raise ConfigError(
                "trajectory: not built: the case was loaded with motion=False (as plan loads "
                "it, which does not run it); load it again with motion=True to run its motion"
            )
        if self.motion is None:
            raise ConfigError(
                "trajectory: required here; this machine's coordinates are "
                f"{' '.join(self.mechanism.coordinates.names)} and the built-in paper motion "
                "(the default [trajectory]) is in z alpha beta: give [trajectory] kind = "
                "'expression' with an expression of t for each coordinate, or kind = 'csv'"
            )
        return self.motion


#: The machines built, by :func:`canonical` mechanism configuration (:func:`build_mechanism`).
MACHINES = BuiltMemo(64)


def _set(obj: Any, changes: dict[str, Any]) -> Any:
    """``obj`` with the values given (not None) replaced; ``obj`` itself when there are none."""
    given = {k: v for k, v in changes.items() if v is not None}
    return replace(obj, **given) if given else obj


def _friction_changes(cfg: FrictionAxisConfig) -> dict[str, Any]:
    return {k: v for k, v in cfg.model_dump().items() if k != "axes" and v is not None}


def _friction(base: FrictionParams, changes: dict[str, Any], field: str) -> FrictionParams:
    """``base`` with ``changes``, validated, kept: a study's cases all ask for the same few."""
    if not changes:
        return base
    key = (repr(base), repr(sorted(changes.items())), field)  # repr: -0.0 is not 0.0
    params = _FRICTIONS.get(key)
    if params is None:
        params = replace(base, **changes)
        params.validate(field)
        if len(_FRICTIONS) >= 256:
            _FRICTIONS.clear()
        _FRICTIONS[key] = params
    return params


#: The friction sets made by :func:`_friction`, by their inputs (frozen values, shared).
_FRICTIONS: dict[tuple[str, str, str], FrictionParams] = {}


def layout_positioners(items: list[PositionerConfig]) -> tuple[Positioner, ...]:
    """The positioners of a written-out layout (``[[mechanism.positioners]]``, MODEL.md §8).

    Every axis takes the presets' friction by activity and role (rod or carriage)
    (:func:`dynamics.presets.default_friction`), every rod key not given the
    paper's value (:class:`dynamics.mechanism.Rod`).

    Raises
    ------
    ConfigError
        Naming the positioner, for a direction twice in one stack.
    """
    out = []
    for item in items:
        top = len(item.axes) - 1
        axes = tuple(
            Axis(a.direction, a.active, a.mass, default_friction(a.active, rod=k == top))
            for k, a in enumerate(item.axes)
        )
        out.append(
            Positioner(
                name=item.name,
                axes=axes,
                origin=np.asarray(item.origin, float),
                anchor=np.asarray(item.anchor, float),
                rod=_set(Rod(), item.rod.model_dump()),
            )
        )
    return tuple(out)


def build_mechanism(cfg: MechanismConfig) -> Mechanism:
    """The preset, or the layout written out, with every configured value applied.

    Given ``positioners`` replace the preset's; platform keys not given keep
    the preset's. The machine is checked to hold its platform
    (:meth:`Mechanism.check_held`). It is built once per distinct
    configuration in a process and then shared (:data:`MACHINES`): a
    :class:`~dynamics.mechanism.Mechanism` is immutable.

    Raises
    ------
    ConfigError
        Naming the field: an unknown joint, actuator or positioner, a bad mass,
        compliance, friction or inertia, a platform not held, bad coordinates.
    """

    def build() -> Mechanism:  # logged once per distinct mobility, not per case of a study
        made = _build_mechanism(cfg)
        log = logging.getLogger(__name__)
        if log.isEnabledFor(logging.INFO):
            line = f"machine: {made.mobility()}"
            if first_time(line):  # a 10⁴-case tolerance study: one line, not 10⁴
                log.info("%s", line)
        return made

    built: Mechanism = MACHINES.get(canonical(cfg), build)
    return built


def _build_mechanism(cfg: MechanismConfig) -> Mechanism:
    mech = preset(cfg.preset)
    if cfg.positioners is not None:
        # the layout's own default coordinates (MODEL.md §8), not the preset's
        mech = replace(
            mech,
            positioners=layout_positioners(cfg.positioners),
            coordinates=PoseCoordinates((), derived=True),
        )
    names = mech.joint_names
    for table, keys in (
        ("mechanism.masses", cfg.masses),
        ("mechanism.friction.axes", cfg.friction.axes),
    ):
        for key in keys:
            if key not in names:
                raise ConfigError(
                    f"{table}.{key}: unknown joint; the joints are {' '.join(names)}"
                )
    for key, value in cfg.servo_compliance.items():
        if key not in mech.actuator_names:
            raise ConfigError(
                f"mechanism.servo_compliance.{key}: not an actuator; the actuators are "
                f"{' '.join(mech.actuator_names)}"
            )
        if not value >= 0.0:
            raise ConfigError(
                f"mechanism.servo_compliance.{key}: expected a compliance >= 0 m/N, got {value}"
            )
    rod_ids = mech.positioner_names
    for key in cfg.rods.per_rod:
        if key not in rod_ids:
            raise ConfigError(
                f"mechanism.rods.{key}: unknown positioner; known: {' '.join(rod_ids)}"
            )
    all_rods = {k: v for k, v in cfg.rods.model_dump().items() if k != "per_rod"}
    every_axis = _friction_changes(cfg.friction)
    positioners = []
    for pos in mech.positioners:  # a part nothing changes is kept as it is
        rod = _set(pos.rod, all_rods)
        if pos.name in cfg.rods.per_rod:
            rod = _set(rod, cfg.rods.per_rod[pos.name].model_dump())
        axes = []
        for axis in pos.axes:
            name = pos.joint_name(axis)
            fr = _friction(axis.friction, every_axis, "mechanism.friction")
            if name in cfg.friction.axes:
                field = f"mechanism.friction.axes.{name}"
                fr = _friction(fr, _friction_changes(cfg.friction.axes[name]), field)
            mass = cfg.masses.get(name, axis.mass)
            if not mass >= 0.0:
                raise ConfigError(f"mechanism.masses.{name}: expected a mass >= 0 kg, got {mass}")
            if fr is axis.friction and name not in cfg.masses and name not in cfg.servo_compliance:
                axes.append(axis)
                continue
            servo = cfg.servo_compliance.get(name, axis.servo_compliance)
            axes.append(replace(axis, friction=fr, mass=mass, servo_compliance=servo))
        same = rod is pos.rod and all(a is b for a, b in zip(axes, pos.axes, strict=True))
        positioners.append(pos if same else replace(pos, rod=rod, axes=tuple(axes)))
    pc = cfg.platform
    inertia = mech.platform.inertia  # the preset's: a rigid body's
    if pc.inertia is not None:
        inertia = np.asarray(pc.inertia, float)
        inertia = np.diag(inertia) if inertia.shape == (3,) else inertia
    platform = Platform(
        mass=mech.platform.mass if pc.mass is None else pc.mass,
        com=mech.platform.com if pc.com is None else np.asarray(pc.com, float),
        inertia=inertia,
    )
    built = replace(
        mech,
        positioners=tuple(positioners),
        platform=platform,
        gravity=mech.gravity if cfg.gravity is None else cfg.gravity,
        external_force=np.asarray(cfg.external.force, float),
        external_moment=np.asarray(cfg.external.moment, float),
    )
    built.check_held()
    if cfg.coordinates is not None:
        built = with_coordinates(built, cfg.coordinates)
    return built


def with_coordinates(mech: Mechanism, names: list[str]) -> Mechanism:
    """The machine with ``[mechanism] coordinates`` as its independent coordinates.

    Raises
    ------
    ConfigError
        ``mechanism.coordinates: ...`` for names that are not pose coordinates,
        a number other than the machine's DOF, or a choice the closure cannot
        solve for (MODEL.md §8).
    """
    field = "mechanism.coordinates"
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(
            f"{field}: {' '.join(names)} names {' '.join(twice)} twice; expected "
            f"{mech.dof} distinct coordinates of x y z alpha beta gamma "
            f"(by default {' '.join(mech.coordinates.names)})"
        )
    if len(names) != mech.dof:
        raise ConfigError(
            f"{field}: {' '.join(names)} are {len(names)}; this machine has {mech.dof} DOF "
            f"(6 - {mech.n_constraints} constraints): name {mech.dof} of x y z alpha beta "
            f"gamma (by default {' '.join(mech.coordinates.names)})"
        )
    try:
        built = replace(mech, coordinates=PoseCoordinates(tuple(names)))
    except ConfigError as exc:
        message = str(exc).removeprefix("coordinates: ").removeprefix("mechanism: ")
        raise ConfigError(f"{field}: {message}") from None
    return built


def build_limits(cfg: CaseConfig, mech: Mechanism) -> Limits:
    """Default limits with the configured ones applied."""
    lim = Limits.defaults(mech)
    lc = cfg.limits
    stroke, vel, acc, drive = (
        lim.stroke.copy(),
        lim.velocity.copy(),
        lim.acceleration.copy(),
        lim.drive.copy(),
    )
    problems = []  # every bad entry at once, one line each
    for table, values, names, target in (
        ("stroke", lc.stroke, mech.joint_names, stroke),
        ("velocity", lc.velocity, mech.joint_names, vel),
        ("acceleration", lc.acceleration, mech.joint_names, acc),
        ("drive", lc.drive, mech.actuator_names, drive),
    ):
        for key, value in values.items():
            if key not in names:
                what = "actuator" if table == "drive" else "joint"
                if table == "drive" and key in mech.joint_names:
                    problems.append(
                        f"limits.drive.{key}: {key} is a passive axis (no drive to bound); "
                        f"actuators: {' '.join(names)}"
                    )
                else:
                    problems.append(
                        f"limits.{table}.{key}: unknown {what}; known: {' '.join(names)}"
                    )
                continue
            arr = np.asarray(value, float)
            if arr.ndim == 1 and not arr[0] < arr[1]:
                problems.append(
                    f"limits.{table}.{key}: expected [lower, upper] with "
                    f"lower < upper, got {arr.tolist()}"
                )
            elif arr.ndim == 0 and not arr > 0:
                problems.append(f"limits.{table}.{key}: expected a bound > 0, got {value}")
            else:
                target[names.index(key)] = arr
    if problems:
        raise ConfigError("\n".join(problems))
    return Limits(
        stroke=stroke,
        velocity=vel,
        acceleration=acc,
        drive=drive,
        internal_force=lim.internal_force if lc.internal_force is None else lc.internal_force,
    )


def build_case(
    cfg: CaseConfig,
    base_dir: Path | None = None,
    name: str = "case",
    motion: bool = True,
    compare_file: bool = True,
) -> Case:
    """Turn a validated configuration into a :class:`Case`.

    Every independent problem is reported at once, one line each: the method,
    the machine, and — when the machine could be built — its limits, its
    trajectory and the allocation's options. ``motion=False`` leaves the
    trajectory unbuilt (:attr:`Case.motion` None): for a command that does
    not run it (``plan``, whose motion is its ``[path]`` or poses; a
    ``[trajectory]`` replaying the plan's own output may not exist yet).
    ``compare_file=False`` does not compare a CSV motion's dependent
    coordinates with the machine's closure (a study's cases after its first:
    parts whose geometry is drawn would each be told of their own gap).

    Raises
    ------
    ConfigError
        One line per problem, each naming its field.
    """
    from allocation import check_method

    problems: list[str] = []

    def attempt(build: Callable[[], Any]) -> Any:
        try:
            return build()
        except ConfigError as exc:
            problems.extend(str(exc).splitlines())
            return None

    method_ok = attempt(lambda: check_method(cfg.allocation.method)) is not None
    mech = attempt(lambda: build_mechanism(cfg.mechanism))
    limits = traj = options = None
    notes: list[str] = []
    if mech is not None:
        limits = attempt(lambda: build_limits(cfg, mech))  # the machine's keys, then the motion's
        # no [trajectory] written on a machine the paper's motion does not fit: none (plan only)
        written = "trajectory" in cfg.model_fields_set
        if motion and (written or mech.coordinates.names == Z_ALPHA_BETA.names):
            traj = attempt(
                lambda: build_trajectory(
                    cfg.trajectory,
                    base_dir or Path.cwd(),
                    mech.coordinates,
                    len(mech.joint_names),
                    notes,
                    mech.closure if compare_file else None,
                )
            )
        if limits is not None and method_ok:
            options = attempt(lambda: allocation_options(cfg, limits, cfg.allocation.method))
    if problems or mech is None or limits is None or options is None:
        raise ConfigError("\n".join(problems))
    return Case(
        name=cfg.name or name,
        mechanism=mech,
        motion=traj,
        method=cfg.allocation.method,
        options=options,
        limits=limits,
        friction_tol=cfg.dynamics.friction_tol,
        max_iter=cfg.dynamics.max_iter,
        config=cfg,
        notes=tuple(notes),
    )


def allocation_options(
    cfg: CaseConfig, limits: Limits, method: str, **extra: Any
) -> MethodOptions:
    """The typed options of ``method``: the case's limits and the [allocation] keys it reads.

    Which ``[allocation]`` keys go is :func:`studies.allocation_keys.allocation_keys`'s
    rule: every key set for the configured method, even one it does not read,
    so that it is refused by name (``allocation.<key>: not an option of
    ...``); when another method is chosen (on the command line, in a
    comparison) only the keys it reads.

    Parameters
    ----------
    cfg : CaseConfig
        The validated case.
    limits : Limits
        Its limits (``drive_bounds`` and ``internal_force`` come from them).
    method : str
        The allocation method.
    **extra
        Further options (``rule="center"``), always passed on.

    Returns
    -------
    MethodOptions
        E.g. :class:`allocation.QpOptions` for ``qp``.

    Raises
    ------
    ConfigError
        For an unknown method or an option it does not read, naming the field.
    """
    from allocation import OPTIONS, options_for
    from studies.allocation_keys import allocation_keys

    bounds = {"drive_bounds": limits.drive, "internal_force": limits.internal_force}
    chosen = {k: v for k, v in bounds.items() if k in OPTIONS.get(method, ())}
    chosen.update(allocation_keys(cfg.allocation.model_dump(), method))
    return options_for(method, {**chosen, **extra})


__all__ = [
    "Case",
    "allocation_options",
    "build_case",
    "build_limits",
    "build_mechanism",
    "layout_positioners",
    "build_trajectory",
]
