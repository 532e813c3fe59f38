"""Friction in the guides of the positioners (MODEL.md §3).

Three models per axis, chosen by :class:`FrictionModel`:

``none``
    No friction.
``coulomb``
    Memoryless: ``F_fr = (F_c0 + mu_c N) sgn(v) + sigma2 v``.
``elastoplastic``
    Dupont, Hayward, Armstrong and Altpeter (2002), with a bristle state ``z``
    (average bristle deflection, m) per axis::

        F_c     = F_c0 + mu_c N
        F_ss(v) = F_c + (F_s - F_c) exp(-|v / v_s|^j_s)          (Stribeck curve)
        z_ss(v) = sgn(v) F_ss(v) / sigma0,   z_ba = k_ba F_c / sigma0
        dz/dt   = v (1 - alpha(z, v) z / z_ss(v))
        F_fr    = sigma0 z + sigma1 dz/dt + sigma2 v

    with ``alpha = 0`` for ``|z| <= z_ba`` or ``sgn(z) != sgn(v)``,
    ``alpha = 1`` for ``|z| >= |z_ss|`` and a half sine in between. The signed
    ``z_ss`` is the Departure of MODEL.md from the paper's Eqs. 24-25.

``F_c`` includes the constant part ``F_c0`` so that both models share one
Coulomb level; MODEL.md writes ``F_c = mu_c N``, which is the same thing for
the default ``F_c0 = 0``.

The normal load ``N`` is computed by the dynamics module from the transmitted
force; :class:`NormalLoad` only records which norm an axis uses.

Integration of the bristle state
--------------------------------
The ODE is stiff (``sigma0 / F_s`` gives a bristle length of about 2e-5 m,
crossed in about 1e-3 s at 0.02 m/s, against sample steps of 1e-2 s). It is
integrated by backward Euler, which is L-stable and, for this right-hand side,
monotone: with ``u = sgn(v) z`` the step equation is

    g(u) = u - u_n - h |v| (1 - phi(u)) = 0 ,   phi(u) = alpha(u) u / |z_ss|

and ``phi`` is non-decreasing, so ``g`` is strictly increasing with slope at
least 1 and has exactly one root. Outside the transition zone the root is in
closed form; inside it is found by Newton's method safeguarded by bisection on
a bracket. The state therefore never leaves ``[-max |z_ss|, max |z_ss|]``
(given a start inside it), never oscillates, and converges at first order as
the step is halved.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dynamics.friction_inputs import checked_inputs
from posture_align.errors import ConfigError

__all__ = [
    "FrictionModel",
    "FrictionParams",
    "NormalLoad",
    "coulomb_force",
    "default_normal_load",
    "elastoplastic_force",
    "friction_force",
    "is_stateful",
    "stribeck",
]

_E = TypeVar("_E", bound=StrEnum)
_F64 = NDArray[np.float64]

# Relative tolerance of the scalar root solve of one backward-Euler step.
_ROOT_RTOL = 1e-15
# A transition zone narrower than this fraction of |z_ss| is treated as a step,
# which changes the state by less than the zone width (and keeps pi / width finite).
_NARROW_ZONE = 1e-12
# A bristle state below this (m) is zero for every purpose; below it the step
# equation's coefficients h|v| / |z_ss| could overflow (F_ss underflows to 0
# when F_c = 0 and |v| >> v_s).
_NEGLIGIBLE_STATE = 1e-280
# A bound on safeguarded Newton iterations; bisection alone needs about 60.
_ROOT_MAXITER = 200


class FrictionModel(StrEnum):
    """Friction model of one axis."""

    NONE = "none"
    COULOMB = "coulomb"
    ELASTOPLASTIC = "elastoplastic"


class NormalLoad(StrEnum):
    """How the normal load ``N`` on an axis's guide is formed (MODEL.md §3, §8).

    ``EUCLIDEAN``: Euclidean norm of the transmitted force across the axis
    (rods, paper Eq. 57). ``SUM_ABS``: sum of the absolute values of the
    transmitted force along the two other global axes (carriages, paper
    Eqs. 24, 68).

    On any stack (MODEL.md §8) "across" is across the axis's own direction
    (:func:`dynamics.newton_euler.normal_loads`). The norm is a per-axis
    setting whose default follows the axis's role, not its direction
    (:func:`default_normal_load`): the top axis carries the rod, a round rod
    in a bushing whose contact force is the magnitude of the lateral load
    (``EUCLIDEAN``); every axis below it is a carriage on a linear guide whose
    two rail pairs each carry one of the two components (``SUM_ABS``). On the
    paper's machine and the presets the top axis is the only z axis, so by
    role and by direction agree there.
    """

    EUCLIDEAN = "euclidean"
    SUM_ABS = "sum_abs"


def default_normal_load(rod: bool) -> NormalLoad:
    """The normal-load norm of an axis by its role in the stack (:class:`NormalLoad`).

    Parameters
    ----------
    rod : bool
        True for the top axis of a positioner's stack (the one that moves the
        rod), whatever its direction; False for a carriage below it.

    Returns
    -------
    NormalLoad
        ``EUCLIDEAN`` for a rod (paper Eq. 57), ``SUM_ABS`` for a carriage
        (paper Eqs. 24, 68).
    """
    return NormalLoad.EUCLIDEAN if rod else NormalLoad.SUM_ABS


# field name -> (lower bound, lower bound included); every field must be finite.
_BOUNDS: dict[str, tuple[float, bool]] = {
    "mu_c": (0.0, True),
    "F_c0": (0.0, True),
    "F_s": (0.0, True),
    "sigma0": (0.0, False),
    "sigma1": (0.0, True),
    "sigma2": (0.0, True),
    "v_s": (0.0, False),
    "j_s": (0.0, False),
}


@dataclass(frozen=True)
class FrictionParams:
    """Friction parameters of one axis (MODEL.md §3).

    Parameters
    ----------
    model : FrictionModel
        Which model applies. A plain string (``"coulomb"``) is accepted.
    mu_c : float
        Coulomb friction coefficient, -. ``F_c = F_c0 + mu_c N``.
    F_c0 : float
        Load-independent part of the Coulomb force, N.
    F_s : float
        Static (breakaway) friction force, N; the Stribeck curve's value at
        ``v = 0``. Must be positive for ``elastoplastic``.
    sigma0 : float
        Bristle stiffness, N/m. Positive.
    sigma1 : float
        Bristle damping, N·s/m.
    sigma2 : float
        Viscous friction coefficient, N·s/m.
    v_s : float
        Stribeck velocity, m/s. Positive.
    j_s : float
        Stribeck exponent, -. Positive.
    k_ba : float
        Breakaway ratio ``z_ba / (F_c / sigma0)``, -, in the open interval (0, 1).
    normal : NormalLoad
        Which norm of the transmitted force forms ``N``. A plain string is
        accepted.
    z0 : float
        Initial bristle state at the first sample, m.

    Raises
    ------
    ConfigError
        On construction, for any value outside its range (see
        :meth:`validate`).
    """

    model: FrictionModel = FrictionModel.NONE
    mu_c: float = 0.005
    F_c0: float = 0.0
    F_s: float = 20.0
    sigma0: float = 1e6
    sigma1: float = 1e3
    sigma2: float = 50.0
    v_s: float = 1e-3
    j_s: float = 2.0
    k_ba: float = 0.7
    normal: NormalLoad = NormalLoad.SUM_ABS
    z0: float = 0.0

    def __post_init__(self) -> None:
        self.validate("friction")

    def validate(self, field: str) -> None:
        """Check every value and normalise enums and numbers in place.

        Parameters
        ----------
        field : str
            Name of this parameter set in the configuration (for example
            ``"axes.3x.friction"``); error messages name ``<field>.<name>``.

        Raises
        ------
        ConfigError
            For an unknown model or normal-load name, a non-numeric or
            non-finite value, a negative value, ``sigma0 <= 0``, ``v_s <= 0``,
            ``j_s <= 0``, ``k_ba`` outside (0, 1), or ``F_s <= 0`` with the
            elastoplastic model. The message names the field, the value and
            the expectation.
        """
        object.__setattr__(self, "model", _as_enum(FrictionModel, self.model, f"{field}.model"))
        object.__setattr__(self, "normal", _as_enum(NormalLoad, self.normal, f"{field}.normal"))
        for name, (low, closed) in _BOUNDS.items():
            value = _as_finite_float(getattr(self, name), f"{field}.{name}")
            if value < low or (value == low and not closed):
                expected = f">= {low:g}" if closed else f"> {low:g}"
                raise ConfigError(f"{field}.{name} = {value!r}: expected a value {expected}")
            object.__setattr__(self, name, value)
        k_ba = _as_finite_float(self.k_ba, f"{field}.k_ba")
        if not 0.0 < k_ba < 1.0:
            raise ConfigError(
                f"{field}.k_ba = {k_ba!r}: expected a value in the open interval (0, 1)"
            )
        object.__setattr__(self, "k_ba", k_ba)
        object.__setattr__(self, "z0", _as_finite_float(self.z0, f"{field}.z0"))
        if self.model is FrictionModel.ELASTOPLASTIC and self.F_s <= 0.0:
            raise ConfigError(
                f"{field}.F_s = {self.F_s!r}: expected a value > 0 for the elastoplastic model"
            )


def _as_enum(kind: type[_E], value: Any, field: str) -> _E:
    """Return ``value`` as a member of ``kind``, or raise naming the known values."""
    try:
        return kind(value)
    except ValueError:
        known = ", ".join(repr(m.value) for m in kind)
        raise ConfigError(f"{field} = {value!r}: expected one of {known}") from None


def _as_finite_float(value: Any, field: str) -> float:
    """Return ``value`` as a finite float, or raise naming the field."""
    if isinstance(value, bool):
        raise ConfigError(f"{field} = {value!r}: expected a finite real number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{field} = {value!r}: expected a finite real number") from None
    if not math.isfinite(number):
        raise ConfigError(f"{field} = {value!r}: expected a finite real number")
    return number


def is_stateful(params: FrictionParams) -> bool:
    """Tell whether the model carries a state, so that samples must be sequential.

    Parameters
    ----------
    params : FrictionParams
        Friction parameters of the axis.

    Returns
    -------
    bool
        True for ``elastoplastic``, False for ``none`` and ``coulomb``.
    """
    return params.model is FrictionModel.ELASTOPLASTIC


def coulomb_force(params: FrictionParams, v: ArrayLike, N: ArrayLike) -> NDArray[np.float64]:
    """Coulomb plus viscous friction, ``(F_c0 + mu_c N) sgn(v) + sigma2 v``.

    Parameters
    ----------
    params : FrictionParams
        Friction parameters of the axis (the model field is not consulted).
    v : array_like
        Axis velocity, shape (n,), m/s.
    N : array_like
        Normal load on the guide, shape (n,) or broadcastable to ``v``, N.

    Returns
    -------
    numpy.ndarray
        Friction force, shape (n,), N. It has the sign of ``v`` (it is what
        an active drive must add: ``drive = T·n + F_fr``); ``sgn(0) = 0``, so
        the force is zero at rest.
    """
    v_arr, N_arr = np.broadcast_arrays(np.asarray(v, float), np.asarray(N, float))
    return (params.F_c0 + params.mu_c * N_arr) * np.sign(v_arr) + params.sigma2 * v_arr


def stribeck(params: FrictionParams, v: ArrayLike, N: ArrayLike) -> NDArray[np.float64]:
    """Stribeck curve ``F_ss(v) = F_c + (F_s - F_c) exp(-|v / v_s|^j_s)``.

    Parameters
    ----------
    params : FrictionParams
        Friction parameters of the axis.
    v : array_like
        Axis velocity, shape (n,), m/s.
    N : array_like
        Normal load on the guide, shape (n,) or broadcastable to ``v``, N.
        ``F_c = F_c0 + mu_c N``.

    Returns
    -------
    numpy.ndarray
        Magnitude of the steady-sliding friction force without the viscous
        part, shape (n,), N. Even in ``v``; ``F_s`` at ``v = 0``, ``F_c`` for
        ``|v| >> v_s``.
    """
    v_arr, N_arr = np.broadcast_arrays(np.asarray(v, float), np.asarray(N, float))
    F_c = params.F_c0 + params.mu_c * N_arr
    return F_c + (params.F_s - F_c) * np.exp(-(np.abs(v_arr / params.v_s) ** params.j_s))


def friction_force(
    params: FrictionParams, t: ArrayLike, v: ArrayLike, N: ArrayLike
) -> NDArray[np.float64]:
    """Friction force of one axis along a sampled motion, whatever the model.

    Parameters
    ----------
    params : FrictionParams
        Friction parameters of the axis.
    t : array_like
        Sample times, shape (n,), s, strictly increasing. Used only by the
        stateful ``elastoplastic`` model.
    v : array_like
        Axis velocity at the samples, shape (n,), m/s.
    N : array_like
        Normal load on the guide at the samples, shape (n,), N.

    Returns
    -------
    numpy.ndarray
        Friction force ``F_fr``, shape (n,), N, with the sign of the motion:
        an active axis's drive is ``T·n + F_fr``.

    See Also
    --------
    coulomb_force, elastoplastic_force
    """
    if params.model is FrictionModel.COULOMB:
        return coulomb_force(params, v, N)
    if params.model is FrictionModel.ELASTOPLASTIC:
        return elastoplastic_force(params, t, v, N)[0]
    v_arr, N_arr = np.broadcast_arrays(np.asarray(v, float), np.asarray(N, float))
    return np.zeros(v_arr.shape)


def elastoplastic_force(
    params: FrictionParams,
    t: ArrayLike,
    v: ArrayLike,
    N: ArrayLike,
    substeps: int = 1,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Elastoplastic friction along a sampled motion, integrating the bristle state.

    The state starts from ``params.z0`` at ``t[0]`` and is advanced by backward
    Euler (see the module docstring). Each sample interval may be split into
    ``substeps`` equal sub-steps, with ``v`` and ``N`` interpolated linearly.

    Parameters
    ----------
    params : FrictionParams
        Friction parameters of the axis (the model field is not consulted).
    t : array_like
        Sample times, shape (n,), s, strictly increasing.
    v : array_like
        Axis velocity at the samples, shape (n,) or (n, m) for m axes that
        share ``params``, m/s.
    N : array_like
        Normal load on the guide at the samples, N, >= 0, broadcastable to the
        shape of ``v``.
    substeps : int, optional
        Number of equal backward-Euler sub-steps per sample interval, >= 1.

    Returns
    -------
    F_fr : numpy.ndarray
        Friction force ``sigma0 z + sigma1 dz/dt + sigma2 v``, shape of ``v``, N.
        ``dz/dt`` is the backward difference of the last sub-step, consistent
        with the scheme; at ``t[0]`` it is the right-hand side of the ODE at
        ``(z0, v[0])``.
    z : numpy.ndarray
        Bristle state at the samples, shape of ``v``, m.

    Raises
    ------
    ConfigError
        If the shapes disagree, ``t`` is not strictly increasing, an input is
        not finite, ``N`` is negative, or ``substeps < 1``.
    """
    h, v_arr, N_arr = checked_inputs(t, v, N, substeps)
    if v_arr.ndim == 1:
        return _elastoplastic_column(params, h, v_arr, N_arr, int(substeps))
    F, z = np.zeros(v_arr.shape), np.zeros(v_arr.shape)
    for j in range(v_arr.shape[1]):
        col = (v_arr[:, j], N_arr[:, j])
        F[:, j], z[:, j] = _elastoplastic_column(params, h, *col, int(substeps))
    return F, z


