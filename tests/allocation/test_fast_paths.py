"""The fast paths of ``qp`` and ``minmax`` at a redundancy other than 2 against the general route.

- :func:`allocation.nullspace.nearest_solution` (no basis) is f_mp + N λ₀
  with λ₀ the unconstrained minimiser in a basis, and ‖f_int‖ = ‖λ₀‖;
- :func:`allocation.nullspace.free_answer` answers exactly the samples where the
  basis route's unconstrained minimiser keeps every bound;
- ``qp`` with the free path gives the f and statuses of ``qp`` without it, on
  problems where some samples are free, some moved by a shortcut, some solved
  by Clarabel and some infeasible, and its messages number the samples of the
  whole problem;
- the Newton–Schulz (YᵀY)^{-1/2} of the basis is the eigendecomposition's;
- the shortcut's answers (one row, two rows, ball) are optima: no worse than
  Clarabel's, on the motions and on random synthetic problems, and a row the
  reference meets is not made active;
- the epigraph rows ``minmax`` leaves out cannot bind, and leaving them out
  changes no status or value.

Random weights, references and bounds on the 3ppps (r = 3) and 4ppps (r = 6)
motions of tests/allocation/test_conic.py, and synthetic families.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

import allocation.conic as conic
from allocation import SampleStatus, get_allocator
from allocation.bounds import Bounds, bounds_from_options
from allocation.nullspace import FEASIBILITY_RTOL, family, free_answer, nearest_solution
from dynamics.presets import PPPS3_HOME, ppps3, ppps4
from tests._helpers import PAPER_HOME, check_bounds
from tests.allocation.test_conic import TOL_BLOCK, _problem

#: Two routes to one point, each a few 6 × 6 solves on forces of O(2e3) N.
TOL_ROUNDING = 1e-9


@pytest.fixture(scope="module")
def problems():
    return {"3ppps": _problem(ppps3(), PPPS3_HOME), "4ppps": _problem(ppps4(), PAPER_HOME)}


def _basis_route(fam, f_ref, W):
    """λ₀ = −(NᵀWN)⁻¹ NᵀW (f_mp − f_ref), the unconstrained minimiser in the basis."""
    WN = W[..., None] * fam.N
    P = np.swapaxes(fam.N, 1, 2) @ WN
    g = np.einsum("nmd,nm->nd", WN, fam.f_mp - f_ref)
    return -np.linalg.solve(P, g[..., None])[..., 0]


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
@pytest.mark.parametrize("per_sample", [False, True])
def test_nearest_solution_is_the_basis_routes_minimiser(problems, name, per_sample):
    p = problems[name]
    rng = np.random.default_rng(7)
    f_ref = get_allocator("dc")(p).f + rng.normal(scale=300.0, size=(p.n, p.m))
    W = rng.uniform(0.2, 5.0, size=(p.n, p.m) if per_sample else p.m)
    f, internal = nearest_solution(p.matrix, p.w, f_ref, W)
    fam = family(p, bounds_from_options(p, {}))
    lam = _basis_route(fam, f_ref, np.broadcast_to(W, f_ref.shape))
    np.testing.assert_allclose(f, fam.forces(lam), rtol=0, atol=TOL_ROUNDING)
    np.testing.assert_allclose(internal, np.linalg.norm(lam, axis=1), rtol=0, atol=TOL_ROUNDING)
    assert np.all(p.residual(f) < TOL_ROUNDING)


def _mixed_bounds(p, rng, lam):
    """Bounds that the unconstrained minimisers λ meet at about half of the samples.

    Each drive's upper bound at its median over the samples (plus noise), the
    internal-force bound between the middle two ‖λ‖: every sample is on one side or
    the other, by far more than the tolerance.
    """
    base = bounds_from_options(p, {})
    fam = family(p, base)
    drive = fam.drive(lam)
    k = rng.choice(len(p.actuator_names), size=2, replace=False)
    upper = base.upper.copy()
    upper[k] = np.median(drive[:, k], axis=0) + rng.normal(scale=1.0, size=2)
    size = np.sort(np.linalg.norm(lam, axis=1))
    radius = float(0.5 * (size[p.n // 2 - 1] + size[p.n // 2]))  # between two samples
    return Bounds(base.lower.copy(), upper, radius, p.actuator_names)


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_answer_flags_the_samples_the_basis_route_answers(problems, name, seed):
    p = problems[name]
    rng = np.random.default_rng(seed)
    f_ref = get_allocator("dc")(p).f + rng.normal(scale=100.0, size=(p.n, p.m))
    W = rng.uniform(0.5, 2.0, size=p.m)
    fam0 = family(p, bounds_from_options(p, {}))
    lam = _basis_route(fam0, f_ref, np.broadcast_to(W, f_ref.shape))
    bounds = _mixed_bounds(p, rng, lam)
    f, answered = free_answer(p, bounds, f_ref, W)
    fam = family(p, bounds)
    margins = np.min(fam.margins(lam), axis=1)
    assert np.all(np.abs(margins) > 1e-6 * fam.tolerance / FEASIBILITY_RTOL)  # none at the edge
    np.testing.assert_array_equal(answered, margins >= 0.0)
    assert 0 < answered.sum() < p.n  # both kinds of sample
    np.testing.assert_allclose(f[answered], fam.forces(lam)[answered], atol=TOL_ROUNDING)


def _without_free_path(monkeypatch):
    """qp with free_answer answering no sample: every one through the family and shortcut."""
    real = conic.free_answer

    def none(*args):
        f, answered = real(*args)
        return f, np.zeros_like(answered)

    monkeypatch.setattr(conic, "free_answer", none)


#: (machine, options): some samples free, the others moved by a bound or infeasible.
MIXED = [
    ("3ppps", {"drive_bounds": {"Cz": [-4000.0, 2400.0]}}),
    (
        "4ppps",
        {
            "drive_bounds": {
                "1z": [-4000.0, 1698.5],
                "2x": [-10.0, 10.0],
                "4y": [-8.0, 8.0],
                "3x": [-12.0, 12.0],
            }
        },
    ),
    ("4ppps", {"drive_bounds": {"1z": [-4000.0, 1698.5]}, "internal_force": 1.5}),
]


@pytest.mark.parametrize(("name", "options"), MIXED)
def test_qp_with_the_free_path_is_qp_without_it(problems, name, options, monkeypatch):
    p = problems[name]
    solved = []
    real = conic.solve
    monkeypatch.setattr(conic, "solve", lambda batch, **kw: solved.append(1) or real(batch, **kw))
    fast = get_allocator("qp")(p, options)
    assert solved  # Clarabel has samples too
    bounds = bounds_from_options(p, options)
    free = free_answer(p, bounds, get_allocator("dc")(p).f, np.ones(p.m))[1]
    assert free.any() and not free.all()  # both paths are taken
    _without_free_path(monkeypatch)
    slow = get_allocator("qp")(p, options)
    np.testing.assert_array_equal(fast.status, slow.status)
    np.testing.assert_allclose(fast.f[free], slow.f[free], rtol=0, atol=TOL_ROUNDING)
    ok = slow.status == SampleStatus.OK
    # the others: Clarabel on a family aligned to another first sample, in other blocks
    np.testing.assert_allclose(fast.f[ok], slow.f[ok], rtol=0, atol=TOL_BLOCK)
    assert fast.message == slow.message


def test_messages_number_the_samples_of_the_whole_problem(problems):
    p = problems["3ppps"]
    options = {"drive_bounds": {"Cz": [-4000.0, 2400.0]}}
    out = get_allocator("qp")(p, options)
    bad = np.flatnonzero(out.status == SampleStatus.INFEASIBLE)
    bounds = bounds_from_options(p, options)
    free = free_answer(p, bounds, get_allocator("dc")(p).f, np.ones(p.m))[1]
    assert free[: bad[0]].any()  # samples before the first infeasible one skip the family
    k = int(bad[0])
    assert f"infeasible at {bad.size} of {p.n} samples; first at sample {k} " in out.message
    assert f"(t = {p.t[k]:.6g} s)" in out.message
    assert re.search(r"first at sample (\d+)", out.message).group(1) == str(k)


# --------------------------------------------------------------------------- the basis


def _near_orthonormal(rng, n, m, d, spread):
    """Y = Q + noise with Q orthonormal columns: YᵀY within about ``spread`` of I."""
    Q = np.linalg.qr(rng.normal(size=(n, m, d)))[0]
    return Q + spread * rng.normal(size=Q.shape) / np.sqrt(m)


@pytest.mark.parametrize(("m", "d"), [(9, 3), (12, 6)])
@pytest.mark.parametrize("steps", [None, 2])
def test_newton_alignment_is_the_eigendecomposition(m, d, steps, monkeypatch):
    """_align (Newton–Schulz near I, eigh elsewhere) = the eigh route at every sample.

    Samples near I (several spreads) and far from it (eigh) in one call; with
    two Newton steps allowed, the near samples not converged fall back to eigh.
    """
    import allocation.nullspace as ns

    if steps is not None:
        monkeypatch.setattr(ns, "NEWTON_STEPS", steps)
    rng = np.random.default_rng(11)
    Y = np.concatenate([_near_orthonormal(rng, 40, m, d, s) for s in (1e-6, 1e-3, 0.1, 0.3, 1.0)])
    S = np.swapaxes(Y, 1, 2) @ Y
    near = np.linalg.norm(S - np.eye(d), axis=(1, 2)) <= ns.NEWTON_START
    assert 40 < near.sum() < Y.shape[0] - 40  # both routes
    done = ns._inverse_sqrt_newton(S[near])[1]
    assert done.all() if steps is None else (done.any() and not done.all())
    N, bad = ns._align(Y)
    N_ref, bad_ref = ns._align_eigh(Y, S)
    np.testing.assert_array_equal(bad, bad_ref)
    np.testing.assert_allclose(N[~bad], N_ref[~bad], rtol=0, atol=1e-13)
    NtN = np.swapaxes(N[near], 1, 2) @ N[near]
    np.testing.assert_allclose(NtN, np.broadcast_to(np.eye(d), NtN.shape), atol=1e-13)


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
def test_basis_of_the_motion_is_the_eigendecomposition_route(problems, name, monkeypatch):
    """nullspace_basis with Newton–Schulz = with eigh, on the motions."""
    import allocation.nullspace as ns

    p = problems[name]
    N, f_mp = ns.nullspace_basis(p.matrix, p.w)
    monkeypatch.setattr(ns, "NEWTON_START", -1.0)  # no sample is near: eigh everywhere
    N_ref, f_ref = ns.nullspace_basis(p.matrix, p.w)
    np.testing.assert_allclose(N, N_ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(f_mp, f_ref)


# --------------------------------------------------------------------------- shortcuts


def test_a_row_the_reference_meets_is_not_made_active(problems):
    """Where x₀ breaks only the ball, the one-row shortcut must not answer.

    At sample 0 of 4ppps: the ball radius ‖λ₀‖ / 1.2, and the bound of the row
    most nearly opposite to x₀ halfway between the ball and the centre, so x₀
    meets it. Its active-row point lies inside the ball and meets every bound
    but is not the optimum (a negative multiplier): the ball's point is.
    """
    from tests.allocation.test_conic import _slsqp_qp

    p, k = problems["4ppps"], 0
    f_ref = get_allocator("dc")(p).f
    lam0 = family(p, bounds_from_options(p, {})).coordinates(f_ref)[k]
    r = float(np.linalg.norm(lam0)) / 1.2
    fam = family(p, bounds_from_options(p, {"internal_force": r}))
    u = lam0 / np.linalg.norm(lam0)
    H, _ = fam.half_planes()
    c = int(np.argmin(H[k] @ u / np.linalg.norm(H[k], axis=1)))
    a = len(p.actuator_names)
    edge = 0.5 * r * float(H[k, c] @ u)  # N, < 0: the bound's drive change from b
    base = bounds_from_options(p, {})
    lo, hi = float(base.lower[c % a]), float(base.upper[c % a])
    lo, hi = (lo, float(fam.b[k, c] + edge)) if c < a else (float(fam.b[k, c - a] - edge), hi)
    options = {"internal_force": r, "drive_bounds": {p.actuator_names[c % a]: [lo, hi]}}
    out = get_allocator("qp")(p, options)
    assert out.status[k] == SampleStatus.OK
    f2 = _slsqp_qp(p, bounds_from_options(p, options), f_ref, k)
    np.testing.assert_allclose(out.f[k], f2, rtol=0, atol=1e-4)


def _two_row_bounds(p, rng, f_ref):
    """Upper bounds on three random drives, each at a random quantile of f_ref's drive."""
    base = bounds_from_options(p, {})
    drive = p.drive(f_ref)
    k = rng.choice(len(p.actuator_names), size=3, replace=False)
    upper = base.upper.copy()
    upper[k] = [np.quantile(drive[:, j], rng.uniform(0.2, 0.8)) for j in k]
    return {"drive_bounds": np.stack([base.lower, upper], axis=1)}


