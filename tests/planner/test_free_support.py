"""The certified polygons of the free allocation at r ≠ 2 (:mod:`planner.support`).

The inner polygon must lie inside the exact set (every vertex carried by a λ
that meets every drive row and the cone), the outer one must hold the exact
set (weak duality), and the gap between them must bound the inner polygon's
error; the batched support programmes must give what one-by-one Clarabel
solves give.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import planner.free_any as free_any
from allocation.cone_batch import ConeBatch
from allocation.cone_batch import solve as solve_cones
from dynamics.limits import Limits
from planner.coefficients import path_coefficients
from planner.constraints import GridLimits, velocity_bound
from planner.free_any import GAP_RTOL, acceleration_box, inner_hull, support_rows
from planner.support import (
    LiveRows,
    certified,
    dual_bound,
    outer_area,
    polygon_area,
    refit,
    slice_vertices,
    solve_support,
)
from posture_align.errors import InfeasibleError
from tests.planner.test_free_any_r import (
    machine,
    min_internal_force,
    path_of,
    tight_limits,
)

#: Clarabel's objective agrees with itself across formulations to its gap
#: tolerance (1e-10) times the problem's scale; a little room for the scale.
VALUE_RTOL = 1e-8
#: What SLSQP meets its constraints to, relative (as in test_free_any_r).
SOLVER_RTOL = 1e-7


def every_drive_tight(mech, path, margin):
    """Every drive bounded ±(its largest static load + margin): many live rows, rank r."""
    lim = Limits.defaults(mech)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 30)), "dc")
    drive = lim.drive.copy()
    top = np.abs(coef.drive_c).max(axis=0) + margin
    drive[:, 0], drive[:, 1] = -top, top
    return replace(lim, drive=drive)


CASES = {
    "3ppps z": ("3ppps", lambda m, p: tight_limits(m, p, 30.0)),
    "4ppps z": ("4ppps", lambda m, p: tight_limits(m, p, 15.0)),
    "3ppps all": ("3ppps", lambda m, p: every_drive_tight(m, p, 20.0)),
    "4ppps all": ("4ppps", lambda m, p: every_drive_tight(m, p, 20.0)),
}


def setting(case, n=12):
    name, limits = CASES[case]
    mech = machine(name)
    path = path_of(mech, name)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, n)), "mp")
    grid = GridLimits.of(limits(mech, path), n)
    xmax, _ = velocity_bound(coef, grid)
    return coef, grid, xmax, acceleration_box(coef, grid, xmax)


def one_by_one(rows: LiveRows, theta):
    """The support points by :func:`allocation.cone_batch.solve`, one per call, all rows."""
    k, L, d = rows.E.shape
    G = np.zeros((k, L + 4, d + 2))
    G[:, :L, :d] = rows.E * rows.r_inner[:, None, None]
    G[:, :L, d:] = rows.P
    G[:, L:, d:] = [[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]]
    h = np.concatenate([rows.h, np.repeat(rows.box, 2, axis=1)], axis=1)
    q = np.zeros((k, d + 2))
    q[:, d:] = -theta
    z, status = solve_cones(ConeBatch(np.zeros((k, d + 2, d + 2)), q, G, h, np.zeros(d + 2), d), 1)
    assert all(s in ("Solved", "AlmostSolved") for s in status), status
    return z[:, d:]


def directions(count):
    a = 2 * np.pi * (np.arange(count) + 0.37) / count
    return np.stack([np.cos(a), np.sin(a)], axis=1)


@pytest.mark.parametrize("case", sorted(CASES))
def test_batched_support_values_equal_one_by_one_solves(case):
    """Block-diagonal (32 at a time) against one by one, and against allocation.conic."""
    coef, grid, xmax, umax = setting(case)
    idx, rows, _ = support_rows(coef, grid, xmax, umax)
    assert idx.size > 0
    theta = directions(7)
    k = np.repeat(np.arange(idx.size), theta.shape[0])
    sub, th = rows.take(k), np.tile(theta, (idx.size, 1))
    w_block, _, y = solve_support(sub, th)
    w_single, _, _ = solve_support(sub, th, block=1)
    w_conic = one_by_one(sub, th)
    scale = np.abs(th) @ np.ones(2) * sub.box.max(axis=1)
    value = np.sum(th * w_block, axis=1)
    assert np.all(np.abs(value - np.sum(th * w_single, axis=1)) <= VALUE_RTOL * scale)
    assert np.all(np.abs(value - np.sum(th * w_conic, axis=1)) <= VALUE_RTOL * scale)
    # Strong duality: the multipliers' bound (exact, unshrunk set) is just above the value.
    D = dual_bound(sub, y, th)
    assert np.all(D >= value - VALUE_RTOL * scale)
    # What the tightening by SHRINK gives away, for these multipliers.
    lam_term = np.linalg.norm(np.einsum("kld,kl->kd", sub.E, y), axis=1)
    shrink = np.sum(y * (sub.h_exact - sub.h), axis=1) + (sub.r - sub.r_inner) * lam_term
    assert np.all(D - value <= VALUE_RTOL * scale + shrink)


@pytest.mark.parametrize("case", ["4ppps z", "4ppps all"])
def test_any_nonnegative_multipliers_bound_the_exact_support(case):
    """Weak duality: random y ≥ 0, raw or refitted, never bound below the exact support value."""
    coef, grid, xmax, umax = setting(case, n=5)
    idx, rows, _ = support_rows(coef, grid, xmax, umax)
    theta = directions(6)
    k = np.repeat(np.arange(idx.size), theta.shape[0])
    sub, th = rows.take(k), np.tile(theta, (idx.size, 1))
    exact = replace(sub, h=sub.h_exact, r_inner=sub.r)  # the unshrunk set
    value = np.sum(th * solve_support(exact, th)[0], axis=1)
    scale = np.abs(th) @ np.ones(2) * sub.box.max(axis=1)
    rng = np.random.default_rng(3)
    live = np.arange(sub.P.shape[1])[None, :] < sub.count[:, None]
    for _ in range(20):
        y = rng.exponential(size=sub.h.shape) * rng.random(sub.h.shape) ** 4 * live
        y *= 10.0 ** rng.uniform(-4, 0, size=(y.shape[0], 1))
        for yy in (y, refit(sub, y, th)):
            assert np.all(yy >= 0)
            assert np.all(dual_bound(sub, yy, th) >= value - VALUE_RTOL * scale)


def test_refit_meets_the_direction_on_two_active_rows():
    """Two active rows of independent normals: the refitted y has Pᵀy = θ, y ≥ 0 kept."""
    P = np.array([[[1.0, 0.2], [0.1, 1.0], [3.0, 3.0]]])
    rows = LiveRows(
        P, np.zeros((1, 3, 2)), np.ones((1, 3)), np.ones((1, 3)), np.array([3]),
        np.ones((1, 2)), np.ones(1), np.ones(1),
    )  # fmt: skip
    theta = np.array([[0.6, 0.8]])
    y = refit(rows, np.array([[0.5, 0.6, 0.0]]), theta)
    assert y[0, 2] == 0.0 and np.all(y >= 0)
    np.testing.assert_allclose(np.einsum("klc,kl->kc", P, y), theta, rtol=1e-12)


def test_slice_vertices_of_a_box_cut_by_a_row():
    """Box |u| ≤ 2, |x| ≤ 1 cut by u + x ≤ 1 − λ₁ at λ = (0.5, 0): five vertices."""
    rows = LiveRows(
        np.array([[[1.0, 1.0], [0.0, 0.0]]]), np.array([[[1.0, 0.0], [0.0, 0.0]]]),
        np.array([[1.0, 1.0]]), np.array([[1.0, 1.0]]), np.array([1]),
        np.array([[2.0, 1.0]]), np.array([1.0]), np.array([1.0]),
    )  # fmt: skip
    lam = np.array([[[0.5, 0.0]]])
    expected = {(-2.0, -1.0), (1.5, -1.0), (-0.5, 1.0), (-2.0, 1.0)}
    for select in (None, np.array([[[True, False]]])):
        v = slice_vertices(rows, lam, select)[0, 0]
        got = {tuple(np.round(p, 12)) for p in v[np.all(np.isfinite(v), axis=1)]}
        assert got == expected, select


def test_outer_area_of_known_polygons():
    """A square from four half-planes, an octagon with four cuts, unbounded and empty as inf."""
    a = 2 * np.pi * np.arange(8) / 8
    theta = np.stack([np.cos(a), np.sin(a)], axis=1)[None]
    square = np.array([[1.0, 9.0] * 4])  # diagonals far away: redundant
    assert outer_area(theta, square)[0] == pytest.approx(4.0, rel=1e-12)
    octagon = np.ones((1, 8))
    assert outer_area(theta, octagon)[0] == pytest.approx(8 * np.tan(np.pi / 8), rel=1e-12)
    half = theta[:, :4]  # directions 0..3π/4: unbounded
    assert outer_area(half, np.ones((1, 4)))[0] == np.inf
    assert outer_area(theta, -octagon)[0] == np.inf
    # The area of the same square as a counter-clockwise polygon.
    sq = np.array([[[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]]])
    assert polygon_area(sq, np.ones((1, 4), dtype=bool))[0] == pytest.approx(4.0)


@pytest.mark.parametrize("case", ["3ppps all", "4ppps all"])
def test_inner_polygon_vertices_meet_every_row_and_the_cone(case):
    """SLSQP (a second solver) finds a λ within ‖λ‖ ≤ r meeting every drive row at each vertex."""
    coef, grid, xmax, umax = setting(case)
    hull = inner_hull(coef, grid, xmax, umax)
    checked = 0
    for i, P in enumerate(hull.points):
        if P.shape[0] == 0:
            continue
        assert hull.gap[i] <= GAP_RTOL
        assert hull.rest_margin[i] > 0
        for u, x in P:
            norm, excess = min_internal_force(coef, grid, i, u, x)
            assert norm <= grid.internal_force[i] * (1 + SOLVER_RTOL), (i, u, x, norm)
            assert excess <= SOLVER_RTOL * grid.drive_magnitude[i].max(), (i, u, x, excess)
            checked += 1
    assert checked > 0


def dense(rows: LiveRows, count=96):
    """Exact support points of the unshrunk set in many directions: its inner and outer areas."""
    theta = directions(count)
    k = np.repeat(np.arange(rows.P.shape[0]), count)
    exact = replace(rows, h=rows.h_exact, r_inner=rows.r)
    w = one_by_one(exact.take(k), np.tile(theta, (rows.P.shape[0], 1))).reshape(-1, count, 2)
    inner = polygon_area(w, np.ones(w.shape[:2], dtype=bool))  # by angle: counter-clockwise
    D = np.einsum("kmc,mc->km", w, theta)
    return inner, outer_area(np.broadcast_to(theta, (w.shape[0], count, 2)), D)


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("stride", [1, 8, 1000])
def test_the_reported_gap_bounds_the_inner_polygons_error(case, stride, monkeypatch):
    """Area(inner) (1 + gap) holds a dense inner approximation of the exact set; area(inner)
    stays inside a dense outer one. Whatever the anchor stride (every point solved, the
    default, only the ends: most points refined on their own)."""
    monkeypatch.setattr(free_any, "ANCHOR_STRIDE", stride)
    coef, grid, xmax, umax = setting(case)
    hull = inner_hull(coef, grid, xmax, umax)
    idx, rows, _ = support_rows(coef, grid, xmax, umax)
    dense_inner, dense_outer = dense(rows)
    for k, i in enumerate(idx):
        P = hull.points[i]
        area = polygon_area(P[None], np.ones((1, P.shape[0]), dtype=bool))[0]
        assert hull.gap[i] <= GAP_RTOL, (i, hull.gap[i])
        assert area * (1 + hull.gap[i]) >= dense_inner[k] * (1 - 1e-12), (i, area, hull.gap[i])
        assert area <= dense_outer[k] * (1 + 1e-12), (i, area, dense_outer[k])


def test_an_empty_set_is_a_rest_failure_not_a_solver_error():
    """Drives far below the static load: no (s̈, ṡ²) at all; build_rows names the limits."""
    from planner.stage import build_rows

    mech = machine("4ppps")
    path = path_of(mech, "4ppps")
    lim = tight_limits(mech, path, -200.0)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 6)), "mp")
    with pytest.raises(InfeasibleError, match="cannot all be within their bounds") as err:
        build_rows(coef, GridLimits.of(lim, 6), True, 16)
    assert_an_irreducible_conflict(str(err.value), mech, coef, lim)


def test_a_rest_failure_names_two_drives_a_larger_internal_force_would_free():
    """r = 3: Ax and Bx each bounded to at least 300 N, each within its reach at ‖f_int‖ ≤
    500 N, but not both at once (their internal-force directions oppose): both named, and
    the message says a larger internal-force bound would let them."""
    from planner.stage import build_rows

    mech = machine("3ppps")
    path = path_of(mech, "3ppps")
    lim = Limits.defaults(mech)
    drive = lim.drive.copy()
    for name in ("Ax", "Bx"):
        drive[mech.actuator_names.index(name)] = [300.0, 1000.0]
    lim = replace(lim, drive=drive)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 6)), "mp")
    with pytest.raises(InfeasibleError, match="drives Ax Bx cannot all") as err:
        build_rows(coef, GridLimits.of(lim, 6), True, 16)
    assert_an_irreducible_conflict(str(err.value), mech, coef, lim)


def assert_an_irreducible_conflict(text, mech, coef, lim):
    """The drives the message names hold no λ together (scipy's LP, no bound on λ when it
    says "whatever the internal force"), and any one of them dropped, the rest hold with
    ‖λ‖ ≤ r (SLSQP): solvers apart from the planner's Clarabel."""
    import re

    from scipy.optimize import linprog, minimize

    names = re.search(r"drives (.+?) cannot all", text).group(1).split()
    assert len(names) >= 2, text
    at = [mech.actuator_names.index(n) for n in names]
    s0 = float(re.search(r"at s = (\S+?):", text).group(1))
    i = int(np.argmin(np.abs(coef.s - s0)))
    c, D, lo, up = coef.drive_c[i], coef.drive_per_lambda[i], lim.drive[:, 0], lim.drive[:, 1]
    r = lim.internal_force
    A = np.vstack([D[at], -D[at]])
    b = np.concatenate([up[at] - c[at], c[at] - lo[at]])
    lp = linprog(np.zeros(D.shape[1]), A_ub=A, b_ub=b, bounds=(None, None))
    if "whatever the internal force" in text:
        assert lp.status == 2, lp.message  # infeasible
    else:  # a larger internal-force bound would let them; within r not even SLSQP finds one
        assert "a larger bound would let them" in text, text
        assert lp.status == 0 and np.linalg.norm(lp.x) > r, lp.message
        cons = [
            {"type": "ineq", "fun": lambda x: b - A @ x},
            {"type": "ineq", "fun": lambda x: r**2 - x @ x},
        ]
        found = minimize(lambda x: 0.0, np.zeros(D.shape[1]), constraints=cons, method="SLSQP")
        assert not found.success or np.any(A @ found.x > b + 1e-6) or found.x @ found.x > r**2
    for drop in at:
        keep = [a for a in at if a != drop]
        cons = [
            {
                "type": "ineq",
                "fun": lambda x, k=keep: np.concatenate(
                    [up[k] - c[k] - D[k] @ x, c[k] + D[k] @ x - lo[k]]
                ),
            },
            {"type": "ineq", "fun": lambda x: r**2 - x @ x},
        ]
        found = minimize(lambda x: 0.0, np.zeros(D.shape[1]), constraints=cons, method="SLSQP")
        x = found.x
        assert np.linalg.norm(x) <= r * (1 + 1e-9), (drop, x)
        value = c[keep] + D[keep] @ x
        assert np.all(value <= up[keep] + 1e-6) and np.all(value >= lo[keep] - 1e-6), (drop, x)


