"""What the report modules share: the limit verdict of a summary row and HTML tables.

A row with ``limits_rel_tol`` has its excesses (``drive_excess_<act>``,
``max_drive_violation``, ``max_f_int_violation``) from the limits check
(:mod:`studies.limits_check`) at that relative tolerance — 1e-9 for an inverse
dynamics, the plan's ``[plan] violation_tol`` for a plan — so any excess
above 0 is beyond a limit, as the row's status and ``exceeds_limits_samples``
say. A row written before that column existed has the raw excesses: an excess
above :data:`LIMIT_RTOL` × the row's largest finite force is beyond. Either
way an excess that is not a finite number (NaN, inf) is beyond.
"""

from __future__ import annotations

import functools
import html
import math
from typing import Any

#: Relative tolerance of a limit in a summary without ``limits_rel_tol``: an excess
#: below LIMIT_RTOL × the row's largest force (peak drive or internal force, N) is
#: round-off, not a violation (4.55e-13 N is not).
LIMIT_RTOL = 1e-9


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int | float):
        return float(v)
    return None


def force_scale(row: dict[str, Any]) -> float:
    """The row's largest finite force (peak drive or internal force, N), at least 1."""
    forces = [_number(v) for k, v in row.items() if k.startswith("peak_drive_")]
    forces.append(_number(row.get("peak_f_int")))
    return max([abs(f) for f in forces if f is not None and math.isfinite(f)] + [1.0])


def beyond(row: dict[str, Any], key: str) -> bool | None:
    """Whether the row's excess ``key`` (N) is beyond its limit; None without a number.

    Above 0 for a row with ``limits_rel_tol`` (already the limits check's),
    above :data:`LIMIT_RTOL` × :func:`force_scale` for an older row; an
    excess that is not finite always.
    """
    excess = _number(row.get(key))
    if excess is None:
        return None
    if not math.isfinite(excess):
        return True
    if _number(row.get("limits_rel_tol")) is not None:
        return excess > 0.0
    return excess > LIMIT_RTOL * force_scale(row)


def holds_limits(row: dict[str, Any]) -> bool:
    """Whether a row is ok and holds every drive and internal-force limit (:func:`beyond`).

    A row with ``infeasible_samples`` does not, even when its excesses are
    within its tolerance: a plan re-checked by a limit-aware allocation that
    found samples no allocation holds within the strict bounds (a free plan
    riding a bound between its grid points) is ``ok`` at its
    ``violation_tol``, but it is beyond a bound there, and a ranking crowns
    no such row.
    """
    if row.get("status") != "ok":
        return False
    infeasible = _number(row.get("infeasible_samples"))
    if infeasible is not None and infeasible > 0:
        return False
    return not any(beyond(row, k) for k in ("max_drive_violation", "max_f_int_violation"))


def with_unit(column: str) -> str:
    """``peak_drive_1z [N]``: a summary column's name with its unit (the dataset's), if any."""
    from studies.dataset import summary_unit

    unit = summary_unit(column)
    return f"{column} [{unit}]" if unit and unit != "1" else column


def short_number(value: float) -> str:
    """The shortest text that reads back as ``value``: ``1700``, ``0.005``, ``2.05e+11``.

    Python's shortest round-trip digits, positional from 1e-4 to 1e6 (without
    a trailing ``.0``), in the ``%g`` style beyond.
    """
    if value != 0.0 and not 1e-4 <= abs(value) < 1e6:
        for digits in range(1, 18):
            text = f"{value:.{digits}g}"
            if float(text) == value:
                return text
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def grid_point(paths: list[str], row: dict[str, Any]) -> str:
    """A row's grid values as a label: ``rods.3.E=2.05e+11 Pa, allocation.method=dc``.

    Each path without its ``mechanism.`` prefix, each number at the fewest
    digits that still tell it from any other value (it reads back as itself,
    so two grid points never share a label) and with its field's unit.
    """
    parts = []
    for path in paths:
        value = row.get(path)
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        unit = _unit(path) if number else ""
        if isinstance(value, float) and math.isfinite(value):
            value = short_number(value)
        label = f"{path.removeprefix('mechanism.')}={value}"
        parts.append(label + (f" {unit}" if unit not in ("", "1") else ""))
    return ", ".join(parts)


@functools.lru_cache(maxsize=256)
def _unit(path: str) -> str:
    from studies.dataset import summary_unit

    return summary_unit(path)


def _table(header: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v)