#: Clarabel's answer is within its gap (1e-10 absolute + 1e-10 relative, cone_batch.SETTINGS,
#: on objectives far below 1 in x = λ / r) of the optimum; in f (N², times r²) with a
#: factor 10 of margin.
GAP_X = 2e-9


def _objective(f, f_ref, W):
    """½ (f − f_ref)ᵀ W (f − f_ref) per sample, N²."""
    return 0.5 * np.sum(W * (f - f_ref) ** 2, axis=1)


def _two_row_samples(p, options, f_ref):
    """Which samples the shortcut answers with its two-row step (on the whole family)."""
    fam = family(p, bounds_from_options(p, options))
    W = options["weights"]
    WN = W[:, None] * fam.N
    P = np.swapaxes(fam.N, 1, 2) @ WN
    q = np.einsum("nmd,nm->nd", WN, fam.f_mp - f_ref) / fam.radius[:, None]
    with_step = conic.shortcut(fam, P, q)[1]
    real = conic._two_rows
    try:
        conic._two_rows = lambda *a: (a[2], np.zeros(a[2].shape[0], bool))
        without = conic.shortcut(fam, P, q)[1]
    finally:
        conic._two_rows = real
    return with_step & ~without


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
@pytest.mark.parametrize("weighted", [False, True])
def test_two_row_shortcut_is_the_solvers_optimum(problems, name, weighted, monkeypatch):
    """Where the two-row step answers, its point is optimal: Clarabel's is no better.

    With the step disabled those samples go to Clarabel, whose point is feasible
    and within its gap of the optimum. The step's point must keep every bound,
    have an objective no larger than Clarabel's (to rounding), and so lie within
    the distance that gap allows (strong convexity: ½ ‖f − f*‖²_W ≤ the gap).
    Random weights and bounds; the step both answers and rejects samples.
    (Samples 0, 7 and 20 of the 1z/2x case of test_conic.py, which this step
    answers, are checked against SLSQP there.)
    """
    p = problems[name]
    f_ref = get_allocator("dc")(p).f
    count, rejected = 0, []
    real = conic._two_rows

    def spy(*args):
        x, ok = real(*args)
        rejected.append(int((~ok).sum()))
        return x, ok

    monkeypatch.setattr(conic, "_two_rows", spy)
    for seed in range(6):
        rng = np.random.default_rng(seed)
        options = _two_row_bounds(p, rng, f_ref)
        options["weights"] = rng.uniform(0.3, 3.0, size=p.m) if weighted else np.ones(p.m)
        two = _two_row_samples(p, options, f_ref)
        count += int(two.sum())
        fast = get_allocator("qp")(p, options)
        with monkeypatch.context() as m:
            m.setattr(conic, "_two_rows", lambda *a: (a[2], np.zeros(a[2].shape[0], bool)))
            slow = get_allocator("qp")(p, options)  # those samples by Clarabel
        np.testing.assert_array_equal(fast.status, slow.status)
        assert np.all(fast.status[two] == SampleStatus.OK)
        check_bounds(p, fast, options)
        W = options["weights"]
        mine, theirs = _objective(fast.f, f_ref, W)[two], _objective(slow.f, f_ref, W)[two]
        assert np.all(mine <= theirs + 1e-9 * (1.0 + theirs))
        gap = GAP_X * bounds_from_options(p, options).internal_force ** 2
        assert np.all(theirs - mine <= gap)
        dist = np.sqrt(np.sum(W * (fast.f - slow.f) ** 2, axis=1))[two]
        assert np.all(dist <= np.sqrt(2.0 * gap))
    assert count >= 10 and sum(rejected) > 0  # the step answered samples, and refused some


