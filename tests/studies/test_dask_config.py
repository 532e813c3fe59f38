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
