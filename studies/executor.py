"""Running a study's cases: local worker processes or a Dask cluster, with a progress bar.

Cases already finished in the results directory are skipped, so rerunning the
same command after an interruption resumes the study.

Faults stay in their case. A case whose worker process dies (killed, out of
memory) or that fails with an ``OSError`` or ``MemoryError`` is recorded as
failed *transiently* (``retry.json``): the study goes on, and the next run
computes that case again. After a dead worker the local pool is rebuilt; the
cases that were running with it are run again one at a time, so that only the
case that kills its worker is lost. Ctrl-C stops scheduling at once: the
workers are terminated and no new case starts.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import re
import warnings
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from posture_align.errors import ConfigError
from studies.analyses import analysis_labels, run_case
from studies.store import StudyStore, is_transient, transient_rows
from studies.sweep import Study

log = logging.getLogger(__name__)

#: One BLAS thread per worker: the cases are the parallelism.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Test hook read by the worker: ``die:<case-id>`` ends the worker process abruptly
#: (as the OOM killer would), ``oserror:<case-id>`` and ``memory:<case-id>`` raise,
#: ``warn:<case-id>`` issues a RuntimeWarning as a library would.
FAULT_ENV = "POSTURE_ALIGN_TEST_FAULT"
#: Seconds to wait for a Dask scheduler at an address (``--connect-timeout``).
CONNECT_TIMEOUT = 10.0
#: Loggers of Dask and its web stack: quiet unless ``-v``.
_DASK_LOGGERS = ("distributed", "dask", "tornado", "bokeh", "asyncio")
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}")
_STARTED = ".started"

OnDone = Callable[[list[dict[str, Any]]], None]


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def worker_count(requested: int | None) -> tuple[int, str | None]:
    """The number of local workers for ``--workers``, and a warning if it was capped.

    Raises
    ------
    ConfigError
        For fewer than 1.
    """
    cores = available_cores()
    if requested is None:
        return cores, None
    if requested < 1:
        raise ConfigError(f"--workers: expected at least 1, got {requested}")
    if requested > cores:
        return cores, f"--workers {requested}: only {cores} cores available; using {cores}"
    return requested, None


def payloads(study: Study, root: Path) -> list[dict[str, Any]]:
    """The work items of the cases not finished yet in ``root``."""
    store = StudyStore(root)
    analyses = [a.model_dump() for a in study.analyses]
    return [
        {
            "root": str(root),
            "case_id": c.case_id,
            "values": c.values,
            "data": c.data,
            "base_dir": str(study.base_dir),
            "analyses": analyses,
        }
        for c in study.cases
        if not store.done(c.case_id)
    ]


def run_one(payload: dict[str, Any]) -> list[dict[str, Any]]:
    """The unit of work of a worker: :func:`~studies.analyses.run_case`, warnings logged.

    Library warnings (a scipy ``RuntimeWarning``, …) are logged at INFO
    rather than printed. ``POSTURE_ALIGN_TEST_FAULT`` injects a fault (tests).
    """
    case_id = payload["case_id"]
    marker = Path(payload["root"]) / "cases" / case_id / _STARTED
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(str(os.getpid()), encoding="utf-8")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _inject_fault(case_id)
            rows = run_case(payload)
    finally:
        marker.unlink(missing_ok=True)
    for w in caught:
        log.info("%s: %s: %s", case_id, w.category.__name__, w.message)
    return rows


def _inject_fault(case_id: str) -> None:
    kind, _, target = os.environ.get(FAULT_ENV, "").partition(":")
    if not kind or target != case_id:
        return
    if kind == "die":
        os._exit(137)
    if kind == "oserror":
        raise OSError(28, "No space left on device (injected)")
    if kind == "memory":
        raise MemoryError("injected")
    if kind == "warn":
        warnings.warn("invalid value encountered in divide (injected)", RuntimeWarning, 2)


def _progress(total: int, done: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=done,
        unit="case",
        desc="cases",
        disable=not enabled,
        dynamic_ncols=True,
    )


def _record_failure(item: dict[str, Any], exc: BaseException) -> list[dict[str, Any]]:
    """The rows of a case whose run raised out of the worker; written if possible."""
    store = StudyStore(Path(item["root"]))
    labels = analysis_labels(item["analyses"])
    rows = transient_rows(item["case_id"], labels, exc)
    try:
        if is_transient(exc):
            store.write_retry(item["case_id"], rows)
        else:
            rows = [
                {**r, "error": f"{type(exc).__name__}: {exc}", "status": "failed"} for r in rows
            ]
            store.write_rows(item["case_id"], rows)
    except OSError as write_exc:
        log.warning("%s: cannot record its failure: %s", item["case_id"], write_exc)
    return rows


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop the pool now: cancel what has not started and kill the running workers."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)


def _started(item: dict[str, Any]) -> bool:
    return (Path(item["root"]) / "cases" / item["case_id"] / _STARTED).exists()


def _clear_started(item: dict[str, Any]) -> None:
    (Path(item["root"]) / "cases" / item["case_id"] / _STARTED).unlink(missing_ok=True)


def run_local(items: list[dict[str, Any]], workers: int, on_done: OnDone) -> None:
    """Run the items on local worker processes (spawned, one BLAS thread each).

    A dead worker breaks the pool: the pool is rebuilt, the cases that had not
    started are run again as before, and those that were running are run
    again one at a time; a case that kills its worker alone is recorded as
    failed transiently.
    """
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("spawn")
    queue = list(items)
    suspects: list[dict[str, Any]] = []
    for item in queue:
        _clear_started(item)
    while queue or suspects:
        if queue:
            batch, queue, size = queue, [], workers
        else:
            batch, size = [suspects.pop(0)], 1
        broken = _run_pool(ctx, batch, min(size, len(batch)), on_done)
        if not broken:
            continue
        if size == 1:  # alone: it is the case that kills its worker
            for item in broken:
                log.warning(
                    "%s: its worker process died; recorded, run again on resume", item["case_id"]
                )
                on_done(_record_failure(item, BrokenProcessPool("worker died")))
            continue
        started = [item for item in broken if _started(item)]
        if not started:  # the pool broke before any case began: it cannot run them at all
            for item in broken:
                on_done(_record_failure(item, BrokenProcessPool("the worker pool broke")))
            continue
        for item in broken:
            (suspects if _started(item) else queue).append(item)
            _clear_started(item)


def _run_pool(
    ctx: Any, batch: list[dict[str, Any]], workers: int, on_done: OnDone
) -> list[dict[str, Any]]:
    """Run a batch on a new pool; returns the items lost when the pool broke."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    futures: dict[Future[list[dict[str, Any]]], dict[str, Any]] = {}
    try:
        futures = {pool.submit(run_one, item): item for item in batch}
        finished: set[Future[list[dict[str, Any]]]] = set()
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except BrokenProcessPool:
                break
            except Exception as exc:  # noqa: BLE001 - a fault of one case, recorded
                rows = _record_failure(futures[fut], exc)
            finished.add(fut)
            on_done(rows)
        else:
            pool.shutdown(wait=True)
            return []
    except BaseException:
        _terminate(pool)
        raise
    _terminate(pool)
    lost = []
    for fut, item in futures.items():
        if fut in finished:
            continue
        error = None if not fut.done() or fut.cancelled() else fut.exception()
        if not fut.done() or fut.cancelled() or isinstance(error, BrokenProcessPool):
            lost.append(item)
        elif error is None:
            on_done(fut.result())  # finished before the pool broke
        else:
            on_done(_record_failure(item, error))
    return lost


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
    """Refuse a ``--scheduler`` that is neither ``local`` nor an address ``[proto://]host:port``."""
    if scheduler != "local" and not _ADDRESS.fullmatch(scheduler):
        raise ConfigError(
            f"--scheduler: expected 'local' or an address like tcp://host:8786, got "
            f"{scheduler[:200]!r}"
        )


