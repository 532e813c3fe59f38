"""The kinematic passes of the inverse dynamics: numpy references and compiled kernels.

The platform's rotation and twist on the paper's route, the spherical
joints' offsets ζ_p = R λ_p and their rates, and the joint centres S_p and
their rates (MODEL.md §1), batched over samples. Each pass is written twice:
in numpy, one array operation per scalar with the samples last (the
reference, which the tests compare against), and as a numba kernel that
computes a sample's values in registers and writes each output row once
(:func:`allocation.kernels.compiled` chooses; numba loads on the first call,
never at import, and the machine code is cached on disk). The kernels do
the same arithmetic; where the reference sums through ``einsum`` they sum
left to right, so the two agree to round-off (tests/dynamics/test_kernels.py).
The force passes are in :mod:`dynamics.force_kernels`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import kernels as _allocation_kernels

__all__ = ["cross", "joint_centres", "paper_rates", "ring", "ring_rates"]

Array = NDArray[np.float64]


def cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (length 3), broadcast; in ``b``'s memory layout."""
    (a0, a1, a2), (b0, b1, b2) = np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0)
    shape = np.broadcast_shapes(a.shape, b.shape)
    out = np.empty_like(b, dtype=float) if b.shape == shape else np.empty(shape)
    for k, (p, q, r, s) in enumerate(((a1, b2, a2, b1), (a2, b0, a0, b2), (a0, b1, a1, b0))):
        np.subtract(np.multiply(p, q, out=out[..., k]), r * s, out=out[..., k])
    return out


# ---------------------------------------------------------------------- the paper's pose


def paper_rates(
    alpha: Array, beta: Array, alpha_d: Array, beta_d: Array, alpha_dd: Array, beta_dd: Array
) -> tuple[Array, Array, Array]:
    """R = Ry(β) Rx(α), ω and ω̇ of the paper's route in one pass (compiled; MODEL.md §1).

    The numpy reference is :func:`dynamics.pose.rotation` and
    :func:`dynamics.pose.angular_rates`; the sines and cosines are numpy's,
    of the same arrays, and every entry is their product in the reference's
    order: the results are the reference's bit for bit.

    Parameters
    ----------
    alpha, beta : ndarray, shape (n,)
        α, β, rad.
    alpha_d, beta_d, alpha_dd, beta_dd : ndarray, shape (n,)
        Their first (rad/s) and second (rad/s²) derivatives.

    Returns
    -------
    R : ndarray, shape (n, 3, 3)
    omega, omega_dot : ndarray, shape (n, 3)
        rad/s, rad/s², global frame.
    """
    _ready()
    n = alpha.shape[0]
    trig = [np.ascontiguousarray(f(x)) for x in (alpha, beta) for f in (np.cos, np.sin)]
    rates = [np.ascontiguousarray(x, float) for x in (alpha_d, beta_d, alpha_dd, beta_dd)]
    R, omega, omega_dot = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
    _paper_rates_c(*trig, *rates, R, omega, omega_dot)
    return R, omega, omega_dot


def _paper_rates(
    ca: Array,
    sa: Array,
    cb: Array,
    sb: Array,
    ad: Array,
    bd: Array,
    add: Array,
    bdd: Array,
    R: Array,
    omega: Array,
    omega_dot: Array,
) -> None:
    """:func:`paper_rates` into R (n, 3, 3), ω and ω̇ (n, 3), from cos α, sin α, cos β, sin β."""
    for s in range(ca.shape[0]):
        c_a, s_a, c_b, s_b = ca[s], sa[s], cb[s], sb[s]
        R[s, 0, 0], R[s, 0, 1], R[s, 0, 2] = c_b, s_b * s_a, s_b * c_a
        R[s, 1, 0], R[s, 1, 1], R[s, 1, 2] = 0.0, c_a, -s_a
        R[s, 2, 0], R[s, 2, 1], R[s, 2, 2] = -s_b, c_b * s_a, c_b * c_a
        omega[s, 0], omega[s, 1], omega[s, 2] = c_b * ad[s], bd[s], -s_b * ad[s]
        omega_dot[s, 0] = c_b * add[s] - s_b * ad[s] * bd[s]
        omega_dot[s, 1] = bdd[s]
        omega_dot[s, 2] = -s_b * add[s] - c_b * ad[s] * bd[s]


# ---------------------------------------------------------------------- ζ and its rates


