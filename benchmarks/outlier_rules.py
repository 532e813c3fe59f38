"""How often the tracker fit's outlier rule drops exactly the bad points: consensus against greedy.

Run:  python benchmarks/outlier_rules.py [--draws 1000] [--seed 7]

Random panels of K points (3.0 × 1.5 × 0.2 m), random poses, noise σ = 0.03 mm
per coordinate; for K = 6 and 8, the share of draws in which
:func:`verification.outliers.fit_with_outliers` (consensus, then greedy
drops) and the greedy rule alone (drop the worst ‖e_k‖/σ_k, fit again; written
here) drop:

- with two gross errors (1–3 mm, random directions): exactly those two;
- with none: any point (a false alarm), and the share of points dropped.

The level is the default ``outlier_sigma = 3`` (‖e_k‖/σ_k > 3.76).
"""

from __future__ import annotations

import argparse

import numpy as np

from verification.outliers import fit_with_outliers, norm_threshold
from verification.tracker import fit_pose, matrix_from_euler

SIGMA = 3e-5
LEVEL = norm_threshold(3.0)


def greedy(nominal: np.ndarray, measured: np.ndarray) -> set[int]:
    """The points the greedy rule alone drops."""
    kept = list(range(len(nominal)))
    while len(kept) > 3:
        fit = fit_pose(nominal[kept], measured[kept], sigma_default=SIGMA)
        if fit.normalised.max() <= LEVEL:
            break
        kept.pop(int(np.argmax(fit.normalised)))
    return set(range(len(nominal))) - set(kept)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    n = args.draws
    for k in (6, 8):
        exact = {"consensus": 0, "greedy": 0}
        alarms = {"consensus": 0, "greedy": 0}
        points = {"consensus": 0, "greedy": 0}
        for _ in range(n):
            nominal = rng.uniform(-0.5, 0.5, (k, 3)) * np.array([3.0, 1.5, 0.2])
            q = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.1, 0.1, 3)]
            clean = q[:3] + nominal @ matrix_from_euler(q[3:]).T
            clean += rng.standard_normal((k, 3)) * SIGMA
            for rule, dropped in (
                ("consensus", {d.index for d in fit_with_outliers(
                    nominal, clean, sigma_default=SIGMA).dropped}),
                ("greedy", greedy(nominal, clean)),
            ):
                alarms[rule] += bool(dropped)
                points[rule] += len(dropped)
            bad = rng.choice(k, 2, replace=False)
            direction = rng.standard_normal((2, 3))
            direction /= np.linalg.norm(direction, axis=1)[:, None]
            measured = clean.copy()
            measured[bad] += rng.uniform(1e-3, 3e-3, (2, 1)) * direction
            truth = set(bad.tolist())
            got = {d.index for d in fit_with_outliers(nominal, measured,
                                                      sigma_default=SIGMA).dropped}
            exact["consensus"] += got == truth
            exact["greedy"] += greedy(nominal, measured) == truth
        for rule in ("consensus", "greedy"):
            print(f"K = {k}, {rule:<9}: two gross errors dropped exactly in "
                  f"{100 * exact[rule] / n:5.1f} % of {n} draws; clean: a false alarm in "
                  f"{100 * alarms[rule] / n:.2f} %, {100 * points[rule] / (n * k):.3f} % of "
                  "the points")


if __name__ == "__main__":
    main()
