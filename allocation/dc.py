"""``dc`` — deformation compatibility in closed form (MODEL.md §5).

f = K Gᵀ (G K Gᵀ)⁻¹ w with K = diag(1/c): the compliance-weighted
pseudo-inverse, the minimiser of the complementary strain energy Σ c_k f_k².
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from allocation.linear import weighted_pinv
from allocation.options import DcOptions
from allocation.problem import Allocation, AllocationProblem


def allocate(
    problem: AllocationProblem, options: DcOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces compatible with the elastic deformation of the rods (no options)."""
    DcOptions.coerce(options)
    return Allocation.ok(weighted_pinv(problem.matrix, problem.w, 1.0 / problem.compliance))
