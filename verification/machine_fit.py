"""The measured and the reachable pose on the machine (MODEL.md §9).

The free fit of :mod:`verification.tracker` gives six coordinates; the machine
can only be where its closure (MODEL.md §8) allows. Here the same point least
squares is solved over the machine's independent coordinates q, the pose
q6(q) = :meth:`~dynamics.pose.PoseCoordinates.full` (dependent coordinates
from the closure):

- :func:`fit_on_machine` — the measured pose on the machine, min_q
  Σ w_k ‖P(q) + R(q) p_k − m_k‖², Gauss–Newton (``scipy.optimize.least_squares``)
  from the free fit, with the covariance (J_qᵀ W J_q)⁻¹ of q and
  A (J_qᵀ W J_q)⁻¹ Aᵀ of the six coordinates, A = ∂q6/∂q;
- :func:`reachable_pose` — the pose closest to target points m*_k, first
  without strokes (least squares), then, if a joint leaves its stroke, within
  them: ``scipy.optimize.minimize(method="SLSQP")`` with d_lo ≤ d(q) ≤ d_hi.

A = ∂q6/∂q is exact: the independent columns are unit vectors and the
dependent ones solve J_d A_d = −J_i of the closure's constraint Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize

from dynamics.mechanism import Mechanism
from dynamics.pose import FULL_COORDINATES
from posture_align.errors import InfeasibleError, SolverError
from verification.tracker import point_jacobian, point_residuals

__all__ = [
    "STROKE_TOLERANCE", "MachineFit", "also_beyond", "Reach", "StrokeExcess", "fit_on_machine",
    "full_pose", "independent", "joint_displacements", "joint_jacobian", "pose_jacobian",
    "inner_strokes", "nearest_within_strokes", "reachable_pose", "stroke_excess",
    "stroke_excess_of",
]

Array = NDArray[np.float64]

#: A joint displacement within this of a stroke bound counts as on it, m
#: (SLSQP meets its constraints to about 1e-10 m here; 1 nm is far below any tolerance).
STROKE_TOLERANCE = 1e-9
#: How far inside its strokes :func:`nearest_within_strokes` puts a pose, m: more than
#: ``STROKE_TOLERANCE``, so that the pose is within them to the planner's 1e-12 m.
INSIDE_MARGIN = 1e-8
#: Stopping tolerances of the least squares (relative; the residuals are O(1) after scaling).
_TOL = 1e-14


def full_pose(mech: Mechanism, q: ArrayLike, guess: ArrayLike | None = None) -> Array:
    """The six coordinates (x, y, z, α, β, γ), shape (6,), of independent coordinates ``q``.

    ``guess`` (6,) starts the closure's Newton solve where the layout needs one.
    """
    qq = np.asarray(q, dtype=float).reshape(1, -1)
    g = None if guess is None else np.asarray(guess, dtype=float).reshape(1, 6)
    return np.asarray(mech.coordinates.full(qq, mech.closure, g)[0], dtype=float)


def independent(mech: Mechanism, q6: ArrayLike) -> Array:
    """The machine's independent coordinates, shape (dimension,), of a six-coordinate pose."""
    q = np.asarray(q6, dtype=float)
    return np.array([q[FULL_COORDINATES.index(n)] for n in mech.coordinates.names])


def pose_jacobian(mech: Mechanism, q6: ArrayLike) -> Array:
    """A = ∂q6/∂q, shape (6, dimension), at a pose on the machine.

    Independent rows are unit vectors; dependent rows solve J_d A_d = −J_i
    (least squares, so dependent constraints are allowed).
    """
    q = np.asarray(q6, dtype=float)
    names = mech.coordinates.names
    ind = [FULL_COORDINATES.index(n) for n in names]
    dep = [k for k in range(6) if k not in ind]
    A = np.zeros((6, len(ind)))
    A[ind, np.arange(len(ind))] = 1.0
    if dep and mech.closure.count:
        J = mech.closure.jacobian(q[None])[0]
        A[dep] = -np.linalg.lstsq(J[:, dep], J[:, ind], rcond=None)[0]
    return A


def joint_displacements(mech: Mechanism, q6: ArrayLike) -> Array:
    """d_ij = (P + R λ_i − O_i)·n_j of every joint, shape (n_joints,), m."""
    S = point_residuals(q6, mech.anchors, mech.origins).reshape(-1, 3)
    return np.asarray(S[mech.joint_positioner, mech.joint_direction], dtype=float)


def joint_jacobian(mech: Mechanism, q6: ArrayLike) -> Array:
    """∂d/∂q6 of :func:`joint_displacements`, shape (n_joints, 6)."""
    J = point_jacobian(q6, mech.anchors).reshape(-1, 3, 6)
    return np.asarray(J[mech.joint_positioner, mech.joint_direction], dtype=float)


