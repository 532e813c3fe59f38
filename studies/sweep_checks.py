"""Checks of a study's sweep and analyses made once, not once per case (:mod:`studies.sweep`).

A problem every case of a study shares is stated once: an allocation method
no analysis can run, or a sampled path whose draws the field cannot take at
all (a list of the wrong length, real numbers for an integer field) — found
on the first drawn case, named with the path and the distribution, rather
than once per draw with its random values.
"""

from __future__ import annotations

import copy
import types
import typing
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from posture_align.errors import ConfigError, PostureAlignError
from studies.allocation_keys import method_and_rule
from studies.config import CaseConfig, error_field
from studies.sampling import Distribution

#: pydantic error types that say a value has the wrong type or length, whatever its value.
SHAPE_ERRORS = frozenset(
    {"too_short", "too_long", "int_type", "int_from_float", "float_type", "list_type"}
    | {"tuple_type", "bool_type", "string_type", "dict_type", "model_type"}
)


def draw_problems(data: dict[str, Any], distributions: list[Distribution]) -> list[str]:
    """The sampled paths whose every draw the case's field refuses: one line each.

    Parameters
    ----------
    data : dict
        The first case of the study: the base with its swept and drawn values set.
    distributions : list of Distribution
        The sampled inputs.

    Returns
    -------
    list of str
        ``sweep.<path>: <distribution> draws …; <field> …`` for a draw of the
        wrong length (naming the length expected) or type (an integer field:
        use ``choice``); none when the case is valid or fails for its values.
    """
    try:
        CaseConfig.model_validate(data)
        return []
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
    lines = []
    for d in distributions:
        if d.kind == "choice":  # its values are written out: the cases' own messages say it
            continue
        for err in errors:
            where = error_field(err, data)
            if err["type"] in SHAPE_ERRORS and (
                where == d.path or where.startswith((f"{d.path}.", f"{d.path}[")) and d.vector
            ):
                lines.append(f"sweep.{d.path}: {_shape_message(d, err, where)}")
                break
    return lines


def _shape_message(d: Distribution, err: Any, where: str) -> str:
    width = d.dims
    drawn = f"lists of {width} numbers" if d.vector else "real numbers"
    head = f"{d.describe()} draws {drawn}"
    ctx = err.get("ctx") or {}
    kind = err["type"]
    if kind in ("too_short", "too_long"):
        bound = ctx.get("min_length" if kind == "too_short" else "max_length")
        exact = fixed_length(where) == bound
        how = "exactly" if exact else "at least" if kind == "too_short" else "at most"
        return (
            f"{head}; {where} expects {how} {bound} elements: write each parameter as a "
            f"list of {bound} numbers"
        )
    if kind in ("int_type", "int_from_float"):
        return (
            f"{head}; {where} takes whole numbers: draw them with choice "
            "(e.g. { choice = [50, 100, 150] }), or list the values in a grid key"
        )
    if kind == "list_type" and not d.vector:
        return f"{head}; {where} expects a list: write each parameter as a list, one per element"
    return f"{head}; {where}: {str(err['msg'])[:1].lower()}{str(err['msg'])[1:]}"


def fixed_length(where: str) -> int | None:
    """The one length a list field of the case takes (a 3-vector's 3), or None.

    ``where`` is a field's dotted path in the case (list indices in brackets,
    :func:`studies.config.error_field`), walked as :func:`studies.units.field_at`
    walks it; an entry of a table keyed by name (``limits.drive.2z``) has its
    values' length. None when the path names no field, an element of one, or
    a field whose length may vary.
    """
    from studies.units import field_at

    found = field_at(CaseConfig, where)
    if found is None:
        return None
    model, key, rest = found
    if rest and ("[" in rest or "." in rest):  # an element, or deeper than one table key
        return None
    return _length_of(_length_marks(model.model_fields[key], entry=bool(rest)))


def _length_marks(field: Any, entry: bool = False) -> list[Any]:
    """A field's length marks (its own, or through ``X | None``), or its table's values'."""
    annotation = field.annotation
    marks: list[Any] = [] if entry else list(field.metadata)  # pydantic keeps Vec3's here
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    for arg in typing.get_args(annotation) if union else (annotation,):
        if entry:  # dict[str, X]: X's marks
            if typing.get_origin(arg) is not dict:
                continue
            arg = typing.get_args(arg)[-1]
        for extra in getattr(arg, "__metadata__", ()):
            marks.extend(getattr(extra, "metadata", [extra]))
    return marks


def _length_of(marks: list[Any]) -> int | None:
    """The one length the marks allow (min_length = max_length), or None."""
    low = {m.min_length for m in marks if getattr(m, "min_length", None) is not None}
    high = {m.max_length for m in marks if getattr(m, "max_length", None) is not None}
    return low.pop() if len(low) == 1 and low == high else None


def check_allocations(analyses: list[Any]) -> list[str]:
    """The problems of the analyses' methods: unknown names, bad polygon rules, no planner.

    Each entry is checked by :func:`studies.allocation_keys.method_and_rule`,
    the rule and wording of every command's ``--method``, and its strategy
    loaded (a backend that is not installed is named here, not in every case).
    """
    from allocation import get_allocator

    errors = []
    for k, a in enumerate(analyses):
        for j, m in enumerate(a.allocations or []):
            if a.kind == "plan" and m == "free":
                continue
            where = f"analyses[{k}].allocations[{j}]"
            try:
                get_allocator(method_and_rule(m, where)[0])
            except ConfigError as exc:
                errors.append(str(exc))
            except PostureAlignError as exc:
                errors.append(f"{where}: {exc}")
        if a.kind == "plan" and a.method is None:
            errors.append(f"analyses[{k}].method: required for kind 'plan' (toppra or ocp)")
    return errors


