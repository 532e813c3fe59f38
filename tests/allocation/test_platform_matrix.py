import numpy as np

from allocation.linear import (
    internal_force_norm,
    nullspace_projection,
    weighted_pinv,
    weighted_pinv_solve,
)
from allocation.platform_matrix import PlatformMatrix, cholesky_solve_soa


def random_matrix(rng, n=200):
    lever = rng.normal(size=(n, 4, 3))
    comp = np.array([0, 1, 2, 3, 4, 5, 8, 11])  # the paper machine's unknown components
    return PlatformMatrix(lever, comp // 3, comp % 3)


def test_dense_columns_are_e_and_r_cross_e():
    pm = random_matrix(np.random.default_rng(21))
    G = pm.dense()
    for c, (p, e) in enumerate(zip(pm.positioner, pm.axis, strict=True)):
        unit = np.eye(3)[e]
        np.testing.assert_array_equal(G[:, :3, c], np.broadcast_to(unit, (pm.n, 3)))
        np.testing.assert_allclose(G[:, 3:, c], np.cross(pm.lever[:, p], unit), atol=1e-15)


def test_sparse_products_equal_dense():
    rng = np.random.default_rng(22)
    pm = random_matrix(rng)
    G = pm.dense()
    f = rng.normal(size=(pm.m, pm.n))
    y = rng.normal(size=(6, pm.n))
    np.testing.assert_allclose(pm.matvec_soa(f), np.einsum("nrm,mn->rn", G, f), atol=1e-13)
    np.testing.assert_allclose(pm.rmatvec_soa(y), np.einsum("nrm,rn->mn", G, y), atol=1e-13)
    k = rng.uniform(0.1, 3.0, size=(pm.m, pm.n))
    np.testing.assert_allclose(pm.gram_soa(k), np.einsum("nrm,mn,nsm->rsn", G, k, G), atol=1e-12)


def test_cholesky_solve_matches_lapack():
    rng = np.random.default_rng(23)
    n = 300
    B = rng.normal(size=(n, 6, 6))
    A = B @ np.swapaxes(B, 1, 2) + 0.1 * np.eye(6)
    b = rng.normal(size=(n, 6))
    x = cholesky_solve_soa(np.ascontiguousarray(A.transpose(1, 2, 0)), np.ascontiguousarray(b.T))
    np.testing.assert_allclose(x.T, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-9, atol=1e-9)


def test_sparse_weighted_pinv_equals_dense_kernel():
    rng = np.random.default_rng(24)
    pm = random_matrix(rng)
    w = rng.normal(size=(pm.n, 6))
    k = rng.uniform(0.1, 3.0, size=(pm.n, pm.m))
    np.testing.assert_allclose(
        weighted_pinv(pm, w, k), weighted_pinv_solve(pm.dense(), w, k), rtol=1e-9, atol=1e-10
    )
    f = rng.normal(size=(pm.n, pm.m))
    np.testing.assert_allclose(
        internal_force_norm(pm, f),
        np.linalg.norm(nullspace_projection(pm.dense(), f), axis=1),
        rtol=1e-9,
    )
