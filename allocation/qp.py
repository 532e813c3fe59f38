"""``qp`` — joint forces nearest a reference within the drive and internal-force bounds.

Minimise ½ (f − f_ref)ᵀ W (f − f_ref) subject to G f = w, lb ≤ D f + d0 ≤ ub and
‖f_int‖₂ ≤ r (MODEL.md §5, §6). Options: :class:`allocation.options.QpOptions`
(resolved against the problem by :mod:`allocation.bounds`). What follows is
the planar case, a redundancy m − 6 = 2 (the paper's machine); any other is
solved as one cone programme per sample (:mod:`allocation.conic`).

Formulation
-----------
The equality is eliminated with f = f_mp + N λ (:mod:`allocation.nullspace`),
so G f = w holds to rounding whatever the solver's tolerance, and the problem
per sample has two variables x = λ / r:

    minimise ½ xᵀ (Nᵀ W N) x + xᵀ Nᵀ W (f_mp − f_ref) / r
    subject to [A; −A] x ≤ [ub − b; b − lb] / r ,   ‖x‖ ≤ 1 .

The disc ‖x‖ ≤ 1 (‖f_int‖ ≤ r) is not a QP constraint. It is met exactly by
cutting planes: solve with the linear constraints; wherever ‖x‖ > 1 + 1e-9,
add the tangent half-plane uᵀ x ≤ 1 at u = x / ‖x‖ and solve again, until every
sample is within 1e-9 relative. Each cut is implied by the disc, so the
iterates approach the optimum with the disc from outside. The first cut is
placed in advance at the direction of the unconstrained minimiser when that
lies outside the disc (with W = I that is often the last cut needed).

Samples where the unconstrained minimiser x = −P⁻¹ q meets every bound are
answered without the solver (it is the optimum). Samples whose feasible set
is empty are found beforehand, exactly, by the planar geometry of
:mod:`allocation.nullspace`; they are not sent to the solver and are reported
as ``INFEASIBLE``, with f there the point of least drive excess with the
internal-force bound held, nearest f_ref
(:mod:`allocation.least_violation`). A sample the solver fails on is
``SOLVER_FAILED``, with f there the largest-margin point (feasible, not
optimal). A solver's answer that misses a bound by more than 1e-9 of the force
scale counts as a failure.

Layout, decided by measurement
------------------------------
(a) ``layout="sample"``: one qpsolvers call per sample, warm-started from the
previous sample's solution (the λ-coordinates are continuous along a
trajectory); (b) ``layout="block"`` (default): sparse block-diagonal QPs of
:data:`BLOCK_SAMPLES` samples, the cutting-plane rounds re-solving only the
samples that still violate the disc. ``benchmarks/qp_layout.py``, OSQP
(eps 1e-9, polish), one core, seconds; ``paper`` is the paper case with the
default bounds (no bound active, so no solver call at all), ``tight`` the
paper motion with rod 3 at half section and 2z, 4z ≤ 1900 N, where dc's
internal force (about 574 N) exceeds 500 N at every sample and the drive
bounds bite:

======  =======  ==========  ======  =======  ========  =========
case    samples  (a) sample  B = 50  B = 200  B = 1000  B = all
======  =======  ==========  ======  =======  ========  =========
paper   2001     0.013       0.011   0.009    0.010     0.009
paper   20001    0.094       0.078   0.081    0.074     0.081
tight   2001     2.59        0.174   0.127    0.369     0.655
tight   20001    37.4        1.84    1.35     1.61      23.3
======  =======  ==========  ======  =======  ========  =========

Per-sample calls cost about 2 ms each, almost all of it qpsolvers and OSQP
set-up; a single block over every sample is slowed by ADMM's one step size for
thousands of different subproblems (its iteration count grows with the
block). Blocks of 200 samples are the fastest: 20–28 times the per-sample
layout, and it is the default. (OSQP's warm start takes the primal only: it
made the per-sample layout about 7 % slower and the cut rounds of a block
about 5 times slower, so blocks are solved cold.) Both layouts give the same
forces to 5e-13 N.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp
from numpy.typing import NDArray

from allocation import conic
from allocation.bounds import bounds_from_options, reference_forces
from allocation.least_violation import held_least_violation, infeasible_message
from allocation.nullspace import FEASIBILITY_RTOL, Family, family
from allocation.options import QpOptions
from allocation.planar import least_violation, project
from allocation.problem import Allocation, AllocationProblem, SampleStatus, status_array
from allocation.wpinv import weights_from_options
from posture_align.errors import ConfigError

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: Relative tolerance of the disc: a solution with ‖x‖ ≤ 1 + 1e-9 is accepted.
DISC_RTOL = 1e-9
#: A solver's solution may miss a bound by at most 1e-9 of the force scale
#: max(|lb|, |ub|, r) (the solver's own tolerance); beyond that it is a failure.
ACCEPT_RTOL = 1e-9
#: Samples per block QP of the ``block`` layout (measured: see the module docstring).
BLOCK_SAMPLES = 200
#: Largest number of cutting-plane rounds per sample.
MAX_CUTS = 60
#: Backend settings used unless ``solver_options`` overrides them: tight
#: tolerances, so that the result is the optimum to about 1e-9 of the force
#: scale (the variables are scaled by the internal-force bound).
SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    "osqp": {
        "eps_abs": 1e-9,
        "eps_rel": 1e-9,
        "polish": True,
        "max_iter": 100_000,
    },
    "clarabel": {
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_ktratio": 1e-8,
    },
}


def solver_name(name: Any) -> str:
    """The validated qpsolvers backend name (option ``solver``)."""
    if not isinstance(name, str) or name not in qpsolvers.available_solvers:
        raise ConfigError(
            f"allocation.solver: {name!r} is not an available qpsolvers backend; "
            f"available: {', '.join(qpsolvers.available_solvers)}"
        )
    return name


def solver_settings(raw: Any, solver: str) -> dict[str, Any]:
    """Backend keyword arguments: :data:`SOLVER_DEFAULTS` updated by ``solver_options``."""
    if not isinstance(raw, Mapping):
        raise ConfigError(
            f"allocation.solver_options: expected a mapping of {solver} settings, got {raw!r}"
        )
    return {**SOLVER_DEFAULTS.get(solver, {}), **raw}


@dataclass(frozen=True)
class QPBatch:
    """Independent small QPs, one per sample, in scaled variables x.

    minimise ½ xᵀ P x + qᵀ x subject to Gc x ≤ h and ‖x[:2]‖ ≤ a given radius.

    Attributes
    ----------
    P : ndarray, shape (n, v, v)
        Symmetric positive semidefinite Hessians.
    q : ndarray, shape (n, v)
        Linear terms.
    Gc : ndarray, shape (n, c, v)
        Inequality matrices.
    h : ndarray, shape (n, c)
        Inequality right-hand sides.
    """

    P: Array
    q: Array
    Gc: Array
    h: Array


@dataclass(frozen=True)
class BatchSolution:
    """What :func:`solve_batch` returns.

    Attributes
    ----------
    x : ndarray, shape (n, v)
        Solutions (meaningless where ``ok`` is False).
    ok : ndarray of bool, shape (n,)
        Whether the solver succeeded and the disc holds to :data:`DISC_RTOL`.
    reason : list of str
        Why each failed sample failed ('' where ``ok``).
    """

    x: Array
    ok: NDArray[np.bool_]
    reason: list[str]


def _status_text(sol: qpsolvers.Solution) -> str:
    """The backend's status: OSQP's ``info.status``, Clarabel's ``status``."""
    extras = sol.extras if isinstance(sol.extras, dict) else {}
    status = getattr(extras.get("info"), "status", None) or extras.get("status", "not solved")
    return str(status)


