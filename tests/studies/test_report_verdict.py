"""Tests for studies.report_verdict: a sampling study's strategies by their risk and margins."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from studies.report_uncertainty import proportion_ci
from studies.report_verdict import margins, percent, study_verdict

LIMITS = {"drive": {"2z": [-4000.0, 1800.0], "3z": [-1500.0, 1500.0]}, "internal_force": 500.0}


def _excess(value: float, scale: float) -> float:
    """The limits check's excess: above max(1e-9 × the larger bound magnitude, 1e-9 N), else 0."""
    return value if value > max(1e-9 * scale, 1e-9) else 0.0


def row(case, method, *, status="ok", p2z=1000.0, p3z=1000.0, f_int=100.0, unconverged=0,
        ex2z=None):
    """A summary row of analysis ``id``: its peaks, and excesses that agree with them.

    ``ex2z`` gives 2z's excess where the peak alone does not tell (a negative drive).
    """
    e2z = _excess(p2z - 1800.0, 4000.0) if ex2z is None else ex2z
    e3z = _excess(p3z - 1500.0, 1500.0)
    over = max(e2z, e3z, 0.0)
    return {
        "drive_excess_2z": e2z,
        "drive_excess_3z": e3z,
        "case": case,
        "analysis": "id",
        "method": method,
        "status": status,
        "peak_drive_2z": p2z,
        "peak_drive_3z": p3z,
        "peak_f_int": f_int,
        "max_drive_violation": over,
        "max_f_int_violation": _excess(f_int - 500.0, 500.0),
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
    # of three cases, 99 % is all three: their smallest
    assert m.kept_drive == -50.0 and m.kept_internal == 0.0
    # round-off is 1e-9 of the larger bound magnitude, 4e-6 N for 2z's [-4000, 1800]:
    # 1e-5 N over stays an excess
    (left,) = margins([row("e", "qp", p2z=1800.0 + 1e-5)], {"e": LIMITS}).drive
    assert left == pytest.approx(-1e-5, rel=1e-6)
    # a drive of -2000 N within [-4000, 1800] (peak |drive| 2000, excess 0) is no excess:
    # its margin is not known from the peak, and at least 0
    (negative,) = margins([row("f", "qp", p2z=2000.0, ex2z=0.0)], {"f": LIMITS}).drive
    assert negative == 0.0
    # a summary without the excess columns falls back on the peak alone
    old = {k: v for k, v in row("g", "qp", p2z=1700.0).items() if not k.startswith("drive_")}
    assert margins([old], {"g": LIMITS}).drive.tolist() == [100.0]


def test_the_margin_kept_by_99_percent_is_the_largest_that_99_percent_keep():
    # 200 cases of margins 1, 2, …, 200 N to 3z's bound: 198 (99 %) keep at least 3 N,
    # 197 at least 4 N
    rows = [row(f"c{k}", "dc", p2z=0.0, p3z=1500.0 - (k + 1)) for k in range(200)]
    m = margins(rows, {f"c{k}": LIMITS for k in range(200)})
    assert m.worst_drive == 1.0 and m.kept_drive == 3.0
    assert np.sum(m.drive >= m.kept_drive) >= 0.99 * 200 > np.sum(m.drive >= 4.0)


def test_the_strategies_are_ordered_by_risk_and_none_that_broke_a_limit_is_named_best():
    rows, limits = [], {}
    for k in range(40):
        case = f"case-{k:04d}"
        limits[case] = LIMITS
        rows.append(row(case, "dc", p2z=1900.0 if k < 10 else 1500.0))  # 10 beyond
        rows.append(row(case, "qp", p2z=1800.0 if k else 1800.3, unconverged=int(k == 0)))
        rows.append(row(case, "mp", status="failed" if k < 2 else "ok"))  # 2 failed
    for r in rows:  # the input drawn for each case
        r["mechanism.platform.mass"] = 500.0 + int(r["case"][-4:])
    study = SimpleNamespace(
        sampling=object(),
        cases=[SimpleNamespace(case_id=c, limits=v) for c, v in limits.items()],
        sampled=["mechanism.platform.mass"],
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
    # each strategy's cases of least drive margin, with the inputs drawn for them: dc's
    # are its 10 beyond 2z by 100 N (the first three by case), qp's the one 0.3 N over
    least = html[html.index("cases of least drive margin") :]
    assert "<th>mechanism.platform.mass [kg]</th>" in least
    assert "<td>dc</td><td>case-0000</td><td>-100</td><td>500</td>" in least
    assert "<td>dc</td><td>case-0002</td><td>-100</td><td>502</td>" in least
    assert "<td>qp</td><td>case-0000</td><td>-0.3</td><td>500</td>" in least
    assert least.count("<td>dc</td>") == 3
    # one that held in every case is said so, with the bound the study can promise
    held = [r for r in rows if r["method"] == "dc" and r["peak_drive_2z"] < 1800.0]
    text = study_verdict(held, study, [])
    assert f"dc held every limit in all 30 cases: the probability of exceeding one is below " \
        f"{percent(proportion_ci(0, 30)[1])}" in text
    # a grid or zip study has no such section
    assert study_verdict(rows, SimpleNamespace(sampling=None, cases=[], sampled=[]), []) == ""
