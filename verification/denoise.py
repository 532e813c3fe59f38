"""Wavelet denoising of measured drive logs, as the paper does with MATLAB's ``wdenoise``.

The signal is decomposed by the discrete wavelet transform (PyWavelets) to a
level L; the detail coefficients of every level are shrunk towards zero by a
threshold, the approximation coefficients are kept as they are, and the
signal is rebuilt. The noise level σ is estimated once per signal
(level-independent, ``wdenoise``'s default) from the finest detail
coefficients d₁ as median(|d₁|) / 0.6745, the median absolute value that is
σ for Gaussian white noise (Donoho & Johnstone 1994; MATLAB ``wnoisest``).

Thresholds (``rule``):

- ``"universal"`` (VisuShrink): λ = σ √(2 ln n) on every level, n the number
  of samples;
- ``"bayes"`` (BayesShrink, Chang, Yu & Vetterli 2000): per level j,
  λⱼ = σ² / σₓⱼ with σₓⱼ = √max(mean(dⱼ²) − σ², 0), and every coefficient of
  the level removed when σₓⱼ = 0.

The transform works on the sequence of samples: it assumes they are (nearly)
evenly spaced in time, as ``wdenoise`` does. :func:`spacing_note` says when a
log's spacing varies by more than :data:`SPACING_TOLERANCE`.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np
import pywt
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError

__all__ = [
    "MAX_DEFAULT_LEVEL",
    "MODES",
    "RULES",
    "SPACING_TOLERANCE",
    "DenoiseOptions",
    "noise_sigma",
    "spacing_note",
    "wavelet_denoise",
]

#: Thresholding rules: VisuShrink and BayesShrink.
RULES = ("universal", "bayes")
#: Shrinkage of a detail coefficient beyond the threshold.
MODES = ("soft", "hard")
#: Cap of the default decomposition level. At 1 kHz, level 6 leaves the band
#: below 1000 / 2⁷ ≈ 7.8 Hz in the (untouched) approximation, well above the
#: content of a drive log of a slow alignment motion (a fraction of a Hz to a
#: few Hz); deeper levels would put the shrinkage bias of the thresholds on the
#: motion itself, as the approximation band approaches it.
MAX_DEFAULT_LEVEL = 6
#: Largest relative variation of the sample spacing (|Δt − median| / median)
#: that :func:`spacing_note` accepts silently.
SPACING_TOLERANCE = 0.01
#: median(|N(0, σ²)|) / σ: converts the median absolute value to σ.
_MAD_TO_SIGMA = 0.6745
_SHOWN_WAVELETS = ("sym8", "sym4", "db4", "db8", "coif3", "haar")


@dataclass(frozen=True)
class DenoiseOptions:
    """How to denoise a log.

    Attributes
    ----------
    wavelet : str
        A discrete wavelet of PyWavelets (``pywt.wavelist(kind="discrete")``),
        e.g. ``"sym8"`` (the default), ``"sym4"``, ``"db4"``.
    level : int or None
        Decomposition level, 1 to ``pywt.dwt_max_level(n, wavelet)`` for a
        signal of n samples; None: that maximum, capped at
        :data:`MAX_DEFAULT_LEVEL` (6).
    rule : {"universal", "bayes"}
        Threshold rule (see the module docstring).
    mode : {"soft", "hard"}
        Soft shrinkage (sign(d) max(|d| − λ, 0)) or hard (d where |d| > λ).
    signal_extension : str
        PyWavelets' signal extension mode at the ends (``pywt.Modes.modes``),
        ``"symmetric"`` by default (``wdenoise`` and ``wavedec`` use it too).
    """

    wavelet: str = "sym8"
    level: int | None = None
    rule: str = "universal"
    mode: str = "soft"
    signal_extension: str = "symmetric"

    def validate(self, field: str = "verify.measured") -> None:
        """Check every option that does not depend on the signal.

        Parameters
        ----------
        field : str, optional
            Configuration prefix; errors name ``<field>.wavelet`` and so on.

        Raises
        ------
        ConfigError
            If the wavelet is not a discrete PyWavelets wavelet (near misses
            suggested), the level is not None or an integer >= 1, or the
            rule, mode or signal extension is unknown. Whether the level fits
            the signal's length is checked by :meth:`resolve_level`.
        """
        _check_wavelet(self.wavelet, f"{field}.wavelet")
        level = self.level
        if level is not None and (
            isinstance(level, bool) or not isinstance(level, int) or level < 1
        ):
            raise ConfigError(
                f"{field}.level = {level!r}; expected an integer >= 1, or no level "
                "(leave the key out) for the automatic one"
            )
        _check_choice(self.rule, RULES, f"{field}.rule")
        _check_choice(self.mode, MODES, f"{field}.mode")
        _check_choice(self.signal_extension, tuple(pywt.Modes.modes), f"{field}.signal_extension")

    def resolve_level(self, n: int, field: str = "verify.measured") -> int:
        """The decomposition level to use on a signal of ``n`` samples.

        Parameters
        ----------
        n : int
            Number of samples.
        field : str, optional
            Configuration prefix named in error messages.

        Returns
        -------
        int
            ``level``, or the default when it is None; between 1 and
            ``pywt.dwt_max_level(n, wavelet)``.

        Raises
        ------
        ConfigError
            If the signal is too short for one level of the wavelet, or
            ``level`` exceeds the largest level for ``n`` samples.
        """
        wavelet = pywt.Wavelet(self.wavelet)
        highest = pywt.dwt_max_level(n, wavelet.dec_len)
        if highest < 1:
            raise ConfigError(
                f"{field}: a signal of {n} samples is too short for wavelet {self.wavelet!r} "
                f"(filter length {wavelet.dec_len}); expected at least "
                f"{2 * (wavelet.dec_len - 1)} samples, or a shorter wavelet such as 'db2'"
            )
        if self.level is None:
            return min(highest, MAX_DEFAULT_LEVEL)
        if self.level > highest:
            raise ConfigError(
                f"{field}.level = {self.level}; expected 1 to {highest}, the largest level of "
                f"wavelet {self.wavelet!r} for a signal of {n} samples"
            )
        return self.level


def noise_sigma(
    x: ArrayLike, options: DenoiseOptions | None = None, field: str = "verify.measured"
) -> NDArray[np.float64]:
    """The noise σ :func:`wavelet_denoise` estimates for each column, shape (k,), x's unit.

    The median absolute finest detail coefficient over 0.6745 (Donoho and
    Johnstone), at the level and wavelet ``options`` give: what the threshold
    is scaled by, and what a report can state beside the deviations.
    """
    options = DenoiseOptions() if options is None else options
    options.validate(field)
    columns = _check_signal(x, field)
    columns = columns.reshape(columns.shape[0], -1)
    level = options.resolve_level(columns.shape[0], field)
    coefficients = pywt.wavedec(
        columns, options.wavelet, mode=options.signal_extension, level=level, axis=0
    )
    return _sigma(coefficients)


def _sigma(coefficients: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """σ per column from the finest detail coefficients (MAD / 0.6745), shape (k,)."""
    return np.asarray(np.median(np.abs(coefficients[-1]), axis=0) / _MAD_TO_SIGMA)


def wavelet_denoise(
    x: ArrayLike, options: DenoiseOptions | None = None, field: str = "verify.measured"
) -> NDArray[np.float64]:
    """Denoise a signal, or each column of a batch of signals, by wavelet shrinkage.

    Parameters
    ----------
    x : array_like, shape (n,) or (n, k)
        Samples, assumed evenly spaced in time (see :func:`spacing_note`);
        each column is denoised on its own, with its own noise estimate.
        Any unit (N for a drive log).
    options : DenoiseOptions, optional
        Wavelet, level, rule and mode; ``DenoiseOptions()`` (sym8, automatic
        level, universal soft threshold) when None.
    field : str, optional
        Configuration prefix named in error messages.

    Returns
    -------
    numpy.ndarray, shape of ``x``
        The denoised samples, in the unit of ``x``.

    Raises
    ------
    ConfigError
        If an option is invalid, the level does not fit n, ``x`` is not 1-D
        or 2-D, or a value is not finite (its sample named).
    """
    options = DenoiseOptions() if options is None else options
    options.validate(field)
    signal = _check_signal(x, field)
    columns = signal.reshape(signal.shape[0], -1)
    n = columns.shape[0]
    level = options.resolve_level(n, field)
    coefficients = pywt.wavedec(
        columns, options.wavelet, mode=options.signal_extension, level=level, axis=0
    )
    sigma = _sigma(coefficients)  # (k,)
    details = [
        _shrink(d, _threshold(d, sigma, options.rule, n), options.mode) for d in coefficients[1:]
    ]
    rebuilt = pywt.waverec(
        [coefficients[0], *details], options.wavelet, mode=options.signal_extension, axis=0
    )
    return np.asarray(rebuilt[:n], dtype=np.float64).reshape(signal.shape)


def spacing_note(t: ArrayLike, tolerance: float = SPACING_TOLERANCE) -> str | None:
    """A warning when the sample spacing is too uneven for the wavelet denoising.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, strictly increasing, s; n >= 2.
    tolerance : float, optional
        Largest accepted max |Δt − median Δt| / median Δt.

    Returns
    -------
    str or None
        A sentence naming the median spacing and the range of the steps when
        the spacing varies by more than ``tolerance``; None otherwise.
    """
    steps = np.diff(np.asarray(t, dtype=np.float64))
    median = float(np.median(steps))
    variation = float(np.max(np.abs(steps - median))) / median
    if variation <= tolerance:
        return None
    return (
        f"the log's sample spacing varies by up to {100 * variation:.3g} % of its median "
        f"{median:.6g} s (steps from {float(steps.min()):.6g} to {float(steps.max()):.6g} s); "
        f"the wavelet denoising treats the samples as evenly spaced "
        f"(tolerance {100 * tolerance:g} %)"
    )


def _check_wavelet(name: str, field: str) -> None:
    """Raise unless ``name`` is a discrete PyWavelets wavelet, suggesting near misses."""
    known = pywt.wavelist(kind="discrete")
    if isinstance(name, str) and name in known:
        return
    close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(map(repr, close))}? " if close else ""
    raise ConfigError(
        f"{field} = {name!r} is not a discrete wavelet; {hint}expected a name from "
        f"pywt.wavelist(kind='discrete') ({len(known)} of them), e.g. "
        f"{', '.join(_SHOWN_WAVELETS)}"
    )


def _check_choice(value: str, choices: tuple[str, ...], field: str) -> None:
    """Raise unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{field} = {value!r}; expected one of {', '.join(choices)}")


