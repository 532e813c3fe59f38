"""A sampling study's report when some cases have no value (infeasible at rest, failed).

The acceptance case: a plan whose dc and mp allocations cannot hold the
platform at rest in 4 of 16 draws (``drive 2z = 1830.61 N at rest is outside
[-4000, 1745] N``) has empty metric cells in those rows. The ECDFs, the
probability table and the rank correlations must show that those cases are
missing, never a population that looks safer than the data.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from studies.plots import _pyplot
from studies.report_ecdf import _ecdf_axis, ecdf_curves
from studies.report_plots import sensitivity_figure
from studies.report_sensitivity import correlation_counts, heatmap_title, sensitivity_section
from studies.report_uncertainty import exceedances, proportion_ci

LIMITS = {"drive": {"1z": [-4000.0, 4000.0], "2z": [-4000.0, 1745.0]}, "internal_force": 500.0}
ERROR = "drive 2z = 1830.61 N at rest is outside [-4000, 1745] N"


def _rows(method: str = "dc", n: int = 16, missing: int = 4) -> list[dict[str, object]]:
    """n sampled rows of one method; the last ``missing`` infeasible at rest, no metrics."""
    rows: list[dict[str, object]] = []
    for i in range(n):
        row: dict[str, object] = {
            "case": f"c{i}",
            "analysis": "plan-toppra",
            "method": method,
            "mechanism.platform.mass": 500.0 + 10.0 * i,
            "status": "ok",
            "error": "",
            "limits_rel_tol": 0.005,
        }
        if i < n - missing:
            row.update(
                {
                    "peak_drive_1z": 1500.0 + 5.0 * i,
                    "peak_drive_2z": 1600.0 + 10.0 * i,  # up to 1710 N: within 1745 N
                    "peak_f_int": 1.0 + i,
                    "drive_excess_1z": 0.0,
                    "drive_excess_2z": 0.0,
                    "max_drive_violation": 0.0,
                    "max_f_int_violation": 0.0,
                }
            )
        else:
            row.update({"status": "infeasible", "error": ERROR})
        rows.append(row)
    return rows


def _group(r: dict[str, object]) -> str:
    return f"{r['analysis']}:{r['method']}"


def test_an_ecdf_tops_out_at_the_fraction_of_cases_with_a_value():
    rows = _rows()
    limits = {f"c{i}": LIMITS for i in range(16)}
    metrics = ["peak_drive_1z", "peak_drive_2z", "peak_f_int"]
    curves = ecdf_curves(rows, _group, metrics, limits)
    plt = _pyplot()
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_2z", metrics)
    [step] = [ln for ln in ax.get_lines() if ln.get_label().startswith("plan-toppra:dc")]
    y = np.asarray(step.get_ydata(), float)
    # over all 16 sampled cases: 12 with a value, never 1 left of the bound
    assert y.max() == pytest.approx(12 / 16) and y.min() == pytest.approx(1 / 16)
    assert step.get_label() == "plan-toppra:dc: 12 of 16 cases (4 infeasible: no value)"
    bounds = [ln for ln in ax.get_lines() if ln.get_label() == "upper bound 1745 N"]
    assert len(bounds) == 1 and tuple(bounds[0].get_xdata()) == (1745.0, 1745.0)
    assert ax.get_ylabel() == "fraction of all sampled cases ≤ x"
    plt.close(fig)


def test_cases_held_at_a_bound_are_counted_above_the_panel():
    # a limit-aware allocation holding 2z at 1745 N: its curve rises as one step under
    # the bound's dashed line, so the panel says how many cases sit there
    rows = _rows(missing=0)
    for r in rows[:5]:
        r["peak_drive_2z"] = 1745.0 - 1e-7  # at the bound to round-off
    rows[5]["peak_drive_2z"] = 1744.0  # a newton inside: not at it
    limits = {f"c{i}": LIMITS for i in range(16)}
    metrics = ["peak_drive_2z"]
    curves = ecdf_curves(rows, _group, metrics, limits)
    plt = _pyplot()
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_2z", metrics)
    title = " ".join(ax.get_title().splitlines())
    assert "plan-toppra:dc: 5 of 16 cases at upper bound 1745 N" in title
    plt.close(fig)


def test_a_failed_case_keeps_the_curve_below_one_too_and_a_curve_of_no_values_is_named():
    rows = _rows(n=8, missing=0)
    rows[-1] = {**rows[-1], "status": "failed", "peak_drive_2z": None, "peak_f_int": None}
    rows += [{**r, "method": "mp"} for r in _rows(n=4, missing=4)]
    limits = {f"c{i}": LIMITS for i in range(8)}
    metrics = ["peak_drive_2z", "peak_f_int"]
    curves = ecdf_curves(rows, _group, metrics, limits)
    assert curves["plan-toppra:dc"].reached("peak_drive_2z") == pytest.approx(7 / 8)
    assert curves["plan-toppra:dc"].missing["peak_drive_2z"] == {"failed": 1}
    plt = _pyplot()
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_2z", metrics)
    assert not [ln for ln in ax.get_lines() if ln.get_label().startswith("plan-toppra:mp")]
    title = " ".join(ax.get_title().splitlines())
    assert "plan-toppra:mp: 0 of 4 cases (4 infeasible: no value)" in title
    plt.close(fig)


def test_every_bound_keeps_its_line_with_the_cases_without_a_value_counted_beside_it():
    rows = _rows()
    found = {
        (e.group, e.limit): e for e in exceedances(rows, [], {r["case"]: LIMITS for r in rows})
    }
    for limit in ("drive bounds (any actuator)", "drive bound 2z", "internal-force bound"):
        e = found[("plan-toppra:dc", limit)]
        # the estimate over the 12 cases with a value, with its own interval ...
        assert (e.exceeded, e.cases, e.without_value) == (0, 12, 4)
        assert (e.low, e.high) == pytest.approx(proportion_ci(0, 12))
        # ... and with the 4 counted as exceeding: the most the data allow
        assert e.at_most == pytest.approx(4 / 16)
        assert e.at_most_high == pytest.approx(proportion_ci(4, 16)[1])
    anything = found[("plan-toppra:dc", "any limit, or infeasible")]
    assert (anything.exceeded, anything.cases, anything.without_value) == (4, 16, 0)
    assert anything.at_most == anything.probability


def test_a_group_with_no_value_at_all_keeps_its_lines_with_nothing_estimated():
    rows = _rows(n=3, missing=3)
    found = {
        (e.group, e.limit): e for e in exceedances(rows, [], {r["case"]: LIMITS for r in rows})
    }
    e = found[("plan-toppra:dc", "drive bounds (any actuator)")]
    assert (e.cases, e.without_value, e.at_most) == (0, 3, 1.0)
    assert math.isnan(e.probability) and math.isnan(e.high)


def test_the_probability_table_shows_the_cases_without_a_value():
    from studies.report_uncertainty import exceedance_table, groups, without_value_note

    rows = _rows()
    found = exceedances(rows, [], {r["case"]: LIMITS for r in rows})
    table = exceedance_table(found)
    assert "<td>drive bound 2z</td><td>0</td><td>12</td><td>0</td>" in table
    assert "<td>4</td><td>0.25</td>" in table
    note = without_value_note(groups(rows, []), found)
    assert "4 of 16 cases have no value (4 infeasible" in note and "1830.61 N" in note


def test_rank_correlations_give_the_n_they_are_over():
    rows = _rows()
    by_group = {"plan-toppra:dc": rows}
    inputs = ["mechanism.platform.mass"]
    counts = correlation_counts(rows, ["peak_drive_2z"], inputs)
    assert counts == [[12]]
    assert heatmap_title("plan-toppra:dc", [12], 16) == (
        "Spearman ρ: plan-toppra:dc (n = 12 of 16: 4 without a value)"
    )
    html = "".join(sensitivity_section(by_group, inputs, lambda _: ["peak_drive_2z"]))
    assert "<td>peak_drive_2z</td><td>12</td><td>4 of 16 (4 infeasible: no value)</td>" in html
    assert "n = 16" not in html
    fig = sensitivity_figure("t", [[1.0]], ["peak_drive_2z"], inputs, [12])
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["peak |drive| 2z (N), n = 12"]
    _pyplot().close(fig)


def test_the_sensitivity_tells_which_input_decides_whether_a_case_holds_its_limits():
    """The 4 heaviest draws are infeasible: ρ(mass, holds every limit) is strongly negative;
    an input that is one value over the cases with a value (and another only where there is
    none) is named rather than left a blank cell without a word."""
    from studies.report_sensitivity import HOLDS

    rows = [
        {**r, "fixture": 1.0 if r["status"] == "ok" else 2.0, "noise": float(i % 3)}
        for i, r in enumerate(_rows())
    ]
    inputs = ["mechanism.platform.mass", "fixture", "noise"]
    html = "".join(
        sensitivity_section({"plan-toppra:dc": rows}, inputs, lambda _: ["peak_drive_2z"])
    )
    [line] = [r for r in html.split("<tr>") if f"<td>{HOLDS}</td>" in r]
    cells = [c.split("</td>")[0] for c in line.split("<td>")[1:]]
    assert cells[2] == "16" and cells[3] == ""  # over every case: each has a verdict
    rho_mass, rho_fixture = float(cells[4]), float(cells[5])
    assert rho_mass < -0.6 and rho_fixture == pytest.approx(-1.0)
    assert "fixture is 1 in every case with a value, and other values only in cases " in html
    assert "(4 of 16)" in html and "noise is" not in html
    # every case ok: no such row (it would be a constant column)
    ok = [r for r in rows if r["status"] == "ok"]
    html = "".join(sensitivity_section({"g": ok}, inputs, lambda _: ["peak_drive_2z"]))
    assert f"<td>{HOLDS}</td>" not in html


def swept_cz_rows(methods):
    """3ppps-like rows with "limits.drive.Cz" = [[-4000, 2500], [-4000, 2420]] as a grid
    key: 6 cases per grid point, each with a row per method; and each case's limits."""
    rows, limits = [], {}
    for g, hi in enumerate((2500.0, 2420.0)):
        for i in range(6):
            case = f"g{g}-{i}"
            limits[case] = {"drive": {"Cz": [-4000.0, hi]}, "internal_force": 500.0}
            rows += [
                {"case": case, "analysis": "id", "method": method, "grid": hi,
                 "status": "ok", "peak_drive_Cz": 2300.0 + 20.0 * i}
                for method in methods
            ]  # fmt: skip
    return rows, limits


