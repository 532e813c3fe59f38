"""The force passes of the inverse dynamics: numpy references and compiled kernels.

The platform's required wrench with the lever arms r_i = S_i − C and the
branch loads μ_j ⊙ a_S − m_j g (the Newton–Euler set-up), the allocation
problem's known forces, wrench and drive offsets, and the guides' normal
loads (MODEL.md §3, §4, §5), batched over samples. As in
:mod:`dynamics.kernels`: each pass in numpy (the reference) and as a numba
kernel (:func:`allocation.kernels.compiled` chooses), equal bit for bit or,
where the reference sums through ``einsum`` or ``matmul``, to round-off
(tests/dynamics/test_kernels.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import kernels as _allocation_kernels
from allocation.platform_matrix import PlatformMatrix
from dynamics.kernels import cross

__all__ = ["guide_loads", "known_wrench_offset", "wrench_levers_loads"]

Array = NDArray[np.float64]


# ---------------------------------------------------------------------- Newton–Euler set-up


def wrench_levers_loads(
    R: Array,
    P: Array,
    a_P: Array,
    omega: Array,
    omega_dot: Array,
    S: Array,
    a_S: Array,
    body: tuple[float, Array, Array, Array, Array, Array],
    branch: tuple[NDArray[np.intp], Array, Array],
) -> tuple[Array, Array, Array]:
    """The required wrench, the lever arms and the branch loads (MODEL.md §4).

    With ρ = R c (c the centre of mass in the platform frame) and
    a_C = a_P + ω̇ × ρ + ω × (ω × ρ), I = R I_t Rᵀ:
    F = m (a_C − g) − F_ext, M = I ω̇ + ω × (I ω) − M_ext + ρ × F_ext; the
    lever arm of joint i is r_i = S_i − (P + ρ) and branch j's load is
    μ_j ⊙ a_S,p(j) − m_j g.

    Parameters
    ----------
    R : ndarray, shape (n, 3, 3)
        Rotation from the platform frame to the global frame.
    P, a_P : ndarray, shape (n, 3)
        O_t (m) and its acceleration (m/s²).
    omega, omega_dot : ndarray, shape (n, 3)
        rad/s, rad/s².
    S, a_S : ndarray, shape (n, n_pos, 3)
        Spherical joint centres (m) and their accelerations (m/s²).
    body : tuple
        (m, c, I_t, g, F_ext, M_ext): the platform's mass (kg), centre of
        mass (3,) (m, frame t), inertia about it (3, 3) (kg·m², frame t),
        gravity (3,) (m/s²) and the external force (N) and moment (N·m), (3,) each.
    branch : tuple
        (p(j), μ_j, m_j g): each joint's positioner (n_joints,), effective
        masses (n_joints, 3) (kg) and weights (n_joints, 3) (N).

    Returns
    -------
    w_rows : ndarray, shape (6, n)
        (F; M), N and N·m, the samples last.
    lever_rows : ndarray, shape (n_pos, 3, n)
        r_i, m.
    load : ndarray, shape (n_joints, 3, n)
        μ_j ⊙ a_S − m_j g, N.
    """
    if not _allocation_kernels.compiled(R.shape[0]):
        return wrench_levers_loads_numpy(R, P, a_P, omega, omega_dot, S, a_S, body, branch)
    _ready()
    mass, com, inertia, g, f_ext, m_ext = body
    jp, mu, weight = branch
    n, npos, nj = R.shape[0], S.shape[1], jp.shape[0]
    w_rows, lever_rows, load = np.empty((6, n)), np.empty((npos, 3, n)), np.empty((nj, 3, n))
    rows = [np.ascontiguousarray(x.transpose(1, 2, 0), float) for x in (S, a_S)]
    vec = [np.ascontiguousarray(x, float) for x in (R, P.T, a_P.T, omega, omega_dot)]
    const = [np.ascontiguousarray(x, float) for x in (com, inertia, g, f_ext, m_ext, mu, weight)]
    _wrench_levers_loads_c(
        *vec,
        *rows,
        float(mass),
        *const,
        np.ascontiguousarray(jp, np.intp),
        w_rows,
        lever_rows,
        load,
    )
    return w_rows, lever_rows, load


def wrench_levers_loads_numpy(
    R: Array,
    P: Array,
    a_P: Array,
    omega: Array,
    omega_dot: Array,
    S: Array,
    a_S: Array,
    body: tuple[float, Array, Array, Array, Array, Array],
    branch: tuple[NDArray[np.intp], Array, Array],
) -> tuple[Array, Array, Array]:
    """The numpy reference of :func:`wrench_levers_loads` (same arguments and results)."""
    mass, com, inertia, g, f_ext, m_ext = body
    jp, mu, weight = branch
    rho = R @ com
    a_C = a_P + cross(omega_dot, rho) + cross(omega, cross(omega, rho))
    I_b = np.einsum("nij,jk,nlk->nil", R, inertia, R, optimize=True)
    Iw = np.einsum("nij,nj->ni", I_b, omega)
    F_req = mass * (a_C - g) - f_ext
    M_req = np.einsum("nij,nj->ni", I_b, omega_dot) + cross(omega, Iw) - m_ext + cross(rho, f_ext)
    w_rows = np.concatenate([F_req.T, M_req.T])  # (6, n): samples last
    # r_i = S_i − C with the samples last, which the three PlatformMatrix share
    lever_rows = np.ascontiguousarray(S.transpose(1, 2, 0)) - (P + rho).T[None]
    # mu ⊙ a_S − m g per joint, in place, with the samples last (rows contiguous)
    load = np.ascontiguousarray(a_S.transpose(1, 2, 0))[jp]
    load *= mu[:, :, None]
    load -= weight[:, :, None]
    return w_rows, lever_rows, load


def _wrench_levers_loads(
    R: Array,
    P: Array,
    a_P: Array,
    omega: Array,
    omega_dot: Array,
    S: Array,
    a_S: Array,
    mass: float,
    com: Array,
    inertia: Array,
    g: Array,
    f_ext: Array,
    m_ext: Array,
    mu: Array,
    weight: Array,
    jp: NDArray[np.intp],
    w_rows: Array,
    lever_rows: Array,
    load: Array,
) -> None:
    """:func:`wrench_levers_loads` into its outputs; P, a_P (3, n), S, a_S (n_pos, 3, n) rows.

    Three passes: per sample the wrench (and C = P + ρ), then the lever arms
    and the loads row by row: a single pass writing all 48 rows at once
    would touch more pages per sample than the TLB holds (4 × slower).
    """
    n = R.shape[0]
    rho, a_C, Iw, Iwd, RI = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3))
    Ib, C = np.empty((3, 3)), np.empty((3, n))
    for s in range(n):
        for i in range(3):
            rho[i] = R[s, i, 0] * com[0] + R[s, i, 1] * com[1] + R[s, i, 2] * com[2]
            for k in range(3):
                RI[i, k] = R[s, i, 0] * inertia[0, k] + R[s, i, 1] * inertia[1, k]
                RI[i, k] += R[s, i, 2] * inertia[2, k]
        for i in range(3):
            for k in range(3):
                Ib[i, k] = RI[i, 0] * R[s, k, 0] + RI[i, 1] * R[s, k, 1] + RI[i, 2] * R[s, k, 2]
        w0, w1, w2 = omega[s, 0], omega[s, 1], omega[s, 2]
        e0, e1, e2 = omega_dot[s, 0], omega_dot[s, 1], omega_dot[s, 2]
        r0, r1, r2 = rho[0], rho[1], rho[2]
        u0, u1, u2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # ω × ρ
        a_C[0] = a_P[0, s] + (e1 * r2 - e2 * r1) + (w1 * u2 - w2 * u1)
        a_C[1] = a_P[1, s] + (e2 * r0 - e0 * r2) + (w2 * u0 - w0 * u2)
        a_C[2] = a_P[2, s] + (e0 * r1 - e1 * r0) + (w0 * u1 - w1 * u0)
        for i in range(3):
            Iw[i] = Ib[i, 0] * w0 + Ib[i, 1] * w1 + Ib[i, 2] * w2
            Iwd[i] = Ib[i, 0] * e0 + Ib[i, 1] * e1 + Ib[i, 2] * e2
            w_rows[i, s] = mass * (a_C[i] - g[i]) - f_ext[i]
            C[i, s] = P[i, s] + rho[i]
        f0, f1, f2 = f_ext[0], f_ext[1], f_ext[2]
        w_rows[3, s] = Iwd[0] + (w1 * Iw[2] - w2 * Iw[1]) - m_ext[0] + (r1 * f2 - r2 * f1)
        w_rows[4, s] = Iwd[1] + (w2 * Iw[0] - w0 * Iw[2]) - m_ext[1] + (r2 * f0 - r0 * f2)
        w_rows[5, s] = Iwd[2] + (w0 * Iw[1] - w1 * Iw[0]) - m_ext[2] + (r0 * f1 - r1 * f0)
    # rows and factors held in locals: the compiler cannot tell that the
    # outputs do not alias them, and would reload them at every sample
    for p in range(S.shape[0]):
        for i in range(3):
            src, dst, c = S[p, i], lever_rows[p, i], C[i]
            for s in range(n):
                dst[s] = src[s] - c[s]
    for j in range(jp.shape[0]):
        for i in range(3):
            src, dst, m, mg = a_S[jp[j], i], load[j, i], mu[j, i], weight[j, i]
            for s in range(n):
                dst[s] = src[s] * m - mg


# ---------------------------------------------------------------------- the allocation problem


def known_wrench_offset(
    load: Array,
    friction: Array,
    w_rows: Array,
    lever: Array,
    passive: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
    active: tuple[NDArray[np.intp], NDArray[np.intp]],
    n_comp: int,
) -> tuple[Array, Array, Array]:
    """The known components, the wrench left to allocate and the drive offsets (MODEL.md §4, §5).

    A passive axis's component is known, F_c = −F_fr,j − (μ_j ⊙ a_S − m_j g)_e;
    the unknowns must hold w − G_known F_known; an actuator's drive is its
    component plus d0 = (μ_j ⊙ a_S − m_j g)_e + F_fr,j.

    Parameters
    ----------
    load : ndarray, shape (3 n_joints, n)
        μ_j ⊙ a_S − m_j g, row 3 j + e, N.
    friction : ndarray, shape (n_joints, n)
        F_fr,j, N.
    w_rows : ndarray, shape (6, n)
        The required wrench, N and N·m.
    lever : ndarray, shape (n_pos, 3, n)
        r_i, m.
    passive : tuple of 3 int arrays, shape (k,)
        The passive joints, their rows in ``load`` and their components'
        positions among the 3 n_pos; G_known sums them by increasing position.
    active : tuple of 2 int arrays, shape (n_act,)
        The active joints and their rows in ``load``.
    n_comp : int
        3 n_pos.

    Returns
    -------
    known : ndarray, shape (3 n_pos, n)
        The known components (0 at the others), N.
    w : ndarray, shape (6, n)
        w − G_known F_known.
    offset : ndarray, shape (n_act, n)
        d0, N.
    """
    n = w_rows.shape[1]
    if not _allocation_kernels.compiled(n):
        return known_wrench_offset_numpy(load, friction, w_rows, lever, passive, active, n_comp)
    _ready()
    joint, row, pos = passive
    known, w, offset = np.zeros((n_comp, n)), np.empty((6, n)), np.empty((active[0].size, n))
    index = [np.ascontiguousarray(x, np.intp) for x in (joint, row, pos, np.argsort(pos), *active)]
    rows = [np.ascontiguousarray(x, float) for x in (load, friction, w_rows, lever)]
    _known_wrench_offset_c(*rows, *index, known, w, offset)
    return known, w, offset


def known_wrench_offset_numpy(
    load: Array,
    friction: Array,
    w_rows: Array,
    lever: Array,
    passive: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
    active: tuple[NDArray[np.intp], NDArray[np.intp]],
    n_comp: int,
) -> tuple[Array, Array, Array]:
    """The numpy reference of :func:`known_wrench_offset` (same arguments and results)."""
    joint, row, pos = passive
    value = -friction[joint] - load[row]
    known = np.zeros((n_comp, w_rows.shape[1]))
    known[pos] = value
    # the known components are non-zero only at the passive ones: G_known F_known
    # from their columns alone (the other columns would add exact zeros), in
    # increasing order, as the full matvec sums them
    order = np.sort(pos)
    G_known = PlatformMatrix(lever.transpose(2, 0, 1), order // 3, order % 3)
    w = w_rows - G_known.matvec_soa(value[np.argsort(pos)])
    offset = load[active[1]] + friction[active[0]]
    return known, w, offset


def _known_wrench_offset(
    load: Array,
    friction: Array,
    w_rows: Array,
    lever: Array,
    joint: NDArray[np.intp],
    row: NDArray[np.intp],
    pos: NDArray[np.intp],
    order: NDArray[np.intp],
    active_joint: NDArray[np.intp],
    active_row: NDArray[np.intp],
    known: Array,
    w: Array,
    offset: Array,
) -> None:
    """:func:`known_wrench_offset` into ``known`` (zeros), ``w`` and ``offset``.

    G_known F_known summed as :meth:`PlatformMatrix.matvec_soa` sums it (by
    increasing position, from 0): the reference's values, bit for bit.
    """
    k, n = joint.shape[0], w_rows.shape[1]
    # row by row, each row and factor held in a local (a pass per sample over
    # the 36 rows would thrash the TLB, and aliasing would reload the indices)
    for i in range(k):
        dst, fr, ld = known[pos[i]], friction[joint[i]], load[row[i]]
        for s in range(n):
            dst[s] = -fr[s] - ld[s]
    for i in range(6):
        g = w[i]
        for s in range(n):
            g[s] = 0.0
    for c in range(k):
        p, e = pos[order[c]] // 3, pos[order[c]] % 3
        a, b = (e + 1) % 3, (e + 2) % 3
        f, r_a, r_b = known[pos[order[c]]], lever[p, a], lever[p, b]
        g_e, g_a, g_b = w[e], w[3 + a], w[3 + b]
        for s in range(n):
            g_e[s] += f[s]
            g_a[s] += r_b[s] * f[s]
            g_b[s] += -r_a[s] * f[s]
    for i in range(6):
        g, wr = w[i], w_rows[i]
        for s in range(n):
            g[s] = wr[s] - g[s]
    for i in range(active_joint.shape[0]):
        src, fr, dst = load[active_row[i]], friction[active_joint[i]], offset[i]
        for s in range(n):
            dst[s] = src[s] + fr[s]


# ---------------------------------------------------------------------- guide loads


def guide_loads(
    transmitted: Array, across: NDArray[np.intp], euclidean: NDArray[np.bool_]
) -> Array | None:
    """N_j from T_j's two components across axis j, compiled; None on the numpy path.

    Parameters
    ----------
    transmitted : ndarray, shape (n, n_joints, 3)
        T_j, N.
    across : ndarray of int, shape (n_joints, 2)
        The two global axes across each joint's direction.
    euclidean : ndarray of bool, shape (n_joints,)
        ``hypot`` of the two (True) or the sum of their absolute values.

    Returns
    -------
    ndarray, shape (n, n_joints), or None
        N_j, N (the (n, n_joints) view of rows), as
        :func:`dynamics.newton_euler.normal_loads` computes it (``math.hypot``
        is ``numpy.hypot``: the same C function), or None where the caller
        runs that numpy reference.
    """
    n = transmitted.shape[0]
    if not _allocation_kernels.compiled(n):
        return None
    _ready()
    out = np.empty((transmitted.shape[1], n))
    rows = np.ascontiguousarray(transmitted.transpose(1, 2, 0), float)
    _guide_loads_c(rows, np.ascontiguousarray(across, np.intp), euclidean.astype(np.bool_), out)
    return out.T


def _guide_loads(
    T: Array, across: NDArray[np.intp], euclidean: NDArray[np.bool_], out: Array
) -> None:
    """:func:`guide_loads` into ``out`` (n_joints, n), from T as rows (n_joints, 3, n)."""
    for j in range(T.shape[0]):
        ta, tb, dst = T[j, across[j, 0]], T[j, across[j, 1]], out[j]
        if euclidean[j]:
            for s in range(T.shape[2]):
                dst[s] = math.hypot(ta[s], tb[s])
        else:
            for s in range(T.shape[2]):
                dst[s] = abs(ta[s]) + abs(tb[s])


# ---------------------------------------------------------------------- compilation

def _ready() -> None:
    """Compile (or load from the cache) this module's kernels, once per process."""
    _allocation_kernels.jit(globals())


# The kernels' compiled names, the Python functions until :func:`_ready` compiles them.
_wrench_levers_loads_c: Callable[..., Any] = _wrench_levers_loads
_known_wrench_offset_c: Callable[..., Any] = _known_wrench_offset
_guide_loads_c: Callable[..., Any] = _guide_loads
