"""A read-only registry whose entries are imported on first access.

The names are known up front; each value is given as ``"module:attribute"``
and imported only when it is first looked up, so that importing a registry
loads none of its backends (and their optional dependencies). The allocation
strategies (:data:`allocation.ALLOCATORS`) and the planners use it.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Generic, TypeVar

from posture_align.errors import SolverError, UnknownNameError

V = TypeVar("V")


class LazyRegistry(Mapping[str, V], Generic[V]):
    """Name → object, each imported from ``"module:attribute"`` on first access.

    Parameters
    ----------
    entries : mapping of str to str
        Name → ``"package.module:attribute"``, in the order names are listed.
    field : str
        The configuration field the names come from, for messages
        (``"allocation.method"``).
    what : str
        What an entry is, for messages (``"method"``, ``"planner"``).

    Notes
    -----
    An unknown name raises :class:`UnknownNameError`, a
    :class:`~posture_align.errors.ConfigError` (and a ``KeyError``, so that
    ``get`` works) listing the known ones; ``name in registry`` and iteration
    never import anything. An entry whose module, or a package
    that module needs, is not installed raises
    :class:`~posture_align.errors.SolverError` naming the missing package; the
    failure is not cached, so installing the package and retrying works.
    """

    def __init__(self, entries: Mapping[str, str], field: str, what: str = "method") -> None:
        for name, target in entries.items():
            module, sep, attribute = target.partition(":")
            if not (sep and module and attribute):
                raise ValueError(f"{field}.{name}: expected 'module:attribute', got {target!r}")
        self._entries = dict(entries)
        self._field = field
        self._what = what
        self._loaded: dict[str, V] = {}

    def __getitem__(self, name: str) -> V:
        if name in self._loaded:
            return self._loaded[name]
        try:
            target = self._entries[name]
        except (KeyError, TypeError):
            raise UnknownNameError(
                f"{self._field}: unknown {self._what} {name!r}; known: {', '.join(self._entries)}"
            ) from None
        module, _, attribute = target.partition(":")
        try:
            value: V = getattr(importlib.import_module(module), attribute)
        except ImportError as exc:
            missing = exc.name or module
            raise SolverError(
                f"{self._field}: {name!r} needs the package {missing!r}, which is not "
                f"installed ({exc})"
            ) from exc
        self._loaded[name] = value
        return value

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"LazyRegistry({self._entries!r})"

    def target(self, name: str) -> str:
        """The ``"module:attribute"`` registered as ``name`` (nothing is imported)."""
        if name not in self._entries:
            self[name]  # raises the ConfigError that lists the known names
        return self._entries[name]

    def loaded(self) -> tuple[str, ...]:
        """Names whose object has been imported so far."""
        return tuple(self._loaded)


__all__ = ["LazyRegistry"]
