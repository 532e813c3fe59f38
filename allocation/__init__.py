"""Redundancy resolution: strategies that choose joint forces among those that hold the platform.

Every strategy is a module exposing ``allocate(problem, options) -> Allocation``
(see :mod:`allocation.problem`); this registry maps method names to them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from allocation import dc, dc_full, minmax, mp, polygon, qp, wpinv
from allocation.bounds import KNOWN_OPTIONS
from allocation.problem import Allocation, AllocationProblem, SampleStatus
from posture_align.errors import ConfigError

Allocator = Callable[[AllocationProblem, Mapping[str, Any]], Allocation]

#: Method name → strategy.
ALLOCATORS: dict[str, Allocator] = {
    "mp": mp.allocate,
    "wpinv": wpinv.allocate,
    "dc": dc.allocate,
    "dc-full": dc_full.allocate,
    "qp": qp.allocate,
    "minmax": minmax.allocate,
    "polygon": polygon.allocate,
}


#: Method name → the option names it reads (a case passes it only those).
OPTIONS: dict[str, tuple[str, ...]] = {
    "mp": (),
    "wpinv": ("weights",),
    "dc": (),
    "dc-full": (),
    "qp": KNOWN_OPTIONS["qp"],
    "minmax": KNOWN_OPTIONS["minmax"],
    "polygon": KNOWN_OPTIONS["polygon"],
}


def get_allocator(name: str) -> Allocator:
    """The strategy registered as ``name``; an unknown name lists the known ones."""
    try:
        return ALLOCATORS[name]
    except KeyError:
        raise ConfigError(
            f"allocation.method: unknown method {name!r}; known: {', '.join(ALLOCATORS)}"
        ) from None


__all__ = [
    "ALLOCATORS",
    "OPTIONS",
    "Allocation",
    "AllocationProblem",
    "Allocator",
    "SampleStatus",
    "get_allocator",
]
