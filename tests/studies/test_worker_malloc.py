"""The study workers' allocator thresholds (studies.worker_malloc)."""

import os
import platform
import subprocess
import sys
import textwrap

import pytest

from studies import worker_malloc

glibc = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")

FAULTS = textwrap.dedent(
    """
    import resource
    import numpy as np
    from studies import worker_malloc

    def faults():
        start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(200):
            a = np.ones(2**17)  # 1 MiB: above glibc's initial mmap threshold
            del a
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start

    before = faults()
    tuned = worker_malloc.tune()
    print(before, faults(), tuned)
    """
)


def _run(env_extra):
    env = {**os.environ, **env_extra}
    out = subprocess.run(
        [sys.executable, "-c", FAULTS], env=env, capture_output=True, text=True, check=True
    )
    before, after, tuned = out.stdout.split()
    return int(before), int(after), tuned == "True"


@glibc
def test_tuned_thresholds_stop_the_page_faults_dask_s_trim_setting_causes():
    # Dask's nanny sets this; glibc then maps and unmaps every 1 MiB array afresh
    before, after, tuned = _run({"MALLOC_TRIM_THRESHOLD_": "65536", worker_malloc.ENV: ""})
    assert tuned
    assert before > 200 * 100  # ≈ 256 pages faulted in for each array
    assert after < before / 20


@glibc
def test_keep_leaves_the_allocator_alone():
    before, after, tuned = _run({"MALLOC_TRIM_THRESHOLD_": "65536", worker_malloc.ENV: "keep"})
    assert not tuned
    assert after > before / 2  # still faulting


class _FakeLibc:
    """A C library whose ``mallopt`` only counts its calls (the process is left alone)."""

    def __init__(self, calls):
        def mallopt(param, value):
            calls.append((param, value))
            return 1

        self.mallopt = mallopt


def test_tune_calls_mallopt_once_per_process(monkeypatch):
    calls = []
    monkeypatch.setattr(worker_malloc, "_outcome", None)
    monkeypatch.delenv(worker_malloc.ENV, raising=False)
    monkeypatch.setattr(worker_malloc.ctypes, "CDLL", lambda name: _FakeLibc(calls))
    assert worker_malloc.tune()
    assert worker_malloc.tune()
    assert calls == [
        (worker_malloc.M_MMAP_THRESHOLD, worker_malloc.MMAP_THRESHOLD),
        (worker_malloc.M_TRIM_THRESHOLD, worker_malloc.TRIM_THRESHOLD),
    ]


def test_a_failed_attempt_is_not_repeated_every_task(monkeypatch):
    tries = []

    def no_libc(name):
        tries.append(name)
        raise OSError("no C library here")

    monkeypatch.setattr(worker_malloc, "_outcome", None)
    monkeypatch.delenv(worker_malloc.ENV, raising=False)
    monkeypatch.setattr(worker_malloc.ctypes, "CDLL", no_libc)
    assert not worker_malloc.tune()
    assert not worker_malloc.tune()
    assert len(tries) == 1
