"""The allocator thresholds of a study worker and of a command (studies.malloc_tuning)."""

import os
import platform
import subprocess
import sys
import textwrap

import pytest

from studies import malloc_tuning

glibc = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")

FAULTS = textwrap.dedent(
    """
    import resource
    import numpy as np
    from studies import malloc_tuning

    def faults():
        start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(200):
            a = np.ones(2**17)  # 1 MiB: above glibc's initial mmap threshold
            del a
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start

    before = faults()
    tuned = malloc_tuning.tune()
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
    before, after, tuned = _run({"MALLOC_TRIM_THRESHOLD_": "65536", malloc_tuning.ENV: ""})
    assert tuned
    assert before > 200 * 100  # ≈ 256 pages faulted in for each array
    assert after < before / 20


@glibc
def test_keep_leaves_the_allocator_alone():
    before, after, tuned = _run({"MALLOC_TRIM_THRESHOLD_": "65536", malloc_tuning.ENV: "keep"})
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
    monkeypatch.setattr(malloc_tuning, "_outcome", None)
    monkeypatch.delenv(malloc_tuning.ENV, raising=False)
    monkeypatch.setattr(malloc_tuning.ctypes, "CDLL", lambda name: _FakeLibc(calls))
    assert malloc_tuning.tune()
    assert malloc_tuning.tune()
    assert calls == [
        (malloc_tuning.M_MMAP_THRESHOLD, malloc_tuning.MMAP_THRESHOLD),
        (malloc_tuning.M_TRIM_THRESHOLD, malloc_tuning.TRIM_THRESHOLD),
    ]


def test_a_failed_attempt_is_not_repeated_every_task(monkeypatch):
    tries = []

    def no_libc(name):
        tries.append(name)
        raise OSError("no C library here")

    monkeypatch.setattr(malloc_tuning, "_outcome", None)
    monkeypatch.delenv(malloc_tuning.ENV, raising=False)
    monkeypatch.setattr(malloc_tuning.ctypes, "CDLL", no_libc)
    assert not malloc_tuning.tune()
    assert not malloc_tuning.tune()
    assert len(tries) == 1


#: A call of many samples: 48 arrays of 2 MiB (96 MiB) touched, then all freed.
LARGE = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from studies import malloc_tuning

    def faults():
        start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(10):
            held = [np.ones(2**18) for _ in range(48)]
            del held
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start

    before = faults()
    trim = sys.argv[1]
    tuned = malloc_tuning.tune(getattr(malloc_tuning, trim)) if trim != "-" else False
    faults()  # the heap, trimmed by the last round, filled once
    print(before, faults(), tuned)
    """
)


def _run_large(trim):
    env = {**os.environ, malloc_tuning.ENV: ""}
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    out = subprocess.run(
        [sys.executable, "-c", LARGE, trim], env=env, capture_output=True, text=True, check=True
    )
    before, after, tuned = out.stdout.split()
    return int(before), int(after), tuned == "True"


@glibc
def test_a_command_keeps_a_large_call_s_memory_which_the_default_hands_back():
    pages = 10 * 48 * 2**18 * 8 // 4096  # every page of every round
    before, after, tuned = _run_large("-")  # glibc's adaptive default throughout
    assert not tuned
    assert before > pages / 2 and after > pages / 2
    before, after, tuned = _run_large("WORKER_TRIM_THRESHOLD")  # 64 MiB < 96 MiB freed
    assert tuned
    assert after > pages / 2
    before, after, tuned = _run_large("TRIM_THRESHOLD")  # the command's 1 GiB
    assert tuned
    assert before > pages / 2
    assert after < pages / 20


def test_a_study_worker_keeps_less_free_memory_than_a_command(monkeypatch):
    from studies import batch

    calls = []
    monkeypatch.setattr(malloc_tuning, "_outcome", None)
    monkeypatch.delenv(malloc_tuning.ENV, raising=False)
    monkeypatch.setattr(malloc_tuning.ctypes, "CDLL", lambda name: _FakeLibc(calls))
    batch.warm_up()
    assert calls == [
        (malloc_tuning.M_MMAP_THRESHOLD, malloc_tuning.MMAP_THRESHOLD),
        (malloc_tuning.M_TRIM_THRESHOLD, malloc_tuning.WORKER_TRIM_THRESHOLD),
    ]
    assert malloc_tuning.WORKER_TRIM_THRESHOLD < malloc_tuning.TRIM_THRESHOLD


def test_the_command_tunes_before_it_runs_and_help_does_not(monkeypatch, capsys, tmp_path):
    from studies import cli

    seen = []
    monkeypatch.setattr(malloc_tuning, "tune", lambda *a: seen.append(a) or True)
    code = cli.main(["inverse-dynamics", "--out", str(tmp_path / "out")])
    capsys.readouterr()
    assert code == 0
    assert seen == [()]  # the default: the command's threshold
    code = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from studies.cli import main\n"
            "try: main(['--help'])\nexcept SystemExit: pass\n"
            "print('studies.malloc_tuning' in sys.modules)",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert code.stdout.split()[-1] == "False"
