"""The planner registry: lazy, both planners behind it, one problem and one result type."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner import PLANNERS, PlanProblem, PlanResult, PlanStatus, Recheck, get_planner, plan
from planner.ocp import OcpOptions
from planner.path import path_from_waypoints
from posture_align.errors import ConfigError
from tests._helpers import z_only_limits

ROOT = Path(__file__).resolve().parents[2]
#: Relative agreement of two optimal durations (the issue's 1 %).
DURATION_RTOL = 0.01
#: Relative excess of a limit accepted on the dense re-check (the issue's 0.5 %).
LIMIT_TOL = 5e-3
START, GOAL = (1.0, 0.0, 0.0), (1.23, 0.0, 0.0)
FAST = OcpOptions(nodes=30, warm_start="polynomial")


def _loaded_after(statement: str) -> list[str]:
    """The heavy backends a fresh interpreter has imported after ``statement``."""
    heavy = ("casadi", "toppra")
    code = f"import sys; {statement}; print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return out.stdout.split()


@pytest.mark.parametrize(
    "statement",
    [
        "import planner",
        "from planner import PLANNERS, PlanProblem, plan; list(PLANNERS); 'ocp' in PLANNERS",
        "from planner.ocp import OcpOptions, OcpProblem",
        "import studies.planning",
    ],
)
def test_importing_the_planner_api_loads_neither_toppra_nor_casadi(statement):
    assert _loaded_after(statement) == []


def test_a_planner_loads_its_backend_on_first_use():
    assert _loaded_after("from planner import PLANNERS; PLANNERS['toppra']") == ["toppra"]
    assert "casadi" in _loaded_after("from planner import PLANNERS; PLANNERS['ocp']")


def test_registry_holds_both_planners_and_refuses_unknown_names():
    assert list(PLANNERS) == ["toppra", "ocp"]
    assert callable(get_planner("toppra")) and callable(get_planner("ocp"))
    with pytest.raises(ConfigError, match="plan.method: unknown method 'rrt'; known: toppra, ocp"):
        get_planner("rrt")


def test_both_planners_take_one_problem_and_give_one_result_type(rigid):
    # A pure z move with only the rods' rates limited: both planners must find
    # the bang-coast-bang motion, L / vmax + vmax / amax.
    lim = z_only_limits(rigid)
    exact = 0.23 / 0.1 + 0.1 / 0.5
    problem = PlanProblem(mechanism=rigid, limits=lim, start=START, goal=GOAL, grid=200, ocp=FAST)
    results = {name: plan(replace(problem, method=name)) for name in PLANNERS}
    for name, r in results.items():
        assert type(r) is PlanResult and r.planner == name
        assert isinstance(r.check, Recheck)
        assert r.status in (PlanStatus.OPTIMAL, PlanStatus.ACCEPTABLE)
        assert r.duration == pytest.approx(exact, rel=DURATION_RTOL)
        assert r.duration >= exact * (1 - 1e-6)  # never faster than the optimum
        assert r.ok(LIMIT_TOL), r.check.worst
        # the dense samples are the re-checked ones, rest to rest, start to goal
        assert r.trajectory.t.size == r.retimed.t.size == r.evaluation.n == r.check.samples
        np.testing.assert_allclose(r.trajectory.q[[0, -1]], [START, GOAL], atol=1e-9)
        np.testing.assert_allclose(r.trajectory.qd[[0, -1]], 0.0, atol=1e-6)
        assert r.t_grid[-1] == pytest.approx(r.duration, rel=1e-12)
        assert set(r.check.by_kind()) == {
            "velocity",
            "acceleration",
            "drive",
            "internal_force",
            "stroke",
        }
    toppra, ocp = results["toppra"], results["ocp"]
    assert toppra.toppra is not None and toppra.ocp is None and toppra.iterations is None
    assert ocp.ocp is not None and ocp.toppra is None and ocp.iterations > 0
    assert ocp.duration == ocp.ocp.T


def test_toppra_plans_the_spline_through_the_poses(rigid):
    lim = z_only_limits(rigid)
    via = (1.10, 0.01, 0.0)
    by_poses = plan(PlanProblem(mechanism=rigid, limits=lim, start=START, via=[via], goal=GOAL))
    path = path_from_waypoints([START, via, GOAL], rigid)
    by_path = plan(PlanProblem(mechanism=rigid, limits=lim, path=path))
    assert by_poses.duration == by_path.duration
    np.testing.assert_array_equal(by_poses.trajectory.q, by_path.trajectory.q)
