"""Short paths: toppra's solver clips ṡ² at 1e4, so a path of micrometres is solved in σ = S s."""

import numpy as np
import pytest

from planner import PlanProblem, get_planner
from planner import toppra_ as toppra_module
from planner.path import path_from_waypoints
from tests._helpers import z_only_limits

pytest.importorskip("toppra")
plan = get_planner("toppra")


def bang_bang(L, amax):
    """Rest to rest over L with |a| ≤ amax and a speed bound that never binds, s."""
    return 2.0 * np.sqrt(L / amax)


@pytest.mark.parametrize("L", [1e-6, 3e-7])
def test_a_micrometre_move_is_planned_in_its_bang_bang_time(rigid, L):
    # A pure z move: every rod moves by L at ≤ 0.5 m/s²; its top speed
    # sqrt(a L) ≈ 7e-4 m/s never reaches the 0.1 m/s bound.
    path = path_from_waypoints([[1.0, 0, 0], [1.0 + L, 0, 0]], rigid)
    exact = bang_bang(L, 0.5)
    r = plan(PlanProblem(mechanism=rigid, limits=z_only_limits(rigid), path=path, grid=400))
    assert r.duration >= exact * (1 - 1e-6)
    assert r.duration == pytest.approx(exact, rel=2e-2)
    assert r.check.ok(5e-3)
    # ṡ = v / L peaks far above the 100 1/s that toppra's solver holds unscaled
    assert r.sd.max() > 100.0


@pytest.mark.parametrize("S", [0.3, 3.0])
def test_the_scaled_parameter_gives_the_same_plan(rigid, monkeypatch, S):
    # An ordinary path solved in σ = S s must give the plan solved in s: the
    # problem is the same, only toppra's numbers move.
    path = path_from_waypoints([[1.0, 0, 0], [1.05, 0.01, -0.01]], rigid)
    lim = z_only_limits(rigid)
    base = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=150))
    monkeypatch.setattr(toppra_module, "parameter_scale", lambda xmax: S)
    scaled = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=150))
    # The same up to the seidel LP's absolute tolerances (toppra.constants.TINY =
    # 1e-8), which move the speed at a switch point by ~1e-7 of the peak —
    # four orders below the grid's own O(Δs) error.
    assert scaled.duration == pytest.approx(base.duration, rel=1e-6)
    np.testing.assert_allclose(scaled.sd, base.sd, rtol=0, atol=2e-6 * base.sd.max())


def test_parameter_scale_only_scales_what_toppra_would_clip():
    assert toppra_module.parameter_scale(np.array([1.0, toppra_module.SCALED_XMAX])) == 1.0
    S = toppra_module.parameter_scale(np.array([1.0, 4e6]))
    assert S**2 * 4e6 == pytest.approx(toppra_module.SCALED_XMAX)
