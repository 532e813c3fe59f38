"""Running a study's tasks on Dask: a new ``LocalCluster`` or the scheduler at an address.

At most two tasks per worker thread are submitted at a time, each a batch of
cases (:mod:`studies.batch`); a finished task's result (the rows and file
names, no time series) is released as soon as it is committed, so the
scheduler holds a bounded number of small results whatever the study's size.

A scheduler at an address is watched while tasks are pending: one left
without any worker for ``--connect-timeout`` seconds stops the run
(:class:`WorkersLost`), as one that loses the connection does
(:class:`SchedulerLost`); the workers' log records are handled in this process
(:mod:`studies.dask_logging`).
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import CancelledError
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from posture_align.errors import ConfigError, PostureAlignError
from studies.batch import (
    IN_FLIGHT,
    LOG_TOPIC,
    Result,
    Task,
    failure_result,
    run_one,
    split,
    warm_up,
)
from studies.interrupt import sigint_blocked

log = logging.getLogger(__name__)

#: Seconds to wait for a Dask scheduler at an address (``--connect-timeout``).
CONNECT_TIMEOUT = 10.0
#: One BLAS thread per worker: the cases are the parallelism.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Dask settings of a run: what a study's long tasks do not need, at a cost of CPU on
#: every core. The workers' statistical profiler samples every thread's stack each
#: 10 ms (for the dashboard, which a study does not start) and the event loops check
#: their health every 20 ms; with both, a worker's other threads took about 5 % of a
#: core while its task ran, and the scheduler and nannies in this process as much
#: again (benchmarks/study_scaling.py; about 1 % each with these). They apply to the
#: ``LocalCluster`` a run starts (its worker processes get them from their nannies)
#: and to this process's client; a cluster at an address keeps its own settings.
DASK_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}
#: Loggers of Dask and its web stack: quiet unless ``-v``.
_DASK_LOGGERS = ("distributed", "dask", "tornado", "bokeh", "asyncio")
#: Most seconds between two counts of a scheduler's workers while the run waits for a task.
WATCH_INTERVAL = 1.0
#: Longest wait for a finished task before the run looks at its scheduler again, s.
_POLL = 0.1
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}")

OnDone = Callable[[Result], None]


class SchedulerLost(PostureAlignError):
    """The connection to the Dask scheduler was lost during the run.

    The tasks in flight are not committed: their cases run again on resume,
    as after a Ctrl-C.
    """


class WorkersLost(PostureAlignError):
    """The scheduler at an address had no worker for ``--connect-timeout`` s with tasks pending.

    As after a Ctrl-C, the tasks in flight are not committed: their cases
    run again on resume.
    """


@contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own log lines hidden unless the command line asked for ``-v``.

    The levels stay set after the run: Dask's client thread may log after
    the cluster closed (``Couldn't gather keys``), and that is noise too.
    """
    import distributed  # noqa: F401 - its import sets its loggers' levels: set ours after

    if not log.isEnabledFor(logging.INFO):
        # the worker processes of a LocalCluster read their logging config at import
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
        names = [*_DASK_LOGGERS, *logging.root.manager.loggerDict]
        for n in names:  # the children too: Dask's config gives some their own level
            if n.partition(".")[0] in _DASK_LOGGERS:
                logging.getLogger(n).setLevel(logging.CRITICAL)
    yield


def check_scheduler(scheduler: str) -> None:
    """Refuse a ``--scheduler`` that is neither ``local`` nor an address ``[proto://]host:port``.

    The port must be 1–65535.
    """
    if scheduler == "local":
        return
    if not _ADDRESS.fullmatch(scheduler):
        raise ConfigError(
            f"--scheduler: expected 'local' or an address like tcp://host:8786, got "
            f"{scheduler[:200]!r}"
        )
    port = int(scheduler.rpartition(":")[2])
    if not 1 <= port <= 65535:
        raise ConfigError(
            f"--scheduler {scheduler[:200]}: expected a port from 1 to 65535, got {port}"
        )


def check_connect_timeout(timeout: float) -> None:
    """Refuse a ``--connect-timeout`` that is not a finite number of seconds > 0."""
    # the connection's thread is joined for timeout + 5 s: at most threading.TIMEOUT_MAX
    if not (0 < timeout <= threading.TIMEOUT_MAX - 5.0):  # also NaN and inf
        raise ConfigError(
            f"--connect-timeout: expected a finite number of seconds > 0, got {timeout:g}"
        )


