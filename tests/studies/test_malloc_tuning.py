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


def _faults(code, env, *args):
    """Run ``code`` in a fresh Python: (faults before tuning, after, whether tuned)."""
    out = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    before, after, tuned = out.stdout.split()
    return int(before), int(after), tuned == "True"


def _run(env_extra):
    return _faults(FAULTS, {**os.environ, **env_extra})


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


def _fresh(monkeypatch, cdll):
    """This process as if it had not looked ``mallopt`` up yet, with ``cdll`` for ctypes.CDLL."""
    monkeypatch.setattr(malloc_tuning, "_mallopt", None)
    monkeypatch.setattr(malloc_tuning, "_trim", None)
    monkeypatch.delenv(malloc_tuning.ENV, raising=False)
    monkeypatch.setattr(malloc_tuning.ctypes, "CDLL", cdll)


def test_tune_sets_each_threshold_once_and_a_later_other_one_too(monkeypatch):
    calls = []
    _fresh(monkeypatch, lambda name: _FakeLibc(calls))
    assert malloc_tuning.tune()
    assert malloc_tuning.tune()
    assert calls == [
        (malloc_tuning.M_MMAP_THRESHOLD, malloc_tuning.MMAP_THRESHOLD),
        (malloc_tuning.M_TRIM_THRESHOLD, malloc_tuning.TRIM_THRESHOLD),
    ]
    # a study worker in this very process (an in-process Dask scheduler) asks for its own
    assert malloc_tuning.tune(malloc_tuning.WORKER_TRIM_THRESHOLD)
    assert malloc_tuning.tune(malloc_tuning.WORKER_TRIM_THRESHOLD)
    assert calls[2:] == [(malloc_tuning.M_TRIM_THRESHOLD, malloc_tuning.WORKER_TRIM_THRESHOLD)]


def test_keep_is_read_once_and_leaves_mallopt_alone(monkeypatch):
    calls = []
    _fresh(monkeypatch, lambda name: _FakeLibc(calls))
    monkeypatch.setenv(malloc_tuning.ENV, "keep")
    assert not malloc_tuning.tune()
    assert not malloc_tuning.tune(malloc_tuning.WORKER_TRIM_THRESHOLD)
    assert calls == []


def test_a_failed_attempt_is_not_repeated_every_task(monkeypatch):
    tries = []

    def no_libc(name):
        tries.append(name)
        raise OSError("no C library here")

    _fresh(monkeypatch, no_libc)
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
    for name in ALLOCATOR_ENV:
        env.pop(name, None)
    return _faults(LARGE, env, trim)


#: The environment that changes glibc's allocator (removed for the large-call test).
ALLOCATOR_ENV = (
    "MALLOC_TRIM_THRESHOLD_",
    "MALLOC_MMAP_THRESHOLD_",
    "MALLOC_TOP_PAD_",
    "MALLOC_ARENA_MAX",
    "GLIBC_TUNABLES",
)


def _pages_fault_one_by_one() -> bool:
    """False where a heap page fault may map 2 MiB (transparent huge pages ``always``)."""
    try:
        with open("/sys/kernel/mm/transparent_hugepage/enabled", encoding="ascii") as fh:
            return "[always]" not in fh.read()
    except OSError:
        return True


@glibc
@pytest.mark.skipif(not _pages_fault_one_by_one(), reason="huge pages fault 2 MiB at a time")
@pytest.mark.skipif("LD_PRELOAD" in os.environ, reason="another allocator may be preloaded")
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
    _fresh(monkeypatch, lambda name: _FakeLibc(calls))
    batch.warm_up()
    assert calls == [
        (malloc_tuning.M_MMAP_THRESHOLD, malloc_tuning.MMAP_THRESHOLD),
        (malloc_tuning.M_TRIM_THRESHOLD, malloc_tuning.WORKER_TRIM_THRESHOLD),
    ]
    assert malloc_tuning.WORKER_TRIM_THRESHOLD < malloc_tuning.TRIM_THRESHOLD


def test_the_command_tunes_before_it_runs_and_help_does_not(monkeypatch, capsys, tmp_path):
    from studies import cli

    out = tmp_path / "out"
    seen = []  # at each call: whether the command had written its folder yet
    monkeypatch.setattr(malloc_tuning, "tune", lambda *a: seen.append((a, out.exists())) or True)
    code = cli.main(["inverse-dynamics", "--out", str(out)])
    capsys.readouterr()
    assert code == 0 and (out / "forces.csv").is_file()
    assert seen == [((), False)]  # the command's threshold (the default), before it ran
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
        timeout=120,
    )
    assert code.stdout.split()[-1] == "False"


@pytest.mark.parametrize("value", [2**32, -1, 1.5, True, "1GiB"])
def test_a_threshold_glibc_cannot_take_is_refused_naming_it(monkeypatch, value):
    from posture_align.errors import ConfigError

    calls = []
    _fresh(monkeypatch, lambda name: _FakeLibc(calls))
    with pytest.raises(ConfigError, match=r"trim_threshold: .*expected a whole number"):
        malloc_tuning.tune(value)
    assert calls == []
