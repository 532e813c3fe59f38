"""Force plots draw their limits: bound lines labelled by actuator, samples beyond them marked.

The plot functions return the matplotlib figure they wrote, so the tests read
its artists: a line at each bound's value whose label names the actuator, red
× markers on exactly the samples the limits check counts as beyond, legends
outside the axes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from studies.compare import parse_methods, run_methods
from studies.entry import load_case, with_method
from studies.limits_check import drive_excess, internal_force_excess
from studies.plots import BEYOND_COLOUR, BEYOND_MARKERS, plot_drives
from studies.plots_compare import plot_drives_overlay, plot_internal_force, plot_polygon
from studies.run import run_inverse_dynamics

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"


def _panel(fig, what):
    """The axes whose y label starts with ``what`` (e.g. 'drive 2z')."""
    (ax,) = [a for a in fig.axes if a.get_ylabel().startswith(what)]
    return ax


def _bound_lines(ax, value):
    """Lines of ``ax`` drawn flat at ``value``, and their labels."""
    return [
        ln.get_label()
        for ln in ax.get_lines()
        if len(ln.get_ydata()) and np.allclose(np.asarray(ln.get_ydata(), float), value)
    ]


def _marked(ax):
    """Number of beyond-a-bound markers on ``ax``."""
    return sum(
        len(ln.get_xdata())
        for ln in ax.get_lines()
        if ln.get_marker() in BEYOND_MARKERS and ln.get_color() == BEYOND_COLOUR
    )


def _legends_outside(fig):
    """Every axes legend lies right of its axes; the figure's legends within the figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()  # the figure was closed after writing
    fig.draw(renderer)
    box = fig.bbox
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        lb, ab = legend.get_window_extent(renderer), ax.get_window_extent(renderer)
        assert lb.x0 >= ab.x1 - 1, f"the legend of {ax.get_ylabel()} overlaps its axes"
        assert lb.x1 <= box.x1 + 1, "a legend falls off the figure"
    for legend in fig.legends:
        lb = legend.get_window_extent(renderer)
        assert box.x0 - 1 <= lb.x0 and lb.x1 <= box.x1 + 1 and lb.y0 >= box.y0 - 1
        for ax in fig.axes:
            ab = ax.get_window_extent(renderer)
            overlap = not (lb.x1 <= ab.x0 or lb.x0 >= ab.x1 or lb.y1 <= ab.y0 or lb.y0 >= ab.y1)
            assert not overlap, "the figure legend covers an axes"


@pytest.fixture(scope="module")
def tight():
    """tight.toml with dc: rods 2 and 4 beyond their 1900 N, f_int beyond 500 N."""
    case = with_method(load_case(str(EXAMPLES / "tight.toml")), "dc")
    return case, run_inverse_dynamics(case)


def test_drives_plot_draws_every_bound_and_marks_the_excess(tmp_path, tight):
    case, result = tight
    fig = plot_drives(tmp_path / "drives.png", result, "tight", case.limits)
    assert (tmp_path / "drives.png").stat().st_size > 10_000
    excess = drive_excess(result.drive, case.limits)
    for k, name in enumerate(result.problem.actuator_names):
        ax = _panel(fig, f"drive {name}")
        lo, hi = case.limits.drive[k]
        assert any(name in lab and "upper" in lab for lab in _bound_lines(ax, hi))
        assert any(name in lab and "lower" in lab for lab in _bound_lines(ax, lo))
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(name in t and f"{hi:g}" in t for t in legend)
        assert _marked(ax) == int((excess[:, k] > 0).sum())
    assert _marked(_panel(fig, "drive 2z")) > 0 and _marked(_panel(fig, "drive 1z")) == 0
    ax = _panel(fig, "internal force")
    assert any("f_int" in lab for lab in _bound_lines(ax, case.limits.internal_force))
    assert _marked(ax) == int(
        (internal_force_excess(result.internal_force, case.limits) > 0).sum()
    )
    # a bound near the data is in view, one far away is said to be out of it
    lo_view, hi_view = _panel(fig, "drive 2z").get_ylim()
    assert lo_view < 1900.0 < hi_view
    assert any("above view" in lab for lab in _bound_lines(_panel(fig, "drive 1z"), 4000.0))
    _legends_outside(fig)