@dataclass(frozen=True, eq=False)
class MachineFit:
    """The measured pose on the machine.

    Attributes
    ----------
    q : numpy.ndarray, shape (dimension,)
        The independent coordinates (``Mechanism.coordinates.names``), m and rad.
    q6 : numpy.ndarray, shape (6,)
        The six coordinates, dependent ones from the closure.
    residuals, residual_norm : numpy.ndarray, shapes (K, 3) and (K,)
        e_k = P + R p_k − m_k and ‖e_k‖, m.
    rms, chi2 : float
        sqrt(mean ‖e_k‖²), m, and Σ w_k ‖e_k‖².
    covariance_q : numpy.ndarray, shape (dimension, dimension)
        (J_qᵀ W J_q)⁻¹ of q (absolute σ_k).
    covariance : numpy.ndarray, shape (6, 6)
        A covariance_q Aᵀ of the six coordinates (rank dimension).
    """

    q: Array
    q6: Array
    residuals: Array
    residual_norm: Array
    rms: float
    chi2: float
    covariance_q: Array
    covariance: Array


def _stack(mech: Mechanism, nominal: Array, goal: Array, scale: Array, start6: Array) -> Any:
    """The scaled residual r(q) and its Jacobian, the closure solve warm-started."""
    last = {"q6": start6}

    def pose(q: Array) -> Array:
        q6 = full_pose(mech, q, last["q6"])
        last["q6"] = q6
        return q6

    def fun(q: Array) -> Array:
        return point_residuals(pose(q), nominal, goal, scale)

    def jac(q: Array) -> Array:
        q6 = pose(q)
        return point_jacobian(q6, nominal, scale) @ pose_jacobian(mech, q6)

    return fun, jac, pose


def _least_squares(mech: Mechanism, nominal: Array, goal: Array, scale: Array,
                   start6: Array) -> tuple[Array, Array]:
    """min_q ‖r(q)‖² from the independent coordinates of ``start6``: q and q6."""
    fun, jac, pose = _stack(mech, nominal, goal, scale, start6)
    sol = least_squares(fun, independent(mech, start6), jac=jac, method="lm",
                        xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=1000)
    if not np.all(np.isfinite(sol.x)):
        raise SolverError(f"the point least squares on the machine failed: {sol.message}")
    return np.asarray(sol.x, dtype=float), pose(sol.x)


def fit_on_machine(mech: Mechanism, nominal: ArrayLike, measured: ArrayLike,
                   sigma: ArrayLike, start: ArrayLike) -> MachineFit:
    """The least squares of the measured points over the machine's independent coordinates.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    nominal, measured : array_like, shape (K, 3)
        p_k (platform frame) and m_k (global frame), m; the points kept by the free fit.
    sigma : array_like, shape (K,)
        σ_k, m (absolute: the covariance is not rescaled).
    start : array_like, shape (6,)
        The free fit's six coordinates, where the iteration starts.

    Returns
    -------
    MachineFit
    """
    p = np.asarray(nominal, dtype=float)
    m = np.asarray(measured, dtype=float)
    s = np.asarray(sigma, dtype=float)
    q, q6 = _least_squares(mech, p, m, s, np.asarray(start, dtype=float))
    A = pose_jacobian(mech, q6)
    Jq = point_jacobian(q6, p, s) @ A
    try:
        Cq: Array = np.asarray(np.linalg.inv(Jq.T @ Jq), dtype=np.float64)
    except np.linalg.LinAlgError:
        Cq = np.full((q.size, q.size), np.inf)
    e = point_residuals(q6, p, m).reshape(-1, 3)
    norm = np.linalg.norm(e, axis=1)
    return MachineFit(q=q, q6=q6, residuals=e, residual_norm=norm,
                      rms=float(np.sqrt(np.mean(norm**2))), chi2=float(np.sum((norm / s) ** 2)),
                      covariance_q=Cq, covariance=A @ Cq @ A.T)


@dataclass(frozen=True)
class StrokeExcess:
    """A joint the target needs beyond its stroke.

    Its ``joint`` name, the displacement ``needed`` at the stroke-free optimum,
    the ``bound`` it passes and the ``excess`` beyond it (m, > 0).
    """

    joint: str
    needed: float
    bound: float
    excess: float


@dataclass(frozen=True, eq=False)
class Reach:
    """The pose on the machine closest to target points, within the strokes.

    Attributes
    ----------
    q, q6 : numpy.ndarray, shapes (dimension,) and (6,)
        The reachable pose.
    deviation : numpy.ndarray, shape (K, 3)
        P + R p_k − m*_k there, m: what this machine cannot correct.
    d : numpy.ndarray, shape (n_joints,)
        Its joint displacements, m.
    free_q6, free_deviation, free_d : numpy.ndarray
        The same for the stroke-free optimum (the least squares without strokes).
    excess : tuple of StrokeExcess
        The joints the stroke-free optimum would move beyond their strokes
        (empty: the strokes are not active and the two poses are the same).
    active : tuple of str
        Joints on a stroke bound at the reachable pose.
    """

    q: Array
    q6: Array
    deviation: Array
    d: Array
    free_q6: Array
    free_deviation: Array
    free_d: Array
    excess: tuple[StrokeExcess, ...]
    active: tuple[str, ...]


