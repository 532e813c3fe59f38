"""A batch of cases: what one worker task computes and writes, and how batches are sized.

A task is a list of cases run one after the other in one worker process; the
worker writes the finished cases as one new Parquet file per partition
(:func:`studies.dataset.write_batch`) and returns their summary rows and file
names, which the scheduling process commits to the ledger. Batching makes the
scheduler's cost per case (a task's submission, its result, a ledger line)
small beside the case's compute; the batch size is chosen from the measured
time per case (:class:`Batcher`) unless ``--batch`` fixes it.
"""

from __future__ import annotations

import logging
import math
import os
import resource
import socket
import threading
import time
import uuid
import warnings
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from allocation import kernels
from studies import malloc_tuning
from studies.analyses import analysis_labels, run_case
from studies.running import THREAD_CASE
from studies.store import (
    StudyStore,
    is_transient,
    is_transient_rows,
    mark_transient,
    transient_rows,
)

log = logging.getLogger(__name__)

#: Test hook read by the worker: ``die:<case-id>`` ends the worker process abruptly
#: (as the OOM killer would), ``oserror:<case-id>`` and ``memory:<case-id>`` raise,
#: ``warn:<case-id>`` issues a RuntimeWarning as a library would.
FAULT_ENV = "POSTURE_ALIGN_TEST_FAULT"
#: Folder of the markers of running tasks (``<batch-id>``: the task has started).
RUNNING = ".running"
#: Wall time a task aims at, s: the scheduler's cost per task (a few ms) is then
#: well under 1 % of it, and a kill loses at most this much work per worker.
TARGET_TASK_SECONDS = 2.0
#: Most cases per task.
MAX_BATCH = 200
#: Most time-series bytes a task holds before writing its batch.
MAX_BATCH_BYTES = 256 * 2**20
#: Tasks in flight per worker: one running, one queued, so that no worker waits.
IN_FLIGHT = 2

#: Fewest cases for which a study runs the compiled kernels in every case (its
#: cases are below :data:`allocation.kernels.MIN_SAMPLES`): numba's load, about
#: 0.8–1.4 s per worker from its cache (10–16 s in each worker that starts
#: before the kernels were ever compiled on the machine, or where no cache can be
#: written), against about 6 ms less CPU per case (the paper's motion, 2001
#: samples, dc and mp, the preset friction: 16–18 against 21–24 ms in a study).
#: It pays from about 150–250 cases per worker: 1000 cases suit 2–4 workers.
COMPILED_STUDY_CASES = 1000

Task = dict[str, Any]
Result = dict[str, Any]


def kernels_from(cases: int) -> int | None:
    """The ``kernels_from`` of a study's tasks: 0 (every case compiled) or None.

    Decided by the number of cases alone (:data:`COMPILED_STUDY_CASES`), never
    by what a worker has run before: a resumed or re-run study computes each
    case on the same path as a fresh one. The two paths agree to round-off,
    not bit for bit: a study extended across the threshold holds cases of
    both, and a row's ``case.json`` rerun alone (numpy below
    :data:`allocation.kernels.MIN_SAMPLES`) gives a large study's row to
    round-off.

    Parameters
    ----------
    cases : int
        The study's number of cases.

    Returns
    -------
    int or None
        The ``min_samples`` of :func:`allocation.kernels.compiled_from`.
    """
    return 0 if cases >= COMPILED_STUDY_CASES else None


def new_batch_id() -> str:
    """A batch id no other batch of any run has: time-ordered, then random."""
    return f"{time.time_ns():x}-{uuid.uuid4().hex[:8]}"