def _random_family(rng, n, d, a):
    """A synthetic family: random drive rows (N per N of λ), upper bounds 0 … 80 N above
    the centre's drive, a ball of 100 N."""
    from allocation.nullspace import Family

    A = rng.normal(size=(n, a, d))
    b = rng.normal(scale=10.0, size=(n, a))
    return Family(
        N=np.zeros((n, d, d)),
        f_mp=np.zeros((n, d)),
        A=A,
        b=b,
        lower=b - 1e3,
        upper=b + rng.uniform(0.0, 80.0, size=(n, a)),
        radius=np.full(n, 100.0),
        actuator_names=tuple(f"a{k}" for k in range(a)),
    )


@pytest.mark.parametrize("d", [3, 6])
def test_shortcut_answers_are_optima_on_random_problems(d, monkeypatch):
    """Every sample :func:`shortcut` answers (any step) is Clarabel's optimum or better.

    Random rows, bounds and Hessians (not multiples of I, so a row's distance
    and its multiplier's sign are not tied): a shortcut point that keeps every
    bound but is not the optimum (e.g. a negative multiplier accepted) has a
    larger objective than Clarabel's, by far more than Clarabel's gap.
    """
    rng = np.random.default_rng(5)
    n = 3000
    fam = _random_family(rng, n, d, 4)
    L = rng.normal(size=(n, d, d))
    P = L @ np.swapaxes(L, 1, 2) + 0.2 * np.eye(d)
    x_free = rng.normal(scale=0.5, size=(n, d))
    q = -np.einsum("nij,nj->ni", P, x_free)
    two, real = [], conic._two_rows
    monkeypatch.setattr(conic, "_two_rows", lambda *a: two.append(real(*a)[1].sum()) or real(*a))
    x, answered = conic.shortcut(fam, P, q)
    H, h = fam.half_planes()
    z, status = conic.solve(conic.ConeBatch(P, q, H, h / 100.0, np.zeros(d), d))
    solved = np.array([s == "Solved" for s in status])
    both = answered & solved
    assert both.sum() > 0.3 * n and (solved & ~answered).sum() > 0.1 * n  # both kinds
    assert sum(two) > 0.05 * n  # the two-row step among them

    def objective(y):
        Pb, qb = P[both], q[both]
        return 0.5 * np.einsum("ni,nij,nj->n", y, Pb, y) + np.einsum("ni,ni->n", qb, y)

    mine, theirs = objective(x[both]), objective(z[both, :d])
    assert np.all(mine <= theirs + 1e-9 * (1.0 + np.abs(theirs)))
    assert np.all(np.min(fam.take(both).margins(100.0 * x[both]), axis=1) >= -1e-7)


