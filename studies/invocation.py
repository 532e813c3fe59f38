"""The command line this process runs, as :func:`studies.cli.main` was given it.

A bottom module with no imports of its own, so the entry point can record the
command before anything is loaded, and an output set (:mod:`studies.outset`)
can write it into the folder it makes. A Python caller of the library, which
never passes through :func:`studies.cli.main`, has none.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextvars import ContextVar

__all__ = ["command_line", "record"]

#: The command line of this thread's (context's) :func:`studies.cli.main` call, if any:
#: two threads running ``main`` at once each record their own.
_COMMAND_LINE: ContextVar[tuple[str, ...] | None] = ContextVar("command_line", default=None)


def record(args: Sequence[str] | None) -> None:
    """Remember ``posture-align ARGS...`` (None: forget it, as a call returns)."""
    _COMMAND_LINE.set(None if args is None else ("posture-align", *map(str, args)))


def command_line() -> list[str] | None:
    """The command line being run, or None outside :func:`studies.cli.main`."""
    line = _COMMAND_LINE.get()
    return None if line is None else list(line)
