"""``dc-full`` — deformation compatibility as the assembled linear system (MODEL.md §5, §8).

Unknowns: every component of every joint force F (3 n_pos), the small
displacement of the rigid platform δM = (δP, δθ) about its centre of mass (6)
and the slides of the passive axes δd (k, one per passive axis). Equations:

- platform equilibrium, G_full F = w_full (6);
- compatibility at every rod tip and direction c = (i, e),
  [e; r_i × e]ᵀ δM + c_c F_c − δd_c = 0, with δd_c present only along passive
  axes (3 n_pos) — the rod tip follows the platform, the rod bends or shortens
  by c_c F_c (c_A along the rod's own axis, c_L across it, plus an active
  axis's servo compliance), a passive carriage slides freely;
- passive force balances, F_c = known value from friction and inertia (k).

A square system of 3 n_pos + 6 + k equations: 22 for the paper's machine
(12 + 6 + 4), 9 + 6 + 0 = 15 for ``3ppps``, 12 + 6 + 0 = 18 for ``4ppps``.
Any redundancy r = m − 6 ≥ 0 (m = 3 n_pos − k): with r = 0 the platform
equations alone fix F, and δM follows from the compatibility rows.

This is an independent formulation of :mod:`allocation.dc`; the two must agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from allocation.options import DcFullOptions
from allocation.problem import Allocation, AllocationProblem


def system(problem: AllocationProblem) -> tuple[np.ndarray, np.ndarray]:
    """Assemble the batched system A x = b.

    Returns
    -------
    A : ndarray, shape (n, N, N)
    b : ndarray, shape (n, N)
        N = 3 n_pos + 6 + k, k the number of passive components.
    """
    G_full = problem.G_full
    n, _, nc = G_full.shape
    k = problem.passive.size
    size = nc + 6 + k
    A = np.zeros((n, size, size))
    b = np.zeros((n, size))
    A[:, :6, :nc] = G_full
    b[:, :6] = problem.w_full
    rows = 6 + np.arange(nc)
    A[:, 6 : 6 + nc, nc : nc + 6] = np.swapaxes(G_full, 1, 2)
    A[:, rows, np.arange(nc)] = problem.compliance_full
    A[:, 6 + problem.passive, nc + 6 + np.arange(k)] = -1.0
    A[:, 6 + nc + np.arange(k), problem.passive] = 1.0
    b[:, 6 + nc :] = problem.known_value[:, problem.passive]
    return A, b


def allocate(
    problem: AllocationProblem, options: DcFullOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces from the assembled compatibility system (no options)."""
    DcFullOptions.coerce(options)
    A, b = system(problem)
    x = np.linalg.solve(A, b[..., None])[..., 0]
    return Allocation.ok(x[:, problem.unknown])