# --------------------------------------------------------------------------- minmax


def test_quiet_drives_never_set_the_largest_scaled_drive():
    """At every point of the ball, a drive _quiet_drives leaves out is below another's τ.

    Synthetic families (random rows, centres and scales, so that the drives'
    ranges over the ball overlap in every way); 4000 random points per sample,
    on the sphere (the extreme ones) and inside.
    """
    rng = np.random.default_rng(3)
    n, d, a = 200, 6, 8
    fam = _random_family(rng, n, d, a)
    fam = replace(fam, b=rng.normal(scale=600.0, size=(n, a)))
    s = rng.uniform(0.5, 2.0, size=a)
    quiet = conic._quiet_drives(fam, s)
    assert 0.1 * n * a < quiet.sum() < 0.9 * n * a  # it leaves some out, not all
    u = rng.normal(size=(4000, d))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[2000:] *= rng.uniform(size=(2000, 1))
    for k in range(n):
        if not quiet[k].any():
            continue
        lam = fam.radius[k] * u
        scaled = np.abs(lam @ fam.A[k].T + fam.b[k]) / s
        assert np.all(scaled[:, quiet[k]].max(axis=1) < scaled[:, ~quiet[k]].max(axis=1))


@pytest.mark.parametrize(
    ("name", "options"),
    [("3ppps", {}), ("4ppps", {}), ("4ppps", {"drive_bounds": {"1z": [-4000.0, 1650.0]}})],
)
def test_minmax_without_the_quiet_rows_is_minmax_with_them(problems, name, options, monkeypatch):
    """Same statuses and values (not points: minmax's are fixed only by its 1e-6 regulariser)."""
    p = problems[name]
    fast = get_allocator("minmax")(p, options)
    monkeypatch.setattr(conic, "_quiet_drives", lambda fam, s: np.zeros(fam.b.shape, bool))
    slow = get_allocator("minmax")(p, options)
    np.testing.assert_array_equal(fast.status, slow.status)
    assert np.all(fast.status == SampleStatus.OK)
    check_bounds(p, fast, options)
    from allocation.bounds import scales
    from allocation.minmax import objective

    s = scales(p, options, bounds_from_options(p, options))
    np.testing.assert_allclose(
        objective(p.drive(fast.f), s), objective(p.drive(slow.f), s), rtol=1e-8, atol=0
    )


