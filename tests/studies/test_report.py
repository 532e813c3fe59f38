"""The study report's ranking: limit-breaking rows never win, ties are ties, no wall time."""

from __future__ import annotations

from studies.report import LIMIT_RTOL, TIE_RTOL, best_strategies, holds_limits, ranked_metrics
from studies.report_rank import ROUNDOFF_RTOL, tie_tolerance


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
    best = {b.metric: b.best for b in best_strategies(rows)}
    assert best["peak_drive_1z"] == "compare:qp"
    assert best["peak_f_int"] == "compare:mp"
    assert "dc" not in " ".join(best.values())
    assert not holds_limits(rows[0]) and holds_limits(rows[1])


def test_a_strategy_that_breaks_limits_where_it_would_look_worse_is_not_crowned():
    # A is the lowest in the easy cases c0, c1 and breaks a limit in the hard ones c2, c3,
    # where it would be the highest. Averaged over its own ok cases only, A (100 N) would
    # beat B (205 N); like for like, A is not eligible and B is best over all 4 cases.
    rows = [
        row("c0", "A", 100.0, 10.0),
        row("c1", "A", 100.0, 10.0),
        row("c2", "A", 900.0, 10.0, drive_violation=50.0, status="infeasible"),
        row("c3", "A", 900.0, 10.0, drive_violation=50.0),  # ok status, excess: still beyond
        row("c0", "B", 110.0, 20.0),
        row("c1", "B", 110.0, 20.0),
        row("c2", "B", 300.0, 20.0),
        row("c3", "B", 300.0, 20.0),
    ]
    ranking = {b.metric: b for b in best_strategies(rows)}
    peak = ranking["peak_drive_1z"]
    assert peak.best == "compare:B" and peak.mean == 205.0
    assert (peak.used, peak.cases, peak.idle) == (4, 4, 0)
    assert peak.flagged == {"compare:A": (2, 0)} and peak.eligible == ("compare:B",)
    assert all("compare:A" not in b.best for b in ranking.values())
    # the table says so
    from studies.report_rank import ranking_html

    text = ranking_html(rows)
    assert "compare:A: beyond a limit in 2 of 4" in text and "not eligible" in text
    assert "<td>4 of 4</td>" in text


def test_the_means_are_over_the_same_cases_and_what_is_left_out_is_counted():
    rows = [
        row("c0", "dc", 100.0, 10.0),
        row("c0", "mp", 120.0, 10.0),
        row("c1", "dc", 500.0, 10.0),
        row("c1", "mp", 200.0, None),  # no internal force here: c1 is left out for it only
        row("c2", "dc", 300.0, 10.0),
        row("c2", "mp", 250.0, 10.0),
        row("c2", "qp", 0.0, 0.0, status="failed"),  # qp failed: not eligible
        {"case": "c3", "analysis": "compare", "method": "-", "status": "failed"},  # no run
    ]
    ranking = {b.metric: b for b in best_strategies(rows)}
    peak, f_int = ranking["peak_drive_1z"], ranking["peak_f_int"]
    # dc and mp over c0, c1, c2 (dc 300, mp 190); c3, where nothing ran, is counted
    assert (peak.best, peak.mean) == ("compare:mp", 190.0)
    assert (peak.used, peak.cases, peak.idle) == (3, 4, 1)
    assert peak.flagged == {"compare:qp": (0, 3)}  # no row in c0, c1; failed in c2
    assert (f_int.used, f_int.best) == (2, "compare:dc = compare:mp")
    from studies.report_rank import ranking_html

    text = ranking_html(rows)
    assert "compare:qp: failed in 3 of 3" in text
    left = "1 where no strategy ran, 1 without a value of every eligible strategy"
    assert f"2 of 4 (left out: {left})" in text


