"""Extra report sections for particular studies (the paper reproduction's Table II)."""

from __future__ import annotations

import html
from typing import Any

from studies.sweep import Study

#: The paper's Table II solution times, ms (Intel i7-9750H, MATLAB; scope not stated).
PAPER_TABLE_II_MS = {"dc": 13.85, "mp": 31.68}


def _papers_machine(data: dict[str, Any]) -> bool:
    """Whether a case's machine is the paper's as the preset gives it: nothing changed."""
    mechanism = data.get("mechanism") or {}
    return set(mechanism) <= {"preset"} and mechanism.get("preset", "wang2023") == "wang2023"


def extra_report_html(study: Study, rows: list[dict[str, Any]]) -> str:
    """The paper's Table II when the study compares dc and mp — without a timing of ours.

    Only for a study of the paper's machine as its preset gives it (no mass,
    friction, rod or layout of its own): the table describes that machine;
    beside a tolerance study of varied parts it would be beside the point.

    A study's per-case wall time is not a measurement of a method's speed
    (whichever method runs first pays the warm-up; nothing is repeated or
    interleaved), so none is shown beside the paper's; the benchmark that
    measures it properly is named instead.
    """
    methods = {r["method"] for r in rows if r.get("status") == "ok"}
    if not set(PAPER_TABLE_II_MS) <= methods or not all(
        _papers_machine(c.data) for c in study.cases
    ):
        return ""
    body = "".join(
        f"<tr><td>{html.escape(m)}</td><td>{t:.2f}</td></tr>" for m, t in PAPER_TABLE_II_MS.items()
    )
    ratio_paper = PAPER_TABLE_II_MS["dc"] / PAPER_TABLE_II_MS["mp"]
    return (
        "<h2>The paper's Table II</h2>"
        "<p>The paper's solution times, MATLAB on an i7-9750H, for Eq. 69 (what they cover is "
        "not stated). This study's wall times are not comparable and are not shown: each case "
        "runs once, unrepeated, and whichever method runs first pays the warm-up. "
        "<code>python benchmarks/inverse_dynamics.py</code> measures the methods as a "
        "benchmark does (after a warm-up, per sample, best of repeated runs in one process) "
        "and prints the dc/mp ratio beside the paper's.</p>"
        "<table><tr><th>method</th><th>paper (ms)</th></tr>"
        f"{body}<tr><td>dc/mp</td><td>{ratio_paper:.3f}</td></tr></table>"
    )
