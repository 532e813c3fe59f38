"""``mp`` — the Moore–Penrose solution f = G⁺ w (MODEL.md §5): no internal force."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from allocation.linear import weighted_pinv
from allocation.problem import Allocation, AllocationProblem, refuse_unknown_options


def allocate(problem: AllocationProblem, options: Mapping[str, Any]) -> Allocation:
    """Least-norm joint forces that hold the platform."""
    refuse_unknown_options(options, "mp", ())
    return Allocation.ok(weighted_pinv(problem.matrix, problem.w, np.ones(problem.m)))
