"""A Dask scheduler at an address that loses its workers mid-run; the workers' warnings.

The scheduler left without any worker for ``--connect-timeout`` seconds stops
the run (exit 2, the finished cases kept, resumable); a worker back within it
lets the study go on. The cases' warnings made in the workers are printed by
the study's process, once each.
"""

import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from studies.ledger import Ledger
from tests.studies.test_executor import ROOT, run, saved, study, summary
from tests.studies.test_interruptions import (  # noqa: F401 - _reap: the fixture that kills them
    ENV,
    LONG_STUDY,
    STARTED,
    _reap,
    dask_cluster,
    start,
    wait_saved,
)

#: Sixteen cases of the paper's motion: several seconds of work on one worker, so that it
#: is lost part-way (the tests run them one case per task, `--batch 1`).
LOSS_STUDY = LONG_STUDY.replace(
    '"mechanism.platform.mass" = [400.0, 450.0, 500.0, 561.0, 600.0, 700.0, 800.0, 900.0]',
    '"mechanism.platform.mass" = [' + ", ".join(f"{400.0 + 35 * k!r}" for k in range(16)) + "]",
)
#: Three cases whose friction fixed point is given one iteration: each warns in its worker.
UNCONVERGED_STUDY = """
[study]
name = "unconverged"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.05 }
[base.dynamics]
max_iter = 1
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc"]
[sweep]
"mechanism.platform.mass" = [400.0, 561.0, 800.0]
"""
UNCONVERGED = "friction did not converge at 11 of 11 samples after 1 iteration"


# ------------------------------------------------------------------ the watch, alone


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class _Scheduler:
    """A client whose scheduler has ``workers`` workers (None: it does not answer)."""

    status = "running"

    def __init__(self):
        self.workers, self.asked = 1, 0

    def scheduler_info(self, n_workers=-1):
        self.asked += 1
        if self.workers is None:
            raise OSError("no answer")
        return {"n_workers": self.workers, "workers": {}}


def _watch(timeout=10.0):
    from studies.dask_run import WorkerWatch

    client, clock = _Scheduler(), _Clock()
    return WorkerWatch(client, "tcp://10.0.0.1:8786", timeout, clock=clock), client, clock


def test_the_watch_warns_once_then_stops_after_the_timeout(caplog):
    from studies.dask_run import WorkersLost

    watch, client, clock = _watch(timeout=10.0)
    watch.check(4)
    client.workers = 0
    for t in (1.0, 2.0, 5.0, 10.5):  # still within 10 s of the first look without workers
        clock.now = t
        watch.check(4)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1
    assert "the last worker left this scheduler with 4 tasks pending" in warned[0]
    assert "tcp://10.0.0.1:8786" in warned[0] and "`dask worker tcp://10.0.0.1:8786`" in warned[0]
    assert "waiting up to 10 s (--connect-timeout)" in warned[0]
    clock.now = 11.5  # 10 s after it was first seen without workers (at 1 s), and a look due
    with pytest.raises(WorkersLost, match=r"no worker for 10 s \(--connect-timeout\)"):
        watch.check(4)


def test_a_worker_back_within_the_timeout_lets_the_run_go_on(caplog):
    watch, client, clock = _watch(timeout=10.0)
    client.workers = 0
    watch.check(2)
    clock.now, client.workers = 8.0, 1
    watch.check(2)
    assert "joined this scheduler again" in caplog.records[-1].getMessage()
    clock.now, client.workers = 15.0, 0  # a second loss: its own 10 s, its own warning
    watch.check(2)
    clock.now = 24.0
    watch.check(2)
    warned = [r.getMessage() for r in caplog.records if "the last worker left" in r.getMessage()]
    assert len(warned) == 2


def test_the_watch_asks_at_most_every_interval_and_not_a_silent_scheduler(caplog):
    watch, client, clock = _watch(timeout=10.0)
    for _ in range(50):
        watch.check(1)
    assert client.asked == 1
    client.workers = None  # a scheduler that does not answer is not taken for one without workers
    for t in range(2, 40):
        clock.now = float(t)
        watch.check(1)
    assert not caplog.records
    client.status = "connecting"  # a lost scheduler is the run's other guard (SchedulerLost)
    client.workers = 0
    asked = client.asked
    clock.now = 50.0
    watch.check(1)
    assert client.asked == asked


class _LostResult:
    """A finished task whose worker was lost before its result was fetched: Dask computes it
    again, which needs a worker, so its result never comes."""

    status = "lost"

    def result(self, timeout=None):
        raise TimeoutError(f"no result in {timeout} s")


class _Ticking(_Clock):
    def __call__(self):
        self.now += 0.5
        return self.now


def test_a_result_lost_with_its_worker_is_waited_for_under_the_watch():
    from studies.dask_run import WorkersLost, WorkerWatch, _result

    client = _Scheduler()
    client.workers = 0
    watch = WorkerWatch(client, "tcp://10.0.0.1:8786", 3.0, clock=_Ticking())
    with pytest.raises(WorkersLost):
        _result(_LostResult(), watch, 1)
    assert 3 <= client.asked < 10


# ------------------------------------------------------------------ real clusters