def _elastoplastic_column(
    params: FrictionParams, h: _F64, v: _F64, N: _F64, m: int
) -> tuple[_F64, _F64]:
    """Integrate one axis; ``h`` shape (n-1,) s, ``v``, ``N`` shape (n,), ``m`` sub-steps.

    The reference integrator, in pure Python (:mod:`dynamics.friction_kernel`
    compiles the same loop).
    """
    n = v.shape[0]
    z, zdot = np.empty(n), np.empty(n)
    if n == 0:
        return z, z.copy()
    h_sub, v_sub, hv_sub, Z_sub, zb_sub = _substep_inputs(params, h, v, N, m)
    # The sequential loop runs on Python floats: cheaper than numpy scalars.
    zi = params.z0
    k, j = 1, 0  # next sample, sub-step within its interval
    steps = (v_sub.tolist(), h_sub.tolist(), hv_sub.tolist(), Z_sub.tolist(), zb_sub.tolist())
    for vi, hi, hv, Z, zb in zip(*steps, strict=True):
        z_start = zi
        if vi > 0.0:
            zi = _backward_euler_step(zi, hv, Z, zb)
        elif vi < 0.0:
            zi = -_backward_euler_step(-zi, hv, Z, zb)
        # vi == 0: dz/dt = 0, the state holds.
        j += 1
        if j == m:
            z[k] = zi
            zdot[k] = (zi - z_start) / hi
            k, j = k + 1, 0
    z[0] = params.z0
    zdot[0] = _start_rate(params, float(v[0]), float(N[0]))
    return params.sigma0 * z + params.sigma1 * zdot + params.sigma2 * v, z


