"""Which time series a study stores: ``[study] series``.

A study's rows carry their time series as ``series_<column>`` list columns
(:mod:`studies.dataset`). ``series`` chooses which:

- ``"all"`` (default): every column, as ``forces.csv`` (and ``status``) or,
  for a plan, ``trajectory.csv`` then ``forces.csv`` name them;
- ``"none"``: none (the rows hold the metrics and the configuration only);
- a list of column names and glob patterns (:func:`fnmatch.fnmatchcase`:
  ``*``, ``?``, ``[seq]``; case-sensitive), names without the ``series_``
  prefix: ``["t", "drive_*", "f_int", "status"]`` keeps the columns any of
  them matches, in the order of ``"all"``.

The columns each analysis would store are known from the machine before any
case runs (:func:`analysis_columns`), so a pattern that matches none of them
is refused with the study (:func:`check_patterns`). The selection is applied
where the series are made (:func:`inverse_dynamics_series`,
:func:`plan_series`): a column not kept is never computed, copied or written;
the metrics of the row are computed from the full result as always.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping, Sequence
from fnmatch import fnmatchcase
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from studies.store import CaseSeries

__all__ = [
    "SERIES_ALL",
    "SERIES_NONE",
    "analysis_columns",
    "check_patterns",
    "check_setting",
    "describe",
    "inverse_dynamics_series",
    "patterns",
    "plan_names",
    "plan_series",
    "selected",
]

#: Store every series column (the default).
SERIES_ALL = "all"
#: Store no series column.
SERIES_NONE = "none"
#: The text column of an inverse-dynamics row's series: each sample's status.
STATUS = "status"
#: A series column that a prefixed pattern names (a user's likely slip).
_PREFIX = "series_"

#: What ``series`` takes (a study field's type).
SeriesSetting = str | list[str]


def check_setting(value: Any) -> SeriesSetting:
    """The ``[study] series`` value, checked in form (the columns are checked later).

    Raises
    ------
    ValueError
        For anything but ``"all"``, ``"none"`` or a non-empty list of
        non-empty strings.
    """
    expected = (
        'expected "all", "none" or a list of column names and glob patterns, '
        'e.g. ["t", "drive_*", "f_int"]'
    )
    if isinstance(value, str):
        if value in (SERIES_ALL, SERIES_NONE):
            return value
        if value.strip().lower() in (SERIES_ALL, SERIES_NONE):
            raise ValueError(f'{expected} (lower case: "{value.strip().lower()}")')
        raise ValueError(f"{expected} (a single pattern goes in a list: [{json.dumps(value)}])")
    if not isinstance(value, list):
        raise ValueError(expected)
    if not value:
        raise ValueError('an empty list; write series = "none" to store no time series')
    if any(not isinstance(p, str) or not p for p in value):
        raise ValueError(f"every pattern must be a non-empty string; {expected}")
    return value


def patterns(setting: SeriesSetting) -> tuple[str, ...] | None:
    """The patterns of a setting: None for ``"all"``, () for ``"none"``, else the list's."""
    if setting == SERIES_ALL:
        return None
    if setting == SERIES_NONE:
        return ()
    return tuple(setting)


def describe(setting: SeriesSetting) -> str:
    """What the dataset holds of the time series, in a sentence; ``""`` for ``"all"``."""
    pats = patterns(setting)
    if pats is None:
        return ""
    if not pats:
        return (
            'Time series: none stored (study.series = "none"); results/ holds the metrics '
            "and each case's configuration, which reruns the case alone to get them."
        )
    return (
        f"Time series: only the columns matching {json.dumps(list(pats))} are stored in "
        "results/ (study.series); each case's configuration reruns the case alone to get "
        "the others."
    )


