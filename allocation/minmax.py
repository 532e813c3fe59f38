"""``minmax`` — joint forces that minimise the largest scaled driving force.

Minimise the largest scaled drive max_k max(drive_k / s⁺_k, −drive_k / s⁻_k) subject to
G f = w, lb ≤ drive ≤ ub and
‖f_int‖₂ ≤ r (MODEL.md §5). Options: :class:`allocation.options.MinmaxOptions`
(``scale`` gives s_k; by default a drive is scaled by its bound on its own
side, ub_k when ≥ 0 and −lb_k when < 0, :class:`allocation.bounds.DriveScales`,
so that 1 is a drive at its bound whichever it is). Two stages:

1. the optimum τ₁ (below for the planar case, redundancy 2; any other is
   one cone programme per sample, :mod:`allocation.conic`);
2. the tie-break (:mod:`allocation.minmax_tiebreak`): of the forces within
   every bound whose largest scaled drive is at most τ₁ (1 + 1e-3) + 1e-9,
   the one of least internal force ‖f_int‖₂. Stage 1's point is often not
   unique, or spends the whole internal-force budget to gain a fraction of
   a newton; stage 2's is unique, never has more internal force than stage
   1's, and is ``mp`` wherever ``mp`` is within the tolerance.

``f_ref`` only picks stage 1's point (the regulariser below) and the point
written at an infeasible sample (:mod:`allocation.least_violation`).

Formulation
-----------
In null-space coordinates f = f_mp + N λ, x = λ / r (:mod:`allocation.qp`),
with the epigraph variable τ:

    minimise τ + (ε/2) ‖x − x_ref‖²
    subject to (A r x + b)_k / s⁺_k ≤ τ ,  −(A r x + b)_k / s⁻_k ≤ τ ,
               [A; −A] x ≤ [ub − b; b − lb] / r ,  ‖x‖ ≤ 1

solved through qpsolvers as a QP, the disc by cutting planes as in ``qp``.

The regulariser is needed: the minimiser of the LP alone is not unique, or
barely so, on this machine. The four rods' drives depend almost only on the
vertical "twist" coordinate of λ and 2x's only on the horizontal "squeeze"
one, so once the rods fix the optimal value λ may slide along a segment on
which the objective is constant (exactly so at α = β = 0) or changes by
1e-8 of itself. With ε = 1e-6 (x and τ are of order 1) the term picks, among
these, a point near f_ref (default ``dc``), which stage 2 then replaces; the
value moves by at most (ε/2) ‖x* − x_ref‖², below 1e-7 of it here.
:mod:`allocation.polygon` (``rule="minmax"``) returns the exact minimum
and, among the minimisers, the one nearest f_ref: stage 1 agrees with it in
value to 1e-7 relative (the tests), and stage 2's value is at most 0.1 %
above it.

Where the disc is active the LP optimum sits at a vertex of the cuts and the
cutting planes converge more slowly than for ``qp`` (about 15 rounds to 1e-9
on the test cases, each re-solving only the samples still outside).

Backend
-------
The default backend is Clarabel (a core dependency) when it is installed,
else OSQP. OSQP's ADMM does not converge on this LP at the 1e-9 tolerances:
on the 2001 samples of the paper case it reached its 1e5-iteration limit on
the block and then on every single sample (92 s, every sample
``SOLVER_FAILED``), where Clarabel, an interior-point method, solves them in
0.3 s. With OSQP, failures are reported, never hidden.

Infeasible samples and solver failures are reported as in ``qp``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
import qpsolvers

from allocation import conic
from allocation.bounds import bounds_from_options, reference_forces, scales
from allocation.minmax_tiebreak import least_internal, objective
from allocation.nullspace import family
from allocation.options import MinmaxOptions
from allocation.planar import project
from allocation.problem import Allocation, AllocationProblem
from allocation.qp import QPBatch, finish, solve_batch, solver_name, solver_settings

log = logging.getLogger(__name__)

#: Weight of the regulariser toward f_ref, in the scaled variables.
REGULARISATION = 1e-6
#: Default backend when clarabel is installed (see the module docstring).
PREFERRED_SOLVER = "clarabel"


def allocate(
    problem: AllocationProblem, options: MinmaxOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces whose largest scaled driving force is within ``optimum_rtol`` of its minimum.

    Of those, the forces of least internal force (:mod:`allocation.minmax_tiebreak`):
    the largest scaled drive is at most τ₁ (1 + optimum_rtol) + 1e-9, τ₁ the
    minimum within the bounds.
    """
    opts = MinmaxOptions.coerce(options)
    bounds = bounds_from_options(problem, opts)
    s = scales(problem, opts, bounds)
    f_ref = reference_forces(problem, opts.f_ref)
    default = PREFERRED_SOLVER if PREFERRED_SOLVER in qpsolvers.available_solvers else "osqp"
    solver = solver_name(default if opts.solver is None else opts.solver)
    if solver == "osqp":
        log.warning("minmax with OSQP: its ADMM converges poorly on this degenerate LP")
    settings = solver_settings(opts.solver_options, solver)
    how = opts.layout
    fam = family(problem, bounds, "minmax")
    if fam.dim != 2:  # no planar kernels: one cone programme per sample
        return least_internal(fam, conic.minmax(problem, fam, f_ref, s), s, opts.optimum_rtol)
    lam_ref = fam.coordinates(f_ref)
    feasible = project(fam, lam_ref)[1]
    sub = fam.take(feasible)
    nf, a = sub.b.shape
    rho = sub.radius[:, None]
    eps = REGULARISATION
    P = np.zeros((nf, 3, 3))
    P[:, 0, 0] = P[:, 1, 1] = eps
    q = np.concatenate([-eps * lam_ref[feasible] / rho, np.ones((nf, 1))], axis=1)
    sp, sn = s.positive, s.negative  # drive / s⁺ ≤ τ and −drive / s⁻ ≤ τ
    H, h = sub.half_planes()
    Gc = np.zeros((nf, 4 * a, 3))
    Gc[:, :a, :2] = sub.A * (rho / sp)[..., None]
    Gc[:, a : 2 * a, :2] = -sub.A * (rho / sn)[..., None]
    Gc[:, : 2 * a, 2] = -1.0
    Gc[:, 2 * a :, :2] = H
    hc = np.concatenate([-sub.b / sp, sub.b / sn, h / rho], axis=1)
    batch = QPBatch(P=P, q=q, Gc=Gc, h=hc)
    solution = solve_batch(batch, solver, settings, how)
    first = finish(problem, fam, lam_ref, feasible, solution.x[:, :2] * rho, solution, solver)
    return least_internal(fam, first, s, opts.optimum_rtol)


__all__ = ["PREFERRED_SOLVER", "REGULARISATION", "allocate", "objective"]