def _connect(client_type: Any, scheduler: str, timeout: float) -> Any:
    """A Dask client of ``scheduler``, or TimeoutError when none answers in ``timeout`` s.

    Dask's own timeout covers the TCP connection; a service that accepts it
    but never speaks Dask (an HTTP server) would hold the handshake for ever,
    so the whole connection runs in a thread given ``timeout`` + 5 s.
    """
    done: dict[str, Any] = {}

    def connect() -> None:
        try:
            done["client"] = client_type(scheduler, timeout=f"{timeout}s")
        except BaseException as exc:  # noqa: BLE001 - handed to the caller below
            done["error"] = exc

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(timeout + 5.0)
    if "error" in done:
        raise done["error"]
    if "client" not in done:
        raise TimeoutError(f"no answer in {timeout + 5.0:g} s")
    return done["client"]


def run_dask(
    tasks: Iterable[Task],
    workers: int,
    scheduler: str,
    on_done: OnDone,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> None:
    """Run the tasks on a Dask cluster: a new ``LocalCluster`` or the scheduler at an address.

    Raises
    ------
    ConfigError
        For a malformed address, or a scheduler that does not answer within
        ``connect_timeout`` seconds.
    """
    import dask

    check_scheduler(scheduler)
    with _quiet_dask(), dask.config.set(DASK_CONFIG):
        from dask.distributed import Client

        cluster = None
        if scheduler == "local":
            # its event loop's thread, which starts (and restarts) the worker processes,
            # inherits SIGINT blocked: a Ctrl-C reaches this process alone
            with sigint_blocked():
                cluster = local_cluster(workers)
                client = Client(cluster)
        else:
            try:
                client = _connect(Client, scheduler, connect_timeout)
            except Exception as exc:  # noqa: BLE001 - whatever answers there is not Dask
                # Something that is not a Dask scheduler can answer with bytes Dask
                # misreads (a 3 EiB allocation was seen): any failure to connect is
                # the address's, named in one line.
                raise ConfigError(
                    f"--scheduler {scheduler}: no Dask scheduler answered within "
                    f"{connect_timeout:g} s ({type(exc).__name__}: {str(exc)[:200]})"
                ) from None
        topic = None
        try:
            watch = None
            if cluster is None:
                _wait_for_workers(client, scheduler, connect_timeout)
                watch = WorkerWatch(client, scheduler, connect_timeout)
            topic = _forward_logging(client)
            _warm_up(client)
            source = (task if topic is None else {**task, LOG_TOPIC: topic} for task in tasks)
            _run_tasks(client, source, _threads(client, workers), on_done, watch)
        finally:
            if topic is not None and cluster is None and _connected(client):
                from studies import dask_logging

                dask_logging.stop(client, topic)  # the plugin off a scheduler that stays
            client.close()
            if cluster is not None:
                cluster.close()


def local_cluster(workers: int) -> Any:
    """A new Dask ``LocalCluster``: ``workers`` processes of one thread (one BLAS thread each).

    Its scheduler and nannies run in this process, its workers in their own;
    all of them take :data:`DASK_CONFIG`.
    """
    import dask
    from dask.distributed import LocalCluster

    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")
    with dask.config.set(DASK_CONFIG):
        return LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )


def _wait_for_workers(client: Any, scheduler: str, timeout: float) -> None:
    """Wait up to ``timeout`` s for a worker at a scheduler that has none yet, saying so.

    A scheduler at an address may be up before its workers (or be restarted
    after a loss without them: Dask workers end with their scheduler); its
    tasks would then wait for ever, silently.

    Raises
    ------
    ConfigError
        When no worker joins within ``timeout`` seconds (``--connect-timeout``).
    """
    if _worker_count(client) > 0:
        log.info("the scheduler at %s has %d workers", scheduler, _worker_count(client))
        return
    log.warning(
        "--scheduler %s: no worker has joined this scheduler yet; waiting up to %g s "
        "(--connect-timeout) for one: start them with `dask worker %s`",
        scheduler,
        timeout,
        scheduler,
    )
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise ConfigError(
            f"--scheduler {scheduler}: no worker joined the scheduler within {timeout:g} s "
            f"(--connect-timeout); start workers with `dask worker {scheduler}`, then run "
            "the same command again"
        ) from None
    log.info("the scheduler at %s has %d workers", scheduler, _worker_count(client))


