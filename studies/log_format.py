"""How the command line prints log records: ``warning: …`` as its own messages, or in full.

One format for the study's own process, its local pool workers and the
records Dask forwards from remote workers (:mod:`studies.dask_logging`), so a
case's warning reads the same wherever it ran: ``warning: case-0007: friction
did not converge …``. With ``-v`` every record carries its level and logger
name (``INFO planner.toppra_: …``), for whoever reads the details.
"""

from __future__ import annotations

import logging

__all__ = ["TERSE", "VERBOSE", "TerseFormatter", "configure"]

#: The format with ``-v``: level, logger, message.
VERBOSE = "%(levelname)s %(name)s: %(message)s"
#: The format without: the level in lower case, as the command's own ``error:`` lines.
TERSE = "%(levelname)s: %(message)s"


class TerseFormatter(logging.Formatter):
    """``warning: message``: the level in lower case, no logger name."""

    def format(self, record: logging.LogRecord) -> str:
        """The record as ``<level>: <message>``, its own levelname left as it was."""
        level = record.levelname
        record.levelname = level.lower()
        try:
            return super().format(record)
        finally:
            record.levelname = level


def configure(verbose: bool) -> None:
    """The root logger's handler on stderr: INFO in full with ``verbose``, else WARNING tersely.

    A root logger that already has a handler (a test's capture, an embedding
    program's) is left as it is, level and all, as :func:`logging.basicConfig`
    leaves it.
    """
    root = logging.getLogger()
    if root.handlers:
        return
    root.setLevel(logging.INFO if verbose else logging.WARNING)
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter(VERBOSE) if verbose else TerseFormatter(TERSE))
    root.addHandler(handler)
