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

from posture_align.errors import ConfigError
from verification.compare import SMALL_DRIVE_SHARE
from verification.denoise import DenoiseOptions, spacing_note, wavelet_denoise
from verification.lag import estimate_lag, series
from verification.log_checks import (
    check_scale,
    judged,
    suspect_channels,
    varying,
)
from verification.measured import MIN_ROWS, MeasuredLog

# estimate_lag is verification.lag's, named here as before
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


#: A log that covers less than this fraction of the model's time span is noted.
PARTIAL_COVERAGE = 0.9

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
    tm, ym = series(model_t, model_drive, f"{field}.model")
    k = len(log.actuators)
    if ym.shape[1] != k:
        raise ConfigError(
            f"{field}: the model has {ym.shape[1]} drive columns and the log {k} "
            f"({', '.join(log.actuators)}); expected the log's actuators in its order"
        )
    notes = [note for note in (spacing_note(log.t),) if note is not None]
    denoised = wavelet_denoise(log.drive, denoise, field)
    scale_notes, off_scale = check_scale(denoised, ym, log.actuators, field, log.unit)
    notes += scale_notes
    if time_offset is None:
        lag, suspect, said = _lag_without_suspects(
            log, denoised, tm, ym, max_lag, field, off_scale
        )
        notes += said
    else:
        lag = _check_offset(time_offset, field)
        notes.append(f"lag {lag:+.6g} s given by {field}.time_offset")
        suspect, why = _suspects(log, denoised, tm, ym, lag)
        notes += why
    suspect = suspect | off_scale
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
    off_scale: NDArray[np.bool_],
) -> tuple[float, NDArray[np.bool_], list[str]]:
    """The lag estimated on the channels that follow their model drive, those that do not, notes.

    The lag is estimated on the :func:`~verification.log_checks.judged`
    channels (a drive that carries almost nothing tells nothing of it; all
    channels where none is judged) but those ``off_scale`` (shape (k,):
    ten times off the model's, :func:`~verification.log_checks.check_scale`).
    The channels that do not follow their model drive there
    (:func:`~verification.log_checks.suspect_channels`) are left out and the
    lag estimated again, until the channels left out
    are those that do not follow at the lag found (three rounds at most). A
    first estimate refused (a dominant wrong channel can put the best lag on
    the bound of the search) is checked at lag 0: a channel found there is
    left out and the rest estimated; with none found the refusal stands.
    """
    judge = judged(ym) & ~off_scale  # a channel ten times off pulls the least squares off
    usable = judge if judge.any() else varying(ym)
    searched = f"estimated by least squares within ±{max_lag:g} s"

    def names(mask: NDArray[np.bool_]) -> str:
        return ", ".join(a for a, m in zip(log.actuators, mask, strict=True) if m)

    try:
        first = estimate_lag(log.t, denoised[:, usable], tm, ym[:, usable], max_lag, field=field)
        refused = None
    except ConfigError as exc:
        first, refused = 0.0, exc
    suspect, why = _suspects(log, denoised, tm, ym, first)
    if not (suspect & usable).any() or not (usable & ~suspect).any():
        if refused is not None:
            raise refused
        on = "" if usable.all() else f" on {names(usable)}"
        return first, suspect, [f"lag {first:+.6g} s {searched}{on}", *why]
    lag, excluded = first, suspect & usable
    for _ in range(3):
        kept = usable & ~excluded
        try:
            lag = estimate_lag(log.t, denoised[:, kept], tm, ym[:, kept], max_lag, field=field)
        except ConfigError as exc:
            if refused is not None:
                raise refused from None
            return first, suspect, [
                f"lag {first:+.6g} s {searched}: without {names(excluded)} it could not be "
                f"estimated ({exc})", *why
            ]
        suspect, why = _suspects(log, denoised, tm, ym, lag)
        now = suspect & usable
        if np.array_equal(now, excluded) or not (usable & ~now).any():
            break  # left out: exactly those that do not follow at this lag
        if not now.any():
            break  # every channel follows at this lag: the ones left out are named below
        excluded = now
    before = (
        "was refused: its best alignment on the bound of the search"
        if refused is not None
        else f"came out {first:+.6g} s"
    )
    said = [
        f"lag {lag:+.6g} s {searched} on {names(usable & ~excluded)}, without "
        f"{names(excluded)}, left out as not following their model drives (on all the "
        f"channels it {before})"
    ]
    fine = excluded & ~suspect
    if fine.any():  # left out at a biased lag, but they follow at this one
        what = "follows its model drive" if int(fine.sum()) == 1 else "follow their model drives"
        said.append(f"{names(fine)} {what} at this lag (left out of its estimate: not at the "
                    "lag found before it)")
    return lag, suspect, [*said, *why]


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


def _check_offset(time_offset: float, field: str) -> float:
    """``time_offset`` as a finite float, s."""
    ok = isinstance(time_offset, int | float) and not isinstance(time_offset, bool)
    if not (ok and math.isfinite(time_offset)):
        raise ConfigError(
            f"{field}.time_offset = {time_offset!r}; expected None (estimate the lag) or a "
            "finite number of s"
        )
    return float(time_offset)
