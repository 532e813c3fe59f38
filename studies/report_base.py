"""The report's section on the machine and its limits: what a reader needs beside the numbers.

A colleague handed ``report.html`` alone should not need the study's files to
know which machine was computed and which bounds its verdicts are against:
the machine's mobility (degrees of freedom, coordinates, actuators,
redundancy) as its first case builds it, each actuator's drive bounds and
the internal-force bound (marked where the cases differ, a bound swept), the
first case as run (every default filled in), and the files the cases read
with their SHA-256.
"""

from __future__ import annotations

import html
import json
from typing import TYPE_CHECKING, Any

from posture_align.errors import PostureAlignError
from studies.report_rows import _table

if TYPE_CHECKING:
    from studies.sweep import Study

__all__ = ["base_html", "bound_rows"]


def bound_rows(study: Study) -> list[list[Any]]:
    """One row per bound: name, lower, upper (N), and how the cases differ ('' alike).

    The drive bounds by actuator, then ``f_int``'s upper bound, from each
    case's resolved limits (:attr:`studies.sweep.CaseSpec.limits`), shown as
    the first case has them.
    """
    limits = [c.limits for c in study.cases if c.limits]
    if not limits:
        return []
    first = limits[0]
    rows: list[list[Any]] = []
    for name, (lo, hi) in first.get("drive", {}).items():
        seen = {tuple(c.get("drive", {}).get(name, (lo, hi))) for c in limits}
        rows.append([f"drive {name}", lo, hi, _spread(seen)])
    if "internal_force" in first:
        seen = {(c.get("internal_force"),) for c in limits}
        rows.append(["internal force ‖f_int‖", None, first["internal_force"], _spread(seen)])
    return rows


def _spread(seen: set[tuple[Any, ...]]) -> str:
    """'' when every case has the same bound, else how many values it takes."""
    return f"varies over the cases ({len(seen)} values)" if len(seen) > 1 else ""


def _first_case(study: Study) -> tuple[str, str]:
    """The first case's machine in one line, and the case as run as indented JSON.

    The line is :meth:`Mechanism.mobility`, or why the case does not build
    (the JSON is then ''); the JSON is :func:`studies.provenance.resolved_config`.
    """
    from studies.case import build_case
    from studies.config import validate_case
    from studies.provenance import resolved_config

    first = study.cases[0]
    try:
        case = build_case(validate_case(first.data), study.base_dir, first.case_id)
    except PostureAlignError as exc:
        return f"the first case does not build ({exc})", ""
    config = resolved_config(case)
    kinds = {a.kind for a in study.analyses}
    if kinds == {"plan"}:  # a plan study runs the planned motion: the default trajectory,
        config.pop("trajectory", None)  # shown, would read as what the cases ran
    elif "plan" not in kinds:  # and an inverse-dynamics study plans nothing
        config.pop("plan", None)
        config.pop("path", None)
    text = json.dumps(config, indent=1, ensure_ascii=False, default=str)
    return case.mechanism.mobility(), text


def base_html(study: Study | None) -> str:
    """The section "Machine and limits" (empty without a study or its cases)."""
    if study is None or not study.cases:
        return ""
    mechanism = study.cases[0].data.get("mechanism") or {}
    layout = "its own positioners" if mechanism.get("positioners") else (
        f"preset {mechanism.get('preset', 'wang2023')}"
    )
    mobility, resolved = _first_case(study)
    parts = [
        "<h2>Machine and limits</h2>",
        f"<p>Machine of the first case ({html.escape(layout)}): "
        f"{html.escape(mobility)}. The verdicts of every table and plot are against "
        "the bounds below (N), each case's own where a bound is swept.</p>",
    ]
    if resolved:
        parts.append(
            "<details><summary>The first case as run, every default filled in (SI units: "
            "its trajectory or path and plan, friction, masses, rods, limits and allocation, "
            "the tables its analyses do not read left out; the swept values differ by case, "
            "see the summary)</summary><pre>"
            + html.escape(resolved) + "</pre></details>"
        )
    said = study.notes
    if said:  # what loading the cases warned about, with the run, not only on its terminal
        parts.append(
            "<p><b>Warnings when the cases were loaded</b> (values that look like a slip of "
            "units, a positioner without an actuator, a motion file's rate columns not used "
            "or not fitting its positions):</p><ul>"
            + "".join(f"<li>{html.escape(t)}</li>" for t in said) + "</ul>"
        )
    rows = bound_rows(study)
    if rows:
        parts.append(_table(["bound", "lower (N)", "upper (N)", "over the cases"], rows))
    parts.append(
        f"<p>Study digest <code>{html.escape(study.digest)}</code> (as in "
        "<code>study.json</code>): the hash of the analyses, every case and the content of "
        "every file they read, and the tool's version; the same digest is the same study.</p>"
    )
    if study.inputs:
        parts += [
            "<p>Files the cases read, with the SHA-256 of the content the study ran on:</p>",
            _table(["file", "SHA-256"], [[k, v] for k, v in sorted(study.inputs.items())]),
        ]
    return "".join(parts)
