"""Friction in a smooth form for the optimal-control problem (MODEL.md §3, §6).

IPOPT needs twice-differentiable constraints, so the optimal-control layer
replaces the non-smooth parts of the friction models:

- ``sgn(v)`` by ``tanh(v / eps_v)`` (:func:`smooth_sign`); at ``|v| = 3 eps_v``
  it is within 0.5 % of the sign, at ``|v| = 19 eps_v`` within 1e-16;
- ``|x|`` by ``sqrt(x² + eps²) − eps`` (:func:`smooth_abs`), which is exact at
  0, never above ``|x|`` and within ``eps`` of it;
- the Euclidean norm of two components by ``sqrt(a² + b² + eps²) − eps``.

The ``coulomb`` model keeps its form with these substitutions. The stateful
``elastoplastic`` model is replaced by its steady-sliding limit,
``sgn(v) F_ss(v) + sigma2 v`` with the Stribeck curve ``F_ss``: the bristle
state is not an optimisation state. After a solve, the planner re-evaluates the
exact models (:mod:`dynamics.friction`) on a dense sampling of the result.

Every function works on floats and numpy arrays (with numpy) and on CasADi
``SX``/``MX``/``DM`` expressions (with CasADi's elementwise operations).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynamics.friction import FrictionModel, FrictionParams
from posture_align.errors import ConfigError

__all__ = [
    "FrictionSmoothing",
    "smooth_abs",
    "smooth_friction_force",
    "smooth_norm2",
    "smooth_sign",
]


@dataclass(frozen=True)
class FrictionSmoothing:
    """Widths of the smooth substitutes.

    Attributes
    ----------
    velocity : float
        eps_v of the smooth sign, m/s. Default 1e-4: a tenth of the Stribeck
        velocity v_s = 1e-3 m/s of the preset's passive axes, and 0.1 % of the
        rods' velocity limit.
    force : float
        eps of the smooth absolute value and norm of the force components that
        make a normal load, N. Default 1 N (the friction it changes is at most
        ``mu_c`` times that).
    """

    velocity: float = 1e-4
    force: float = 1.0

    def __post_init__(self) -> None:
        for name in ("velocity", "force"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0.0
            ):
                raise ConfigError(
                    f"plan.friction_smoothing.{name}: expected a finite width > 0, got {value!r}"
                )


def _lib(x: Any) -> Any:
    """The module of elementwise functions for ``x``: casadi or numpy.

    CasADi is not imported here (a problem's options need this module, the
    solver CasADi): a CasADi expression exists only once CasADi is loaded.
    """
    ca = sys.modules.get("casadi")
    if ca is not None and isinstance(x, ca.SX | ca.MX | ca.DM):
        return ca
    return np


def smooth_sign(v: Any, eps: float) -> Any:
    """tanh(v / eps), a smooth sgn(v); ``eps`` in the unit of ``v``."""
    return _lib(v).tanh(v / eps)


def smooth_abs(x: Any, eps: float) -> Any:
    """sqrt(x² + eps²) − eps, a smooth |x| that is 0 at 0 and within eps of |x|."""
    return _lib(x).sqrt(x * x + eps * eps) - eps


def smooth_norm2(a: Any, b: Any, eps: float) -> Any:
    """sqrt(a² + b² + eps²) − eps, a smooth Euclidean norm of two components."""
    return _lib(a * b).sqrt(a * a + b * b + eps * eps) - eps


def smooth_friction_force(
    params: FrictionParams, v: Any, N: Any, smoothing: FrictionSmoothing
) -> Any:
    """Friction force of one axis in smooth form, with the sign of the motion.

    Parameters
    ----------
    params : FrictionParams
        The axis's friction.
    v : float or casadi expression
        Axis velocity, m/s.
    N : float or casadi expression
        Normal load on the guide, N, >= 0.
    smoothing : FrictionSmoothing
        Widths of the substitutes.

    Returns
    -------
    float or casadi expression
        ``none``: 0. ``coulomb``: ``(F_c0 + mu_c N) tanh(v/eps_v) + sigma2 v``.
        ``elastoplastic``: the steady-sliding force
        ``tanh(v/eps_v) F_ss(v) + sigma2 v`` with
        ``F_ss = F_c + (F_s − F_c) exp(−|v/v_s|^j_s)`` and ``F_c = F_c0 + mu_c N``,
        N.
    """
    if params.model is FrictionModel.NONE:
        return 0.0 * v
    F_c = params.F_c0 + params.mu_c * N
    sign = smooth_sign(v, smoothing.velocity)
    if params.model is FrictionModel.COULOMB:
        return F_c * sign + params.sigma2 * v
    ratio = v / params.v_s
    exp = _lib(ratio).exp
    if params.j_s == 2.0:
        decay = exp(-(ratio * ratio))
    else:
        decay = exp(-(smooth_abs(ratio, smoothing.velocity / params.v_s) ** params.j_s))
    return (F_c + (params.F_s - F_c) * decay) * sign + params.sigma2 * v
