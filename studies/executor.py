"""Running a study's cases: local worker processes or a Dask cluster, with a progress bar.

Cases already finished in the results directory are skipped, so rerunning the
same command after an interruption resumes the study.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from studies.analyses import run_case
from studies.store import StudyStore
from studies.sweep import Study

log = logging.getLogger(__name__)

#: One BLAS thread per worker: the cases are the parallelism.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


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


def run_local(
    items: list[dict[str, Any]], workers: int, on_done: Callable[[list[dict[str, Any]]], None]
) -> None:
    """Run the items on local worker processes (spawned, one BLAS thread each)."""
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        futures = [pool.submit(run_case, item) for item in items]
        for fut in as_completed(futures):
            on_done(fut.result())
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def run_dask(
    items: list[dict[str, Any]],
    workers: int,
    scheduler: str,
    on_done: Callable[[list[dict[str, Any]]], None],
) -> None:
    """Run the items on a Dask cluster: a new ``LocalCluster`` or the scheduler at an address."""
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
        client = Client(scheduler)
    try:
        futures = [client.submit(run_case, item, pure=False) for item in items]
        for fut in dask_completed(futures):
            on_done(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def execute(
    study: Study, root: Path, workers: int, scheduler: str | None = None, progress: bool = True
) -> tuple[int, int]:
    """Run every unfinished case of ``study`` into ``root``.

    Returns
    -------
    (ran, skipped) : tuple of int
        Cases run now, and cases found finished from an earlier run.
    """
    store = StudyStore(root)
    store.open(study.name, study.digest, len(study.cases))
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
                run_dask(items, workers, scheduler, on_done)
            else:
                run_local(items, workers, on_done)
    finally:
        bar.close()
    return len(items), skipped