def test_drives_within_their_limits_are_not_marked(tmp_path):
    case = load_case(None)
    result = run_inverse_dynamics(case)
    fig = plot_drives(tmp_path / "drives.png", result, "paper", case.limits)
    assert all(_marked(ax) == 0 for ax in fig.axes)
    assert "red ×" not in fig.get_suptitle()


@pytest.fixture(scope="module")
def tight_runs(tight):
    case, _ = tight
    return case, run_methods(case, parse_methods("dc,qp,polygon"))


def test_compare_drives_and_internal_force_mark_only_the_method_beyond(tmp_path, tight_runs):
    case, runs = tight_runs
    fig = plot_drives_overlay(tmp_path / "drives.png", runs, case.limits.drive)
    assert (tmp_path / "drives.png").is_file()
    ax = _panel(fig, "drive 2z")
    assert any("2z" in lab for lab in _bound_lines(ax, 1900.0))
    beyond = [ln.get_label() for ln in ax.get_lines() if ln.get_marker() in BEYOND_MARKERS]
    assert beyond == ["beyond a bound of 2z (dc)"]  # qp and polygon hold the bound
    # polygon's nearest rule is qp's point: the legend says so, not a curve hidden under another
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["dc", "qp", "polygon (= qp)"]
    _legends_outside(fig)
    fig = plot_internal_force(tmp_path / "internal_force.png", runs, 500.0)
    ax = fig.axes[0]
    assert any("f_int" in lab and "500" in lab for lab in _bound_lines(ax, 500.0))
    dc_excess = internal_force_excess(runs[0].result.internal_force, case.limits)
    assert _marked(ax) == int((dc_excess > 0).sum()) > 0
    _legends_outside(fig)


def test_polygon_labels_bounds_by_actuator_and_zooms(tmp_path, tight_runs):
    case, runs = tight_runs
    fig = plot_polygon(tmp_path / "polygon.png", runs, 17.44, case.limits.drive, 500.0)
    assert (tmp_path / "polygon.png").is_file()
    overview, zoom = fig.axes[:2]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "2z upper bound" in labels and "4z upper bound" in labels
    assert any(lab.startswith("dc: λ") for lab in labels)
    # dc is beyond 2z's and 4z's upper bounds and the internal-force disc there; qp holds them
    [dc] = [lab for lab in labels if lab.startswith("dc: λ")]
    assert dc.endswith("; beyond 2z upper, 4z upper, ‖f_int‖"), dc
    assert not any("beyond" in lab for lab in labels if lab.startswith(("qp:", "polygon:")))
    assert np.ptp(zoom.get_xlim()) < np.ptp(overview.get_xlim())
    # every method's point lies within the zoom
    for ln in zoom.get_lines():
        if ln.get_marker() not in ("None", "", None) and len(ln.get_xdata()) == 1:
            x, y = float(ln.get_xdata()[0]), float(ln.get_ydata()[0])
            assert zoom.get_xlim()[0] < x < zoom.get_xlim()[1]
            assert zoom.get_ylim()[0] < y < zoom.get_ylim()[1]
    assert "qp, polygon coincide" in fig.get_suptitle()


def test_polygon_zooms_onto_methods_that_nearly_coincide(tmp_path):
    case = load_case(None)
    runs = run_methods(case, parse_methods("dc,mp,qp"))
    fig = plot_polygon(tmp_path / "polygon.png", runs, 5.0, case.limits.drive, 500.0)
    overview, zoom = fig.axes[:2]
    # dc and mp are a few N apart at t = 5 s against a 500 N disc: the zoom shows them apart
    assert np.ptp(zoom.get_xlim()) < 0.1 * np.ptp(overview.get_xlim())
    assert "dc, qp coincide" in fig.get_suptitle()


