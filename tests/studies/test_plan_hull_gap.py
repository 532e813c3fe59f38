"""plan's summary.json reports the free allocation's inner-hull gap (``free_hull_gap_max``)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from tests._helpers import run, write
from tests.studies.test_plan_cli import PAPER_PATH


def test_the_summary_carries_the_largest_hull_gap_of_the_plan(tmp_path, capsys, monkeypatch):
    """The largest of the result's per-grid-point gaps; absent for a fixed allocation."""
    pytest.importorskip("toppra")
    import studies.planning as planning

    real = planning.plan_case
    gap = np.zeros(80)
    gap[[3, 40]] = [2.5e-4, 7.5e-4]

    def with_gap(case):
        problem, result = real(case)
        assert result.toppra is not None
        return problem, replace(result, toppra=replace(result.toppra, free_hull_gap=gap))

    monkeypatch.setattr(planning, "plan_case", with_gap)
    case = write(tmp_path, PAPER_PATH.replace("grid = 80", 'grid = 80\nallocation = "free"'))
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "free", "--no-plots")
    assert code == 0, err
    summary = json.loads((tmp_path / "free" / "summary.json").read_text())
    assert summary["free_hull_gap_max"] == 7.5e-4
    monkeypatch.setattr(planning, "plan_case", real)
    code, _, err = run(capsys, "plan", write(tmp_path, PAPER_PATH, "dc.toml"), "--out",
                       tmp_path / "dc", "--no-plots")  # fmt: skip
    assert code == 0, err
    assert "free_hull_gap_max" not in json.loads((tmp_path / "dc" / "summary.json").read_text())


def test_a_free_plan_on_r_3_reports_its_real_hull_gap(tmp_path, capsys):
    """End to end, no injection: the planner hands the stage's gap to the summary."""
    pytest.importorskip("toppra")
    from planner.free_any import GAP_RTOL

    case = write(tmp_path, """
name = "free3"
[mechanism]
preset = "3ppps"
[limits]
internal_force = 300.0
[plan]
allocation = "free"
grid = 60
start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
goal = [0.01, 0.0, 1.05, 0.0, 0.005, 0.0]
""")
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    gap = json.loads((tmp_path / "o" / "summary.json").read_text())["free_hull_gap_max"]
    assert 0.0 <= gap <= GAP_RTOL