def _substep_inputs(params: FrictionParams, h: _F64, v: _F64, N: _F64, m: int) -> tuple[_F64, ...]:
    """The sub-step grid of axes sharing ``params``: ``v``, ``N`` shape (n,) or (n, c), n >= 1.

    Returns ``h_sub`` (s,) s, and ``v_sub`` m/s, ``h_sub |v_sub|`` m, ``|z_ss|``
    m and ``z_ba`` m at the end of every sub-step, shape (s,) or (s, c), with
    s = (n-1) m.
    """
    col = (slice(None), None) + (slice(None),) * (v.ndim - 1)  # a sub-step axis after the first
    frac = (np.arange(1, m + 1) / m).reshape((1, m) + (1,) * (v.ndim - 1))
    v_sub = v[:-1][col] + frac * np.diff(v, axis=0)[col]
    N_sub = N[:-1][col] + frac * np.diff(N, axis=0)[col]
    v_sub[:, -1] = v[1:]  # exactly the sample values, so that v = 0 holds z exactly
    N_sub[:, -1] = N[1:]
    v_sub, N_sub = (x.reshape((-1,) + v.shape[1:]) for x in (v_sub, N_sub))
    h_sub = np.repeat(h / m, m)
    hv_sub = h_sub.reshape((-1,) + (1,) * (v.ndim - 1)) * np.abs(v_sub)
    Z_sub = stribeck(params, v_sub, N_sub) / params.sigma0
    zb_sub = params.k_ba * (params.F_c0 + params.mu_c * N_sub) / params.sigma0
    return h_sub, v_sub, hv_sub, Z_sub, zb_sub


