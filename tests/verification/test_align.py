"""The lag of a log behind the model, and the comparison of a log with the model."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from posture_align.errors import ConfigError
from studies.plots_measured import plot_measured
from tests._helpers import (
    ACTUATORS,
    DENOISED_RMS_BOUND,
    H_LOG,
    SIGMA,
    TAU,
    log_times,
    model_times,
    noisy,
    truth,
)
from verification.align import compare_measured, estimate_lag
from verification.denoise import DenoiseOptions, wavelet_denoise
from verification.measured import MeasuredLog


@pytest.mark.parametrize("tau", [TAU, -TAU])
def test_lag_of_a_shifted_log_is_recovered_to_a_fraction_of_the_spacing(tau: float) -> None:
    t = log_times()
    lag = estimate_lag(t, truth(t - tau), model_times(), truth(model_times()), 1.0)
    # Measured error: 4e-6 of the spacing (+τ) and 3e-6 (−τ).
    assert abs(lag - tau) < 0.01 * H_LOG


@pytest.mark.parametrize("tau", [TAU, -TAU])
def test_lag_of_a_noisy_log(tau: float) -> None:
    t = log_times()
    denoised = wavelet_denoise(noisy(t, seed=2, lag=tau))
    lag = estimate_lag(t, denoised, model_times(), truth(model_times()), 1.0)
    # With σ = 1 % noise the lag itself is uncertain: over 30 seeds the error
    # had a spread of 1.4 ms (the spacing is 1 ms), the order of the
    # least-squares figure σ √Σẏ² / Σẏ² ≈ 1.8 ms for these channels. 5 ms is
    # 3.5 of those spreads. Measured for this seed: 1.44 ms (+τ), 1.28 ms (−τ).
    assert abs(lag - tau) < 5e-3


@pytest.mark.parametrize("offset", [0.5, 2.0])
def test_a_clock_offset_far_from_zero_is_found_as_accurately_as_a_small_one(offset: float) -> None:
    # the same noisy log, its clock offset by up to 2 s more: the search over |τ| <= 3 s cuts
    # the compared segments short far from 0 (at 2 s the error was 2.8 ms against 1.4 ms at
    # 0); the second search on the shifted log compares (nearly) all of it, and the error is
    # the small offset's to 0.3 ms (measured: within 0.06 ms)
    t = log_times()
    denoised = wavelet_denoise(noisy(t, seed=2, lag=TAU))
    model_t, model_y = model_times(), truth(model_times())
    near = estimate_lag(t, denoised, model_t, model_y, 3.0) - TAU
    far = estimate_lag(t + offset, denoised, model_t, model_y, 3.0) - (TAU + offset)
    assert abs(near) < 5e-3 and abs(far - near) < 3e-4


def test_constant_model_has_no_identifiable_lag() -> None:
    t = log_times()
    flat = np.full((model_times().size, 2), 1700.0)
    with pytest.raises(ConfigError, match="cannot be identified.*time_offset"):
        estimate_lag(t, noisy(t)[:, :2], model_times(), flat, 1.0)


def test_lag_at_the_search_bound_is_refused() -> None:
    t = log_times()
    with pytest.raises(ConfigError, match=r"max_lag = 0\.05 s: the best alignment lies on"):
        estimate_lag(t, truth(t - TAU), model_times(), truth(model_times()), 0.05)


def synthetic_log(seed: int = 3, lag: float = TAU) -> MeasuredLog:
    t = log_times()
    return MeasuredLog(t, noisy(t, seed, lag), ACTUATORS, "synthetic", "N")


def test_compare_measured_on_a_noisy_delayed_log(tmp_path: Path) -> None:
    log = synthetic_log()
    comparison = compare_measured(
        log, model_times(), truth(model_times()), denoise=DenoiseOptions()
    )
    assert abs(comparison.lag - TAU) < 5e-3
    # Measured: lag error 0.27 ms; max deviation 0.38, 0.29, 0.41, 0.41 % of
    # the peak model drive, RMS 0.12-0.13 σ. The denoised noise (σ/8 RMS, about
    # 300 independent values in 20 s in the level-6 band) peaks near
    # 3.5 σ/8 ≈ 0.45 % of the level; over 40 seeds the largest was 0.71 %. The
    # paper reports ≤ 1.61 % for its measured drives; 1 % is above every seed
    # tried and the same order as the paper's figure.
    assert np.all(comparison.max_deviation_pct < 1.0), comparison.max_deviation_pct
    assert np.all(comparison.rms_deviation / SIGMA < DENOISED_RMS_BOUND)
    # The samples shifted before the model's start are dropped.
    assert comparison.t[0] >= 0.0 and comparison.t.size == log.n - math.ceil(
        comparison.lag / H_LOG
    )
    summary = comparison.summary()
    assert summary["actuators"] == list(ACTUATORS)
    json.dumps(summary, allow_nan=False)
    plot_measured(tmp_path / "measured.png", comparison, "synthetic")
    assert (tmp_path / "measured.png").stat().st_size > 10_000


def test_compare_with_a_given_time_offset() -> None:
    comparison = compare_measured(
        synthetic_log(),
        model_times(),
        truth(model_times()),
        denoise=DenoiseOptions(),
        time_offset=TAU,
    )
    assert comparison.lag == TAU
    assert any("time_offset" in note for note in comparison.notes)
    assert math.isclose(comparison.t[0], 138 * H_LOG - TAU, abs_tol=1e-12)


def test_compare_refuses_a_log_outside_the_model_span() -> None:
    with pytest.raises(ConfigError, match=r"0 log samples fall inside the model's span 0 to 20"):
        compare_measured(
            synthetic_log(),
            model_times(),
            truth(model_times()),
            denoise=DenoiseOptions(),
            time_offset=100.0,
        )


def test_compare_refuses_mismatched_model() -> None:
    with pytest.raises(ConfigError, match="the model has 3 drive columns and the log 4"):
        compare_measured(
            synthetic_log(),
            model_times(),
            truth(model_times())[:, :3],
            denoise=DenoiseOptions(),
        )


def test_an_exact_log_keeps_every_sample() -> None:
    t = np.linspace(0.0, 6.0, 601)
    drive = np.column_stack([1700 + 20 * np.sin(t), 5 * np.cos(2 * t)])
    log = MeasuredLog(t=t, drive=drive, actuators=("1z", "2x"), path="exact", unit="N")
    cmp = compare_measured(log, t, drive, denoise=DenoiseOptions())
    assert cmp.t.size == t.size
    assert not any("outside" in note for note in cmp.notes)


def test_a_log_on_unix_time_is_named_with_its_span_readable() -> None:
    t = log_times()
    with pytest.raises(ConfigError) as err:
        estimate_lag(t + 1.718e9, truth(t), model_times(), truth(model_times()), 1.0)
    text = str(err.value)
    assert "the log (1718000000 to 1718000020 s) and the model (0 to 20 s)" in text
    assert "a clock of another origin, such as Unix time?" in text


@pytest.fixture(scope="module")
def paper_drives() -> tuple[np.ndarray, np.ndarray]:
    """The paper case's model drives (1z, 2x, 2z, 3z, 4z), rigid, no friction: t (n,), (n, 5)."""
    from dynamics.mechanism import without_friction
    from dynamics.newton_euler import inverse_dynamics
    from dynamics.presets import wang2023
    from dynamics.trajectory import paper_trajectory

    result = inverse_dynamics(without_friction(wang2023()), paper_trajectory(), "dc")
    return result.t, result.drive


