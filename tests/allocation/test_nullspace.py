"""Physics and geometry checks of allocation/nullspace.py: the solution family in λ."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from allocation import dc, mp, polygon
from allocation.bounds import bounds_from_options
from allocation.least_violation import infeasible_message
from allocation.linear import internal_force_norm
from allocation.nullspace import family, nullspace_basis
from allocation.planar import least_violation, max_margin, project
from dynamics.mechanism import without_friction
from dynamics.presets import wang2023
from posture_align.errors import ConfigError
from tests._helpers import CLASH, TIGHT, make_problem, soft_rod3

# Tolerances, stated once.
# Identities of the basis (orthonormality, G N = 0, ‖f_int‖ = ‖λ‖) hold to a
# few roundings of O(1) matrices and forces of O(2e3) N.
TOL_IDENTITY = 1e-9
# The feasible set is accepted to FEASIBILITY_RTOL (1e-10) of the 4000 N scale:
# bounds hold to 1e-6 N in every test.
TOL_BOUND = 1e-6
# scipy's SLSQP (the independent reference here) converges to about 1e-6 of the
# 500 N disc (it stops at 2e-4 N on some samples); the exact enumeration must
# agree to 1e-3 N and never be farther from the reference point.
TOL_SLSQP = 1e-3


@pytest.fixture(scope="module")
def rigid_problem():
    return make_problem(without_friction(wang2023()))


@pytest.fixture(scope="module")
def soft_problem():
    return make_problem(soft_rod3(without_friction(wang2023())))


def test_basis_is_orthonormal_and_spans_null_space(rigid_problem):
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    NtN = np.swapaxes(fam.N, 1, 2) @ fam.N
    np.testing.assert_allclose(NtN, np.broadcast_to(np.eye(2), NtN.shape), atol=TOL_IDENTITY)
    np.testing.assert_allclose(rigid_problem.G @ fam.N, 0.0, atol=TOL_IDENTITY)


def test_particular_solution_is_moore_penrose(rigid_problem):
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    f = mp.allocate(rigid_problem, {}).f
    np.testing.assert_allclose(fam.f_mp, f, atol=TOL_IDENTITY * 2e3)
    assert np.all(rigid_problem.residual(fam.f_mp) < 1e-8)


def test_basis_is_continuous_along_the_motion(rigid_problem):
    # Procrustes alignment to the first sample: no sign flips or rotations.
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    assert np.max(np.abs(np.diff(fam.N, axis=0))) < 1e-3


def test_internal_force_norm_is_norm_of_lambda(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, {}), "qp")
    rng = np.random.default_rng(0)
    lam = rng.normal(scale=300.0, size=(soft_problem.n, 2))
    f = fam.forces(lam)
    assert np.all(soft_problem.residual(f) < 1e-8)
    np.testing.assert_allclose(
        internal_force_norm(soft_problem.matrix, f), np.linalg.norm(lam, axis=1), atol=1e-8
    )
    np.testing.assert_allclose(fam.coordinates(f), lam, atol=1e-9)
    np.testing.assert_allclose(fam.drive(lam), soft_problem.drive(f), atol=1e-9)


def test_dc_internal_force_of_soft_rod_matches_worked_value(soft_problem):
    # MODEL.md §7: 574.435 N at t = 5 s for dc with rod 3 at half section.
    fam = family(soft_problem, bounds_from_options(soft_problem, {}), "qp")
    lam = fam.coordinates(dc.allocate(soft_problem, {}).f)
    k = int(np.argmin(np.abs(soft_problem.t - 5.0)))
    assert np.linalg.norm(lam[k]) == pytest.approx(574.435, abs=1.5e-3)


@pytest.mark.parametrize("opts", [TIGHT, CLASH])
def test_projection_is_feasible_and_satisfies_the_variational_inequality(soft_problem, opts):
    # p = P_K(x) iff (x − p)·(y − p) ≤ 0 for every y in K; the y are projections
    # of random points, so they lie in K.
    fam = family(soft_problem, bounds_from_options(soft_problem, opts), "qp")
    rng = np.random.default_rng(1)
    x = rng.normal(scale=600.0, size=(fam.n, 2))
    p, found = project(fam, x)
    assert np.all(fam.margins(p)[found] >= -TOL_BOUND)
    for _ in range(20):
        y, ok = project(fam, rng.normal(scale=600.0, size=(fam.n, 2)))
        inner = np.einsum("nd,nd->n", x - p, y - p)
        assert np.all(inner[found & ok] <= 1e-6 * 600.0**2 * 1e-3)


def test_projection_of_a_feasible_point_is_itself(rigid_problem):
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    lam = np.full((fam.n, 2), 100.0)
    p, found = project(fam, lam)
    assert found.all()
    np.testing.assert_array_equal(p, lam)


def _slsqp_projection(fam, k, x):
    H, h = fam.half_planes()
    cons = [
        {"type": "ineq", "fun": lambda z: h[k] - H[k] @ z},
        {"type": "ineq", "fun": lambda z: fam.radius[k] ** 2 - z @ z},
    ]
    res = minimize(
        lambda z: 0.5 * np.sum((z - x) ** 2) / 1e4,
        np.zeros(2),
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 500},
    )
    return res.x


def test_projection_agrees_with_slsqp(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, TIGHT), "qp")
    lam_ref = fam.coordinates(dc.allocate(soft_problem, {}).f)
    p, found = project(fam, lam_ref)
    assert found.all()
    for k in range(0, fam.n, 20):
        q = _slsqp_projection(fam, k, lam_ref[k])
        np.testing.assert_allclose(p[k], q, atol=TOL_SLSQP)
        assert np.linalg.norm(p[k] - lam_ref[k]) <= np.linalg.norm(q - lam_ref[k]) + 1e-9


def test_max_margin_is_consistent_with_emptiness(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp")
    lam, delta = max_margin(fam)
    _, found = project(fam, np.zeros((fam.n, 2)))
    assert np.any(found) and np.any(~found)
    np.testing.assert_array_equal(found, delta >= -fam.tolerance)
    np.testing.assert_allclose(np.min(fam.margins(lam), axis=1), delta, atol=1e-9)


def test_max_margin_beats_random_points(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp")
    _, delta = max_margin(fam)
    rng = np.random.default_rng(2)
    for _ in range(200):
        y = rng.normal(scale=5.0, size=(fam.n, 2))
        assert np.all(np.min(fam.margins(y), axis=1) <= delta + 1e-9)


def test_default_bounds_center_is_moore_penrose(rigid_problem):
    # Every drive margin exceeds 500 N at λ = 0, so the disc limits δ and the
    # largest-margin point is λ = 0: the Moore–Penrose forces, δ = r.
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    lam, delta = least_violation(fam, np.full((fam.n, 2), 50.0))
    np.testing.assert_allclose(lam, 0.0, atol=1e-9)
    np.testing.assert_allclose(delta, 500.0, atol=1e-9)


def test_infeasible_message_names_sample_time_and_bounds(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp")
    lam, delta = least_violation(fam, np.zeros((fam.n, 2)))
    bad = delta < -fam.tolerance
    msg = infeasible_message(soft_problem, fam, bad, lam)
    k = int(np.flatnonzero(bad)[0])
    assert f"sample {k} " in msg
    assert f"t = {soft_problem.t[k]:.6g} s" in msg
    assert "internal-force bound 3 N" in msg and "drive 1z upper 1715 N" in msg


def test_infeasible_message_with_margins_not_finite_says_so(soft_problem):
    # A platform of ~1e303 kg: the margins overflow to inf or NaN and no bound can be
    # named; the message says why instead of an IndexError on an empty list of bounds.
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp")
    bad = np.ones(fam.n, dtype=bool)
    for lam in (np.full((fam.n, 2), np.nan), np.full((fam.n, 2), np.inf)):
        msg = infeasible_message(soft_problem, fam, bad, lam)
        assert f"infeasible at {fam.n} of {fam.n} samples; first at sample 0 " in msg
        assert "margins of its bounds are not finite numbers" in msg
        assert "NaN" in msg or "inf" in msg


def test_basis_of_a_three_dimensional_redundancy():
    # 3y driven as well: m = 9 unknown components, redundancy 3.
    from dynamics.mechanism import replace_axes

    mech = replace_axes(without_friction(wang2023()), **{"3y": {"active": True}})
    problem = make_problem(mech, step=0.2)
    N, f_mp = nullspace_basis(problem.matrix, problem.w)
    assert N.shape == (problem.n, 9, 3)
    NtN = np.swapaxes(N, 1, 2) @ N
    np.testing.assert_allclose(NtN, np.broadcast_to(np.eye(3), NtN.shape), atol=TOL_IDENTITY)
    np.testing.assert_allclose(problem.G @ N, 0.0, atol=TOL_IDENTITY)
    assert np.max(np.abs(np.diff(N, axis=0))) < 1e-2  # continuous: no flips
    np.testing.assert_allclose(f_mp, mp.allocate(problem).f, atol=TOL_IDENTITY * 2e3)
    fam = family(problem, bounds_from_options(problem, {}))
    assert fam.dim == 3
    with pytest.raises(
        ConfigError, match="polygon needs a redundancy m - 6 = 2; this machine has 3"
    ):
        polygon.allocate(problem, {})


def test_planar_closed_form_is_the_general_alignment(soft_problem):
    # The d = 2 closed form of (YᵀY)^{-1/2} is the eigh route of any d.
    from allocation.nullspace import _align, _align_planar

    rng = np.random.default_rng(4)
    Y = rng.normal(size=(50, 8, 2))
    N2, bad2 = _align_planar(
        np.ascontiguousarray(Y[:, :, 0].T), np.ascontiguousarray(Y[:, :, 1].T)
    )
    N, bad = _align(Y)
    assert not bad.any() and not bad2.any()
    np.testing.assert_allclose(N2, N, atol=1e-12)


def test_a_platform_the_components_do_not_hold_is_refused(monkeypatch):
    # Every rod passive: no unknown component along z, G has rank < 6. The inverse dynamics
    # refuses such a machine before it allocates (Mechanism.check_held); the allocation's own
    # guard is tested here past it.
    from dynamics.mechanism import Mechanism, replace_axes

    rods = {name: {"active": False} for name in ("1z", "2z", "3z", "4z")}
    mech = replace_axes(without_friction(wang2023()), **rods)
    with pytest.raises(ConfigError, match="the platform is not held"):
        make_problem(mech, step=1.0)
    monkeypatch.setattr(Mechanism, "check_held", lambda self: None)
    problem = make_problem(mech, step=1.0)
    with pytest.raises(ConfigError, match="the platform is not held"):
        nullspace_basis(problem.matrix, problem.w)
