"""``mp`` — the Moore–Penrose solution f = G⁺ w (MODEL.md §5): no internal force."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from allocation.linear import weighted_pinv
from allocation.options import MpOptions
from allocation.problem import Allocation, AllocationProblem


def allocate(
    problem: AllocationProblem, options: MpOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Least-norm joint forces that hold the platform (no options)."""
    MpOptions.coerce(options)
    return Allocation.ok(weighted_pinv(problem.matrix, problem.w, np.ones(problem.m)))
