"""minmax's tie-break (allocation/minmax_tiebreak.py): least internal force near the optimum.

Against stage 1 alone (the old minmax, ``least_internal`` patched out), on the
planar case and on r = 3, 6: (a) the largest scaled drive is at most
τ₁ (1 + 1e-3) + 1e-9 at every sample, (b) the internal force is no larger,
(c) every bound holds; on the 3ppps example with friction off, the answer is
mp wherever mp is within the tolerance and the internal force stays well
below its 500 N bound, and the drives move smoothly from sample to sample;
(d) the two stages agree with scipy's (HiGHS linprog, or SLSQP where the
ball binds, then SLSQP for the least-norm point) at a few random samples.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

import allocation.minmax as minmax_module
from allocation import SampleStatus, conic, get_allocator, minmax
from allocation.bounds import bounds_from_options, scales
from allocation.linear import internal_force_norm
from allocation.minmax_tiebreak import OPTIMUM_ATOL, OPTIMUM_RTOL, active_rows, level, near_optimal
from allocation.nullspace import family
from dynamics.mechanism import without_friction
from dynamics.newton_euler import _Model
from dynamics.presets import PPPS3_HOME, ppps3, ppps4, wang2023
from studies.entry import load_case
from tests._helpers import CLASH, PAPER_HOME, TIGHT, check_bounds, make_problem, motion, soft_rod3

EXAMPLE = Path(__file__).parents[2] / "studies" / "examples" / "3ppps.toml"
#: Stage 2 meets its level to the solvers' acceptance, 1e-9 of the scale (1 in τ).
RTOL_LEVEL = 1e-9
#: Internal force: stage 2's is no larger than stage 1's but for rounding, N.
TOL_INTERNAL = 1e-6
#: Forces equal to mp's where mp is within the level: rounding of f = f_mp + N λ, N.
TOL_FORCE = 1e-8
#: scipy's stage 1 against ours, in τ (SLSQP stops at ~1e-9, HiGHS at ~1e-12).
TOL_TAU = 1e-8
#: scipy's stage-2 point against ours, N (SLSQP at ftol 1e-16, |λ| up to 1.2 kN).
TOL_LAMBDA = 1e-5


def _problem(mech, traj):
    mech = without_friction(mech)
    return _Model(mech, traj).problem(np.zeros((traj.n, len(mech.joints))), traj.t)


@pytest.fixture(scope="module")
def example():
    """The 3ppps example's motion (201 samples), friction off."""
    case = load_case(EXAMPLE)
    return _problem(case.mechanism, case.trajectory)


@pytest.fixture(scope="module")
def problems(example):
    t = np.linspace(0.0, 4.0, 21)
    return {
        "wang2023-soft": make_problem(soft_rod3(without_friction(wang2023()))),
        "3ppps-example": example,
        "3ppps": _problem(ppps3(), motion(ppps3(), PPPS3_HOME, t, 1)),
        "4ppps": _problem(ppps4(), motion(ppps4(), PAPER_HOME, t, 1)),
    }


def stage_one(problem, options):
    """minmax without its tie-break: what it returned before."""
    keep = minmax_module.least_internal
    minmax_module.least_internal = lambda fam, alloc, scale, rtol=None: alloc
    try:
        return minmax.allocate(problem, options)
    finally:
        minmax_module.least_internal = keep


def scaled_peak(problem, options, f):
    """max_k |drive_k| / s_k per sample, with the scales minmax takes."""
    s = scales(problem, options, bounds_from_options(problem, options))
    return minmax.objective(problem.drive(f), s)


CASES = [
    ("wang2023-soft", {}),
    ("wang2023-soft", TIGHT),
    ("wang2023-soft", CLASH),
    ("3ppps-example", {}),
    ("3ppps", {}),
    ("3ppps", {"drive_bounds": {"Ax": [-5.0, 5.0], "Cx": [-5.0, 5.0], "By": [-5.0, 5.0]}}),
    ("4ppps", {}),
    ("4ppps", {"drive_bounds": {"1z": [-4000.0, 1650.0]}, "internal_force": 200.0}),
]


@pytest.mark.parametrize(("name", "options"), CASES)
def test_within_tolerance_less_internal_force_bounds_kept(problems, name, options):
    p = problems[name]
    old, new = stage_one(p, options), minmax.allocate(p, options)
    np.testing.assert_array_equal(new.status, old.status)
    ok = new.status == SampleStatus.OK
    assert ok.any()
    tau_old = scaled_peak(p, options, old.f)[ok]
    tau_new = scaled_peak(p, options, new.f)[ok]
    assert np.all(tau_new <= level(tau_old) * (1.0 + RTOL_LEVEL))  # (a)
    f_int_old = internal_force_norm(p.matrix, old.f)[ok]
    f_int_new = internal_force_norm(p.matrix, new.f)[ok]
    assert np.all(f_int_new <= f_int_old + TOL_INTERNAL)  # (b)
    check_bounds(p, new, options)  # (c)
    np.testing.assert_array_equal(new.f[~ok], old.f[~ok])  # infeasible samples untouched