def test_strategies_of_different_analyses_are_ranked_apart_and_none_may_be_eligible():
    rows = [
        row("c0", "dc", 100.0, 10.0, drive_violation=5.0, status="infeasible"),
        row("c0", "mp", 120.0, 10.0),
        row("c1", "dc", 100.0, 10.0),
        row("c1", "mp", 120.0, 10.0, f_int_violation=5.0, status="infeasible"),
        {**row("c0", "dc", 90.0, 10.0), "analysis": "plan"},
    ]
    ranking = {(b.analysis, b.metric): b for b in best_strategies(rows)}
    none = ranking[("compare", "peak_drive_1z")]
    assert none.best == "" and none.mean is None and none.eligible == ()
    assert none.flagged == {"compare:dc": (1, 0), "compare:mp": (1, 0)}
    assert none.hopeless == 0  # each case has a strategy that held
    assert ranking[("plan", "peak_drive_1z")].best == "plan:dc"
    from studies.report_rank import ranking_html

    assert "none eligible" in ranking_html(rows)


def test_a_case_no_strategy_holds_is_left_out_and_counted_not_held_against_each():
    """c0 is a load no strategy carries (every row infeasible): held against each strategy it
    left none eligible and erased the ranking of the other cases. It is left out, counted,
    and the strategies are ranked on the cases where one held."""
    from studies.report_rank import ranking_html

    rows = [
        row("c0", "dc", 1400.0, 10.0, drive_violation=50.0, status="infeasible"),
        row("c0", "mp", 1500.0, 0.0, drive_violation=20.0, status="infeasible"),
        row("c1", "dc", 1450.0, 10.0),
        row("c1", "mp", 1500.0, 0.0),
        row("c2", "dc", 1460.0, 10.0),
        row("c2", "mp", 1480.0, 0.0, drive_violation=1.0, status="infeasible"),
    ]
    ranking = {b.metric: b for b in best_strategies(rows)}["peak_drive_1z"]
    assert ranking.hopeless == 1 and ranking.idle == 0
    assert ranking.flagged == {"compare:mp": (1, 0)}  # c2, not c0
    assert ranking.best == "compare:dc" and ranking.used == 2
    assert ranking.mean == pytest.approx((1450.0 + 1460.0) / 2)
    text = ranking_html(rows)
    assert "2 of 3 (left out: 1 where no strategy held every limit)" in text
    assert "compare:mp: beyond a limit in 1 of 2" in text
    # the strategy named best held every limit only where one held: it says so beside it
    assert (
        "compare:dc — it too is beyond a limit in 1 of 3 cases: those where no strategy "
        "held every limit" in text
    )


def test_a_plan_row_with_infeasible_samples_within_its_tolerance_is_not_eligible():
    """A free plan whose re-check found 8 samples no allocation holds (Cz 0.62 N over its
    2470 N bound, within violation_tol's 20 N): ok at its tolerance, but never crowned."""
    ok = {**row("c0", "free", 2470.62, 100.0), "analysis": "plan", "infeasible_samples": 8,
          "duration": 1.438, "limits_rel_tol": 5e-3}
    dc = {**row("c0", "dc", 2460.0, 0.0), "analysis": "plan", "infeasible_samples": 0,
          "duration": 1.447, "limits_rel_tol": 5e-3}
    assert not holds_limits(ok) and holds_limits(dc)
    ranking = {b.metric: b for b in best_strategies([ok, dc])}
    assert ranking["duration"].best == "plan:dc"
    assert ranking["duration"].flagged == {"plan:free": (1, 0)}


def test_round_off_is_not_a_violation():
    # 4.55e-13 N over a bound of a 1.5 kN drive is round-off; 1e-3 N is not.
    assert holds_limits(row("c0", "qp", 1500.0, 100.0, drive_violation=4.55e-13))
    assert not holds_limits(row("c0", "qp", 1500.0, 100.0, drive_violation=1e-3))
    assert 4.55e-13 < LIMIT_RTOL * 1500.0 < 1e-3


def test_ties_are_reported_as_ties():
    # 4e-15 N apart: a tie, not a win; both are best in the case.
    rows = [row("c0", "dc", 1500.0, 100.0), row("c0", "wpinv", 1500.0 + 4e-15, 100.0)]
    rows.append(row("c0", "mp", 1500.0 * (1 + 10 * TIE_RTOL), 100.0))
    out = {b.metric: (b.best, b.wins) for b in best_strategies(rows)}
    assert out["peak_drive_1z"] == ("compare:dc = compare:wpinv", 1)
    assert out["peak_f_int"][0] == "compare:dc = compare:mp = compare:wpinv"