def _solve(
    problem: qpsolvers.Problem, solver: str, settings: dict[str, Any], x0: Array | None
) -> tuple[Array | None, str]:
    """One qpsolvers call: the solution, or None and the backend's status."""
    # OSQP 1.x prints "Polishing not needed ..." whatever `verbose` says (osqp
    # issue 785) and qpsolvers warns on every unsolved problem: both are
    # captured here (sys.stdout is swapped, so not thread-safe) and the outcome
    # is returned as a status instead.
    chatter = io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stdout(chatter):
        warnings.simplefilter("ignore")
        try:
            sol = qpsolvers.solve_problem(problem, solver=solver, initvals=x0, **settings)
        except (qpsolvers.QPError, ValueError, ArithmeticError) as exc:
            return None, f"{type(exc).__name__}: {exc}"
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None, _status_text(sol)
    return sol.x, ""


def _solve_samples(
    batch: QPBatch, solver: str, settings: dict[str, Any], disc: float, seed: Array | None
) -> tuple[Array, NDArray[np.bool_], list[str]]:
    n, v = batch.q.shape
    x = np.zeros((n, v))
    ok = np.zeros(n, dtype=bool)
    reason = [""] * n
    x_prev: Array | None = None
    for k in range(n):
        Gk, hk = batch.Gc[k], batch.h[k]
        if seed is not None and np.isfinite(seed[k, 0]):
            cut = np.zeros(v)
            cut[:2] = seed[k]
            Gk, hk = np.vstack([Gk, cut]), np.append(hk, disc)
        xk = x_prev
        for _ in range(MAX_CUTS + 1):
            prob = qpsolvers.Problem(batch.P[k], batch.q[k], Gk, hk)
            xk, why = _solve(prob, solver, settings, xk)
            if xk is None:
                reason[k] = f"solver status {why!r}"
                break
            norm = float(np.hypot(xk[0], xk[1]))
            if norm <= disc * (1.0 + DISC_RTOL):
                ok[k] = True
                break
            cut = np.zeros(v)
            cut[:2] = xk[:2] / norm
            Gk, hk = np.vstack([Gk, cut]), np.append(hk, disc)
        else:
            reason[k] = f"the internal-force disc not met after {MAX_CUTS} cutting planes"
        if xk is not None:
            x[k] = xk
            x_prev = xk if ok[k] else x_prev
    return x, ok, reason


