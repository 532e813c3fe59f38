"""Checks of a measured log's channels against the model: their unit, sign and order.

A log in kN, a current read as newtons, one channel's sign flipped, two
columns swapped: each still reads as numbers, and the comparison would go on
to a lag and deviations that mean nothing. Worse, the lag is estimated on all
the channels together, so one wrong channel shifts the lag of every other and
makes good channels look off. These checks name such a channel, and
:func:`verification.align.compare_measured` estimates the lag without it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import ConfigError
from verification.compare import SMALL_DRIVE_SHARE

__all__ = [
    "CONSISTENT_CORRELATION", "CONSTANT_TOLERANCE", "LOADED_SHARE", "SCALE_SLIP",
    "SWAP_CORRELATION", "SWAP_MARGIN", "channel_correlations", "check_scale", "judged",
    "suspect_channels", "varying",
]

Array = NDArray[np.float64]

#: A model channel whose standard deviation is at most this fraction of its largest
#: magnitude is taken as constant: it carries no information on the lag or the sign.
CONSTANT_TOLERANCE = 1e-6
#: A channel whose peak |drive| is this many times the model's, or this many times
#: smaller, is in another unit (or another channel): 10 is far beyond any model error.
SCALE_SLIP = 10.0
#: A channel whose correlation with its own model drive is below this is left out of the
#: lag estimate (at or below its negative: a sign flipped).
CONSISTENT_CORRELATION = 0.5
#: A channel that follows another actuator's model drive with at least this correlation,
#: and more closely than its own by :data:`SWAP_MARGIN`, looks swapped with it.
SWAP_CORRELATION = 0.9
SWAP_MARGIN = 0.05
#: A channel whose model drive carries almost nothing but whose log peaks at this share of
#: the largest model drive holds another actuator's load (a column swapped).
LOADED_SHARE = 0.1


def check_scale(
    log_drive: Array,
    model_drive: Array,
    actuators: tuple[str, ...],
    field: str,
    unit: str = "N",
) -> tuple[list[str], NDArray[np.bool_]]:
    """Refuse a log whose drives are all ten times off the model's; note single channels.

    Parameters
    ----------
    log_drive : ndarray, shape (n, k)
        The logged (denoised) drives, N.
    model_drive : ndarray, shape (m, k)
        The model's drives, N.
    actuators : tuple of str
        The k actuator names.
    field : str
        The configuration prefix, for messages.
    unit : {"N", "A"}, optional
        What the log's columns held (``A``: currents, already multiplied by
        the force constants): the advice differs.

    Returns
    -------
    notes : list of str
        A note per channel whose peak |drive| is :data:`SCALE_SLIP` times the
        model's or smaller by as much, when not every channel is.
    off : ndarray of bool, shape (k,)
        Those channels: their scale alone would pull a least-squares lag off,
        so the lag is estimated without them.

    Raises
    ------
    ConfigError
        When every channel that carries a share of the load (its model peak at
        least :data:`~verification.compare.SMALL_DRIVE_SHARE` of the largest)
        is off by that much the same way: a log in another unit. The lag
        search would find nothing on it but the bound of its range.
    """
    p_log = np.max(np.abs(log_drive), axis=0)
    p_model = np.max(np.abs(model_drive), axis=0)
    carries = (p_model > 0.0) & (p_model >= SMALL_DRIVE_SHARE * p_model.max(initial=0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = p_log / p_model
    low, high = carries & (ratio < 1.0 / SCALE_SLIP), carries & (ratio > SCALE_SLIP)
    peaks = ", ".join(
        f"{name} {p_log[i]:.4g} against {p_model[i]:.4g} N"
        for i, name in enumerate(actuators) if carries[i]
    )
    unit_read = unit
    for off, unit in ((low, "kN"), (high, "mN")):
        if carries.any() and np.array_equal(off, carries):
            times = float(np.median(ratio[carries]))
            advice = (
                f"check {field}.force_constant (N/A): the currents times them should be the "
                "drives in N"
                if unit_read == "A"
                else f"expected newtons: in {unit}, or motor currents (set {field}.unit = 'A' "
                "with force_constant)?"
            )
            raise ConfigError(
                f"{field}: the log's drives are {times:.3g} times the model's (peaks {peaks}); "
                + advice
            )
    return [
        f"{name}: the log's peak |drive| {p_log[i]:.4g} N is {ratio[i]:.3g} times the "
        f"model's {p_model[i]:.4g} N: another unit, or another actuator's column?"
        for i, name in enumerate(actuators) if low[i] or high[i]
    ], np.asarray(low | high)


def judged(model_drive: Array) -> NDArray[np.bool_]:
    """The channels whose shape tells sign, order and lag, shape (k,).

    Those whose model drive varies (:func:`varying`) and carries a share of
    the load: its peak at least
    :data:`~verification.compare.SMALL_DRIVE_SHARE` of the largest.
    """
    peak = np.max(np.abs(model_drive), axis=0)
    return np.asarray(varying(model_drive) & (peak >= SMALL_DRIVE_SHARE * peak.max(initial=0.0)))


def varying(model_drive: Array) -> NDArray[np.bool_]:
    """Which model channels vary, shape (k,): std above :data:`CONSTANT_TOLERANCE` of the peak."""
    spread = np.std(model_drive, axis=0)
    scale = np.max(np.abs(model_drive), axis=0)
    return np.asarray((spread > CONSTANT_TOLERANCE * scale) & (scale > 0.0))


def channel_correlations(log_drive: Array, model_drive: Array) -> Array:
    """Pearson correlations of every log channel with every model channel, shape (k, k).

    Entry (i, j) correlates log channel i with model channel j over the same
    samples (both shape (n, k)); NaN where either is constant.
    """
    a = log_drive - log_drive.mean(axis=0)
    b = model_drive - model_drive.mean(axis=0)
    norm_a, norm_b = np.linalg.norm(a, axis=0), np.linalg.norm(b, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a.T @ b) / np.outer(norm_a, norm_b)
    out[~np.isfinite(out)] = np.nan
    return np.asarray(out)


def suspect_channels(
    log_drive: Array, model_drive: Array, actuators: tuple[str, ...]
) -> tuple[NDArray[np.bool_], list[str]]:
    """The channels that do not follow their own model drive, and why, on aligned samples.

    Parameters
    ----------
    log_drive, model_drive : ndarray, shape (n, k)
        The (denoised) log and the model at the same times, N.
    actuators : tuple of str
        The k names.

    Returns
    -------
    suspect : ndarray of bool, shape (k,)
        Of the :func:`judged` channels: those that follow another actuator's
        model drive better (:data:`SWAP_CORRELATION`, :data:`SWAP_MARGIN`:
        columns swapped), whose log correlates with their own at or below
        −:data:`CONSISTENT_CORRELATION` (a sign flipped when the level flipped
        too; else a log that varies against the model, at its level or
        another), or below :data:`CONSISTENT_CORRELATION` (a loose fit). Of
        the channels whose model carries almost nothing: those whose log
        peaks at :data:`LOADED_SHARE` of the largest model drive (another
        actuator's column).
    notes : list of str
        One line per suspect channel, naming it, the correlation and the guess.
    """
    k = len(actuators)
    peak = np.max(np.abs(model_drive), axis=0)
    largest = float(peak.max(initial=0.0))
    judge = judged(model_drive)
    C = channel_correlations(log_drive, model_drive)
    log_peak = np.max(np.abs(log_drive), axis=0)
    mean_log, mean_model = log_drive.mean(axis=0), model_drive.mean(axis=0)
    spread = np.std(model_drive, axis=0)
    suspect = np.zeros(k, dtype=bool)
    notes = []
    for i in range(k):
        name = actuators[i]
        if peak[i] < SMALL_DRIVE_SHARE * largest:
            # the model says it carries almost nothing (2x, a few N): its shape is drowned by
            # sensor noise and tells nothing, but a log that carries a share of the load does
            if log_peak[i] >= LOADED_SHARE * largest:
                notes.append(f"{name}: the log peaks at {log_peak[i]:.4g} N where its model "
                             f"drive carries under {100 * SMALL_DRIVE_SHARE:g} % of the "
                             f"largest ({peak[i]:.4g} against {largest:.4g} N): another "
                             "actuator's column?")
                suspect[i] = True
            continue
        r = float(C[i, i])
        if not judge[i] or not np.isfinite(r):
            continue  # a constant model or log: nothing to correlate; its deviations say so
        others = [j for j in np.flatnonzero(judge) if j != i and np.isfinite(C[i, j])]
        j = max(others, key=lambda j: C[i, j]) if others else None
        near = max(3.0 * spread[i], 0.1 * abs(mean_model[i]))  # a level "about" another
        if j is not None and C[i, j] >= SWAP_CORRELATION and C[i, j] > r + SWAP_MARGIN:
            notes.append(f"{name} follows the model's {actuators[j]} (r = "
                         f"{float(C[i, j]):.3f}) more closely than its own (r = {r:.3f}): "
                         "columns swapped?")
        elif r <= -CONSISTENT_CORRELATION:
            # a sign flipped flips the level too (where the model's stands clear of 0)
            if abs(mean_model[i]) <= 3.0 * spread[i] or abs(mean_log[i] + mean_model[i]) <= near:
                notes.append(f"{name} correlates with its model drive at r = {r:.3f}: its "
                             "sign flipped in the log?")
            elif abs(mean_log[i] - mean_model[i]) <= near:
                notes.append(f"{name} varies against its model drive (r = {r:.3f}) about the "
                             f"right level ({mean_log[i]:.6g} N against {mean_model[i]:.6g} N)")
            else:
                notes.append(f"{name} runs against its model drive (r = {r:.3f}) at another "
                             f"level ({mean_log[i]:.6g} N against {mean_model[i]:.6g} N)")
        elif r < CONSISTENT_CORRELATION:
            notes.append(f"{name} follows its model drive only loosely (r = {r:.3f})")
        else:
            continue
        suspect[i] = True
    return suspect, notes