def _worker_count(client: Any) -> int:
    """The workers the scheduler has now (0 when it does not say: :func:`_workers_now`)."""
    return _workers_now(client) or 0


def _workers_now(client: Any) -> int | None:
    """The workers the scheduler has now, without their details; None when it does not say."""
    try:
        try:
            info = client.scheduler_info(n_workers=0)
        except TypeError:  # a client without the argument: every worker's details
            info = client.scheduler_info()
        return int(info.get("n_workers", len(info.get("workers", {}))))
    except Exception:  # noqa: BLE001 - a scheduler that does not say (or is lost): not known
        return None


class WorkerWatch:
    """Whether a scheduler at an address still has workers while the run waits for tasks.

    Looked at (:meth:`check`) while no task is finished, at most every
    :data:`WATCH_INTERVAL` s, and after a loss as each task finishes
    (:meth:`finished`): when the scheduler is seen without a worker a
    warning says so once (naming the address and ``dask worker ADDRESS``);
    a worker that joins within ``timeout`` s lets the run go on (saying so),
    else :class:`WorkersLost` is raised. A client that lost its scheduler is
    not judged here: its tasks are cancelled, which ends the run
    (:class:`SchedulerLost`).

    Parameters
    ----------
    client : distributed.Client
        The run's client.
    scheduler : str
        The address, as given (``--scheduler``).
    timeout : float
        Seconds without any worker before the run stops (``--connect-timeout``).
    clock : callable, optional
        Monotonic seconds (for tests).
    """

    def __init__(
        self,
        client: Any,
        scheduler: str,
        timeout: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.client, self.scheduler, self.timeout, self.clock = client, scheduler, timeout, clock
        self.interval = min(WATCH_INTERVAL, max(timeout / 4, _POLL))
        self.next_look = clock()
        #: When the scheduler was first seen without a worker (None: it has one).
        self.gone_since: float | None = None

    def check(self, pending: int) -> None:
        """Look at the scheduler's workers if it is time; ``pending`` tasks wait for one.

        Raises
        ------
        WorkersLost
            When no worker was seen for ``timeout`` s.
        """
        now = self.clock()
        if now < self.next_look:
            return
        self._look(now, pending)

    def finished(self) -> None:
        """A task finished: after a loss, look whether a worker is back (to say so) now."""
        if self.gone_since is not None:
            self._look(self.clock(), 0)

    def _look(self, now: float, pending: int) -> None:
        if not _connected(self.client):
            return
        self.next_look = now + self.interval
        count = _workers_now(self.client)
        if count is None:
            return
        if count > 0:
            if self.gone_since is not None:
                log.warning(
                    "--scheduler %s: a worker joined this scheduler again; the study goes on",
                    self.scheduler,
                )
                self.gone_since = None
            return
        if self.gone_since is None:
            self.gone_since = now
            log.warning(
                "--scheduler %s: the last worker left this scheduler with %d tasks pending; "
                "waiting up to %g s (--connect-timeout) for one: start workers with "
                "`dask worker %s`",
                self.scheduler,
                pending,
                self.timeout,
                self.scheduler,
            )
        elif now - self.gone_since >= self.timeout:
            raise WorkersLost(
                f"--scheduler {self.scheduler}: no worker for {self.timeout:g} s "
                "(--connect-timeout) with cases still to run"
            )


def _forward_logging(client: Any) -> str | None:
    """Handle the workers' log records in this process (:mod:`studies.dask_logging`)."""
    from studies import dask_logging

    return dask_logging.start(client)


def _warm_up(client: Any) -> None:
    """Run :func:`studies.batch.warm_up` on every worker the cluster has now (best effort)."""
    try:
        client.run(warm_up)
    except Exception as exc:  # noqa: BLE001 - the tasks import what they need anyway
        log.info("the workers' warm-up failed: %s", exc)


def _threads(client: Any, workers: int) -> int:
    """Worker threads of the cluster (at least ``workers``): the tasks it runs at once."""
    try:
        info = client.scheduler_info()
        threads = sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())
    except Exception:  # noqa: BLE001 - a scheduler that does not say: the local figure
        threads = 0
    return max(workers, threads, 1)