def stroke_excess(mech: Mechanism, stroke: Array, d: Array) -> tuple[StrokeExcess, ...]:
    """The joints whose displacement ``d`` (n_joints,) lies beyond ``stroke`` (n_joints, 2), m."""
    return stroke_excess_of(mech.joint_names, stroke, d)


def stroke_excess_of(
    names: tuple[str, ...], stroke: Array, d: Array, tolerance: float = STROKE_TOLERANCE
) -> tuple[StrokeExcess, ...]:
    """:func:`stroke_excess` by joint names (n_joints,), for a caller without the machine.

    ``tolerance`` (m) is how far past a bound a joint may be and count as on it.
    """
    out = []
    for j, name in enumerate(names):
        lo, hi = stroke[j]
        if d[j] > hi + tolerance:
            out.append(StrokeExcess(name, float(d[j]), float(hi), float(d[j] - hi)))
        elif d[j] < lo - tolerance:
            out.append(StrokeExcess(name, float(d[j]), float(lo), float(lo - d[j])))
    return tuple(out)


def also_beyond(beyond: tuple[StrokeExcess, ...], named: StrokeExcess) -> str:
    """``"; also beyond its stroke: 1z 2z"``: the joints of ``beyond`` but ``named``, or ``""``."""
    rest = [b.joint for b in beyond if b is not named]
    return f"; also beyond its stroke: {' '.join(rest)}" if rest else ""


def reachable_pose(mech: Mechanism, stroke: ArrayLike, nominal: ArrayLike, target: ArrayLike,
                   start: ArrayLike, scale: float = 1e-3,
                   within: ArrayLike | None = None) -> Reach:
    """The pose on the machine closest to ``target`` in the least squares of the points.

    min_q Σ_k ‖P(q) + R(q) p_k − m*_k‖² (equal weights: the target is
    geometry, not a measurement), first without strokes; if that pose moves a
    joint past its stroke by any amount, again subject to d_lo ≤ d(q) ≤ d_hi
    with each bound moved :data:`INSIDE_MARGIN` inward (:func:`inner_strokes`:
    the planner holds a motion's ends to the strokes within 1e-12 m) by SLSQP,
    started from it, and, if SLSQP ends outside the strokes from there (a
    target far out of reach), from ``within``. ``excess`` names the joints past
    by more than :data:`STROKE_TOLERANCE`.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    stroke : array_like, shape (n_joints, 2)
        [d_lo, d_hi] of every joint, m.
    nominal, target : array_like, shape (K, 3)
        p_k (platform frame) and m*_k (global frame), m.
    start : array_like, shape (6,)
        Where the iteration starts (the target pose's six coordinates).
    scale : float, optional
        Residual scale, m (only for the solver's numerics).
    within : array_like, shape (6,), optional
        A pose on the machine within (or near) the strokes, the second start
        (the measured pose).

    Returns
    -------
    Reach

    Raises
    ------
    InfeasibleError
        If no pose within the strokes is found (SLSQP ends outside them from
        every start), naming the joints the stroke-free optimum would need
        beyond their strokes.
    """
    p = np.asarray(nominal, dtype=float)
    m = np.asarray(target, dtype=float)
    lim = np.asarray(stroke, dtype=float)
    s = np.full(p.shape[0], float(scale))
    q_free, q6_free = _least_squares(mech, p, m, s, np.asarray(start, dtype=float))
    d_free = joint_displacements(mech, q6_free)
    dev_free = point_residuals(q6_free, p, m).reshape(-1, 3)
    excess = stroke_excess(mech, lim, d_free)
    q, q6 = q_free, q6_free
    past = bool(np.any((d_free > lim[:, 1]) | (d_free < lim[:, 0])))
    if past:  # by any amount: the planner holds the strokes to 1e-12 m
        # residuals and constraints in units of the excess: O(1) for SLSQP's line search
        wide = np.full_like(s, max([float(scale), *(x.excess for x in excess)]))
        starts = [(q_free, q6_free)]
        if within is not None:
            q6_in = np.asarray(within, dtype=float)
            starts.append((independent(mech, q6_in), q6_in))
        for k, (q0, q6_0) in enumerate(starts):
            try:  # within the strokes moved INSIDE_MARGIN inward: inside them, not on them
                q, q6 = _within_strokes(mech, inner_strokes(lim), p, m, wide, q0, q6_0)
                break
            except InfeasibleError:
                if k == len(starts) - 1:
                    named = excess or stroke_excess_of(mech.joint_names, lim, d_free, 0.0)
                    worst = max(named, key=lambda x: x.excess)
                    raise InfeasibleError(
                        f"no pose within the strokes found near the target: without strokes "
                        f"it needs joint {worst.joint} at d = {worst.needed:.6g} m, "
                        f"{worst.excess:.4g} m beyond its stroke bound {worst.bound:g} m"
                        f"{also_beyond(named, worst)}") from None
    d = joint_displacements(mech, q6)
    active = tuple(
        name for j, name in enumerate(mech.joint_names)
        if min(d[j] - lim[j, 0], lim[j, 1] - d[j]) <= 1e3 * STROKE_TOLERANCE
    ) if past else ()
    return Reach(q=q, q6=q6, deviation=point_residuals(q6, p, m).reshape(-1, 3), d=d,
                 free_q6=q6_free, free_deviation=dev_free, free_d=d_free, excess=excess,
                 active=active)


