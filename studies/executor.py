"""Running a study's cases: local worker processes or a Dask cluster, with a progress bar.

Cases already finished in the results directory (committed in its ledger) are
skipped, so rerunning the same command after an interruption resumes the
study. Cases run in batches (:mod:`studies.batch`): a task is several cases in
one worker, written as one batch of the results dataset, committed by one
ledger line; at most two tasks per worker are in flight, so neither the
scheduler nor the memory of this process grows with the study.

Faults stay in their case. A case whose worker process dies (killed, out of
memory) or that fails with an ``OSError`` or ``MemoryError`` is recorded as
failed *transiently*: the study goes on, and the next run computes that case
again. After a dead worker the local pool is rebuilt; the tasks that were
running with it are run again one case at a time, so that only the case that
kills its worker is lost. Ctrl-C stops scheduling at once: the workers are
terminated and no new case starts.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posture_align.errors import ConfigError, PostureAlignError
from studies.batch import (
    FAULT_ENV,
    IN_FLIGHT,
    RUNNING,
    Batcher,
    Result,
    Task,
    clear_started,
    failure_result,
    kernels_from,
    local_worker_start,
    run_one,
    split,
    started,
)
from studies.dask_run import CONNECT_TIMEOUT, check_scheduler, run_dask
from studies.interrupt import sigint_blocked as _sigint_blocked
from studies.progress import CaseProgress
from studies.store import StudyStore
from studies.sweep import Study

__all__ = [
    "CONNECT_TIMEOUT",
    "FAULT_ENV",
    "RunStats",
    "available_cores",
    "check_scheduler",
    "execute",
    "failure_result",
    "payloads",
    "run_local",
    "run_one",
    "worker_count",
]

log = logging.getLogger(__name__)

#: One BLAS thread per worker: the cases are the parallelism.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

OnDone = Callable[[Result], None]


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


def check_batch(batch: int | None) -> None:
    """Refuse a ``--batch`` below 1."""
    if batch is not None and batch < 1:
        raise ConfigError(f"--batch: expected at least 1 case per task, got {batch}")


@dataclass
class RunStats:
    """Figures of one run, for the benchmark and the log.

    Attributes
    ----------
    tasks : int
        Tasks (batches) that finished.
    cases : int
        Cases they ran.
    compute : float
        Sum of the rows' own seconds (the analyses), s.
    task_seconds : float
        Sum of the tasks' wall times in their workers, s.
    task_cpu : float
        Sum of the worker processes' processor times while their tasks ran
        (every thread), s.
    thread_cpu : float
        The part of it in the threads that ran the tasks, s; the rest is the
        workers' other threads (a Dask worker's event loop, its heartbeats).
    cases_cpu : float
        The part of ``thread_cpu`` in the cases' own runs (building the case
        included), s; the rest is writing the batches' files.
    peak_rss : dict
        ``host:pid`` of each worker → its peak resident memory, bytes.
    batch_sizes : list of int
        Cases per task, in the order they finished.
    opened : float or None
        ``time.perf_counter()`` when :func:`execute` began, s.
    first_start : float or None
        ``time.perf_counter()`` here when a worker began the first task to
        finish (its result's arrival less its wall time), s: the start-up
        (the pool or the cluster, the workers' imports) is ``first_start -
        opened``.
    """

    tasks: int = 0
    cases: int = 0
    compute: float = 0.0
    task_seconds: float = 0.0
    task_cpu: float = 0.0
    thread_cpu: float = 0.0
    cases_cpu: float = 0.0
    peak_rss: dict[str, int] = field(default_factory=dict)
    batch_sizes: list[int] = field(default_factory=list)
    opened: float | None = None
    first_start: float | None = None

    def add(self, result: Result) -> None:
        """Count one finished task."""
        if self.first_start is None and result.get("seconds") is not None:
            self.first_start = time.perf_counter() - float(result["seconds"])
        self.tasks += 1
        self.cases += int(result.get("cases") or 0)
        self.compute += float(result.get("compute") or 0.0)
        self.task_seconds += float(result.get("seconds") or 0.0)
        self.task_cpu += float(result.get("cpu") or 0.0)
        self.thread_cpu += float(result.get("thread_cpu") or 0.0)
        self.cases_cpu += float(result.get("cases_cpu") or 0.0)
        self.batch_sizes.append(int(result.get("cases") or 0))
        if result.get("pid"):
            key = f"{result.get('host')}:{result['pid']}"
            self.peak_rss[key] = max(self.peak_rss.get(key, 0), int(result["peak_rss"]))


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
            "series": study.series,
        }
        for c in study.cases
        if not store.done(c.case_id)
    ]


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop the pool now: cancel what has not started and kill the running workers."""
    processes = list(getattr(pool, "_processes", {}).values())
    # taken before shutdown(), which drops the pool's reference to it
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)
    # The pool's manager thread closes its wake-up pipe as it ends; the interpreter's
    # exit hook writes to that pipe unlocked (CPython 3.11), so a pipe closed under it
    # printed "Bad file descriptor" after the "interrupted" line: wait for the thread.
    if manager is not None:
        manager.join(timeout=10)


def run_local(tasks: Iterable[Task], workers: int, on_done: OnDone) -> None:
    """Run the tasks on local worker processes (spawned, one BLAS thread each).

    A dead worker breaks the pool: the pool is rebuilt, the tasks that had not
    started are run again as before, and the cases of those that were running
    are run again one at a time at the end; a case that kills its worker alone
    is recorded as failed transiently.
    """
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("spawn")
    source = iter(tasks)
    front: list[Task] = []
    suspects: list[Task] = []

    def take() -> Task | None:
        return front.pop(0) if front else next(source, None)

    while True:
        lost = _run_pool(ctx, take, workers, on_done)
        if not lost:
            break
        began = [t for t in lost if started(t)]
        if not began:  # the pool broke before any task began: it cannot run them at all
            for task in lost:
                on_done(failure_result(task, BrokenProcessPool("the worker pool broke")))
            continue
        for task in lost:
            if started(task):
                suspects += split(task) if len(task["items"]) > 1 else [task]
            else:
                front.append(task)
            clear_started(task)
    for task in suspects:  # alone: a case that dies now is the one that kills its worker
        for dead in _run_pool(ctx, iter([task, None]).__next__, 1, on_done):
            log.warning(
                "%s: its worker process died; recorded, run again on resume",
                dead["items"][0]["case_id"],
            )
            clear_started(dead)
            on_done(failure_result(dead, BrokenProcessPool("worker died")))


def new_pool(ctx: Any, workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes of ``ctx``, warmed up, ending with this process.

    Each worker starts with :func:`studies.batch.local_worker_start`: warmed
    up, and ending when this process is gone, even killed outright.
    """
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=local_worker_start,
        # the study's -v (its root logger at INFO): the workers' log lines in the same form
        initargs=(os.getpid(), logging.getLogger().isEnabledFor(logging.INFO)),
    )


def _run_pool(
    ctx: Any, take: Callable[[], Task | None], workers: int, on_done: OnDone
) -> list[Task]:
    """Run tasks from ``take`` on a new pool, two per worker in flight; those lost if it broke."""
    pool = new_pool(ctx, workers)
    futures: dict[Future[Result], Task] = {}
    exhausted = False

    def fill() -> None:
        nonlocal exhausted
        while not exhausted and len(futures) < IN_FLIGHT * workers:
            task = take()
            if task is None:
                exhausted = True
                return
            with _sigint_blocked():  # a worker it starts ignores the Ctrl-C this process handles
                futures[pool.submit(run_one, task)] = task

    try:
        fill()
        broken = False
        while futures and not broken:
            finished, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in finished:
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    broken = True
                    break
                except Exception as exc:  # noqa: BLE001 - a fault of one task, recorded
                    result = failure_result(futures[fut], exc)
                del futures[fut]
                on_done(result)
            if not broken:
                fill()
        if not broken:
            pool.shutdown(wait=True)
            return []
    except BaseException:
        _terminate(pool)
        raise
    _terminate(pool)
    lost = []
    for fut, task in futures.items():
        error = None if not fut.done() or fut.cancelled() else fut.exception()
        if not fut.done() or fut.cancelled() or isinstance(error, BrokenProcessPool):
            lost.append(task)
        elif error is None:
            on_done(fut.result())  # finished before the pool broke
        else:
            on_done(failure_result(task, error))
    return lost


def task_common(study: Study, root: Path) -> dict[str, Any]:
    """What every task of ``study`` in ``root`` carries beside its cases.

    ``root``; ``kinds`` (each swept value's kinds, :func:`_value_kinds`);
    ``meta`` (the files' schema metadata, :func:`_metadata`); and
    ``kernels_from`` (:func:`studies.batch.kernels_from`: whether every case
    runs the compiled kernels), decided by the study's size alone, so that a
    resumed study runs its cases as a fresh run does.
    """
    return {
        "root": str(root),
        "kinds": _value_kinds(study),
        "meta": _metadata(study),
        "kernels_from": kernels_from(len(study.cases)),
    }


def _value_kinds(study: Study) -> dict[str, list[str]]:
    """Each swept (or sampled) value's kinds over the whole study: one column type for all."""
    from studies.dataset import value_kinds

    names = dict.fromkeys(k for c in study.cases for k in c.values)
    return {n: value_kinds(c.values.get(n) for c in study.cases) for n in names}


def _metadata(study: Study) -> dict[str, str]:
    """Schema metadata of the study's files: the version and the study as resolved."""
    from posture_align.version import version
    from studies import standard_json
    from studies.dataset import study_config

    return {
        "posture_align.version": version(),
        "posture_align.config": standard_json.dumps(study_config(study), default=str),
    }


def execute(
    study: Study,
    root: Path,
    workers: int,
    scheduler: str | None = None,
    progress: bool = True,
    connect_timeout: float = CONNECT_TIMEOUT,
    batch: int | None = None,
    stats: RunStats | None = None,
) -> tuple[int, int]:
    """Run every unfinished case of ``study`` into ``root``.

    Parameters
    ----------
    batch : int, optional
        Cases per task (``--batch``); default chosen from the measured time
        per case (:class:`studies.batch.Batcher`).
    stats : RunStats, optional
        Filled with the run's figures (tasks, compute, peak memory per worker).

    Returns
    -------
    (ran, skipped) : tuple of int
        Cases run now, and cases found finished from an earlier run.

    Raises
    ------
    ConfigError
        For a bad ``--batch`` or scheduler, a folder holding another study,
        or one another run is writing.
    """
    from studies.dataset import make_durable, remove_uncommitted, write_schema_files
    from studies.ledger import Ledger

    opened = time.perf_counter()
    check_batch(batch)
    if scheduler is not None:
        check_scheduler(scheduler)
    store = StudyStore(root)
    store.open(
        study.name, study.digest, len(study.cases), study.inputs, study.version, study.series
    )
    ledger = Ledger(root)
    ledger.acquire()
    try:
        # again under the lock: another run may have rewritten study.json meanwhile
        store.open(
            study.name, study.digest, len(study.cases), study.inputs, study.version, study.series
        )
        state = ledger.load()
        if (root / "cases").is_dir() and not state.done:
            log.warning(
                "%s: its cases/ folder holds results of the per-case layout of an earlier "
                "version; they are not read: the cases are computed into results/",
                root,
            )
        remove_uncommitted(root, state.files)
        for marker in (root / RUNNING).glob("*"):
            marker.unlink(missing_ok=True)
        store.refresh()
        items = payloads(study, root)
        skipped = len(study.cases) - len(items)
        if skipped:
            log.info("resuming: %d of %d cases already done", skipped, len(study.cases))
        bar = CaseProgress(len(study.cases), skipped, progress, workers)
        common = task_common(study, root)
        if items and common["kernels_from"] is not None:
            bar.note(
                "the workers load the compiled kernels before their first case (numba: up to "
                "a minute on the first run after an install, while it compiles them; seconds "
                "after); the time left is shown once each worker has sent a result"
            )
        batcher = Batcher(items, workers, batch, common)
        run_stats = stats if stats is not None else RunStats()
        run_stats.opened = opened

        def on_done(result: Result) -> None:
            entry = {k: result[k] for k in ("batch_id", "files", "done", "retry")}
            try:
                make_durable(root, entry["files"])
                ledger.append(
                    {
                        "batch": entry["batch_id"],
                        "files": entry["files"],
                        "done": entry["done"],
                        "retry": entry["retry"],
                    }
                )
            except OSError as exc:
                raise PostureAlignError(
                    f"{ledger.path}: cannot record finished cases ({exc}); the cases "
                    "recorded so far are saved: run the same command again to resume"
                ) from None
            state.add({"files": entry["files"], "done": entry["done"], "retry": entry["retry"]})
            batcher.learn(result)
            run_stats.add(result)
            bar.update(len(entry["done"]) + len(entry["retry"]))

        try:
            if items:
                if scheduler is not None:
                    run_dask(batcher, workers, scheduler, on_done, connect_timeout)
                else:
                    run_local(batcher, workers, on_done)
        finally:
            bar.close()
        remove_uncommitted(root, state.files)
        write_schema_files(root, sorted(state.files))
        if (root / RUNNING).is_dir() and not any((root / RUNNING).iterdir()):
            (root / RUNNING).rmdir()
        if run_stats.peak_rss:
            log.info(
                "peak memory per worker: %s MiB",
                ", ".join(f"{v / 2**20:.0f}" for v in run_stats.peak_rss.values()),
            )
    finally:
        ledger.release()
        store.refresh()
    return len(items), skipped
