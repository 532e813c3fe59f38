"""The options of the limit-aware allocations resolved against a problem.

:mod:`allocation.options` holds the typed options (``QpOptions``,
``MinmaxOptions``, ``PolygonOptions``); what depends on the problem is
resolved and validated here. Every error is a
:class:`~posture_align.errors.ConfigError` naming the field
(``limits.drive``, ``limits.internal_force``, ``allocation.<option>``), the
value and what was expected.

Resolved here
-------------
drive_bounds : array_like, shape (n_act, 2), or mapping of actuator name to [lower, upper]
    Driving-force bounds, N, in ``problem.actuator_names`` order. Actuators a
    mapping does not name keep the problem's default
    (``AllocationProblem.default_drive_bounds``, which the Newton–Euler driver
    fills from :func:`dynamics.limits.default_drive_bounds`, by axis
    direction); a problem without defaults needs every bound given.
internal_force : float
    Bound r on ‖f_int‖₂, N, finite and > 0. Default the problem's
    ``default_internal_force``.
f_ref : {"dc", "mp"} or array_like, shape (n, m) or (m,)
    Reference joint forces, N.
scale : array_like, shape (n_act,), or mapping of actuator name to scale
    Scales s_k of ``minmax`` (and ``polygon``'s minmax rule), N, one for both
    signs of a drive. Default the bound on the side the drive is on: s⁺_k =
    ub_k for a drive ≥ 0 and s⁻_k = −lb_k for one < 0 (:class:`DriveScales`),
    so that a scaled drive of 1 is a drive at its bound on either side; a
    side whose bound is not beyond 0 (ub_k ≤ 0, lb_k ≥ 0: the drive never
    has that sign) takes max(|lb_k|, |ub_k|), and a drive held at 0 ([0, 0])
    1 N (its scaled drive is 0 whatever the scale).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import dc, mp
from allocation.options import MethodOptions
from allocation.problem import AllocationProblem
from posture_align.errors import ConfigError

Array = NDArray[np.float64]


def option(
    options: MethodOptions | Mapping[str, Any] | None, name: str, default: Any = None
) -> Any:
    """The option ``name`` of an options object or a mapping (``default`` if absent)."""
    if options is None:
        return default
    if isinstance(options, Mapping):
        return options.get(name, default)
    return getattr(options, name, default)


@dataclass(frozen=True)
class Bounds:
    """Driving-force and internal-force bounds.

    Attributes
    ----------
    lower, upper : ndarray, shape (n_act,)
        Bounds lb ≤ drive ≤ ub per actuator, N.
    internal_force : float
        Bound r on ‖f_int‖₂, N.
    actuator_names : tuple of str
        Names of the actuators, in the order of the arrays.
    """

    lower: Array
    upper: Array
    internal_force: float
    actuator_names: tuple[str, ...]


def per_actuator(
    field: str,
    raw: Any,
    names: tuple[str, ...],
    default: Array,
    entry: Callable[[str, Any], Any],
    what: str,
) -> Array:
    """An option given per actuator: a mapping by name over ``default``, or a full array.

    Parameters
    ----------
    field : str
        The option's name in messages (``limits.drive``).
    raw : mapping, array_like or None
        As given; None keeps ``default``.
    names : tuple of str
        Actuator names, in the order of the rows.
    default : ndarray, shape (n_act, ...)
        Values for the actuators a mapping does not name.
    entry : callable
        ``entry(field_of_one, value)`` converts one actuator's value or raises.
    what : str
        What one actuator's value is, for the shape message.

    Returns
    -------
    ndarray, shape of ``default``
    """
    out = default.copy()
    if raw is None:
        return out
    if isinstance(raw, Mapping):
        for name, value in raw.items():
            if name not in names:
                raise ConfigError(f"{field}.{name}: unknown actuator; known: {' '.join(names)}")
            out[names.index(name)] = entry(f"{field}.{name}", value)
        return out
    try:
        arr = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.shape != default.shape:
        raise ConfigError(
            f"{field}: expected shape {default.shape}, {what} for each of {' '.join(names)}; "
            f"got {raw!r}"
        )
    return arr


def _scale(field: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{field}: expected a scale > 0 in N, got {value!r}") from None


def _pair(field: str, value: Any) -> Array:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ConfigError(f"{field}: expected [lower, upper] in N, got {value!r}")
    return arr


def drive_bounds(problem: AllocationProblem, raw: Any) -> Array:
    """The validated drive bounds, shape (n_act, 2), N.

    Parameters
    ----------
    problem : AllocationProblem
        For the actuator names and the default bounds.
    raw : array_like, mapping or None
        As given (``drive_bounds``); None keeps the defaults.
    """
    names = problem.actuator_names
    default = problem.default_drive_bounds
    if default is None:
        given = set(names) if raw is not None and not isinstance(raw, Mapping) else set(raw or ())
        missing = [name for name in names if name not in given]
        if missing:
            raise ConfigError(
                f"limits.drive.{missing[0]}: no default bound in this allocation problem "
                f"(AllocationProblem.default_drive_bounds is None); give limits.drive for "
                f"{' '.join(missing)}"
            )
        base = np.zeros((len(names), 2))
    else:
        base = np.array(default, dtype=float)
        if base.shape != (len(names), 2):
            raise ConfigError(
                f"AllocationProblem.default_drive_bounds: expected shape ({len(names)}, 2), "
                f"[lower, upper] N for each of {' '.join(names)}; got shape {base.shape}"
            )
    return resolve_drive_bounds(names, base, raw)


def resolve_drive_bounds(names: tuple[str, ...], base: Array, raw: Any) -> Array:
    """``raw`` drive bounds over ``base`` (n_act, 2), N, checked: finite, lower <= upper.

    Parameters
    ----------
    names : tuple of str
        Actuator names, in the order of the rows.
    base : ndarray, shape (n_act, 2)
        The bounds of the actuators ``raw`` does not name, N.
    raw : array_like, mapping of actuator name to [lower, upper], or None
        As given (``drive_bounds``).

    Raises
    ------
    ConfigError
        Naming ``limits.drive.<actuator>`` and the value.
    """
    out = per_actuator("limits.drive", raw, names, base, _pair, "[lower, upper] N")
    for k, name in enumerate(names):
        lo, hi = out[k]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ConfigError(
                f"limits.drive.{name}: expected finite [lower, upper] with lower <= upper, "
                f"got [{lo:g}, {hi:g}] N"
            )
    return out


def internal_force_bound(problem: AllocationProblem, raw: Any) -> float:
    """The validated bound r on ‖f_int‖₂, N (``raw`` None: the problem's default)."""
    if raw is None:
        raw = problem.default_internal_force
        if raw is None:
            raise ConfigError(
                "limits.internal_force: no default bound in this allocation problem "
                "(AllocationProblem.default_internal_force is None); give one in N"
            )
    try:
        r = float(raw)
    except (TypeError, ValueError):
        r = math.nan
    if isinstance(raw, bool) or not (math.isfinite(r) and r > 0.0):
        raise ConfigError(
            f"limits.internal_force: expected a finite bound > 0 in N, got {raw!r} "
            "(for no practical bound give a large value)"
        )
    return r


def bounds_from_options(
    problem: AllocationProblem, options: MethodOptions | Mapping[str, Any] | None
) -> Bounds:
    """Drive and internal-force bounds of ``options`` (an options object or a mapping)."""
    db = drive_bounds(problem, option(options, "drive_bounds"))
    return Bounds(
        lower=db[:, 0].copy(),
        upper=db[:, 1].copy(),
        internal_force=internal_force_bound(problem, option(options, "internal_force")),
        actuator_names=problem.actuator_names,
    )


def reference_forces(problem: AllocationProblem, raw: Any = "dc") -> Array:
    """The reference joint forces f_ref, shape (n, m), N.

    ``"dc"`` (default) and ``"mp"`` call those strategies; an array of shape
    (m,) is used at every sample.
    """
    m = problem.m  # not problem.G: building the dense (n, 6, m) G costs more than dc
    if isinstance(raw, str):
        if raw == "dc":
            return dc.allocate(problem, {}).f
        if raw == "mp":
            return mp.allocate(problem, {}).f
        raise ConfigError(
            f"allocation.f_ref: unknown reference {raw!r}; expected 'dc', 'mp' or an array "
            f"of shape ({problem.n}, {m}) or ({m},) N"
        )
    try:
        f = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        f = np.empty(0)
    if f.shape == (m,):
        f = np.broadcast_to(f, (problem.n, m)).copy()
    if f.shape != (problem.n, m) or not np.all(np.isfinite(f)):
        raise ConfigError(
            f"allocation.f_ref: expected finite forces of shape ({problem.n}, {m}) or ({m},) "
            f"N (components {' '.join(problem.component_names)}), got shape {np.shape(raw)}"
        )
    return f


@dataclass(frozen=True)
class DriveScales:
    """The ``minmax`` scales of each actuator's drive, one per sign, N.

    A drive d_k ≥ 0 is scaled by s⁺_k, one < 0 by s⁻_k: the scaled drive is
    max(d_k / s⁺_k, −d_k / s⁻_k), |d_k| / s_k when both are s_k.

    Attributes
    ----------
    negative : ndarray, shape (n_act,)
        s⁻_k, N, finite and > 0.
    positive : ndarray, shape (n_act,)
        s⁺_k, N, finite and > 0.
    """

    negative: Array
    positive: Array

    @classmethod
    def of(cls, scale: DriveScales | Array) -> DriveScales:
        """``scale`` itself, or one scale per actuator (n_act,) for both signs."""
        if isinstance(scale, DriveScales):
            return scale
        s = np.asarray(scale, dtype=float)
        return cls(s, s)

    def scaled(self, drive: Array) -> Array:
        """max(d / s⁺, −d / s⁻) of drives (..., n_act), N: the same shape, 1 at a bound."""
        return np.asarray(np.maximum(drive / self.positive, -drive / self.negative))


#: What the ``minmax`` functions take as scales: both signs', or one s_k per actuator (n_act,).
ScaleLike = DriveScales | Array


def scales(
    problem: AllocationProblem, options: MethodOptions | Mapping[str, Any] | None, bounds: Bounds
) -> DriveScales:
    """The validated ``minmax`` scales s⁻_k and s⁺_k, each (n_act,), N (option ``scale``).

    An actuator the ``scale`` option names gets its value for both signs; the
    others the bound on each side (the module docstring).
    """
    names = problem.actuator_names
    larger = np.maximum(np.abs(bounds.lower), np.abs(bounds.upper))
    # an actuator held at 0 ([0, 0]) has a scaled drive of 0 whatever its scale: 1 N
    larger = np.where(larger == 0.0, 1.0, larger)
    raw = option(options, "scale")
    given = per_actuator("allocation.scale", raw, names, larger, _scale, "a scale in N")
    # the actuators whose scale the option gives (a full array gives every one)
    every = raw is not None and not isinstance(raw, Mapping)
    named = np.array([every or (raw is not None and k in raw) for k in names], dtype=bool)
    positive = np.where(named, given, np.where(bounds.upper > 0.0, bounds.upper, larger))
    negative = np.where(named, given, np.where(bounds.lower < 0.0, -bounds.lower, larger))
    for k, name in enumerate(names):
        for value in (negative[k], positive[k]):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(
                    f"allocation.scale.{name}: expected a finite scale > 0 in N, got {value:g}"
                )
    return DriveScales(negative, positive)
