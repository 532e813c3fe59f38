"""Checks of the sampled inputs of the elastoplastic friction: t, v, N and the sub-steps.

One place for both integrators, the reference (:mod:`dynamics.friction`) and
the compiled one (:mod:`dynamics.friction_kernel`), so that a bad input gets
the same message whichever runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError

_F64 = NDArray[np.float64]


def checked_loads(N: ArrayLike, shape: tuple[int, ...]) -> _F64:
    """The normal loads broadcast to the velocities' shape, checked finite and ≥ 0.

    Parameters
    ----------
    N : array_like
        Normal loads, N, broadcastable to ``shape``.
    shape : tuple of int
        The sliding velocities' shape, (n,) or (n, m).

    Returns
    -------
    ndarray, shape ``shape``
        N as floats (a read-only broadcast view when ``N`` is smaller).

    Raises
    ------
    ConfigError
        For a shape that does not broadcast, a non-finite or a negative load.
    """
    N_arr = _broadcast_loads(N, shape)
    _check_loads(N_arr)
    return N_arr


def _broadcast_loads(N: ArrayLike, shape: tuple[int, ...]) -> _F64:
    try:
        return np.broadcast_to(np.asarray(N, float), shape)
    except ValueError:
        raise ConfigError(
            f"N has shape {np.shape(N)}: expected a shape broadcastable to v's {shape}"
        ) from None


def _check_loads(N_arr: _F64) -> None:
    if not np.all(np.isfinite(N_arr)):
        raise ConfigError("N has non-finite entries: expected finite values")
    if np.any(N_arr < 0.0):
        raise ConfigError(f"N has negative entries (min {N_arr.min()!r}): expected N >= 0")


def checked_inputs(
    t: ArrayLike, v: ArrayLike, N: ArrayLike, substeps: int
) -> tuple[_F64, _F64, _F64]:
    """Validate the inputs of an elastoplastic integration.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, strictly increasing.
    v : array_like, shape (n,) or (n, m)
        Sliding velocities, m/s.
    N : array_like
        Normal loads, N, broadcastable to v's shape.
    substeps : int
        Sub-steps per sample interval, ≥ 1.

    Returns
    -------
    h, v, N : ndarray
        The intervals (n − 1,), s; v and N as float arrays of v's shape.

    Raises
    ------
    ConfigError
        Naming the input and what is expected.
    """
    t_arr = np.asarray(t, float)
    v_arr = np.asarray(v, float)
    if t_arr.ndim != 1:
        raise ConfigError(f"t has shape {t_arr.shape}: expected a flat array of shape (n,)")
    n = t_arr.shape[0]
    if v_arr.ndim not in (1, 2) or v_arr.shape[0] != n:
        raise ConfigError(f"v has shape {v_arr.shape}: expected ({n},) or ({n}, m) to match t")
    N_arr = _broadcast_loads(N, v_arr.shape)
    if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
        raise ConfigError(f"substeps = {substeps!r}: expected an integer >= 1")
    for name, arr in (("t", t_arr), ("v", v_arr)):
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name} has non-finite entries: expected finite values")
    _check_loads(N_arr)
    h = np.diff(t_arr)
    if np.any(h <= 0.0):
        raise ConfigError("t is not strictly increasing: expected t[k+1] > t[k] for every k")
    return h, v_arr, N_arr