def ring_rates(
    R: Array, omega: Array, omega_dot: Array, anchors: Array
) -> tuple[Array, Array, Array]:
    """ζ_p = R λ_p, ζ̇_p = ω × ζ_p and ζ̈_p = ω̇ × ζ_p + ω × ζ̇_p (MODEL.md §1).

    Parameters
    ----------
    R : ndarray, shape (n, 3, 3)
        Rotation from the platform frame to the global frame.
    omega, omega_dot : ndarray, shape (n, 3)
        ω (rad/s) and ω̇ (rad/s²), global frame.
    anchors : ndarray, shape (n_pos, 3)
        λ_p, the joint centres in the platform frame, m.

    Returns
    -------
    zeta, zeta_d, zeta_dd : ndarray, shape (n, n_pos, 3)
        m, m/s, m/s²; views of arrays stored with the samples last (n_pos, 3, n).
    """
    if not _allocation_kernels.compiled(R.shape[0]):
        return ring_rates_numpy(R, omega, omega_dot, anchors)
    _ready()
    n, npos = R.shape[0], anchors.shape[0]
    # three arrays, not one: ζ must not keep the rates' memory alive
    out = [np.empty((npos, 3, n)) for _ in range(3)]
    _ring_rates_c(*(np.ascontiguousarray(x, float) for x in (R, omega, omega_dot, anchors)), *out)
    zeta, zeta_d, zeta_dd = (x.transpose(2, 0, 1) for x in out)
    return zeta, zeta_d, zeta_dd


def ring(R: Array, anchors: Array) -> Array:
    """ζ_p = R λ_p alone, shape (n, n_pos, 3), m: :func:`ring_rates`'s ζ, bit for bit.

    With the reference, ``einsum`` (samples first); compiled, the kernel's sums
    (samples last), those of :func:`ring_rates` on either path.
    """
    if not _allocation_kernels.compiled(R.shape[0]):
        return np.asarray(np.einsum("nij,pj->npi", R, anchors, optimize=True))
    _ready()
    out = np.empty((anchors.shape[0], 3, R.shape[0]))
    _ring_c(np.ascontiguousarray(R, float), np.ascontiguousarray(anchors, float), out)
    return out.transpose(2, 0, 1)


def _ring(R: Array, anchors: Array, out: Array) -> None:
    """:func:`ring` into ``out`` (n_pos, 3, n), the sums of :func:`_ring_rates`."""
    for s in range(R.shape[0]):
        for p in range(anchors.shape[0]):
            lx, ly, lz = anchors[p, 0], anchors[p, 1], anchors[p, 2]
            out[p, 0, s] = R[s, 0, 0] * lx + R[s, 0, 1] * ly + R[s, 0, 2] * lz
            out[p, 1, s] = R[s, 1, 0] * lx + R[s, 1, 1] * ly + R[s, 1, 2] * lz
            out[p, 2, s] = R[s, 2, 0] * lx + R[s, 2, 1] * ly + R[s, 2, 2] * lz


def ring_rates_numpy(
    R: Array, omega: Array, omega_dot: Array, anchors: Array
) -> tuple[Array, Array, Array]:
    """The numpy reference of :func:`ring_rates` (same arguments and results)."""
    zeta = np.einsum("nij,pj->npi", R, anchors, optimize=True)  # then samples last:
    zeta = np.ascontiguousarray(zeta.transpose(1, 2, 0)).transpose(2, 0, 1)  # row crosses
    zeta_d = cross(omega[:, None, :], zeta)
    zeta_dd = cross(omega_dot[:, None, :], zeta)
    zeta_dd += cross(omega[:, None, :], zeta_d)
    return zeta, zeta_d, zeta_dd


def _ring_rates(
    R: Array, omega: Array, omega_dot: Array, anchors: Array, zeta: Array, zd: Array, zdd: Array
) -> None:
    """:func:`ring_rates` into ζ, ζ̇, ζ̈, each (n_pos, 3, n).

    One pass per joint (nine output rows each): a pass writing all the
    joints' rows at once would touch more pages per sample than the TLB holds.
    """
    for p in range(anchors.shape[0]):
        lx, ly, lz = anchors[p, 0], anchors[p, 1], anchors[p, 2]
        x0, x1, x2 = zeta[p, 0], zeta[p, 1], zeta[p, 2]
        v0, v1, v2 = zd[p, 0], zd[p, 1], zd[p, 2]
        c0, c1, c2 = zdd[p, 0], zdd[p, 1], zdd[p, 2]
        for s in range(R.shape[0]):
            w0, w1, w2 = omega[s, 0], omega[s, 1], omega[s, 2]
            a0, a1, a2 = omega_dot[s, 0], omega_dot[s, 1], omega_dot[s, 2]
            z0 = R[s, 0, 0] * lx + R[s, 0, 1] * ly + R[s, 0, 2] * lz
            z1 = R[s, 1, 0] * lx + R[s, 1, 1] * ly + R[s, 1, 2] * lz
            z2 = R[s, 2, 0] * lx + R[s, 2, 1] * ly + R[s, 2, 2] * lz
            d0, d1, d2 = w1 * z2 - w2 * z1, w2 * z0 - w0 * z2, w0 * z1 - w1 * z0
            x0[s], x1[s], x2[s] = z0, z1, z2
            v0[s], v1[s], v2[s] = d0, d1, d2
            c0[s] = (a1 * z2 - a2 * z1) + (w1 * d2 - w2 * d1)
            c1[s] = (a2 * z0 - a0 * z2) + (w2 * d0 - w0 * d2)
            c2[s] = (a0 * z1 - a1 * z0) + (w0 * d1 - w1 * d0)