def _block(
    batch: QPBatch,
    rows: NDArray[np.intp],
    cut_sample: NDArray[np.intp],
    cut_u: Array,
    disc: float,
) -> qpsolvers.Problem:
    """The block-diagonal QP of samples ``rows`` with the cuts (local sample index, u)."""
    nb = rows.size
    _, v = batch.q.shape
    c = batch.h.shape[1]
    base = (np.arange(nb) * v)[:, None, None]
    iv = np.arange(v)
    Pr = np.broadcast_to(base + iv[None, :, None], (nb, v, v)).ravel()
    Pc = np.broadcast_to(base + iv[None, None, :], (nb, v, v)).ravel()
    P = sp.csc_matrix((batch.P[rows].ravel(), (Pr, Pc)), shape=(nb * v, nb * v))
    first_row = (np.arange(nb) * c)[:, None, None]
    Gr = np.broadcast_to(first_row + np.arange(c)[None, :, None], (nb, c, v))
    Gcol = np.broadcast_to(base + iv[None, None, :], (nb, c, v))
    nk = cut_sample.size
    data = np.concatenate([batch.Gc[rows].ravel(), cut_u.ravel()])
    r_idx = np.concatenate([Gr.ravel(), np.repeat(nb * c + np.arange(nk), 2)])
    c_idx = np.concatenate([Gcol.ravel(), (cut_sample[:, None] * v + np.arange(2)).ravel()])
    keep = data != 0.0
    Gm = sp.csc_matrix((data[keep], (r_idx[keep], c_idx[keep])), shape=(nb * c + nk, nb * v))
    h = np.concatenate([batch.h[rows].ravel(), np.full(nk, disc)])
    return qpsolvers.Problem(P, batch.q[rows].ravel(), Gm, h)