def test_a_bound_swept_as_a_grid_key_is_drawn_per_curve_in_its_colour():
    # 3ppps: "limits.drive.Cz" = [[-4000, 2500], [-4000, 2420]] as a grid key: one bound per curve
    rows, limits = swept_cz_rows(("dc",))

    def by_grid(r: dict[str, object]) -> str:
        return f"id:dc (Cz={r['grid']})"

    curves = ecdf_curves(rows, by_grid, ["peak_drive_Cz"], limits)
    plt = _pyplot()
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_Cz", ["peak_drive_Cz"])
    steps = {ln.get_label(): ln for ln in ax.get_lines() if "bound" not in ln.get_label()}
    bounds = {ln.get_label(): ln for ln in ax.get_lines() if "upper bound" in ln.get_label()}
    assert set(bounds) == {
        "id:dc (Cz=2500.0): upper bound 2500 N",
        "id:dc (Cz=2420.0): upper bound 2420 N",
    }
    for key, value in (("id:dc (Cz=2500.0)", 2500.0), ("id:dc (Cz=2420.0)", 2420.0)):
        line = bounds[f"{key}: upper bound {value:.6g} N"]
        assert tuple(line.get_xdata()) == (value, value)
        assert line.get_color() == steps[key].get_color()
    # the lower bound, the same in every case, is one note for the panel (far from the data)
    title = " ".join(ax.get_title().splitlines())
    assert title == "|lower bound| 4000 N: above the data by 1600 N (not drawn to scale)"
    plt.close(fig)
    # a bound that varies within a curve is not drawn, and the note names the curve
    limits["g0-0"] = {"drive": {"Cz": [-4000.0, 2600.0]}, "internal_force": 500.0}
    curves = ecdf_curves(rows, by_grid, ["peak_drive_Cz"], limits)
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_Cz", ["peak_drive_Cz"])
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "id:dc (Cz=2420.0): upper bound 2420 N" in labels
    assert not any(lb.startswith("id:dc (Cz=2500.0): upper") for lb in labels)
    title = " ".join(ax.get_title().splitlines())
    assert "upper bound varies within id:dc (Cz=2500.0): not drawn" in title
    plt.close(fig)


