"""Measured drive logs: reading, wavelet denoising, lag, comparison with the model.

The synthetic log is a smooth "model" drive (a few actuators near 1.7 kN
varying by tens of N at about 1 rad/s, like the paper's motion, plus a light
2x drive) sampled for 20 s at 1 kHz, with seeded Gaussian noise of σ = 1 % of
each actuator's level, the noise of the paper's measured drives.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynamics.errors import ConfigError
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from studies.output import write_forces_csv
from studies.plots_measured import plot_measured
from verification.align import compare_measured, estimate_lag
from verification.denoise import DenoiseOptions, spacing_note, wavelet_denoise
from verification.measured import MeasuredLog, read_log

ACTUATORS = ("1z", "2x", "2z", "3z")
LEVEL = np.array([1700.0, 20.0, 1650.0, 1750.0])
#: Noise of the synthetic log: 1 % of each actuator's level, N.
SIGMA = 0.01 * LEVEL
#: Log spacing (1 kHz) and the model's (the project's default 0.01 s), s.
H_LOG, H_MODEL = 1e-3, 1e-2
#: A lag that is no multiple of the log spacing (137.3 samples), s.
TAU = 0.1373
#: The denoised noise left in the band the default level-6 approximation keeps
#: (below 1/2⁷ of the sampling rate) is σ/√2⁶ = σ/8 for white noise; 0.16 σ
#: leaves room for the thresholds' bias and the edges, and fails if the
#: details are not thresholded (σ/√2 at level 1) or the level is not reached.
DENOISED_RMS_BOUND = 0.16


def truth(t: np.ndarray) -> np.ndarray:
    """The model drives at times t (s), shape (n, 4), N."""
    return np.column_stack(
        [
            1700.0 + 60.0 * np.sin(t),
            20.0 + 8.0 * np.sin(0.5 * t),
            1650.0 + 55.0 * np.sin(t + 0.4),
            1750.0 + 40.0 * np.sin(t) + 10.0 * np.sin(3.0 * t),
        ]
    )


def log_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 20001)


def model_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 2001)


def noisy(t: np.ndarray, seed: int = 0, lag: float = 0.0) -> np.ndarray:
    """The log: truth delayed by ``lag`` (log(t) = model(t - lag)) plus noise."""
    rng = np.random.default_rng(seed)
    return truth(t - lag) + rng.normal(size=(t.size, len(ACTUATORS))) * SIGMA


def rms(error: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(error**2, axis=0))


def write_log(path: Path, t: np.ndarray, drive: np.ndarray, names: list[str]) -> Path:
    """A CSV with a comment, a blank line and an ignored column, like a logger's."""
    lines = ["# drive log, 1 kHz", "", ",".join([" T ", "note", *names])]
    lines += [
        ",".join([repr(float(ti)), "x", *(repr(float(v)) for v in row)])
        for ti, row in zip(t, drive, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def small_log(path: Path, rows: list[str], header: str = "t,1z,2x") -> Path:
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def good_rows(n: int = 10) -> list[str]:
    return [f"{0.1 * i!r},{1700.0 + i},{5.0 + i}" for i in range(n)]


# --- reading -------------------------------------------------------------------------


def test_read_log_matches_columns_in_any_case_and_ignores_comments(tmp_path: Path) -> None:
    t = log_times()[:50]
    drive = truth(t)
    path = write_log(tmp_path / "log.csv", t, drive, ["1Z", "2x", "drive_2z", "3z"])
    log = read_log(path, ACTUATORS)
    assert log.actuators == ACTUATORS and log.unit == "N" and log.path == str(path)
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.drive, drive)
    assert not log.drive.flags.writeable


def test_read_log_columns_mapping(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows(), header="time,F_a,F_b")
    log = read_log(path, ["1z", "2x"], time_column="Time", columns={"1z": "f_a", "2x": "F_B"})
    np.testing.assert_array_equal(log.drive[:, 1], 5.0 + np.arange(10))


def test_forces_csv_reads_back_and_matches_the_model_exactly(tmp_path: Path) -> None:
    result = inverse_dynamics(without_friction(wang2023()), paper_trajectory(), "dc")
    write_forces_csv(tmp_path / "forces.csv", result)
    names = result.problem.actuator_names
    log = read_log(tmp_path / "forces.csv", names)
    np.testing.assert_array_equal(log.drive, result.drive)
    comparison = compare_measured(log, result.t, result.drive, denoise=DenoiseOptions())
    # A noise-free log of the model itself: the lag is 0 and the denoising
    # leaves a smooth signal alone (σ estimated from its finest details ~ 0).
    assert abs(comparison.lag) < 1e-9
    assert np.all(comparison.max_deviation < 1e-6)


def test_current_log_with_force_constants_equals_the_force_log(tmp_path: Path) -> None:
    t = log_times()[:200]
    drive = noisy(t)
    constants = {"1z": 85.0, "2x": 12.5, "2z": 90.0, "3z": 77.7}
    amps = drive / np.array([constants[a] for a in ACTUATORS])
    forces = read_log(write_log(tmp_path / "n.csv", t, drive, list(ACTUATORS)), ACTUATORS)
    currents = read_log(
        write_log(tmp_path / "a.csv", t, amps, list(ACTUATORS)),
        ACTUATORS,
        unit="A",
        force_constant={**constants, "4z": 80.0},
    )
    assert currents.unit == "A"
    np.testing.assert_allclose(currents.drive, forces.drive, rtol=1e-14)


def test_missing_columns_are_all_named_with_the_file_columns(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError) as info:
        read_log(path, ["1z", "2z", "4z"])
    message = str(info.value)
    assert "2z ('2z' or 'drive_2z')" in message and "4z ('4z' or 'drive_4z')" in message
    assert "the file has columns t, 1z, 2x" in message and "verify.measured.columns" in message


def test_missing_time_column(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError, match=r"verify\.measured\.time_column \('time'\)"):
        read_log(path, ["1z"], time_column="time")


def test_non_monotonic_time_names_the_line_and_both_times(tmp_path: Path) -> None:
    rows = good_rows()
    rows[6] = "0.5,1700,5"  # after t = 0.5 on the row before: line 8 of the file
    path = small_log(tmp_path / "log.csv", rows)
    with pytest.raises(ConfigError) as info:
        read_log(path, ["1z", "2x"])
    message = str(info.value)
    assert "line 8: t = 0.5 s is not after 0.5 s on line 7" in message
    assert "strictly increasing" in message


def test_non_numeric_and_non_finite_values_name_line_and_column(tmp_path: Path) -> None:
    rows = good_rows()
    rows[3] = "0.3,1703,n/a"
    with pytest.raises(ConfigError, match=r"line 5: 2x = 'n/a'; expected a number"):
        read_log(small_log(tmp_path / "a.csv", rows), ["1z", "2x"])
    rows[3] = "0.3,inf,5"
    with pytest.raises(ConfigError, match=r"line 5: 1z = 'inf'; expected a finite"):
        read_log(small_log(tmp_path / "b.csv", rows), ["1z", "2x"])


def test_short_missing_and_misconfigured_logs(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows(7))
    with pytest.raises(ConfigError, match="has 7 data rows; expected at least 8"):
        read_log(path, ["1z"])
    with pytest.raises(ConfigError, match="does not exist"):
        read_log(tmp_path / "nope.csv", ["1z"])
    with pytest.raises(ConfigError, match=r"verify\.measured\.unit = 'mA'"):
        read_log(path, ["1z"], unit="mA")
    with pytest.raises(ConfigError, match=r"verify\.measured\.columns\.3z: .* one of 1z"):
        read_log(path, ["1z"], columns={"3z": "x"})


def test_missing_or_bad_force_constant(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError, match=r"verify\.measured\.force_constant\.2x is missing"):
        read_log(path, ["1z", "2x"], unit="A", force_constant={"1z": 80.0})
    with pytest.raises(ConfigError, match=r"force_constant\.2x = -3\.0; expected a finite"):
        read_log(path, ["1z", "2x"], unit="A", force_constant={"1z": 80.0, "2x": -3.0})


# --- denoising -----------------------------------------------------------------------


def test_denoising_brings_the_error_well_below_the_noise() -> None:
    t = log_times()
    x = noisy(t)
    raw = rms(x - truth(t)) / SIGMA
    denoised = rms(wavelet_denoise(x) - truth(t)) / SIGMA
    # The raw error is the noise itself: RMS = σ within 3 % (its spread is
    # σ / √(2n) = 0.5 % at n = 20001), so the bound below means something.
    np.testing.assert_allclose(raw, 1.0, atol=0.03)
    # Measured: 0.127, 0.123, 0.128, 0.128 σ (the σ/8 of the docstring above).
    assert np.all(denoised < DENOISED_RMS_BOUND), denoised


@pytest.mark.parametrize(
    ("rule", "mode"), [("bayes", "soft"), ("bayes", "hard"), ("universal", "hard")]
)
def test_bayes_shrink_and_hard_thresholding_also_denoise(rule: str, mode: str) -> None:
    t = log_times()
    x = noisy(t, seed=1)
    y = wavelet_denoise(x, DenoiseOptions(rule=rule, mode=mode))
    assert np.all(rms(y - truth(t)) / SIGMA < DENOISED_RMS_BOUND)


def test_denoising_keeps_shape_odd_lengths_and_smooth_signals() -> None:
    t = np.linspace(0.0, 5.0, 1001)  # odd n: pywt rebuilds n + 1 samples
    y = wavelet_denoise(1700.0 + 60.0 * np.sin(t))
    assert y.shape == (1001,)
    # Noise-free: σ from the finest details is ~0, so nothing is shrunk.
    np.testing.assert_allclose(y, 1700.0 + 60.0 * np.sin(t), atol=1e-6)


def test_bad_wavelet_suggests_near_misses() -> None:
    with pytest.raises(ConfigError) as info:
        wavelet_denoise(np.zeros(100), DenoiseOptions(wavelet="sym88"))
    message = str(info.value)
    assert "verify.measured.wavelet = 'sym88'" in message and "did you mean 'sym8'" in message


def test_level_above_the_maximum_for_the_length() -> None:
    with pytest.raises(ConfigError, match=r"verify\.measured\.level = 9; expected 1 to 6"):
        wavelet_denoise(np.zeros(1000), DenoiseOptions(level=9))  # 1000 / 15 < 2⁷
    with pytest.raises(ConfigError, match=r"verify\.measured\.level = 0"):
        wavelet_denoise(np.zeros(1000), DenoiseOptions(level=0))


def test_bad_rule_mode_and_input() -> None:
    with pytest.raises(ConfigError, match=r"\.rule = 'sure'; expected one of universal, bayes"):
        wavelet_denoise(np.zeros(100), DenoiseOptions(rule="sure"))
    with pytest.raises(ConfigError, match=r"\.mode = 'garrote'"):
        wavelet_denoise(np.zeros(100), DenoiseOptions(mode="garrote"))
    x = np.zeros((100, 2))
    x[40, 1] = np.nan
    with pytest.raises(ConfigError, match=r"sample \(40, 1\) is nan"):
        wavelet_denoise(x)


def test_spacing_note() -> None:
    t = log_times()
    assert spacing_note(t) is None
    jittered = t + np.random.default_rng(0).uniform(-0.02, 0.02, t.size) * H_LOG
    assert "varies by up to" in (spacing_note(jittered) or "")


# --- lag -----------------------------------------------------------------------------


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


def test_constant_model_has_no_identifiable_lag() -> None:
    t = log_times()
    flat = np.full((model_times().size, 2), 1700.0)
    with pytest.raises(ConfigError, match="cannot be identified.*time_offset"):
        estimate_lag(t, noisy(t)[:, :2], model_times(), flat, 1.0)


def test_lag_at_the_search_bound_is_refused() -> None:
    t = log_times()
    with pytest.raises(ConfigError, match=r"max_lag = 0\.05 s: the best alignment lies on"):
        estimate_lag(t, truth(t - TAU), model_times(), truth(model_times()), 0.05)


# --- comparison ----------------------------------------------------------------------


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


def test_two_actuators_on_one_column_are_refused(tmp_path: Path) -> None:
    path = small_log(tmp_path / "a.csv", good_rows())
    with pytest.raises(ConfigError, match="1z and 2x would both read column '1z'"):
        read_log(path, ["1z", "2x"], columns={"2x": "1z"})


def test_an_exact_log_keeps_every_sample() -> None:
    t = np.linspace(0.0, 6.0, 601)
    drive = np.column_stack([1700 + 20 * np.sin(t), 5 * np.cos(2 * t)])
    log = MeasuredLog(t=t, drive=drive, actuators=("1z", "2x"), path="exact", unit="N")
    cmp = compare_measured(log, t, drive, denoise=DenoiseOptions())
    assert cmp.t.size == t.size
    assert not any("outside" in note for note in cmp.notes)
