"""qp and minmax for a redundancy other than 2 (allocation/conic.py), and polygon's refusal.

On ``3ppps`` (r = 3) and ``4ppps`` (r = 6) the limit-aware methods solve one
cone programme per sample; on a layout without redundancy (r = 0) the family
is the single point G⁻¹ w. Checks: equilibrium, every bound kept on the
result, the bound really binding, qp = its reference where nothing binds,
minmax no worse than any other feasible allocation, infeasible samples named.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocation import SampleStatus, get_allocator
from allocation.bounds import bounds_from_options, scales
from allocation.conic import REGULARISATION
from allocation.linear import internal_force_norm
from allocation.minmax import objective
from allocation.minmax_tiebreak import level
from allocation.nullspace import family, nullspace_basis
from dynamics.mechanism import replace_axes, without_friction
from dynamics.newton_euler import _Model
from dynamics.presets import PPPS3_HOME, ppps3, ppps4
from posture_align.errors import ConfigError
from tests._helpers import PAPER_HOME, TOL_BOUND, TOL_RESIDUAL, check_bounds, motion

# Tolerances TOL_RESIDUAL and TOL_BOUND are stated, with their reasons, in
# tests/_helpers.py. qp against its reference where no bound binds: the cone
# solver's 1e-10 gap in the scaled variables x = λ / r, r = 500 N.
TOL_REFERENCE = 1e-6
#: A block's 1e-10 gap bounds its summed objective, not each sample's: one
#: sample's f may differ from its own programme's by ~1e-8 of the ~1 kN loads.
TOL_BLOCK = 1e-4
#: The cone solver's gap, 1e-10 relative (allocation/conic.py SETTINGS), with margin.
RTOL_SOLVER = 1e-9

#: Bounds per layout: none given (defaults, which do not bind), a binding ball,
#: binding drive bounds, both.
CASES = {
    "3ppps": [
        {},
        {"internal_force": 3.0},
        {"drive_bounds": {"Ax": [-5.0, 5.0], "Cx": [-5.0, 5.0], "By": [-5.0, 5.0]}},
    ],
    "4ppps": [
        {},
        {"internal_force": 1.0},
        {"drive_bounds": {"1z": [-4000.0, 1650.0], "2x": [-3.0, 3.0]}},
        {"drive_bounds": {"1z": [-4000.0, 1650.0]}, "internal_force": 200.0},
    ],
}


def _problem(mech, home, seed=1):
    """The allocation problem of a smooth motion with friction forces zero."""
    mech = without_friction(mech)
    t = np.linspace(0.0, 4.0, 21)
    traj = motion(mech, home, t, seed)
    return _Model(mech, traj).problem(np.zeros((t.size, len(mech.joints))), t)


@pytest.fixture(scope="module")
def problems():
    r0 = replace_axes(ppps3(), Ax={"active": False}, Ay={"active": False}, Bx={"active": False})
    return {
        "3ppps": _problem(ppps3(), PPPS3_HOME),
        "4ppps": _problem(ppps4(), PAPER_HOME),
        "r0": _problem(r0, PPPS3_HOME),
    }


def test_redundancy_of_the_layouts(problems):
    assert {k: p.m - 6 for k, p in problems.items()} == {"3ppps": 3, "4ppps": 6, "r0": 0}


@pytest.mark.parametrize("name", ["3ppps", "4ppps", "r0"])
def test_nullspace_basis_any_dimension(problems, name):
    """N is orthonormal, G N = 0, and f_mp solves G f = w, for d = 3, 6 and 0."""
    p = problems[name]
    N, f_mp = nullspace_basis(p.matrix, p.w)
    d = p.m - 6
    assert N.shape == (p.n, p.m, d)
    np.testing.assert_allclose(
        np.swapaxes(N, 1, 2) @ N, np.broadcast_to(np.eye(d), (p.n, d, d)), atol=1e-12
    )
    np.testing.assert_allclose(p.G @ N, 0.0, atol=1e-12)
    assert p.residual(f_mp).max() < TOL_RESIDUAL


@pytest.mark.parametrize(
    ("name", "options"), [(n, o) for n, cases in CASES.items() for o in cases]
)
@pytest.mark.parametrize("method", ["qp", "minmax"])
def test_bounds_kept_on_the_result(problems, name, options, method):
    p = problems[name]
    alloc = get_allocator(method)(p, options)
    assert (alloc.status == SampleStatus.OK).all(), alloc.message
    check_bounds(p, alloc, options)
    if options and method == "qp":  # dc violates the bounds: qp's point is on one
        drive = p.drive(alloc.f)
        f_int = internal_force_norm(p.matrix, alloc.f)
        tight = []
        if "internal_force" in options:
            tight.append(np.max(f_int) > options["internal_force"] - TOL_BOUND)
        for actuator, (lo, hi) in options.get("drive_bounds", {}).items():
            k = p.actuator_names.index(actuator)
            tight.append(drive[:, k].max() > hi - TOL_BOUND or drive[:, k].min() < lo + TOL_BOUND)
        assert any(tight)


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
def test_qp_is_its_reference_where_nothing_binds(problems, name):
    p = problems[name]
    dc = get_allocator("dc")(p, None).f
    np.testing.assert_allclose(get_allocator("qp")(p, {}).f, dc, atol=TOL_REFERENCE)
    mp = get_allocator("mp")(p, None).f
    np.testing.assert_allclose(get_allocator("qp")(p, {"f_ref": "mp"}).f, mp, atol=TOL_REFERENCE)


@pytest.mark.parametrize(
    ("name", "options"), [(n, o) for n, cases in CASES.items() for o in cases]
)
def test_minmax_is_no_worse_than_qp(problems, name, options):
    """minmax's value is at most qp's (feasible) point's, up to its regulariser and tie-break.

    conic.minmax minimises τ + (ε/2)‖x − x_ref‖² with x = λ / r, ‖x‖ ≤ 1, so
    against any feasible point τ* ≤ τ + (ε/2)(1 + ‖x_ref‖)²: with a small ball
    (r = 3 N, x_ref far outside it) that bias, not the solver, dominates. The
    tie-break then accepts up to τ* (1 + 1e-3) + 1e-9 (:func:`level`).
    """
    p = problems[name]
    bounds = bounds_from_options(p, options)
    s = scales(p, options, bounds)  # each drive's bound on its own side, as minmax takes them
    best = objective(p.drive(get_allocator("minmax")(p, options).f), s)
    other = objective(p.drive(get_allocator("qp")(p, options).f), s)
    fam = family(p, bounds)
    x_ref = np.linalg.norm(fam.coordinates(get_allocator("dc")(p, None).f), axis=1) / fam.radius
    bias = 0.5 * REGULARISATION * (1.0 + x_ref) ** 2
    assert np.all(best <= level(other + bias + RTOL_SOLVER * other))
    assert np.any(best < other * (1.0 - 1e-6))  # and really lower somewhere


def test_infeasible_samples_are_named(problems):
    p = problems["3ppps"]
    options = {"drive_bounds": {"Cz": [-4000.0, 2400.0]}}
    for method in ("qp", "minmax"):
        alloc = get_allocator(method)(p, options)
        bad = alloc.status == SampleStatus.INFEASIBLE
        assert bad.any() and not bad.all()
        assert "drive Cz upper 2400 N" in alloc.message
        assert f"infeasible at {int(bad.sum())} of {p.n} samples" in alloc.message
        check_bounds(p, alloc, options)  # the feasible samples keep every bound


@pytest.mark.parametrize(("name", "r"), [("3ppps", 3), ("4ppps", 6), ("r0", 0)])
def test_polygon_refuses_another_redundancy_by_name(problems, name, r):
    with pytest.raises(
        ConfigError, match=rf"polygon needs a redundancy m - 6 = 2; this machine has {r}"
    ):
        get_allocator("polygon")(problems[name], {})


@pytest.mark.parametrize(
    ("name", "options"),
    [(n, o) for n, cases in CASES.items() for o in cases]
    + [("3ppps", {"drive_bounds": {"Cz": [-4000.0, 2400.0]}})],
)
def test_block_programmes_agree_with_one_per_sample(problems, name, options, monkeypatch):
    """Block-diagonal programmes give the per-sample statuses and qp's f."""
    import allocation.cone_batch as cone_batch

    p = problems[name]
    block = get_allocator("qp")(p, options)
    monkeypatch.setattr(cone_batch, "BLOCK_SAMPLES", 1)
    alone = get_allocator("qp")(p, options)
    np.testing.assert_array_equal(block.status, alone.status)
    ok = alone.status == SampleStatus.OK
    np.testing.assert_allclose(block.f[ok], alone.f[ok], rtol=0, atol=TOL_BLOCK)


