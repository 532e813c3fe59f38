"""The exact projection of the free allocation, the hull pruning and the K-gon."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from dynamics.limits import Limits
from planner.coefficients import path_coefficients
from planner.constraints import GridLimits, inscribed_radius, polygon_normals, velocity_bound
from planner.free import acceleration_box, free_rows, project, prune, static_failure
from planner.hull import hull_mask
from planner.path import path_from_expressions

PAPER = ("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")


def lp_feasible(coef, lim, i, u, x, sides):
    """Is there a λ in the K-gon with every drive within bounds? (an independent LP)"""
    E = coef.drive_per_lambda[i]
    d0 = coef.drive_a[i] * u + coef.drive_b[i] * x + coef.drive_c[i]
    U = polygon_normals(sides)
    A = np.vstack([E, -E, U])
    b = np.concatenate(
        [
            lim.drive[:, 1] - d0,
            d0 - lim.drive[:, 0],
            np.full(sides, inscribed_radius(lim.internal_force, sides)),
        ]
    )
    return linprog(np.zeros(2), A_ub=A, b_ub=b, bounds=[(None, None)] * 2).status == 0


@pytest.fixture
def tight(rigid):
    lim = replace(
        Limits.defaults(rigid), drive=np.array([[-2500.0, 2500.0]] * 5), internal_force=300.0
    )
    path = path_from_expressions(*PAPER)
    coef = path_coefficients(rigid, path.evaluate(np.linspace(0, 1, 40)), "mp")
    return coef, lim, GridLimits.of(lim, 40)


def test_projection_is_exact(tight):
    coef, lim, glim = tight
    proj = project(coef, glim, 16)
    box = (np.full(40, 1.5), np.full(40, 6.0))
    rows = prune(project(coef, glim, 16, box=box), *box)
    rng = np.random.default_rng(0)
    seen = {True: 0, False: 0}
    for i in range(0, 40, 2):
        for _ in range(40):
            u, x = rng.uniform(-6, 6), rng.uniform(0, 1.5)
            truth = lp_feasible(coef, lim, i, u, x, 16)
            v = proj.valid[i]
            assert np.all(proj.P[i, v] @ [u, x] <= proj.p0[i, v] + 1e-12) == truth
            assert np.all(rows.A[i] * u + rows.B[i] * x <= rows.C[i] + 1e-12) == truth
            seen[truth] += 1
    assert min(seen.values()) > 150  # both outcomes well represented


def test_pruning_keeps_few_rows_and_no_static_failure(tight):
    coef, _, glim = tight
    xmax, _ = velocity_bound(coef, glim)
    rows, proj = free_rows(coef, glim, 16, xmax)
    assert static_failure(proj) is None
    assert rows.count < 40
    assert acceleration_box(coef, glim, xmax).min() > 0


def test_static_failure_names_the_grid_point(rigid):
    lim = replace(Limits.defaults(rigid), drive=np.array([[-1500.0, 1500.0]] * 5))
    path = path_from_expressions(*PAPER)
    coef = path_coefficients(rigid, path.evaluate(np.linspace(0, 1, 10)), "mp")
    proj = project(coef, GridLimits.of(lim, 10), 16)
    # Four z drives of at most 1500 N cannot carry (561 + 4·33.3) kg · 9.8 = 6803 N.
    i, k = static_failure(proj)
    assert i == 0
    assert "drive" in proj.names[k]


def test_inscribed_polygon_has_its_vertices_on_the_circle():
    # The K-gon of the rows n_kᵀ λ ≤ r cos(π/K), intersected by qhull (not by
    # the angles free.project uses): its vertices lie on the circle, so it is
    # inscribed, and its area is that of the regular K-gon.
    sides, r = 16, 500.0
    U = polygon_normals(sides)
    halfspaces = np.hstack([U, -np.full((sides, 1), inscribed_radius(r, sides))])
    V = HalfspaceIntersection(halfspaces, np.zeros(2)).intersections
    V = np.unique(np.round(V, 9), axis=0)
    assert V.shape == (sides, 2)
    np.testing.assert_allclose(np.linalg.norm(V, axis=1), r, rtol=1e-12)
    area = ConvexHull(V).volume
    assert area == pytest.approx(0.5 * sides * r**2 * np.sin(2 * np.pi / sides), rel=1e-12)


def test_single_drive_rows_are_shifted_by_the_support_of_the_polygon(tight):
    # One drive row p·(u, x) + e·λ ≤ h holds for some λ of the K-gon iff
    # p·(u, x) ≤ h − min_λ e·λ: the minimum from an LP over the K-gon's rows.
    coef, lim, glim = tight
    proj = project(coef, glim, 16)
    n_act = len(coef.actuator_names)
    mag = np.concatenate([glim.drive_magnitude.max(axis=0)] * 2)
    U = polygon_normals(16)
    rho = np.full(16, inscribed_radius(lim.internal_force, 16))
    for i in range(0, 40, 7):
        e = np.concatenate([coef.drive_per_lambda[i], -coef.drive_per_lambda[i]])
        c = coef.drive_c[i]
        h = np.concatenate([lim.drive[:, 1] - c, c - lim.drive[:, 0]])
        for k in range(2 * n_act):
            lp = linprog(e[k], A_ub=U, b_ub=rho, bounds=[(None, None)] * 2)
            assert lp.status == 0
            assert proj.p0[i, k] == pytest.approx((h[k] - lp.fun) / mag[k], abs=1e-9)


def test_hull_mask_matches_qhull_with_garbage_in_invalid_slots():
    rng = np.random.default_rng(1)
    n, m = 200, 50
    P = rng.normal(size=(n, m, 2)) * rng.uniform(0.1, 10, size=(n, 1, 2))
    P[:, :5] = np.round(P[:, :5] * 2) / 2  # repeats and collinear points
    P[:, 5] = P[:, 6]
    valid = rng.uniform(size=(n, m)) < 0.7
    P[~valid] = 1e300  # whatever sits in an unused slot must not matter
    mask = hull_mask(P, valid)
    for i in range(n):
        pts = P[i, valid[i]]
        expected = {tuple(p) for p in pts[ConvexHull(pts).vertices]}
        assert {tuple(p) for p in P[i, mask[i]]} == expected
