"""Constraints of the path parameterisation as linear rows in (s̈, ṡ²).

At grid point i toppra's variables are u = s̈ and x = ṡ². Every limit of
MODEL.md §6 becomes rows

    A[i, r] u + B[i, r] x ≤ C[i, r]

(:class:`Rows`) except the joint velocities, which bound x alone
(:func:`velocity_bound`):

- joint velocity  |J_J ṡ| ≤ v_J          →  x ≤ min_J (v_J / |J_J|)²
- joint acceleration |J_J u + h_J x| ≤ a_J →  2 rows per joint
- drive (fixed allocation) lb ≤ a u + b x + c ≤ ub → 2 rows per actuator
- internal force (fixed allocation) ‖λ‖ ≤ r with λ = a_λ u + b_λ x + c_λ. The
  disc is not polyhedral; it is replaced by the regular K-gon inscribed in it,
  n_kᵀ λ ≤ r cos(π/K) for K unit normals n_k: every point of the K-gon has
  ‖λ‖ ≤ r, so the rows are sufficient (conservative, by at most 1 − cos(π/K),
  1.9 % for K = 16).

Each row carries a label (what it bounds) and a scale (the size of its bound,
for relative slacks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from planner.coefficients import PathCoefficients

Array = NDArray[np.float64]

#: Largest ṡ² handed to toppra where nothing bounds the path speed, 1/s².
X_CAP = 1e8


@dataclass(frozen=True)
class Rows:
    """Linear rows A u + B x ≤ C at the grid points.

    Attributes
    ----------
    A, B, C : ndarray, shape (n, R)
        Coefficients of u = s̈, of x = ṡ² and the right-hand side.
    scale : ndarray, shape (n, R)
        Magnitude of each row's bound (for relative slacks), same unit as C.
    label : ndarray of int, shape (n, R)
        Index into ``names`` of what each row bounds.
    names : tuple of str
        Row descriptions, e.g. ``"acceleration 1z (max)"``.
    """

    A: Array
    B: Array
    C: Array
    scale: Array
    label: NDArray[np.intp]
    names: tuple[str, ...]

    @property
    def count(self) -> int:
        """Number of rows per grid point."""
        return int(self.A.shape[1])

    def slack(self, u: Array, x: Array) -> Array:
        """Relative slack (C − A u − B x) / scale, shape (n, R); < 0 is a violation."""
        return np.asarray(
            (self.C - self.A * u[:, None] - self.B * x[:, None]) / np.maximum(self.scale, 1e-300)
        )

    @staticmethod
    def concat(parts: list[Rows]) -> Rows:
        """Stack row sets side by side (labels re-indexed)."""
        names: list[str] = []
        labels = []
        for p in parts:
            labels.append(p.label + len(names))
            names += p.names
        n = parts[0].A.shape[0] if parts else 0
        if not parts:
            empty = np.zeros((n, 0))
            return Rows(empty, empty, empty, empty, np.zeros((n, 0), dtype=np.intp), ())
        return Rows(
            A=np.concatenate([p.A for p in parts], axis=1),
            B=np.concatenate([p.B for p in parts], axis=1),
            C=np.concatenate([p.C for p in parts], axis=1),
            scale=np.concatenate([p.scale for p in parts], axis=1),
            label=np.concatenate(labels, axis=1),
            names=tuple(names),
        )


@dataclass(frozen=True)
class GridLimits:
    """The limits at every grid point: the planner backs them off locally.

    Attributes
    ----------
    velocity, acceleration : ndarray, shape (n, n_joints)
        Bounds on |v_J| (m/s) and |a_J| (m/s²).
    drive_lower, drive_upper : ndarray, shape (n, n_act)
        Drive bounds, N.
    internal_force : ndarray, shape (n,)
        Bound r on ‖f_int‖₂, N.
    speed_cap : ndarray, shape (n,)
        Extra bound on ṡ² (1/s², inf if none), set by the re-check's back-off.
    """

    velocity: Array
    acceleration: Array
    drive_lower: Array
    drive_upper: Array
    internal_force: Array
    speed_cap: Array

    @classmethod
    def of(cls, limits: Limits, n: int) -> GridLimits:
        """The same ``limits`` at each of ``n`` grid points."""
        return cls(
            velocity=np.tile(limits.velocity, (n, 1)),
            acceleration=np.tile(limits.acceleration, (n, 1)),
            drive_lower=np.tile(limits.drive[:, 0], (n, 1)),
            drive_upper=np.tile(limits.drive[:, 1], (n, 1)),
            internal_force=np.full(n, float(limits.internal_force)),
            speed_cap=np.full(n, np.inf),
        )

    @property
    def drive_magnitude(self) -> Array:
        """max(|lb|, |ub|) per grid point and actuator, shape (n, n_act), N."""
        return np.asarray(np.maximum(np.abs(self.drive_lower), np.abs(self.drive_upper)))


def _fixed(A: Array, B: Array, C: Array, scale: Array, names: list[str]) -> Rows:
    n, R = A.shape
    return Rows(
        A=A,
        B=B,
        C=np.broadcast_to(C, (n, R)).copy(),
        scale=np.broadcast_to(scale, (n, R)).copy(),
        label=np.broadcast_to(np.arange(R), (n, R)).copy(),
        names=tuple(names),
    )


def velocity_bound(coef: PathCoefficients, limits: GridLimits) -> tuple[Array, NDArray[np.intp]]:
    """Largest ṡ² the joint velocity limits allow at each grid point.

    Returns
    -------
    xmax : ndarray, shape (n,)
        min_J (v_J / |J_J|)², 1/s², capped at :data:`X_CAP` and at the
        back-off's ``speed_cap``.
    joint : ndarray of int, shape (n,)
        The joint that sets it.
    """
    with np.errstate(divide="ignore"):
        bound = (limits.velocity / np.abs(coef.J)) ** 2
    joint = np.argmin(bound, axis=1)
    xmax = np.minimum(bound[np.arange(bound.shape[0]), joint], X_CAP)
    return np.minimum(xmax, limits.speed_cap), joint


def acceleration_rows(coef: PathCoefficients, limits: GridLimits) -> Rows:
    """|J_J s̈ + h_J ṡ²| ≤ a_J for every joint: 2 n_joints rows."""
    amax = np.concatenate([limits.acceleration] * 2, axis=1)
    names = [f"acceleration {j} (max)" for j in coef.joint_names]
    names += [f"acceleration {j} (min)" for j in coef.joint_names]
    return _fixed(
        np.concatenate([coef.J, -coef.J], axis=1),
        np.concatenate([coef.h, -coef.h], axis=1),
        amax,
        amax,
        names,
    )


def drive_rows(coef: PathCoefficients, limits: GridLimits, fold: Array | None = None) -> Rows:
    """Lb ≤ a s̈ + b ṡ² + c (+ fold) ≤ ub for every actuator: 2 n_act rows.

    Parameters
    ----------
    coef : PathCoefficients
        Drive coefficients of the fixed allocation.
    limits : GridLimits
        Drive bounds, N.
    fold : ndarray, shape (n, n_act), optional
        Friction folded into c(s), N.
    """
    c = coef.drive_c if fold is None else coef.drive_c + fold
    lb, ub = limits.drive_lower, limits.drive_upper
    mag = limits.drive_magnitude
    names = [f"drive {a} (upper)" for a in coef.actuator_names]
    names += [f"drive {a} (lower)" for a in coef.actuator_names]
    return _fixed(
        np.concatenate([coef.drive_a, -coef.drive_a], axis=1),
        np.concatenate([coef.drive_b, -coef.drive_b], axis=1),
        np.concatenate([ub - c, c - lb], axis=1),
        np.concatenate([mag, mag], axis=1),
        names,
    )


def polygon_normals(sides: int) -> Array:
    """Unit normals of the regular K-gon, shape (K, 2), at angles 2πk/K."""
    theta = 2.0 * np.pi * np.arange(sides) / sides
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


def inscribed_radius(radius: Any, sides: int) -> Any:
    """R cos(π/K): the offset of the K-gon inscribed in the disc of radius r (N; any shape)."""
    return radius * np.cos(np.pi / sides)


def planar_internal_force(
    coef: PathCoefficients, radius: Array, fold: Array | None = None
) -> tuple[Array, Array, Array, Array]:
    """λ = a s̈ + b ṡ² + c and its bound ‖λ‖ ≤ r as a disc in a plane, for any redundancy d.

    For d = 2 this is λ itself. Otherwise λ is split at each grid point along
    an orthonormal pair Q (d × 2) whose plane holds a and b (the left singular
    vectors of [a b]): λ = Q λ_Q + c_⊥ with c_⊥ = (I − Q Qᵀ) c fixed, so
    ‖λ‖ ≤ r exactly when ‖λ_Q‖ ≤ √(r² − ‖c_⊥‖²). A negative r² − ‖c_⊥‖²
    (no motion helps) gives the negative root, which no λ_Q meets. d < 2 pads
    λ with zeros.

    Parameters
    ----------
    coef : PathCoefficients
        λ coefficients of a fixed allocation, shape (n, d) each.
    radius : ndarray, shape (n,)
        r, N.
    fold : ndarray, shape (n, d), optional
        Friction folded into c_λ(s), N.

    Returns
    -------
    a, b, c : ndarray, shape (n, 2)
        λ_Q = a s̈ + b ṡ² + c, N·s², N·s², N.
    radius : ndarray, shape (n,)
        The bound on ‖λ_Q‖, N.
    """
    a, b = coef.lam_a, coef.lam_b
    c = coef.lam_c if fold is None else coef.lam_c + fold
    n, d = a.shape
    if d == 2:
        return a, b, c, radius
    if d < 2:
        pad = np.zeros((n, 2 - d))
        a, b, c = (np.concatenate([v, pad], axis=1) for v in (a, b, c))
        return a, b, c, radius
    Q = np.linalg.svd(np.stack([a, b], axis=2), full_matrices=False)[0]  # (n, d, 2)
    a2, b2, c2 = (np.einsum("ndk,nd->nk", Q, v) for v in (a, b, c))
    perp = c - np.einsum("ndk,nk->nd", Q, c2)
    room = radius**2 - np.sum(perp**2, axis=1)
    return a2, b2, c2, np.sign(room) * np.sqrt(np.abs(room))


def internal_force_rows(
    coef: PathCoefficients, limits: GridLimits, sides: int, fold: Array | None = None
) -> Rows:
    """‖λ‖ ≤ r by the inscribed K-gon n_kᵀ λ ≤ r cos(π/K): K rows (fixed allocation).

    Parameters
    ----------
    coef : PathCoefficients
        λ coefficients of the fixed allocation.
    limits : GridLimits
        ``internal_force`` r, N.
    sides : int
        K ≥ 3.
    fold : ndarray, shape (n, d), optional
        Friction folded into c_λ(s), N.
    """
    U = polygon_normals(sides)
    la, lb, lc, radius = planar_internal_force(coef, limits.internal_force, fold)
    rho = inscribed_radius(radius, sides)[:, None]
    rows = _fixed(
        la @ U.T,
        lb @ U.T,
        rho - lc @ U.T,
        limits.internal_force[:, None],
        [],
    )
    return Rows(rows.A, rows.B, rows.C, rows.scale, np.zeros_like(rows.label), ("internal force",))


__all__ = [
    "X_CAP",
    "GridLimits",
    "Rows",
    "acceleration_rows",
    "drive_rows",
    "inscribed_radius",
    "internal_force_rows",
    "planar_internal_force",
    "polygon_normals",
    "velocity_bound",
]
