"""The log records of a study's cases on Dask workers, handled in the study's process.

A case's warning (``case-0007: friction did not converge …``) is a log
record made in the worker that runs it (:func:`studies.batch.case_logging`).
The local pool's workers print it on the terminal they share with the study
(Python's last-resort handler, stderr); a Dask worker at an address has its
own stderr, its log, which the study's user does not see. While a study runs
on Dask each worker forwards its records to the study's process, where they
are handled by the logger of their name as that process's own are (so
printed once, on its terminal, in its format, and only at the levels its
loggers are enabled for: Dask's own noise stays hidden without ``-v``).

This is Dask's :meth:`distributed.Client.forward_logging` with two changes:

* The records of a case of another study are not forwarded: each task
  carries its run's topic (:data:`studies.batch.LOG_TOPIC`), and two studies
  sharing a cluster each see only their own cases' warnings.
* A worker in the study's own process (a cluster of threads, on an
  ``inproc://`` or a ``processes=False`` scheduler) forwards nothing: its
  records are handled where they are made already, and forwarding them
  would handle each again (and forward it again, for ever).

Only records of WARNING and above are forwarded, as the workers' default
level is WARNING anyway. The records a worker makes once it has the plugin
are forwarded; a worker that joins later gets it before its first task.
"""

from __future__ import annotations

import logging
import os
import socket
import uuid
from typing import Any

from distributed.diagnostics.plugin import ForwardLoggingPlugin

from studies.batch import LOG_TOPIC

log = logging.getLogger(__name__)

#: The plugin's name on the scheduler and the topic prefix of a run's records.
PREFIX = "posture-align-case-logging"


def _here() -> str:
    """The host and process id of the running process, ``host:pid``."""
    return f"{socket.gethostname()}:{os.getpid()}"


class CaseLogging(ForwardLoggingPlugin):
    """A worker plugin: forward the worker's log records to the study's process.

    Parameters
    ----------
    topic : str
        The run's topic: the records of its cases, and those made outside any
        case, are forwarded under it; those of another run's cases are not.
    origin : str
        The study's process (``host:pid``): a worker in it forwards nothing.
    """

    def __init__(self, topic: str, origin: str) -> None:
        super().__init__(None, logging.WARNING, topic)
        self.origin = origin

    def setup(self, worker: Any) -> None:
        """Add the forwarding handler to the worker's root logger (not in the study's process)."""
        if _here() == self.origin:
            return
        super().setup(worker)
        topic = self.topic
        self.handler.addFilter(lambda r: getattr(r, LOG_TOPIC, None) in (None, topic))


def handle(event: tuple[float, dict[str, Any]]) -> None:
    """Handle a forwarded record here: by the logger of its name, if enabled for its level.

    (Dask's own handler passes every record to its logger's handlers, whatever
    the logger's level.)
    """
    _, attributes = event
    record = logging.makeLogRecord(attributes)
    logger = logging.getLogger(record.name)
    if logger.isEnabledFor(record.levelno):
        logger.handle(record)


def start(client: Any) -> str | None:
    """Forward the log records of the client's workers here; the run's topic (None: failed).

    Best effort: a cluster that refuses the plugin runs the study all the
    same, its workers' warnings left in their logs.
    """
    topic = f"{PREFIX}-{uuid.uuid4().hex}"
    try:
        client.subscribe_topic(topic, handle)
        client.register_plugin(CaseLogging(topic, _here()), name=topic)
    except Exception as exc:  # noqa: BLE001 - the warnings stay in the workers' logs
        log.info("the workers' log records are not forwarded: %s", exc)
        stop(client, topic)
        return None
    return topic


def stop(client: Any, topic: str) -> None:
    """Stop forwarding ``topic``'s records: the plugin off the scheduler and its workers."""
    try:
        client.unsubscribe_topic(topic)
    except Exception:  # noqa: BLE001, S110 - not subscribed: nothing to undo
        pass
    try:
        client.unregister_worker_plugin(topic)
    except Exception as exc:  # noqa: BLE001 - a scheduler gone, or the plugin never added
        log.debug("the workers' log forwarding was not removed: %s", exc)