def overridden_paths(paths: list[str], analyses: list[Any]) -> list[str]:
    """The swept method paths that no analysis runs, each analysis running its own instead.

    ``allocation.method`` is run only by an ``inverse-dynamics`` analysis
    without ``allocations``; ``plan.allocation`` only by a ``plan`` analysis
    without them; ``plan.method`` by none (a plan analysis names its
    planner). Sweeping one that every analysis overrides would record, in
    every row, a method the row did not run.

    Parameters
    ----------
    paths : list of str
        The swept dotted paths (grid and sampled).
    analyses : list of AnalysisConfig
        The study's analyses.

    Returns
    -------
    list of str
        ``sweep.<path>: no analysis runs it (analyses[k] (<kind>) runs …), …``:
        one line per such path; none for ``plan.*`` in a study without a plan.
    """
    from studies.analyses import COMPARE_METHODS

    def runs(a: Any, key: str) -> str:
        if key == "plan.method":
            return f"its method {a.method}"
        if a.allocations:
            return f"its allocations {', '.join(a.allocations)}"
        if a.kind == "compare":
            return f"{', '.join(COMPARE_METHODS)}, its default"
        return "[allocation] method" if a.kind == "inverse-dynamics" else "[plan] allocation"

    readers = {
        "allocation.method": ("inverse-dynamics", "leave allocations out of an inverse-dynamics"),
        "plan.allocation": ("plan", "leave allocations out of a plan"),
        "plan.method": ("plan", ""),
    }
    lines = []
    for key in (k for k in readers if k in paths):
        kind, fix = readers[key]
        concerned = [a for a in analyses if key == "allocation.method" or a.kind == kind]
        read = [a for a in concerned if a.kind == kind and not a.allocations]
        if not concerned or (read and key != "plan.method"):
            continue
        what = "; ".join(
            f"analyses[{analyses.index(a)}] ({a.kind}) runs {runs(a, key)}" for a in concerned
        )
        advice = (
            "write one plan analysis per planner instead"
            if key == "plan.method"
            else f"sweep the methods in an analysis's allocations, or {fix} analysis to run "
            f"[{key.partition('.')[0]}] {key.partition('.')[2]}"
        )
        lines.append(
            f"sweep.{key}: no analysis runs it ({what}), so each row would record a method "
            f"it did not run: {advice}"
        )
    return lines


def choice_problems(data: dict[str, Any], distributions: list[Distribution]) -> list[str]:
    """The values of every ``choice`` the case file refuses, drawn or not: one line each.

    Each listed value is set, alone, into the first case of the study and
    validated as a case file is (:func:`studies.config.validate_case`), so a
    value that no draw happens to pick (``choice = [500.0, "600"]``) is
    refused all the same.

    Parameters
    ----------
    data : dict
        The first case of the study: the base with its swept and drawn values set.
    distributions : list of Distribution
        The sampled inputs; only the ``choice`` ones are checked.

    Returns
    -------
    list of str
        ``sweep.<path>: choice[<index>]: <field>: <what is wrong>, got <value>``.
    """
    from studies.config import validate_case
    from studies.sweep_paths import set_path

    try:
        validate_case(copy.deepcopy(data), "")
        clean = True  # the first case holds: whatever a value breaks is the value's
    except ConfigError:
        clean = False
    from allocation import OPTION_CLASSES

    lines = []
    for d in (d for d in distributions if d.kind == "choice"):
        for j, value in enumerate(d.choices):
            # a method name is a plain string to the schema: the registry decides
            if d.path == "allocation.method" and value not in OPTION_CLASSES:
                lines.append(
                    f"sweep.{d.path}: choice[{j}]: allocation.method: unknown method "
                    f"{value!r}; known: {', '.join(OPTION_CLASSES)}"
                )
                continue
            case = copy.deepcopy(data)
            try:
                set_path(case, d.path, value)
                validate_case(case, f"sweep.{d.path}: choice[{j}]")
                continue
            except ConfigError as exc:
                said = str(exc).splitlines()
            if clean:
                lines += said
                continue
            # the case has problems of its own, said once by the cases' check: keep
            # only those the value gives, at its path or below it
            try:
                CaseConfig.model_validate(case)
                errors = []
            except ValidationError as exc:
                errors = exc.errors(include_url=False)
            fields = [
                f
                for f in (error_field(e, case) for e in errors)
                if f == d.path or f.startswith((f"{d.path}.", f"{d.path}["))
            ]
            lines += [ln for ln in said if any(f": {f}:" in ln for f in fields)]
    return lines


#: Top-level tables of a case file that a study file never has (docs/config.md).
CASE_TABLES = ("mechanism", "trajectory", "allocation", "limits", "plan", "path", "align")


def not_a_case_file(path: Path, source: dict[str, Any]) -> None:
    """Refuse a case file given where a study file is expected, in one line."""
    if any(k in source for k in ("study", "base", "analyses", "sweep")):
        return
    found = [f"[{k}]" for k in CASE_TABLES if k in source]
    if found:
        raise ConfigError(
            f"{path}: a case file ({' '.join(found)}), not a study: run it with "
            "inverse-dynamics, compare or plan, or sweep it from a study file whose "
            f'[study] base = "{path.name}" (docs/study.md)'
        )