REST_ERROR = (
    "the dc allocation cannot hold the platform at s = 0: drive 2z = 1790.43 N at rest is "
    "outside [-4000, 1745] N (limits.drive.2z); first of 60 grid points"
)


def test_a_plan_that_cannot_hold_still_counts_as_exceeding_the_bound_it_names():
    """The 4 rows infeasible at rest name 2z's bound: they exceed it (known breaches), not
    cases without a value; 1z's bound and the internal force stay unknown for them."""
    rows = [{**r, "error": REST_ERROR} if r["status"] == "infeasible" else r for r in _rows()]
    found = {
        (e.group, e.limit): e for e in exceedances(rows, [], {r["case"]: LIMITS for r in rows})
    }
    for limit in ("drive bound 2z", "drive bounds (any actuator)"):
        e = found[("plan-toppra:dc", limit)]
        assert (e.exceeded, e.cases, e.without_value) == (4, 16, 0), limit
        assert (e.low, e.high) == pytest.approx(proportion_ci(4, 16))
    e = found[("plan-toppra:dc", "internal-force bound")]
    assert (e.exceeded, e.cases, e.without_value) == (0, 12, 4)


def test_a_case_that_failed_whole_is_a_case_without_a_value_of_every_method():
    """A failed case has one row, method '-': each method's curve and table count it."""
    from studies.report_uncertainty import with_case_failures

    rows = _rows(n=8, missing=0) + [{**r, "method": "mp"} for r in _rows(n=8, missing=0)]
    rows = [r for r in rows if r["case"] != "c7"]
    rows.append(
        {"case": "c7", "analysis": "plan-toppra", "method": "-", "status": "failed",
         "error": "OSError: disk"}
    )  # fmt: skip
    expanded = with_case_failures(rows)
    limits = {f"c{i}": LIMITS for i in range(8)}
    curves = ecdf_curves(expanded, _group, ["peak_drive_2z"], limits)
    assert set(curves) == {"plan-toppra:dc", "plan-toppra:mp"}
    for key in curves:
        assert curves[key].reached("peak_drive_2z") == pytest.approx(7 / 8)
    found = {(e.group, e.limit): e for e in exceedances(expanded, [], limits)}
    for method in ("dc", "mp"):
        e = found[(f"plan-toppra:{method}", "any limit, or infeasible")]
        assert (e.cases, e.without_value) == (7, 1)


