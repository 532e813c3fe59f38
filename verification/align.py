"""Aligning a measured drive log with the model, and the deviation between them.

Time convention used throughout: the **lag** τ (s) is the delay of the log
behind the model,

    log(t) ≈ model(t − τ),

so τ > 0 when the log shows an event τ seconds after the model does. The log
sample taken at file time t is compared with the model at t − τ, and the
compared times reported are t − τ, on the model's time base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.signal import correlate, correlation_lags

from dynamics.trajectory import check_times
from posture_align.errors import ConfigError
from verification.compare import SMALL_DRIVE_SHARE
from verification.denoise import DenoiseOptions, spacing_note, wavelet_denoise
from verification.log_checks import CONSTANT_TOLERANCE, check_scale, suspect_channels, varying
from verification.measured import MIN_ROWS, MeasuredLog

__all__ = ["MeasuredComparison", "compare_measured", "estimate_lag"]



@dataclass(frozen=True, eq=False)
class MeasuredComparison:
    """A measured log against the model, after denoising and alignment.

    Attributes
    ----------
    actuators : tuple of str
        The k actuator names, in the column order of the arrays.
    lag : float
        Delay τ of the log behind the model, s (estimated, or the given
        ``time_offset``); see the module docstring.
    t : numpy.ndarray, shape (n,)
        Compared times on the model's time base (log file time − τ), s: the
        log samples that fall inside the model's time span.
    model : numpy.ndarray, shape (n, k)
        Model drive at ``t`` (cubic spline through the model's samples), N.
    raw : numpy.ndarray, shape (n, k)
        Logged drive as read, N.
    denoised : numpy.ndarray, shape (n, k)
        Logged drive after wavelet denoising, N.
    max_deviation : numpy.ndarray, shape (k,)
        max |denoised − model| over ``t``, N.
    max_deviation_pct : numpy.ndarray, shape (k,)
        ``max_deviation`` as a percentage of the actuator's peak |model| over
        ``t``; NaN for an actuator whose peak is zero or under 1 % of the
        largest actuator's (2x, a few N: read it in N).
    rms_deviation : numpy.ndarray, shape (k,)
        Root mean square of denoised − model over ``t``, N.
    notes : tuple of str
        Warnings and facts worth reporting (uneven sampling, samples dropped
        outside the model's span, how the lag was found, channels that do not
        follow their model drive and why).
    suspect : tuple of str
        The actuators whose log does not follow their model drive at the lag
        (:func:`verification.log_checks.suspect_channels`: a sign flipped,
        columns swapped, a loose fit); an estimated lag is that of the others.
    """

    actuators: tuple[str, ...]
    lag: float
    t: NDArray[np.float64]
    model: NDArray[np.float64]
    raw: NDArray[np.float64]
    denoised: NDArray[np.float64]
    max_deviation: NDArray[np.float64]
    max_deviation_pct: NDArray[np.float64]
    rms_deviation: NDArray[np.float64]
    notes: tuple[str, ...] = ()
    suspect: tuple[str, ...] = ()

    @property
    def deviation(self) -> NDArray[np.float64]:
        """Denoised log minus model, shape (n, k), N."""
        return self.denoised - self.model

    def summary(self) -> dict[str, Any]:
        """The figures of the comparison as plain JSON-serialisable values.

        Returns
        -------
        dict
            ``lag_s``, ``samples``, ``t_start_s``, ``t_stop_s``, and per
            actuator (dicts keyed by name) ``max_deviation_N``,
            ``max_deviation_pct``, ``rms_deviation_N``, ``p99_deviation_N``
            (the 99th percentile of |denoised − model|: what a few spikes
            the denoising keeps leave of the largest), ``t_max_deviation_s``
            (the model time of the largest), ``peak_model_N``;
            ``suspect_channels`` and ``notes`` as lists. A non-finite figure
            (the percentage of a zero model drive) is None.
        """
        peak = np.max(np.abs(self.model), axis=0)
        dev = np.abs(self.deviation)

        def per_actuator(values: NDArray[np.float64]) -> dict[str, float | None]:
            return {
                name: float(v) if math.isfinite(float(v)) else None
                for name, v in zip(self.actuators, values, strict=True)
            }

        return {
            "lag_s": float(self.lag),
            "samples": int(self.t.size),
            "t_start_s": float(self.t[0]),
            "t_stop_s": float(self.t[-1]),
            "actuators": list(self.actuators),
            "max_deviation_N": per_actuator(self.max_deviation),
            "max_deviation_pct": per_actuator(self.max_deviation_pct),
            "rms_deviation_N": per_actuator(self.rms_deviation),
            "p99_deviation_N": per_actuator(np.percentile(dev, 99.0, axis=0)),
            "t_max_deviation_s": per_actuator(self.t[np.argmax(dev, axis=0)]),
            "peak_model_N": per_actuator(peak),
            "suspect_channels": list(self.suspect),
            "notes": list(self.notes),
        }


def estimate_lag(
    t_log: ArrayLike,
    y_log: ArrayLike,
    t_model: ArrayLike,
    y_model: ArrayLike,
    max_lag: float,
    *,
    field: str = "verify.measured",
) -> float:
    """The delay of a log behind the model, by cross-correlation.

    Both series are resampled on a uniform grid over the overlap of their time
    spans, spacing h = the median step of ``t_log`` (the log linearly, the
    model by a cubic spline); each channel's mean over the grid is removed;
    the cross-correlation summed over channels, less the energies of the
    overlapping segments (so that neither the shrinking overlap nor noise
    biases it: equivalently, the mean squared difference of the two
    mean-removed segments is minimised), is maximised over the whole-sample
    lags with |τ| <= ``max_lag``; a parabola through the peak and its two
    neighbours gives the sub-sample lag. Channels are not normalised, so
    those that vary most (in N) weigh most.

    Parameters
    ----------
    t_log : array_like, shape (n,)
        Log times, strictly increasing, s.
    y_log : array_like, shape (n, k) or (n,)
        Logged drives (preferably denoised), N.
    t_model : array_like, shape (m,)
        Model times, strictly increasing, s.
    y_model : array_like, shape (m, k) or (m,)
        Model drives of the same k channels, N.
    max_lag : float
        Largest |τ| searched, s; at least h and under half the overlap.
    field : str, optional
        Configuration prefix named in error messages.

    Returns
    -------
    float
        τ in s such that log(t) ≈ model(t − τ): positive when the log is late.

    Raises
    ------
    ConfigError
        If the inputs are malformed, the spans do not overlap, ``max_lag`` is
        out of range, every model channel is constant over the overlap (the
        lag is not identifiable: set a fixed ``time_offset``), or the best lag
        lies on the bound ±``max_lag``.
    """
    tl, yl = _series(t_log, y_log, f"{field}.log")
    tm, ym = _series(t_model, y_model, f"{field}.model")
    if yl.shape[1] != ym.shape[1]:
        raise ConfigError(
            f"{field}: the log has {yl.shape[1]} channels and the model {ym.shape[1]}; "
            "expected the same actuators in both"
        )
    h = float(np.median(np.diff(tl)))
    coarse = _lag_once(tl, yl, tm, ym, h, max_lag, field)
    if abs(coarse) <= REFINE_STEPS * h:
        return coarse
    # far from 0, the lags searched cut the segments compared short: once the log is shifted
    # by the first estimate, the overlap is (nearly) all of it, and a second, small search
    # refines the estimate on it (the same accuracy whatever the clock offset)
    try:
        refined = coarse + _lag_once(tl - coarse, yl, tm, ym, h, REFINE_STEPS * h, field)
    except ConfigError:  # the shifted spans too short to refine on: the first estimate
        return coarse
    return refined if abs(refined) <= max_lag else coarse  # never beyond the range searched


#: A log that covers less than this fraction of the model's time span is noted.
PARTIAL_COVERAGE = 0.9

#: Grid steps of the second, refining search of :func:`estimate_lag` (a lag farther than
#: this from 0 is estimated again on the log shifted by it).
REFINE_STEPS = 4


def _lag_once(
    tl: NDArray[np.float64],
    yl: NDArray[np.float64],
    tm: NDArray[np.float64],
    ym: NDArray[np.float64],
    h: float,
    max_lag: float,
    field: str,
) -> float:
    """One cross-correlation search of :func:`estimate_lag` over |τ| <= ``max_lag``, s."""
    grid = _overlap_grid(tl, tm, h, field)
    steps = _lag_steps(max_lag, h, grid.size, field)
    a = np.column_stack([np.interp(grid, tl, yl[:, c]) for c in range(yl.shape[1])])
    b = CubicSpline(tm, ym, axis=0)(grid)
    _check_identifiable(b, grid, field)
    score, lags = _correlation(a - a.mean(axis=0), b - b.mean(axis=0), steps)
    best = int(np.argmax(score))
    if abs(int(lags[best])) == steps:
        raise ConfigError(
            f"{field}.max_lag = {max_lag!r} s: the best alignment lies on the bound "
            f"({float(lags[best]) * h:+.6g} s); expected a larger max_lag, or set a fixed "
            f"{field}.time_offset"
        )
    return (float(lags[best]) + _parabola_vertex(score[best - 1 : best + 2])) * h


def compare_measured(
    log: MeasuredLog,
    model_t: ArrayLike,
    model_drive: ArrayLike,
    *,
    denoise: DenoiseOptions,
    time_offset: float | None = None,
    max_lag: float = 1.0,
    field: str = "verify.measured",
) -> MeasuredComparison:
    """Compare a measured log with the model's drives.

    The log is denoised (:func:`verification.denoise.wavelet_denoise`, on
    all its samples), the lag τ estimated (:func:`estimate_lag`, on the
    denoised log) unless ``time_offset`` gives it, the log's times shifted to
    t − τ, the samples inside the model's time span kept, and the model
    interpolated at them by a cubic spline; the deviations are those of the
    *denoised* log from the model.

    Parameters
    ----------
    log : MeasuredLog
        The measured log, k actuators.
    model_t : array_like, shape (m,)
        Model times, strictly increasing, s.
    model_drive : array_like, shape (m, k)
        Model drives in the actuator order of ``log.actuators``, N.
    denoise : DenoiseOptions
        How to denoise the log.
    time_offset : float or None, optional
        The lag τ (s, log behind model) to use instead of estimating it.
    max_lag : float, optional
        Largest |τ| searched when estimating, s.
    field : str, optional
        Configuration prefix named in error messages.

    Returns
    -------
    MeasuredComparison
        The compared series and the deviations per actuator.

    Raises
    ------
    ConfigError
        If the model arrays do not match the log, an option is invalid, the
        lag cannot be estimated, or fewer than 8 log samples fall inside the
        model's time span once shifted (both spans named).
    """
    tm, ym = _series(model_t, model_drive, f"{field}.model")
    k = len(log.actuators)
    if ym.shape[1] != k:
        raise ConfigError(
            f"{field}: the model has {ym.shape[1]} drive columns and the log {k} "
            f"({', '.join(log.actuators)}); expected the log's actuators in its order"
        )
    notes = [note for note in (spacing_note(log.t),) if note is not None]
    denoised = wavelet_denoise(log.drive, denoise, field)
    notes += check_scale(denoised, ym, log.actuators, field, log.unit)
    if time_offset is None:
        lag, suspect, said = _lag_without_suspects(log, denoised, tm, ym, max_lag, field)
        notes += said
    else:
        lag = _check_offset(time_offset, field)
        notes.append(f"lag {lag:+.6g} s given by {field}.time_offset")
        suspect, why = _suspects(log, denoised, tm, ym, lag)
        notes += why
    shifted = log.t - lag
    # A round-off lag (an exact log) must not drop the end samples.
    slack = 1e-9 * float(np.median(np.diff(log.t)))
    inside = (shifted >= tm[0] - slack) & (shifted <= tm[-1] + slack)
    count = int(np.count_nonzero(inside))
    if count < MIN_ROWS:
        raise ConfigError(
            f"{field}: {count} log samples fall inside the model's span {tm[0]:g} to "
            f"{tm[-1]:g} s once shifted by the lag {lag:+.6g} s (log span {shifted[0]:g} to "
            f"{shifted[-1]:g} s on the model's time base); expected at least {MIN_ROWS}"
        )
    if count < log.n:
        notes.append(f"{log.n - count} of {log.n} log samples lie outside the model's span")
    t = shifted[inside]
    covered = (t[-1] - t[0]) / (tm[-1] - tm[0])
    if covered < PARTIAL_COVERAGE:
        notes.append(
            f"the log covers {t[0] + 0.0 if abs(t[0]) > 1e-9 else 0.0:.6g} to {t[-1]:.6g} s "
            f"of the model's {tm[0]:.6g} to "
            f"{tm[-1]:.6g} s ({100 * covered:.3g} %): the deviations are of that part only"
        )
    model = np.asarray(CubicSpline(tm, ym, axis=0)(t), dtype=np.float64)
    cmp = _comparison(log.actuators, lag, t, model, log.drive[inside], denoised[inside], notes)
    kept_out = tuple(a for a, s in zip(log.actuators, suspect, strict=True) if s)
    return replace(cmp, suspect=kept_out)


def _lag_without_suspects(
    log: MeasuredLog,
    denoised: NDArray[np.float64],
    tm: NDArray[np.float64],
    ym: NDArray[np.float64],
    max_lag: float,
    field: str,
) -> tuple[float, NDArray[np.bool_], list[str]]:
    """The lag estimated on the channels that follow their model drive, those that do not, notes.

    The lag on every channel first; the channels that do not follow their
    model drive there (:func:`~verification.log_checks.suspect_channels`) are
    left out and the lag estimated again, at most twice, a channel found at a
    new lag joining those left out. A first estimate refused (a dominant
    wrong channel can put the best lag on the bound of the search) is
    checked at lag 0: a channel found there is left out and the rest
    estimated; with none found the refusal stands.
    """
    moving = varying(ym)
    try:
        first, refused = estimate_lag(log.t, denoised, tm, ym, max_lag, field=field), None
    except ConfigError as exc:
        first, refused = 0.0, exc
    searched = f"estimated by least squares within ±{max_lag:g} s"
    suspect, why = _suspects(log, denoised, tm, ym, first)
    if not (suspect.any() and (~suspect & moving).any()):
        if refused is not None:
            raise refused
        return first, suspect, [f"lag {first:+.6g} s {searched}", *why]
    lag, excluded = first, suspect
    for _ in range(2):
        kept = ~excluded & moving
        try:
            lag = estimate_lag(log.t, denoised[:, kept], tm, ym[:, kept], max_lag, field=field)
        except ConfigError as exc:
            if refused is not None:
                raise refused from None
            return first, suspect, [
                f"lag {first:+.6g} s {searched} on all the channels: without those below "
                f"it could not be estimated ({exc})", *why
            ]
        suspect, why = _suspects(log, denoised, tm, ym, lag)
        if not (suspect & ~excluded & moving).any():  # nothing new at this lag
            break
        excluded = excluded | suspect
    names = ", ".join(a for a, s in zip(log.actuators, excluded, strict=True) if s)
    kept_names = ", ".join(a for a, k in zip(log.actuators, ~excluded & moving, strict=True) if k)
    before = (
        "was refused: its best alignment on the bound of the search"
        if refused is not None
        else f"came out {first:+.6g} s"
    )
    return lag, suspect, [
        f"lag {lag:+.6g} s {searched} on {kept_names}, without {names}, which do not follow "
        f"their model drives (on all the channels it {before})", *why
    ]


def _suspects(
    log: MeasuredLog,
    denoised: NDArray[np.float64],
    tm: NDArray[np.float64],
    ym: NDArray[np.float64],
    lag: float,
) -> tuple[NDArray[np.bool_], list[str]]:
    """:func:`~verification.log_checks.suspect_channels` on the log shifted by ``lag``, s."""
    shifted = log.t - lag
    inside = (shifted >= tm[0]) & (shifted <= tm[-1])
    if np.count_nonzero(inside) < MIN_ROWS:  # too little overlap: the caller says so
        return np.zeros(len(log.actuators), dtype=bool), []
    model = np.asarray(CubicSpline(tm, ym, axis=0)(shifted[inside]), dtype=np.float64)
    return suspect_channels(denoised[inside], model, log.actuators)


def _comparison(
    actuators: tuple[str, ...],
    lag: float,
    t: NDArray[np.float64],
    model: NDArray[np.float64],
    raw: NDArray[np.float64],
    denoised: NDArray[np.float64],
    notes: list[str],
) -> MeasuredComparison:
    """Build the comparison and its per-actuator figures from the compared series."""
    deviation = np.abs(denoised - model)
    peak = np.max(np.abs(model), axis=0)
    largest = np.max(deviation, axis=0)
    # As for the simulation: no % for an axis that carries almost nothing (2x).
    shown = (peak > 0.0) & (peak >= SMALL_DRIVE_SHARE * peak.max())
    pct = np.divide(100.0 * largest, peak, out=np.full_like(peak, np.nan), where=shown)
    return MeasuredComparison(
        actuators=actuators,
        lag=float(lag),
        t=t,
        model=model,
        raw=raw,
        denoised=denoised,
        max_deviation=largest,
        max_deviation_pct=pct,
        rms_deviation=np.sqrt(np.mean(deviation**2, axis=0)),
        notes=tuple(notes),
    )


def _series(
    t: ArrayLike, y: ArrayLike, field: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated times (n,) and values (n, k) of one series; 1-D values become (n, 1)."""
    times = check_times(t, f"{field}.t")
    values = np.asarray(y, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, np.newaxis]
    if values.ndim != 2 or values.shape[0] != times.size or values.shape[1] == 0:
        raise ConfigError(
            f"{field}: drives of shape {values.shape}; expected ({times.size}, k), one row "
            "per time"
        )
    if not np.all(np.isfinite(values)):
        row, column = (int(i) for i in np.argwhere(~np.isfinite(values))[0])
        raise ConfigError(
            f"{field}: drive at sample {row}, column {column} is "
            f"{float(values[row, column])!r}; expected finite values"
        )
    return times, values


def _overlap_grid(
    t_log: NDArray[np.float64], t_model: NDArray[np.float64], h: float, field: str
) -> NDArray[np.float64]:
    """Uniform grid of spacing h (s) over the overlap of the two time spans."""
    start, stop = max(t_log[0], t_model[0]), min(t_log[-1], t_model[-1])
    if stop <= start:
        def span(t: NDArray[np.float64]) -> str:  # digits enough to show its length
            digits = max(6, math.ceil(math.log10(max(abs(t[0]), abs(t[-1]), 1.0))) + 4)
            return f"{t[0]:.{digits}g} to {t[-1]:.{digits}g} s"

        far = " (a clock of another origin, such as Unix time?)" if abs(
            t_log[0] - t_model[0]
        ) > 1e6 else ""
        raise ConfigError(
            f"{field}: the log ({span(t_log)}) and the model ({span(t_model)}) do not "
            f"overlap in time{far}; expected overlapping spans, or set {field}.time_offset"
        )
    return start + h * np.arange(math.floor((stop - start) / h + 1e-9) + 1)


def _lag_steps(max_lag: float, h: float, n: int, field: str) -> int:
    """``max_lag`` in whole grid steps: at least 1 and under half the grid."""
    ok = isinstance(max_lag, int | float) and not isinstance(max_lag, bool)
    if not (ok and math.isfinite(max_lag) and max_lag > 0.0):
        raise ConfigError(f"{field}.max_lag = {max_lag!r}; expected a finite number of s > 0")
    steps = math.floor(max_lag / h + 1e-9)
    if steps < 1 or 2 * steps >= n:
        hint = (
            " (the log's spacing is larger than max_lag: is its time column in seconds?)"
            if steps < 1
            else ""
        )
        raise ConfigError(
            f"{field}.max_lag = {max_lag!r} s; expected at least the log's sample spacing "
            f"{h:.6g} s and under half the overlap of log and model ({(n - 1) * h / 2:.6g} s)"
            f"{hint}"
        )
    return steps


def _check_identifiable(b: NDArray[np.float64], grid: NDArray[np.float64], field: str) -> None:
    """Raise when every model channel (columns of b) is constant over the grid."""
    spread = np.std(b, axis=0)
    scale = np.maximum(np.max(np.abs(b), axis=0), np.finfo(np.float64).tiny)
    if np.all(spread <= CONSTANT_TOLERANCE * scale):
        raise ConfigError(
            f"{field}: the model's drives are constant over {grid[0]:g} to {grid[-1]:g} s, so "
            f"the lag between log and model cannot be identified; expected a varying motion, "
            f"or set a fixed {field}.time_offset (s)"
        )


def _correlation(
    a: NDArray[np.float64], b: NDArray[np.float64], steps: int
) -> tuple[NDArray[np.float64], NDArray[np.int_]]:
    """Channel-summed cross-correlation of a (n, k) against b (n, k), energy-corrected.

    For a whole-sample lag L the overlapping segments are a[i + L] and b[i];
    each channel's covariance cov and variances var_a, var_b are taken over
    them (each segment's own mean removed) and the entry is
    Σ_c (2 cov − var_a − var_b) = −Σ_c mean((a − ā) − (b − b̄))²: twice the
    cross-correlation summed over channels, less the energies of the two
    segments. Where those energies do not change with L this peaks where
    the cross-correlation does; where they do (a slow motion over a short
    window) the correction removes the bias the plain correlation would have,
    and it peaks (at 0) exactly at L = d when a[i] = b[i − d]. White noise in
    a adds the same amount at every L, so it biases nothing either. Returns
    the entries and the lags |L| <= ``steps``.
    """
    n = a.shape[0]
    lags = correlation_lags(n, n, mode="full")
    window = np.abs(lags) <= steps
    lags = lags[window]
    count = (n - np.abs(lags)).astype(np.float64)
    score = np.zeros(lags.size)
    for c in range(a.shape[1]):
        product = correlate(a[:, c], b[:, c], mode="full", method="fft")[window]
        sum_a, square_a = _segment_sums(a[:, c], lags, late=True)
        sum_b, square_b = _segment_sums(b[:, c], lags, late=False)
        cov = product / count - sum_a * sum_b / count**2
        var_a = square_a / count - (sum_a / count) ** 2
        var_b = square_b / count - (sum_b / count) ** 2
        score += 2.0 * cov - var_a - var_b
    return score, lags


def _segment_sums(
    x: NDArray[np.float64], lags: NDArray[np.int_], late: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sums of x and x² over the segment of x that overlaps at each lag.

    The segment is x[L:] for L >= 0 and x[:n + L] for L < 0 when ``late``
    (the series shifted by L), and x[:n - L] or x[-L:] otherwise.
    """
    n = x.size
    first = np.concatenate(([0.0], np.cumsum(x)))
    second = np.concatenate(([0.0], np.cumsum(x**2)))
    shift = lags if late else -lags
    start = np.maximum(shift, 0)
    stop = n + np.minimum(shift, 0)
    return first[stop] - first[start], second[stop] - second[start]


def _parabola_vertex(three: NDArray[np.float64]) -> float:
    """Offset (in samples, within ±0.5) of the vertex of the parabola through 3 points."""
    left, middle, right = (float(v) for v in three)
    curvature = left - 2.0 * middle + right
    if curvature >= 0.0:
        return 0.0
    return 0.5 * (left - right) / curvature


def _check_offset(time_offset: float, field: str) -> float:
    """``time_offset`` as a finite float, s."""
    ok = isinstance(time_offset, int | float) and not isinstance(time_offset, bool)
    if not (ok and math.isfinite(time_offset)):
        raise ConfigError(
            f"{field}.time_offset = {time_offset!r}; expected None (estimate the lag) or a "
            "finite number of s"
        )
    return float(time_offset)
