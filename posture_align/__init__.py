"""posture-align: the public Python API.

A thin facade over the library packages (:mod:`dynamics`, :mod:`allocation`,
:mod:`planner`, :mod:`verification`, :mod:`studies`): it re-exports their public
names and holds no logic of its own. Names resolve on first access (PEP 562),
so ``import posture_align`` loads no numerical backend; see ``docs/api.md``.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any

try:
    __version__ = metadata.version("posture-align")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

#: Public name → the module that defines it.
_EXPORTS: dict[str, str] = {
    "PostureAlignError": "posture_align.errors",
    "ConfigError": "posture_align.errors",
    "InfeasibleError": "posture_align.errors",
    "SolverError": "posture_align.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'posture_align' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