def _start_rate(params: FrictionParams, v0: float, N0: float) -> float:
    """``dz/dt`` (m/s) at ``(z0, v0)``, velocity m/s, normal load ``N0`` N."""
    if v0 == 0.0:  # at rest the state holds, whatever z_ss (a motion's usual start)
        return 0.0
    Z = float(stribeck(params, v0, N0)) / params.sigma0
    zb = params.k_ba * (params.F_c0 + params.mu_c * N0) / params.sigma0
    return _bristle_rate(params.z0, v0, Z, zb)


def _alpha(u: float, Z: float, zb: float) -> float:
    """Transition function alpha of the state ``u = sgn(v) z`` (m), ``Z = |z_ss|``, ``zb = z_ba``.

    Where ``Z <= zb`` the transition zone is empty and alpha is a step at ``Z``.
    """
    if Z <= zb:
        return 1.0 if u >= Z else 0.0
    if u <= zb:
        return 0.0
    if u >= Z:
        return 1.0
    return 0.5 * math.sin(math.pi * (u - 0.5 * (Z + zb)) / (Z - zb)) + 0.5


def _bristle_rate(z: float, v: float, Z: float, zb: float) -> float:
    """Right-hand side ``dz/dt`` (m/s) at state ``z`` (m), velocity ``v`` (m/s)."""
    if v == 0.0:
        return 0.0
    s = 1.0 if v > 0.0 else -1.0
    u = s * z
    a = _alpha(u, Z, zb)
    ratio = a * u / max(Z, sys.float_info.min) if a > 0.0 else 0.0
    return v * (1.0 - ratio)