def peak_rss() -> int:
    """Peak resident memory of this process so far, bytes."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def warm_up() -> None:
    """Import what a worker's first batch would: part of the worker's start-up, not of a task.

    (pyarrow's Parquet writer, ≈ 80 ms: charged to the first task it would
    inflate that task's time, from which the batch size is first chosen, and
    its share of the overhead per case.) Run once in each worker process. Also
    fixes the allocator's thresholds (:func:`studies.malloc_tuning.tune`).
    """
    import pyarrow.parquet  # noqa: F401

    import studies.dataset  # noqa: F401

    malloc_tuning.tune(malloc_tuning.WORKER_TRIM_THRESHOLD)


#: Seconds between a local worker's checks that the study's process is still its parent.
PARENT_POLL = 1.0


def local_worker_start(parent: int, verbose: bool = False) -> None:
    """Start a local pool worker: :func:`warm_up`, and exit when the study's process is gone.

    A pool's workers end with the process that started them, except when it
    is killed outright (SIGKILL, the out-of-memory killer, a batch system's
    kill of its process alone): they would then be re-parented and run on,
    holding a core each. A daemon thread here checks every
    :data:`PARENT_POLL` s that ``parent`` (the study's process id) is still
    this process's parent and otherwise ends it at once; its batch, never
    committed, runs again on resume.

    Parameters
    ----------
    parent : int
        The process id of the study's process.
    verbose : bool
        The study's ``-v``: log lines in full and INFO too
        (:func:`studies.log_format.configure`).
    """
    from studies.log_format import configure

    configure(verbose)  # a case's warning reads as the study's own (studies.log_format)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        log.warning("the study's process %d is gone: this worker ends", parent)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    warm_up()


_kernels_loaded = False


def load_kernels() -> None:
    """Load the compiled kernels in this process (once): numba, then each from its cache.

    A tiny inverse dynamics of the paper's machine by ``dc`` and ``mp`` on the
    compiled path, about 0.8–1.4 s the first time in a process (10–16 s where
    the kernels have never been compiled on this machine), so that the first
    task of a study that runs them (:func:`kernels_from`) is timed like the
    others. A machine of another layout calls the same kernels.
    """
    global _kernels_loaded
    if _kernels_loaded or not kernels.COMPILED:  # POSTURE_ALIGN_NUMPY=1: nothing to load
        return
    from dynamics.mechanism import without_friction
    from dynamics.newton_euler import inverse_dynamics
    from dynamics.presets import wang2023
    from dynamics.trajectory import paper_trajectory

    mech, traj = without_friction(wang2023()), paper_trajectory(step=0.5)
    with kernels.compiled_from(0):
        for method in ("dc", "mp"):
            inverse_dynamics(mech, traj, method)
    _kernels_loaded = True


#: The case a thread of this process is running, named in its log records (:func:`case_logging`).
_running_case = THREAD_CASE
#: A task's key naming the study run it belongs to (a Dask run's log topic,
#: :mod:`studies.dask_logging`); each log record made while one of its cases runs
#: carries it as the attribute of the same name. None outside a case, and in the
#: local pool, whose tasks have none.
LOG_TOPIC = "log_topic"
_record_factory: Any = None


def case_logging() -> None:
    """Name the running case in every log record this process makes from now on (once).

    A library's warning in a worker (``friction did not converge at 40 of 201
    samples after 50 iterations``) would otherwise reach the terminal without
    saying which case it is about: each record made while a thread runs a case
    (:func:`run_batch`) gets ``case-0007: `` before its message, or
    ``case-0007 (inverse-dynamics qp): `` inside one of its rows
    (:func:`studies.running.running_row`), whatever
    logger and handler take it, and the task's :data:`LOG_TOPIC` as an
    attribute (None outside a case), by which a Dask worker forwards it to
    the study that runs the case alone.
    """
    global _record_factory
    if _record_factory is not None:
        return
    _record_factory = previous = logging.getLogRecordFactory()

    def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = previous(*args, **kwargs)
        case = getattr(_running_case, "case_id", None)
        if case is not None and isinstance(record.msg, str):
            row = getattr(_running_case, "row", None)
            record.msg = f"{case} ({row}): {record.msg}" if row else f"{case}: {record.msg}"
        setattr(record, LOG_TOPIC, getattr(_running_case, "topic", None) if case else None)
        return record

    logging.setLogRecordFactory(factory)


def run_one(task: Task) -> Result:
    """The unit of work of a worker: :func:`run_batch`, library warnings logged.

    A marker file says the task has started (a dead worker's started tasks are
    run again one case at a time). Library warnings (a scipy
    ``RuntimeWarning``, …) are logged at INFO rather than printed.
    """
    # once per process: a worker that joined after the warm-up
    malloc_tuning.tune(malloc_tuning.WORKER_TRIM_THRESHOLD)
    case_logging()
    if task.get("kernels_from") is not None:
        load_kernels()  # before the task's clock: its time sizes the next batches
    marker = Path(task["root"]) / RUNNING / task["batch_id"]
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(str(os.getpid()), encoding="utf-8")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = run_batch(task)
    finally:
        marker.unlink(missing_ok=True)
    for w in caught:
        log.info("%s: %s: %s", task["batch_id"], w.category.__name__, w.message)
    return result


def run_batch(task: Task) -> Result:
    """Run the task's cases, write the finished ones as one batch; return what to commit.

    A case that fails for a transient reason (``OSError``, ``MemoryError``)
    is returned under ``retry`` and not written; the others' rows (``ok``,
    ``infeasible`` or ``failed``) go into the batch's files.

    Returns
    -------
    dict
        ``batch_id``, ``files`` (relative to the study folder), ``done`` and
        ``retry`` (case → rows), ``cases``, ``seconds`` (the task's wall time),
        ``cpu`` (the worker process's processor time while the task ran, s: every
        thread of it), ``thread_cpu`` (the part in the thread that ran the task),
        ``cases_cpu`` (the part of that in the cases' own runs, building each
        case included),
        ``compute`` (the rows' own seconds), ``nbytes`` (in memory, of the
        batch's tables), ``pid``, ``host`` and ``peak_rss`` (bytes).
    """
    from studies.dataset import write_batch

    start, cpu, thread_cpu = time.perf_counter(), time.process_time(), time.thread_time()
    root = Path(task["root"])
    store = StudyStore(root)
    records: list[dict[str, Any]] = []
    done: dict[str, list[dict[str, Any]]] = {}
    retry: dict[str, list[dict[str, Any]]] = {}
    cases_cpu = 0.0
    try:
        for payload in task["items"]:
            case_id = payload["case_id"]
            before = time.thread_time()  # this thread's: a Dask worker's others run beside it
            _running_case.case_id, _running_case.topic = case_id, task.get(LOG_TOPIC)
            try:
                _inject_fault(case_id)
                with kernels.compiled_from(task.get("kernels_from")):
                    rows = run_case(payload, store)
                cases_cpu += time.thread_time() - before
            except Exception as exc:  # noqa: BLE001 - a fault of one case, recorded
                store.take(case_id)
                rows = transient_rows(case_id, analysis_labels(payload["analyses"]), exc)
                if not is_transient(exc):
                    rows = [{**r, "error": f"{type(exc).__name__}: {exc}"} for r in rows]
            if is_transient_rows(rows):
                store.take(case_id)
                retry[case_id] = mark_transient(rows)
                continue
            done[case_id] = rows
            records += store.take(case_id)
    finally:
        _running_case.case_id = _running_case.topic = None
    meta = {k.encode(): v.encode() for k, v in task.get("meta", {}).items()}
    # not flushed here: the committing process flushes them before the ledger line,
    # while this worker goes on with its next task
    files = write_batch(
        root, task["batch_id"], records, task.get("kinds", {}), meta, durable=False
    )
    nbytes = sum(
        getattr(v, "nbytes", 0) for rec in records for v in (rec.get("series") or {}).values()
    )
    return {
        "batch_id": task["batch_id"],
        "files": files,
        "done": done,
        "retry": retry,
        "cases": len(task["items"]),
        "seconds": time.perf_counter() - start,
        "cpu": time.process_time() - cpu,
        "thread_cpu": time.thread_time() - thread_cpu,
        "cases_cpu": cases_cpu,
        "compute": sum(float(r.get("seconds") or 0.0) for rows in done.values() for r in rows),
        "nbytes": nbytes,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "peak_rss": peak_rss(),
    }


def failure_result(task: Task, exc: BaseException) -> Result:
    """What to commit for a task that raised out of its worker (every case of it failed).

    Its files, if any were written, are removed. A transient fault (I/O,
    memory, a dead worker) leaves the cases to run again; another records
    them as failed, in a batch of their rows alone.
    """
    from studies.dataset import remove_batch, write_batch

    root = Path(task["root"])
    remove_batch(root, task["batch_id"])
    retry: dict[str, list[dict[str, Any]]] = {}
    done: dict[str, list[dict[str, Any]]] = {}
    for item in task["items"]:
        rows = transient_rows(item["case_id"], analysis_labels(item["analyses"]), exc)
        if is_transient(exc):
            retry[item["case_id"]] = rows
        else:
            done[item["case_id"]] = [{**r, "error": f"{type(exc).__name__}: {exc}"} for r in rows]
    files: list[str] = []
    batch_id = new_batch_id()
    if done:
        records = [
            {"row": r, "config": None, "series": None} for rows in done.values() for r in rows
        ]
        meta = {k.encode(): v.encode() for k, v in task.get("meta", {}).items()}
        try:
            files = write_batch(root, batch_id, records, task.get("kinds", {}), meta)
        except OSError as write_exc:
            log.warning("%s: cannot record its failure: %s", task["batch_id"], write_exc)
            remove_batch(root, batch_id)
            retry.update(done)
            done = {}
    return {
        "batch_id": batch_id,
        "files": files,
        "done": done,
        "retry": retry,
        "cases": len(task["items"]),
    }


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


def started(task: Task) -> bool:
    """Whether a worker began the task (its marker exists)."""
    return (Path(task["root"]) / RUNNING / task["batch_id"]).exists()


def clear_started(task: Task) -> None:
    """Remove the task's marker."""
    (Path(task["root"]) / RUNNING / task["batch_id"]).unlink(missing_ok=True)


def split(task: Task) -> list[Task]:
    """The task's cases as one-case tasks, each a new batch."""
    return [{**task, "batch_id": new_batch_id(), "items": [item]} for item in task["items"]]


class Batcher:
    """The tasks of a study's unfinished cases, sized as the measured time per case says.

    Parameters
    ----------
    items : list of dict
        The cases' work items (:func:`studies.executor.payloads`).
    workers : int
        Workers running at once (the tail of the study is split among them).
    batch : int, optional
        Cases per task; default chosen: one case per task until a time per
        case is measured, then as many as take :data:`TARGET_TASK_SECONDS`
        (at most :data:`MAX_BATCH`, and at most :data:`MAX_BATCH_BYTES` of
        time series), never so many that the last tasks leave workers idle.
    common : dict
        Keys every task carries (``root``, ``kinds``, ``meta``, ``kernels_from``:
        :func:`studies.executor.task_common`).
    """

    def __init__(
        self,
        items: list[dict[str, Any]],
        workers: int,
        batch: int | None,
        common: dict[str, Any],
    ) -> None:
        self.queue = deque(items)
        self.workers = max(1, workers)
        self.fixed = batch
        self.common = common
        self.per_case: float | None = None
        self.bytes_per_case = 0.0

    def size(self) -> int:
        """Cases in the next task."""
        if self.fixed is not None:
            return self.fixed
        if self.per_case is None:
            return 1
        n = TARGET_TASK_SECONDS / max(self.per_case, 1e-6)
        if self.bytes_per_case:
            n = min(n, MAX_BATCH_BYTES / self.bytes_per_case)
        tail = math.ceil(len(self.queue) / (IN_FLIGHT * self.workers))
        return max(1, min(int(n), tail, MAX_BATCH))

    def learn(self, result: Result) -> None:
        """Update the time (and memory) per case from a finished task.

        A task that failed as a whole (:func:`failure_result`: no time) says nothing.
        """
        cases = int(result.get("cases") or 0)
        if cases <= 0 or not result.get("done") or "seconds" not in result:
            return
        per_case = float(result["seconds"]) / cases
        self.per_case = per_case if self.per_case is None else 0.7 * self.per_case + 0.3 * per_case
        self.bytes_per_case = max(self.bytes_per_case, float(result.get("nbytes", 0)) / cases)

    def next_task(self) -> Task | None:
        """The next task, or None when every case has been handed out."""
        if not self.queue:
            return None
        n = min(self.size(), len(self.queue))
        items = [self.queue.popleft() for _ in range(n)]
        return {**self.common, "batch_id": new_batch_id(), "items": items}

    def __iter__(self) -> Iterator[Task]:
        while (task := self.next_task()) is not None:
            yield task
