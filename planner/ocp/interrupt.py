"""A Ctrl-C during an IPOPT solve, kept a Ctrl-C.

CasADi polls Python's signals while IPOPT runs; a SIGINT makes Python's handler
raise KeyboardInterrupt inside CasADi, which turns it into a C++
``KeyboardInterruptException`` (it prints ``WARNING("KeyboardInterruptException")``).
IPOPT catches that as a foreign exception and returns normally with status
``NonIpopt_Exception_Thrown``: the interrupt is gone, and the stop would read as
an infeasible problem. :func:`sigint_guard` notes each SIGINT that arrives
while the solver runs (and still calls the previous handler, so CasADi stops
at once) and raises KeyboardInterrupt once the solver has returned.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["sigint_guard"]


@contextmanager
def sigint_guard() -> Iterator[None]:
    """Raise KeyboardInterrupt on leaving the block if a SIGINT arrived inside it.

    Only in the main thread (the only one that receives Python's signals) and
    only when SIGINT has a Python handler (the default one raises
    KeyboardInterrupt); otherwise the block runs unguarded. The previous
    handler is restored on leaving. A block that a SIGINT leaves by an
    exception of its own (the KeyboardInterrupt reached Python) propagates it
    unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN, SIG_DFL or a handler set outside Python
        yield
        return
    arrived = False

    def note(signum: int, frame: FrameType | None) -> Any:
        nonlocal arrived
        arrived = True
        return previous(signum, frame)

    signal.signal(signal.SIGINT, note)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if arrived:
        raise KeyboardInterrupt
