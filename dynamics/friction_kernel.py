"""The elastoplastic bristle integration compiled with numba (MODEL.md §3).

The same backward-Euler scheme as the pure-Python reference in
:mod:`dynamics.friction` (``_elastoplastic_column`` and
``_backward_euler_step``: see that module's docstring), step for step and
operation for operation, for every axis of a motion in one compiled call.
The sub-step grid (``v``, ``h |v|``, ``|z_ss|``, ``z_ba`` at the end of every
sub-step) is computed by the reference's own numpy code, so only the
sequential loop is compiled. The kernel reproduces the reference to round-off;
``tests/dynamics/test_friction_kernel.py`` compares them.

This module imports numba (about 0.3 s), so it is itself imported only where a
stateful friction is integrated (:func:`dynamics.newton_euler.inverse_dynamics`),
never by a command that does not integrate one. The compiled code is cached
on disk (``cache=True``), so only the first run after a change of this file
compiles it; a process still pays about 0.3 s more at its first integration
(numba's set-up and the cache's load). The integration releases the GIL.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocation.kernels import njit_cached
from dynamics.friction import (
    _NARROW_ZONE,
    _NEGLIGIBLE_STATE,
    _ROOT_MAXITER,
    _ROOT_RTOL,
    FrictionParams,
    _checked_inputs,
    _start_rate,
    _substep_inputs,
)

__all__ = ["elastoplastic_forces"]

Array = NDArray[np.float64]


def _step(
    u_n: float,
    hv: float,
    Z: float,
    zb: float,
    rtol: float,
    narrow: float,
    negligible: float,
    maxiter: int,
) -> float:  # pragma: no cover - compiled; the reference's lines and order, see its docstring
    """``dynamics.friction._backward_euler_step`` with its constants as arguments."""
    c = u_n + hv
    smooth = Z > zb
    if (smooth and c <= zb) or (not smooth and c <= Z):
        return c
    u_sat = c * Z / (Z + hv)
    if u_sat >= Z:
        return u_sat
    if not smooth or Z - zb <= narrow * Z or Z < negligible:
        return Z
    lo, hi = zb, Z
    g_lo, g_hi = zb - c, Z + hv - c
    k = hv / Z
    width = Z - zb
    mid = 0.5 * (Z + zb)
    w = math.pi / width
    tol = rtol * Z
    u = lo - g_lo * (hi - lo) / (g_hi - g_lo)
    for _ in range(maxiter):
        theta = w * (u - mid)
        a = 0.5 * math.sin(theta) + 0.5
        g = u - c + k * a * u
        if g == 0.0:
            return u
        if g > 0.0:
            hi = u
        else:
            lo = u
        step = g / (1.0 + k * (a + 0.5 * w * math.cos(theta) * u))
        if abs(step) <= tol:
            return u - step
        u_new = u - step
        if not lo < u_new < hi:
            u_new = 0.5 * (lo + hi)
        if hi - lo <= tol:
            return u_new
        u = u_new
    return u


def _integrate(
    v: Array,
    hv: Array,
    Z: Array,
    zb: Array,
    h: Array,
    z0: Array,
    m: int,
    z: Array,
    zdot: Array,
    rtol: float,
    narrow: float,
    negligible: float,
    maxiter: int,
) -> None:  # pragma: no cover - compiled
    """Integrate every column; inputs shape (s, c), ``h`` (s,), outputs (n, c) from row 1.

    ``z`` and ``zdot`` get the state (m) and its backward difference (m/s) at
    the samples 1 … n-1; row 0 is the caller's.
    """
    for col in range(v.shape[1]):
        zi = z0[col]
        k = 1
        j = 0
        for i in range(v.shape[0]):
            z_start = zi
            vi = v[i, col]
            if vi > 0.0:
                zi = _step(
                    zi, hv[i, col], Z[i, col], zb[i, col], rtol, narrow, negligible, maxiter
                )
            elif vi < 0.0:
                zi = -_step(
                    -zi, hv[i, col], Z[i, col], zb[i, col], rtol, narrow, negligible, maxiter
                )
            j += 1
            if j == m:
                z[k, col] = zi
                zdot[k, col] = (zi - z_start) / h[i]
                k += 1
                j = 0


# compiled (and cached on disk where it can be) as the module loads; _integrate
# finds _step compiled at its own first call. It releases the GIL.
_step = njit_cached(_step)
_integrate = njit_cached(_integrate, nogil=True)


def _group_key(p: FrictionParams) -> tuple[float, ...]:
    """The parameters the sub-step grid depends on (not ``sigma1``, ``sigma2``, ``z0``)."""
    return (p.mu_c, p.F_c0, p.F_s, p.sigma0, p.v_s, p.j_s, p.k_ba)


def elastoplastic_forces(
    params: Sequence[FrictionParams],
    t: ArrayLike,
    v: ArrayLike,
    N: ArrayLike,
    substeps: int = 1,
) -> tuple[Array, Array]:
    """Elastoplastic friction of several axes along a sampled motion, compiled.

    Column ``j`` is :func:`dynamics.friction.elastoplastic_force` of
    ``params[j]`` on ``v[:, j]``, ``N[:, j]``, to round-off; all the columns
    are integrated in one compiled call. Columns whose parameters share the
    sub-step grid's (all but ``sigma1``, ``sigma2``, ``z0``) share its numpy
    evaluation.

    Parameters
    ----------
    params : sequence of FrictionParams
        Friction parameters of each axis, length c (the model field is not
        consulted).
    t : array_like
        Sample times, shape (n,), s, strictly increasing.
    v : array_like
        Axis velocities at the samples, shape (n, c), m/s.
    N : array_like
        Normal loads at the samples, N, >= 0, broadcastable to (n, c).
    substeps : int, optional
        Number of equal backward-Euler sub-steps per sample interval, >= 1.

    Returns
    -------
    F_fr : numpy.ndarray
        Friction forces ``sigma0 z + sigma1 dz/dt + sigma2 v``, shape (n, c), N.
    z : numpy.ndarray
        Bristle states at the samples, shape (n, c), m.

    Raises
    ------
    ConfigError
        As :func:`dynamics.friction.elastoplastic_force`.
    ValueError
        If ``v`` is not two-dimensional or ``params`` does not have one entry
        per column.
    """
    h, v_arr, N_arr = _checked_inputs(t, v, N, substeps)
    if v_arr.ndim != 2 or v_arr.shape[1] != len(params):
        raise ValueError(
            f"v has shape {v_arr.shape}: expected (n, {len(params)}), a column per parameter set"
        )
    n, c = v_arr.shape
    m = int(substeps)
    z = np.empty((n, c))
    zdot = np.empty((n, c))
    if n == 0 or c == 0:
        return z, zdot
    groups: dict[tuple[float, ...], list[int]] = {}
    for j, p in enumerate(params):
        groups.setdefault(_group_key(p), []).append(j)
    grids = [
        (cols, _substep_inputs(params[cols[0]], h, v_arr[:, cols], N_arr[:, cols], m))
        for cols in groups.values()
    ]
    if len(grids) == 1:  # the common case: one set of parameters for every column
        h_sub, v_sub, hv_sub, Z_sub, zb_sub = grids[0][1]
    else:
        h_sub = grids[0][1][0]
        v_sub, hv_sub, Z_sub, zb_sub = (np.empty(((n - 1) * m, c)) for _ in range(4))
        for cols, (_, *parts) in grids:
            for whole, part in zip((v_sub, hv_sub, Z_sub, zb_sub), parts, strict=True):
                whole[:, cols] = part
    z0 = np.array([p.z0 for p in params])
    _integrate(
        v_sub,
        hv_sub,
        Z_sub,
        zb_sub,
        h_sub,
        z0,
        m,
        z,
        zdot,
        _ROOT_RTOL,
        _NARROW_ZONE,
        _NEGLIGIBLE_STATE,
        _ROOT_MAXITER,
    )
    z[0] = z0
    zdot[0] = [
        _start_rate(p, float(v_arr[0, j]), float(N_arr[0, j])) for j, p in enumerate(params)
    ]
    sigma0, sigma1, sigma2 = np.array([(p.sigma0, p.sigma1, p.sigma2) for p in params]).T
    return sigma0 * z + sigma1 * zdot + sigma2 * v_arr, z