def test_wall_time_is_never_ranked():
    rows = [row("c0", "dc", 1500.0, 100.0), row("c0", "mp", 1600.0, 0.0)]
    assert "seconds" not in ranked_metrics(rows)
    assert "seconds" not in {b.metric for b in best_strategies(rows)}
    # the actuators come from the rows, whatever the machine
    assert ranked_metrics(rows)[:2] == ["peak_drive_1z", "peak_drive_2x"]


# ----------------------------------------------------------------- sampling studies

import math  # noqa: E402 - the sections below test the uncertainty report

import pytest  # noqa: E402

from studies.report_uncertainty import (  # noqa: E402
    exceedances,
    proportion_ci,
    rank_correlations,
)


def test_clopper_pearson_interval_matches_its_closed_form_at_the_ends():
    # 0 of n: [0, 1 - (α/2)^(1/n)]; n of n: [(α/2)^(1/n), 1]
    low, high = proportion_ci(0, 64)
    assert low == 0.0 and high == pytest.approx(1 - 0.025 ** (1 / 64), rel=1e-9)
    low, high = proportion_ci(64, 64)
    assert high == 1.0 and low == pytest.approx(0.025 ** (1 / 64), rel=1e-9)
    low, high = proportion_ci(13, 64)
    assert low < 13 / 64 < high


def srow(case, method, peak_2z, f_int, violation=0.0, f_violation=0.0, status="ok"):
    return {
        "case": case,
        "analysis": "id",
        "method": method,
        "peak_drive_1z": 1000.0,
        "peak_drive_2z": peak_2z,
        "peak_f_int": f_int,
        "max_drive_violation": violation,
        "max_f_int_violation": f_violation,
        "status": status,
    }


def test_exceedance_counts_each_limit_and_only_actuators_the_summary_can_tell():
    symmetric = {
        "drive": {"1z": [-4000.0, 4000.0], "2z": [-1900.0, 1900.0]},
        "internal_force": 500.0,
    }
    rows = [
        srow("c0", "dc", 1950.0, 600.0, violation=50.0, f_violation=100.0, status="infeasible"),
        srow("c1", "dc", 1800.0, 100.0),
        srow("c2", "dc", 1800.0, 100.0),
        srow("c3", "dc", 1800.0, 100.0, status="failed"),  # a case without a value
        srow("c0", "mp", 1800.0, 0.0),
    ]
    limits = {c: symmetric for c in ("c0", "c1", "c2", "c3")}
    found = {(e.group, e.limit): e for e in exceedances(rows, [], limits)}
    dc = found[("id:dc", "drive bounds (any actuator)")]
    assert (dc.exceeded, dc.cases) == (1, 3) and dc.low < 1 / 3 < dc.high
    assert dc.without_value == 1 and dc.at_most == 2 / 4  # the failed case counted too
    assert found[("id:dc", "drive bound 2z")].exceeded == 1
    assert found[("id:dc", "drive bound 1z")].exceeded == 0
    assert found[("id:dc", "internal-force bound")].exceeded == 1
    assert found[("id:mp", "any limit, or infeasible")].exceeded == 0
    # an asymmetric bound with the peak between its magnitudes: the sign decides; 1z is
    # within by its peak, so the 50 N excess is 2z's
    asym = {"drive": {"1z": [-4000.0, 4000.0], "2z": [-4000.0, 1900.0]}, "internal_force": 500.0}
    found = {(e.group, e.limit): e for e in exceedances(rows, [], dict.fromkeys(limits, asym))}
    assert found[("id:dc", "drive bound 2z")].exceeded == 1
    # with 1z 50 N over its upper magnitude too, the 50 N excess could be either: the summary
    # cannot tell the actuators: only the any-actuator figure is given
    both = {"drive": {"1z": [-4000.0, 950.0], "2z": [-4000.0, 1900.0]}, "internal_force": 500.0}
    found = {(e.group, e.limit): e for e in exceedances(rows, [], dict.fromkeys(limits, both))}
    assert ("id:dc", "drive bound 2z") not in found and ("id:dc", "drive bound 1z") not in found
    assert found[("id:dc", "drive bounds (any actuator)")].exceeded == 1
    # round-off over a bound is not an excess
    tiny = [srow("c0", "qp", 1900.0, 0.0, violation=4.55e-13)]
    [e] = [
        e
        for e in exceedances(tiny, [], {"c0": symmetric})
        if e.limit == "drive bounds (any actuator)"
    ]
    assert e.exceeded == 0


