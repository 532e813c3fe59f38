"""The SI unit of every case-file field and of a study's summary columns: the one table.

A validation message (:mod:`studies.config_blank`: "expected a number in
kg"), a report figure's axis label (:mod:`studies.report_plots`) and the units
a study writes in its dataset's metadata (:mod:`studies.dataset`) all read
:data:`FIELD_UNITS`, so that a field has one unit wherever it is named.

A field is named ``Model.field`` after its model in :mod:`studies.config`
(looked up along the model's bases: ``RodConfig.E`` is the unit of
``RodsConfig.E`` too); a dotted case-file path such as
``mechanism.rods.3.A`` or ``mechanism.platform.com[1]`` is walked down the
models to its field (:func:`path_unit`). This module imports nothing of the
project, so that the schema itself (:mod:`studies.config`) can import it.
"""

from __future__ import annotations

import re
import types
import typing
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

__all__ = [
    "DIMENSIONLESS",
    "FIELD_UNITS",
    "SUMMARY_UNITS",
    "by_model_field",
    "field_at",
    "field_unit",
    "metric_unit",
    "path_unit",
]

#: The unit written for a dimensionless quantity.
DIMENSIONLESS = "1"

#: The SI unit of a case-file field, by ``Model.field`` of :mod:`studies.config`
#: (:data:`DIMENSIONLESS` for a ratio; a field not listed has no unit: a name, a
#: choice, a count, an expression, a pose of mixed units).
FIELD_UNITS = {
    "MechanismConfig.gravity": "m/s²",
    "PlatformConfig.mass": "kg",
    "PlatformConfig.com": "m",
    "PlatformConfig.inertia": "kg·m²",
    "RodConfig.E": "Pa",
    "RodConfig.A": "m²",
    "RodConfig.I": "m⁴",
    "RodConfig.free_length": "m",
    "RodConfig.guide_span": "m",
    "RodConfig.home_height": "m",
    "RodConfig.cantilever_factor": DIMENSIONLESS,
    "AxisConfig.mass": "kg",
    "PositionerConfig.origin": "m",
    "PositionerConfig.anchor": "m",
    "MechanismConfig.masses": "kg",
    "MechanismConfig.servo_compliance": "m/N",
    "FrictionAxisConfig.mu_c": DIMENSIONLESS,
    "FrictionAxisConfig.F_c0": "N",
    "FrictionAxisConfig.F_s": "N",
    "FrictionAxisConfig.sigma0": "N/m",
    "FrictionAxisConfig.sigma1": "N·s/m",
    "FrictionAxisConfig.sigma2": "N·s/m",
    "FrictionAxisConfig.v_s": "m/s",
    "FrictionAxisConfig.z0": "m",
    "ExternalConfig.force": "N",
    "ExternalConfig.moment": "N·m",
    "TimeConfig.start": "s",
    "TimeConfig.stop": "s",
    "TimeConfig.step": "s",
    "LimitsConfig.stroke": "m",
    "LimitsConfig.velocity": "m/s",
    "LimitsConfig.acceleration": "m/s²",
    "LimitsConfig.drive": "N",
    "LimitsConfig.internal_force": "N",
    "DynamicsConfig.friction_tol": "N",
    "PlanConfig.start_velocity": "1/s",
    "PlanConfig.end_velocity": "1/s",
    "PlanConfig.duration": "s",
    "PlanConfig.jerk": "m/s³",
    "PlanConfig.friction_smoothing": "m/s",
    "PlanConfig.export_step": "s",
    "VerifyConfig.servo_stiffness": "N/m",
    "VerifyConfig.timestep": "s",
    "VerifyConfig.settle": "s",
    "VerifyConfig.exclude_start": "s",
    "MeasuredConfig.force_constant": "N/A",
    "MeasuredConfig.time_offset": "s",
    "MeasuredConfig.max_lag": "s",
    "AlignConfig.sigma": "m",
    "AlignConfig.tolerance": "m",
}