def test_a_bound_two_methods_share_at_a_grid_point_is_one_line():
    """dc and mp at each grid point share its bound: one grey line per grid point, the
    legend naming both curves (it was drawn once per curve, its label in another colour)."""
    rows, limits = swept_cz_rows(("dc", "mp"))

    def by_grid(r: dict[str, object]) -> str:
        return f"id:{r['method']} (Cz={r['grid']})"

    curves = ecdf_curves(rows, by_grid, ["peak_drive_Cz"], limits)
    plt = _pyplot()
    fig, ax = plt.subplots()
    _ecdf_axis(ax, curves, "peak_drive_Cz", ["peak_drive_Cz"])
    bounds = [ln for ln in ax.get_lines() if "upper bound" in ln.get_label()]
    assert sorted(ln.get_xdata()[0] for ln in bounds) == [2420.0, 2500.0]
    # named by the grid point the curves share (every label again made an entry as wide
    # as the figure)
    assert {ln.get_label() for ln in bounds} == {
        "the 2 curves of Cz=2500.0: upper bound 2500 N",
        "the 2 curves of Cz=2420.0: upper bound 2420 N",
    }
    assert {ln.get_color() for ln in bounds} == {"dimgray"}
    plt.close(fig)


def test_the_broken_limit_column_names_the_breach_and_a_free_plans_drive_is_none():
    """The row's ``broken_limit`` (the planner's word) decides, whatever the error's text;
    without the column, a drive named beside the internal-force bound (a free plan: the drive
    or that bound breaks) is no single breach."""
    from studies.report_uncertainty import rest_breach

    base = {"status": "infeasible", "error": "no motion", "broken_limit": "limits.drive.2z"}
    assert rest_breach(base) == "2z"
    # an empty cell is the planner's "no single limit", whatever the text
    assert rest_breach({**base, "broken_limit": "", "error": REST_ERROR}) is None
    old = {"status": "infeasible", "error": REST_ERROR}  # a summary written before the column
    assert rest_breach(old) == "2z"
    ocp = "plan: the platform cannot be held at rest …: drive 2z = 1800 N … (see limits.drive.2z)"
    assert rest_breach({**old, "error": ocp}) == "2z"
    free = (
        "no allocation can hold the platform at s = 0: drive Az is at least 1372 N for every "
        "allocation with ‖f_int‖ ≤ 500 N (limits.internal_force), beyond its upper bound "
        "100 N (limits.drive.Az)"
    )
    assert rest_breach({**old, "error": free}) is None
    assert rest_breach({**base, "status": "ok"}) is None
    # a fixed allocation whose internal force at rest is beyond its bound: that bound's breach
    rows = [
        {**r, "broken_limit": "limits.internal_force"} if r["status"] == "infeasible" else r
        for r in _rows()
    ]
    found = {e.limit: e for e in exceedances(rows, [], {r["case"]: LIMITS for r in rows})}
    e = found["internal-force bound"]
    assert (e.exceeded, e.cases, e.without_value) == (4, 16, 0)
    assert found["drive bound 2z"].without_value == 4  # not a drive's breach