def test_each_actuators_own_excess_decides_where_the_peaks_cannot():
    # The ambiguous case above (1z and 2z each 50 N over their upper magnitude), now
    # with the per-actuator excess the summary carries: each line is exact.
    both = {"drive": {"1z": [-4000.0, 950.0], "2z": [-4000.0, 1900.0]}, "internal_force": 500.0}
    row = srow("c0", "dc", 1950.0, 100.0, violation=50.0, status="infeasible")
    rows = [{**row, "drive_excess_1z": 0.0, "drive_excess_2z": 50.0}]
    found = {(e.group, e.limit): e for e in exceedances(rows, [], {"c0": both})}
    assert found[("id:dc", "drive bound 2z")].exceeded == 1
    assert found[("id:dc", "drive bound 1z")].exceeded == 0
    # a summary cell left empty (a row without the column) falls back to the peaks
    rows = [{**row, "drive_excess_1z": "", "drive_excess_2z": ""}]
    found = {(e.group, e.limit): e for e in exceedances(rows, [], {"c0": both})}
    assert ("id:dc", "drive bound 2z") not in found


def test_compare_metrics_give_each_actuators_signed_excess(tmp_path):
    from pathlib import Path

    import numpy as np

    import posture_align as pa
    from studies.compare import MethodRun, metrics

    root = Path(__file__).resolve().parents[2]
    case = pa.load_case(root / "studies" / "examples" / "tight.toml")
    result = pa.inverse_dynamics(case, method="dc")
    row = metrics(MethodRun("dc", result, 1.0), case)
    lo, hi = case.limits.drive[:, 0], case.limits.drive[:, 1]
    for k, name in enumerate(result.problem.actuator_names):
        d = result.drive[:, k]  # independent: over each side apart
        expected = max(0.0, float((d - hi[k]).max()), float((lo[k] - d).max()))
        assert row[f"drive_excess_{name}"] == expected
    assert row["drive_excess_2z"] > 100.0 and row["drive_excess_1z"] == 0.0  # tight.toml: 2z
    assert max(row[f"drive_excess_{n}"] for n in result.problem.actuator_names) == (
        row["max_drive_violation"]
    )
    assert np.isfinite(row["drive_excess_4z"])


def test_rank_correlation_sees_monotone_relations_and_leaves_constants_blank():
    rows = [{"x": float(i), "c": 1.0, "up": float(i**3), "down": -math.exp(i)} for i in range(10)]
    rho = rank_correlations(rows, ["up", "down"], ["x", "c"])
    assert rho[0][0] == pytest.approx(1.0) and rho[1][0] == pytest.approx(-1.0)
    assert math.isnan(rho[0][1]) and math.isnan(rho[1][1])
    assert all(math.isnan(v) for v in rank_correlations(rows[:3], ["up"], ["x"])[0])


# ----------------------------------------------------------------- grid plots