def _backward_euler_step(u_n: float, hv: float, Z: float, zb: float) -> float:
    """One backward-Euler step of the bristle ODE in the direction of motion.

    Solves ``g(u) = u - u_n - hv (1 - alpha(u) u / Z) = 0`` for ``u``, the state
    ``sgn(v) z`` at the end of the step. ``g`` is strictly increasing (slope
    >= 1), so the root is unique.

    Parameters
    ----------
    u_n : float
        ``sgn(v) z`` at the start of the step, m.
    hv : float
        ``h |v|``, the slide over the step, m, > 0.
    Z : float
        ``|z_ss(v)| = F_ss(v) / sigma0`` at the end of the step, m, >= 0.
    zb : float
        ``z_ba = k_ba F_c / sigma0``, m, >= 0.

    Returns
    -------
    float
        ``sgn(v) z`` at the end of the step, m.
    """
    c = u_n + hv  # the root if alpha(c) = 0: a pure spring step
    smooth = Z > zb
    if (smooth and c <= zb) or (not smooth and c <= Z):
        return c
    u_sat = c * Z / (Z + hv)  # the root if alpha = 1 there: g = u (1 + hv / Z) - c
    if u_sat >= Z:
        return u_sat
    if not smooth or Z - zb <= _NARROW_ZONE * Z or Z < _NEGLIGIBLE_STATE:
        # Empty (or negligibly narrow) transition zone: g jumps over zero at
        # the step of alpha, so the state sits at z_ss (within the zone width).
        return Z
    # Root in the transition zone (zb, Z): g(zb) = zb - c < 0 < g(Z) = Z + hv - c.
    lo, hi = zb, Z
    g_lo, g_hi = zb - c, Z + hv - c
    k = hv / Z
    width = Z - zb
    mid = 0.5 * (Z + zb)
    w = math.pi / width
    tol = _ROOT_RTOL * Z  # relative to the bristle scale |z_ss|, which bounds u here
    u = lo - g_lo * (hi - lo) / (g_hi - g_lo)  # regula falsi start
    for _ in range(_ROOT_MAXITER):
        theta = w * (u - mid)
        a = 0.5 * math.sin(theta) + 0.5
        g = u - c + k * a * u
        if g == 0.0:
            return u
        if g > 0.0:
            hi = u
        else:
            lo = u
        step = g / (1.0 + k * (a + 0.5 * w * math.cos(theta) * u))  # Newton: g / g'
        if abs(step) <= tol:
            return u - step
        u_new = u - step
        if not lo < u_new < hi:
            u_new = 0.5 * (lo + hi)  # Newton left the bracket: bisect
        if hi - lo <= tol:
            return u_new
        u = u_new
    return u