def nearest_within_strokes(mech: Mechanism, stroke: ArrayLike, nominal: ArrayLike,
                           q6: ArrayLike) -> Reach:
    """The pose within the strokes whose points are closest to those of the pose ``q6``.

    min_q Σ_k ‖P(q) + R(q) p_k − (P₀ + R₀ p_k)‖² subject to the strokes, each
    bound moved :data:`INSIDE_MARGIN` inward (at most a quarter of the
    stroke): :func:`reachable_pose` with the points of ``q6`` as its target.
    For a measured pose a few µm past an end stop (the tracker's noise, not
    a move of the machine), the pose a motion can start from.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    stroke : array_like, shape (n_joints, 2)
        [d_lo, d_hi] of every joint, m.
    nominal : array_like, shape (K, 3)
        p_k, platform frame, m: the points whose distance is minimised.
    q6 : array_like, shape (6,)
        The pose to move onto the strokes, on the machine (its closure met).

    Returns
    -------
    Reach
        ``q6`` itself (``excess`` empty) when its joints are within the strokes.

    Raises
    ------
    InfeasibleError
        If no pose within the strokes is found.
    """
    lim = np.asarray(stroke, dtype=float)
    p = np.asarray(nominal, dtype=float)
    start = np.asarray(q6, dtype=float)
    return reachable_pose(mech, lim, p, point_residuals(start, p, np.zeros_like(p))
                          .reshape(-1, 3), start)


def inner_strokes(stroke: Array) -> Array:
    """The strokes (n_joints, 2), m, each bound moved :data:`INSIDE_MARGIN` inward.

    At most a quarter of the stroke: a pose solved within them is within the
    strokes themselves, to the planner's 1e-12 m.
    """
    margin = np.minimum(INSIDE_MARGIN, 0.25 * (stroke[:, 1] - stroke[:, 0]))
    return np.column_stack([stroke[:, 0] + margin, stroke[:, 1] - margin])


def _within_strokes(mech: Mechanism, lim: Array, p: Array, m: Array, s: Array,
                    q0: Array, q6_0: Array) -> tuple[Array, Array]:
    """SLSQP: min ½‖r(q)‖² / K subject to d_lo ≤ d(q) ≤ d_hi, from q0.

    Constraints in units of the residual scale and the objective per point keep
    both O(1) for the line search.
    """
    fun, jac, pose = _stack(mech, p, m, s, q6_0)
    unit, k = float(s[0]), float(p.shape[0])

    def d_of(q: Array) -> Array:
        return joint_displacements(mech, pose(q)) / unit

    def d_jac(q: Array) -> Array:
        q6 = pose(q)
        return joint_jacobian(mech, q6) @ pose_jacobian(mech, q6) / unit

    lo, hi = lim[:, 0] / unit, lim[:, 1] / unit
    constraints = [
        {"type": "ineq", "fun": lambda q: d_of(q) - lo, "jac": d_jac},
        {"type": "ineq", "fun": lambda q: hi - d_of(q), "jac": lambda q: -d_jac(q)},
    ]
    sol = minimize(lambda q: 0.5 * float(fun(q) @ fun(q)) / k, q0,
                   jac=lambda q: jac(q).T @ fun(q) / k, method="SLSQP",
                   constraints=constraints, options={"ftol": 1e-15, "maxiter": 500})
    q = np.asarray(sol.x, dtype=float)
    q6 = pose(q)
    left = stroke_excess(mech, lim, joint_displacements(mech, q6))
    if left:
        worst = max(left, key=lambda x: x.excess)
        raise InfeasibleError(
            f"no pose within the strokes found near the target ({sol.message}): joint "
            f"{worst.joint} stays {worst.excess:.3g} m beyond its bound {worst.bound:g} m"
        )
    return q, q6