@pytest.mark.parametrize(("name", "options"), [c for c in CASES if not c[0].startswith("wang")])
def test_active_set_answers_are_the_solvers(problems, name, options):
    """Where the active set answers stage 2 (r = 3, 6), Clarabel finds the same point."""
    p = problems[name]
    bounds = bounds_from_options(p, options)
    old = stage_one(p, options)
    ok = np.flatnonzero(old.status == SampleStatus.OK)
    fam = family(p, bounds).take(ok)
    sub = near_optimal(fam, fam.coordinates(old.f[ok]), scales(p, options, bounds))
    lam, answered = active_rows(sub)
    assert answered.any()
    H, h = sub.half_planes()
    rho, d = sub.radius[:, None], sub.dim
    eye = np.broadcast_to(np.eye(d), (sub.n, d, d)).copy()
    x, _ = conic.solve(conic.ConeBatch(eye, np.zeros((sub.n, d)), H, h / rho, np.zeros(d), d))
    np.testing.assert_allclose(lam[answered], (x * rho)[answered], atol=TOL_LAMBDA)


def test_the_stated_tolerance():
    assert (OPTIMUM_RTOL, OPTIMUM_ATOL) == (1e-3, 1e-9)
    np.testing.assert_allclose(level(np.array([0.6, 0.0])), [0.6006 + 1e-9, 1e-9])


def test_3ppps_example_is_mp_where_mp_is_near_optimal(example):
    """Measured: stage 1 sits on the 500 N ball at 200 of 201 samples; stage 2 is mp at 108.

    The rods' vertical loads are statically determined but for the tilt
    (α ≤ 0.01 rad), so internal force lowers Cz's peak by at most 0.19 % at
    t = 4 s: within 0.1 % the answer is mp (no internal force); beyond it, on
    the level, with at most 230 N.
    """
    p = example
    old, new = stage_one(p, {}), minmax.allocate(p, {})
    assert np.all(new.status == SampleStatus.OK)
    f_int_old = internal_force_norm(p.matrix, old.f)
    f_int_new = internal_force_norm(p.matrix, new.f)
    assert np.sum(f_int_old > 499.99) == 200
    f_mp = get_allocator("mp")(p, None).f
    tau_old, tau_new = scaled_peak(p, {}, old.f), scaled_peak(p, {}, new.f)
    near = scaled_peak(p, {}, f_mp) <= level(tau_old)
    assert near.sum() == 108 and near[:108].all()  # the first 2.14 s
    np.testing.assert_allclose(new.f[near], f_mp[near], atol=TOL_FORCE)
    np.testing.assert_allclose(tau_new[~near], level(tau_old[~near]), rtol=RTOL_LEVEL)
    assert f_int_new.max() < 231.0
    assert np.all(np.diff(f_int_new[~near]) > 0.0)  # it grows with the tilt, smoothly


def test_3ppps_example_drives_are_continuous(example):
    """Largest change of any drive between samples (0.02 s): 375 N before, 3.5 N now."""
    p = example
    jump = np.max(np.abs(np.diff(p.drive(minmax.allocate(p, {}).f), axis=0)))
    jump_mp = np.max(np.abs(np.diff(p.drive(get_allocator("mp")(p, None).f), axis=0)))
    assert jump < 4.0 and jump_mp < 0.2
    f_int = internal_force_norm(p.matrix, minmax.allocate(p, {}).f)
    assert np.max(np.abs(np.diff(f_int))) < 5.0


