"""The elastoplastic bristle integration compiled with numba (MODEL.md §3).

The same backward-Euler scheme as the pure-Python reference in
:mod:`dynamics.friction` (``_elastoplastic_column`` and
``_backward_euler_step``: see that module's docstring), step for step and
operation for operation, for every axis of a motion in one compiled call.
The sub-step grid's velocity part (``v``, ``h |v|`` and the Stribeck
velocity factor at the end of every sub-step) is computed in numpy by the
reference's operations, once per motion (:class:`ElastoplasticMotion`); the
part the normal loads give (``|z_ss|``, ``z_ba``) is made by the same
expressions inside the compiled loop, at each call, as it reaches the sub-step.
The kernel reproduces the reference to round-off;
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
    _bristle_rate,
)
from dynamics.friction_inputs import checked_inputs, checked_loads

__all__ = ["ElastoplasticMotion", "elastoplastic_forces"]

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


def _integrate_loads(
    v: Array,
    hv: Array,
    E: Array,
    N: Array,
    frac: Array,
    curve: Array,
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
    the samples 1 … n-1; row 0 is the caller's. ``N`` (n, c) are the loads at
    the samples, N; ``frac`` (m,) the sub-steps' fractions of an interval;
    ``E`` (s, c) the Stribeck velocity factor at the sub-steps; ``curve``
    (5, c) each column's ``F_c0``, ``mu_c``, ``F_s``, ``k_ba`` and ``sigma0``.
    A sub-step's load, ``F_c``, ``|z_ss|`` and ``z_ba`` are the numpy
    expressions of :func:`dynamics.friction._substep_inputs`, operation for
    operation (the last sub-step's load the sample's own), made as the loop
    reaches the sub-step: the states are those of that grid made in numpy,
    bit for bit, without its arrays of (n - 1) m rows at every call.
    """
    for col in range(v.shape[1]):
        F_c0, mu_c, F_s, k_ba, sigma0 = (
            curve[0, col],
            curve[1, col],
            curve[2, col],
            curve[3, col],
            curve[4, col],
        )
        zi = z0[col]
        k = 1
        j = 0
        for i in range(v.shape[0]):
            z_start = zi
            vi = v[i, col]
            if vi != 0.0:
                a = N[k - 1, col]
                b = N[k, col]
                N_sub = b if j == m - 1 else a + frac[j] * (b - a)
                F_c = F_c0 + mu_c * N_sub
                Z = (F_c + (F_s - F_c) * E[i, col]) / sigma0
                zb = k_ba * (F_c0 + mu_c * N_sub) / sigma0
                if vi > 0.0:
                    zi = _step(zi, hv[i, col], Z, zb, rtol, narrow, negligible, maxiter)
                else:
                    zi = -_step(-zi, hv[i, col], Z, zb, rtol, narrow, negligible, maxiter)
            j += 1
            if j == m:
                z[k, col] = zi
                zdot[k, col] = (zi - z_start) / h[i]
                k += 1
                j = 0


# compiled (and cached on disk where it can be) as the module loads; _integrate_loads
# finds _step compiled at its own first call. It releases the GIL.
_step = njit_cached(_step)
_integrate_loads = njit_cached(_integrate_loads, nogil=True)


def _group_key(p: FrictionParams) -> tuple[float, ...]:
    """The parameters the sub-step grid depends on (not ``sigma1``, ``sigma2``, ``z0``)."""
    return (p.mu_c, p.F_c0, p.F_s, p.sigma0, p.v_s, p.j_s, p.k_ba)


