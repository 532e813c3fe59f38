"""Tests for dynamics.fixed_point: the secant step on an oscillating friction fixed point."""

from __future__ import annotations

import numpy as np

from dynamics.fixed_point import relaxed


def _iterate(phi, x, relax: bool, tol: float = 1e-9, most: int = 2000) -> tuple[np.ndarray, int]:
    """Iterate x → φ(x) (x of shape (n, k), the views the inverse dynamics uses) to ``tol``."""
    last = None
    for k in range(1, most + 1):
        new = phi(x)
        step = new.T - x.T
        delta = np.max(np.abs(step), axis=0)
        if np.all(delta <= tol):
            return new, k
        x, last = relaxed(x, new, step, last, delta > tol) if relax else (new, step)
    return x, most


def test_an_oscillating_mode_is_removed_and_the_fixed_point_kept():
    # sample 0: a mode of eigenvalue -0.99 (a drive held at its bound trading load with
    # another, as qp at 1900 N did); sample 1: a plain contraction of 1e-3
    A = np.array([[[-0.99, 0.0], [0.0, 1e-3]], [[1e-3, 0.0], [0.0, 1e-3]]])
    b = np.array([[10.0, -4.0], [3.0, 2.0]])

    def phi(x):
        rows = np.einsum("nij,nj->in", A, x) + b.T  # (k, n): the samples last
        return rows.T

    exact = np.linalg.solve(np.eye(2)[None] - A, b[..., None])[..., 0]
    x0 = np.zeros((2, 2)).T.copy().T  # (n, k) view of rows, as the inverse dynamics holds it
    plain, k_plain = _iterate(phi, x0, relax=False)
    fast, k_fast = _iterate(phi, x0, relax=True)
    assert k_plain > 1000  # 0.99 per iteration: some 2500 to reach 1e-9 N
    assert k_fast < 10
    np.testing.assert_allclose(fast, exact, rtol=0, atol=1e-8)
    np.testing.assert_allclose(plain, exact, rtol=0, atol=1e-6)


def test_a_contraction_is_iterated_as_before_bit_for_bit():
    # no step reverses the last by more than half: every iterate is φ of the last
    def phi(x):
        return 0.3 * x + 1.0

    x, last = np.zeros((5, 3)), None
    for _ in range(6):
        new = phi(x)
        step = new.T - x.T
        nxt, last = relaxed(x, new, step, last, np.ones(5, bool))
        assert nxt is new
        x = nxt
