"""toppra, imported without the matplotlib it imports for its debugging plots.

``toppra.algorithm`` and ``toppra.parametrizer`` import ``matplotlib.pyplot``
at import, for methods that plot a parameterisation and that this project
never calls; matplotlib costs about 0.25 s of the import (``python -X
importtime -c "import planner.toppra_lib"``), paid by every ``plan --no-plots``
and every study worker. While toppra is imported, ``matplotlib`` and
``matplotlib.pyplot`` are stand-ins that import the real module on their first
attribute read; afterwards they are gone from ``sys.modules``, so an
``import matplotlib.pyplot`` anywhere imports the real one as always. When
matplotlib is already imported nothing is put in its place.
"""

from __future__ import annotations

import importlib
import logging
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class _Deferred(types.ModuleType):
    """A module that imports ``real`` when one of its attributes is first read."""

    def __init__(self, real: str) -> None:
        super().__init__(real)
        self._real = real

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):  # importlib's own probes (__path__, __spec__, …)
            raise AttributeError(attr)
        # read while the stand-ins are in place (another thread, during toppra's import):
        # out of the way first, or the import would find this module again
        for name in (self._real, self._real.partition(".")[0]):
            if isinstance(sys.modules.get(name), _Deferred):
                del sys.modules[name]
        return getattr(importlib.import_module(self._real), attr)


@contextmanager
def matplotlib_deferred() -> Iterator[None]:
    """``matplotlib`` and ``matplotlib.pyplot`` as :class:`_Deferred` stand-ins, inside only."""
    if "matplotlib" in sys.modules:
        yield
        return
    mpl, plt = _Deferred("matplotlib"), _Deferred("matplotlib.pyplot")
    object.__setattr__(mpl, "pyplot", plt)  # `import matplotlib.pyplot as plt` reads it
    stand_ins = {"matplotlib": mpl, "matplotlib.pyplot": plt}
    sys.modules.update(stand_ins)
    try:
        yield
    finally:
        for name, module in stand_ins.items():
            if sys.modules.get(name) is module:
                del sys.modules[name]


with matplotlib_deferred():
    import toppra
    import toppra.algorithm
    import toppra.parametrizer  # noqa: F401 - imports pyplot too: under the stand-ins
    from toppra.constraint import DiscretizationType, LinearConstraint
    from toppra.interpolator import AbstractGeometricPath



class _SaidByThePlanner(logging.Filter):
    """Drops toppra's own "initial velocity is not controllable" warning.

    The planner says the same in the case's terms (``plan.start_velocity =
    100 1/s is too fast: … only for ṡ ≤ 1.23 1/s``); toppra's line gives ṡ²
    in its own parameter, which beside it reads as a contradiction.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return "initial velocity is not controllable" not in record.getMessage()


logging.getLogger("toppra.algorithm.reachabilitybased.reachability_algorithm").addFilter(
    _SaidByThePlanner()
)

__all__ = [
    "AbstractGeometricPath",
    "DiscretizationType",
    "LinearConstraint",
    "matplotlib_deferred",
    "toppra",
]
