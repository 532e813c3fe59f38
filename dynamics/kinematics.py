"""Kinematics of the platform and the joints, batched over samples (MODEL.md §1).

The independent coordinates are q = (z, α, β) with R = Ry(β) Rx(α) and γ ≡ 0.
The platform position's x and y follow from the constraints that the
spherical joints cannot move along the directions their positioners lack; the
same constraints, differentiated, give v_P and a_P exactly, without finite
differences or hand-derived Hessians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.mechanism import AXIS_INDEX, Mechanism
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PlatformState:
    """Pose, twist and its derivative of the platform, and the spherical joints.

    Attributes
    ----------
    R : ndarray, shape (n, 3, 3)
        Rotation from the platform frame to the global frame.
    P, v_P, a_P : ndarray, shape (n, 3)
        Position of O_t (m), its velocity (m/s) and acceleration (m/s²).
    omega, omega_dot : ndarray, shape (n, 3)
        Angular velocity (rad/s) and acceleration (rad/s²), global frame.
    zeta : ndarray, shape (n, n_pos, 3)
        ζ_i = R λ_i, m.
    S, v_S, a_S : ndarray, shape (n, n_pos, 3)
        Spherical joint centres, their velocities and accelerations.
    """

    R: Array
    P: Array
    v_P: Array
    a_P: Array
    omega: Array
    omega_dot: Array
    zeta: Array
    S: Array
    v_S: Array
    a_S: Array


@dataclass(frozen=True)
class JointState:
    """Displacement, velocity and acceleration of every joint, in joint-name order.

    Attributes
    ----------
    d, v, a : ndarray, shape (n, n_joints)
        m, m/s, m/s².
    """

    d: Array
    v: Array
    a: Array


def cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (length 3), broadcast; faster than np.cross here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotation(alpha: Array, beta: Array) -> Array:
    """R = Ry(β) Rx(α), shape (n, 3, 3), from angles of shape (n,) in rad."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    R = np.empty(alpha.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cb, sb * sa, sb * ca
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = 0.0, ca, -sa
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sb, cb * sa, cb * ca
    return R


def angular_rates(q: Array, qd: Array, qdd: Array) -> tuple[Array, Array]:
    """ω and ω̇ in the global frame from (α, β) and their derivatives (paper Eqs. 6–13).

    Parameters
    ----------
    q, qd, qdd : ndarray, shape (n, 3)
        (z, α, β) and their first and second time derivatives.

    Returns
    -------
    omega, omega_dot : ndarray, shape (n, 3)
        rad/s and rad/s².
    """
    ad, bd, add, bdd = qd[:, 1], qd[:, 2], qdd[:, 1], qdd[:, 2]
    cb, sb = np.cos(q[:, 2]), np.sin(q[:, 2])
    omega = np.stack([cb * ad, bd, -sb * ad], axis=1)
    omega_dot = np.stack([cb * add - sb * ad * bd, bdd, -sb * add - cb * ad * bd], axis=1)
    return omega, omega_dot


def _closure_rows(mech: Mechanism) -> dict[int, int]:
    """For global x and y, the positioner whose joint is held along it."""
    rows: dict[int, int] = {}
    for p, pos in enumerate(mech.positioners):
        for d in pos.constrained:
            rows.setdefault(AXIS_INDEX[d], p)
    if 0 not in rows or 1 not in rows or 2 in rows:
        raise ConfigError(
            "mechanism: the layout must hold one spherical joint along x and one along y "
            "and none along z, so that z, alpha, beta are the independent coordinates"
        )
    return rows


def platform_state(mech: Mechanism, traj: Trajectory) -> PlatformState:
    """Evaluate the platform kinematics on a trajectory.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    traj : Trajectory
        Samples of q = (z, α, β) and its derivatives, shape (n, 3).

    Returns
    -------
    PlatformState
        Arrays with the sample axis first.
    """
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    R = rotation(q[:, 1], q[:, 2])
    omega, omega_dot = angular_rates(q, qd, qdd)
    zeta = np.einsum("nij,pj->npi", R, mech.anchors, optimize=True)
    w_zeta = cross(omega[:, None, :], zeta)
    acc_rel = cross(omega_dot[:, None, :], zeta) + cross(omega[:, None, :], w_zeta)
    P = np.empty_like(q)
    v_P = np.empty_like(q)
    a_P = np.empty_like(q)
    # (S_p − O_p)·e = 0 along a held direction e, and its time derivatives.
    for e, p in _closure_rows(mech).items():
        P[:, e] = mech.origins[p, e] - zeta[:, p, e]
        v_P[:, e] = -w_zeta[:, p, e]
        a_P[:, e] = -acc_rel[:, p, e]
    P[:, 2], v_P[:, 2], a_P[:, 2] = q[:, 0], qd[:, 0], qdd[:, 0]
    S = P[:, None, :] + zeta
    v_S = v_P[:, None, :] + w_zeta
    a_S = a_P[:, None, :] + acc_rel
    return PlatformState(
        R=R,
        P=P,
        v_P=v_P,
        a_P=a_P,
        omega=omega,
        omega_dot=omega_dot,
        zeta=zeta,
        S=S,
        v_S=v_S,
        a_S=a_S,
    )


def joint_state(mech: Mechanism, ps: PlatformState) -> JointState:
    """Joint displacements d_ij = (S_i − O_i)·n_j and their rates, shape (n, n_joints)."""
    p, e = mech.joint_positioner, mech.joint_direction
    d = (ps.S - mech.origins[None])[:, p, e]
    return JointState(d=d, v=ps.v_S[:, p, e], a=ps.a_S[:, p, e])


def constraint_residual(mech: Mechanism, ps: PlatformState) -> Array:
    """Largest |(S_i − O_i)·e| over the held directions, shape (n,), m (zero by construction)."""
    cols = [(p, AXIS_INDEX[d]) for p, pos in enumerate(mech.positioners) for d in pos.constrained]
    rel = ps.S - mech.origins[None]
    return np.max(np.abs(np.stack([rel[:, p, e] for p, e in cols], axis=1)), axis=1)