@pytest.mark.parametrize(("how", "named", "said"), [
    ("sign", ("3z",), "3z correlates with its model drive at r = -1.000: its sign flipped"),
    ("swap", ("2z", "3z"), "2z follows the model's 3z (r = 1.000) more closely than its own"),
])
def test_a_wrong_channel_is_named_and_the_lag_is_that_of_the_others(
    paper_drives, how, named, said
) -> None:
    """The paper's drives logged 0.25 s late at 1 kHz, 3z's sign flipped or 2z and 3z
    swapped: on all the channels the least-squares lag is pulled off by the wrong ones
    (measured: 0.368 s and 0.303 s); the comparison names them, estimates the lag on the
    others, and the others then match the model as the clean log does."""
    from scipy.interpolate import CubicSpline

    tm, ym = paper_drives
    names = ("1z", "2x", "2z", "3z", "4z")
    t = np.arange(0.25, 20.0, 1e-3)
    drive = CubicSpline(tm, ym, axis=0)(t - 0.25)
    wrong = drive.copy()
    if how == "sign":
        wrong[:, 3] = -wrong[:, 3]
    else:
        wrong[:, [2, 3]] = wrong[:, [3, 2]]
    all_channels = estimate_lag(t, wrong, tm, ym, 1.0)
    assert abs(all_channels - 0.25) > 0.02  # the bias the check removes
    cmp = compare_measured(MeasuredLog(t, wrong, names, "log", "N"), tm, ym,
                           denoise=DenoiseOptions())
    clean = compare_measured(MeasuredLog(t, drive, names, "log", "N"), tm, ym,
                             denoise=DenoiseOptions())
    assert cmp.suspect == named and clean.suspect == ()
    assert any(said in note for note in cmp.notes), cmp.notes
    assert abs(cmp.lag - 0.25) < 1e-4 and abs(clean.lag - 0.25) < 1e-4
    good = [k for k, a in enumerate(names) if a not in named]
    np.testing.assert_allclose(cmp.max_deviation[good], clean.max_deviation[good], atol=1e-3)
    assert cmp.summary()["suspect_channels"] == list(named)


