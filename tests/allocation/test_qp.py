"""Physics checks of allocation/qp.py (and the options of allocation/bounds.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import qpsolvers

from allocation import dc, qp
from allocation.bounds import bounds_from_options
from allocation.nullspace import family
from allocation.problem import SampleStatus, status_array
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from posture_align.errors import ConfigError
from tests._helpers import (
    CLASH,
    FORCE_SCALE,
    RTOL_BACKENDS,
    TIGHT,
    TOL_BOUND,
    TOL_RESIDUAL,
    check_bounds,
    make_problem,
    soft_rod3,
)

# Tolerances (TOL_RESIDUAL, TOL_BOUND, RTOL_BACKENDS × FORCE_SCALE) are stated
# once, with their reasons, in tests/_helpers.py.

needs_clarabel = pytest.mark.skipif(
    "clarabel" not in qpsolvers.available_solvers, reason="clarabel not installed"
)


@pytest.fixture(scope="module")
def rigid_problem():
    return make_problem(without_friction(wang2023()))


@pytest.fixture(scope="module")
def soft_problem():
    return make_problem(soft_rod3(without_friction(wang2023())))


@pytest.mark.parametrize("layout", ["block", "sample"])
@pytest.mark.parametrize("opts", [{}, TIGHT])
def test_holds_platform_and_respects_bounds(soft_problem, opts, layout):
    alloc = qp.allocate(soft_problem, {**opts, "layout": layout})
    assert np.all(alloc.status == SampleStatus.OK), alloc.message
    assert alloc.message == ""
    check_bounds(soft_problem, alloc, opts)


def test_no_bound_active_returns_dc(rigid_problem):
    alloc = qp.allocate(rigid_problem, {})
    f_dc = dc.allocate(rigid_problem, {}).f
    np.testing.assert_allclose(alloc.f, f_dc, atol=RTOL_BACKENDS * FORCE_SCALE)


def test_drive_bound_below_dc_peak_is_met_exactly_where_dc_exceeds_it(rigid_problem):
    f_dc = dc.allocate(rigid_problem, {}).f
    drive_dc = rigid_problem.drive(f_dc)[:, 0]  # actuator 1z
    peak = int(np.argmax(drive_dc))
    ub = drive_dc[peak] - 1.0
    alloc = qp.allocate(rigid_problem, {"drive_bounds": {"1z": [-4000.0, ub]}})
    drive = rigid_problem.drive(alloc.f)[:, 0]
    over = drive_dc > ub
    assert over[peak] and not over.all()
    assert drive[peak] == pytest.approx(ub, abs=TOL_BOUND)
    np.testing.assert_allclose(drive[over], ub, atol=TOL_BOUND)
    np.testing.assert_allclose(alloc.f[~over], f_dc[~over], atol=RTOL_BACKENDS * FORCE_SCALE)


def test_internal_force_bound_below_dc_is_active(soft_problem):
    # dc's ‖f_int‖ is about 574 N > 500 N: qp puts it on the bound.
    fam = family(soft_problem, bounds_from_options(soft_problem, {}), "qp")
    f_int_dc = np.linalg.norm(fam.coordinates(dc.allocate(soft_problem, {}).f), axis=1)
    over = f_int_dc > 500.0
    assert over.all()
    alloc = qp.allocate(soft_problem, {})
    f_int = np.linalg.norm(fam.coordinates(alloc.f), axis=1)
    np.testing.assert_allclose(f_int, 500.0, atol=TOL_BOUND)


def test_internal_force_bound_tightened_in_rigid_case(rigid_problem):
    fam = family(rigid_problem, bounds_from_options(rigid_problem, {}), "qp")
    f_int_dc = np.linalg.norm(fam.coordinates(dc.allocate(rigid_problem, {}).f), axis=1)
    r = 0.5 * float(np.max(f_int_dc))
    alloc = qp.allocate(rigid_problem, {"internal_force": r})
    f_int = np.linalg.norm(fam.coordinates(alloc.f), axis=1)
    over = f_int_dc > r
    np.testing.assert_allclose(f_int[over], r, atol=TOL_BOUND)


@needs_clarabel
@pytest.mark.parametrize("opts", [TIGHT, {**TIGHT, "weights": [1, 1, 3, 1, 1, 2, 5, 1]}])
def test_osqp_agrees_with_clarabel(soft_problem, opts):
    a = qp.allocate(soft_problem, {**opts, "solver": "osqp"})
    b = qp.allocate(soft_problem, {**opts, "solver": "clarabel"})
    np.testing.assert_allclose(a.f, b.f, atol=RTOL_BACKENDS * FORCE_SCALE)
    check_bounds(soft_problem, b, opts)


def test_block_and_sample_layouts_agree(soft_problem):
    a = qp.allocate(soft_problem, {**TIGHT, "layout": "block"})
    b = qp.allocate(soft_problem, {**TIGHT, "layout": "sample"})
    np.testing.assert_allclose(a.f, b.f, atol=RTOL_BACKENDS * FORCE_SCALE)


def test_weights_change_the_optimum_but_not_the_bounds(soft_problem):
    w = [1, 1, 3, 1, 1, 2, 5, 1]
    a = qp.allocate(soft_problem, TIGHT)
    b = qp.allocate(soft_problem, {**TIGHT, "weights": w})
    check_bounds(soft_problem, b, TIGHT)
    assert np.max(np.abs(a.f - b.f)) > 1.0
    # b minimises the weighted distance: no worse than a in that metric
    f_ref = dc.allocate(soft_problem, {}).f
    wd = lambda f: np.sum(np.asarray(w) * (f - f_ref) ** 2, axis=1)  # noqa: E731
    assert np.all(wd(b.f) <= wd(a.f) * (1 + 1e-9) + 1e-6)


def test_infeasible_samples_are_reported_not_violated(soft_problem):
    alloc = qp.allocate(soft_problem, CLASH)
    bad = alloc.status == SampleStatus.INFEASIBLE
    assert bad.any() and not bad.all()
    k = int(np.flatnonzero(bad)[0])
    assert f"sample {k} " in alloc.message
    assert f"t = {soft_problem.t[k]:.6g} s" in alloc.message
    assert "drive 1z upper 1715 N" in alloc.message
    check_bounds(soft_problem, alloc, CLASH)
    assert "within the internal-force bound" in alloc.message
    # there f holds the platform and the internal-force bound, and its largest drive excess
    # is at most mp's and within EXCESS_RTOL of the least: against a dense polar grid of
    # the disc (a second path, brute force)
    from allocation.least_violation import EXCESS_RTOL

    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp").take(bad)
    lam = fam.coordinates(alloc.f[bad])
    assert np.all(np.linalg.norm(lam, axis=1) <= fam.radius * (1 + 1e-9))
    np.testing.assert_allclose(fam.forces(lam), alloc.f[bad], atol=1e-9)  # in the family

    def excess(points):  # largest drive excess at λ points (n, k, 2), N
        drive = np.einsum("nad,nkd->nka", fam.A, points) + fam.b[:, None, :]
        over = np.maximum(drive - fam.upper[:, None], fam.lower[:, None] - drive)
        return np.maximum(over.max(axis=2), 0.0)

    got = excess(lam[:, None, :])[:, 0]
    assert np.all(got <= excess(np.zeros((fam.n, 1, 2)))[:, 0] + 1e-9)  # never worse than mp
    radius, angle = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 2 * np.pi, 720))
    unit = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1).reshape(-1, 2)
    grid = excess(fam.radius[:, None, None] * unit[None])
    best = grid.min(axis=1)  # an upper bound of the least excess
    lipschitz = np.linalg.norm(fam.A, axis=2).max(axis=1)
    spacing = fam.radius * max(1 / 200, 2 * np.pi / 720)
    scale = np.maximum(np.abs(fam.lower).max(axis=1), np.abs(fam.upper).max(axis=1))
    assert np.all(got <= best + EXCESS_RTOL * np.maximum(scale, fam.radius) + 1e-6)
    assert np.all(got >= best - lipschitz * spacing - 1e-6)  # no better than the least
    assert np.all(got > 0.0)


def test_the_planar_least_violation_is_the_cone_programmes(soft_problem):
    """At r = 2 the held least-violation point is found by exact planar kernels; the cone
    programmes of any redundancy (a second path: Clarabel) find the same point."""
    from allocation.least_violation import held_least_violation

    alloc = qp.allocate(soft_problem, CLASH)
    bad = alloc.status == SampleStatus.INFEASIBLE
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp").take(bad)
    ref = fam.coordinates(dc.allocate(soft_problem, {}).f[bad])
    exact, excess = held_least_violation(fam, ref)
    cones, excess_c = held_least_violation(fam, ref, force_cones=True)
    assert np.all(excess > 0.0)
    np.testing.assert_allclose(excess, excess_c, rtol=0, atol=1e-6)
    np.testing.assert_allclose(exact, cones, rtol=0, atol=1e-5 * fam.radius.max())


def test_solver_failure_is_reported(soft_problem):
    alloc = qp.allocate(soft_problem, {**TIGHT, "solver_options": {"max_iter": 1}})
    failed = alloc.status == SampleStatus.SOLVER_FAILED
    assert failed.any()
    assert "solver osqp failed" in alloc.message
    # the largest-margin point returned there is feasible
    check_bounds(soft_problem, replace_status_ok(alloc), TIGHT)


def replace_status_ok(alloc):
    from dataclasses import replace

    return replace(alloc, status=status_array(alloc.status.shape[0]))


def test_end_to_end_inverse_dynamics_with_friction():
    mech = soft_rod3(wang2023())
    r = inverse_dynamics(mech, paper_trajectory(0.2), "qp", TIGHT)
    assert np.all(r.status == SampleStatus.OK), r.message
    assert r.converged.all()
    assert np.all(r.residual < TOL_RESIDUAL)
    b = bounds_from_options(r.problem, TIGHT)
    assert np.all(r.drive <= b.upper + TOL_BOUND) and np.all(r.drive >= b.lower - TOL_BOUND)
    assert np.all(r.internal_force <= 500.0 + TOL_BOUND)
    assert np.max(r.drive[:, [2, 4]]) == pytest.approx(1900.0, abs=TOL_BOUND)


@pytest.mark.parametrize(
    ("opts", "field"),
    [
        ({"drive_bounds": [[0, 1]]}, "limits.drive"),
        ({"drive_bounds": {"9z": [-1, 1]}}, "limits.drive.9z"),
        ({"drive_bounds": {"1z": [10, -10]}}, "limits.drive.1z"),
        ({"internal_force": 0.0}, "limits.internal_force"),
        ({"internal_force": float("inf")}, "limits.internal_force"),
        ({"f_ref": "wpinv"}, "allocation.f_ref"),
        ({"f_ref": np.zeros(3)}, "allocation.f_ref"),
        ({"solver": "nonexistent"}, "allocation.solver"),
        ({"layout": "diagonal"}, "allocation.layout"),
        ({"solver_options": 3}, "allocation.solver_options"),
        ({"rule": "nearest"}, "allocation.rule"),
        ({"weights": [1, 2]}, "allocation.weights"),
    ],
)
def test_bad_options_name_the_field(rigid_problem, opts, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        qp.allocate(rigid_problem, opts)


def test_unknown_solver_lists_the_available_ones(rigid_problem):
    with pytest.raises(ConfigError) as err:
        qp.allocate(rigid_problem, {"solver": "nonexistent"})
    for name in qpsolvers.available_solvers:
        assert name in str(err.value)


def test_f_ref_mp_and_array(rigid_problem):
    from allocation import mp

    f_mp = mp.allocate(rigid_problem, {}).f
    np.testing.assert_allclose(
        qp.allocate(rigid_problem, {"f_ref": "mp"}).f, f_mp, atol=RTOL_BACKENDS * FORCE_SCALE
    )
    np.testing.assert_allclose(
        qp.allocate(rigid_problem, {"f_ref": f_mp}).f, f_mp, atol=RTOL_BACKENDS * FORCE_SCALE
    )


# --------------------------------------------------------------------------- a direct route

# Clarabel on the joint-force formulation stops at an absolute duality gap of
# 1e-9 N² (the relative gap is switched off: the objective is ~1.6e5 N², so a
# relative stop would allow 1.6e-3 N²) and a feasibility tolerance of 1e-8. The
# objective is 1-strongly convex in f (W ≥ 1), so its point is within
# sqrt(2 · 1e-9) ≈ 4.5e-5 N of the optimum; qp's is within 1e-9 of r. Measured
# agreement: ≤ 2e-9 N with TIGHT, ≤ 1.2e-6 N with CLASH.
ATOL_DIRECT = 5e-5


def direct_qp(problem, k, options, f_ref, weights):
    """qp at sample k solved directly in f, without the null-space reduction.

    minimise ½ (f − f_ref)ᵀ W (f − f_ref) s.t. G f = w, lb ≤ D f + d0 ≤ ub,
    ‖(I − G⁺ G) f‖ ≤ r, as a second-order cone programme given to Clarabel
    itself (not through qpsolvers), G⁺ from numpy's SVD-based pinv.
    """
    import clarabel
    import scipy.sparse as sp

    b = bounds_from_options(problem, options)
    G, w = problem.G[k], problem.w[k]
    D, d0 = problem.drive_matrix, problem.drive_offset[k]
    m, a = G.shape[1], D.shape[0]
    P_int = np.eye(m) - np.linalg.pinv(G) @ G
    W = np.broadcast_to(np.asarray(weights, float), (m,))
    A = np.vstack([G, D, -D, np.zeros((1, m)), -P_int])
    rhs = np.concatenate([w, b.upper - d0, d0 - b.lower, [b.internal_force], np.zeros(m)])
    cones = [
        clarabel.ZeroConeT(6),
        clarabel.NonnegativeConeT(2 * a),
        clarabel.SecondOrderConeT(m + 1),
    ]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs, settings.tol_gap_rel, settings.tol_feas = 1e-9, 1e-14, 1e-8
    solver = clarabel.DefaultSolver(
        sp.csc_matrix(np.diag(W)), -W * f_ref[k], sp.csc_matrix(A), rhs, cones, settings
    )
    sol = solver.solve()
    return np.asarray(sol.x), str(sol.status)


@needs_clarabel
@pytest.mark.parametrize(
    ("opts", "weights"),
    [
        (TIGHT, np.ones(8)),
        ({**TIGHT, "weights": [1, 1, 3, 1, 1, 2, 5, 1]}, [1, 1, 3, 1, 1, 2, 5, 1]),
    ],
)
def test_qp_agrees_with_a_direct_cone_programme_in_the_joint_forces(soft_problem, opts, weights):
    # Rod 3 soft and 2z, 4z ≤ 1900 N: the disc and the drive bounds are active.
    alloc = qp.allocate(soft_problem, opts)
    f_ref = dc.allocate(soft_problem, {}).f
    for k in range(0, soft_problem.n, 2):
        f, status = direct_qp(soft_problem, k, opts, f_ref, weights)
        assert status == "Solved" and alloc.status[k] == SampleStatus.OK
        np.testing.assert_allclose(alloc.f[k], f, atol=ATOL_DIRECT)


@needs_clarabel
def test_qp_infeasible_samples_are_those_of_the_direct_cone_programme(soft_problem):
    alloc = qp.allocate(soft_problem, CLASH)
    f_ref = dc.allocate(soft_problem, {}).f
    for k in range(soft_problem.n):
        f, status = direct_qp(soft_problem, k, CLASH, f_ref, np.ones(8))
        if alloc.status[k] == SampleStatus.INFEASIBLE:
            assert status == "PrimalInfeasible"
        else:
            assert status == "Solved"
            np.testing.assert_allclose(alloc.f[k], f, atol=ATOL_DIRECT)


@pytest.fixture(scope="module")
def redundancy_3_problem():
    # 3y driven as well: 9 unknown components, a redundancy of 3 (no planar kernels).
    from dynamics.mechanism import replace_axes

    mech = replace_axes(soft_rod3(without_friction(wang2023())), **{"3y": {"active": True}})
    return make_problem(mech, step=0.2)


@needs_clarabel
@pytest.mark.parametrize("opts", [TIGHT, CLASH])
def test_qp_of_a_redundancy_of_3_agrees_with_the_direct_cone_programme(redundancy_3_problem, opts):
    problem = redundancy_3_problem
    assert problem.m - 6 == 3
    alloc = qp.allocate(problem, opts)
    check_bounds(problem, alloc, opts)
    f_ref = dc.allocate(problem, {}).f
    for k in range(problem.n):
        f, status = direct_qp(problem, k, opts, f_ref, np.ones(problem.m))
        if alloc.status[k] == SampleStatus.INFEASIBLE:
            assert status == "PrimalInfeasible"
        else:
            assert status == "Solved" and alloc.status[k] == SampleStatus.OK
            np.testing.assert_allclose(alloc.f[k], f, atol=ATOL_DIRECT)
    if opts is CLASH:
        bad = alloc.status == SampleStatus.INFEASIBLE
        assert bad.any() and not bad.all()
        assert "internal-force bound 3 N" in alloc.message


def test_an_infeasible_sample_says_from_what_internal_force_the_drives_hold(soft_problem):
    """CLASH caps ‖f_int‖ at 3 N where 1z ≤ 1715 N needs more: the message gives the least
    ‖f_int‖₂ at which every drive bound holds at the first infeasible sample, and qp there is
    feasible just above that bound and infeasible just below it (a second path: qp's own
    feasibility test with the bound moved)."""
    alloc = qp.allocate(soft_problem, CLASH)
    bad = alloc.status == SampleStatus.INFEASIBLE
    k = int(np.flatnonzero(bad)[0])
    found = re.search(r"from ‖f_int‖₂ = ([0-9.e+-]+) N on: a larger internal-force bound "
                      r"would do", alloc.message)
    assert found, alloc.message
    need = float(found.group(1))
    assert need > CLASH["internal_force"]
    above = qp.allocate(soft_problem, {**CLASH, "internal_force": need * (1 + 1e-4)})
    below = qp.allocate(soft_problem, {**CLASH, "internal_force": need * (1 - 1e-4)})
    assert above.status[k] == SampleStatus.OK, above.message
    assert below.status[k] == SampleStatus.INFEASIBLE
