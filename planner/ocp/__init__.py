"""Optimal-control planning with CasADi and IPOPT (MODEL.md §6).

The subpackage, by job:

- :mod:`~planner.ocp.problem` — :class:`OcpProblem`, :class:`OcpOptions` and
  their enums (no CasADi);
- :mod:`~planner.ocp.expression` — a validated expression of s in CasADi;
- :mod:`~planner.ocp.symbolic_path` — :class:`SymbolicPath`, q(s) for CasADi;
- :mod:`~planner.ocp.spec` — the validated problem;
- :mod:`~planner.ocp.guess` — :class:`InitialGuess`, :func:`polynomial_guess`,
  :func:`toppra_guess`;
- :mod:`~planner.ocp.transcription` — the multiple-shooting NLP;
- :mod:`~planner.ocp.solver` — :class:`OcpSolver`, IPOPT on it;
- :mod:`~planner.ocp.result` — :class:`OcpResult` and :func:`evaluate_plan`,
  the dense re-check;
- :mod:`~planner.ocp.solve` — :func:`solve_ocp`, and ``plan`` for
  :data:`planner.PLANNERS`.

The names below resolve on first access (PEP 562), so ``from planner.ocp
import OcpOptions`` does not load CasADi.

Two problems share one transcription:

- **rest-to-rest** between a start and a goal pose q = (z, α, β), through
  optional via poses: the states are q and q̇ (and q̈ when the jerk is the
  control), the path is free;
- **fixed path** q(s), s ∈ [0, 1] (a :class:`planner.path.Path`): the states
  are s and ṡ (and s̈), so that the time-optimal result can be compared with
  TOPPRA's on the same path and limits.

Transcription
-------------
Multiple shooting with exact integration. The control is piecewise constant
over the intervals of a uniform grid per phase (a phase runs between two
consecutive poses of start, vias, goal, and has its own duration T_i, a
decision variable): q̈ (or s̈) drives a double integrator, or the jerk q⃛ (s⃛)
a triple integrator. The integrators are linear, so the shooting equations
are exact polynomials and :meth:`OcpResult.to_trajectory` samples exactly the
motion the optimiser chose. (TOPPRA's discretisation is the same: s̈ constant
per segment.)

At every node, with the state and the control of the interval that starts
there (the last node takes the last interval's control), the decision
variables include the joint-force components: f itself (m = 8 for the paper's
machine) for ``allocation = "free"``, so that the optimiser chooses the
allocation subject to G(q) f = w(q, q̇, q̈); or λ (6) with f = K Gᵀ λ for
``dc`` (K = c_ref / c, the rod compliances of MODEL.md §5) and f = Gᵀ λ for
``mp`` — with G f = w, the closed forms of those allocations. The internal
force f_int = (I − G⁺G) f is lifted: f_int = f − Gᵀ μ with G f_int = 0 and μ
(6) a variable, which avoids a symbolic 6 × 6 inverse; the bound is the smooth
‖f_int‖² ≤ r². The path constraints at every node are the strokes, the joint
velocity and acceleration limits of all joints, the optional joint jerk
limits, the drive bounds and the internal-force bound. The control jumps at
the nodes, and on a curved path the joint rates peak between them, so the
joint accelerations (jerks, in jerk mode) are also bounded just before every
node (with the previous interval's control) and the joint speeds and
accelerations at the middle of every interval; the drives and the internal
force are bounded at the nodes. The dense re-check measures what happens in
between.

Friction is the smooth form of :mod:`planner.smooth_friction` (Coulomb with
tanh(v / ε), elastoplastic replaced by its steady-state Stribeck curve). After
a solve, :func:`evaluate_plan` evaluates the exact model (the stateful
elastoplastic friction integrated, :func:`dynamics.newton_euler.inverse_dynamics`)
at ``density`` samples per interval and measures every limit with
:func:`planner.recheck.recheck`, the re-check of every planner.

Derivatives: every block of constraints (a node, an interval) is differentiated
symbolically on its own few variables and the results are assembled into the
sparse Jacobian and Hessian by a constant matrix (:class:`planner.nlp.StructuredNlp`);
CasADi's whole-problem Hessian took seconds to build (SX) or was five times
slower to evaluate (MX through ``map``).

Scaling: the force variables are in kN, every inequality row is divided by its
bound (so the bounds are ±1), and the objective by its value at the initial
guess.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planner.ocp.guess import InitialGuess, polynomial_guess, toppra_guess
    from planner.ocp.problem import (
        ALLOCATIONS,
        DEFAULT_WEIGHTS,
        Control,
        Objective,
        OcpOptions,
        OcpProblem,
        OcpStatus,
    )
    from planner.ocp.result import OcpResult, evaluate_plan
    from planner.ocp.solve import solve_ocp
    from planner.ocp.solver import OcpSolver
    from planner.ocp.symbolic_path import SymbolicPath

#: Public name → the module that defines it.
_EXPORTS = {
    "ALLOCATIONS": "planner.ocp.problem",
    "DEFAULT_WEIGHTS": "planner.ocp.problem",
    "Control": "planner.ocp.problem",
    "Objective": "planner.ocp.problem",
    "OcpOptions": "planner.ocp.problem",
    "OcpProblem": "planner.ocp.problem",
    "OcpStatus": "planner.ocp.problem",
    "SymbolicPath": "planner.ocp.symbolic_path",
    "InitialGuess": "planner.ocp.guess",
    "polynomial_guess": "planner.ocp.guess",
    "toppra_guess": "planner.ocp.guess",
    "OcpSolver": "planner.ocp.solver",
    "OcpResult": "planner.ocp.result",
    "evaluate_plan": "planner.ocp.result",
    "solve_ocp": "planner.ocp.solve",
}

__all__ = [
    "ALLOCATIONS",
    "DEFAULT_WEIGHTS",
    "Control",
    "InitialGuess",
    "Objective",
    "OcpOptions",
    "OcpProblem",
    "OcpResult",
    "OcpSolver",
    "OcpStatus",
    "SymbolicPath",
    "evaluate_plan",
    "polynomial_guess",
    "solve_ocp",
    "toppra_guess",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'planner.ocp' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(_EXPORTS)