def test_a_noisy_clean_log_names_no_channel() -> None:
    """No false alarm: 40 noisy logs (σ = 1 % of each level, 2x's 8 N swing against 0.2 N of
    noise) name no suspect channel."""
    for seed in range(40):
        cmp = compare_measured(synthetic_log(seed=seed), model_times(), truth(model_times()),
                               denoise=DenoiseOptions())
        assert cmp.suspect == (), (seed, cmp.notes)


def test_a_log_in_kilonewtons_is_refused_with_the_unit_named() -> None:
    t = log_times()
    log = MeasuredLog(t, noisy(t, seed=3, lag=TAU) / 1000.0, ACTUATORS, "synthetic", "N")
    with pytest.raises(ConfigError, match=r"the log's drives are 0\.001 times the model's "
                       r"\(peaks 1z 1\.7\d+ against 1760 N.*in kN, or motor currents"):
        compare_measured(log, model_times(), truth(model_times()), denoise=DenoiseOptions())
    one = noisy(t, seed=3, lag=TAU)
    one[:, 0] /= 1000.0  # one channel only: a note, the comparison goes on
    cmp = compare_measured(MeasuredLog(t, one, ACTUATORS, "synthetic", "N"), model_times(),
                           truth(model_times()), denoise=DenoiseOptions())
    assert any(note.startswith("1z: the log's peak |drive| 1.7") and "another unit" in note
               for note in cmp.notes), cmp.notes


def test_a_log_varying_against_the_model_at_the_right_level_is_not_called_sign_flipped(
    paper_drives,
) -> None:
    """3z = 2 mean − model: the log's level is the model's, its variation opposite. A sign
    flip would flip the level too; the note says what it is."""
    tm, ym = paper_drives
    names = ("1z", "2x", "2z", "3z", "4z")
    drive = ym.copy()
    drive[:, 3] = 2.0 * ym[:, 3].mean() - ym[:, 3]
    cmp = compare_measured(MeasuredLog(tm, drive, names, "log", "N"), tm, ym,
                           denoise=DenoiseOptions(), time_offset=0.0)
    assert cmp.suspect == ("3z",)
    assert any(n.startswith("3z varies against its model drive (r = -1.000) about the right "
                            "level") for n in cmp.notes), cmp.notes
    assert not any("sign flipped" in n for n in cmp.notes)


def test_a_channel_that_carries_almost_nothing_is_not_judged_by_its_noise(paper_drives):
    """2x peaks at 0.3 N without friction; 2 N of sensor noise drowns it (the review saw it
    flagged in 8 of 10 seeds). It carries under 1 % of the largest drive: not judged."""
    from dynamics.mechanism import without_friction
    from dynamics.newton_euler import inverse_dynamics
    from dynamics.presets import wang2023
    from dynamics.trajectory import paper_trajectory

    r = inverse_dynamics(without_friction(wang2023()), paper_trajectory(), "dc")
    assert np.max(np.abs(r.drive[:, 1])) < 0.01 * np.max(np.abs(r.drive))
    names = ("1z", "2x", "2z", "3z", "4z")
    for seed in range(10):
        noise = np.random.default_rng(seed).normal(0.0, 2.0, r.drive.shape)
        cmp = compare_measured(MeasuredLog(r.t, r.drive + noise, names, "log", "N"), r.t,
                               r.drive, denoise=DenoiseOptions())
        assert cmp.suspect == (), (seed, cmp.notes)