@pytest.mark.parametrize(
    ("name", "bounds", "side"),
    [("Az", (-100.0, 100.0), "upper"), ("Ax", (600.0, 700.0), "lower")],
)
def test_a_rest_failure_names_the_one_drive_out_of_reach(name, bounds, side):
    """r = 3: one drive bounded beyond its reach at rest is named, with the bound and the
    extreme value any allocation within the internal-force bound gives it; that value is
    the extreme over the internal forces of the ball (sampled here, not the closed form).
    Az is fixed by statics (no internal force moves it), Ax only by them."""
    import re

    from planner.stage import build_rows

    mech = machine("3ppps")
    path = path_of(mech, "3ppps")
    lim = Limits.defaults(mech)
    a = mech.actuator_names.index(name)
    drive = lim.drive.copy()
    drive[a] = bounds
    lim = replace(lim, drive=drive)
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 6)), "mp")
    with pytest.raises(InfeasibleError) as err:
        build_rows(coef, GridLimits.of(lim, 6), True, 16)
    text = str(err.value)
    bound = bounds[1] if side == "upper" else bounds[0]
    assert f"drive {name} is" in text, text
    assert f"{side} bound {bound:g} N (limits.drive.{name})" in text, text
    word = "least" if side == "upper" else "most"
    extreme = float(re.search(rf"at {word} (\S+) N", text).group(1))
    # the drive over internal forces λ of ‖λ‖ ≤ r, r the bound: sampled on the sphere
    rng = np.random.default_rng(3)
    lam = rng.normal(size=(20000, coef.drive_per_lambda.shape[2]))
    lam *= lim.internal_force / np.linalg.norm(lam, axis=1, keepdims=True)
    i = int(np.argmin(np.abs(coef.s - float(re.search(r"at s = (\S+?):", text).group(1)))))
    values = coef.drive_c[i, a] + lam @ coef.drive_per_lambda[i, a]
    span, scale = values.max() - values.min(), 1e-9 * max(1.0, abs(extreme))
    if side == "upper":
        assert extreme > bound
        assert extreme - scale <= values.min() <= extreme + 0.01 * span + scale
    else:
        assert extreme < bound
        assert extreme - 0.01 * span - scale <= values.max() <= extreme + scale