def _slsqp_qp(p, bounds, f_ref, k):
    """Sample k's qp solved directly in f by SciPy's SLSQP (a second solver, other variables).

    minimise ½ ‖f − f_ref‖² subject to G f = w, lb ≤ D f + d0 ≤ ub and
    ‖f − G⁺ w‖² ≤ r² (f − G⁺ w is the internal force, in null(G)).
    """
    from scipy.optimize import minimize

    G, w = p.G[k], p.w[k]
    D, d0 = p.drive_matrix, p.drive_offset[k]
    f_mp = np.linalg.lstsq(G, w, rcond=None)[0]
    scale = 1e3  # N: the variables in kN keep SLSQP's tolerances meaningful
    cons = [
        {"type": "eq", "fun": lambda y: (G @ (scale * y) - w) / scale},
        {"type": "ineq", "fun": lambda y: (bounds.upper - D @ (scale * y) - d0) / scale},
        {"type": "ineq", "fun": lambda y: (D @ (scale * y) + d0 - bounds.lower) / scale},
        {
            "type": "ineq",
            "fun": lambda y: (
                (bounds.internal_force**2 - np.sum((scale * y - f_mp) ** 2)) / scale**2
            ),
        },
    ]
    res = minimize(
        lambda y: 0.5 * np.sum((y - f_ref[k] / scale) ** 2),
        f_ref[k] / scale,
        jac=lambda y: y - f_ref[k] / scale,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success, res.message
    return scale * res.x


#: SLSQP's answer in f (kN variables, ftol 1e-14) against the cone solver's, N.
TOL_SECOND_SOLVER = 1e-4


@pytest.mark.parametrize(
    ("name", "options"), [(n, o) for n, cases in CASES.items() for o in cases]
)
def test_qp_matches_a_direct_programme_in_f_by_a_second_solver(problems, name, options):
    """qp (shortcuts and Clarabel in λ) = SLSQP's optimum over f itself, at r = 3 and 6."""
    p = problems[name]
    bounds = bounds_from_options(p, options)
    f_ref = get_allocator("dc")(p).f
    out = get_allocator("qp")(p, options)
    assert np.all(out.status == SampleStatus.OK)
    for k in (0, 7, 20):
        f2 = _slsqp_qp(p, bounds, f_ref, k)
        np.testing.assert_allclose(out.f[k], f2, rtol=0, atol=TOL_SECOND_SOLVER)


@pytest.mark.parametrize(
    ("name", "options", "path"),
    [
        ("4ppps", {"internal_force": 1.0}, "ball"),
        ("4ppps", {"drive_bounds": {"1z": [-4000.0, 1650.0]}}, "row"),
    ],
)
def test_qp_shortcuts_apply_and_need_no_solver(problems, name, options, path, monkeypatch):
    """Where only the ball (W = I) or one drive row binds, qp answers without Clarabel.

    Exactness is :func:`test_qp_matches_a_direct_programme_in_f_by_a_second_solver`'s.
    """
    import allocation.conic as conic

    calls = []
    real = conic.solve
    monkeypatch.setattr(conic, "solve", lambda *a, **k: calls.append(1) or real(*a, **k))
    p = problems[name]
    out = get_allocator("qp")(p, options)
    assert np.all(out.status == SampleStatus.OK)
    fam = family(p, bounds_from_options(p, options))
    margins = fam.margins(fam.coordinates(out.f))
    active = np.abs(margins) <= 1e-6 * 4000
    binding = active[:, -1] if path == "ball" else active[:, :-1].any(axis=1)
    moved = np.min(fam.margins(fam.coordinates(get_allocator("dc")(p).f)), axis=1) < 0
    assert moved.sum() >= 5  # the reference breaks a bound at these samples,
    assert binding[moved].all()  # and the shortcut put them on that bound
    assert not calls


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
@pytest.mark.parametrize("method", ["qp", "minmax"])
def test_an_infeasible_sample_holds_the_internal_force_and_exceeds_no_more_than_mp(
    problems, name, method
):
    """A z drive bound no allocation meets: the point written there never breaks the
    internal-force bound (mp's never does) and exceeds the drive bound no more than mp.
    It was the minimax of every bound: 3ppps Cz and ‖f_int‖ both 52.5 N beyond."""
    p = problems[name]
    mp_drive = get_allocator("mp")(p, {}).f @ p.drive_matrix.T + p.drive_offset
    # every z drive capped 30 N below mp's least: together they cannot carry the weight
    caps = {a: [-4000.0, float(mp_drive[:, k].min()) - 30.0]
            for k, a in enumerate(p.actuator_names) if a.endswith("z")}
    options = {"drive_bounds": caps}
    alloc = get_allocator(method)(p, options)
    bad = alloc.status == SampleStatus.INFEASIBLE
    assert bad.all(), alloc.message
    bounds = bounds_from_options(p, options)
    drive = alloc.f @ p.drive_matrix.T + p.drive_offset
    f_int = internal_force_norm(p.matrix, alloc.f)
    assert np.all(f_int <= bounds.internal_force * (1 + 1e-9))

    def worst(d):
        return np.max(np.maximum(d - bounds.upper, bounds.lower - d), axis=1)

    assert np.all(worst(drive) <= worst(mp_drive) + 1e-6)
    assert np.all(worst(drive) > 0.0)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", p.G, alloc.f), p.w, atol=TOL_RESIDUAL)


@pytest.mark.parametrize("method", ["qp", "minmax"])
def test_screening_a_failed_block_changes_no_answer(problems, method, monkeypatch):
    """A block holding infeasible samples is screened and the rest solved as one block; the
    statuses and forces are those of solving every sample of the failed block alone."""
    import allocation.conic as conic

    p = problems["3ppps"]
    caps = {"Cz": [-4000.0, 2400.0]}  # infeasible at some samples only
    screened = get_allocator(method)(p, {"drive_bounds": caps})
    real = conic.solve
    monkeypatch.setattr(conic, "solve", lambda batch, **kw: real(
        batch, **{k: v for k, v in kw.items() if k != "screen"}))
    alone = get_allocator(method)(p, {"drive_bounds": caps})
    bad = screened.status == SampleStatus.INFEASIBLE
    assert bad.any() and not bad.all()
    np.testing.assert_array_equal(screened.status, alone.status)
    np.testing.assert_allclose(screened.f, alone.f, rtol=0, atol=TOL_BLOCK)
    assert screened.message == alone.message


@pytest.mark.parametrize("method", ["qp", "minmax"])
def test_the_screen_solves_stage_one_once_per_sample(problems, method, monkeypatch):
    """Every sample of a screened block has stage 1 of the least violation solved once: the
    points written at its infeasible samples take the screen's, and they are the points
    stage 1 solved afresh gives (the same forces, to the cone solver's block gap)."""
    import allocation.least_violation as lv

    p = problems["3ppps"]
    options = {"drive_bounds": {"Cz": [-4000.0, 2350.0]}}  # infeasible at every sample
    solved: list[int] = []
    real = lv.held_margin

    def counted(fam):
        solved.append(fam.n)
        return real(fam)

    monkeypatch.setattr(lv, "held_margin", counted)
    kept = get_allocator(method)(p, options)
    assert np.all(kept.status == SampleStatus.INFEASIBLE), kept.message
    assert sum(solved) == p.n  # by the screen, none again for the points
    solved.clear()
    monkeypatch.setattr(lv.StageOneScreen, "stage_one", lambda self, samples: None)
    afresh = get_allocator(method)(p, options)
    assert sum(solved) == 2 * p.n  # the screen's, then the points' own
    np.testing.assert_array_equal(kept.status, afresh.status)
    np.testing.assert_allclose(kept.f, afresh.f, rtol=0, atol=TOL_BLOCK)


def test_drive_bounds_no_internal_force_can_meet_are_named_so(problems):
    """On 3ppps a Cz bound 50 N below Cz's load: λ moves Cz by under 0.01 N per N, so the
    drive bounds cannot all hold at any internal force (HiGHS finds their polytope in λ
    empty at every sample: a second path), and the message says to relax a drive bound,
    not that the internal-force bound is short. At 4ppps, where caps above need more
    internal force, the least ‖f_int‖₂ is that of SLSQP's nearest point to 0 in the drive
    bounds (a third path)."""
    from scipy.optimize import linprog, minimize

    from allocation.least_violation import internal_force_to_hold

    p = problems["3ppps"]
    options = {"drive_bounds": {"Cz": [-4000.0, 2350.0]}}
    fam = family(p, bounds_from_options(p, options))
    H, h = fam.half_planes()
    for k in range(fam.n):
        lp = linprog(np.zeros(fam.dim), A_ub=H[k], b_ub=h[k], bounds=[(None, None)] * fam.dim)
        assert lp.status == 2  # infeasible
    assert np.all(internal_force_to_hold(fam) == np.inf)
    message = get_allocator("qp")(p, options).message
    assert "no internal force lets the drive bounds all hold there: relax a drive bound" in (
        message
    )
    assert "a larger internal-force bound would do" not in message

    p = problems["4ppps"]
    options = {"drive_bounds": {"1z": [-4000.0, 1650.0]}, "internal_force": 20.0}
    fam = family(p, bounds_from_options(p, options))
    need = internal_force_to_hold(fam)
    H, h = fam.half_planes()
    s = 100.0  # λ = s y: SLSQP on numbers of order 1
    for k in range(0, fam.n, 5):
        cons = {"type": "ineq", "fun": lambda y, k=k: (h[k] - s * H[k] @ y) / s,
                "jac": lambda y, k=k: -H[k]}
        res = minimize(lambda y: y @ y, np.zeros(fam.dim), jac=lambda y: 2 * y,
                       constraints=[cons], method="SLSQP", options={"ftol": 1e-14})
        assert res.success, res.message
        assert need[k] == pytest.approx(s * np.linalg.norm(res.x), rel=1e-6, abs=1e-6)
    assert np.all(need > 20.0)
    message = get_allocator("qp")(p, options).message
    assert f"from ‖f_int‖₂ = {need[0]:.6g} N on: a larger internal-force bound would do" in (
        message
    )


def test_the_kept_stage_one_maps_a_partial_screen_to_its_samples(problems, monkeypatch):
    """Cz <= 2400 on 3ppps: some samples infeasible, others answered by a shortcut, so the
    screened batch is a subset (rows = todo) of the family: the kept stage 1 of each screened
    sample is its own (forces and statuses bit for bit those of stage 1 solved afresh)."""
    import allocation.least_violation as lv

    p = problems["3ppps"]
    options = {"drive_bounds": {"Cz": [-4000.0, 2400.0]}}
    kept = get_allocator("qp")(p, options)
    bad = kept.status == SampleStatus.INFEASIBLE
    assert bad.any() and not bad.all()
    screens = []
    real = lv.StageOneScreen.__init__

    def spy(self, fam, rows=None):
        real(self, fam, rows)
        screens.append(self)

    monkeypatch.setattr(lv.StageOneScreen, "__init__", spy)
    again = get_allocator("qp")(p, options)
    [screen] = screens
    assert screen.rows.size < screen.fam.n  # a partial screen: rows is not arange
    monkeypatch.setattr(lv.StageOneScreen, "stage_one", lambda self, samples: None)
    afresh = get_allocator("qp")(p, options)
    np.testing.assert_array_equal(again.status, afresh.status)
    np.testing.assert_array_equal(again.f, afresh.f)
    np.testing.assert_array_equal(kept.f, again.f)
