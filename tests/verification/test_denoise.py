"""Wavelet denoising: the error falls well below the noise, options are checked."""

from __future__ import annotations

import numpy as np
import pytest

from posture_align.errors import ConfigError
from tests._helpers import (
    DENOISED_RMS_BOUND,
    H_LOG,
    SIGMA,
    log_times,
    noisy,
    rms,
    truth,
)
from verification.denoise import DenoiseOptions, spacing_note, wavelet_denoise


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