def _solve_block(
    batch: QPBatch, solver: str, settings: dict[str, Any], disc: float, seed: Array | None
) -> tuple[Array, NDArray[np.bool_], list[str]]:
    n, v = batch.q.shape
    x = np.zeros((n, v))
    ok = np.zeros(n, dtype=bool)
    reason = [""] * n
    active = np.arange(n)
    if seed is None:
        cut_sample, cut_u = np.zeros(0, dtype=np.intp), np.zeros((0, 2))
    else:
        cut_sample = np.flatnonzero(np.isfinite(seed[:, 0]))
        cut_u = seed[cut_sample]
    # No warm start between rounds: OSQP's takes the primal iterate only, which
    # measured about 5 times more ADMM iterations in the cut rounds than a cold start.
    for rounds in range(MAX_CUTS + 1):
        local = np.full(n, -1)
        local[active] = np.arange(active.size)
        mine = local[cut_sample] >= 0
        prob = _block(batch, active, local[cut_sample[mine]], cut_u[mine], disc)
        xs, why = _solve(prob, solver, settings, None)
        if xs is None:
            log.info("block QP of %d samples failed (%s); solving one by one", active.size, why)
            xa, oka, ra = _solve_samples(
                QPBatch(batch.P[active], batch.q[active], batch.Gc[active], batch.h[active]),
                solver,
                settings,
                disc,
                None if seed is None else seed[active],
            )
            x[active], ok[active] = xa, oka
            for i, k in enumerate(active):
                reason[k] = ra[i]
            return x, ok, reason
        xa = xs.reshape(active.size, v)
        x[active] = xa
        norm = np.hypot(xa[:, 0], xa[:, 1])
        out = norm > disc * (1.0 + DISC_RTOL)
        ok[active[~out]] = True
        log.debug("cutting-plane round %d: %d of %d samples off the disc", rounds, out.sum(), n)
        if not out.any():
            return x, ok, reason
        cut_sample = np.concatenate([cut_sample, active[out]])
        cut_u = np.concatenate([cut_u, xa[out, :2] / norm[out, None]])
        active = active[out]
    for k in active:
        reason[k] = f"the internal-force disc not met after {MAX_CUTS} cutting planes"
    return x, ok, reason


def solve_batch(
    batch: QPBatch,
    solver: str,
    settings: dict[str, Any],
    how: str,
    disc: float = 1.0,
    seed: Array | None = None,
) -> BatchSolution:
    """Solve every sample's QP, the disc ‖x[:2]‖ ≤ 1 by cutting planes.

    Parameters
    ----------
    batch : QPBatch
        The problems.
    solver : str
        qpsolvers backend.
    settings : dict
        Backend keyword arguments.
    how : {"block", "sample"}
        One block-diagonal QP, or one QP per sample with warm start.
    disc : float
        Radius of the disc on x[:2].
    seed : ndarray, shape (n, 2), optional
        A first cutting plane u per sample (unit vectors; NaN rows for none).
    """
    if batch.q.shape[0] == 0:
        return BatchSolution(np.zeros(batch.q.shape), np.zeros(0, dtype=bool), [])
    if how == "sample":
        return BatchSolution(*_solve_samples(batch, solver, settings, disc, seed))
    n, v = batch.q.shape
    x, ok, reason = np.zeros((n, v)), np.zeros(n, dtype=bool), []
    for start in range(0, n, BLOCK_SAMPLES):
        s = slice(start, min(start + BLOCK_SAMPLES, n))
        part = QPBatch(batch.P[s], batch.q[s], batch.Gc[s], batch.h[s])
        first = None if seed is None else seed[s]
        x[s], ok[s], r = _solve_block(part, solver, settings, disc, first)
        reason += r
    return BatchSolution(x, ok, reason)


