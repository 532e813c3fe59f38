"""Which case, and which of its rows, a thread of this process is running: for its log records.

:func:`studies.batch.case_logging` prefixes each record made while a case runs
with ``case-0007 (inverse-dynamics qp): ``; :mod:`studies.batch` sets the case,
:mod:`studies.analyses` the row (the analysis and method) around each method.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["THREAD_CASE", "running_row"]

#: ``case_id``, ``topic`` (set by :mod:`studies.batch`) and ``row`` of the thread's case.
THREAD_CASE = threading.local()


@contextmanager
def running_row(label: str) -> Iterator[None]:
    """Name ``label`` (``inverse-dynamics qp``) as the running row while the block runs."""
    before = getattr(THREAD_CASE, "row", None)
    THREAD_CASE.row = label
    try:
        yield
    finally:
        THREAD_CASE.row = before
