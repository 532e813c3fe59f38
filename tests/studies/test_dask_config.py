"""The Dask cluster a study starts: no per-10-ms profiler and ticks; workers warmed up."""

import pytest

from studies.dask_run import DASK_CONFIG, _warm_up, local_cluster


def _settings(keys):
    import dask

    return {k: dask.config.get(k) for k in keys}


def test_the_local_cluster_s_worker_processes_take_the_study_settings():
    distributed = pytest.importorskip("dask.distributed")
    import dask

    assert dask.config.get("distributed.worker.profile.enabled") is True  # Dask's default
    with local_cluster(1) as cluster, distributed.Client(cluster) as client:
        got = client.submit(_settings, list(DASK_CONFIG), pure=False).result(timeout=60)
        pid = client.submit(__import__("os").getpid, pure=False).result(timeout=60)
        probe = "'pyarrow.parquet' in __import__('sys').modules"
        before = client.submit(eval, probe, pure=False).result(timeout=60)
        _warm_up(client)
        after = client.submit(eval, probe, pure=False).result(timeout=60)
    assert (before, after) == (False, True)  # the workers warmed up before the first task
    assert got == DASK_CONFIG
    assert pid != __import__("os").getpid()  # asked of a worker process, not of this one
    # and this process's settings are left as they were
    assert dask.config.get("distributed.worker.profile.enabled") is True


def test_a_scheduler_without_workers_is_waited_for_then_named(caplog):
    """A scheduler at an address with no worker: the run says it waits (naming the
    address and how to start a worker), then stops with a ConfigError after the
    connect timeout instead of waiting for ever."""
    import time

    distributed = pytest.importorskip("dask.distributed")
    from posture_align.errors import ConfigError
    from studies.dask_run import run_dask

    with distributed.LocalCluster(
        n_workers=0, processes=False, dashboard_address=None, protocol="tcp://", host="127.0.0.1"
    ) as cluster:
        address = cluster.scheduler_address
        start = time.monotonic()
        with pytest.raises(ConfigError, match="no worker joined the scheduler within 2 s"):
            run_dask([], 1, address, lambda result: None, connect_timeout=2.0)
        took = time.monotonic() - start
    assert 2.0 <= took < 30.0
    waiting = [r.getMessage() for r in caplog.records if "no worker has joined" in r.message]
    assert waiting and address in waiting[0] and f"dask worker {address}" in waiting[0]


def test_a_worker_that_joins_while_waited_for_runs_the_study(tmp_path):
    """The same scheduler, a worker started one second into the wait: the tasks run."""
    import threading

    distributed = pytest.importorskip("dask.distributed")
    from studies.dask_run import _wait_for_workers

    with (
        distributed.LocalCluster(
            n_workers=0,
            processes=False,
            dashboard_address=None,
            protocol="tcp://",
            host="127.0.0.1",
        ) as cluster,
        distributed.Client(cluster.scheduler_address) as client,
    ):
        timer = threading.Timer(1.0, lambda: cluster.scale(1))
        timer.start()
        try:
            _wait_for_workers(client, cluster.scheduler_address, 30.0)
        finally:
            timer.join()
        assert len(client.scheduler_info()["workers"]) == 1
        assert client.submit(sum, [1, 2], pure=False).result(timeout=30) == 3
