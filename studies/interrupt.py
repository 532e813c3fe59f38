"""SIGTERM handled as Ctrl-C: the run stops, cleans up and says what it kept.

By default SIGTERM (``kill PID``, a batch system's or a service manager's
stop) ends the process at once: worker processes it started go on running,
orphaned, and nothing says what was saved. Within :func:`sigterm_as_interrupt`
the first SIGTERM raises :class:`Terminated` in the main thread, a
``KeyboardInterrupt``: whatever a Ctrl-C does (terminate the workers, close a
Dask cluster, print ``interrupted: …``) it does too, and the command exits
with 128 + 15 = 143, as a shell reports a process ended by SIGTERM. A second
SIGTERM during the clean-up is ignored (SIGKILL still ends the process).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = [
    "EXIT_TERMINATED",
    "Terminated",
    "exit_code",
    "sigint_blocked",
    "sigterm_as_interrupt",
]

#: Exit code after a SIGTERM: 128 + the signal's number, as a shell reports it.
EXIT_TERMINATED = 128 + int(signal.SIGTERM)
#: Exit code after a Ctrl-C (SIGINT).
EXIT_INTERRUPTED = 128 + int(signal.SIGINT)

_received: list[int] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM received: stop as for a Ctrl-C."""


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    if _received:  # already stopping: let the clean-up finish
        return
    _received.append(signum)
    raise Terminated()


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Meanwhile, a SIGTERM raises :class:`Terminated` (main thread only; else nothing changes).

    A Python-level handler, not ``SIG_IGN``: a process started meanwhile
    (a worker) gets the default action back at its ``exec``, so it can still
    be terminated.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def exit_code() -> int:
    """The exit code of an interrupted command: 143 after a SIGTERM, else 130 (Ctrl-C)."""
    return EXIT_TERMINATED if _received else EXIT_INTERRUPTED


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """SIGINT held back in this thread meanwhile: the processes it starts inherit it blocked.

    A worker process (of the local pool, of a Dask ``LocalCluster``) is started
    on demand. A Ctrl-C reaches the whole process group: a worker would print
    a ``KeyboardInterrupt`` traceback. Started with SIGINT blocked (a signal
    mask survives fork and exec, and a thread started meanwhile inherits it)
    a worker never sees it, and this process, which stops the workers on a
    Ctrl-C, receives a Ctrl-C of the moment as soon as the mask is restored:
    nothing is lost. SIGTERM is not blocked: the workers are stopped by it.

    multiprocessing's resource tracker is started first: starting it unblocks
    SIGINT in the thread that starts it, which would undo the mask.
    """
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