@pytest.mark.parametrize("options", [{}, {"internal_force": 1e-3}])
@pytest.mark.parametrize("machine", ["3ppps", "4ppps"])
def test_a_singular_later_sample_fails_alone_naming_it(machine, options):
    """G of rank 3 at sample 10 (every lever arm zero): that sample fails, the others are qp's.

    Before, the rank check of the family (run from the first sample qp's free
    path left) blamed the layout ("the platform is not held") for a pose.
    """
    from allocation.platform_matrix import PlatformMatrix

    p = _problem(ppps3(), PPPS3_HOME) if machine == "3ppps" else _problem(ppps4(), PAPER_HOME)
    lever = np.array(p.matrix.lever, copy=True)
    lever[10] = 0.0
    broken = replace(p, matrix=PlatformMatrix(lever, p.matrix.positioner, p.matrix.axis))
    out = get_allocator("qp")(broken, options)
    assert out.status[10] == SampleStatus.SOLVER_FAILED
    assert np.all(np.isnan(out.f[10]))
    assert "G is singular at 1 of" in out.message and "first at sample 10" in out.message
    keep = np.delete(np.arange(p.n), 10)
    whole = get_allocator("qp")(p, options)
    np.testing.assert_array_equal(out.status[keep], whole.status[keep])
    np.testing.assert_allclose(out.f[keep], whole.f[keep], rtol=0, atol=1e-9)