def kill_group(proc):
    """SIGKILL a process group (a `dask worker` and its nanny): as a machine that is lost."""
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def new_worker(tmp_path, name):
    """One more `dask worker` for the scheduler of ``name`` (:func:`dask_cluster`)."""
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
         str(tmp_path / f"{name}.json"), "--nthreads", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, start_new_session=True,
    )  # fmt: skip
    STARTED.append(worker)
    return worker


def read_lines(stream, lines, seen, pattern):
    """Read ``stream`` into ``lines``, setting ``seen`` at the first line with ``pattern``."""
    for line in stream:
        lines.append(line)
        if pattern in line:
            seen.set()


def test_a_scheduler_without_workers_for_the_timeout_stops_with_exit_2_and_resumes(tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, LOSS_STUDY), tmp_path / "out"
    address, scheduler, worker = dask_cluster(tmp_path, "lost")
    proc = start(path, out, "--scheduler", address, "--connect-timeout", "2", "--batch", "1")
    wait_saved(out, proc)
    kill_group(worker)
    lost_at = time.monotonic()
    _, err = proc.communicate(timeout=60)
    took = time.monotonic() - lost_at
    assert proc.returncode == 2, err
    assert 2.0 <= took < 20.0, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "Traceback" not in err, err
    assert "the last worker left this scheduler" in lines[0]
    assert f"`dask worker {address}`" in lines[0]
    assert lines[1].startswith(f"error: --scheduler {address}: no worker for 2 s")
    match = re.search(r"(\d+) of 16 cases are saved in ", lines[1])
    assert match and int(match.group(1)) == saved(out) < 16, err
    assert f"start workers with `dask worker {address}`" in lines[1]
    state = Ledger(out).load()
    errors = [r.get("error") or "" for rows in state.rows.values() for r in rows]
    assert not [e for e in errors if "Cancelled" in e]  # the tasks in flight are not failures
    new_worker(tmp_path, "lost")  # the same scheduler, a worker back: the rerun resumes
    assert run(path, out, "--scheduler", address) == 0
    scheduler.kill()
    ref = tmp_path / "ref"
    assert run(path, ref, "--workers", "1") == 0
    assert summary(out / "summary.csv") == summary(ref / "summary.csv")
    assert not list((out / "results").glob("*/method=-"))


def test_a_worker_that_joins_within_the_timeout_resumes_the_study(tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, LOSS_STUDY), tmp_path / "out"
    address, scheduler, worker = dask_cluster(tmp_path, "back")
    proc = start(path, out, "--scheduler", address, "--connect-timeout", "60", "--batch", "1")
    lines, warned = [], threading.Event()
    reader = threading.Thread(
        target=read_lines, args=(proc.stderr, lines, warned, "the last worker left"), daemon=True
    )
    reader.start()
    wait_saved(out, proc)
    kill_group(worker)
    assert warned.wait(timeout=30), lines  # the run saw the loss before a worker is back
    new_worker(tmp_path, "back")
    assert proc.wait(timeout=120) == 0, lines
    reader.join(timeout=10)
    scheduler.kill()
    assert saved(out) == 16
    assert any("a worker joined this scheduler again" in line for line in lines), lines
    assert not [line for line in lines if "error" in line or "Traceback" in line], lines


def test_the_case_warnings_of_workers_at_an_address_reach_the_study_once(tmp_path, caplog):
    """The workers' stderr is not the study's (here /dev/null): their case warnings are
    handled by the study's process, each once, naming its case."""
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, UNCONVERGED_STUDY), tmp_path / "out"
    address, scheduler, worker = dask_cluster(tmp_path, "warn")
    with caplog.at_level(logging.WARNING):
        assert run(path, out, "--scheduler", address) == 0
    said = sorted(r.getMessage() for r in caplog.records if UNCONVERGED in r.getMessage())
    assert said == [f"case-000{k} (inverse-dynamics dc): {UNCONVERGED}" for k in range(3)]
    assert {r.name for r in caplog.records if UNCONVERGED in r.getMessage()} == {
        "dynamics.newton_euler"
    }
    from dask.distributed import Client

    names = lambda dask_scheduler: list(dask_scheduler.worker_plugins)  # noqa: E731 - by value
    with Client(address, timeout="30s") as client:  # the run took its plugin off the scheduler
        plugins = client.run_on_scheduler(names)
    assert not [p for p in plugins if p.startswith("posture-align")], plugins


@pytest.mark.parametrize("verbose", [[], ["-v"]], ids=["terse", "verbose"])
@pytest.mark.parametrize("where", [[], ["--scheduler", "local"]], ids=["pool", "dask-local"])
def test_the_case_warnings_are_printed_once_on_the_study_s_terminal(tmp_path, where, verbose):
    if where:
        pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, UNCONVERGED_STUDY), tmp_path / "out"
    cmd = [sys.executable, "-m", "studies.cli", *verbose, "study", str(path), "--out", str(out)]
    proc = subprocess.run(
        [*cmd, "--workers", "2", "--no-progress", *where],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    said = sorted(line for line in proc.stderr.splitlines() if UNCONVERGED in line)
    # the same line wherever it ran: forwarded to the study's process (Dask) or printed by
    # a pool worker on the terminal it shares, in the command line's format
    # (with -v, in full: the level and the logger's name)
    head = "WARNING dynamics.newton_euler: " if verbose else "warning: "
    expected = [f"{head}case-000{k} (inverse-dynamics dc): {UNCONVERGED}" for k in range(3)]
    assert said == expected, proc.stderr
