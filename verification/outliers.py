"""Outliers among laser-tracker points: a consensus of minimal fits, then the greedy drops.

:func:`fit_with_outliers` is :func:`verification.tracker.fit_pose` without the
points whose residual lies beyond the level ``outlier_sigma`` sets
(:func:`norm_threshold`). The least squares of all points spreads one gross
error over every residual, and two spread over each other: dropping the worst
residual and fitting again (the greedy rule) can then drop good points and
keep the bad ones, and with three points left any three fit exactly. So when
the fit of all points has a point beyond the level, the inliers are first
found by consensus (MSAC, Torr and Zisserman 2000): every well-shaped triple
of points (all of them up to :data:`MOST_TRIPLES`, else a seeded sample) is
fitted exactly, and the triple whose fit leaves the smallest truncated cost
Σ_k min(r_k², T_c²) over all points, r_k = ‖e_k‖ / σ_k, wins; its inliers are
fitted by least squares and the points within the level of that fit kept, to
a fixed point. The greedy drops then run from there, and from all points; of
the two results the one that keeps more points is taken (the lower χ² on a
tie), so the consensus never keeps fewer points than the greedy rule alone;
where one of the two ends on collinear points, the other stands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError
from verification.tracker import DroppedPoint, PoseFit, checked_points, fit_subset

__all__ = ["MOST_TRIPLES", "fit_with_outliers", "norm_threshold"]

Array = NDArray[np.float64]

#: Triples of points fitted in the consensus: all of them up to this many, else this
#: many drawn with a fixed seed (the result is reproducible).
MOST_TRIPLES = 2000
#: A triple is fitted only when its second singular value (centred nominal points) is at
#: least this fraction of its first: a thin triangle magnifies the noise at the far points.
TRIPLE_SHAPE = 0.1
#: The consensus truncates each r_k² at (this × the level)²: an exact three-point fit
#: carries the noise of its three points to the others, so good points exceed the level
#: itself more often than in the least squares of many.
CONSENSUS_WIDTH = 2.0


def fit_with_outliers(
    nominal: ArrayLike, measured: ArrayLike,
    sigma: ArrayLike | None = None, sigma_default: float | None = None, *,
    outlier_sigma: float = 3.0, names: Sequence[str] | None = None,
    reweight: bool = False, field: str = "align",
) -> PoseFit:
    """:func:`~verification.tracker.fit_pose` without the points beyond ``outlier_sigma``'s level.

    ``outlier_sigma`` k is the one-coordinate "k sigma": a point is an
    outlier when its 3-D residual norm is as unlikely for σ_k per coordinate
    as a single coordinate beyond k σ_k, ‖e_k‖ / σ_k > √(χ²₃ quantile of
    erf(k / √2)) (:func:`norm_threshold`: 3.76 for k = 3, a false drop per
    point 0.27 % of the time; ‖e_k‖ / σ_k > 3 itself would be 2.9 %). When
    the fit of all points has one, the inliers are found by consensus (the
    module docstring), then the point with the largest ‖e_k‖ / σ_k above the
    level is dropped and the fit repeated, until none exceeds it or three
    points are left (at most K − 3 are dropped). The level uses the given
    σ_k, also when ``reweight`` is True.

    Parameters
    ----------
    nominal, measured, sigma, sigma_default, names, reweight, field
        As :func:`~verification.tracker.fit_pose`.
    outlier_sigma : float, optional
        The threshold in units of σ_k, finite and > 0.

    Returns
    -------
    PoseFit
        The fit of the points kept; ``dropped`` lists the outliers, the
        largest ‖e_k‖ / σ_k in the final fit first (their ``residual`` and
        ``ratio`` are of that fit).

    Raises
    ------
    ConfigError
        As :func:`~verification.tracker.fit_pose`; for a bad ``outlier_sigma``;
        or if dropping an outlier leaves collinear points (the dropped points
        are named).
    """
    level = float(outlier_sigma)
    if not (math.isfinite(level) and level > 0.0):
        raise ConfigError(f"{field}.outlier_sigma = {outlier_sigma!r}; expected a number > 0")
    threshold = norm_threshold(level)
    p, m, s, point_names = checked_points(nominal, measured, sigma, sigma_default, names, field)
    every = np.arange(p.shape[0])
    whole = fit_subset(p, m, s, point_names, every, reweight, field)
    if whole.normalised.max() <= threshold:
        return whole
    found: list[PoseFit] = []
    failure: ConfigError | None = None
    try:
        found.append(_greedy(p, m, s, point_names, whole, threshold, reweight, field))
    except ConfigError as exc:  # its drops left collinear points: the consensus may not
        failure = exc
    start = _consensus(p, m, s, threshold)
    if start is not None and start.size > 3:
        try:
            fit = _admit(p, m, s, point_names, start, threshold, reweight, field)
            found.append(_greedy(p, m, s, point_names, fit, threshold, reweight, field))
        except ConfigError as exc:  # the consensus's points collinear: the greedy result stands
            failure = failure or exc
    if not found:
        assert failure is not None
        raise failure
    best = max(found, key=lambda f: (f.kept.size, -f.chi2))
    return _with_dropped(best, p, m, s, point_names)


def norm_threshold(k: float) -> float:
    """‖e‖ / σ that an isotropic 3-D error of σ per coordinate exceeds as often as |e_x| > k σ.

    √(χ²₃ quantile of erf(k / √2)), by the regularised incomplete gamma
    function (χ²₃'s CDF is P(3/2, x/2)): 3.763 for k = 3, 2.833 for k = 2.
    """
    from scipy.special import erf, gammaincinv

    return float(np.sqrt(2.0 * gammaincinv(1.5, erf(k / np.sqrt(2.0)))))


def _greedy(p: Array, m: Array, s: Array, names: tuple[str, ...], fit: PoseFit,
            threshold: float, reweight: bool, field: str) -> PoseFit:
    """Drop the worst point beyond ``threshold`` and fit again, down to three points."""
    kept, gone = fit.kept, []
    while kept.size > 3:
        ratio = fit.normalised
        worst = int(np.argmax(ratio))
        if ratio[worst] <= threshold:
            break
        gone.append(names[int(kept[worst])])
        kept = np.delete(kept, worst)
        try:
            fit = fit_subset(p, m, s, names, kept, reweight, field)
        except ConfigError as error:
            gone_text = ", ".join(gone)
            raise ConfigError(f"{error} (after dropping the outliers {gone_text})") from error
    return fit


def _consensus(p: Array, m: Array, s: Array, threshold: float) -> NDArray[np.intp] | None:
    """The inliers of the best exact three-point fit (MSAC), or None without a usable triple."""
    k = p.shape[0]
    triples = np.array(list(combinations(range(k), 3)) if math.comb(k, 3) <= MOST_TRIPLES
                       else _drawn_triples(k), dtype=np.intp)
    pc = p[triples] - p[triples].mean(axis=1, keepdims=True)  # (T, 3, 3)
    spread = np.linalg.svd(pc, compute_uv=False)
    triples = triples[spread[:, 1] >= TRIPLE_SHAPE * spread[:, 0]]
    if triples.size == 0:
        return None
    w = 1.0 / s[triples] ** 2  # (T, 3)
    wsum = w.sum(axis=1, keepdims=True)
    p_bar = np.einsum("tk,tkc->tc", w, p[triples]) / wsum
    m_bar = np.einsum("tk,tkc->tc", w, m[triples]) / wsum
    H = np.einsum("tk,tka,tkb->tab", w, p[triples] - p_bar[:, None], m[triples] - m_bar[:, None])
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    flip = np.ones((triples.shape[0], 3))
    flip[:, 2] = np.sign(np.linalg.det(V @ np.swapaxes(U, 1, 2)))
    flip[flip == 0.0] = 1.0
    R = (V * flip[:, None, :]) @ np.swapaxes(U, 1, 2)  # never a reflection
    P = m_bar - np.einsum("tab,tb->ta", R, p_bar)
    e = P[:, None, :] + np.einsum("tab,kb->tka", R, p) - m[None]  # (T, K, 3)
    r2 = np.sum(e**2, axis=2) / s[None] ** 2
    wide = (CONSENSUS_WIDTH * threshold) ** 2
    best = int(np.argmin(np.minimum(r2, wide).sum(axis=1)))
    return np.flatnonzero(r2[best] <= wide).astype(np.intp)


def _drawn_triples(k: int) -> Array:
    """:data:`MOST_TRIPLES` distinct triples of ``range(k)``, by a fixed seed."""
    rng = np.random.default_rng(0)
    seen: set[tuple[int, ...]] = set()
    while len(seen) < MOST_TRIPLES:
        seen.add(tuple(sorted(int(i) for i in rng.choice(k, 3, replace=False))))
    return np.array(sorted(seen), dtype=np.intp)


def _admit(p: Array, m: Array, s: Array, names: tuple[str, ...], kept: NDArray[np.intp],
           threshold: float, reweight: bool, field: str) -> PoseFit:
    """Fit ``kept``, keep every point within ``threshold`` of that fit, to a fixed point."""
    every = np.arange(p.shape[0])
    fit = fit_subset(p, m, s, names, kept, reweight, field)
    for _ in range(p.shape[0]):
        ratio = np.linalg.norm(fit.P + p @ fit.R.T - m, axis=1) / s
        inside = every[ratio <= threshold]
        if inside.size < 3 or np.array_equal(inside, fit.kept):
            break
        fit = fit_subset(p, m, s, names, inside, reweight, field)
    return fit


def _with_dropped(fit: PoseFit, p: Array, m: Array, s: Array,
                  names: tuple[str, ...]) -> PoseFit:
    """``fit`` with the points it does not keep as ``dropped``, the worst first."""
    out = np.setdiff1d(np.arange(p.shape[0]), fit.kept)
    norm = np.linalg.norm(fit.P + p[out] @ fit.R.T - m[out], axis=1)
    order = np.argsort(-(norm / s[out]), kind="stable")
    dropped = tuple(DroppedPoint(names[int(out[i])], int(out[i]), float(norm[i]),
                                 float(norm[i] / s[out[i]])) for i in order)
    return replace(fit, dropped=dropped)
