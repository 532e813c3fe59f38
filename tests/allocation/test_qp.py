"""Physics checks of allocation/qp.py (and the options of allocation/bounds.py)."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from allocation import dc, qp
from allocation.bounds import bounds_from_options
from allocation.nullspace import family
from allocation.planar import least_violation
from allocation.problem import SampleStatus
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from posture_align.errors import ConfigError
from tests.allocation.test_nullspace import CLASH, TIGHT, make_problem, soft_rod3

# Tolerances, stated once.
# Equilibrium: f = f_mp + N λ holds G f = w to rounding (forces of O(2e3) N).
TOL_RESIDUAL = 1e-8
# Bounds: the solver's tolerance (1e-9 of the scaled variables) and the disc's
# cutting-plane stop (1e-9 of r) keep every bound to well within 1e-6 N.
TOL_BOUND = 1e-6
# Two backends (OSQP, Clarabel), each at ~1e-9 of the scaled variables: agree
# to 1e-6 of the force scale (about 2e3 N).
RTOL_BACKENDS = 1e-6
FORCE_SCALE = 2e3

needs_clarabel = pytest.mark.skipif(
    "clarabel" not in qpsolvers.available_solvers, reason="clarabel not installed"
)


@pytest.fixture(scope="module")
def rigid_problem():
    return make_problem(without_friction(wang2023()))


@pytest.fixture(scope="module")
def soft_problem():
    return make_problem(soft_rod3(without_friction(wang2023())))


def check_bounds(problem, alloc, options):
    """Every OK sample holds the platform and keeps every bound."""
    b = bounds_from_options(problem, options)
    ok = alloc.status == SampleStatus.OK
    drive = problem.drive(alloc.f)[ok]
    assert np.all(problem.residual(alloc.f) < TOL_RESIDUAL)
    assert np.all(drive <= b.upper + TOL_BOUND) and np.all(drive >= b.lower - TOL_BOUND)
    fam = family(problem, b, "qp")
    f_int = np.linalg.norm(fam.coordinates(alloc.f), axis=1)[ok]
    assert np.all(f_int <= b.internal_force + TOL_BOUND)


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
    # there f is the least-violation point, still holding the platform
    fam = family(soft_problem, bounds_from_options(soft_problem, CLASH), "qp")
    lam_ref = fam.coordinates(dc.allocate(soft_problem, {}).f)
    lam_lv, delta = least_violation(fam.take(bad), lam_ref[bad])
    np.testing.assert_allclose(fam.coordinates(alloc.f)[bad], lam_lv, atol=1e-9)
    assert np.all(delta < 0.0)


def test_solver_failure_is_reported(soft_problem):
    alloc = qp.allocate(soft_problem, {**TIGHT, "solver_options": {"max_iter": 1}})
    failed = alloc.status == SampleStatus.SOLVER_FAILED
    assert failed.any()
    assert "solver osqp failed" in alloc.message
    # the largest-margin point returned there is feasible
    check_bounds(soft_problem, replace_status_ok(alloc), TIGHT)


def replace_status_ok(alloc):
    from dataclasses import replace

    return replace(alloc, status=np.full(alloc.status.shape, SampleStatus.OK, dtype=object))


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