def test_an_infeasible_plan_at_rest_names_its_limit_and_keeps_it_through_pickling():
    """The planner's InfeasibleError carries the limit it names, and a worker hands it on."""
    import pickle

    from dynamics.limits import Limits
    from dynamics.presets import wang2023
    from planner import PlanProblem, get_planner
    from planner.path import path_from_expressions
    from posture_align.errors import InfeasibleError, UnreachablePoseError

    mech = wang2023()
    lim = Limits.defaults(mech)
    drive = lim.drive.copy()
    k = list(mech.actuator_names).index("2z")
    drive[k, 1] = 100.0  # far below what 2z needs to hold the platform still
    lim = type(lim)(lim.stroke, lim.velocity, lim.acceleration, drive, lim.internal_force)
    path = path_from_expressions("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")
    problem = PlanProblem(mechanism=mech, limits=lim, path=path, grid=50, allocation="dc")
    with pytest.raises(InfeasibleError, match=r"at rest .*\(limits\.drive\.2z\)") as info:
        get_planner("toppra")(problem)
    assert info.value.limit == "limits.drive.2z"
    ocp = PlanProblem(
        mechanism=mech, limits=lim, path=path, grid=50, allocation="dc", method="ocp"
    )
    with pytest.raises(InfeasibleError, match=r"at rest .*\(see limits\.drive\.2z\)") as got:
        get_planner("ocp")(ocp)  # refused at its start pose, before any solve
    assert got.value.limit == "limits.drive.2z"
    again = pickle.loads(pickle.dumps(info.value))
    assert (str(again), again.limit) == (str(info.value), "limits.drive.2z")
    lost = pickle.loads(pickle.dumps(UnreachablePoseError("out of reach", 7)))
    assert (str(lost), lost.sample) == ("out of reach", 7)


def test_an_ecdf_curve_hidden_under_another_is_named_and_the_legend_is_below():
    """compare:wpinv = compare:mp and dc-full = dc were drawn over each other unnamed, and the
    legend beside the panels took half the figure's width."""
    from studies.report_ecdf import EcdfCurve, coinciding_curves, ecdf_plot

    def curve(values):
        return EcdfCurve({"peak_drive_Cz": values}, len(values), {}, {}, {})

    curves = {"c:mp": curve([1.0, 2.0, 3.0]), "c:dc": curve([1.5, 2.0, 3.5]),
              "c:wpinv": curve([3.0, 1.0, 2.0 + 1e-12])}
    names = coinciding_curves(curves, ["peak_drive_Cz"])
    assert names == {"c:mp": "c:mp", "c:dc": "c:dc", "c:wpinv": "c:wpinv (= c:mp)"}
    import base64
    import io

    from PIL import Image

    image = Image.open(io.BytesIO(base64.b64decode(ecdf_plot("t", curves, ["peak_drive_Cz"]))))
    width, height = image.size
    # one 4.4 x 3.3 in panel at 100 dpi and the legend under it: no wider than the panel
    assert width <= 1.1 * 440 and height > 330
