"""Laser-tracker points and the free best-fit pose (MODEL.md §9).

The measured pose is the q = (x, y, z, α, β, γ) of MODEL.md §8 (P = (x, y, z),
R = Rz(γ) Ry(β) Rx(α)) minimising Σ_k w_k ‖P + R p_k − m_k‖², w_k = 1 / σ_k²,
over K ≥ 3 non-collinear points: nominal p_k in the platform frame t, measured
m_k in the global frame b. It is solved in closed form by the weighted SVD
(Kabsch–Umeyama, det = +1), with the residuals e_k, their RMS, the covariance
σ̂² (JᵀWJ)⁻¹ and outlier rejection. :func:`point_residuals` and
:func:`point_jacobian` are the same least squares for an iterative solver (a
constrained fit over the machine's independent coordinates). Angles are in
α, γ ∈ (−π, π], β ∈ [−π/2, π/2]; at gimbal lock (cos β below
:data:`GIMBAL_TOLERANCE`) only α ∓ γ is defined and γ = 0 is chosen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError
from verification.measured import data_lines

__all__ = [
    "COLLINEAR_TOLERANCE", "GIMBAL_TOLERANCE", "DroppedPoint", "PointSet", "PoseFit",
    "checked_points", "euler_from_matrix", "fit_pose", "fit_subset", "match",
    "matrix_from_euler", "point_jacobian", "point_residuals", "point_uncertainty",
    "read_points",
]

Array = NDArray[np.float64]

#: Points are (near-)collinear when the second singular value of the centred,
#: weighted nominal points is at most this fraction of the first: the rotation
#: about their line is then not determined (1e-6: a point 1 µm off a 1 m line).
COLLINEAR_TOLERANCE = 1e-6
#: cos β below which the pose is at gimbal lock and γ = 0 is chosen.
GIMBAL_TOLERANCE = 1e-12
#: The columns of a point file (matched case-insensitively).
_COLUMNS = ("point", "x", "y", "z")


@dataclass(frozen=True, eq=False)
class PointSet:
    """Named points read from a file.

    Attributes
    ----------
    names : tuple of str
        The K point names, distinct, in file order.
    xyz : numpy.ndarray, shape (K, 3)
        Coordinates, m (read-only).
    sigma : numpy.ndarray, shape (K,), or None
        Standard uncertainty of each coordinate of each point, m, > 0 (or not read).
    """

    names: tuple[str, ...]
    xyz: Array
    sigma: Array | None


@dataclass(frozen=True)
class DroppedPoint:
    """A point dropped as an outlier.

    Its ``name``, its ``index`` in the points given to
    :func:`verification.outliers.fit_with_outliers`,
    and, in the fit of the points kept, its ``residual`` ‖e_k‖ (m) and ``ratio``
    ‖e_k‖ / σ_k (above ``norm_threshold(outlier_sigma)``, 3.76 for 3).
    """

    name: str
    index: int
    residual: float
    ratio: float


@dataclass(frozen=True, eq=False)
class PoseFit:
    """The free best-fit pose of measured points and its quality.

    Attributes
    ----------
    names : tuple of str
        The K' points used in the fit (after any outliers were dropped).
    kept : numpy.ndarray of int, shape (K',)
        Their positions in the points given.
    P, R : numpy.ndarray, shapes (3,) and (3, 3)
        Position of O_t in frame b (m) and the rotation from t to b (det = +1).
    q6 : numpy.ndarray, shape (6,)
        (x, y, z) in m and (α, β, γ) in rad, with R = Rz(γ) Ry(β) Rx(α).
    residuals, residual_norm : numpy.ndarray, shapes (K', 3) and (K',)
        e_k = P + R p_k − m_k and ‖e_k‖, m.
    rms, chi2 : float
        sqrt(mean_k ‖e_k‖²) in m (unweighted) and Σ_k w_k ‖e_k‖².
    sigma : numpy.ndarray, shape (K',)
        σ_k used, m.
    scale : float
        σ̂²: 1 for absolute σ_k, else Σ w‖e‖² / (3K' − 6).
    covariance : numpy.ndarray, shape (6, 6)
        σ̂² (JᵀWJ)⁻¹ of q6, units m² / m·rad / rad²; all inf at gimbal lock,
        where the angles α and γ are not separately defined.
    dropped : tuple of DroppedPoint
        The outliers dropped, in the order they were dropped.
    """

    names: tuple[str, ...]
    kept: NDArray[np.intp]
    P: Array
    R: Array
    q6: Array
    residuals: Array
    residual_norm: Array
    rms: float
    chi2: float
    sigma: Array
    scale: float
    covariance: Array
    dropped: tuple[DroppedPoint, ...] = ()

    @property
    def std(self) -> Array:
        """Standard deviations of q6, shape (6,), m and rad."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def normalised(self) -> Array:
        """‖e_k‖ / σ_k, shape (K',)."""
        return self.residual_norm / self.sigma


# --------------------------------------------------------------------------- files


def read_points(path: str | PathLike[str], field: str, with_sigma: bool = False) -> PointSet:
    """Read named points from a CSV file with columns ``point, x, y, z`` (and ``sigma``).

    The header is matched case-insensitively with whitespace stripped; other
    columns are ignored. Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file; coordinates and sigma in m.
    field : str
        Configuration field named in error messages (``"align.measured"``).
    with_sigma : bool, optional
        Read the ``sigma`` column (then it is required, each value > 0); when
        False a ``sigma`` column is ignored and ``sigma`` is None.

    Returns
    -------
    PointSet
        K ≥ 1 points with distinct names, xyz (K, 3) m, sigma (K,) m or None.

    Raises
    ------
    ConfigError
        Naming the file and the line, column or point: a missing, unreadable or
        empty file, a missing or repeated column, an empty or repeated point
        name, a value that is not a finite number, a sigma ≤ 0, no points.
    """
    where = f"{field}: {str(path)!r}"
    rows = data_lines(path, where, "point")
    wanted = _COLUMNS + (("sigma",) if with_sigma else ())
    if not rows:
        raise ConfigError(
            f"{where} is empty; expected a header row {', '.join(wanted)} and one row per point"
        )
    (head_line, header), data = rows[0], rows[1:]
    found = [cell.strip().lower() for cell in header]
    missing = [name for name in wanted if name not in found]
    if missing:
        raise ConfigError(
            f"{where} line {head_line}: no column {', '.join(map(repr, missing))}; expected "
            f"columns {', '.join(wanted)} (found: {', '.join(map(repr, header))})"
        )
    twice = [name for name in wanted if found.count(name) > 1]
    if twice:
        raise ConfigError(
            f"{where} line {head_line}: column {', '.join(map(repr, twice))} appears more "
            "than once; expected each column once"
        )
    index = [found.index(name) for name in wanted]
    if not data:
        raise ConfigError(f"{where} has a header but no points; expected one row per point")
    names: list[str] = []
    lines: dict[str, int] = {}
    values = np.empty((len(data), len(wanted) - 1))
    for row_number, (line, row) in enumerate(data):
        name = row[index[0]].strip() if index[0] < len(row) else ""
        if not name:
            raise ConfigError(f"{where} line {line}: column 'point' is empty; expected a name")
        if name in lines:
            raise ConfigError(
                f"{where}: point {name!r} is on lines {lines[name]} and {line}; "
                "expected each point once"
            )
        lines[name] = line
        names.append(name)
        for j, (column, label) in enumerate(zip(index[1:], wanted[1:], strict=True)):
            values[row_number, j] = _number(row, column, label, f"{where} line {line}")
    xyz = values[:, :3].copy()
    xyz.setflags(write=False)
    sigma = None
    if with_sigma:
        sigma = values[:, 3].copy()
        bad = np.flatnonzero(sigma <= 0.0)
        if bad.size:
            k = int(bad[0])
            raise ConfigError(
                f"{where} line {lines[names[k]]}, column 'sigma' (point {names[k]!r}) = "
                f"{float(sigma[k])!r}; expected a standard uncertainty > 0 (m)"
            )
        sigma.setflags(write=False)
    return PointSet(names=tuple(names), xyz=xyz, sigma=sigma)


def match(
    a: PointSet, b: PointSet
) -> tuple[tuple[str, ...], NDArray[np.intp], NDArray[np.intp], tuple[str, ...], tuple[str, ...]]:
    """Pair the points of two sets by name.

    Returns
    -------
    names : tuple of str
        The n common names, in the order of ``a``.
    ia, ib : numpy.ndarray of int, shape (n,)
        Their positions in ``a`` and in ``b``.
    only_a, only_b : tuple of str
        Names in one set only, each in its own order.
    """
    in_b = {name: i for i, name in enumerate(b.names)}
    names = tuple(name for name in a.names if name in in_b)
    ia = np.array([a.names.index(name) for name in names], dtype=np.intp)
    ib = np.array([in_b[name] for name in names], dtype=np.intp)
    common = set(names)
    only_a = tuple(name for name in a.names if name not in common)
    only_b = tuple(name for name in b.names if name not in common)
    return names, ia, ib, only_a, only_b


def _number(row: list[str], column: int, label: str, where: str) -> float:
    """The cell at ``column`` as a finite float, or a ConfigError naming line and column."""
    cell = row[column].strip() if column < len(row) else ""
    try:
        value = float(cell)
    except ValueError:
        raise ConfigError(f"{where}, column {label!r} = {cell!r}; expected a number (m)") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}, column {label!r} = {cell!r}; expected a finite number (m)")
    return value


# --------------------------------------------------------------------------- rotations


def matrix_from_euler(angles: ArrayLike) -> Array:
    """R = Rz(γ) Ry(β) Rx(α) (MODEL.md §8), from frame t to frame b.

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        (α, β, γ), rad.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    t = np.asarray(angles, dtype=float)
    ca, sa = np.cos(t[..., 0]), np.sin(t[..., 0])
    cb, sb = np.cos(t[..., 1]), np.sin(t[..., 1])
    cg, sg = np.cos(t[..., 2]), np.sin(t[..., 2])
    R = np.empty(t.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 1, 0], R[..., 2, 0] = cg * cb, sg * cb, -sb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 2, 1] = cb * sa
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 2] = cb * ca
    return R


def euler_from_matrix(R: ArrayLike) -> Array:
    """(α, β, γ) with R = Rz(γ) Ry(β) Rx(α), in the module's ranges.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices (orthonormal, det = +1).

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        α, γ ∈ (−π, π], β ∈ [−π/2, π/2], rad; at gimbal lock (cos β <
        :data:`GIMBAL_TOLERANCE`) γ = 0 and α carries α − γ or α + γ.
    """
    M = np.asarray(R, dtype=float)
    cb = np.hypot(M[..., 0, 0], M[..., 1, 0])
    beta = np.arctan2(-M[..., 2, 0], cb)
    alpha = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    gamma = np.arctan2(M[..., 1, 0], M[..., 0, 0])
    lock = cb < GIMBAL_TOLERANCE
    # β = +π/2: R01 = sin(α − γ), R11 = cos(α − γ); β = −π/2: R01 = −sin(α + γ).
    sign = np.where(M[..., 2, 0] < 0.0, 1.0, -1.0)
    alpha = np.where(lock, np.arctan2(sign * M[..., 0, 1], M[..., 1, 1]), alpha)
    gamma = np.where(lock, 0.0, gamma)
    beta = np.where(lock, sign * np.pi / 2, beta)
    # arctan2 gives [−π, π]; map −π to π for the half-open range.
    alpha = np.where(alpha == -np.pi, np.pi, alpha)
    gamma = np.where(gamma == -np.pi, np.pi, gamma)
    return np.stack([alpha, beta, gamma], axis=-1)


# --------------------------------------------------------------------------- least squares


def point_residuals(
    q6: ArrayLike, nominal: ArrayLike, measured: ArrayLike, sigma: ArrayLike | None = None
) -> Array:
    """Weighted point residuals r = (P + R p_k − m_k) / σ_k, stacked.

    Parameters
    ----------
    q6 : array_like, shape (6,)
        (x, y, z) m, (α, β, γ) rad.
    nominal : array_like, shape (K, 3)
        p_k in the platform frame, m.
    measured : array_like, shape (K, 3)
        m_k in the global frame, m.
    sigma : array_like, shape (K,) or scalar, optional
        σ_k, m; None for unweighted residuals (in m).

    Returns
    -------
    numpy.ndarray, shape (3K,)
        (e_1x, e_1y, e_1z, e_2x, ...) / σ_k, dimensionless (m when unweighted);
        ‖r‖² is the objective Σ w_k ‖e_k‖².
    """
    q = np.asarray(q6, dtype=float)
    p = np.asarray(nominal, dtype=float)
    e = q[:3] + p @ matrix_from_euler(q[3:]).T - np.asarray(measured, dtype=float)
    if sigma is not None:
        e = e / np.broadcast_to(np.asarray(sigma, dtype=float), (p.shape[0],))[:, None]
    return e.reshape(-1)


def point_jacobian(q6: ArrayLike, nominal: ArrayLike, sigma: ArrayLike | None = None) -> Array:
    """∂r/∂q of :func:`point_residuals`, analytic.

    ∂e_k/∂(x, y, z) = I and ∂e_k/∂θ_a = W_a × R p_k, with the columns of W
    (Rz Ry x̂, Rz ŷ, ẑ) the axes of α, β, γ (MODEL.md §8's ω).

    Parameters
    ----------
    q6 : array_like, shape (6,)
        (x, y, z) m, (α, β, γ) rad.
    nominal : array_like, shape (K, 3)
        p_k in the platform frame, m.
    sigma : array_like, shape (K,) or scalar, optional
        σ_k, m: rows divided by σ_k as in :func:`point_residuals`.

    Returns
    -------
    numpy.ndarray, shape (3K, 6)
        Rows as the residuals; columns (x, y, z) dimensionless, (α, β, γ) m/rad
        (each divided by σ_k when given).
    """
    q = np.asarray(q6, dtype=float)
    p = np.asarray(nominal, dtype=float)
    k = p.shape[0]
    cb, sb, cg, sg = np.cos(q[4]), np.sin(q[4]), np.cos(q[5]), np.sin(q[5])
    W = np.array([[cg * cb, -sg, 0.0], [sg * cb, cg, 0.0], [-sb, 0.0, 1.0]])
    Rp = p @ matrix_from_euler(q[3:]).T
    J = np.zeros((k, 3, 6))
    J[:, :, :3] = np.eye(3)
    J[:, :, 3:] = np.cross(W.T[None, :, :], Rp[:, None, :]).transpose(0, 2, 1)
    if sigma is not None:
        J = J / np.broadcast_to(np.asarray(sigma, dtype=float), (k,))[:, None, None]
    return J.reshape(3 * k, 6)


# --------------------------------------------------------------------------- the fit


def fit_pose(
    nominal: ArrayLike, measured: ArrayLike,
    sigma: ArrayLike | None = None, sigma_default: float | None = None, *,
    names: Sequence[str] | None = None, reweight: bool = False, field: str = "align",
) -> PoseFit:
    """The pose minimising Σ w_k ‖P + R p_k − m_k‖², by the weighted SVD.

    With centroids p̄ = Σ w p / Σ w and m̄ likewise, H = Σ w_k (p_k − p̄)(m_k − m̄)ᵀ
    = U S Vᵀ gives R = V diag(1, 1, det(V Uᵀ)) Uᵀ (never a reflection) and
    P = m̄ − R p̄ (Kabsch–Umeyama). The covariance is σ̂² (JᵀWJ)⁻¹ with J the
    (3K × 6) :func:`point_jacobian` at the estimate and W = diag(w_k).

    Parameters
    ----------
    nominal : array_like, shape (K, 3)
        p_k in the platform frame t, m.
    measured : array_like, shape (K, 3)
        m_k in the global frame b, m, in the same order.
    sigma : array_like, shape (K,), optional
        σ_k, m, each finite and > 0.
    sigma_default : float, optional
        σ of every point when ``sigma`` is None, m (one of the two is needed).
    names : sequence of str, optional
        The K point names for messages (default ``#1``, ``#2``, ...).
    reweight : bool, optional
        False (default): the σ_k are absolute and σ̂² = 1. True: σ̂² =
        Σ w‖e‖² / (3K − 6), the σ_k then being relative weights.
    field : str, optional
        Configuration field named in error messages.

    Returns
    -------
    PoseFit

    Raises
    ------
    ConfigError
        For shapes that differ or are not (K, 3), non-finite values, K < 3,
        σ_k ≤ 0 or no σ at all, or (near-)collinear nominal points (second
        singular value ≤ :data:`COLLINEAR_TOLERANCE` × the first; the points
        are named).
    """
    p, m, s, point_names = checked_points(nominal, measured, sigma, sigma_default, names, field)
    return fit_subset(p, m, s, point_names, np.arange(p.shape[0]), reweight, field)


def checked_points(
    nominal: ArrayLike, measured: ArrayLike, sigma: ArrayLike | None,
    sigma_default: float | None, names: Sequence[str] | None, field: str,
) -> tuple[Array, Array, Array, tuple[str, ...]]:
    """The validated p (K, 3), m (K, 3), σ (K,) and names, as :func:`fit_pose` checks them."""
    p = np.asarray(nominal, dtype=float)
    m = np.asarray(measured, dtype=float)
    for label, a in (("nominal", p), ("measured", m)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ConfigError(f"{field}.{label} has shape {a.shape}; expected (K, 3) points (m)")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{field}.{label} holds a non-finite value; expected finite m")
    if p.shape != m.shape:
        raise ConfigError(
            f"{field}: nominal {p.shape} and measured {m.shape} points differ in number; "
            "expected the same K points in the same order"
        )
    k = p.shape[0]
    point_names = tuple(names) if names is not None else tuple(f"#{i + 1}" for i in range(k))
    if len(point_names) != k:
        raise ConfigError(f"{field}: {len(point_names)} names for {k} points; expected {k}")
    if k < 3:
        raise ConfigError(
            f"{field}: {k} common point{'' if k == 1 else 's'} "
            f"({', '.join(point_names) or 'none'}); expected at "
            "least 3 non-collinear points to fix a pose"
        )
    if sigma is None:
        if sigma_default is None:
            raise ConfigError(
                f"{field}.sigma: neither per-point sigma nor sigma_default given; expected "
                "the points' standard uncertainty (m)"
            )
        s = np.full(k, float(sigma_default))
        label = "sigma_default"
    else:
        s = np.broadcast_to(np.asarray(sigma, dtype=float), (k,)).copy()
        label = "sigma"
    bad = np.flatnonzero(~(np.isfinite(s) & (s > 0.0)))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"{field}.{label} = {float(s[i])!r} (point {point_names[i]}); expected a finite "
            "standard uncertainty > 0 (m)"
        )
    return p, m, s, point_names


def fit_subset(
    p_all: Array, m_all: Array, s_all: Array, names_all: tuple[str, ...],
    kept: NDArray[np.intp], reweight: bool, field: str,
) -> PoseFit:
    """The weighted Kabsch–Umeyama fit of the points ``kept`` (indices into the ``*_all``)."""
    p, m, s = p_all[kept], m_all[kept], s_all[kept]
    names = tuple(names_all[i] for i in kept)
    w = 1.0 / s**2
    pc = p - w @ p / w.sum()
    mc = m - w @ m / w.sum()
    spread = np.linalg.svd(np.sqrt(w)[:, None] * pc, compute_uv=False)
    if spread[1] <= COLLINEAR_TOLERANCE * spread[0]:
        raise ConfigError(
            f"{field}: the nominal points {', '.join(names)} are (nearly) collinear "
            f"(singular values {spread[0]:.3g}, {spread[1]:.3g}, {spread[2]:.3g}; "
            f"ratio ≤ {COLLINEAR_TOLERANCE:g}); expected at least 3 points not on one line"
        )
    U, _, Vt = np.linalg.svd((w[:, None] * pc).T @ mc)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) >= 0.0 else -1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    P = w @ m / w.sum() - R @ (w @ p / w.sum())
    q6 = np.concatenate([P, euler_from_matrix(R)])
    e = P + p @ R.T - m
    norm = np.linalg.norm(e, axis=1)
    chi2 = float(w @ norm**2)
    scale = chi2 / (3 * kept.size - 6) if reweight else 1.0
    rms = float(np.sqrt(np.mean(norm**2)))
    return PoseFit(names, kept.copy(), P, R, q6, e, norm, rms, chi2, s, scale,
                   _covariance(q6, p, s, scale))


def _covariance(q6: Array, p: Array, s: Array, scale: float) -> Array:
    """σ̂² (JᵀWJ)⁻¹, shape (6, 6); inf where the angles are at gimbal lock."""
    if abs(math.cos(q6[4])) < 1e-9:
        return np.full((6, 6), np.inf)
    Jw = point_jacobian(q6, p, s)
    try:
        C = np.asarray(scale * np.linalg.inv(Jw.T @ Jw), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    return C


def point_uncertainty(q6: ArrayLike, covariance: ArrayLike, nominal: ArrayLike) -> Array:
    """√tr(J_k C J_kᵀ) of each point P + R p_k: where a fitted pose puts it, how uncertain.

    Parameters
    ----------
    q6 : array_like, shape (6,)
        The pose, m and rad.
    covariance : array_like, shape (6, 6)
        Its covariance C (m², m·rad, rad²).
    nominal : array_like, shape (K, 3)
        p_k, platform frame, m.

    Returns
    -------
    ndarray, shape (K,)
        The standard uncertainty of each point's position (the root of the sum
        of its three coordinates' variances), m; ``inf`` where the covariance
        is not finite (at gimbal lock).
    """
    J = point_jacobian(q6, nominal).reshape(-1, 3, 6)
    C = np.asarray(covariance, dtype=float)
    with np.errstate(invalid="ignore"):
        var = np.einsum("kia,ab,kib->k", J, C, J)
    return np.where(np.isfinite(var), np.sqrt(np.clip(var, 0.0, None)), np.inf)
