"""Extra report sections for particular studies (the paper reproduction's Table II)."""

from __future__ import annotations

import html
from typing import Any

from studies.sweep import Study

#: The paper's Table II solution times, ms (Intel i7-9750H, MATLAB; scope not stated).
PAPER_TABLE_II_MS = {"dc": 13.85, "mp": 31.68}


def extra_report_html(study: Study, rows: list[dict[str, Any]]) -> str:
    """Table II beside our times when the study compares dc and mp."""
    ours: dict[str, list[float]] = {}
    for r in rows:
        if r.get("status") == "ok" and r["method"] in PAPER_TABLE_II_MS and r.get("seconds"):
            ours.setdefault(r["method"], []).append(1e3 * float(r["seconds"]))
    if set(ours) != set(PAPER_TABLE_II_MS):
        return ""
    body = "".join(
        f"<tr><td>{m}</td><td>{PAPER_TABLE_II_MS[m]:.2f}</td><td>{min(v):.2f}</td></tr>"
        for m, v in ours.items()
    )
    ratio_paper = PAPER_TABLE_II_MS["dc"] / PAPER_TABLE_II_MS["mp"]
    ratio_ours = min(ours["dc"]) / min(ours["mp"])
    return (
        "<h2>Solution time beside the paper's Table II</h2>"
        "<p>The paper's times are MATLAB on an i7-9750H, for Eq. 69 (what they cover is not "
        "stated); ours are the whole inverse dynamics per case (kinematics, Newton–Euler, "
        "friction fixed point, allocation), best over the cases, on this machine.</p>"
        "<table><tr><th>method</th><th>paper (ms)</th><th>posture-align (ms)</th></tr>"
        f"{body}<tr><td>dc/mp</td><td>{ratio_paper:.3f}</td><td>{ratio_ours:.3f}</td></tr>"
        f"</table><p>{html.escape('')}</p>"
    )