class ElastoplasticMotion:
    """Elastoplastic friction of several axes along one sampled motion, for many normal loads.

    What depends on the motion alone (the checks of ``t`` and ``v``, the
    grouping of the axes, the sub-step velocities and slides and the
    Stribeck curve's velocity factor ``exp(-|v / v_s|^j_s)``) is computed
    once here; :meth:`forces` adds what the normal loads give and integrates.
    The friction fixed point of :func:`dynamics.newton_euler.inverse_dynamics`
    calls :meth:`forces` once per iteration on the same motion.

    Every array is the one :func:`dynamics.friction._substep_inputs` computes
    for the same axes, by the same numpy operations in the same order (the
    Stribeck curve ``F_c + (F_s - F_c) E`` with ``E`` computed once instead of
    at every call), so the results are those of
    :func:`elastoplastic_forces` before this split, bit for bit.

    Parameters
    ----------
    params : sequence of FrictionParams
        Friction parameters of each axis, length c (the model field is not
        consulted).
    t : array_like
        Sample times, shape (n,), s, strictly increasing.
    v : array_like
        Axis velocities at the samples, shape (n, c), m/s.
    substeps : int, optional
        Number of equal backward-Euler sub-steps per sample interval, >= 1.

    Raises
    ------
    ConfigError
        As :func:`dynamics.friction.elastoplastic_force`, for ``t``, ``v``
        and ``substeps``.
    ValueError
        If ``v`` is not two-dimensional or ``params`` does not have one entry
        per column.
    """

    def __init__(
        self, params: Sequence[FrictionParams], t: ArrayLike, v: ArrayLike, substeps: int = 1
    ) -> None:
        h, v_arr, _ = checked_inputs(t, v, 0.0, substeps)
        if v_arr.ndim != 2 or v_arr.shape[1] != len(params):
            raise ValueError(
                f"v has shape {v_arr.shape}: expected (n, {len(params)}), "
                "a column per parameter set"
            )
        self.params = list(params)
        self.v = v_arr
        self.m = m = int(substeps)
        n, c = v_arr.shape
        groups: dict[tuple[float, ...], list[int]] = {}
        for j, p in enumerate(params):
            groups.setdefault(_group_key(p), []).append(j)
        self._groups: list[tuple[list[int], FrictionParams, Array, Array, Array]] = []
        if n == 0 or c == 0:
            return
        # as _substep_inputs: a sub-step axis after the first, the last sub-step
        # exactly at the sample; h_sub, v_sub and h_sub |v_sub| are the motion's
        col = (slice(None), None, slice(None))
        self._frac = (np.arange(1, m + 1) / m).reshape((1, m, 1))
        self.h_sub = np.repeat(h / m, m)
        for cols in groups.values():
            p, v_g = params[cols[0]], v_arr[:, cols]
            v_sub = v_g[:-1][col] + self._frac * np.diff(v_g, axis=0)[col]
            v_sub[:, -1] = v_g[1:]
            v_sub = v_sub.reshape((-1, len(cols)))
            hv_sub = self.h_sub.reshape((-1, 1)) * np.abs(v_sub)
            E_sub = np.exp(-(np.abs(v_sub / p.v_s) ** p.j_s))  # stribeck's velocity factor
            self._groups.append((cols, p, v_sub, hv_sub, E_sub))
        if len(self._groups) == 1:
            self._v_sub, self._hv_sub, self._E_sub = self._groups[0][2:]
        else:
            shape = ((n - 1) * m, c)
            self._v_sub, self._hv_sub, self._E_sub = (np.empty(shape) for _ in range(3))
            for cols, _, v_sub, hv_sub, E_sub in self._groups:
                self._v_sub[:, cols], self._hv_sub[:, cols] = v_sub, hv_sub
                self._E_sub[:, cols] = E_sub
        # each column's Stribeck curve and bristle-zone constants, for the kernel
        self._curve = np.array([(p.F_c0, p.mu_c, p.F_s, p.k_ba, p.sigma0) for p in params]).T
        self._frac_flat = np.ascontiguousarray(self._frac.ravel())
        self._z0 = np.array([p.z0 for p in params])
        sigmas = np.array([(p.sigma0, p.sigma1, p.sigma2) for p in params]).T
        self._sigma0, self._sigma1, self._sigma2 = sigmas
        self._viscous = self._sigma2 * v_arr
        # the start rate's Stribeck factor at v[0] (as _start_rate computes it)
        self._start = [
            None
            if float(v_arr[0, j]) == 0.0
            else float(np.exp(-(np.abs(np.asarray(float(v_arr[0, j])) / p.v_s) ** p.j_s)))
            for j, p in enumerate(params)
        ]

    def forces(self, N: ArrayLike) -> tuple[Array, Array]:
        """Friction forces and bristle states at the normal loads ``N``.

        Parameters
        ----------
        N : array_like
            Normal loads at the samples, N, >= 0, broadcastable to (n, c).

        Returns
        -------
        F_fr : numpy.ndarray
            Friction forces ``sigma0 z + sigma1 dz/dt + sigma2 v``, shape (n, c), N.
        z : numpy.ndarray
            Bristle states at the samples, shape (n, c), m.

        Raises
        ------
        ConfigError
            If ``N`` has non-finite or negative entries or does not broadcast.
        """
        v_arr, m = self.v, self.m
        N_arr = checked_loads(N, v_arr.shape)
        n, c = v_arr.shape
        z = np.empty((n, c))
        zdot = np.empty((n, c))
        if n == 0 or c == 0:
            return z, zdot
        _integrate_loads(  # the sub-steps' |z_ss| and z_ba made from N in the loop
            self._v_sub,
            self._hv_sub,
            self._E_sub,
            np.ascontiguousarray(N_arr, dtype=float),
            self._frac_flat,
            self._curve,
            self.h_sub,
            self._z0,
            m,
            z,
            zdot,
            _ROOT_RTOL,
            _NARROW_ZONE,
            _NEGLIGIBLE_STATE,
            _ROOT_MAXITER,
        )
        z[0] = self._z0
        zdot[0] = [
            0.0 if e is None else _start_rate_from(p, float(v_arr[0, j]), float(N_arr[0, j]), e)
            for j, (p, e) in enumerate(zip(self.params, self._start, strict=True))
        ]
        return self._sigma0 * z + self._sigma1 * zdot + self._viscous, z


def _start_rate_from(p: FrictionParams, v0: float, N0: float, e0: float) -> float:
    """:func:`dynamics.friction._start_rate` at v0 != 0 from its Stribeck factor ``e0``."""
    F_c = p.F_c0 + p.mu_c * N0
    Z = (F_c + (p.F_s - F_c) * e0) / p.sigma0
    zb = p.k_ba * (p.F_c0 + p.mu_c * N0) / p.sigma0
    return _bristle_rate(p.z0, v0, Z, zb)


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
    evaluation. :class:`ElastoplasticMotion` keeps the motion's part for
    further normal loads.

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
    return ElastoplasticMotion(params, t, v, substeps).forces(N)