def joint_centres(
    P: Array,
    v_P: Array,
    a_P: Array,
    zeta: Array,
    zeta_d: Array,
    zeta_dd: Array,
    overwrite_rates: bool = False,
) -> tuple[Array, Array, Array]:
    """S_p = P + ζ_p and its rates v_S = v_P + ζ̇_p, a_S = a_P + ζ̈_p (MODEL.md §1).

    Parameters
    ----------
    P, v_P, a_P : ndarray, shape (n, 3)
        O_t (m), its velocity (m/s) and acceleration (m/s²).
    zeta, zeta_d, zeta_dd : ndarray, shape (n, n_pos, 3)
        ζ_p and its rates (:func:`ring_rates`).
    overwrite_rates : bool
        Write v_S and a_S over ``zeta_d`` and ``zeta_dd`` (when the caller
        owns them and needs them no more: 2 × 12 rows of fresh memory saved).

    Returns
    -------
    S, v_S, a_S : ndarray, shape (n, n_pos, 3)
        m, m/s, m/s²; stored like ``zeta`` (samples last from :func:`ring_rates`).
    """
    if not _allocation_kernels.compiled(zeta.shape[0]):
        return joint_centres_numpy(P, v_P, a_P, zeta, zeta_d, zeta_dd, overwrite_rates)
    _ready()
    n, npos = zeta.shape[0], zeta.shape[1]
    points = [np.ascontiguousarray(x.T, float) for x in (P, v_P, a_P)]
    rows = [np.ascontiguousarray(x.transpose(1, 2, 0), float) for x in (zeta, zeta_d, zeta_dd)]
    out = [np.empty((npos, 3, n))] + (
        rows[1:] if overwrite_rates else [np.empty((npos, 3, n)) for _ in range(2)]
    )
    for k in range(3):
        _offset_rows_c(points[k], rows[k], out[k])
    S, v_S, a_S = (x.transpose(2, 0, 1) for x in out)
    return S, v_S, a_S


def joint_centres_numpy(
    P: Array,
    v_P: Array,
    a_P: Array,
    zeta: Array,
    zeta_d: Array,
    zeta_dd: Array,
    overwrite_rates: bool = False,
) -> tuple[Array, Array, Array]:
    """The numpy reference of :func:`joint_centres` (same arguments and results)."""

    def plus(x: Array, z: Array, overwrite: bool = False) -> Array:  # x_i + z, in z's layout
        return np.add(x[:, None, :], z, out=z if overwrite else np.empty_like(z))

    return (
        plus(P, zeta),
        plus(v_P, zeta_d, overwrite_rates),
        plus(a_P, zeta_dd, overwrite_rates),
    )


def _offset_rows(x: Array, z: Array, out: Array) -> None:
    """``out[p, i] = x[i] + z[p, i]``, rows (3, n), (n_pos, 3, n), (n_pos, 3, n)."""
    for p in range(z.shape[0]):
        for i in range(3):
            src, dst, offset = z[p, i], out[p, i], x[i]
            for s in range(z.shape[2]):
                dst[s] = offset[s] + src[s]


# ---------------------------------------------------------------------- compilation

def _ready() -> None:
    """Compile (or load from the cache) this module's kernels, once per process."""
    _allocation_kernels.jit(globals())


# The kernels' compiled names, the Python functions until :func:`_ready` compiles them.
_paper_rates_c: Callable[..., Any] = _paper_rates
_ring_c: Callable[..., Any] = _ring
_ring_rates_c: Callable[..., Any] = _ring_rates
_offset_rows_c: Callable[..., Any] = _offset_rows
