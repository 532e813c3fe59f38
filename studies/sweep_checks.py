"""Checks of a study's sweep and analyses made once, not once per case (:mod:`studies.sweep`).

A problem every case of a study shares is stated once: an allocation method
no analysis can run, or a sampled path whose draws the field cannot take at
all (a list of the wrong length, real numbers for an integer field or for a
field of words) — found on the first drawn case, named with the path and the
distribution, rather than once per draw with its random values. A draw
beyond its field's bound is said with what to draw instead
(:func:`case_problem`).
"""

from __future__ import annotations

import copy
import json
import math
import types
import typing
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from posture_align.errors import ConfigError, PostureAlignError
from studies.allocation_keys import method_and_rule
from studies.config import CaseConfig, error_field
from studies.config_file import MAX_ECHO, echo
from studies.sampling import Distribution


def _short(path: str) -> str:
    """A user-written path cut to ``MAX_ECHO`` characters, as the case's messages cut it."""
    return path if len(path) <= MAX_ECHO else f"{path[:MAX_ECHO]}…"


#: pydantic error types that say a value has the wrong type or length, whatever its value.
SHAPE_ERRORS = frozenset(
    {"too_short", "too_long", "int_type", "int_from_float", "float_type", "list_type"}
    | {"tuple_type", "bool_type", "string_type", "dict_type", "model_type", "literal_error"}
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
        wrong length (naming the length expected) or type (an integer field,
        or one of words or text: use ``choice``, of the field's words when it
        has them); none when the case is valid or fails for its values.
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
    if kind == "literal_error" or (kind == "string_type" and not d.vector):
        return f"{head}; {_text_field(where, kind)}"
    if kind == "bool_type" and not d.vector:
        return f"{head}; {where} takes true or false: draw it with {{ choice = [true, false] }}"
    if kind == "list_type" and not d.vector:
        return f"{head}; {where} expects a list: write each parameter as a list, one per element"
    return f"{head}; {where}: {str(err['msg'])[:1].lower()}{str(err['msg'])[1:]}"


def _text_field(where: str, kind: str) -> str:
    """What a field of words or text takes, and the ``choice`` that draws it."""
    words = literal_values(where) if kind == "literal_error" else []
    if where in ("allocation.method", "mechanism.preset") and not words:
        from allocation import OPTION_CLASSES
        from dynamics.presets import PRESETS

        names = OPTION_CLASSES if where == "allocation.method" else PRESETS
        words, what = list(names)[:3], f"a name ({', '.join(names)})"
    else:
        what = f"one of the words {', '.join(map(repr, words))}" if words else "text"
    example = ", ".join(json.dumps(w) for w in words or ["one", "another"])
    return (
        f"{where} takes {what}: draw it with choice "
        f"(e.g. {{ choice = [{example}] }}), or list the values in a grid key"
    )


def literal_values(where: str) -> list[Any]:
    """The values a field of given words takes (``trajectory.kind``'s ``paper``, …), or []."""
    from studies.units import field_at

    found = field_at(CaseConfig, where)
    if found is None or found[2]:
        return []
    model, key, _ = found
    annotation = model.model_fields[key].annotation
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    return [
        v
        for arg in (typing.get_args(annotation) if union else (annotation,))
        if typing.get_origin(arg) is typing.Literal
        for v in typing.get_args(arg)
    ]


#: A bound of a field's schema → the rule it sets and what breaks it.
_BOUNDS = {"gt": (">", "<="), "ge": (">=", "<"), "lt": ("<", ">="), "le": ("<=", ">")}


def field_bounds(where: str) -> list[tuple[str, float]]:
    """The bounds of a number field of the case (``[("gt", 0.0)]`` for a mass), or [].

    Read from the field's schema marks (``Field(gt=0)``), as :func:`fixed_length`
    reads its length; none for an element of a list or a table entry.
    """
    from studies.units import field_at

    found = field_at(CaseConfig, where)
    if found is None or found[2]:
        return []
    model, key, _ = found
    return [
        (name, float(getattr(m, name)))
        for m in _length_marks(model.model_fields[key])
        for name in _BOUNDS
        if isinstance(getattr(m, name, None), int | float)
    ]


def case_problem(problem: str, combo: dict[str, Any], distributions: list[Distribution]) -> str:
    """A case's problem as its draws share it: without the drawn value, with what to change.

    A problem of a sampled path's field drops the value drawn (alike for
    every draw, the case's label names it); a drawn value beyond the field's
    bound (a normal mass drawing values <= 0) gains what to draw instead:
    ``truncnormal`` for an unbounded distribution, a narrower range for a
    bounded one (:func:`range_hint`).
    """
    for d in distributions:
        if d.kind != "choice" and d.path in combo and problem.startswith(f"{_short(d.path)}: "):
            cut = problem.removesuffix(f", got {echo(combo[d.path])}")
            return cut + range_hint(d, combo[d.path])
    return problem


def range_hint(d: Distribution, value: Any) -> str:
    """``"; normal(mean=100, sd=200) draws values <= 0 here: …"``, or ``""``.

    ``value`` is a draw of ``d``; the hint is given when it breaks a bound of
    the field (:func:`field_bounds`), and names only the bound broken, not
    the value, so that every draw that breaks it shares the one line.
    """
    if d.vector or not isinstance(value, int | float) or isinstance(value, bool):
        return ""
    bounds = field_bounds(d.path)
    rule = " and ".join(f"{_BOUNDS[n][0]} {b:g}" for n, b in bounds)
    broken = [(n, b) for n, b in bounds if not _holds(n, b, value)]
    if not broken:
        return ""
    name, bound = broken[0]
    beyond = f"values {_BOUNDS[name][1]} {bound:g}"
    p = d.params[:, 0]
    if d.kind in ("normal", "lognormal"):  # unbounded: its tail crosses any bound
        centre, what = (p[0], "mean") if d.kind == "normal" else (math.exp(p[0]), "median")
        if not _holds(name, bound, centre):
            return (
                f"; {d.describe()} draws {beyond} here: its {what} {centre:g} itself is "
                f"outside the field's range ({rule})"
            )
        return (
            f"; {d.describe()} draws {beyond} here: draw it from truncnormal = "
            f"[mean, sd, low, high] to keep it within the field's range ({rule})"
        )
    low, high = {"uniform": (0, 1), "triangular": (0, 2)}.get(d.kind, (2, 3))  # truncnormal
    end = p[low] if name in ("gt", "ge") else p[high]
    other = p[high] if name in ("gt", "ge") else p[low]
    if not _holds(name, bound, other):
        return (
            f"; {d.describe()} draws only {beyond}: its whole range is outside the "
            f"field's ({rule})"
        )
    side = "low" if name in ("gt", "ge") else "high"
    return (
        f"; {d.describe()} draws {beyond} here ({side} {end:g}): narrow its range to "
        f"within the field's ({rule})"
    )


def _holds(name: str, bound: float, value: float) -> bool:
    """Whether ``value`` keeps the bound ``name`` (``gt``, ``ge``, ``lt``, ``le``) of ``bound``."""
    return {
        "gt": value > bound,
        "ge": value >= bound,
        "lt": value < bound,
        "le": value <= bound,
    }[name]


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