def test_padded_polygon_helpers_match_the_one_polygon_ones():
    """The batched merging of near-repeated vertices and edges equal the per-polygon ones."""
    from planner.free_any import DISTINCT_RTOL, _distinct, _edges
    from planner.hull import distinct_padded, padded_edges

    rng = np.random.default_rng(5)
    polys = []
    for _ in range(40):
        k = int(rng.integers(1, 8))
        a = np.sort(rng.uniform(0, 2 * np.pi, k))
        P = np.stack([np.cos(a), np.sin(a)], axis=1) * rng.uniform(0.5, 2.0, (k, 1))
        if rng.random() < 0.5:  # a vertex hit twice, with solver noise
            j = int(rng.integers(k))
            P = np.insert(P, j + 1, P[j] + 1e-12, axis=0)
        polys.append(P)
    width = max(P.shape[0] for P in polys)
    pad = np.full((len(polys), width, 2), np.nan)
    used = np.zeros((len(polys), width), dtype=bool)
    for i, P in enumerate(polys):
        pad[i, : P.shape[0]], used[i, : P.shape[0]] = P, True
    nrm, c0 = padded_edges(pad, used)
    merged, kept = distinct_padded(pad, used, DISTINCT_RTOL)
    for i, P in enumerate(polys):
        n_i, c_i = _edges(P)
        np.testing.assert_array_equal(nrm[i, : P.shape[0]], n_i)
        np.testing.assert_array_equal(c0[i, : P.shape[0]], c_i)
        np.testing.assert_array_equal(merged[i, kept[i]], _distinct(P))
        assert np.all(kept[i, : kept[i].sum()])  # compacted to the front


def test_certified_has_no_tolerance():
    """A point on a row or on the cone passes; one ulp-scale step beyond fails; NaN fails.

    The inner polygons are sound because this check is exact: the SLSQP
    re-check above has a solver tolerance, this one has none.
    """
    rng = np.random.default_rng(11)
    p, e = rng.normal(size=(1, 5, 2)), rng.normal(size=(1, 5, 3))
    lam = np.array([[[0.3, -0.2, 0.1]]])
    w = np.array([[[0.7, -1.1]]])
    h = (w @ p[0].T + lam @ e[0].T)[0]  # every row active at (w, λ)
    r = np.array([np.linalg.norm(lam)])
    assert certified(p, e, h, r, w, lam).tolist() == [[True]]
    for k in range(5):
        tight = h.copy()
        tight[0, k] = np.nextafter(tight[0, k], -np.inf) - 1e-12 * abs(tight[0, k])
        assert certified(p, e, tight, r, w, lam).tolist() == [[False]], k
    assert certified(p, e, h, r * (1 - 1e-12), w, lam).tolist() == [[False]]
    assert certified(p, e, h, r, np.full_like(w, np.nan), lam).tolist() == [[False]]
