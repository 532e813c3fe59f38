"""Figures of a comparison: drives and internal force per method, and the feasible polygon."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from allocation.nullspace import nullspace_basis
from studies.compare import MethodRun
from studies.limits_check import bound_scale, tolerance
from studies.plots import (
    LINE_STYLES,
    Series,
    _pyplot,
    bounded_panels,
    coinciding_labels,
    drive_panels,
    internal_force_panel,
    save,
)


def plot_drives_overlay(
    path: Path, runs: list[MethodRun], drive_bounds: np.ndarray, bound: float | None = None
) -> Any:
    """Every method's driving forces against time, one panel per actuator, against its bounds.

    Bounds dashed and labelled per actuator, the region beyond shaded, each
    method's samples beyond a bound marked (:func:`studies.plots.bounded_panels`);
    the methods share a legend below the panels. Returns the figure.
    """
    names = runs[0].result.problem.actuator_names
    series = [Series(r.label, r.result.t, r.result.drive) for r in runs]
    fig = bounded_panels(
        series, drive_panels(names, drive_bounds), "Driving forces by allocation method"
    )
    return save(fig, path, dpi=110)


def plot_internal_force(path: Path, runs: list[MethodRun], bound: float) -> Any:
    """‖f_int‖ against time per method, against its bound r_int; returns the figure."""
    series = [Series(r.label, r.result.t, r.result.internal_force) for r in runs]
    fig = bounded_panels(
        series, [internal_force_panel(bound, series)], "Internal force by allocation method"
    )
    return save(fig, path, dpi=110)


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


def polygon_sample(runs: list[MethodRun], at: float) -> int:
    """Index of the sample nearest to ``at`` (s) that :func:`plot_polygon` draws."""
    return int(np.argmin(np.abs(runs[0].result.t - at)))


def _zoom(
    pts: np.ndarray, lines: list[tuple[np.ndarray, float]], r_int: float, span: float
) -> tuple[np.ndarray, float]:
    """Centre and half-width of the view about the methods' points (k, 2), N.

    Wide enough for every point with a margin (at least 2 % of the overview
    ``span``, so coinciding points still get a view), widened to the nearest
    bound (a drive-bound line a·λ = b, or the disc ‖λ‖ = r_int) when that lies
    within three view widths, so the edge that decides there stays in view;
    never wider than ``span``.
    """
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    spread = float(np.max(np.abs(pts - centre))) if len(pts) else 0.0
    gaps = [abs(float(a @ centre) - b) / float(np.linalg.norm(a)) for a, b in lines]
    gaps.append(abs(r_int - float(np.linalg.norm(centre))))
    half = max(1.6 * spread, 0.02 * span)
    if min(gaps) <= 3 * half:  # a bound near the points: keep its edge in view
        half = max(half, 1.25 * min(gaps))
    return centre, min(half, span)


def _bound_lines(
    ax: Any,
    names: tuple[str, ...],
    slope: np.ndarray,
    rhs: np.ndarray,
    box: tuple[float, ...],
    label: bool,
) -> None:
    """Each drive-bound line slope[a]·λ = rhs[a, side] across ``box`` (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = box
    xs = np.array([x0, x1])
    for a, name in enumerate(names):
        for side, style in ((0, ":"), (1, "--")):
            lim, s = rhs[a, side], slope[a]
            if not np.isfinite(lim) or not np.any(np.abs(s) > 0):
                continue
            centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
            # the line crosses the shown square (half-width h, the box is 4 h each
            # side) iff its offset from the centre is within the square's support;
            # one that only clips a corner (within 10 % of it) is not named
            h = 0.125 * (x1 - x0)
            seen = abs(float(s @ centre) - lim) <= 0.9 * h * float(np.abs(s).sum())
            text = f"{name} {('lower', 'upper')[side]} bound" if label and seen else "_nolegend_"
            if abs(s[1]) >= abs(s[0]):
                ax.plot(xs, (lim - s[0] * xs) / s[1], ls=style, lw=1.0, color=f"C{a}", label=text)
            else:
                ax.plot([lim / s[0]] * 2, [y0, y1], ls=style, lw=1.0, color=f"C{a}", label=text)


def _beyond_at(run: MethodRun, k: int, drive_bounds: np.ndarray, bound: float) -> str:
    """The bounds a method's sample k breaks, as a legend suffix: ``"; beyond 2z upper"``.

    By the limits check's tolerance (:mod:`studies.limits_check`); ``""`` within.
    """
    d = run.result.drive[k]
    lo, hi = np.asarray(drive_bounds, float)[:, 0], np.asarray(drive_bounds, float)[:, 1]
    allowed = tolerance(bound_scale(lo, hi))
    names = run.result.problem.actuator_names
    rows = zip(names, d, lo, hi, allowed, strict=True)
    out = [f"{n} not finite" for n, v, *_ in rows if not np.isfinite(v)]
    rows = zip(names, d, lo, hi, allowed, strict=True)
    out += [f"{n} upper" for n, v, _, h, a in rows if np.isfinite(v) and v - h > a]
    rows = zip(names, d, lo, hi, allowed, strict=True)
    out += [f"{n} lower" for n, v, q, _, a in rows if np.isfinite(v) and q - v > a]
    f_int = run.result.internal_force[k]
    if not np.isfinite(f_int) or f_int - bound > float(tolerance(bound)):
        out.append("‖f_int‖")
    return f"; beyond {', '.join(out)}" if out else ""


def _coinciding(pts: dict[str, np.ndarray], tol: float) -> list[list[str]]:
    """The methods grouped by point: points within ``tol`` (N) of a group's first are one."""
    groups: list[tuple[np.ndarray, list[str]]] = []
    for label, p in pts.items():
        for q, members in groups:
            if np.linalg.norm(p - q) <= tol:
                members.append(label)
                break
        else:
            groups.append((p, [label]))
    return [members for _, members in groups]


def plot_polygon(
    path: Path, runs: list[MethodRun], at: float, drive_bounds: np.ndarray, bound: float
) -> Any:
    """The feasible set in λ-coordinates at the sample nearest to ``at``, with each method's point.

    λ are coordinates in the orthonormal basis N of the null space of G that
    the null-space allocations use (:func:`allocation.nullspace.nullspace_basis`),
    measured from the Moore–Penrose solution, so ‖f_int‖ = ‖λ‖ and the
    internal-force bound is a disc about the origin. The polygon is where
    every drive is within its bounds; each bound is a line in its actuator's
    colour (dashed upper, dotted lower). Left, the overview; right, a zoom
    about the methods' points wide enough for the nearest bound, so methods
    that coincide or lie close stay distinguishable. Drawn with the first
    method's allocation problem (friction differs slightly between methods).
    Returns the figure (written and closed); :func:`polygon_sample` gives the
    sample drawn.
    """
    plt = _pyplot()
    ref = runs[0].result
    k = polygon_sample(runs, at)
    prob = ref.problem
    bases, least_norm = nullspace_basis(prob.matrix, prob.w)  # the allocations' basis
    N, f_mp = bases[k], least_norm[k]  # (m, 2) orthonormal, and G⁺ w
    D, d0 = prob.drive_matrix, prob.drive_offset[k]
    base = D @ f_mp + d0
    slope = D @ N  # drive = base + slope λ
    rhs = np.asarray(drive_bounds, float) - base[:, None]  # slope λ within [rhs_lo, rhs_hi]
    pts = {run.label: N.T @ (run.result.f[k] - f_mp) for run in runs}
    P = np.array(list(pts.values()))
    span = float(max([2.2 * bound, *(2.5 * float(np.linalg.norm(p)) for p in P)]))
    lines = [(slope[a], float(rhs[a, s])) for a in range(len(slope)) for s in (0, 1)]
    lines = [(a, b) for a, b in lines if np.isfinite(b) and np.linalg.norm(a) > 0]
    centre, half = _zoom(P, lines, bound, span)
    broken = {run.label: _beyond_at(run, k, drive_bounds, bound) for run in runs}
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), layout="constrained")
    views = ((np.zeros(2), span, "overview"), (centre, half, "zoom about the methods"))
    markers = "os^Dvp*hX"
    for i, (ax, (c, h, what)) in enumerate(zip(axes, views, strict=True)):
        big = 4 * h
        poly = np.array(
            [
                [c[0] - big, c[1] - big],
                [c[0] + big, c[1] - big],
                [c[0] + big, c[1] + big],
                [c[0] - big, c[1] + big],
            ]
        )
        for a in range(D.shape[0]):
            if np.isfinite(rhs[a, 1]):
                poly = _clip(poly, slope[a], rhs[a, 1])
            if np.isfinite(rhs[a, 0]):
                poly = _clip(poly, -slope[a], -rhs[a, 0])
        if len(poly) >= 3:
            ax.fill(
                poly[:, 0], poly[:, 1], color="tab:green", alpha=0.15, label="drive bounds met"
            )
        elif i == 0:
            ax.text(0.5, 0.95, "no λ meets every drive bound", transform=ax.transAxes, ha="center")
        ax.add_patch(
            plt.Circle(
                (0, 0),
                bound,
                fill=False,
                ls="-",
                lw=1.2,
                color="k",
                label=f"‖f_int‖ ≤ {bound:g} N",
            )
        )
        box = (c[0] - big, c[0] + big, c[1] - big, c[1] + big)
        _bound_lines(ax, prob.actuator_names, slope, rhs, box, label=i == 0)
        for j, (label, p) in enumerate(pts.items()):
            ax.plot(
                p[0],
                p[1],
                markers[j % len(markers)],
                ms=13 - 1.2 * (j % 6),
                mfc="none",
                mew=1.6,
                color=f"C{j % 10}",
                label=f"{label}: λ = ({p[0]:.4g}, {p[1]:.4g}) N{broken[label]}"
                if i == 0
                else "_nolegend_",
            )
        ax.set_xlim(c[0] - h, c[0] + h)
        ax.set_ylim(c[1] - h, c[1] + h)
        ax.set_aspect("equal")
        ax.set_xlabel("λ₁ (N)")
        ax.set_ylabel("λ₂ (N)")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{what} (±{h:.3g} N)", fontsize=9)
    if half < span:
        axes[0].add_patch(
            plt.Rectangle(
                tuple(centre - half), 2 * half, 2 * half, fill=False, lw=0.8, color="0.3"
            )
        )
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right center", fontsize=8)
    notes = [f"{', '.join(g)} coincide" for g in _coinciding(pts, 1e-6 * span) if len(g) > 1]
    if not any(lab.endswith("bound") for lab in axes[0].get_legend_handles_labels()[1]):
        notes.append("no drive bound within view")
    fig.suptitle(
        f"Feasible allocations at t = {ref.t[k]:.4g} s (dashed: upper, dotted: lower drive bound)"
        + (f"\n{'; '.join(notes)}" if notes else ""),
        fontsize=11,
    )
    return save(fig, path, dpi=110)


