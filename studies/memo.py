"""Objects built from a validated configuration, kept per process for the cases that share it.

A study's cases often differ in one value: the cases that share a machine or a
motion (every case of a sweep over ``allocation.*``, or over the platform mass
for the motion) need not build it again, in a worker or while the study is
validated (:mod:`studies.case`).
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any


class BuiltMemo:
    """The objects built from configurations, by the configuration's canonical text, per process.

    A least-recently-used map of at most ``size`` entries, safe to share between
    threads (a Dask worker's). Only immutable objects go in (a machine, a motion:
    frozen dataclasses of read-only arrays), so every case that asks for the same
    configuration gets the one object; a build that raises stores nothing.

    Parameters
    ----------
    size : int
        Entries kept.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str, build: Callable[[], Any]) -> Any:
        """The object stored under ``key``, else ``build()`` stored under it."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = build()  # outside the lock: two threads may both build it, alike
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


def canonical(cfg: Any) -> str:
    """A validated configuration table as text that differs whenever a value differs.

    JSON of its fields, keys sorted, floats at full precision (``NaN`` and
    ``Infinity`` kept apart from a missing ``null``).
    """
    return json.dumps(cfg.model_dump(), sort_keys=True, default=repr)
