"""TOPPRA's free allocation for any redundancy: an inner hull of the projected set."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize

from dynamics.limits import Limits
from dynamics.mechanism import without_friction
from dynamics.presets import ppps3, ppps4
from planner import PLANNERS, PlanProblem
from planner.coefficients import path_coefficients
from planner.constraints import GridLimits, velocity_bound
from planner.free import GAP_RTOL, acceleration_box, inner_hull, support_hull
from planner.path import path_from_expressions

#: Relative tolerance of the re-checked limits (as in test_layouts).
LIMIT_TOL = 5e-3
#: Durations compared across allocations: the inner hull may cost at most its gap.
DURATION_RTOL = 1e-6

#: What SLSQP meets its constraints to, relative to the bound (the hull's own margin is 1e-7).
SOLVER_RTOL = 1e-7

MOVES = {
    "3ppps": {
        "x": "0.02*s", "y": "-0.01*s", "z": "1.2 + 0.03*s",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.02*s",
    },
    "4ppps": {
        "x": "-2.205 + 0.02*s", "y": "1.025 - 0.01*s", "z": "1.24 + 0.03*s",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.005*s",
    },
}  # fmt: skip


def machine(name):
    return without_friction(ppps3() if name == "3ppps" else ppps4())


def path_of(mech, name):
    move = MOVES[name]
    return path_from_expressions(
        *[move[c] for c in mech.coordinates.names], coordinates=mech.coordinates
    )


def tight_limits(mech, path, margin):
    """Every z drive bounded just above its largest static load on the path."""
    lim = Limits.defaults(mech)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 30)), "dc")
    drive = lim.drive.copy()
    for k, name in enumerate(mech.actuator_names):
        if name.endswith("z"):
            drive[k, 1] = float(np.abs(coef.drive_c[:, k]).max()) + margin
    return replace(lim, drive=drive)


def plan(mech, lim, path, allocation, grid=60):
    return PLANNERS["toppra"](
        PlanProblem(mechanism=mech, limits=lim, path=path, allocation=allocation, grid=grid)
    )


@pytest.mark.parametrize(("name", "margin"), [("3ppps", 30.0), ("4ppps", 15.0)])
def test_free_is_between_the_fixed_allocations_and_the_kinematic_plan(name, margin):
    pytest.importorskip("toppra")
    mech = machine(name)
    path = path_of(mech, name)
    lim = tight_limits(mech, path, margin)
    loose = replace(lim, drive=lim.drive * 1e6, internal_force=1e9)
    kinematic = plan(mech, loose, path, "dc")
    free = plan(mech, lim, path, "free")
    assert free.check.ok(LIMIT_TOL), free.check.worst
    assert free.duration >= kinematic.duration * (1 - DURATION_RTOL)
    for fixed in ("dc", "mp"):
        other = plan(mech, lim, path, fixed)
        assert free.duration <= other.duration * (1 + DURATION_RTOL), fixed
    assert free.duration > kinematic.duration * (1 + 1e-3)  # the drives bind


def min_internal_force(coef, lim, i, u, x):
    """Least ‖λ‖ with every drive within bounds at (u, x), and the drives' worst excess, N.

    A QP solved by scipy's SLSQP (a second solver beside the planner's Clarabel).
    """
    E = coef.drive_per_lambda[i]
    d0 = coef.drive_a[i] * u + coef.drive_b[i] * x + coef.drive_c[i]
    G = np.vstack([E, -E])
    h = np.concatenate([lim.drive_upper[i] - d0, d0 - lim.drive_lower[i]])
    res = minimize(
        lambda v: 0.5 * v @ v, np.zeros(E.shape[1]), jac=lambda v: v, method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda v: h - G @ v, "jac": lambda v: -G}],
        options={"ftol": 1e-14, "maxiter": 1000},
    )  # fmt: skip
    return float(np.linalg.norm(res.x)), float(np.max(G @ res.x - h))


@pytest.mark.parametrize(("name", "margin"), [("3ppps", 30.0), ("4ppps", 15.0)])
def test_inner_hull_is_inside_the_exact_set_and_its_gap_is_small(name, margin):
    mech = machine(name)
    path = path_of(mech, name)
    lim = tight_limits(mech, path, margin)
    n = 12
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, n)), "mp")
    grid = GridLimits.of(lim, n)
    xmax, _ = velocity_bound(coef, grid)
    hull = inner_hull(coef, grid, xmax, acceleration_box(coef, grid, xmax))
    rng = np.random.default_rng(0)
    checked = 0
    for i, P in enumerate(hull.points):
        if P.shape[0] == 0:
            continue
        assert hull.gap[i] <= GAP_RTOL
        assert hull.rest_margin[i] > 0
        # Vertices and random convex combinations of them.
        w = rng.dirichlet(np.ones(P.shape[0]) * 0.3, size=20)
        for u, x in np.vstack([P, w @ P]):
            norm, excess = min_internal_force(coef, grid, i, u, x)
            assert norm <= grid.internal_force[i] * (1 + SOLVER_RTOL), (i, u, x, norm)
            assert excess <= SOLVER_RTOL * grid.drive_magnitude[i].max(), (i, u, x, excess)
            checked += 1
    assert checked > 0


def test_support_hull_of_a_disc_meets_its_gap():
    """A disc of radius 2 at (1, 0): support points on the circle, gap below the tolerance."""

    def solve(theta):
        return np.array([1.0, 0.0]) + 2.0 * theta

    P, gap = support_hull(solve, GAP_RTOL)
    assert gap <= GAP_RTOL
    np.testing.assert_allclose(np.linalg.norm(P - [1.0, 0.0], axis=1), 2.0)
    area = 0.5 * abs(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    assert np.pi * 4 <= area * (1 + gap) * (1 + 1e-12)  # the outer bound holds the disc
    assert area <= np.pi * 4


def test_a_vertex_hit_by_several_directions_is_one_vertex():
    """A box's support points repeat (with solver noise): the rows are its four edges."""
    from planner.free_any import InnerHull, _distinct, hull_rows

    rng = np.random.default_rng(1)
    lo, hi = np.array([-1.0, -3.0]), np.array([2.0, 1.0])

    def solve(theta):
        return np.where(theta >= 0, hi, lo) + 1e-12 * rng.standard_normal(2)

    P, gap = support_hull(solve)
    assert gap <= GAP_RTOL
    P = _distinct(P)
    assert P.shape[0] == 4
    rows = hull_rows(InnerHull((P,), np.zeros(1), np.zeros(1)), ("a",))
    used = rows.label[0] == 0
    assert used.sum() == 4
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    for u, x in corners * (1 - 1e-9):
        assert np.all(rows.slack(np.array([u]), np.array([x]))[0] >= 0)
    assert np.all(rows.slack(np.array([2.1]), np.array([0.0]))[0, used].min() < 0)


@pytest.mark.parametrize(("name", "margin"), [("3ppps", 30.0), ("4ppps", 15.0)])
def test_the_stage_carries_the_hull_gap_for_the_plan_summary(name, margin):
    """build_rows keeps the inner hull's gap per grid point (r ≠ 2); None for fixed rows."""
    from planner.stage import build_rows

    mech = machine(name)
    path = path_of(mech, name)
    lim = tight_limits(mech, path, margin)
    n = 12
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, n)), "mp")
    grid = GridLimits.of(lim, n)
    stage = build_rows(coef, grid, True, 16)
    xmax, _ = velocity_bound(coef, grid)
    hull = inner_hull(coef, grid, xmax, acceleration_box(coef, grid, xmax))
    assert stage.hull_gap is not None and stage.hull_gap.shape == (n,)
    np.testing.assert_array_equal(stage.hull_gap, hull.gap)
    assert 0.0 < stage.hull_gap.max() <= GAP_RTOL  # refined, not exact: a gap is reported
    fixed = path_coefficients(mech, path.evaluate(np.linspace(0, 1, n)), "dc")
    assert build_rows(fixed, grid, False, 16).hull_gap is None