def _scipy_two_stage(fam, k, scale, tau_1):
    """Stage 1 by HiGHS (r ≥ 1e5 N: the ball does not bind) or SLSQP (with it); stage 2 by SLSQP.

    Stage 2 takes the level from ``tau_1`` (ours), so the two stage-2 sets are
    the same and the points comparable; stage 1 is compared by value.
    """
    A, b, lo, hi, r = fam.A[k], fam.b[k], fam.lower[k], fam.upper[k], float(fam.radius[k])
    a, d = A.shape
    col = -np.ones((a, 1))
    sp, sn = scale.positive, scale.negative  # drive / s⁺ ≤ τ and −drive / s⁻ ≤ τ
    G = np.vstack(
        [np.hstack([A / sp[:, None], col]), np.hstack([-A / sn[:, None], col])]
        + [np.hstack([A, np.zeros((a, 1))]), np.hstack([-A, np.zeros((a, 1))])]
    )
    h = np.concatenate([-b / sp, b / sn, hi - b, b - lo])
    c = np.zeros(d + 1)
    c[-1] = 1.0
    if r >= 1e5:  # the LP alone: its optimum is the programme's if the ball holds there
        lp = linprog(c, A_ub=G, b_ub=h, bounds=[(None, None)] * (d + 1), method="highs")
        assert lp.status == 0 and np.linalg.norm(lp.x[:d]) < r
        tau = lp.fun
    else:
        z0 = np.zeros(d + 1)
        z0[-1] = np.max(np.maximum(b / sp, -b / sn))
        cons = [
            {"type": "ineq", "fun": lambda z: h - G @ z, "jac": lambda z: -G},
            {"type": "ineq", "fun": lambda z: r * r - z[:d] @ z[:d]},
        ]
        res = minimize(
            lambda z: z[-1], z0, jac=lambda z: c, constraints=cons, method="SLSQP",
            options={"ftol": 1e-15, "maxiter": 1000},
        )  # fmt: skip
        tau = res.x[-1]
    cap = level(np.array([tau_1]))[0]
    up, dn = np.minimum(hi, cap * sp), np.maximum(lo, -cap * sn)
    G2, h2 = np.vstack([A, -A]), np.concatenate([up - b, b - dn])
    res2 = minimize(
        lambda x: 0.5 * x @ x, np.zeros(d), jac=lambda x: x, method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda x: h2 - G2 @ x, "jac": lambda x: -G2}],
        options={"ftol": 1e-16, "maxiter": 1000},
    )  # fmt: skip
    return tau, res2.x


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("3ppps-example", {}),
        ("3ppps-example", {"internal_force": 1e5}),
        ("4ppps", {}),
        # asymmetric bounds: each sign of a drive scaled by its own bound
        ("3ppps-example", {"drive_bounds": {"Cz": [-4000.0, 2450.0], "Az": [-900.0, 4000.0]}}),
    ],
)
def test_two_stages_agree_with_scipy(problems, name, options):
    p = problems[name]
    bounds = bounds_from_options(p, options)
    scale = scales(p, options, bounds)
    fam = family(p, bounds)
    tau_1 = scaled_peak(p, options, stage_one(p, options).f)
    lam = fam.coordinates(minmax.allocate(p, options).f)
    rng = np.random.default_rng(7)
    for k in sorted(rng.choice(p.n, size=4, replace=False)) + [p.n - 1]:
        tau, lam_ref = _scipy_two_stage(fam, k, scale, tau_1[k])
        assert abs(tau_1[k] - tau) <= TOL_TAU, k
        np.testing.assert_allclose(lam[k], lam_ref, atol=TOL_LAMBDA, err_msg=f"sample {k}")


def test_optimum_rtol_is_an_option_checked_and_zero_keeps_the_minimum():
    import pytest as _pytest

    from allocation.options import MinmaxOptions
    from posture_align.errors import ConfigError

    assert MinmaxOptions().optimum_rtol is None and OPTIMUM_RTOL == 1e-3  # the default
    for bad in (-1e-3, 0.5, float("nan"), True, "0.1"):
        with _pytest.raises(ConfigError, match="allocation.optimum_rtol"):
            MinmaxOptions(optimum_rtol=bad)
    assert level(np.array([2.0]), 0.0)[0] == 2.0 + OPTIMUM_ATOL
    assert level(np.array([2.0]), 0.01)[0] == 2.0 * 1.01 + OPTIMUM_ATOL


@pytest.mark.parametrize("name", ["3ppps-example", "4ppps"])
def test_the_solver_fallback_gives_the_active_set_s_answer(problems, monkeypatch, name):
    # with no active-set steps every sample goes to the cone solver (Clarabel)
    from allocation import minmax_tiebreak

    p = problems[name]
    ours = minmax.allocate(p, {})
    monkeypatch.setattr(minmax_tiebreak, "ACTIVE_STEPS", 0)
    theirs = minmax.allocate(p, {})
    assert np.all(theirs.status == ours.status)
    check_bounds(p, theirs, {})
    # Clarabel's points are ~1e-6 of the 1 kN scale off the exact ones: compare the norms, N
    a, b = (internal_force_norm(p.matrix, x.f) for x in (ours, theirs))
    np.testing.assert_allclose(b, a, atol=1e-3)


def test_a_sample_stage_2_cannot_answer_keeps_stage_1_and_says_so(problems, monkeypatch):
    from allocation import minmax_tiebreak

    p = problems["3ppps"]
    old = stage_one(p, {})
    monkeypatch.setattr(
        minmax_tiebreak,
        "least_norm",
        lambda fam: (np.full((fam.n, fam.dim), np.nan), np.zeros(fam.n, dtype=bool)),
    )
    new = minmax.allocate(p, {})
    np.testing.assert_array_equal(new.f, old.f)
    assert "the optimum's own point is kept there" in new.message
