"""Tests for studies.report_verdict: a sampling study's strategies by their risk and margins."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from studies.report_uncertainty import proportion_ci
from studies.report_verdict import margins, percent, study_verdict

LIMITS = {"drive": {"2z": [-4000.0, 1800.0], "3z": [-1500.0, 1500.0]}, "internal_force": 500.0}


def row(case, method, *, status="ok", p2z=1000.0, p3z=1000.0, f_int=100.0, unconverged=0):
    """A summary row of analysis ``id``: its peaks, and excesses that agree with them."""
    over = max(p2z - 1800.0, p3z - 1500.0, 0.0)
    return {
        "case": case,
        "analysis": "id",
        "method": method,
        "status": status,
        "peak_drive_2z": p2z,
        "peak_drive_3z": p3z,
        "peak_f_int": f_int,
        "max_drive_violation": over,
        "max_f_int_violation": max(f_int - 500.0, 0.0),
        "limits_rel_tol": 1e-9,
        "friction_not_converged": unconverged,
    }


@pytest.mark.parametrize(
    ("p", "text"),
    [(0.203125, "20.3 %"), (0.0021, "0.21 %"), (0.00024, "0.024 %"), (0.0, "0 %"),
     (1.0, "100.0 %"), (math.nan, "—")],
)
def test_a_probability_reads_as_a_percentage(p, text):
    assert percent(p) == text


def test_the_margins_are_to_the_nearer_bound_magnitude_and_clear_only_round_off():
    rows = [
        row("a", "qp", p2z=1700.0, p3z=1400.0, f_int=450.0),  # 100 N to 2z's 1800, 100 to 3z
        row("b", "qp", p2z=1800.0 + 3e-10, p3z=1200.0, f_int=500.0 - 2e-10),  # on the bounds
        row("c", "qp", p2z=1850.0, p3z=900.0, f_int=20.0),  # 50 N beyond 2z
        row("d", "qp", status="failed"),  # no figures: not in the margins
    ]
    cases = {c: LIMITS for c in "abcd"}
    m = margins(rows, cases)
    np.testing.assert_array_equal(m.drive, [100.0, 0.0, -50.0])
    np.testing.assert_array_equal(m.internal, [50.0, 0.0, 480.0])
    assert m.worst_drive == -50.0 and m.worst_internal == 0.0
    # the 1 % quantile of three cases is their smallest
    assert m.kept_drive == -50.0 and m.kept_internal == 0.0
    # round-off is 1e-9 of the larger bound magnitude, 4e-6 N for 2z's [-4000, 1800]:
    # 1e-5 N over stays an excess
    (left,) = margins([row("e", "qp", p2z=1800.0 + 1e-5)], {"e": LIMITS}).drive
    assert left == pytest.approx(-1e-5, rel=1e-6)


def test_the_strategies_are_ordered_by_risk_and_none_that_broke_a_limit_is_named_best():
    rows, limits = [], {}
    for k in range(40):
        case = f"case-{k:04d}"
        limits[case] = LIMITS
        rows.append(row(case, "dc", p2z=1900.0 if k < 10 else 1500.0))  # 10 beyond
        rows.append(row(case, "qp", p2z=1800.0 if k else 1800.3, unconverged=int(k == 0)))
        rows.append(row(case, "mp", status="failed" if k < 2 else "ok"))  # 2 failed
    study = SimpleNamespace(
        sampling=object(),
        cases=[SimpleNamespace(case_id=c, limits=v) for c, v in limits.items()],
    )
    html = study_verdict(rows, study, [])
    assert "<h2>Which strategy keeps the limits</h2>" in html
    body = html[html.index("<tbody>") : html.index("</tbody>")]
    order = [body.index(f"<td>{m}</td>") for m in ("qp", "mp", "dc")]
    assert order == sorted(order)  # 1, then 2 (failed counted as beyond), then 10 of 40
    low, high = proportion_ci(10, 40)
    assert f"10 of 40</td><td>25.0 % ({percent(low)}–{percent(high)})" in body
    assert "2 of 40" in body
    assert "1 of 40 (1 with friction not converged)" in body  # qp's one excess is doubtful
    assert "No strategy held every limit in every case. Fewest beyond a limit: qp, 1 of 40" in html
    assert "best:" not in html.lower()
    # one that held in every case is said so, with the bound the study can promise
    held = [r for r in rows if r["method"] == "dc" and r["peak_drive_2z"] < 1800.0]
    text = study_verdict(held, study, [])
    assert f"dc held every limit in all 30 cases: the probability of exceeding one is below " \
        f"{percent(proportion_ci(0, 30)[1])}" in text
    # a grid or zip study has no such section
    assert study_verdict(rows, SimpleNamespace(sampling=None, cases=[]), []) == ""
