"""The faster kernels of the inverse dynamics against the plain formulas they replace.

The weighted pseudo-inverse skips the Gram matrix's structural zeros
(:meth:`PlatformMatrix.gram_lower_soa`, :func:`sparse_cholesky_solve_soa`);
the Newton–Euler set-up takes whole columns with ``np.take``, builds the
known forces' share of w from their own columns, and writes cross products
in place. Each is checked against the reference it replaces: bit for bit
where the arithmetic is the same, to round-off against a dense solve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from allocation.linear import weighted_pinv_solve
from allocation.platform_matrix import PlatformMatrix, cholesky_solve_soa
from dynamics.friction import NormalLoad
from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import AXIS_INDEX, without_friction
from dynamics.newton_euler import _Model, inverse_dynamics, normal_loads
from dynamics.pose import cross
from dynamics.presets import wang2023
from tests.conftest import smooth_motion

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"

#: Component layouts (positioner, axis): the paper's 8 unknowns, every component
#: of three and of four positioners, and an irregular one (7 columns, rank 6).
LAYOUTS = {
    "paper": [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 2), (3, 2)],
    "3ppps": [(p, e) for p in range(3) for e in range(3)],
    "4ppps": [(p, e) for p in range(4) for e in range(3)],
    "irregular": [(0, 2), (1, 2), (2, 2), (0, 0), (1, 1), (2, 0), (2, 1)],
}
N = 400
#: Agreement with a dense LAPACK solve: both exact to rounding on well-conditioned G.
DENSE_RTOL = 1e-10


def random_matrix(layout: str, seed: int = 0) -> PlatformMatrix:
    rng = np.random.default_rng(seed)
    comp = np.array([3 * p + e for p, e in LAYOUTS[layout]])
    npos = int(comp.max()) // 3 + 1
    return PlatformMatrix(rng.uniform(-0.6, 0.6, (N, npos, 3)), comp // 3, comp % 3)


def weights(m: int, shape: str, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 5.0, (m, N)) if shape == "per sample" else np.ones((m, 1))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shape", ["per sample", "unit"])
def test_sparse_gram_solve_is_the_dense_cholesky_bit_for_bit(layout, shape):
    G = random_matrix(layout)
    k = weights(G.m, shape)
    w = np.random.default_rng(2).normal(size=(6, N)) * 1e3
    reference = k * G.rmatvec_soa(cholesky_solve_soa(G.gram_soa(k), w))
    np.testing.assert_array_equal(G.weighted_pinv_soa(w, k), reference)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_sparse_gram_solve_agrees_with_a_dense_solve(layout):
    G = random_matrix(layout, seed=3)
    k = weights(G.m, "per sample", seed=4)
    w = np.random.default_rng(5).normal(size=(6, N)) * 1e3
    f = G.weighted_pinv_soa(w, k)
    dense = weighted_pinv_solve(G.dense(), w.T, k.T)
    np.testing.assert_allclose(f.T, dense, rtol=DENSE_RTOL, atol=DENSE_RTOL * np.abs(dense).max())
    # and it is a solution: G f = w
    np.testing.assert_allclose(G.matvec_soa(f), w, atol=DENSE_RTOL * np.abs(w).max())


@pytest.mark.parametrize("shape", ["per sample", "unit"])
def test_a_kept_gram_factor_gives_the_fresh_answer_and_never_a_stale_one(shape):
    G = random_matrix("paper", seed=6)
    k = weights(G.m, shape, seed=7)
    rng = np.random.default_rng(8)
    first, second = rng.normal(size=(2, 6, N)) * 1e3

    def fresh(w, k):
        return random_matrix("paper", seed=6).weighted_pinv_soa(w, k)

    G.weighted_pinv_soa(first, k)
    assert not G._held  # outside keeping_factor nothing is kept
    with G.keeping_factor():
        G.weighted_pinv_soa(first, k)  # keeps the factor of G K Gᵀ
        kept = G._held["factor"][1]
        again = G.weighted_pinv_soa(second, k.copy())  # equal K, another array
        assert G._held["factor"][1] is kept  # substituted only
        np.testing.assert_array_equal(again, fresh(second, k))
        # another K (one weight changed in place in the caller's array) is factored anew
        k[0] *= 2.0
        np.testing.assert_array_equal(G.weighted_pinv_soa(second, k), fresh(second, k))
        assert G._held["factor"][1] is not kept
    assert not G._held  # dropped with the block
    np.testing.assert_array_equal(G.weighted_pinv_soa(second, k), fresh(second, k))


def test_kept_factor_blocks_nest_and_copies_stay_outside():
    import copy
    import pickle

    G = random_matrix("paper", seed=9)
    k = weights(G.m, "per sample", seed=10)
    w = np.random.default_rng(11).normal(size=(6, N))
    with G.keeping_factor():
        G.weighted_pinv_soa(w, k)
        kept = G._held["factor"][1]
        with G.keeping_factor():  # an inner block keeps the outer one's factor
            G.weighted_pinv_soa(w, k)
            assert G._held["factor"][1] is kept
        G.weighted_pinv_soa(w, k)
        assert G._held["factor"][1] is kept  # still keeping after the inner block
        for twin in (copy.copy(G), pickle.loads(pickle.dumps(G))):
            assert not twin.__dict__.get("_keeping") and "_held" not in twin.__dict__
            np.testing.assert_array_equal(twin.weighted_pinv_soa(w, k), G.weighted_pinv_soa(w, k))
            assert not twin._held  # a copy is outside the block: keeps nothing
    assert not G._held


def test_sparse_lower_gram_holds_exactly_the_lower_triangle():
    G = random_matrix("paper")
    k = weights(G.m, "per sample")
    full = G.gram_soa(k)
    lower = G.gram_lower_soa(k)
    for i in range(6):
        for j in range(i + 1):
            if lower[i][j] is None:  # a structural zero
                assert np.all(full[i, j] == 0.0), (i, j)
            else:
                np.testing.assert_array_equal(lower[i][j], full[i, j])
    # the force block is diagonal, and no column has a moment about its own axis
    assert lower[1][0] is None and lower[2][0] is None and lower[2][1] is None
    assert lower[3][0] is None and lower[4][1] is None and lower[5][2] is None


def test_a_singular_gram_gives_nan_forces_at_its_samples_only():
    comp = np.array([3 * p + e for p, e in [(0, 0), (1, 0), (2, 0), (0, 2), (1, 2), (2, 2)]])
    lever = np.random.default_rng(0).uniform(-1, 1, (5, 3, 3))
    G = PlatformMatrix(lever, comp // 3, comp % 3)
    f = G.weighted_pinv_soa(np.ones((6, 5)), np.ones((G.m, 1)))  # no column along y
    assert np.isnan(f).all()
    # a layout of full rank, singular at one sample only: joints 0 and 1 coincide there
    full = random_matrix("paper")
    lever = full.lever.copy()
    lever[7, 1] = lever[7, 0]
    lever[7, 2] = lever[7, 3] = lever[7, 0]
    G = PlatformMatrix(lever, full.positioner, full.axis)
    f = G.weighted_pinv_soa(np.ones((6, N)), np.ones((G.m, 1)))
    assert np.isnan(f[:, 7]).all()
    assert np.isfinite(np.delete(f, 7, axis=1)).all()


def example(name):
    """The machine (friction off) and trajectory of an example case."""
    from studies.entry import load_case

    case = load_case(str(EXAMPLES / f"{name}.toml"))
    return without_friction(case.mechanism), case.trajectory


@pytest.mark.parametrize("name", ["paper", "3ppps", "4dof"])
def test_newton_euler_pieces_match_their_plain_formulas(name):
    if name == "paper":
        mech, traj = without_friction(wang2023()), smooth_motion(np.linspace(0.0, 5.0, 301))
    else:
        mech, traj = example(name)
    ps = platform_state(mech, traj)
    js = joint_state(mech, ps)
    p, e = mech.joint_positioner, mech.joint_direction
    np.testing.assert_array_equal(js.d, (ps.S - mech.origins[None])[:, p, e])
    np.testing.assert_array_equal(js.v, ps.v_S[:, p, e])
    np.testing.assert_array_equal(js.a, ps.a_S[:, p, e])
    model = _Model(mech, traj)
    friction = np.random.default_rng(0).normal(size=(traj.n, len(mech.joints)))
    prob = model.problem(friction, traj.t)
    # the known components: −friction − load at the passive joints, zero elsewhere
    pj = model.passive_joints
    known = np.zeros((traj.n, 3 * len(mech.positioners)))
    known[:, model.passive] = -friction[:, pj] - model.load[:, pj, e[pj]]
    np.testing.assert_array_equal(prob.known_value, known)
    # w = w_full − G_full f_known, with the dense G of every component
    w = model.w_full - np.einsum("nrm,nm->nr", model.matrix_full.dense(), known)
    np.testing.assert_allclose(prob.w, w, rtol=1e-12, atol=1e-9)
    aj = model.active_joints
    np.testing.assert_array_equal(prob.drive_offset, model.load[:, aj, e[aj]] + friction[:, aj])
    np.testing.assert_array_equal(prob.compliance, model.compliance_full[:, model.unknown])


def test_transmitted_forces_normal_loads_and_drives_match_their_plain_formulas(machine):
    traj = smooth_motion(np.linspace(0.0, 5.0, 301), seed=2)
    r = inverse_dynamics(machine, traj, "dc")
    p, e = machine.joint_positioner, machine.joint_direction
    F = np.zeros((traj.n, 3 * len(machine.positioners)))
    F[:, r.problem.unknown] = r.f
    F[:, r.problem.passive] = r.problem.known_value[:, r.problem.passive]
    F = F.reshape(traj.n, -1, 3)
    np.testing.assert_array_equal(r.joint_force, F)
    T = F[:, p, :] + _Model(machine, traj).load
    np.testing.assert_array_equal(r.transmitted_force, T)
    aj = np.flatnonzero(machine.active_mask)
    np.testing.assert_array_equal(r.drive, T[:, aj, e[aj]] + r.friction[:, aj])
    N = np.empty((traj.n, len(machine.joints)))
    for j, (pos, k) in enumerate(machine.joints):
        axis = machine.positioners[pos].axes[k]
        across = T[:, j, [c for c in range(3) if c != AXIS_INDEX[axis.direction]]]
        euclidean = axis.friction.normal is NormalLoad.EUCLIDEAN
        N[:, j] = np.linalg.norm(across, axis=1) if euclidean else np.abs(across).sum(axis=1)
    kinds = {machine.positioners[pos].axes[k].friction.normal for pos, k in machine.joints}
    assert kinds == set(NormalLoad)  # the preset has both kinds
    np.testing.assert_allclose(normal_loads(machine, T), N, rtol=1e-14)


def test_cross_is_numpys_cross_broadcast():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 1, 3)), rng.normal(size=(50, 4, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(cross(b[0], a[0]), np.cross(b[0], a[0]), rtol=1e-14, atol=1e-15)
