"""Physics checks of allocation/minmax.py."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from allocation import dc, minmax, minmax_tiebreak, polygon, qp
from allocation.bounds import bounds_from_options, scales
from allocation.minmax_tiebreak import level
from allocation.problem import SampleStatus
from dynamics.mechanism import without_friction
from dynamics.presets import wang2023
from posture_align.errors import ConfigError
from tests._helpers import CLASH, TIGHT, check_bounds, make_problem, soft_rod3

pytestmark = pytest.mark.skipif(
    "clarabel" not in qpsolvers.available_solvers,
    reason="minmax is solved with clarabel (OSQP's ADMM converges poorly on its LP)",
)

# Tolerances, stated once.
# The objective is dimensionless, about 0.43. Clarabel stops at 1e-10 and the
# cutting planes at 1e-9 of r; where the disc is active the optimum is reached
# from outside the disc, so the value agrees with the exact enumeration of
# polygon to 1e-7 relative.
RTOL_OBJECTIVE = 1e-7


def within_tie_break(value, optimum):
    """Whether ``value`` is at most the tie-break's level above ``optimum`` (both (n,))."""
    return np.all(value <= level(optimum * (1.0 + RTOL_OBJECTIVE)))


@pytest.fixture
def exact_stage_two(monkeypatch):
    """The tie-break without its tolerance: stage 2 then keeps stage 1's value (to 1e-9)."""
    monkeypatch.setattr(minmax_tiebreak, "OPTIMUM_RTOL", 0.0)


@pytest.fixture(scope="module")
def soft_problem():
    return make_problem(soft_rod3(without_friction(wang2023())))


@pytest.fixture(scope="module")
def rigid_problem():
    return make_problem(without_friction(wang2023()))


def objective(problem, alloc, opts):
    s = scales(problem, opts, bounds_from_options(problem, opts))
    return minmax.objective(problem.drive(alloc.f), s)


@pytest.mark.parametrize("opts", [{}, TIGHT])
def test_holds_platform_and_respects_bounds(soft_problem, opts):
    alloc = minmax.allocate(soft_problem, opts)
    assert np.all(alloc.status == SampleStatus.OK), alloc.message
    check_bounds(soft_problem, alloc, opts)


@pytest.mark.parametrize(
    "opts", [{}, TIGHT, CLASH, {**TIGHT, "scale": [4000, 100, 4000, 4000, 4000]}]
)
def test_objective_is_the_exact_polygon_minimum_within_the_tie_break(soft_problem, opts):
    a = minmax.allocate(soft_problem, opts)
    b = polygon.allocate(soft_problem, {**opts, "rule": "minmax"})
    np.testing.assert_array_equal(a.status, b.status)
    ok = a.status == SampleStatus.OK
    mine, exact = objective(soft_problem, a, opts)[ok], objective(soft_problem, b, opts)[ok]
    assert np.all(mine >= exact * (1.0 - RTOL_OBJECTIVE))
    assert within_tie_break(mine, exact)


@pytest.mark.parametrize(
    "opts", [{}, TIGHT, CLASH, {**TIGHT, "scale": [4000, 100, 4000, 4000, 4000]}]
)
def test_objective_equals_exact_polygon_minimum_without_tolerance(
    soft_problem, opts, exact_stage_two
):
    a = minmax.allocate(soft_problem, opts)
    b = polygon.allocate(soft_problem, {**opts, "rule": "minmax"})
    np.testing.assert_array_equal(a.status, b.status)
    ok = a.status == SampleStatus.OK
    np.testing.assert_allclose(
        objective(soft_problem, a, opts)[ok],
        objective(soft_problem, b, opts)[ok],
        rtol=RTOL_OBJECTIVE,
    )


def test_no_feasible_allocation_has_a_smaller_largest_drive(soft_problem):
    # Compare with other feasible allocations: qp's and polygon's centre (up to
    # the tie-break's tolerance, which may give a little back for less f_int).
    a = minmax.allocate(soft_problem, TIGHT)
    mine = objective(soft_problem, a, TIGHT)
    for other in (
        qp.allocate(soft_problem, TIGHT),
        polygon.allocate(soft_problem, {**TIGHT, "rule": "center"}),
    ):
        assert within_tie_break(mine, objective(soft_problem, other, TIGHT))


def test_minmax_lowers_the_peak_rod_force_of_dc(soft_problem):
    # dc loads rods 2 and 4 near 2000 N with the soft rod 3; minmax spreads it.
    peak_dc = np.max(soft_problem.drive(dc.allocate(soft_problem, {}).f)[:, [0, 2, 3, 4]])
    a = minmax.allocate(soft_problem, {})
    assert np.max(soft_problem.drive(a.f)[:, [0, 2, 3, 4]]) < peak_dc - 100.0


def test_infeasible_samples_are_reported(soft_problem):
    alloc = minmax.allocate(soft_problem, CLASH)
    bad = alloc.status == SampleStatus.INFEASIBLE
    assert bad.any()
    k = int(np.flatnonzero(bad)[0])
    assert f"sample {k} " in alloc.message and "drive 1z upper 1715 N" in alloc.message
    check_bounds(soft_problem, alloc, CLASH)
    assert np.all(soft_problem.residual(alloc.f) < 1e-8)