def test_a_dominant_wrong_channel_is_found_where_the_lag_search_gives_up(paper_drives):
    """3z flipped and three times as large (within the scale check's factor 10): on all
    channels the best lag is on the bound and was refused; checked at lag 0 the channel is
    named and the others give the lag."""
    from scipy.interpolate import CubicSpline

    tm, ym = paper_drives
    names = ("1z", "2x", "2z", "3z", "4z")
    t = np.arange(0.05, 20.0, 1e-3)
    drive = CubicSpline(tm, ym, axis=0)(t - 0.05)
    drive[:, 3] = -3.0 * drive[:, 3]
    with pytest.raises(ConfigError, match="lies on the bound"):
        estimate_lag(t, drive, tm, ym, 0.2)
    cmp = compare_measured(MeasuredLog(t, drive, names, "log", "N"), tm, ym,
                           denoise=DenoiseOptions(), max_lag=0.2)
    assert "3z" in cmp.suspect and abs(cmp.lag - 0.05) < 1e-4
    assert any("on all the channels it was refused" in n for n in cmp.notes), cmp.notes


def test_a_current_log_ten_times_off_asks_about_the_force_constants() -> None:
    t = log_times()
    log = MeasuredLog(t, noisy(t, seed=3, lag=TAU) / 1000.0, ACTUATORS, "synthetic", "A")
    with pytest.raises(ConfigError, match=r"check verify\.measured\.force_constant \(N/A\)"):
        compare_measured(log, model_times(), truth(model_times()), denoise=DenoiseOptions())


@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize(("what", "named"), [
    ("swap 1z/2x", ("1z", "2x")), ("2x x100", None), ("swap 2z/3z", ("2z", "3z")),
])
def test_a_wrong_column_of_a_small_drive_neither_moves_the_lag_nor_hides(friction, what, named):
    """The review's cases, 2 N of noise, the log 0.05 s late: 2x carries 0.26 N without
    friction (under 1 %: not judged by its shape) and 31 N with it. Swapped with 1z, or 100
    times too large, it gave a lag of the wrong sign or 10 ms off and was not named; the lag
    is now within 3 ms (the noise's) and every wrong column named."""
    from scipy.interpolate import CubicSpline

    from dynamics.mechanism import without_friction
    from dynamics.newton_euler import inverse_dynamics
    from dynamics.presets import wang2023
    from dynamics.trajectory import paper_trajectory

    mech = wang2023() if friction else without_friction(wang2023())
    r = inverse_dynamics(mech, paper_trajectory(), "dc")
    names = ("1z", "2x", "2z", "3z", "4z")
    t = np.arange(0.05, 20.0, 1e-3)
    y = CubicSpline(r.t, r.drive, axis=0)(t - 0.05)
    y += np.random.default_rng(1).normal(0.0, 2.0, y.shape)
    if what == "swap 1z/2x":
        y[:, [0, 1]] = y[:, [1, 0]]
    elif what == "swap 2z/3z":
        y[:, [2, 3]] = y[:, [3, 2]]
    else:
        y[:, 1] *= 100.0
    cmp = compare_measured(MeasuredLog(t, y, names, "log", "N"), r.t, r.drive,
                           denoise=DenoiseOptions(), max_lag=0.5)
    assert abs(cmp.lag - 0.05) < 3e-3, cmp.notes
    if named is not None:
        assert cmp.suspect == named, cmp.notes
    elif friction:  # 2x x100 at 31 N is a scale slip the check names
        assert cmp.suspect == ("2x",), cmp.notes
    if what == "swap 1z/2x" and friction:  # the swap is called a swap, not a sign flip
        assert any(n.startswith("1z follows the model's 2x") for n in cmp.notes), cmp.notes
