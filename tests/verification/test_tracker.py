"""Tracker points and the free best fit: exact recovery, covariance, outliers, refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from scipy.optimize import least_squares

from posture_align.errors import ConfigError
from verification.outliers import fit_with_outliers, norm_threshold
from verification.tracker import (
    COLLINEAR_TOLERANCE,
    euler_from_matrix,
    fit_pose,
    match,
    matrix_from_euler,
    point_jacobian,
    point_residuals,
    read_points,
)

#: Noise-free recovery: SVD round-off on metre-scale points, well above eps = 2e-16.
EXACT = 1e-12
#: A laser tracker's point uncertainty (assumed), m.
SIGMA = 5e-5


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _random_pose(rng: np.random.Generator, beta_max: float = 1.4) -> np.ndarray:
    """x, y, z within ±2 m, α, γ ∈ (−π, π), |β| ≤ beta_max (away from gimbal lock)."""
    return np.concatenate(
        [
            rng.uniform(-2, 2, 3),
            [rng.uniform(-np.pi, np.pi), rng.uniform(-beta_max, beta_max),
             rng.uniform(-np.pi, np.pi)],
        ]
    )


def _panel(rng: np.random.Generator, k: int) -> np.ndarray:
    """K reference points on a 3.4 × 1.9 × 0.2 m panel (platform frame), m."""
    return rng.uniform(-0.5, 0.5, (k, 3)) * np.array([3.4, 1.9, 0.2])


def _measure(q6: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    return q6[:3] + nominal @ matrix_from_euler(q6[3:]).T


def _axis(c: float, s: float, i: int) -> np.ndarray:
    """The elementary rotation about axis i, written out independently of the module."""
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.eye(3)
    R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
    return R


# --------------------------------------------------------------------------- rotations


def test_matrix_is_rz_ry_rx_and_euler_round_trips() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = _random_pose(rng, beta_max=np.pi / 2 - 1e-3)[3:]
        R = matrix_from_euler(q)
        a, b, g = q
        expected = (
            _axis(np.cos(g), np.sin(g), 2) @ _axis(np.cos(b), np.sin(b), 1)
            @ _axis(np.cos(a), np.sin(a), 0)
        )
        np.testing.assert_allclose(R, expected, atol=1e-15)
        np.testing.assert_allclose(euler_from_matrix(R), q, atol=1e-12)


def test_euler_maps_any_angles_into_the_ranges_and_handles_gimbal_lock() -> None:
    rng = np.random.default_rng(2)
    angles = rng.uniform(-10, 10, (500, 3))
    out = euler_from_matrix(matrix_from_euler(angles))
    assert np.all((out[:, [0, 2]] > -np.pi) & (out[:, [0, 2]] <= np.pi))
    assert np.all(np.abs(out[:, 1]) <= np.pi / 2)
    np.testing.assert_allclose(matrix_from_euler(out), matrix_from_euler(angles), atol=1e-12)
    # Gimbal lock: only α ∓ γ is defined; γ = 0 is chosen and R is reproduced.
    for beta in (np.pi / 2, -np.pi / 2):
        R = matrix_from_euler([0.7, beta, -0.4])
        a, b, g = euler_from_matrix(R)
        assert g == 0.0 and b == pytest.approx(beta, abs=1e-15)
        np.testing.assert_allclose(matrix_from_euler([a, b, g]), R, atol=1e-15)
    # The half-open range: −π is reported as π.
    assert euler_from_matrix(matrix_from_euler([np.pi, 0.0, np.pi]))[[0, 2]] == pytest.approx(
        [np.pi, np.pi]
    )


# --------------------------------------------------------------------------- the fit


def test_noise_free_points_give_the_pose_exactly_for_large_angles() -> None:
    rng = np.random.default_rng(3)
    worst_p = worst_a = 0.0
    for _ in range(200):
        q = _random_pose(rng)
        nominal = _panel(rng, int(rng.integers(3, 11)))
        sigma = rng.uniform(0.5, 2.0, nominal.shape[0]) * SIGMA
        fit = fit_pose(nominal, _measure(q, nominal), sigma)
        worst_p = max(worst_p, float(np.abs(fit.P - q[:3]).max()))
        worst_a = max(worst_a, float(np.abs(_wrap(fit.q6[3:] - q[3:])).max()))
        np.testing.assert_allclose(fit.R, matrix_from_euler(q[3:]), atol=EXACT)
        assert fit.rms < EXACT and fit.residual_norm.max() < EXACT
        assert np.linalg.det(fit.R) == pytest.approx(1.0, abs=1e-12)
    assert worst_p < EXACT and worst_a < EXACT


def test_a_mirrored_point_set_never_gives_a_reflection() -> None:
    rng = np.random.default_rng(4)
    nominal = _panel(rng, 6)
    q = _random_pose(rng)
    mirrored = _measure(q, nominal * np.array([1.0, 1.0, -1.0]))
    fit = fit_pose(nominal, mirrored, sigma_default=SIGMA)
    np.testing.assert_allclose(fit.R.T @ fit.R, np.eye(3), atol=1e-14)
    assert np.linalg.det(fit.R) == pytest.approx(1.0, abs=1e-12)
    # It is the best proper rotation: an independent solver started from it finds nothing lower.
    ref = least_squares(point_residuals, fit.q6, args=(nominal, mirrored, SIGMA), method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert fit.chi2 <= 2 * ref.cost * (1 + 1e-9)


def test_the_pose_is_recovered_within_its_covariance_chi2_with_six_dof() -> None:
    """(q̂ − q)ᵀ C⁻¹ (q̂ − q) ~ χ²₆ when the σ_k are the true noise (absolute).

    N = 400 draws of 6-10 points with heteroscedastic σ_k. χ²₆ has mean 6 and
    variance 12: the sample mean has std sqrt(12/400) = 0.17, so ±0.7 is 4 std.
    The fraction above the 95 % quantile is binomial(400, 0.05): std 0.011,
    tolerance ±0.044 (4 std). The linearisation is exact to ~σ/L = 1e-4.
    """
    rng = np.random.default_rng(5)
    n = 400
    d2 = np.empty(n)
    scale = np.empty(n)
    for i in range(n):
        q = _random_pose(rng)
        nominal = _panel(rng, int(rng.integers(6, 11)))
        sigma = rng.uniform(0.5, 2.0, nominal.shape[0]) * SIGMA
        noise = rng.standard_normal(nominal.shape) * sigma[:, None]
        fit = fit_pose(nominal, _measure(q, nominal) + noise, sigma)
        dq = np.concatenate([fit.q6[:3] - q[:3], _wrap(fit.q6[3:] - q[3:])])
        d2[i] = dq @ np.linalg.solve(fit.covariance, dq)
        scale[i] = fit_pose(nominal, _measure(q, nominal) + noise, sigma, reweight=True).scale
    assert d2.mean() == pytest.approx(6.0, abs=0.7)
    tail = np.mean(d2 > stats.chi2.ppf(0.95, 6))
    assert tail == pytest.approx(0.05, abs=0.044)
    assert stats.kstest(d2, stats.chi2(6).cdf).pvalue > 1e-3
    # The reweighted σ̂² = χ²_min / (3K − 6) has mean 1 (std of the mean < 0.05 here).
    assert scale.mean() == pytest.approx(1.0, abs=0.1)


def test_reweighting_scales_the_covariance_by_the_residual_variance() -> None:
    rng = np.random.default_rng(6)
    nominal = _panel(rng, 8)
    measured = _measure(_random_pose(rng), nominal) + rng.standard_normal((8, 3)) * SIGMA
    absolute = fit_pose(nominal, measured, sigma_default=SIGMA)
    relative = fit_pose(nominal, measured, sigma_default=1.0, reweight=True)
    np.testing.assert_allclose(relative.q6, absolute.q6, atol=1e-13)
    assert relative.scale == pytest.approx(absolute.chi2 / 18 * SIGMA**2, rel=1e-9)
    np.testing.assert_allclose(relative.covariance, absolute.covariance * absolute.chi2 / 18,
                               rtol=1e-7)


def test_the_weighted_fit_is_the_least_squares_minimum_of_an_independent_solver() -> None:
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = _random_pose(rng)
        nominal = _panel(rng, 7)
        sigma = rng.uniform(0.2, 3.0, 7) * SIGMA
        measured = _measure(q, nominal) + rng.standard_normal((7, 3)) * sigma[:, None] * 20
        fit = fit_pose(nominal, measured, sigma)
        start = fit.q6 + rng.uniform(-1, 1, 6) * np.array([0.01, 0.01, 0.01, 0.05, 0.05, 0.05])
        ref = least_squares(point_residuals, start, args=(nominal, measured, sigma),
                            method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(ref.x, fit.q6, atol=1e-9)
        assert 2 * ref.cost == pytest.approx(fit.chi2, rel=1e-9)


def test_point_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(8)
    h = 1e-6  # central differences: truncation ~h² = 1e-12, round-off ~eps/h = 2e-10
    for _ in range(20):
        q = _random_pose(rng)
        nominal = _panel(rng, 5)
        measured = _measure(_random_pose(rng), nominal)
        sigma = rng.uniform(0.5, 2.0, 5)
        J = point_jacobian(q, nominal, sigma)
        fd = np.empty_like(J)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            fd[:, j] = (point_residuals(q + dq, nominal, measured, sigma)
                        - point_residuals(q - dq, nominal, measured, sigma)) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=1e-8)
        np.testing.assert_allclose(point_jacobian(q, nominal) / np.repeat(sigma, 3)[:, None], J,
                                   rtol=1e-15)


# --------------------------------------------------------------------------- outliers


def test_two_points_displaced_by_20_sigma_are_found_and_dropped() -> None:
    rng = np.random.default_rng(9)
    for _ in range(5):
        q = _random_pose(rng)
        nominal = _panel(rng, 8)
        names = [f"P{i}" for i in range(8)]
        measured = _measure(q, nominal) + rng.standard_normal((8, 3)) * SIGMA
        bad = rng.choice(8, 2, replace=False)
        direction = rng.standard_normal((2, 3))
        measured[bad] += 20 * SIGMA * direction / np.linalg.norm(direction, axis=1)[:, None]
        fit = fit_with_outliers(nominal, measured, sigma_default=SIGMA, names=names,
                                outlier_sigma=4.0)
        assert {d.index for d in fit.dropped} == set(bad.tolist())
        assert [d.name for d in fit.dropped] == [names[d.index] for d in fit.dropped]
        keep = np.setdiff1d(np.arange(8), bad)
        np.testing.assert_array_equal(fit.kept, keep)
        clean = fit_pose(nominal[keep], measured[keep], sigma_default=SIGMA)
        # each dropped point's residual and ratio are of the fit of the points kept, the
        # worst first
        for d in fit.dropped:
            e = clean.P + clean.R @ nominal[d.index] - measured[d.index]
            assert d.residual == pytest.approx(np.linalg.norm(e), rel=1e-9)
        assert [d.ratio for d in fit.dropped] == sorted((d.ratio for d in fit.dropped),
                                                        reverse=True)
        assert all(d.ratio > 4.0 and d.residual == pytest.approx(d.ratio * SIGMA)
                   for d in fit.dropped)
        np.testing.assert_allclose(fit.q6, clean.q6, atol=1e-14)
        assert np.all(fit.normalised <= 4.0)


def test_outlier_sigma_3_drops_a_clean_point_as_rarely_as_a_coordinate_beyond_3_sigma() -> None:
    """False alarms at the default outlier_sigma = 3.

    A point's ‖e_k‖ / σ_k is at most a χ₃ variable (the fit only shrinks
    residuals), and the threshold is where χ₃ has the tail of one coordinate
    beyond 3 σ, 0.27 %: a draw of 10 points raises a false alarm with
    probability ≤ 2.7 %, so over 300 draws the count is ≤ 17 (mean ≤ 8.1,
    Poisson tail < 3e-3). ‖e_k‖ / σ_k > 3 itself has a 2.9 % tail: some 75
    alarms in 300 draws.
    """
    rng = np.random.default_rng(10)
    alarms = 0
    for i in range(300):
        nominal = _panel(rng, 10)
        measured = _measure(_random_pose(rng), nominal) + rng.standard_normal((10, 3)) * SIGMA
        fit = fit_with_outliers(nominal, measured, sigma_default=SIGMA, outlier_sigma=3.0)
        if i == 0:
            assert fit.dropped == () and fit.kept.size == 10
        alarms += len(fit.dropped) > 0
    assert alarms <= 17


def test_the_norm_threshold_has_the_tail_of_one_coordinate_beyond_k_sigma() -> None:
    """Against χ²₃ (scipy.stats, another path than the incomplete gamma) and a Monte Carlo draw."""
    for k in (1.0, 2.0, 3.0, 4.0):
        tail = 2.0 * stats.norm.sf(k)  # one coordinate beyond k sigma
        assert stats.chi2.sf(norm_threshold(k) ** 2, 3) == pytest.approx(tail, rel=1e-9)
    rng = np.random.default_rng(4)
    e = rng.standard_normal((1_000_000, 3))
    rate = float(np.mean(np.linalg.norm(e, axis=1) > norm_threshold(3.0)))
    assert abs(rate - 2.0 * stats.norm.sf(3.0)) < 4 * np.sqrt(0.0027 / 1e6)  # 4 binomial sd


def _two_gross_errors_at_opposite_corners():
    """Six points on a 2.8 m x 1.8 m panel, two of them 1.5 mm and 2 mm off in z at
    opposite corners, noise 0.03 mm: the least squares of all six spreads the two errors so
    that the greedy rule drops three good points and keeps the bad ones (an acceptance
    test's measurement)."""
    nominal = np.array([[-1.4, -0.9, 0.05], [0.0, -0.95, 0.06], [1.4, -0.9, 0.05],
                        [1.4, 0.9, 0.08], [0.0, 0.95, 0.09], [-1.4, 0.9, 0.08]])
    q = np.array([0.0036, -0.0021, 1.19, 0.0012, -0.0009, 0.0025])
    return nominal, q


def test_two_gross_errors_that_mislead_the_greedy_rule_are_found_by_consensus() -> None:
    nominal, q = _two_gross_errors_at_opposite_corners()
    rng = np.random.default_rng(21)
    sigma = 3e-5
    for _ in range(50):
        measured = _measure(q, nominal) + rng.standard_normal((6, 3)) * sigma
        measured[0, 2] -= 1.5e-3
        measured[3, 2] += 2.0e-3
        fit = fit_with_outliers(nominal, measured, sigma_default=sigma)
        assert sorted(d.index for d in fit.dropped) == [0, 3]
        assert np.abs(fit.q6 - q).max() < 2e-4  # the pose of the four good points, not 2 mm off
        assert np.all(fit.normalised <= norm_threshold(3.0))
    # the greedy rule alone (drop the worst, fit again) drops good points here
    measured = _measure(q, nominal)
    measured[0, 2] -= 1.5e-3
    measured[3, 2] += 2.0e-3
    kept = list(range(6))
    while len(kept) > 3:
        f = fit_pose(nominal[kept], measured[kept], sigma_default=sigma)
        if f.normalised.max() <= norm_threshold(3.0):
            break
        kept.pop(int(np.argmax(f.normalised)))
    assert 0 in kept or 3 in kept


def test_two_gross_errors_among_six_points_are_the_points_dropped() -> None:
    """Two errors of 1-3 mm in random directions, noise 0.03 mm, on random 6-point panels:
    the two dropped, exactly, in 99.8 % of 1000 draws (0.4 failures expected in 200; the
    greedy rule alone fails in 8.5 %, 17 expected)."""
    rng = np.random.default_rng(7)
    sigma, failures = 3e-5, 0
    for _ in range(200):
        nominal = rng.uniform(-0.5, 0.5, (6, 3)) * np.array([3.0, 1.5, 0.2])
        q = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.1, 0.1, 3)]
        measured = _measure(q, nominal) + rng.standard_normal((6, 3)) * sigma
        bad = rng.choice(6, 2, replace=False)
        direction = rng.standard_normal((2, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        measured[bad] += rng.uniform(1e-3, 3e-3, (2, 1)) * direction
        fit = fit_with_outliers(nominal, measured, sigma_default=sigma)
        failures += {d.index for d in fit.dropped} != set(bad.tolist())
    assert failures <= 3


def test_the_consensus_keeps_what_the_greedy_rule_keeps_for_one_outlier() -> None:
    """One gross error among 8 points: both rules drop just that point (200 draws)."""
    rng = np.random.default_rng(22)
    for _ in range(200):
        nominal = _panel(rng, 8)
        q = _random_pose(rng)
        measured = _measure(q, nominal) + rng.standard_normal((8, 3)) * SIGMA
        bad = int(rng.integers(8))
        direction = rng.standard_normal(3)
        measured[bad] += 30 * SIGMA * direction / np.linalg.norm(direction)
        fit = fit_with_outliers(nominal, measured, sigma_default=SIGMA)
        assert bad in {d.index for d in fit.dropped}
        assert len(fit.dropped) <= 2  # a false alarm besides, at most (0.27 % per point)


def test_at_most_k_minus_3_points_are_dropped() -> None:
    rng = np.random.default_rng(11)
    nominal = _panel(rng, 5)
    measured = _measure(_random_pose(rng), nominal) + rng.standard_normal((5, 3)) * 0.01
    fit = fit_with_outliers(nominal, measured, sigma_default=SIGMA)
    assert len(fit.dropped) == 2 and fit.kept.size == 3


# --------------------------------------------------------------------------- refusals


def test_refuses_fewer_than_three_points_and_collinear_points() -> None:
    rng = np.random.default_rng(12)
    nominal = _panel(rng, 2)
    with pytest.raises(ConfigError, match=r"2 common points \(a, b\).*at least 3"):
        fit_pose(nominal, nominal, sigma_default=SIGMA, names=["a", "b"])
    line = np.outer(np.linspace(-1, 1, 4), [1.0, 2.0, 0.5])
    line[2] += COLLINEAR_TOLERANCE * 0.1 * np.array([0.0, 0.0, 1.0])  # within the tolerance
    with pytest.raises(ConfigError, match=r"nominal points A, B, C, D are \(nearly\) collinear"):
        fit_pose(line, line, sigma_default=SIGMA, names=list("ABCD"))
    with pytest.raises(ConfigError, match="sigma_default given"):
        fit_pose(_panel(rng, 4), _panel(rng, 4))
    with pytest.raises(ConfigError, match=r"sigma = -1.0 \(point #2\)"):
        fit_pose(_panel(rng, 3), _panel(rng, 3), [1.0, -1.0, 1.0])
    with pytest.raises(ConfigError, match="outlier_sigma"):
        fit_with_outliers(_panel(rng, 4), _panel(rng, 4), sigma_default=SIGMA, outlier_sigma=0)


# --------------------------------------------------------------------------- files


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_read_points_matches_the_header_in_any_case_and_pairs_by_name(tmp_path: Path) -> None:
    nominal = read_points(
        _write(tmp_path / "n.csv", "# nominal\nPoint, X ,y,Z,note\nA,0,0,0,ball\n"
               "B,1,0,0,\n\nC,0,1,0,\nD,0,0,1,\n"),
        "align.nominal",
    )
    measured = read_points(
        _write(tmp_path / "m.csv", "point,x,y,z,SIGMA\nE,5,5,5,1e-4\nC,0,1,0.5,2e-4\n"
               "A,0,0,0.5,1e-4\nB,1,0,0.5,1e-4\n"),
        "align.measured", with_sigma=True,
    )
    assert nominal.names == ("A", "B", "C", "D") and nominal.sigma is None
    np.testing.assert_array_equal(nominal.xyz[1], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(measured.sigma, [1e-4, 2e-4, 1e-4, 1e-4])
    names, ia, ib, only_a, only_b = match(nominal, measured)
    assert names == ("A", "B", "C") and only_a == ("D",) and only_b == ("E",)
    fit = fit_pose(nominal.xyz[ia], measured.xyz[ib], measured.sigma[ib], names=names)
    np.testing.assert_allclose(fit.q6, [0, 0, 0.5, 0, 0, 0], atol=EXACT)


@pytest.mark.parametrize(
    ("text", "with_sigma", "message"),
    [
        ("", False, "is empty"),
        ("# only a comment\n\n", False, "is empty"),
        ("point,x,y\nA,0,0\n", False, r"line 1: no column 'z'"),
        ("point,x,y,z\nA,0,0,0\n", True, r"line 1: no column 'sigma'"),
        ("point,x,y,z,X\nA,0,0,0,1\n", False, r"column 'x' appears more than once"),
        ("point,x,y,z\n", False, "no points"),
        ("point,x,y,z\nA,0,0,0\n\nB,1,abc,0\n", False, r"line 4, column 'y' = 'abc'; expected a"
         " number"),
        ("point,x,y,z\nA,0,0,0\nB,1,0\n", False, r"line 3, column 'z' = ''; expected a number"),
        ("point,x,y,z\nA,0,nan,0\n", False, r"line 2, column 'y' = 'nan'; expected a finite"),
        ("point,x,y,z\nA,0,0,0\nB,1,0,0\nA,2,0,0\n", False, r"point 'A' is on lines 2 and 4"),
        ("point,x,y,z\n,0,0,0\n", False, r"line 2: column 'point' is empty"),
        ("point,x,y,z,sigma\nA,0,0,0,1e-4\nB,1,0,0,0\n", True,
         r"line 3, column 'sigma' \(point 'B'\) = 0.0; expected a standard uncertainty > 0"),
    ],
)
def test_read_points_refuses_bad_files_naming_file_line_and_column(
    tmp_path: Path, text: str, with_sigma: bool, message: str
) -> None:
    path = _write(tmp_path / "points.csv", text)
    with pytest.raises(ConfigError, match=message) as error:
        read_points(path, "align.measured", with_sigma=with_sigma)
    assert str(error.value).startswith(f"align.measured: {str(path)!r}")


def test_read_points_refuses_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        read_points(tmp_path / "absent.csv", "align.nominal")


def test_files_with_fewer_than_three_common_points_are_refused_naming_them(
    tmp_path: Path,
) -> None:
    a = read_points(_write(tmp_path / "a.csv", "point,x,y,z\nA,0,0,0\nB,1,0,0\nC,0,1,0\n"), "n")
    b = read_points(_write(tmp_path / "b.csv", "point,x,y,z\nC,0,1,0\nA,0,0,0\nZ,1,0,0\n"), "m")
    names, ia, ib, only_a, only_b = match(a, b)
    assert names == ("A", "C") and only_a == ("B",) and only_b == ("Z",)
    with pytest.raises(ConfigError, match=r"align: 2 common points \(A, C\)"):
        fit_pose(a.xyz[ia], b.xyz[ib], sigma_default=SIGMA, names=names)


def test_at_gimbal_lock_the_pose_is_exact_and_the_angle_covariance_is_infinite() -> None:
    rng = np.random.default_rng(13)
    nominal = _panel(rng, 5)
    q = np.array([0.1, -0.2, 1.2, 0.3, np.pi / 2, 0.0])
    fit = fit_pose(nominal, _measure(q, nominal), sigma_default=SIGMA)
    np.testing.assert_allclose(fit.R, matrix_from_euler(q[3:]), atol=EXACT)
    np.testing.assert_allclose(fit.P, q[:3], atol=EXACT)
    assert fit.q6[5] == 0.0 and np.all(np.isinf(fit.covariance))


def test_a_greedy_path_ending_on_collinear_points_leaves_the_consensus_its_answer() -> None:
    """Four points on a line and two off it, one of those 3 mm off: the greedy drops from all
    points left the line alone and the whole fit failed (review)."""
    p = np.array([[-0.8, 0, 0], [-0.1, 0, 0], [0.4, 0, 0], [0.6, 0, 0],
                  [0.5, -0.58, -0.08], [0.83, 0.78, -0.08]])
    m = p.copy()
    m[5, 2] += 3e-3
    fit = fit_with_outliers(p, m, sigma_default=5e-5)
    assert [d.index for d in fit.dropped] == [5]
    np.testing.assert_allclose(fit.q6, np.zeros(6), atol=1e-12)


def test_a_point_row_with_a_cell_more_than_the_header_is_refused(tmp_path: Path) -> None:
    """``A,0,0,0,5`` under ``point,x,y,z``: a decimal comma (``0,5`` for z = 0.5?) or a
    stray delimiter; which cell is z is a guess."""
    path = _write(tmp_path / "m.csv", "point,x,y,z\nA,0,0,0,5\nB,1,0,0\nC,0,1,0\n")
    with pytest.raises(ConfigError, match=r"line 2 has 5 cells and the header 4 .*decimal comma"):
        read_points(path, "align.measured")
