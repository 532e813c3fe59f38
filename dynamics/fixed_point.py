"""The next iterate of the friction fixed point: φ of the last, or a secant step on an oscillation.

The inverse dynamics iterates friction → joint forces → normal loads →
friction (:func:`dynamics.newton_euler.inverse_dynamics`). With a plain
allocation the map contracts by about 1e-3 per iteration; with a limit-aware
one at a bound it can oscillate: the drive held at its bound hands the load
to another, whose friction hands it back, each iteration reversing the last
by nearly all of it. :func:`relaxed` takes the secant step there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["OSCILLATION", "relaxed"]

Array = NDArray[np.float64]

#: A step of the friction fixed point that reverses the last one by more than this share
#: of its size is a slow oscillation, relaxed (:func:`relaxed`).
OSCILLATION = 0.5


def relaxed(
    friction: Array, new: Array, step: Array, last: Array | None, open_: NDArray[np.bool_]
) -> tuple[Array, Array]:
    """The next iterate of the friction fixed point, and the step to compare the next with.

    The iterate is ``new`` = φ(friction), but at a sample whose step reverses
    the last one by more than :data:`OSCILLATION` of it — a limit-aware
    allocation trading load between two drives, the map's slowest mode an
    eigenvalue λ near −1 (0.99 per iteration: 50 iterations leave 0.24 N) —
    friction + ω step with ω = 1 / (1 − λ̂), λ̂ the step's projection on the
    last: the secant step, which removes such a mode at once. The fixed
    point is the same (a step of 0 stays 0); a sample that converges
    without oscillating, as every sample of a plain allocation does, is
    iterated as before, bit for bit.

    Parameters
    ----------
    friction, new : ndarray, shape (n, n_joints)
        This iterate and φ of it, N (views of rows, the samples last).
    step : ndarray, shape (n_joints, n)
        ``new − friction`` as rows, N.
    last : ndarray, shape (n_joints, n), or None
        The previous iteration's step, N.
    open_ : ndarray of bool, shape (n,)
        Samples not converged yet.

    Returns
    -------
    tuple of ndarray
        The next iterate (n, n_joints) and ``step``.
    """
    if last is None:
        return new, step
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.einsum("jn,jn->n", step, last) / np.einsum("jn,jn->n", last, last)
    slow = open_ & (ratio < -OSCILLATION)
    if not np.any(slow):
        return new, step
    rows = np.array(new.T)  # a copy, the samples last
    omega = 1.0 / (1.0 - ratio[slow])  # in (0, 2/3)
    rows[:, slow] = friction.T[:, slow] + omega * step[:, slow]
    return rows.T, step
