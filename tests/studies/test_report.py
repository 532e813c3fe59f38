"""The study report's ranking: limit-breaking rows never win, ties are ties, no wall time."""

from __future__ import annotations

from studies.report import LIMIT_RTOL, TIE_RTOL, best_strategies, holds_limits, ranked_metrics


def row(case, method, peak, f_int, drive_violation=0.0, f_int_violation=0.0, status="ok"):
    return {
        "case": case,
        "analysis": "compare",
        "method": method,
        "peak_drive_1z": peak,
        "peak_drive_2x": 10.0,
        "peak_f_int": f_int,
        "max_drive_violation": drive_violation,
        "max_f_int_violation": f_int_violation,
        "seconds": {"dc": 0.001, "mp": 0.5, "qp": 2.0}.get(method, 1.0),
        "status": status,
    }


def test_a_row_that_breaks_a_limit_is_never_crowned():
    # dc has the lowest peaks but exceeds a drive bound by 445 N and f_int by 435 N.
    rows = [
        row("c0", "dc", 1500.0, 100.0, drive_violation=445.0, f_int_violation=435.0),
        row("c0", "qp", 1600.0, 200.0),
        row("c0", "mp", 1700.0, 0.0),
    ]
    best = {metric: strategy for metric, strategy, *_ in best_strategies(rows)}
    assert best["peak_drive_1z"] == "compare:qp"
    assert best["peak_f_int"] == "compare:mp"
    assert "dc" not in " ".join(best.values())
    assert not holds_limits(rows[0]) and holds_limits(rows[1])


def test_round_off_is_not_a_violation():
    # 4.55e-13 N over a bound of a 1.5 kN drive is round-off; 1e-3 N is not.
    assert holds_limits(row("c0", "qp", 1500.0, 100.0, drive_violation=4.55e-13))
    assert not holds_limits(row("c0", "qp", 1500.0, 100.0, drive_violation=1e-3))
    assert 4.55e-13 < LIMIT_RTOL * 1500.0 < 1e-3


def test_ties_are_reported_as_ties():
    # 4e-15 N apart: a tie, not a win; both are best in the case.
    rows = [row("c0", "dc", 1500.0, 100.0), row("c0", "wpinv", 1500.0 + 4e-15, 100.0)]
    rows.append(row("c0", "mp", 1500.0 * (1 + 10 * TIE_RTOL), 100.0))
    out = {metric: (strategy, wins) for metric, strategy, _, wins, _ in best_strategies(rows)}
    assert out["peak_drive_1z"] == ("compare:dc = compare:wpinv", 1)
    assert out["peak_f_int"][0] == "compare:dc = compare:mp = compare:wpinv"


def test_wall_time_is_never_ranked():
    rows = [row("c0", "dc", 1500.0, 100.0), row("c0", "mp", 1600.0, 0.0)]
    assert "seconds" not in ranked_metrics(rows)
    assert "seconds" not in {metric for metric, *_ in best_strategies(rows)}
    # the actuators come from the rows, whatever the machine
    assert ranked_metrics(rows)[:2] == ["peak_drive_1z", "peak_drive_2x"]