def test_grid_plots_keep_many_lines_apart_with_units_and_limits():
    from studies.plots import _pyplot
    from studies.report_plots import _metric_axis, axis_label, line_style, metric_label

    # 60 lines, no two alike in colour, line style and marker together, and any two of
    # the first 4 differ in line style (coinciding lines stay visible)
    styles = {tuple(line_style(i).values()) for i in range(60)}
    assert len(styles) == 60
    assert len({line_style(i)["linestyle"] for i in range(4)}) == 4
    assert axis_label("mechanism.platform.com[1]") == "mechanism.platform.com[1] (m)"
    assert axis_label("mechanism.rods.3.A") == "mechanism.rods.3.A (m²)"
    assert axis_label("limits.drive.2z[1]") == "limits.drive.2z[1] (N)"
    assert metric_label("peak_drive_2z") == "peak |drive| 2z (N)"
    assert metric_label("duration") == "plan duration (s)"
    # 12 strategies against the mass; the 2z upper bound is swept along with it
    rows = []
    for i, mass in enumerate((400.0, 600.0, 800.0)):
        for k in range(12):
            rows.append(
                {
                    "case": f"c{i}",
                    "analysis": "a",
                    "method": f"m{k:02d}",
                    "mechanism.platform.mass": mass,
                    "peak_drive_2z": mass * (2 + k / 100),
                }
            )
    limits = {
        f"c{i}": {"drive": {"2z": [-4000.0, 1500.0 + 300 * i]}, "internal_force": 500.0}
        for i in range(3)
    }
    plt = _pyplot()
    fig, ax = plt.subplots()
    _metric_axis(ax, rows, "mechanism.platform.mass", [], "peak_drive_2z", limits, False)
    labels = [line.get_label() for line in ax.get_lines()]
    assert len(labels) == 13 and labels[-1] == "upper bound (swept)"
    assert [tuple(ln.get_ydata()) for ln in ax.get_lines()][-1] == (1500.0, 1800.0, 2100.0)
    assert (
        len({(ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in ax.get_lines()[:12]})
        == 12
    )
    assert ax.get_xlabel() == "mechanism.platform.mass (kg)"
    assert ax.get_ylabel() == "peak |drive| 2z (N)"
    # the |lower bound| 4000 N is far above the data: a note with its margin, not a line
    assert "|lower bound| 4000 N: above the data" in ax.get_title()
    plt.close(fig)


def test_a_sampling_studys_means_say_what_they_are_over():
    """Each point the mean of the samples with a value, a band their range, and the legend
    counting the cases without a value (infeasible at rest)."""
    from studies.plots import _pyplot
    from studies.report_plots import _metric_axis

    rows = []
    for g, grid in enumerate((1.0, 2.0)):
        for i in range(3):
            rows.append(
                {
                    "case": f"c{g}{i}",
                    "analysis": "a",
                    "method": "dc",
                    "k": grid,
                    "peak_drive_2z": None if (g, i) == (1, 2) else 100.0 * grid + 10.0 * i,
                }
            )
    plt = _pyplot()
    fig, ax = plt.subplots()
    _metric_axis(ax, rows, "k", [], "peak_drive_2z", {}, True)
    line, marks = ax.get_lines()
    assert line.get_label() == "a:dc (1 of 6 cases without a value)"
    # the case without a value is marked where it would be, not left out silently
    assert list(marks.get_xdata()) == [2.0] and marks.get_marker() == "x"
    assert marks.get_label() == "a case without a value here (infeasible, failed)"
    assert list(line.get_ydata()) == [110.0, 205.0]  # over the cases with a value
    [band] = ax.collections
    assert band.get_paths()[0].get_extents().bounds[1::2] == pytest.approx((100.0, 110.0))
    assert ax.get_ylabel() == "peak |drive| 2z (N) (mean; band: range)"
    plt.close(fig)


def test_an_asymmetric_bound_is_told_from_the_largest_excess_where_it_can_be():
    from studies.report_uncertainty import _actuator_beyond

    drive = {"1z": [-4000.0, 4000.0], "2z": [-4000.0, 1900.0], "4z": [-4000.0, 1900.0]}
    # 2z at 1950 N with an excess of 50 N, the others within by their peaks: 2z is beyond
    row = srow("c0", "dc", 1950.0, 0.0, violation=50.0) | {"peak_drive_4z": 1800.0}
    assert _actuator_beyond(row, "2z", drive) is True
    # the largest excess (10 N) is below 1950 - 1900: the 1950 N peak was a push (-1950 N)
    row = srow("c0", "dc", 1950.0, 0.0, violation=10.0) | {"peak_drive_4z": 1910.0}
    assert _actuator_beyond(row, "2z", drive) is False
    assert _actuator_beyond(row, "4z", drive) is True  # so the 10 N is 4z's
    # both above 1900 and an excess that either could have: not told
    row = srow("c0", "dc", 1950.0, 0.0, violation=60.0) | {"peak_drive_4z": 1960.0}
    assert _actuator_beyond(row, "2z", drive) is None
    assert _actuator_beyond(row, "4z", drive) is None


def test_round_off_in_the_internal_force_is_a_tie_not_a_win():
    # mp, wpinv and qp hold no internal force: their peaks are round-off of kN drives, some
    # 1e-13 to 1e-12 N apart. None of them beats the others; dc, lower still, broke a limit.
    rows = [
        row("c0", "mp", 1500.0, 3e-13),
        row("c0", "wpinv", 1500.0, 1.2e-12),
        row("c0", "qp", 1490.0, 8e-13),
        row("c0", "dc", 1400.0, 1e-14, drive_violation=50.0),
        row("c1", "mp", 1600.0, 2e-13),
        row("c1", "wpinv", 1600.0, 9e-13),
        row("c1", "qp", 1580.0, 1.1e-12),
        row("c1", "dc", 1450.0, 0.0),
    ]
    ranking = {b.metric: b for b in best_strategies(rows)}
    f_int = ranking["peak_f_int"]
    assert f_int.best == "compare:mp = compare:qp = compare:wpinv"
    assert f_int.wins == 2  # a best strategy ties the case's best in each case
    assert "compare:dc" not in f_int.best and "compare:dc" in f_int.flagged
    # the tolerance is the force round-off of the rows compared, not the values' own size
    assert f_int.tie == ROUNDOFF_RTOL * 1600.0
    # a drive that is lower by more than round-off still wins
    assert ranking["peak_drive_1z"].best == "compare:qp"


def test_a_small_internal_force_above_round_off_is_not_a_tie():
    # 1e-3 N is small but real beside 1.5 kN drives (round-off there is 1.5e-6 N)
    rows = [row("c0", "mp", 1500.0, 3e-13), row("c0", "wpinv", 1500.0, 1e-3)]
    f_int = {b.metric: b for b in best_strategies(rows)}["peak_f_int"]
    assert f_int.best == "compare:mp"
    assert 3e-13 < f_int.tie < 1e-3


def test_a_third_strategy_widens_no_tie():
    """mp at 1e-12 N beats wpinv at 2e-4 N (200 × the force round-off of 1.5 kN drives);
    a third strategy at 400 N changes nothing about those two (the review's case)."""
    two = [row("c0", "mp", 1500.0, 1e-12), row("c0", "wpinv", 1500.0, 2e-4)]
    three = [*two, row("c0", "qp", 1500.0, 400.0)]
    for rows in (two, three):
        f_int = {b.metric: b for b in best_strategies(rows)}["peak_f_int"]
        assert f_int.best == "compare:mp", rows
        assert f_int.tie < 2e-4


def test_the_tie_tolerance_follows_the_metrics_scale_and_unit():
    small = [row("c0", "a", 1500.0, 0.0)]
    large = [row("c0", "a", 1.5e6, 0.0)]
    # a force: round-off of the largest force of the rows, at least that of 1 N
    assert tie_tolerance("peak_f_int", [3e-13, 1e-12], small) == ROUNDOFF_RTOL * 1500.0
    assert tie_tolerance("peak_f_int", [3e-13, 1e-12], large) == ROUNDOFF_RTOL * 1.5e6
    idle = [{**row("c0", "a", 0.0, 0.0), "peak_drive_2x": 0.0}]
    assert tie_tolerance("peak_f_int", [0.0], idle) == ROUNDOFF_RTOL * 1.0
    # relative to the largest value when that is larger
    assert tie_tolerance("peak_drive_1z", [1500.0, 1600.0], small) == TIE_RTOL * 1600.0
    # a duration (s) has no force round-off
    assert tie_tolerance("duration", [10.0, 10.5], large) == TIE_RTOL * 10.5


def test_the_report_says_round_off_is_a_tie():
    from studies.report_rank import ranking_html

    rows = [row("c0", "mp", 1500.0, 3e-13), row("c0", "wpinv", 1500.0, 1.2e-12)]
    text = ranking_html(rows)
    assert "round-off" in text and "never a win" in text and "tie within" in text
    assert "<td>compare:mp = compare:wpinv</td>" in text
    assert f"<td>{ROUNDOFF_RTOL * 1500.0:.3g}</td>" in text


# ----------------------------------------------------------------- friction


def test_rows_whose_friction_did_not_converge_are_named_per_strategy():
    from studies.report import friction_note, render

    rows = [
        {**row("c0", "minmax", 1800.0, 0.0), "friction_not_converged": 80},
        {**row("c1", "minmax", 1800.0, 0.0), "friction_not_converged": 102},
        {**row("c2", "minmax", 1800.0, 0.0), "friction_not_converged": 0},
        {**row("c0", "dc", 1800.0, 0.0), "friction_not_converged": 0},
        # infeasible at rest: no motion, so neither converged nor not
        {**row("c3", "minmax", 1800.0, 0.0), "friction_not_converged": None},
    ]
    note = friction_note(rows)
    assert "compare:minmax: 2 of the 3 rows with a motion, 182 samples in all" in note
    assert "compare:dc" not in note and "last iterate" in note
    assert [r["status"] for r in rows] == ["ok"] * 5  # the rows' status is left alone
    page = render("s", rows, ["case", "status"], [], {}, 0.0)
    assert "Friction fixed point not converged" in page
    assert friction_note([{**r, "friction_not_converged": 0} for r in rows]) == ""
    one = [{**rows[0], "friction_not_converged": 1}, rows[2]]
    assert "compare:minmax: 1 of the 2 rows with a motion, 1 sample in all" in friction_note(one)


def test_with_no_eligible_strategy_the_table_says_so_without_counting_cases_of_none():
    from studies.report_rank import ranking_html

    rows = [
        row("c0", "dc", 1400.0, 10.0, drive_violation=50.0),
        row("c1", "dc", 1450.0, 10.0),
        row("c0", "mp", 1500.0, 0.0),
        row("c1", "mp", 1500.0, 0.0, drive_violation=20.0),
    ]
    text = ranking_html(rows)
    assert "none eligible" in text and "none of 2: no strategy eligible" in text
    assert "without a value of every eligible strategy" not in text


def test_a_sampling_study_ranks_each_grid_point_on_its_own():
    """2z's bound swept as a grid key: at the tight point dc breaks it in some draws, at the
    loose one it holds; pooled, dc would be ineligible everywhere."""
    from studies.report_rank import best_strategies, ranking_html

    rows = []
    for hi in (2500.0, 2420.0):
        for i in range(4):
            for method, peak in (("dc", 2300.0 + 60.0 * i), ("qp", 2400.0)):
                broke = method == "dc" and peak > hi
                rows.append(
                    {"case": f"{hi}-{i}", "analysis": "id", "method": method,
                     "limits.drive.Cz": hi, "status": "infeasible" if broke else "ok",
                     "peak_drive_Cz": peak, "limits_rel_tol": 1e-9,
                     "max_drive_violation": max(0.0, peak - hi), "max_f_int_violation": 0.0}
                )  # fmt: skip
    pooled = {b.metric: b for b in best_strategies(rows)}
    assert pooled["peak_drive_Cz"].best == "id:qp"  # dc broke 2z somewhere: not eligible
    by_point = {(b.analysis, b.metric): b for b in best_strategies(rows, ["limits.drive.Cz"])}
    loose = by_point[("id (limits.drive.Cz=2500 N)", "peak_drive_Cz")]
    tight = by_point[("id (limits.drive.Cz=2420 N)", "peak_drive_Cz")]
    assert loose.best == "id:dc" and loose.mean == pytest.approx(2390.0)
    assert tight.best == "id:qp" and "id:dc" in tight.flagged
    assert "id (limits.drive.Cz=2420 N)" in ranking_html(rows, ["limits.drive.Cz"])


def test_a_bound_another_column_sweeps_is_drawn_once_per_value_of_it():
    """A 2-D sweep: mass along the axis, 2z's upper bound the other column. The bound differs
    between rows at one mass: it was not drawn; now one line per bound value, each named."""
    from studies.plots import _pyplot
    from studies.report_plots import _metric_axis

    rows, limits = [], {}
    for b, hi in enumerate((1700.0, 1800.0)):
        for m, mass in enumerate((500.0, 600.0)):
            case = f"c{b}{m}"
            rows.append({"case": case, "analysis": "a", "method": "dc", "mass": mass,
                         "limits.drive.2z": hi, "peak_drive_2z": 1600.0 + 50.0 * m})
            limits[case] = {"drive": {"2z": [-4000.0, hi]}, "internal_force": 500.0}
    plt = _pyplot()
    fig, ax = plt.subplots()
    _metric_axis(ax, rows, "mass", ["limits.drive.2z"], "peak_drive_2z", limits, False)
    labels = [ln.get_label() for ln in ax.get_lines()]
    bounds = [lb for lb in labels if "bound" in lb]
    assert len(bounds) == 2, labels
    assert any("1700" in lb and "limits.drive.2z=1700 N" in lb for lb in bounds), bounds
    assert any("1800" in lb and "limits.drive.2z=1800 N" in lb for lb in bounds), bounds
    assert "differs between rows" not in ax.get_title()
    plt.close(fig)


def test_a_strategy_with_no_value_anywhere_keeps_its_legend_entry():
    from studies.plots import _pyplot
    from studies.report_plots import _metric_axis

    rows = [{"case": f"c{i}", "analysis": "a", "method": m, "k": float(i),
             "peak_drive_2z": (100.0 + i) if m == "dc" else None}
            for i in range(3) for m in ("dc", "qp")]
    plt = _pyplot()
    fig, ax = plt.subplots()
    _metric_axis(ax, rows, "k", [], "peak_drive_2z", {}, False)
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "a:qp (3 of 3 cases without a value)" in labels, labels
    plt.close(fig)



def test_a_long_panel_note_is_wrapped_to_the_panel_and_loses_no_word():
    """A note wider than its panel ran into the next panel's title (the audit's ECDFs)."""
    from studies.report_plots import TITLE_WIDTH, panel_title

    notes = ["plan-toppra:dc, limits.internal_force=400.0: internal-force bound 400 N: above "
             "the data by 312.5 N (not drawn to scale)", "short"]
    text = panel_title(notes)
    assert all(len(line) <= TITLE_WIDTH for line in text.splitlines())
    assert " ".join(text.split()) == " ".join(" ".join(notes).split())
    # a strategy's name is never split at its hyphen (the review's case)
    text = panel_title(["a" * 55 + " plan-toppra:dc"])
    assert text.splitlines()[-1] == "plan-toppra:dc"


def test_every_case_hopeless_says_so_and_a_failure_there_still_counts():
    """Every case beyond a limit for every strategy gives a line naming none (it gave no line
    at all); a strategy that failed in a case the others broke a limit in is still flagged
    as failed there (it was named best), counted of the cases where some strategy ran."""
    from studies.report_rank import ranking_html

    rows = [row("c0", "dc", 1400.0, 10.0, drive_violation=50.0, status="infeasible"),
            row("c1", "dc", 1450.0, 10.0, drive_violation=50.0, status="infeasible")]
    [first, *_] = best_strategies(rows)
    assert first.best == "" and first.eligible == () and first.hopeless == 2
    text = ranking_html(rows)
    assert "none: no strategy held every limit in any case" in text
    assert "left out: 2 where no strategy held every limit" in text

    rows = [row("c0", "dc", 1400.0, 10.0, drive_violation=50.0, status="infeasible"),
            {**row("c0", "qp", 0.0, 0.0), "status": "failed"},
            row("c1", "dc", 1450.0, 10.0), row("c1", "qp", 1300.0, 10.0),
            row("c2", "dc", 1460.0, 10.0), row("c2", "qp", 1310.0, 10.0, drive_violation=5.0,
                                                  status="infeasible")]
    ranking = {b.metric: b for b in best_strategies(rows)}["peak_drive_1z"]
    assert ranking.hopeless == 1
    assert ranking.flagged == {"compare:qp": (1, 1)}
    assert ranking.best == "compare:dc" and ranking.used == 2
    text = ranking_html(rows)
    assert "compare:qp: beyond a limit in 1 of 2, failed in 1 of 3" in text


def test_a_grid_point_is_labelled_with_short_numbers_and_units_that_keep_points_apart():
    from studies.report_rows import grid_point, short_number

    row = {"mechanism.rods.3.E": 2.05e11, "limits.internal_force": 300.0,
           "allocation.method": "qp", "mechanism.platform.mass": 561.5}  # fmt: skip
    assert grid_point(list(row), row) == (
        "rods.3.E=2.05e+11 Pa, limits.internal_force=300 N, allocation.method=qp, "
        "platform.mass=561.5 kg"
    )
    for value in (2.05e11, 2.0500000000000003e11, 0.1 + 0.2, 1e-5, 1234567.0, -0.0):
        assert float(short_number(value)) == value  # reads back: no two points share a label
    assert short_number(2.05e11) != short_number(2.0500000000000003e11)