def test_default_scales_are_the_bound_on_each_side(rigid_problem):
    b = bounds_from_options(rigid_problem, {})
    s = scales(rigid_problem, {}, b)
    np.testing.assert_array_equal(s.positive, [4000, 1500, 4000, 4000, 4000])
    np.testing.assert_array_equal(s.negative, [4000, 1500, 4000, 4000, 4000])
    # 2z lifts at most 1346 N and pushes 4000 N; 2x never pushes (its lower bound is 0);
    # 4z's scale is given, for both signs
    opts = {
        "drive_bounds": {"2z": [-4000.0, 1346.0], "2x": [0.0, 1500.0]},
        "scale": {"4z": 500.0},
    }
    s = scales(rigid_problem, opts, bounds_from_options(rigid_problem, opts))
    np.testing.assert_array_equal(s.positive, [4000, 1500, 1346, 4000, 500])
    np.testing.assert_array_equal(s.negative, [4000, 1500, 4000, 4000, 500])
    # a drive at either of its bounds scales to 1
    drive = np.array([[4000.0, 1500.0, 1346.0, -4000.0, -500.0], [0, 0, -4000.0, 0, 500.0]])
    np.testing.assert_array_equal(minmax.objective(drive, s), [1.0, 1.0])


def test_an_actuator_held_at_zero_is_no_scale_error_and_stays_at_zero(rigid_problem):
    # 2x bounded [0, 0] (locked): its scale is no bound's magnitude, and its drive is 0 anyway
    opts = {"drive_bounds": {"2x": [0.0, 0.0]}}
    s = scales(rigid_problem, opts, bounds_from_options(rigid_problem, opts))
    assert s.positive[1] == s.negative[1] == 1.0
    alloc = minmax.allocate(rigid_problem, opts)
    assert np.all(alloc.status == SampleStatus.OK), alloc.message
    assert np.max(np.abs(rigid_problem.drive(alloc.f)[:, 1])) < 1e-6
    check_bounds(rigid_problem, alloc, opts)


def test_the_minimum_is_that_of_the_scaled_drives_on_a_grid_of_the_feasible_set(soft_problem):
    """polygon's exact minimum of max_k max(d_k / s⁺_k, −d_k / s⁻_k) against a dense grid.

    The scaled drives are written here, from the bounds (2z and 4z lift at most
    1900 N, push 4000 N), not from the code's scales. The grid's spacing h bounds
    how far above the minimum its best point may be: by max_k ‖A_k‖ h / s_k.
    """
    from allocation.nullspace import family

    bounds = bounds_from_options(soft_problem, TIGHT)
    fam = family(soft_problem, bounds, "polygon", dimension=2)
    lam, value, found = polygon.minmax_value(fam, scales(soft_problem, TIGHT, bounds))
    lo, hi = bounds.lower, bounds.upper
    for k in np.flatnonzero(found)[:: max(1, int(found.sum()) // 8)][:8]:
        one = fam.take(np.array([k]))
        r = float(one.radius[0])
        h = r / 400.0
        g = np.arange(-r, r + h, h)
        X, Y = np.meshgrid(g, g)
        pts = np.column_stack([X.ravel(), Y.ravel()])
        pts = pts[np.linalg.norm(pts, axis=1) <= r]
        d = one.A[0] @ pts.T + one.b[0][:, None]  # (n_act, points), N
        inside = np.all((d >= lo[:, None] - 1e-9) & (d <= hi[:, None] + 1e-9), axis=0)
        scaled = np.max(np.maximum(d / hi[:, None], -d / -lo[:, None]), axis=0)[inside]
        slack = np.max(np.linalg.norm(one.A[0], axis=1) / np.minimum(hi, -lo)) * h * np.sqrt(2)
        assert value[k] <= scaled.min() + 1e-9
        assert value[k] >= scaled.min() - slack


@pytest.mark.parametrize(
    ("opts", "field"),
    [
        ({"scale": [1, 2]}, "allocation.scale"),
        ({"scale": {"1z": -1.0}}, "allocation.scale.1z"),
        ({"scale": {"7x": 1.0}}, "allocation.scale.7x"),
        ({"weights": [1] * 8}, "allocation.weights"),
    ],
)
def test_bad_options_name_the_field(rigid_problem, opts, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        minmax.allocate(rigid_problem, opts)


def test_minmax_of_a_redundancy_of_3_is_no_worse_than_any_feasible_allocation():
    from dynamics.mechanism import replace_axes

    mech = replace_axes(soft_rod3(without_friction(wang2023())), **{"3y": {"active": True}})
    problem = make_problem(mech, step=0.2)
    a = minmax.allocate(problem, TIGHT)
    assert np.all(a.status == SampleStatus.OK), a.message
    check_bounds(problem, a, TIGHT)
    mine = objective(problem, a, TIGHT)
    other = qp.allocate(problem, TIGHT)
    assert np.all(other.status == SampleStatus.OK)
    assert within_tie_break(mine, objective(problem, other, TIGHT))
    assert np.any(mine < objective(problem, other, TIGHT) * (1 - 1e-3))  # and really lower
