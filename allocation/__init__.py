"""Redundancy resolution: strategies that choose joint forces among those that hold the platform.

Every strategy is a module exposing ``allocate(problem, options) -> Allocation``
(see :mod:`allocation.problem`), ``options`` its typed options object
(:mod:`allocation.options`) or a mapping of them. :data:`ALLOCATORS` maps
method names to these functions; it imports a strategy's module (and its
solver backend) only when the strategy is first looked up, so importing this
package loads no strategy.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from allocation.options import (
    OPTION_CLASSES,
    AllocationOptions,
    DcFullOptions,
    DcOptions,
    LimitOptions,
    MethodOptions,
    MinmaxOptions,
    MpOptions,
    PolygonOptions,
    QpOptions,
    WpinvOptions,
    options_for,
)
from allocation.problem import Allocation, AllocationProblem, SampleStatus
from allocation.registry import LazyRegistry
from posture_align.errors import UnknownNameError

Allocator = Callable[[AllocationProblem, MethodOptions | Mapping[str, Any] | None], Allocation]

#: Method name → strategy, imported on first access (read-only).
ALLOCATORS: LazyRegistry[Allocator] = LazyRegistry(
    {
        "mp": "allocation.mp:allocate",
        "wpinv": "allocation.wpinv:allocate",
        "dc": "allocation.dc:allocate",
        "dc-full": "allocation.dc_full:allocate",
        "qp": "allocation.qp:allocate",
        "minmax": "allocation.minmax:allocate",
        "polygon": "allocation.polygon:allocate",
    },
    field="allocation.method",
)

#: Method name → the option names it reads (a case passes it only those),
#: derived from the fields of its options class.
OPTIONS: dict[str, tuple[str, ...]] = {name: OPTION_CLASSES[name].names() for name in ALLOCATORS}


def get_allocator(name: str) -> Allocator:
    """The strategy registered as ``name``; an unknown name lists the known ones.

    Raises
    ------
    ConfigError
        For an unknown name (:class:`~posture_align.errors.UnknownNameError`).
    SolverError
        When the strategy's module needs a package that is not installed.
    """
    return ALLOCATORS[name]


def check_method(name: str) -> str:
    """``name`` if it is a registered method, without importing its strategy or backend.

    Raises
    ------
    ConfigError
        For an unknown name (:class:`~posture_align.errors.UnknownNameError`),
        listing the known ones.
    """
    ALLOCATORS.target(name)
    return name


__all__ = [
    "ALLOCATORS",
    "OPTIONS",
    "OPTION_CLASSES",
    "Allocation",
    "AllocationOptions",
    "AllocationProblem",
    "Allocator",
    "DcFullOptions",
    "DcOptions",
    "LazyRegistry",
    "LimitOptions",
    "MethodOptions",
    "MinmaxOptions",
    "MpOptions",
    "PolygonOptions",
    "QpOptions",
    "SampleStatus",
    "UnknownNameError",
    "check_method",
    "WpinvOptions",
    "get_allocator",
    "options_for",
]
