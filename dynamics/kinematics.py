"""Kinematics of the platform and the joints, batched over samples (MODEL.md §1, §8).

The pose and its rates come from the mechanism's independent coordinates
(:attr:`Mechanism.coordinates`, :mod:`dynamics.pose`) on any layout: the
paper's q = (z, α, β) with R = Ry(β) Rx(α), γ ≡ 0 and x, y in closed form,
explicit held translations, or the closure solved per sample (batched
Newton, :mod:`dynamics.closure`) and differentiated exactly. This module
adds the spherical joints S_i = P + R λ_i and the joint displacements
d_ij = (S_i − O_i)·n_j and their rates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.kernels import joint_centres
from dynamics.mechanism import Mechanism
from dynamics.pose import cross, rotation
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError, UnreachablePoseError

__all__ = [
    "JointState",
    "PlatformState",
    "constraint_residual",
    "cross",
    "joint_state",
    "platform_state",
    "rotation",
]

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


def _check_coordinates(mech: Mechanism, traj: Trajectory) -> None:
    if traj.coordinates != mech.coordinates:
        raise ConfigError(
            f"trajectory: coordinates {' '.join(traj.coordinates.names)} do not match the "
            f"mechanism's {' '.join(mech.coordinates.names)}"
        )


def platform_state(mech: Mechanism, traj: Trajectory) -> PlatformState:
    """Evaluate the platform kinematics on a trajectory.

    Parameters
    ----------
    mech : Mechanism
        The machine; its :attr:`~Mechanism.coordinates` give the pose.
    traj : Trajectory
        Samples of the mechanism's coordinates (``mech.coordinates.names``)
        and their derivatives, shape (n, dimension).

    Returns
    -------
    PlatformState
        Arrays with the sample axis first.

    Raises
    ------
    ConfigError
        If the trajectory's coordinates are not the mechanism's, or the layout
        does not fit them.
    InfeasibleError
        For a sample the closure cannot reach (naming it).
    """
    _check_coordinates(mech, traj)
    try:
        pr = mech.coordinates.rates(traj.q, traj.qd, traj.qdd, mech.closure)
    except UnreachablePoseError as exc:
        t = traj.t[exc.sample]
        raise UnreachablePoseError(f"trajectory at t = {t:.6g} s: {exc}", exc.sample) from None

    # the rates ζ̇, ζ̈ are this call's own and not returned: v_S, a_S overwrite them
    S, v_S, a_S = joint_centres(pr.P, pr.v_P, pr.a_P, pr.zeta, pr.zeta_d, pr.zeta_dd, True)
    return PlatformState(
        R=pr.R,
        P=pr.P,
        v_P=pr.v_P,
        a_P=pr.a_P,
        omega=pr.omega,
        omega_dot=pr.omega_dot,
        zeta=pr.zeta,
        S=S,
        v_S=v_S,
        a_S=a_S,
    )


def joint_state(mech: Mechanism, ps: PlatformState) -> JointState:
    """Joint displacements d_ij = (S_i − O_i)·n_j and their rates, shape (n, n_joints)."""
    flat = 3 * mech.joint_positioner + mech.joint_direction  # row of (3 n_pos, n)

    def rows(x: Array) -> Array:  # (n_joints, n): whole rows (no copy if stored samples last)
        return np.ascontiguousarray(x.transpose(1, 2, 0)).reshape(-1, x.shape[0])[flat]

    d = rows(ps.S)  # a gathered copy: the origins come off in place
    d -= mech.origins.reshape(-1)[flat][:, None]
    return JointState(d=d.T, v=rows(ps.v_S).T, a=rows(ps.a_S).T)


def constraint_residual(mech: Mechanism, ps: PlatformState) -> Array:
    """Largest |(S_i − O_i)·e| over the held directions, shape (n,), m (zero by construction)."""
    p, e = np.array(mech.closure.held, dtype=np.intp).reshape(-1, 2).T
    rel = (ps.S - mech.origins[None])[:, p, e]
    return np.max(np.abs(rel), axis=1, initial=0.0)