@functools.lru_cache(maxsize=256)
def _picked(names: tuple[str, ...], pats: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(n for n in names if any(fnmatchcase(n, p) for p in pats))


def selected(names: Sequence[str], setting: SeriesSetting) -> list[str]:
    """The names the setting keeps, in their order (every name for ``"all"``)."""
    pats = patterns(setting)
    return list(names) if pats is None else list(_picked(tuple(names), pats))


def plan_names(joints: Sequence[str], actuators: Sequence[str]) -> list[str]:
    """A plan's series columns: ``trajectory.csv``'s, then ``forces.csv``'s.

    A column of ``forces.csv`` that ``trajectory.csv`` also has (``t`` and the
    pose) is ``force_<name>``.
    """
    from studies.output import TRAJECTORY_COLUMNS, forces_names

    own = set(TRAJECTORY_COLUMNS)
    forces = forces_names(joints, actuators)
    return [*TRAJECTORY_COLUMNS, *(f"force_{n}" if n in own else n for n in forces)]


def analysis_columns(
    mechanism: Any, analyses: list[dict[str, Any]], labels: list[str]
) -> dict[str, list[str]]:
    """Each analysis label → the series columns its rows would store with ``"all"``.

    Known from the machine (its joint and actuator names), before any case
    runs: an inverse-dynamics or compare row the columns of ``forces.csv``
    and ``status``, a plan row :func:`plan_names`. ``labels`` are the
    analyses' (:func:`studies.analyses.analysis_labels`).
    """
    from studies.output import forces_names

    joints, actuators = mechanism.joint_names, mechanism.actuator_names
    out = {}
    for label, a in zip(labels, analyses, strict=True):
        out[label] = (
            plan_names(joints, actuators)
            if a["kind"] == "plan"
            else [*forces_names(joints, actuators), STATUS]
        )
    return out


def check_patterns(setting: SeriesSetting, known: Mapping[str, Sequence[str]]) -> list[str]:
    """The problems of a pattern list: each pattern no series column of any analysis matches.

    ``known`` is :func:`analysis_columns` (over every case of the study); one
    line naming ``study.series``, the patterns and the columns there are.
    """
    pats = patterns(setting)
    if not pats:
        return []
    every = dict.fromkeys(n for cols in known.values() for n in cols)
    bad = [p for p in pats if not any(fnmatchcase(n, p) for n in every)]
    if not bad:
        return []
    from studies.config import echo

    groups: dict[tuple[str, ...], list[str]] = {}
    for label, cols in known.items():
        groups.setdefault(tuple(cols), []).append(label)
    listing = "; ".join(
        f"{', '.join(labels)}: {' '.join(cols)}" for cols, labels in groups.items()
    )
    hint = (
        f" (names are without the {_PREFIX!r} prefix)"
        if any(p.startswith(_PREFIX) for p in bad)
        else ""
    )
    what = "matches" if len(bad) == 1 else "match"
    return [
        f"study.series: {', '.join(echo(p) for p in bad)} {what} no time-series column of "
        f"any analysis{hint}; a name or a case-sensitive glob pattern (* ? [seq]) of "
        f"these columns, per analysis: {listing}"
    ]


def inverse_dynamics_series(result: Any, setting: SeriesSetting) -> CaseSeries | None:
    """An inverse-dynamics row's series as the setting keeps them; None when it keeps none.

    ``"all"``: every column of :func:`studies.output.forces_columns` and
    ``status`` (the matrix not copied). A list: only the kept columns are
    computed (:func:`studies.output.forces_subset`), the status texts only
    when ``status`` is kept.
    """
    from studies.output import forces_columns, forces_names, forces_subset, status_column
    from studies.store import CaseSeries

    pats = patterns(setting)
    if pats is None:
        names, cols = forces_columns(result)
        return CaseSeries.from_matrix(names, cols, {STATUS: status_column(result)})
    if not pats:
        return None
    names = forces_names(result.joint_names, result.problem.actuator_names)
    keep = selected([*names, STATUS], setting)
    if not keep:
        return None
    floats = [n for n in keep if n != STATUS]
    other = {STATUS: status_column(result)} if STATUS in keep else {}
    return CaseSeries.from_matrix(floats, forces_subset(result, floats), other)


def plan_series(result: Any, closure: Any, setting: SeriesSetting) -> dict[str, Any] | None:
    """A plan's series (:func:`plan_names`) as the setting keeps them; None when it keeps none.

    The dense trajectory is computed only when one of its columns is kept,
    the forces only those kept (:func:`studies.output.forces_subset`).
    """
    from studies.output import (
        TRAJECTORY_COLUMNS,
        forces_columns,
        forces_names,
        forces_subset,
        trajectory_values,
    )

    series: dict[str, Any] = {}
    pats = patterns(setting)
    if pats is None:
        values = trajectory_values(result, closure)
        series = {n: values[:, k] for k, n in enumerate(TRAJECTORY_COLUMNS)}
        names, cols = forces_columns(result.evaluation)
        series.update(
            {f"force_{n}" if n in series else n: cols[:, k] for k, n in enumerate(names)}
        )
        return series
    if not pats:
        return None
    ev = result.evaluation
    actuators = ev.problem.actuator_names
    names = plan_names(ev.joint_names, actuators)
    forces = forces_names(ev.joint_names, actuators)
    source = dict(zip(names[len(TRAJECTORY_COLUMNS) :], forces, strict=True))  # plan → forces
    keep = selected(names, setting)
    if not keep:
        return None
    trajectory = [n for n in keep if n not in source]
    if trajectory:
        values = trajectory_values(result, closure)
        series = {n: values[:, TRAJECTORY_COLUMNS.index(n)] for n in trajectory}
    kept = [n for n in keep if n in source]
    if kept:
        cols = forces_subset(ev, [source[n] for n in kept])
        series.update({n: cols[:, k] for k, n in enumerate(kept)})
    return series
