"""Figures of a comparison: drives and internal force per method, and the feasible polygon."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allocation.nullspace import nullspace_basis
from studies.compare import MethodRun
from studies.plots import _pyplot


def plot_drives_overlay(path: Path, runs: list[MethodRun], drive_bounds: np.ndarray) -> None:
    """Every method's driving forces against time, one panel per actuator, bounds dashed."""
    plt = _pyplot()
    names = runs[0].result.problem.actuator_names
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.0 * len(names)), sharex=True)
    for k, (ax, name) in enumerate(zip(axes, names, strict=True)):
        for run in runs:
            ax.plot(run.result.t, run.result.drive[:, k], lw=1.1, label=run.label)
        lo, hi = drive_bounds[k]
        lims = ax.get_ylim()
        for b in (lo, hi):
            if lims[0] - 0.2 * (lims[1] - lims[0]) <= b <= lims[1] + 0.2 * (lims[1] - lims[0]):
                ax.axhline(b, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"drive {name} (N)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8, ncol=min(len(runs), 5))
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle("Driving forces by allocation method (dashed: bounds within view)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_internal_force(path: Path, runs: list[MethodRun], bound: float) -> None:
    """‖f_int‖ against time per method, with the bound."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    for run in runs:
        ax.plot(run.result.t, run.result.internal_force, lw=1.2, label=run.label)
    ax.axhline(bound, color="k", ls="--", lw=0.8, label=f"bound {bound:g} N")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("internal force ‖f_int‖ (N)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Sutherland–Hodgman: the part of a convex polygon (k, 2) where a·x ≤ b."""
    out = []
    k = len(poly)
    for i in range(k):
        p, q = poly[i], poly[(i + 1) % k]
        fp, fq = a @ p - b, a @ q - b
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            out.append(p + (q - p) * fp / (fp - fq))
    return np.array(out).reshape(-1, 2)


def plot_polygon(
    path: Path, runs: list[MethodRun], at: float, drive_bounds: np.ndarray, bound: float
) -> float:
    """The feasible set in λ-coordinates at the sample nearest to ``at``, with each method's point.

    λ are coordinates in the orthonormal basis N of the null space of G that
    the null-space allocations use (:func:`allocation.nullspace.nullspace_basis`),
    measured from the Moore–Penrose solution, so ‖f_int‖ = ‖λ‖ and the
    internal-force bound is a disc about the origin. The polygon is where
    every drive is within its bounds. Drawn with the first method's
    allocation problem (friction differs slightly between methods).

    Returns
    -------
    float
        The time of the sample drawn, s.
    """
    plt = _pyplot()
    ref = runs[0].result
    k = int(np.argmin(np.abs(ref.t - at)))
    prob = ref.problem
    bases, least_norm = nullspace_basis(prob.matrix, prob.w)  # the allocations' basis
    N, f_mp = bases[k], least_norm[k]  # (m, 2) orthonormal, and G⁺ w
    D, d0 = prob.drive_matrix, prob.drive_offset[k]
    base = D @ f_mp + d0
    slope = D @ N  # drive = base + slope λ
    pts = {run.label: N.T @ (run.result.f[k] - f_mp) for run in runs}
    span = float(max([2.2 * bound, *(2.5 * float(np.linalg.norm(p)) for p in pts.values())]))
    box = np.array([[-span, -span], [span, -span], [span, span], [-span, span]], float)
    poly = box
    for a in range(D.shape[0]):
        lo, hi = drive_bounds[a]
        poly = _clip(poly, slope[a], hi - base[a])
        poly = _clip(poly, -slope[a], base[a] - lo)
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    if len(poly) >= 3:
        ax.fill(poly[:, 0], poly[:, 1], color="tab:green", alpha=0.15, label="drive bounds met")
    else:
        ax.text(0.5, 0.95, "no λ meets every drive bound", transform=ax.transAxes, ha="center")
    circle = plt.Circle(
        (0, 0), bound, fill=False, ls="--", color="k", label=f"‖f_int‖ ≤ {bound:g} N"
    )
    ax.add_patch(circle)
    xs = np.linspace(-span, span, 3)
    for a in range(len(prob.actuator_names)):
        for lim in drive_bounds[a]:
            s = slope[a]
            if abs(s[1]) > 1e-12 * max(abs(s[0]), 1e-300):
                ax.plot(xs, (lim - base[a] - s[0] * xs) / s[1], lw=0.6, color="0.6")
            elif abs(s[0]) > 0:
                ax.axvline((lim - base[a]) / s[0], lw=0.6, color="0.6")
    markers = "os^Dvp*hX"
    for i, (label, p) in enumerate(pts.items()):
        ax.plot(p[0], p[1], markers[i % len(markers)], ms=8, label=label)
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_aspect("equal")
    ax.set_xlabel("λ₁ (N)")
    ax.set_ylabel("λ₂ (N)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"Feasible allocations at t = {ref.t[k]:.4g} s (grey: drive-bound lines)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return float(ref.t[k])


def plot_margins(
    path: Path, runs: list[MethodRun], drive_bounds: np.ndarray, bound: float
) -> None:
    """Per sample, each method's largest drive use and ‖f_int‖, each over its bound.

    For a redundancy other than 2, where the feasible set of λ is not planar
    (``compare`` draws this instead of ``polygon.png``). Drive use of actuator
    k is drive_k / ub_k where positive, drive_k / lb_k where negative (bounds
    of opposite signs; 1 = at a bound), its largest over the actuators.
    """
    plt = _pyplot()
    lo, hi = drive_bounds[:, 0], drive_bounds[:, 1]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for run in runs:
        d = run.result.drive
        use = np.where(d >= 0, d / np.where(hi > 0, hi, np.inf), d / np.where(lo < 0, lo, -np.inf))
        top.plot(run.result.t, use.max(axis=1), lw=1.1, label=run.label)
        bottom.plot(run.result.t, run.result.internal_force / bound, lw=1.1, label=run.label)
    for ax, what in ((top, "largest drive / its bound"), (bottom, f"‖f_int‖ / {bound:g} N")):
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.set_ylabel(what)
        ax.grid(True, alpha=0.3)
    top.legend(loc="best", fontsize=8, ncol=min(len(runs), 5))
    bottom.set_xlabel("time t (s)")
    fig.suptitle("Margins to the limits by allocation method (dashed: at the bound)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
