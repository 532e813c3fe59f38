"""A key given without a value is refused, naming the field: never the default in its place.

YAML reads a key left blank (``mass:``) as null, and JSON has ``null``; TOML
has none. Every optional key of a case file takes its default when it is left
out, so an explicit null is never needed to say anything; taken as the default
it would run a forgotten value — the paper's platform mass, the 500 N bound on
the internal force — without a word. :func:`refuse_blank` is a before-validator
of every field of the case models (:mod:`studies.config`): an explicit null is
an error of type :data:`BLANK` whose message says what the field expects (its
type and unit) and, for an optional key, to leave it out for the default::

    mechanism.platform.mass: blank (null); expected a number in kg, or leave the
    key out for the default

The resolved case the commands write (``case.json``, the ``config`` of their
JSON outputs, :func:`studies.provenance.resolved_config`) leaves out the keys
that are null in the validated case, so that it loads back.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationInfo
from pydantic_core import PydanticCustomError

from studies.units import DIMENSIONLESS, by_model_field, field_unit

#: The pydantic error type of an explicit null (``studies.config`` prints its message alone).
BLANK = "blank"

#: What a field expects where its type does not say it well, by ``Model.field``.
EXPECTED = {
    "PlatformConfig.inertia": "3 numbers (the diagonal) or a 3×3 list of them",
    "PlanConfig.start": "a pose (a table by coordinate name, or a list)",
    "PlanConfig.goal": "a pose (a table by coordinate name, or a list)",
    "PlanConfig.via": "a list of poses",
    "AlignConfig.target_pose": "a pose (a table by coordinate name)",
}


def _lengths(metadata: typing.Iterable[Any]) -> int | None:
    """The fixed length ``n`` that the ``min_length`` and ``max_length`` constraints give."""
    low = next((m.min_length for m in metadata if hasattr(m, "min_length")), None)
    high = next((m.max_length for m in metadata if hasattr(m, "max_length")), None)
    return low if low is not None and low == high else None


def _fixed_length(annotated: Any) -> int | None:
    """The length that the constraints of an ``Annotated`` list fix, if they do."""
    found: list[Any] = []
    for meta in typing.get_args(annotated)[1:]:
        found += getattr(meta, "metadata", [meta])  # a pydantic FieldInfo, or the constraint
    return _lengths(found)


def describe(annotation: Any, length: int | None = None) -> str:
    """What a value of ``annotation`` is, in words: ``"a number"``, ``"3 numbers"``, ``"a table"``.

    Parameters
    ----------
    annotation : type
        A field's annotation (unions and ``Annotated`` included).
    length : int, optional
        The fixed length of a list field whose constraints pydantic keeps
        beside the annotation (``FieldInfo.metadata``).

    Returns
    -------
    str
        The alternatives joined by "or"; ``None`` left out.
    """
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return describe(typing.get_args(annotation)[0], _fixed_length(annotation) or length)
    if origin in (typing.Union, types.UnionType):
        kinds = [describe(a) for a in typing.get_args(annotation) if a is not type(None)]
        return " or ".join(dict.fromkeys(kinds))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(v) for v in typing.get_args(annotation))
    if origin is list:
        (item,) = typing.get_args(annotation) or (Any,)
        if item is float:
            return f"{length} numbers" if length is not None else "a list of numbers"
        if item is str:
            return "a list of names"
        if isinstance(item, type) and issubclass(item, BaseModel):
            return "a list of tables"
        return "a list of lists of numbers" if typing.get_origin(item) is list else "a list"
    if origin is dict or (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
        return "a table"
    words = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return words.get(annotation, "a value")


def expectation(model: type[BaseModel], field: str) -> str:
    """What ``model.field`` expects, with its unit (``"a number in kg"``, :mod:`studies.units`).

    A dimensionless field's unit is not said (``"a number"``).
    """
    info = model.model_fields[field]
    kind = by_model_field(EXPECTED, model, field)
    kind = kind or describe(info.annotation, _lengths(info.metadata))
    unit = field_unit(model, field)
    if unit is None or unit == DIMENSIONLESS:
        return kind
    return f"{kind} with values in {unit}" if kind == "a table" else f"{kind} in {unit}"


def refuse_blank(cls: type[BaseModel], value: Any, info: ValidationInfo) -> Any:
    """A before-validator of every field: ``value`` unchanged unless it is None.

    Raises
    ------
    pydantic_core.PydanticCustomError
        Of type :data:`BLANK` for None (a YAML key left blank, a JSON null),
        saying what the field expects and, when it has a default, to leave
        the key out for it.
    """
    if value is not None:
        return value
    field = info.field_name or ""
    optional = not cls.model_fields[field].is_required()
    raise PydanticCustomError(
        BLANK,
        "blank (null); expected {expected}{default}",
        {
            "expected": expectation(cls, field),
            "default": ", or leave the key out for the default" if optional else "",
        },
    )
