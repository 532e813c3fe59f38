"""The quintic Hermite interpolant shared by the simulation and the optimal control."""

from __future__ import annotations

import numpy as np

from dynamics.hermite import QUINTIC_HERMITE, horner, quintic_hermite


def test_quintic_hermite_is_exact_for_a_quintic():
    c = np.array([0.3, -1.0, 2.0, 0.5, -0.7, 0.25])
    f = np.polynomial.Polynomial(c)
    df, d2f = f.deriv(), f.deriv(2)
    h, t0 = 0.37, 1.1
    s = np.linspace(0, 1, 11)
    y, v = quintic_hermite(
        h,
        s,
        np.array([f(t0)]),
        np.array([df(t0)]),
        np.array([d2f(t0)]),
        np.array([f(t0 + h)]),
        np.array([df(t0 + h)]),
        np.array([d2f(t0 + h)]),
    )
    np.testing.assert_allclose(y[:, 0], f(t0 + h * s), rtol=0, atol=1e-13)
    np.testing.assert_allclose(v[:, 0], df(t0 + h * s), rtol=0, atol=1e-12)


def test_basis_matches_its_end_conditions():
    # Each row of the basis is the quintic with one unit end datum and the rest zero:
    # check value, first and second u-derivative at u = 0 and u = 1 independently.
    for row, c in enumerate(QUINTIC_HERMITE):
        p = np.polynomial.Polynomial(c)
        ends = [p(0.0), p.deriv()(0.0), p.deriv(2)(0.0), p(1.0), p.deriv()(1.0), p.deriv(2)(1.0)]
        np.testing.assert_allclose(ends, np.eye(6)[row], atol=1e-14)


def test_horner_equals_the_power_sum():
    rng = np.random.default_rng(0)
    c = rng.normal(size=6)
    u = np.linspace(0, 1, 9)
    np.testing.assert_allclose(horner(list(c), u), np.polynomial.Polynomial(c)(u), atol=1e-14)
