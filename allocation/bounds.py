"""Options of the limit-respecting allocations ``qp``, ``minmax`` and ``polygon``.

The three strategies share one set of options, read and validated here. Every
error is a :class:`~posture_align.errors.ConfigError` naming the field (``limits.drive``,
``limits.internal_force``, ``allocation.<option>``), the value and what was
expected.

Options
-------
drive_bounds : array_like, shape (n_act, 2), or mapping of actuator name to [lower, upper]
    Driving-force bounds, N, in ``problem.actuator_names`` order. Actuators a
    mapping does not name keep their default. Default (MODEL.md §6): ±4000 N
    for z actuators, ±1500 N for x actuators, chosen by the last letter of the
    actuator's name.
internal_force : float
    Bound r on ‖f_int‖₂, N, finite and > 0. Default 500 N (MODEL.md §6).
f_ref : {"dc", "mp"} or array_like, shape (n, m) or (m,)
    Reference joint forces, N. Default ``"dc"``.
weights : array_like or mapping
    Diagonal of W in the objective of ``qp`` (as for ``wpinv``). Default ones.
solver : str
    A qpsolvers backend name (``qp``, ``minmax``). Default ``"osqp"`` for ``qp``;
    ``"clarabel"`` for ``minmax`` when installed (see :mod:`allocation.minmax`).
solver_options : mapping
    Extra settings for the backend, over the defaults of :data:`SOLVER_DEFAULTS`.
layout : {"block", "sample"}
    One block QP over all samples, or one QP per sample (``qp``, ``minmax``).
scale : array_like, shape (n_act,), or mapping of actuator name to scale
    Scales s_k of ``minmax``, N. Default max(|lb_k|, |ub_k|).
rule : {"nearest", "center", "minmax"}
    Rule of ``polygon``. Default ``"nearest"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
from numpy.typing import NDArray

from allocation import dc, mp
from allocation.problem import AllocationProblem
from dynamics.limits import DRIVE, INTERNAL_FORCE
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

#: Backend settings used unless ``solver_options`` overrides them: tight
#: tolerances, so that the result is the optimum to about 1e-9 of the force
#: scale (the variables are scaled by the internal-force bound).
SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    "osqp": {
        "eps_abs": 1e-9,
        "eps_rel": 1e-9,
        "polish": True,
        "max_iter": 100_000,
    },
    "clarabel": {
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_ktratio": 1e-8,
    },
}
#: Options each method reads (``allocation.OPTIONS``); any other is refused by name.
KNOWN_OPTIONS: dict[str, tuple[str, ...]] = {
    "qp": (
        "drive_bounds",
        "internal_force",
        "f_ref",
        "weights",
        "solver",
        "solver_options",
        "layout",
    ),
    "minmax": (
        "drive_bounds",
        "internal_force",
        "f_ref",
        "scale",
        "solver",
        "solver_options",
        "layout",
    ),
    "polygon": ("drive_bounds", "internal_force", "f_ref", "scale", "rule"),
}
RULES = ("nearest", "center", "minmax")
LAYOUTS = ("block", "sample")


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


def default_drive_bounds(actuator_names: tuple[str, ...]) -> Array:
    """MODEL.md §6 drive bounds by the last letter of each actuator name.

    Parameters
    ----------
    actuator_names : tuple of str
        Names such as ``"1z"``, ``"2x"``.

    Returns
    -------
    ndarray, shape (n_act, 2)
        [lower, upper] per actuator, N: ±4000 for ``z``, ±1500 for ``x``.

    Raises
    ------
    ConfigError
        For an actuator whose direction has no default.
    """
    out = np.empty((len(actuator_names), 2))
    for k, name in enumerate(actuator_names):
        if name[-1:] not in DRIVE:
            raise ConfigError(
                f"limits.drive.{name}: no default bound for direction {name[-1:]!r} "
                f"(defaults exist for {', '.join(DRIVE)}); give limits.drive"
            )
        out[k] = DRIVE[name[-1]]
    return out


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


def drive_bounds(problem: AllocationProblem, options: Mapping[str, Any]) -> Array:
    """The validated drive bounds, shape (n_act, 2), N."""
    names = problem.actuator_names
    raw = options.get("drive_bounds")
    out = per_actuator(
        "limits.drive", raw, names, default_drive_bounds(names), _pair, "[lower, upper] N"
    )
    for k, name in enumerate(names):
        lo, hi = out[k]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ConfigError(
                f"limits.drive.{name}: expected finite [lower, upper] with lower <= upper, "
                f"got [{lo:g}, {hi:g}] N"
            )
    return out


def internal_force_bound(options: Mapping[str, Any]) -> float:
    """The validated bound r on ‖f_int‖₂, N."""
    raw = options.get("internal_force", INTERNAL_FORCE)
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


def bounds_from_options(problem: AllocationProblem, options: Mapping[str, Any]) -> Bounds:
    """Drive and internal-force bounds of ``options``, validated."""
    db = drive_bounds(problem, options)
    return Bounds(
        lower=db[:, 0].copy(),
        upper=db[:, 1].copy(),
        internal_force=internal_force_bound(options),
        actuator_names=problem.actuator_names,
    )


def reference_forces(problem: AllocationProblem, options: Mapping[str, Any]) -> Array:
    """The reference joint forces f_ref, shape (n, m), N.

    ``"dc"`` (default) and ``"mp"`` call those strategies; an array of shape
    (m,) is used at every sample.
    """
    raw = options.get("f_ref", "dc")
    m = problem.G.shape[-1]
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


def solver_name(options: Mapping[str, Any], default: str = "osqp") -> str:
    """The validated qpsolvers backend name (``default`` when not given)."""
    name = options.get("solver", default)
    if not isinstance(name, str) or name not in qpsolvers.available_solvers:
        raise ConfigError(
            f"allocation.solver: {name!r} is not an available qpsolvers backend; "
            f"available: {', '.join(qpsolvers.available_solvers)}"
        )
    return name


def solver_settings(options: Mapping[str, Any], solver: str) -> dict[str, Any]:
    """Backend keyword arguments: :data:`SOLVER_DEFAULTS` updated by ``solver_options``."""
    raw = options.get("solver_options", {})
    if not isinstance(raw, Mapping):
        raise ConfigError(
            f"allocation.solver_options: expected a mapping of {solver} settings, got {raw!r}"
        )
    return {**SOLVER_DEFAULTS.get(solver, {}), **raw}


def layout(options: Mapping[str, Any]) -> str:
    """The validated QP layout, ``"block"`` (default) or ``"sample"``."""
    raw = options.get("layout", "block")
    if raw not in LAYOUTS:
        raise ConfigError(f"allocation.layout: expected one of {', '.join(LAYOUTS)}, got {raw!r}")
    return str(raw)


def scales(problem: AllocationProblem, options: Mapping[str, Any], bounds: Bounds) -> Array:
    """The validated ``minmax`` scales s_k, shape (n_act,), N."""
    names = problem.actuator_names
    default = np.maximum(np.abs(bounds.lower), np.abs(bounds.upper))
    out = per_actuator(
        "allocation.scale", options.get("scale"), names, default, _scale, "a scale in N"
    )
    for k, name in enumerate(names):
        if not (math.isfinite(out[k]) and out[k] > 0.0):
            raise ConfigError(
                f"allocation.scale.{name}: expected a finite scale > 0 in N, got {out[k]:g}"
            )
    return out


def rule(options: Mapping[str, Any]) -> str:
    """The validated ``polygon`` rule."""
    raw = options.get("rule", "nearest")
    if raw not in RULES:
        raise ConfigError(f"allocation.rule: expected one of {', '.join(RULES)}, got {raw!r}")
    return str(raw)