def plot_margins(path: Path, runs: list[MethodRun], drive_bounds: np.ndarray, bound: float) -> Any:
    """Per sample, each method's largest drive use and ‖f_int‖, each over its bound.

    For a redundancy other than 2, where the feasible set of λ is not planar
    (``compare`` draws this instead of ``polygon.png``). Drive use of actuator
    k is drive_k / ub_k where positive, drive_k / lb_k where negative (bounds
    of opposite signs; 1 = at a bound), its largest over the actuators.
    """
    plt = _pyplot()
    lo, hi = drive_bounds[:, 0], drive_bounds[:, 1]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    uses, internal = [], []
    for run in runs:
        d = run.result.drive
        use = np.where(d >= 0, d / np.where(hi > 0, hi, np.inf), d / np.where(lo < 0, lo, -np.inf))
        uses.append(use.max(axis=1))
        internal.append(run.result.internal_force / bound)
    labels = [r.label for r in runs]
    both = [np.column_stack([u, f]) for u, f in zip(uses, internal, strict=True)]
    shown = coinciding_labels(labels, both)
    for k, run in enumerate(runs):
        style = LINE_STYLES[k % len(LINE_STYLES)]  # curves that coincide stay visible
        top.plot(run.result.t, uses[k], lw=1.1, ls=style, label=shown[k])
        bottom.plot(run.result.t, internal[k], lw=1.1, ls=style, label=shown[k])
    for ax, what in ((top, "largest drive / its bound"), (bottom, f"‖f_int‖ / {bound:g} N")):
        ax.axhline(1.0, color="k", ls="--", lw=0.8, label="at the bound")
        ax.set_ylabel(f"{what} (1)")
        ax.grid(True, alpha=0.3)
    fig.legend(*top.get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=6)
    bottom.set_xlabel("time t (s)")
    fig.suptitle("Margins to the limits by allocation method (dashed: at the bound)")
    return save(fig, path, dpi=110)