def _connect(client_type: Any, scheduler: str, timeout: float) -> Any:
    """A Dask client of ``scheduler``, or TimeoutError when none answers in ``timeout`` s.

    Dask's own timeout covers the TCP connection; a service that accepts it
    but never speaks Dask (an HTTP server) would hold the handshake for ever,
    so the whole connection runs in a thread given ``timeout`` + 5 s.
    """
    import threading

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
    items: list[dict[str, Any]],
    workers: int,
    scheduler: str,
    on_done: OnDone,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> None:
    """Run the items on a Dask cluster: a new ``LocalCluster`` or the scheduler at an address.

    Raises
    ------
    ConfigError
        For a malformed address, or a scheduler that does not answer within
        ``connect_timeout`` seconds.
    """
    check_scheduler(scheduler)
    with _quiet_dask():
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed

        cluster = None
        if scheduler == "local":
            for var in _THREAD_VARS:
                os.environ.setdefault(var, "1")
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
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
        futures = []
        try:
            futures = [client.submit(run_one, item, pure=False) for item in items]
            by_key = {f.key: item for f, item in zip(futures, items, strict=True)}
            for fut in dask_completed(futures):
                try:
                    rows = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, OSError, …: one case
                    rows = _record_failure(by_key[fut.key], _as_transient(exc))
                on_done(rows)
        except BaseException:
            client.cancel(futures)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _as_transient(exc: BaseException) -> BaseException:
    """A Dask worker lost with its case counts as a dead worker."""
    if type(exc).__name__ == "KilledWorker":
        return BrokenProcessPool(str(exc))
    return exc


def execute(
    study: Study,
    root: Path,
    workers: int,
    scheduler: str | None = None,
    progress: bool = True,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> tuple[int, int]:
    """Run every unfinished case of ``study`` into ``root``.

    Returns
    -------
    (ran, skipped) : tuple of int
        Cases run now, and cases found finished from an earlier run.
    """
    if scheduler:
        check_scheduler(scheduler)
    store = StudyStore(root)
    store.open(study.name, study.digest, len(study.cases), study.inputs, study.version)
    items = payloads(study, root)
    skipped = len(study.cases) - len(items)
    if skipped:
        log.info("resuming: %d of %d cases already done", skipped, len(study.cases))
    bar = _progress(len(study.cases), skipped, progress)

    def on_done(rows: Iterable[dict[str, Any]]) -> None:
        bar.update(1)

    try:
        if items:
            if scheduler:
                run_dask(items, workers, scheduler, on_done, connect_timeout)
            else:
                run_local(items, workers, on_done)
    finally:
        bar.close()
    return len(items), skipped