def finish(
    problem: AllocationProblem,
    fam: Family,
    lam_ref: Array,
    feasible: NDArray[np.bool_],
    lam_solved: Array,
    solution: BatchSolution,
    solver: str,
) -> Allocation:
    """Assemble the allocation: solved samples, infeasible and failed ones reported.

    Parameters
    ----------
    problem : AllocationProblem
        The problem (for times).
    fam : Family
        The solution family, all samples.
    lam_ref : ndarray, shape (n, 2)
        Reference coordinates (for the least-violation points).
    feasible : ndarray of bool, shape (n,)
        Samples sent to the solver.
    lam_solved : ndarray, shape (n_feasible, 2)
        Their solutions, λ, N.
    solution : BatchSolution
        The solver's outcome on them.
    solver : str
        Backend name, for messages.
    """
    n = problem.n
    lam = np.zeros((n, 2))
    status = status_array(n)
    fidx = np.flatnonzero(feasible)
    reason = list(solution.reason)
    if fidx.size:
        # Trust but verify: a solution outside the bounds by more than the
        # solver's tolerance is a failure, not an answer (osqp issue 790).
        worst = np.min(fam.take(fidx).margins(lam_solved), axis=1)
        scale = fam.tolerance[fidx] / FEASIBILITY_RTOL
        off = solution.ok & (worst < -ACCEPT_RTOL * scale)
        for i in np.flatnonzero(off):
            reason[i] = f"the solution misses a bound by {-worst[i]:.3g} N"
        ok = solution.ok & ~off
    else:
        ok = solution.ok
    failed = np.zeros(n, dtype=bool)
    failed[fidx[~ok]] = True
    lam[fidx] = lam_solved
    if failed.any():  # feasible samples: the point of largest margin nearest λ_ref
        lam[failed] = least_violation(fam.take(failed), lam_ref[failed])[0]
    if (~feasible).any():  # the least drive excess, the internal force held
        lam[~feasible] = held_least_violation(fam.take(~feasible), lam_ref[~feasible])[0]
    status[~feasible] = SampleStatus.INFEASIBLE
    status[failed] = SampleStatus.SOLVER_FAILED
    parts = []
    if (~feasible).any():
        parts.append(infeasible_message(problem, fam, ~feasible, lam))
    if failed.any():
        k = int(np.flatnonzero(failed)[0])
        why = reason[int(np.searchsorted(fidx, k))]
        parts.append(
            f"solver {solver} failed at {int(failed.sum())} of {n} samples; first at sample "
            f"{k} (t = {problem.t[k]:.6g} s): {why}; the largest-margin point is returned there"
        )
    return Allocation(fam.forces(lam), status, "; ".join(parts))


def allocate(
    problem: AllocationProblem, options: QpOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces nearest f_ref (weighted) that hold the platform within the bounds."""
    opts = QpOptions.coerce(options)
    bounds = bounds_from_options(problem, opts)
    f_ref = reference_forces(problem, opts.f_ref)
    weights = weights_from_options(problem, opts)
    W = np.broadcast_to(weights, f_ref.shape)
    solver = solver_name(opts.solver)
    settings = solver_settings(opts.solver_options, solver)
    how = opts.layout
    if problem.m - 6 != 2:  # no planar kernels: one cone programme per sample
        return conic.qp(problem, bounds, f_ref, weights)
    fam = family(problem, bounds, "qp")
    lam_ref = fam.coordinates(f_ref)
    feasible = project(fam, lam_ref)[1]
    sub = fam.take(feasible)
    rho = sub.radius
    N = sub.N
    WN = W[feasible][..., None] * N
    P = np.swapaxes(N, 1, 2) @ WN
    q = np.einsum("nmd,nm->nd", WN, sub.f_mp - f_ref[feasible]) / rho[:, None]
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    H, h = sub.half_planes()
    # Where the unconstrained minimiser meets every bound it is the answer; the
    # solver gets the other samples, with a first cut at the disc's tangent in
    # the direction of the unconstrained minimiser.
    x_free = -np.linalg.solve(P, q[..., None])[..., 0]
    inside = np.all(sub.margins(x_free * rho[:, None]) >= -sub.tolerance[:, None], axis=1)
    norm = np.linalg.norm(x_free, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        seed = np.where((norm > 1.0)[:, None], x_free / norm[:, None], np.nan)
    todo = ~inside
    batch = QPBatch(P=P[todo], q=q[todo], Gc=H[todo], h=h[todo] / rho[todo, None])
    part = solve_batch(batch, solver, settings, how, seed=seed[todo])
    x = x_free.copy()
    x[todo] = part.x
    ok = np.ones(sub.n, dtype=bool)
    ok[todo] = part.ok
    reason = [""] * sub.n
    for i, k in enumerate(np.flatnonzero(todo)):
        reason[k] = part.reason[i]
    solution = BatchSolution(x, ok, reason)
    return finish(problem, fam, lam_ref, feasible, x * rho[:, None], solution, solver)
