"""Physics checks of dynamics/friction.py (MODEL.md §3)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import NDArray

from dynamics.friction import (
    FrictionModel,
    FrictionParams,
    NormalLoad,
    coulomb_force,
    default_normal_load,
    elastoplastic_force,
    friction_force,
    is_stateful,
    stribeck,
)
from posture_align.errors import ConfigError

# Tolerances, stated once.
# Closed-form results (Coulomb, Stribeck, the pure-spring regime, the steady
# state of backward Euler) are exact up to a few roundings of O(1e-16) on
# forces of O(10..1e3) N: 1e-9 relative leaves ample room.
RTOL_EXACT = 1e-9
# The bristle state may exceed max|z_ss| only by the rounding of one division.
RTOL_BOUND = 1e-12
# Backward Euler is first order: successive differences of a step-halving
# sequence must shrink by a factor close to 2 (1.8..2.2 allows the higher-order
# terms still present at the finest steps used).
RATIO_FIRST_ORDER = (1.8, 2.2)
# Against a tight-tolerance Radau solution, BE with h = 1e-4 s was measured to
# err by 0.066 N (0.66 N at 1e-3 s: first order); 0.2 N is three times that.
ATOL_REFERENCE = 0.2  # N

N_LOAD = 3000.0  # N, a typical normal load: F_c = 15 N, z_ba = 1.05e-5 m
EP = FrictionParams(model=FrictionModel.ELASTOPLASTIC)


def sine_velocity(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """v = 0.02 sin(2 pi t / 4) m/s: velocity reversals at t = 2, 4, 6 s."""
    return 0.02 * np.sin(2.0 * np.pi * t / 4.0)


def bristle_rate(p: FrictionParams, z: float, v: float, N: float) -> float:
    """MODEL.md §3 right-hand side dz/dt, written out independently of the module."""
    if v == 0.0:
        return 0.0
    F_c = p.F_c0 + p.mu_c * N
    F_ss = F_c + (p.F_s - F_c) * math.exp(-(abs(v / p.v_s) ** p.j_s))
    z_ss = math.copysign(F_ss / p.sigma0, v)
    z_ba = p.k_ba * F_c / p.sigma0
    if abs(z) <= z_ba or math.copysign(1.0, z) != math.copysign(1.0, v):
        alpha = 0.0
    elif abs(z) >= abs(z_ss):
        alpha = 1.0
    else:
        arg = math.pi * (abs(z) - (abs(z_ss) + z_ba) / 2) / (abs(z_ss) - z_ba)
        alpha = 0.5 * math.sin(arg) + 0.5
    return v * (1.0 - alpha * z / z_ss)


# --- Coulomb and Stribeck ---------------------------------------------------


def test_coulomb_has_the_sign_of_v_and_vanishes_at_rest() -> None:
    p = FrictionParams(model=FrictionModel.COULOMB, F_c0=2.0)
    v = np.array([-0.1, -1e-9, 0.0, 1e-9, 0.1])
    F = coulomb_force(p, v, np.full(5, N_LOAD))
    assert F.shape == (5,)
    np.testing.assert_array_equal(np.sign(F), np.sign(v))
    assert F[2] == 0.0
    np.testing.assert_allclose(coulomb_force(p, -v, N_LOAD), -F, rtol=RTOL_EXACT)
    # The breakaway level: just above rest the force is F_c0 + mu_c N.
    assert F[3] == pytest.approx(2.0 + 0.005 * N_LOAD + 50.0 * 1e-9, rel=RTOL_EXACT)


def test_coulomb_is_affine_in_the_normal_load_and_the_velocity() -> None:
    p = FrictionParams(model=FrictionModel.COULOMB, F_c0=1.5, mu_c=0.01, sigma2=40.0)
    rng = np.random.default_rng(0)
    v = rng.uniform(0.001, 0.1, 20) * rng.choice([-1.0, 1.0], 20)
    N1, N2 = rng.uniform(0.0, 5000.0, 20), rng.uniform(0.0, 5000.0, 20)
    a = 0.3
    mixed = coulomb_force(p, v, a * N1 + (1 - a) * N2)
    np.testing.assert_allclose(
        mixed, a * coulomb_force(p, v, N1) + (1 - a) * coulomb_force(p, v, N2), rtol=RTOL_EXACT
    )
    # At a fixed direction of motion the velocity enters only through sigma2 v.
    np.testing.assert_allclose(
        coulomb_force(p, 2 * v, N1) - coulomb_force(p, v, N1), 40.0 * v, rtol=RTOL_EXACT
    )


def test_stribeck_curve_limits() -> None:
    F_c = 0.005 * N_LOAD
    v = np.array([0.0, EP.v_s, -EP.v_s, 0.1])
    F_ss = stribeck(EP, v, N_LOAD)
    assert F_ss[0] == pytest.approx(EP.F_s, rel=RTOL_EXACT)
    assert F_ss[1] == pytest.approx(F_c + (EP.F_s - F_c) / math.e, rel=RTOL_EXACT)
    assert F_ss[2] == F_ss[1]
    assert F_ss[3] == pytest.approx(F_c, rel=RTOL_EXACT)


# --- Elastoplastic: physics -------------------------------------------------


@pytest.mark.parametrize("v", [0.02, -0.02, 1e-3, -1e-3, 3e-4, -0.1])
@pytest.mark.parametrize("F_s", [20.0, 5.0])  # 5 N < k_ba F_c: empty transition zone
def test_steady_sliding_tends_to_the_stribeck_force(v: float, F_s: float) -> None:
    p = replace(EP, F_s=F_s)
    t = np.arange(0.0, 3.0 + 1e-9, 1e-2)
    F, z = elastoplastic_force(p, t, np.full_like(t, v), np.full_like(t, N_LOAD))
    F_ss = float(stribeck(p, v, N_LOAD)[()])
    assert z[-1] == pytest.approx(math.copysign(F_ss, v) / p.sigma0, rel=RTOL_EXACT)
    assert F[-1] == pytest.approx(math.copysign(F_ss, v) + p.sigma2 * v, rel=RTOL_EXACT)
    # Monotone approach from z = 0: no overshoot, no oscillation.
    u = np.sign(v) * z
    assert np.all(np.diff(u) >= -RTOL_BOUND * F_ss / p.sigma0)
    assert np.all(u <= F_ss / p.sigma0 * (1 + RTOL_BOUND))


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_presliding_is_a_linear_spring(direction: float) -> None:
    # A displacement that goes out and back by less than z_ba (1.05e-5 m here).
    z_ba = EP.k_ba * EP.mu_c * N_LOAD / EP.sigma0
    h = 1e-3
    t = np.arange(0.0, 2.0 + 1e-9, h)
    x = direction * 0.35 * z_ba * (1.0 - np.cos(2.0 * np.pi * t / 2.0))
    x -= 0.1 * direction * z_ba * np.sin(2.0 * np.pi * t)  # reversals of both signs
    # The velocity is the backward difference of x, which BE integrates exactly
    # while the bristles stay below z_ba (there dz/dt = v).
    v = np.concatenate([[0.0], np.diff(x) / h])
    F, z = elastoplastic_force(EP, t, v, np.full_like(t, N_LOAD))
    assert np.max(np.abs(x)) < z_ba
    scale = EP.sigma0 * z_ba
    np.testing.assert_allclose(z, x, rtol=0, atol=RTOL_EXACT * z_ba)
    expected = EP.sigma0 * x + (EP.sigma1 + EP.sigma2) * v
    np.testing.assert_allclose(F, expected, rtol=0, atol=RTOL_EXACT * scale)


def test_step_halving_converges_at_first_order() -> None:
    T, h0, levels = 8.0, 1e-2, 6
    coarse = np.linspace(0.0, T, int(round(T / h0)) + 1)
    forces = []
    for k in range(levels):
        t = np.linspace(0.0, T, (coarse.size - 1) * 2**k + 1)
        F, _ = elastoplastic_force(EP, t, sine_velocity(t), np.full_like(t, N_LOAD))
        forces.append(F[:: 2**k])
    diffs = [float(np.max(np.abs(b - a))) for a, b in zip(forces, forces[1:], strict=False)]
    assert all(np.isfinite(diffs))
    assert all(d1 < d0 for d0, d1 in zip(diffs, diffs[1:], strict=False))
    ratios = [d0 / d1 for d0, d1 in zip(diffs, diffs[1:], strict=False)]
    # The asymptotic regime starts once h resolves the presliding transient
    # after a reversal (a few 1e-3 s); check the finest ratios.
    for ratio in ratios[-3:]:
        assert RATIO_FIRST_ORDER[0] < ratio < RATIO_FIRST_ORDER[1], ratios


def test_agrees_with_an_independent_stiff_integrator() -> None:
    solve_ivp = pytest.importorskip("scipy.integrate").solve_ivp
    T = 3.0  # one velocity reversal, at t = 2 s
    t_ref = np.linspace(0.0, T, 301)

    def rhs(time: float, z: NDArray[np.float64]) -> list[float]:
        return [bristle_rate(EP, float(z[0]), float(sine_velocity(np.array(time))), N_LOAD)]

    # The horizon runs past T so that the last reported sample is interior.
    sol = solve_ivp(
        rhs, (0.0, T + 0.5), [0.0], method="Radau", t_eval=t_ref, rtol=1e-10, atol=1e-14
    )
    assert sol.status == 0
    v_ref = sine_velocity(t_ref)
    zdot_ref = [bristle_rate(EP, z, v, N_LOAD) for z, v in zip(sol.y[0], v_ref, strict=True)]
    F_ref = EP.sigma0 * sol.y[0] + EP.sigma1 * np.array(zdot_ref) + EP.sigma2 * v_ref

    h = 1e-4
    t = np.linspace(0.0, T, int(round(T / h)) + 1)
    F, _ = elastoplastic_force(EP, t, sine_velocity(t), np.full_like(t, N_LOAD))
    np.testing.assert_allclose(F[:: int(round(1e-2 / h))], F_ref, rtol=0, atol=ATOL_REFERENCE)


@pytest.mark.parametrize("mu_c", [0.005, 0.0])  # mu_c = 0: F_ss underflows to 0 at high |v|
@pytest.mark.parametrize("substeps", [1, 3])
def test_state_stays_bounded_with_huge_steps_and_stiff_bristles(
    mu_c: float, substeps: int
) -> None:
    p = replace(EP, sigma0=1e9, mu_c=mu_c)
    rng = np.random.default_rng(1)
    n = 400
    t = np.arange(n, dtype=float)  # h = 1 s
    v = rng.uniform(-0.1, 0.1, n)
    v[rng.integers(0, n, 40)] = 0.0
    N = rng.uniform(0.0, 5000.0, n)
    N[rng.integers(0, n, 40)] = 0.0
    F, z = elastoplastic_force(p, t, v, N, substeps=substeps)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(z))
    z_ss_max = max(p.F_s, p.mu_c * N.max()) / p.sigma0
    assert np.max(np.abs(z)) <= z_ss_max * (1 + RTOL_BOUND)


def test_each_step_solves_the_backward_euler_equation() -> None:
    rng = np.random.default_rng(2)
    n = 300
    t = np.cumsum(rng.uniform(1e-4, 2e-2, n))  # uneven steps
    v = 0.03 * np.sin(t * 7.0) + rng.normal(0.0, 2e-3, n)
    N = rng.uniform(500.0, 5000.0, n)
    _, z = elastoplastic_force(EP, t, v, N)
    h = np.diff(t)
    for k in range(n - 1):
        rate = bristle_rate(EP, float(z[k + 1]), float(v[k + 1]), float(N[k + 1]))
        residual = z[k + 1] - z[k] - h[k] * rate
        # Relative to the slide h|v| over the step and the state itself.
        scale = h[k] * abs(v[k + 1]) + abs(z[k + 1])
        assert abs(residual) <= 1e-12 * scale, k


def test_state_holds_at_rest_and_initial_state_is_used() -> None:
    p = replace(EP, z0=-3e-6)
    t = np.arange(0.0, 1.0 + 1e-9, 1e-2)
    v = np.where(t < 0.5, 0.01, 0.0)
    F, z = elastoplastic_force(p, t, v, np.full_like(t, N_LOAD))
    assert z[0] == -3e-6
    assert F[0] == pytest.approx(
        p.sigma0 * p.z0 + p.sigma1 * bristle_rate(p, p.z0, 0.01, N_LOAD) + p.sigma2 * 0.01,
        rel=RTOL_EXACT,
    )
    rest = t >= 0.5
    assert np.all(z[rest] == z[rest][0])
    np.testing.assert_allclose(F[rest][1:], p.sigma0 * z[rest][1:], rtol=RTOL_EXACT)


def test_substeps_equal_a_finer_grid_with_interpolated_inputs() -> None:
    t = np.linspace(0.0, 4.0, 41)
    v, N = sine_velocity(t), 2000.0 + 500.0 * np.cos(t)
    m = 4
    F_sub, z_sub = elastoplastic_force(EP, t, v, N, substeps=m)
    t_fine = np.linspace(0.0, 4.0, 40 * m + 1)
    F_fine, z_fine = elastoplastic_force(
        EP, t_fine, np.interp(t_fine, t, v), np.interp(t_fine, t, N)
    )
    np.testing.assert_allclose(z_sub, z_fine[::m], rtol=0, atol=RTOL_EXACT * EP.F_s / EP.sigma0)
    np.testing.assert_allclose(F_sub, F_fine[::m], rtol=0, atol=RTOL_EXACT * EP.F_s * 10)


def test_columns_are_independent_axes() -> None:
    t = np.linspace(0.0, 4.0, 201)
    v = np.stack([sine_velocity(t), -0.5 * sine_velocity(t)], axis=1)
    N = np.array([1000.0, 4000.0])
    F, z = elastoplastic_force(EP, t, v, N)
    assert F.shape == z.shape == (201, 2)
    for j in range(2):
        F_j, z_j = elastoplastic_force(EP, t, v[:, j], np.full_like(t, N[j]))
        np.testing.assert_array_equal(F[:, j], F_j)
        np.testing.assert_array_equal(z[:, j], z_j)


# --- Dispatch ---------------------------------------------------------------


def test_friction_force_dispatches_on_the_model() -> None:
    t = np.linspace(0.0, 2.0, 101)
    v, N = sine_velocity(t), np.full_like(t, N_LOAD)
    none = FrictionParams()
    assert none.model is FrictionModel.NONE
    np.testing.assert_array_equal(friction_force(none, t, v, N), np.zeros(101))
    coulomb = FrictionParams(model=FrictionModel.COULOMB)
    np.testing.assert_array_equal(friction_force(coulomb, t, v, N), coulomb_force(coulomb, v, N))
    np.testing.assert_array_equal(friction_force(EP, t, v, N), elastoplastic_force(EP, t, v, N)[0])
    assert is_stateful(EP)
    assert not is_stateful(none) and not is_stateful(coulomb)


# --- Validation -------------------------------------------------------------


def test_defaults_and_string_enums() -> None:
    # Configuration files give plain strings: they are converted to the enums.
    p = FrictionParams(model="elastoplastic", normal="euclidean")  # type: ignore[arg-type]
    assert p.model is FrictionModel.ELASTOPLASTIC
    assert p.normal is NormalLoad.EUCLIDEAN
    assert FrictionParams().normal is NormalLoad.SUM_ABS
    assert (p.mu_c, p.F_s, p.sigma0, p.sigma1, p.sigma2) == (0.005, 20.0, 1e6, 1e3, 50.0)
    assert (p.v_s, p.j_s, p.k_ba, p.F_c0, p.z0) == (1e-3, 2.0, 0.7, 0.0, 0.0)


def test_normal_load_by_role_and_the_presets_agree() -> None:
    """A rod (the top axis, any direction) is Euclidean, a carriage below it the sum.

    The presets assign by direction (z Euclidean); on every preset the top
    axis is the only z axis, so the two rules give the same machine there.
    """
    from dynamics.presets import PRESETS

    assert default_normal_load(rod=True) is NormalLoad.EUCLIDEAN
    assert default_normal_load(rod=False) is NormalLoad.SUM_ABS
    for build in PRESETS.values():
        for pos in build().positioners:
            for k, axis in enumerate(pos.axes):
                assert axis.friction.normal is default_normal_load(rod=k == len(pos.axes) - 1)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("mu_c", -0.1),
        ("F_c0", -1.0),
        ("F_s", -2.0),
        ("sigma0", 0.0),
        ("sigma1", -1.0),
        ("sigma2", math.inf),
        ("v_s", 0.0),
        ("j_s", -1.0),
        ("k_ba", 0.0),
        ("k_ba", 1.0),
        ("mu_c", math.nan),
        ("z0", math.inf),
        ("sigma0", "stiff"),
        ("model", "lugre"),
        ("normal", "max"),
    ],
)
def test_invalid_values_are_rejected_naming_the_field(name: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"friction\.{name} = ") as info:
        FrictionParams(**{name: value})  # type: ignore[arg-type]
    assert repr(value) in str(info.value)


def test_elastoplastic_needs_a_static_force_and_lists_known_models() -> None:
    with pytest.raises(ConfigError, match=r"friction\.F_s = 0\.0.*elastoplastic"):
        FrictionParams(model=FrictionModel.ELASTOPLASTIC, F_s=0.0)
    FrictionParams(model=FrictionModel.COULOMB, F_s=0.0)  # unused there: allowed
    with pytest.raises(ConfigError, match="'none', 'coulomb', 'elastoplastic'"):
        FrictionParams(model="viscous")  # type: ignore[arg-type]


def test_validate_names_the_configuration_path() -> None:
    p = FrictionParams()
    object.__setattr__(p, "v_s", -1.0)
    with pytest.raises(
        ConfigError, match=r"axes\.3x\.friction\.v_s = -1\.0: expected a value > 0"
    ):
        p.validate("axes.3x.friction")


@pytest.mark.parametrize(
    ("t", "v", "N", "substeps", "match"),
    [
        ([0.0, 1.0, 1.0], [0.0, 0.1, 0.1], 0.0, 1, "strictly increasing"),
        ([0.0, 1.0, 2.0], [0.0, 0.1], 0.0, 1, "v has shape"),
        ([0.0, 1.0, 2.0], [0.0, 0.1, 0.2], [1.0, 2.0], 1, "N has shape"),
        ([0.0, 1.0, 2.0], [0.0, 0.1, 0.2], -1.0, 1, "N has negative"),
        ([0.0, 1.0, 2.0], [0.0, math.nan, 0.2], 0.0, 1, "v has non-finite"),
        ([0.0, 1.0, 2.0], [0.0, 0.1, 0.2], 0.0, 0, "substeps = 0"),
    ],
)
def test_bad_inputs_are_rejected(
    t: list[float], v: list[float], N: object, substeps: int, match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        elastoplastic_force(EP, t, v, N, substeps=substeps)  # type: ignore[arg-type]
