"""Checks of the point files before any fit, for ``posture-align align``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import ConfigError
from studies.wording import count

__all__ = ["SCALE_RATIO", "check_scale", "listed"]

Array = NDArray[np.float64]


def listed(names: Sequence[str], most: int = 12) -> str:
    """``P1, P2, … (20 in all)``: at most ``most`` names, and how many when cut."""
    shown = ", ".join(names[:most])
    return shown if len(names) <= most else f"{shown}, … ({len(names)} in all)"


#: The measured (or target) points' distances may differ from the nominal ones' by this
#: factor at most (their median ratio) before the files are refused as of other units.
SCALE_RATIO = 1.5


def check_scale(nominal: Array, other: Array, other_file: str, nominal_file: str) -> None:
    """Refuse points whose distances are not the nominal ones' (a file in mm, not m).

    A rigid part keeps its points' distances; the median ratio of the pairs'
    distances (other over nominal) far from 1 is a file in other units, which
    a fit would turn into outliers and a pose a kilometre away.

    Parameters
    ----------
    nominal, other : ndarray, shape (K, 3)
        The same points, by row: nominal (platform frame) and measured or
        target (global frame), m.
    other_file, nominal_file : str
        The files, for the message.

    Raises
    ------
    ConfigError
        Naming the ratio, the pairs it is over and the likely units.
    """
    i, j = np.triu_indices(nominal.shape[0], 1)
    d_nom = np.linalg.norm(nominal[i] - nominal[j], axis=1)
    d_other = np.linalg.norm(other[i] - other[j], axis=1)
    keep = d_nom > 1e-9
    if not keep.any():
        return
    ratio = float(np.median(d_other[keep] / d_nom[keep]))
    if 1.0 / SCALE_RATIO <= ratio <= SCALE_RATIO:
        return
    guess = (
        f"{other_file} in mm?" if 500 <= ratio <= 2000
        else f"{nominal_file} in mm?" if 5e-4 <= ratio <= 2e-3
        else "other units, or another part?"
    )
    raise ConfigError(
        f"align: the points of {other_file} lie {ratio:.4g} times as far apart as those of "
        f"{nominal_file} (median over {count(int(keep.sum()), 'pair')} of points): {guess}; "
        "both are expected in m"
    )
