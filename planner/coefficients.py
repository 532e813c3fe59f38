"""Path coefficients of the rigid model: everything toppra's rows are made of.

Along a path q(s) with q̇ = q' ṡ and q̈ = q' s̈ + q'' ṡ², a joint J moves with

    v_J = J_J(s) ṡ ,        a_J = J_J(s) s̈ + h_J(s) ṡ²

(J = d d_J/ds, h = d² d_J/ds²), and for friction off and a fixed linear
allocation (``dc``, ``dc-full``, ``mp``, ``wpinv``: f = P(q) w) the rigid
dynamics is affine in q̈ and quadratic in q̇, so

    drive = a(s) s̈ + b(s) ṡ² + c(s) ,    λ = a_λ(s) s̈ + b_λ(s) ṡ² + c_λ(s)

with λ = Nᵀ f the internal force in the coordinates of the orthonormal basis N
of null(G) that the allocations use (:func:`allocation.nullspace.nullspace_basis`,
so λ here and in :mod:`allocation.polygon` are the same coordinates;
‖f_int‖₂ = ‖λ‖₂). As toppra's ``SecondOrderConstraint`` does,
the coefficients come from the inverse dynamics itself, here the project's
Newton–Euler model (friction off) evaluated once on 3 n batched samples:

    c = drive(q, 0, 0),  a = drive(q, 0, q') − c,  b = drive(q, q', q'') − c.

The same three evaluations give J (the joint acceleration of the second) and
h (that of the third).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation.nullspace import nullspace_basis
from dynamics.mechanism import Mechanism, without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from planner.path import PathPoints

Array = NDArray[np.float64]

#: Allocations that are linear in the wrench for fixed q (the decomposition holds).
LINEAR_ALLOCATIONS = ("dc", "dc-full", "mp", "wpinv")


@dataclass(frozen=True)
class PathCoefficients:
    """Coefficients of the rigid model at the grid points.

    Attributes
    ----------
    points : PathPoints
        The path at the grid, s shape (n,).
    J : ndarray, shape (n, n_joints)
        d d_J / ds, m per unit s.
    h : ndarray, shape (n, n_joints)
        d² d_J / ds², m per unit s².
    drive_a, drive_b, drive_c : ndarray, shape (n, n_act)
        Driving-force coefficients of s̈ (N·s²), ṡ² (N·s²) and 1 (N).
    lam_a, lam_b, lam_c : ndarray, shape (n, d)
        Internal-force coefficients in null-space coordinates, N·s², N·s², N.
    null_basis : ndarray, shape (n, m, d)
        Orthonormal basis N of null(G) (d = 2 for the paper's machine), from
        :func:`allocation.nullspace.nullspace_basis`.
    drive_per_lambda : ndarray, shape (n, n_act, d)
        D N: change of the drives per unit λ (the free allocation's freedom).
    allocation : str
        The linear allocation the drive and λ coefficients belong to.
    joint_names, actuator_names : tuple of str
        Names, in the column order of the arrays.
    """

    points: PathPoints
    J: Array
    h: Array
    drive_a: Array
    drive_b: Array
    drive_c: Array
    lam_a: Array
    lam_b: Array
    lam_c: Array
    null_basis: Array
    drive_per_lambda: Array
    allocation: str
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]

    @property
    def s(self) -> Array:
        """Grid of path parameters, shape (n,)."""
        return self.points.s

    def drive(self, sdd: Array, x: Array) -> Array:
        """A s̈ + b ṡ² + c, shape (n, n_act), N, for s̈ and ṡ² of shape (n,)."""
        return np.asarray(self.drive_a * sdd[:, None] + self.drive_b * x[:, None] + self.drive_c)

    def lam(self, sdd: Array, x: Array) -> Array:
        """a_λ s̈ + b_λ ṡ² + c_λ, shape (n, d), N."""
        return np.asarray(self.lam_a * sdd[:, None] + self.lam_b * x[:, None] + self.lam_c)


def path_coefficients(
    mech: Mechanism,
    points: PathPoints,
    allocation: str = "dc",
    options: Mapping[str, Any] | None = None,
) -> PathCoefficients:
    """Evaluate the rigid model's path coefficients at the grid.

    Parameters
    ----------
    mech : Mechanism
        The machine; its friction is switched off here.
    points : PathPoints
        The path at the grid points, shape (n,) in s.
    allocation : str
        A linear allocation (:data:`LINEAR_ALLOCATIONS`).
    options : mapping, optional
        Its options (``weights`` for ``wpinv``).

    Returns
    -------
    PathCoefficients
    """
    n = points.s.size
    zero = np.zeros_like(points.q)
    s = points.s
    # Three blocks of n samples at disjoint dummy times (friction off: no state).
    traj = Trajectory.from_arrays(
        np.concatenate([s, s + 2.0, s + 4.0]),
        np.concatenate([points.q] * 3),
        np.concatenate([zero, zero, points.dq]),
        np.concatenate([zero, points.dq, points.ddq]),
        "path",
        points.coordinates,
    )
    res = inverse_dynamics(without_friction(mech), traj, allocation, options)
    c, a, b = (res.drive[k * n : (k + 1) * n] for k in range(3))
    first = slice(0, n)
    N = nullspace_basis(res.problem.matrix.take(first), res.problem.w[first])[0]
    lam = np.einsum("nmd,nm->nd", np.concatenate([N] * 3), res.f)
    lc, la, lb = (lam[k * n : (k + 1) * n] for k in range(3))
    if allocation == "mp":
        la, lb, lc = np.zeros_like(la), np.zeros_like(lb), np.zeros_like(lc)
    return PathCoefficients(
        points=points,
        J=res.joints.a[n : 2 * n],
        h=res.joints.a[2 * n :],
        drive_a=a - c,
        drive_b=b - c,
        drive_c=c,
        lam_a=la - lc,
        lam_b=lb - lc,
        lam_c=lc,
        null_basis=N,
        drive_per_lambda=np.einsum("am,nmd->nad", res.problem.drive_matrix, N),
        allocation=allocation,
        joint_names=mech.joint_names,
        actuator_names=mech.actuator_names,
    )


__all__ = ["LINEAR_ALLOCATIONS", "PathCoefficients", "path_coefficients"]