def _run_tasks(
    client: Any,
    source: Iterator[Task],
    threads: int,
    on_done: OnDone,
    watch: WorkerWatch | None = None,
) -> None:
    """Submit tasks as earlier ones finish, two per worker thread in flight.

    While none is finished, ``watch`` (if any) looks at the scheduler's workers.

    Raises
    ------
    SchedulerLost
        When the client loses its scheduler: the tasks in flight are not
        committed (their cases run again on resume).
    WorkersLost
        When ``watch`` sees the scheduler without a worker for its timeout:
        likewise.
    """
    from dask.distributed import as_completed as dask_completed

    running: dict[str, Task] = {}
    front: list[Task] = []
    completed = dask_completed()
    futures: dict[str, Any] = {}

    def submit(task: Task) -> None:
        try:
            fut = client.submit(run_one, task, pure=False, key=f"batch-{task['batch_id']}")
        except Exception as exc:  # noqa: BLE001 - a closed client: its scheduler is gone
            if _connected(client):
                raise
            raise SchedulerLost(_lost_message(client, exc)) from None
        running[fut.key] = task
        futures[fut.key] = fut
        completed.add(fut)

    def fill() -> None:
        while len(running) < IN_FLIGHT * threads:
            task = front.pop(0) if front else next(source, None)
            if task is None:
                return
            submit(task)

    try:
        fill()
        for fut in _finished(completed, watch):
            task = running.pop(fut.key)
            try:
                result = _result(fut, watch, len(running) + 1)
            except WorkersLost:
                raise
            except Exception as exc:  # noqa: BLE001 - KilledWorker, OSError, …: this task
                if isinstance(exc, CancelledError) and not _connected(client):
                    raise SchedulerLost(_lost_message(client, exc)) from None
                fault = _as_transient(exc)
                if isinstance(fault, BrokenProcessPool) and len(task["items"]) > 1:
                    front[:0] = split(task)  # find the case that kills its worker
                    result = None
                else:
                    result = failure_result(task, fault)
            futures.pop(fut.key, None)
            fut.release()
            if result is not None:
                on_done(result)
            fill()
    except BaseException:
        if _connected(client):  # a lost scheduler has cancelled them itself
            client.cancel(list(futures.values()))
        raise


def _finished(completed: Any, watch: WorkerWatch | None) -> Iterator[Any]:
    """The futures of ``completed`` as they finish; ``watch`` checked while none is."""
    if watch is None:
        yield from completed
        return
    wake = getattr(completed, "thread_condition", None)
    while True:
        if completed.has_ready():
            yield next(completed)
            watch.finished()
        elif completed.is_empty():
            return
        else:
            watch.check(completed.count())
            if wake is None:
                time.sleep(_POLL)
            else:
                with wake:  # notified when a future finishes
                    wake.wait(timeout=_POLL)


def _result(fut: Any, watch: WorkerWatch | None, pending: int) -> Any:
    """The result of a finished task; with a watch, looking at the workers while it comes.

    A finished task's result is fetched from the worker that holds it: a
    worker lost meanwhile takes it along, and Dask computes it again, which
    needs a worker as well.
    """
    if watch is None:
        return fut.result()
    while True:
        try:
            return fut.result(timeout=watch.interval)
        except TimeoutError:
            if getattr(fut, "status", None) == "error":
                raise  # the task's own TimeoutError
            watch.check(pending)


def _connected(client: Any) -> bool:
    """Whether the client still speaks to its scheduler (not reconnecting, not closed)."""
    return getattr(client, "status", "running") == "running"


def _lost_message(client: Any, exc: BaseException) -> str:
    """The line that says the scheduler was lost, with Dask's reason."""
    address = getattr(getattr(client, "scheduler", None), "address", None) or "its address"
    reason = getattr(exc, "reason", None) or f"{type(exc).__name__}: {exc}"
    reason = " ".join(str(reason).split())[:200]
    return f"lost the connection to the Dask scheduler at {address} ({reason})"


def _as_transient(exc: BaseException) -> BaseException:
    """A Dask worker lost with its task counts as a dead worker.

    A cancelled task (``FutureCancelledError``) is transient as it is
    (:data:`studies.store.TRANSIENT_ERRORS`): it says nothing about its cases.
    """
    if type(exc).__name__ == "KilledWorker":
        return BrokenProcessPool(str(exc))
    return exc