def _check_signal(x: ArrayLike, field: str) -> NDArray[np.float64]:
    """``x`` as a float64 array of shape (n,) or (n, k) with finite values."""
    try:
        signal = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{field}: the signal is not numeric ({error})") from error
    if signal.ndim not in (1, 2) or signal.shape[0] == 0:
        raise ConfigError(
            f"{field}: signal of shape {signal.shape}; expected (n,) or (n, k) with n > 0"
        )
    if not np.all(np.isfinite(signal)):
        where = np.argwhere(~np.isfinite(signal))[0]
        sample = ", ".join(str(int(i)) for i in where)
        raise ConfigError(
            f"{field}: the signal at sample ({sample}) is {float(signal[tuple(where)])!r}; "
            "expected finite values to denoise"
        )
    return signal


def _threshold(
    d: NDArray[np.float64], sigma: NDArray[np.float64], rule: str, n: int
) -> NDArray[np.float64]:
    """Threshold (k,) of one level's detail coefficients d (m, k) for noise σ (k,)."""
    if rule == "universal":
        return sigma * math.sqrt(2.0 * math.log(n))
    signal_sd = np.sqrt(np.maximum(np.mean(d**2, axis=0) - sigma**2, 0.0))
    kill = np.max(np.abs(d), axis=0)
    ratio = np.divide(sigma**2, signal_sd, out=kill.copy(), where=signal_sd > 0.0)
    return np.where(sigma > 0.0, ratio, 0.0)


def _shrink(
    d: NDArray[np.float64], threshold: NDArray[np.float64], mode: str
) -> NDArray[np.float64]:
    """Detail coefficients d (m, k) shrunk by a per-column threshold (k,)."""
    if mode == "soft":
        return np.sign(d) * np.maximum(np.abs(d) - threshold, 0.0)
    return np.where(np.abs(d) > threshold, d, 0.0)
