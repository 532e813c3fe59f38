"""Checks of a machine's parts as they are built: finite, positive where physics says so.

A :class:`~dynamics.mechanism.Positioner` checks its axes and rod, a
:class:`~dynamics.mechanism.Platform` its mass and inertia, when they are
constructed, whether from a case file or in Python: a negative mass, a
non-finite number or an inertia no rigid body has is a
:class:`~posture_align.errors.ConfigError` naming the field, never a run that
returns NaN or a status ``ok`` on nonsense.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frozen import frozen_array
from posture_align.errors import ConfigError

__all__ = ["check_axis", "check_inertia", "check_number", "check_rod", "finite_array"]

#: Rod fields that must be > 0 (``guide_span`` may be 0, ``home_height`` any), with units.
ROD_POSITIVE = {"E": "Pa", "A": "m²", "I": "m⁴", "free_length": "m", "cantilever_factor": "1"}


def check_number(value: Any, field: str, unit: str, low: float = 0.0, strict: bool = True) -> None:
    """Refuse a value that is not a finite number above ``low`` (or at least it).

    Raises
    ------
    ConfigError
        ``<field>: expected a finite number > 0 <unit>, got <value>``.
    """
    ok = isinstance(value, int | float | np.floating | np.integer) and not isinstance(value, bool)
    number = float(value) if ok else math.nan
    if not (math.isfinite(number) and (number > low if strict else number >= low)):
        relation = ">" if strict else ">="
        raise ConfigError(
            f"{field}: expected a finite number {relation} {low:g} {unit}, got {value!r}"
        )


def check_axis(axis: Any, where: str) -> None:
    """An axis's carriage mass (kg, >= 0) and servo compliance (m/N, >= 0).

    ``axis`` is a :class:`dynamics.mechanism.Axis` (not imported here: the
    mechanism module imports this one).
    """
    check_number(axis.mass, f"{where}.mass", "kg", strict=False)
    check_number(axis.servo_compliance, f"{where}.servo_compliance", "m/N", strict=False)


def check_rod(rod: Any, where: str) -> None:
    """A rod's elastic data: every field finite; > 0 but ``guide_span`` (>= 0), ``home_height``.

    ``home_height`` is a joint displacement (a horizontal rod's may be 0 or
    below); whether the rod's length stays positive along a motion is checked
    where it moves (:meth:`dynamics.mechanism.Rod.compliance`).
    """
    for name, unit in ROD_POSITIVE.items():
        check_number(getattr(rod, name), f"{where}.{name}", unit)
    check_number(rod.guide_span, f"{where}.guide_span", "m", strict=False)
    check_number(rod.home_height, f"{where}.home_height", "m", low=-math.inf)


def check_inertia(inertia: NDArray[np.float64], field: str = "mechanism.platform.inertia") -> None:
    """A rigid body's inertia: finite, symmetric, positive definite, triangle inequality.

    Raises
    ------
    ConfigError
        Naming ``field`` and what is wrong (the principal moments, kg·m²).
    """
    if not np.all(np.isfinite(inertia)):
        raise ConfigError(f"{field}: expected finite numbers, got {inertia.tolist()}")
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-9 * np.abs(inertia).max()):
        raise ConfigError(f"{field}: expected a symmetric matrix, got {inertia.tolist()}")
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0:
        raise ConfigError(
            f"{field}: expected a positive definite matrix (principal moments "
            f"{eig.tolist()} kg·m²)"
        )
    if eig[0] + eig[1] < eig[2] * (1 - 1e-12):
        raise ConfigError(
            f"{field}: principal moments {eig.tolist()} kg·m² break the triangle inequality "
            "(the two smaller must add up to at least the largest, as for any rigid body)"
        )


def finite_array(value: Any, shape: tuple[int, ...], field: str) -> NDArray[np.float64]:
    """:func:`dynamics.frozen.frozen_array`, and every entry a finite number.

    Raises
    ------
    ConfigError
        For a value that is not numeric, of another shape, or not finite.
    """
    array = frozen_array(value, shape, field)
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{field}: expected finite numbers, got {array.tolist()}")
    return array
