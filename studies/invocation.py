"""The command line this process runs, as :func:`studies.cli.main` was given it.

A bottom module with no imports of its own, so the entry point can record the
command before anything is loaded, and an output set (:mod:`studies.outset`)
can write it into the folder it makes. A Python caller of the library, which
never passes through :func:`studies.cli.main`, has none.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["command_line", "record"]

_COMMAND_LINE: list[str] | None = None


def record(args: Sequence[str] | None) -> None:
    """Remember ``posture-align ARGS...`` (None: forget it, as a call returns)."""
    global _COMMAND_LINE
    _COMMAND_LINE = None if args is None else ["posture-align", *map(str, args)]


def command_line() -> list[str] | None:
    """The command line being run, or None outside :func:`studies.cli.main`."""
    return None if _COMMAND_LINE is None else list(_COMMAND_LINE)