#: The unit of a column of a study's ``summary.csv`` that is not a swept field, by name
#: (:data:`DIMENSIONLESS` for a count); the per-actuator columns are :func:`metric_unit`'s.
SUMMARY_UNITS = {
    "seconds": "s",
    "seconds_per_sample": "s",
    "duration": "s",
    "peak_f_int": "N",
    "peak_lateral_force": "N",
    "max_residual": "N, N·m",
    "max_drive_violation": "N",
    "max_f_int_violation": "N",
    "limits_rel_tol": DIMENSIONLESS,
    "infeasible_samples": DIMENSIONLESS,
    "exceeds_limits_samples": DIMENSIONLESS,
    "friction_not_converged": DIMENSIONLESS,
    "ipopt_iterations": DIMENSIONLESS,
    "max_limit_excess": DIMENSIONLESS,
    "sample": DIMENSIONLESS,  # a sampling study's draw number, 0, 1, …
}
#: Per-actuator summary columns, ``<prefix><actuator>``: forces, N.
_FORCE_PREFIXES = ("peak_drive_", "rms_drive_", "drive_excess_")


def by_model_field(table: Mapping[str, str], model: type[BaseModel], field: str) -> str | None:
    """``table["<Model>.<field>"]`` for ``model`` or the first of its bases that has one."""
    for cls in model.__mro__:
        found = table.get(f"{cls.__name__}.{field}")
        if found is not None:
            return found
    return None


def field_unit(model: type[BaseModel], field: str) -> str | None:
    """The unit of ``model.field`` (:data:`FIELD_UNITS`, along the model's bases), or None."""
    return by_model_field(FIELD_UNITS, model, field)


def metric_unit(name: str) -> str:
    """The unit of a summary column that is not a swept field; ``""`` for text or unknown."""
    if name in SUMMARY_UNITS:
        return SUMMARY_UNITS[name]
    return "N" if name.startswith(_FORCE_PREFIXES) else ""


def _inner_model(annotation: Any) -> tuple[type[BaseModel] | None, bool]:
    """The model of a field's values (through Optional, Annotated, list, dict), if any.

    Returns the model or None, and whether the values sit in a list or a
    table (so that the next key of a path selects one of them).
    """
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _inner_model(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            found = _inner_model(arg)
            if found[0] is not None:
                return found
        return None, False
    if origin in (list, dict):
        model, _ = _inner_model(typing.get_args(annotation)[-1])
        return model, True
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, False
    return None, False


def path_unit(root: type[BaseModel], path: str) -> str:
    """The unit of the field a dotted case-file path names, walked down from ``root``.

    Parameters
    ----------
    root : type
        The model of the file's top (:class:`studies.config.CaseConfig`).
    path : str
        A key's path as a ``[sweep]`` names it: ``mechanism.platform.mass``,
        ``mechanism.rods.3.A`` (a rod's override table), ``limits.drive.2z[1]``
        (an element of a field has the field's unit).

    Returns
    -------
    str
        The field's unit (:data:`FIELD_UNITS`); ``""`` for a path that names
        no field, or a field without a unit.
    """
    found = field_at(root, path)
    return "" if found is None else field_unit(found[0], found[1]) or ""


def field_at(root: type[BaseModel], path: str) -> tuple[type[BaseModel], str, str] | None:
    """The value field a dotted case-file path reaches: its model, its name and the rest.

    The walk of :func:`path_unit`: down the models by key (a list index or a
    table key selects one of a list or table of models); the first key that
    holds values — a number, a vector, a table of them — ends it. ``rest`` is
    what the path has beyond that field (``"2z"`` of ``limits.drive.2z``,
    ``"[1]"`` of ``mechanism.platform.com[1]``; ``""`` for the field itself).
    None for a path that names no field.
    """
    model = root
    selects = False  # the next key names an element of a list or table of models
    for match in re.finditer(r"[^.\[\]]+", path):
        key = match.group()
        if selects:  # a list index or a table key (a positioner may be named "A" or "E")
            selects = False
            continue
        table = path[match.end() : match.end() + 1] == "."  # keys below it, not an element
        if "per_rod" in model.model_fields and key != "per_rod" and table:
            # RodsConfig: a key with keys below it is a [mechanism.rods.<name>] table, as
            # a case file reads it, even when the name is also a rod field's (A, E, I)
            inner, _ = _inner_model(model.model_fields["per_rod"].annotation)
            if inner is None:
                return None
            model = inner
        elif key in model.model_fields:
            inner, selects = _inner_model(model.model_fields[key].annotation)
            if inner is None:  # a value, or a vector or table of them
                return model, key, path[match.end() :].lstrip(".")
            model = inner
        else:
            return None
    return None