def test_plan_drives_mark_against_the_plans_own_tolerance(tmp_path, tight):
    from studies.plots_plan import plot_drives_limits

    case, result = tight
    # 2z reaches 2036.6 N against 1900 N: 7.2 % beyond. Within a 10 % tolerance it is not
    # marked; within round-off it is.
    loose = plot_drives_limits(tmp_path / "a.png", result, case.limits, "t", rel_tol=0.1)
    assert _marked(_panel(loose, "drive 2z")) == 0
    strict = plot_drives_limits(tmp_path / "b.png", result, case.limits, "t")
    assert _marked(_panel(strict, "drive 2z")) == result.n
    assert any("2z" in lab for lab in _bound_lines(_panel(strict, "drive 2z"), 1900.0))


def test_margins_plot_draws_the_bound_at_one(tmp_path):
    from studies.plots_compare import plot_margins

    case = load_case(str(EXAMPLES / "3ppps.toml"))
    runs = run_methods(case, parse_methods("dc,mp"))
    fig = plot_margins(tmp_path / "margins.png", runs, case.limits.drive, 500.0)
    assert (tmp_path / "margins.png").is_file()
    for ax in fig.axes:
        assert "at the bound" in _bound_lines(ax, 1.0)
        assert ax.get_ylabel().endswith("(1)")
    assert [t.get_text() for t in fig.legends[0].get_texts()][:2] == ["dc", "mp"]
    _legends_outside(fig)


def test_samples_of_two_series_beyond_a_bound_are_told_apart(tmp_path):
    import numpy as np

    from studies.plots import Bounded, Series, bounded_panels

    t = np.linspace(0.0, 1.0, 20)
    series = [Series("dc", t, 2000.0 + 0 * t), Series("mp", t, 1950.0 + 0 * t)]
    fig = bounded_panels(series, [Bounded("2z", "N", -4000.0, 1900.0, None, "drive 2z")], "t")
    marks = [ln for ln in fig.axes[0].get_lines() if ln.get_marker() in BEYOND_MARKERS]
    assert [m.get_label() for m in marks] == [
        "beyond a bound of 2z (dc)",
        "beyond a bound of 2z (mp)",
    ]
    assert {m.get_color() for m in marks} == {BEYOND_COLOUR}
    assert len({m.get_marker() for m in marks}) == 2  # one marker each


def test_a_curve_equal_to_an_earlier_one_is_named_so_in_the_legend():
    import numpy as np

    from studies.plots import coinciding_labels

    a = np.linspace(0.0, 2000.0, 11)
    labels = coinciding_labels(
        ["minmax", "qp", "dc", "mp"], [a, a + 1e-4, a + 5.0, np.column_stack([a, a])]
    )
    assert labels == ["minmax", "qp (= minmax)", "dc", "mp"]  # 1e-4 N of 2000 N: the same


def test_a_png_says_what_drew_it_and_its_title(tmp_path, capsys):
    """A plot handed on alone: its Software text chunk names posture-align and its version,
    its Title the figure's title (read back from the PNG's chunks, not from matplotlib)."""
    import struct

    from posture_align.version import version
    from studies.cli import main

    assert main(["inverse-dynamics", "--out", str(tmp_path / "o")]) == 0
    data = (tmp_path / "o" / "drives.png").read_bytes()
    chunks, i = {}, 8
    while i < len(data):
        n = struct.unpack(">I", data[i : i + 4])[0]
        kind, body = data[i + 4 : i + 8], data[i + 8 : i + 8 + n]
        if kind == b"tEXt":
            key, _, value = body.partition(b"\0")
            chunks[key.decode()] = value.decode("latin-1")
        elif kind == b"iTXt":
            key, _, rest = body.partition(b"\0")
            chunks[key.decode()] = rest[2:].split(b"\0", 2)[-1].decode("utf-8")
        i += 12 + n
    assert chunks["Software"] == f"posture-align {version()} (matplotlib)"
    assert chunks["Title"].startswith("Driving forces — paper (dc)")
