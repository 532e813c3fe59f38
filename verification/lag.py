"""The lag of a measured log behind the model, by least squares over whole-sample shifts.

Time convention (as :mod:`verification.align`): the lag τ (s) is the delay of
the log behind the model, log(t) ≈ model(t − τ); τ > 0 when the log shows an
event τ seconds after the model does.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.signal import correlate, correlation_lags

from dynamics.trajectory import check_times
from posture_align.errors import ConfigError
from verification.log_checks import CONSTANT_TOLERANCE

__all__ = ["REFINE_STEPS", "estimate_lag", "series"]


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
    tl, yl = series(t_log, y_log, f"{field}.log")
    tm, ym = series(t_model, y_model, f"{field}.model")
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


def series(
    t: ArrayLike, y: ArrayLike, field: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated times (n,) and values (n, k), N, of one series; 1-D values become (n, 1).

    Raises
    ------
    ConfigError
        For times not strictly increasing, values of another shape, or a value
        that is not finite (its sample and column named), under ``field``.
    """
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
