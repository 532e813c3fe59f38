"""Physics checks of allocation/polygon.py: exact planar geometry against the QP solvers."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from allocation import dc, minmax, minmax_tiebreak, mp, polygon, qp
from allocation.bounds import bounds_from_options, scales
from allocation.nullspace import family
from allocation.planar import max_margin
from allocation.problem import SampleStatus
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
    check_bounds,
    make_problem,
    soft_rod3,
)

# Tolerances, stated once.
# polygon is exact to rounding; qp through OSQP is exact to ~1e-9 of the scaled
# variables: they agree to RTOL_BACKENDS (1e-6) of the force scale (2e3 N).
ATOL_FORCE = RTOL_BACKENDS * FORCE_SCALE
# minmax through Clarabel and cutting planes: objective to 1e-7 relative.
RTOL_OBJECTIVE = 1e-7

needs_clarabel = pytest.mark.skipif(
    "clarabel" not in qpsolvers.available_solvers, reason="minmax is solved with clarabel"
)
CASES = [{}, TIGHT, CLASH, {"internal_force": 50.0, "drive_bounds": {"2z": [-4000, 1710]}}]


@pytest.fixture(scope="module")
def soft_problem():
    return make_problem(soft_rod3(without_friction(wang2023())))


@pytest.fixture(scope="module")
def rigid_problem():
    return make_problem(without_friction(wang2023()))


@pytest.mark.parametrize("rule", ["nearest", "center", "minmax"])
@pytest.mark.parametrize("opts", CASES)
def test_holds_platform_and_respects_bounds(soft_problem, opts, rule):
    alloc = polygon.allocate(soft_problem, {**opts, "rule": rule})
    check_bounds(soft_problem, alloc, opts)
    assert (alloc.message == "") == bool(np.all(alloc.status == SampleStatus.OK))


@pytest.mark.parametrize("opts", CASES)
def test_nearest_equals_qp_with_unit_weights(soft_problem, rigid_problem, opts):
    for problem in (soft_problem, rigid_problem):
        a = polygon.allocate(problem, opts)
        b = qp.allocate(problem, opts)
        np.testing.assert_array_equal(a.status, b.status)
        np.testing.assert_allclose(a.f, b.f, atol=ATOL_FORCE)


@needs_clarabel
@pytest.mark.parametrize("opts", CASES)
def test_minmax_objective_equals_minmax(soft_problem, opts, monkeypatch):
    # minmax's tie-break may give back 0.1 % of the optimum for less internal
    # force (allocation/minmax_tiebreak.py); without that tolerance it is exact.
    monkeypatch.setattr(minmax_tiebreak, "OPTIMUM_RTOL", 0.0)
    a = polygon.allocate(soft_problem, {**opts, "rule": "minmax"})
    b = minmax.allocate(soft_problem, opts)
    s = scales(soft_problem, opts, bounds_from_options(soft_problem, opts))
    ok = a.status == SampleStatus.OK
    np.testing.assert_allclose(
        minmax.objective(soft_problem.drive(a.f), s)[ok],
        minmax.objective(soft_problem.drive(b.f), s)[ok],
        rtol=RTOL_OBJECTIVE,
    )


def test_center_with_default_bounds_is_moore_penrose(rigid_problem):
    # Every drive margin exceeds 500 N at λ = 0, so the disc limits the margin
    # and the centre is the force distribution without internal force.
    alloc = polygon.allocate(rigid_problem, {"rule": "center"})
    np.testing.assert_allclose(alloc.f, mp.allocate(rigid_problem, {}).f, atol=1e-9)


def test_center_has_the_largest_margin(soft_problem):
    fam = family(soft_problem, bounds_from_options(soft_problem, TIGHT), "polygon")
    alloc = polygon.allocate(soft_problem, {**TIGHT, "rule": "center"})
    margin = np.min(fam.margins(fam.coordinates(alloc.f)), axis=1)
    _, delta = max_margin(fam)
    np.testing.assert_allclose(margin, delta, atol=1e-6)
    for other in ("nearest", "minmax"):
        f = polygon.allocate(soft_problem, {**TIGHT, "rule": other}).f
        assert np.all(np.min(fam.margins(fam.coordinates(f)), axis=1) <= margin + 1e-9)


def test_nearest_returns_dc_when_no_bound_is_active(rigid_problem):
    alloc = polygon.allocate(rigid_problem, {})
    np.testing.assert_array_equal(alloc.status, SampleStatus.OK)
    np.testing.assert_allclose(alloc.f, dc.allocate(rigid_problem, {}).f, atol=1e-9)


def test_infeasible_samples_are_reported_with_least_violation(soft_problem):
    for rule in ("nearest", "center", "minmax"):
        alloc = polygon.allocate(soft_problem, {**CLASH, "rule": rule})
        bad = alloc.status == SampleStatus.INFEASIBLE
        assert bad.any() and not bad.all()
        k = int(np.flatnonzero(bad)[0])
        assert f"sample {k} (t = {soft_problem.t[k]:.6g} s)" in alloc.message
        assert "internal-force bound 3 N" in alloc.message
    # the same least-violation point whatever the rule
    fs = [
        polygon.allocate(soft_problem, {**CLASH, "rule": r}).f[bad] for r in ("nearest", "center")
    ]
    np.testing.assert_allclose(fs[0], fs[1], atol=1e-9)


def test_end_to_end_inverse_dynamics_with_friction():
    r = inverse_dynamics(soft_rod3(wang2023()), paper_trajectory(0.2), "polygon", TIGHT)
    assert np.all(r.status == SampleStatus.OK) and r.converged.all()
    assert np.all(r.residual < 1e-8)
    assert np.all(r.internal_force <= 500.0 + 1e-6)
    assert np.all(r.drive[:, [2, 4]] <= 1900.0 + 1e-6)


@pytest.mark.parametrize(
    ("opts", "field"),
    [
        ({"rule": "centre"}, "allocation.rule"),
        ({"weights": [1] * 8}, "allocation.weights"),
        ({"solver": "osqp"}, "allocation.solver"),
    ],
)
def test_bad_options_name_the_field(rigid_problem, opts, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        polygon.allocate(rigid_problem, opts)
