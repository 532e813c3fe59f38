"""``wpinv`` — weighted pseudo-inverse: minimise fᵀ W f subject to G f = w (MODEL.md §5).

Options
-------
weights : array_like, shape (m,) or (n, m), or mapping of component name to weight
    Positive diagonal of W; components not named weigh 1. Default: all 1,
    which is ``mp``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from allocation.linear import weighted_pinv
from allocation.options import MethodOptions, WpinvOptions
from allocation.problem import Allocation, AllocationProblem
from posture_align.errors import ConfigError


def weights_from_options(
    problem: AllocationProblem, options: MethodOptions | Mapping[str, Any] | None
) -> np.ndarray:
    """The diagonal of W, shape (m,) or (n, m), validated (option ``weights``)."""
    if isinstance(options, Mapping):
        raw = options.get("weights")
    else:
        raw = getattr(options, "weights", None)
    m = problem.m
    if raw is None:
        return np.ones(m)
    if isinstance(raw, Mapping):
        W = np.ones(m)
        for name, value in raw.items():
            if name not in problem.component_names:
                raise ConfigError(
                    f"allocation.weights.{name}: unknown component; known: "
                    f"{' '.join(problem.component_names)}"
                )
            W[problem.component_names.index(name)] = float(value)
    else:
        W = np.asarray(raw, dtype=float)
        if W.shape not in ((m,), (problem.n, m)):
            raise ConfigError(
                f"allocation.weights: expected {m} values (one per component "
                f"{' '.join(problem.component_names)}), got shape {W.shape}"
            )
    if not np.all(np.isfinite(W)) or np.any(W <= 0.0):
        raise ConfigError(f"allocation.weights: every weight must be finite and > 0, got {raw}")
    return W


def allocate(
    problem: AllocationProblem, options: WpinvOptions | Mapping[str, Any] | None = None
) -> Allocation:
    """Joint forces of least weighted norm that hold the platform."""
    W = weights_from_options(problem, WpinvOptions.coerce(options))
    return Allocation.ok(weighted_pinv(problem.matrix, problem.w, 1.0 / W))
