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

    A least-recently-used map of at most ``size`` entries and ``max_bytes`` of
    them (as ``weigh`` counts; an object heavier than that is returned, not
    kept), safe to share between threads (a Dask worker's). Only immutable
    objects go in (a machine, a motion: frozen dataclasses of read-only
    arrays), so every case that asks for the same configuration gets the one
    object; a build that raises stores nothing.

    Parameters
    ----------
    size : int
        Entries kept.
    max_bytes : int, optional
        Bytes kept, by ``weigh``; default no bound.
    weigh : callable, optional
        An object's bytes; default 0 each.
    """

    def __init__(
        self,
        size: int,
        max_bytes: int | None = None,
        weigh: Callable[[Any], int] | None = None,
    ) -> None:
        self.size = size
        self.max_bytes = max_bytes
        self.weigh = weigh or (lambda value: 0)
        self.nbytes = 0
        self._items: OrderedDict[str, tuple[Any, int]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str, build: Callable[[], Any]) -> Any:
        """The object stored under ``key``, else ``build()`` stored under it."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key][0]
        value = build()  # outside the lock: two threads may both build it, alike
        weight = int(self.weigh(value))
        if self.max_bytes is not None and weight > self.max_bytes:
            return value
        with self._lock:
            old = self._items.pop(key, None)
            self.nbytes += weight - (old[1] if old is not None else 0)
            self._items[key] = (value, weight)
            while len(self._items) > self.size or (
                self.max_bytes is not None and self.nbytes > self.max_bytes
            ):
                self.nbytes -= self._items.popitem(last=False)[1][1]
        return value

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._items.clear()
            self.nbytes = 0

    def __len__(self) -> int:
        return len(self._items)


def canonical(cfg: Any) -> str:
    """A validated configuration table as text that differs whenever a value differs.

    JSON of its fields, keys sorted, floats at full precision (``NaN`` and
    ``Infinity`` kept apart from a missing ``null``).
    """
    return json.dumps(cfg.model_dump(), sort_keys=True, default=repr)
