"""What the report modules share: the limit verdict of a summary row and HTML tables."""

from __future__ import annotations

import html
from typing import Any

#: Relative tolerance of a limit: an excess below LIMIT_RTOL × the row's largest force
#: (peak drive or internal force, N) is round-off, not a violation (4.55e-13 N is not).
LIMIT_RTOL = 1e-9


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int | float):
        return float(v)
    return None


def holds_limits(row: dict[str, Any]) -> bool:
    """Whether a row is ok and holds every drive and internal-force limit (see LIMIT_RTOL)."""
    if row.get("status") != "ok":
        return False
    forces = [_number(v) for k, v in row.items() if k.startswith("peak_drive_")]
    scale = max(
        [abs(f) for f in forces if f is not None]
        + [abs(_number(row.get("peak_f_int")) or 0.0), 1.0]
    )
    for key in ("max_drive_violation", "max_f_int_violation"):
        excess = _number(row.get(key))
        if excess is not None and excess > LIMIT_RTOL * scale:
            return False
    return True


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
