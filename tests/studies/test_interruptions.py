"""Stopping a study from outside: SIGTERM, Ctrl-C on Dask, a lost scheduler; option checks."""

import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import CancelledError
from pathlib import Path

import pytest

from studies.ledger import Ledger
from tests.studies.test_executor import CSV_STUDY, ROOT, run, saved, study, summary

#: Eight cases of the paper's motion: long enough to be stopped part-way.
LONG_STUDY = CSV_STUDY.replace(
    '"mechanism.platform.mass" = [400.0, 561.0, 800.0]',
    '"mechanism.platform.mass" = [400.0, 450.0, 500.0, 561.0, 600.0, 700.0, 800.0, 900.0]',
).replace('kind = "csv"\nfile = "traj.csv"', 'kind = "paper"')
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: The process groups the tests started: whatever a test's outcome, none outlives it.
STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _reap():
    yield
    while STARTED:
        proc = STARTED.pop()
        try:  # the whole group: a leader killed by the test may leave its children
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            proc.kill()
        proc.wait(timeout=30)


def start(path, out, *extra):
    """The study command in its own process group (as from a terminal)."""
    cmd = [sys.executable, "-m", "studies.cli", "study", str(path), "--out", str(out)]
    at = list(extra).index("--scheduler") if "--scheduler" in extra else None
    remote = at is not None and extra[at + 1] != "local"  # its own workers: no --workers
    proc = subprocess.Popen(
        [*cmd, *([] if remote else ["--workers", "1"]), "--no-progress", *extra],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    STARTED.append(proc)
    return proc


def wait_saved(out, proc, n=1):
    deadline = time.time() + 180
    while time.time() < deadline and saved(out) < n and proc.poll() is None:
        time.sleep(0.05)


def running(pid):
    """Whether the process exists and is not a zombie."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("where", [[], ["--scheduler", "local"]], ids=["pool", "dask-local"])
def test_sigterm_stops_the_workers_and_counts_the_saved_cases(tmp_path, where):
    import psutil

    if where:
        pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, LONG_STUDY), tmp_path / "out"
    proc = start(path, out, *where)
    wait_saved(out, proc)
    children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    assert children  # the workers (and the resource tracker)
    os.kill(proc.pid, signal.SIGTERM)  # the process alone, as `kill PID` does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    match = re.search(r"interrupted: (\d+) of 8 cases are saved", err)
    assert match and "Traceback" not in err, err
    deadline = time.time() + 10
    while time.time() < deadline and any(running(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if running(p)]  # none left orphaned
    time.sleep(1.0)  # no worker goes on writing after the count
    assert int(match.group(1)) == saved(out) < 8
    assert run(path, out) == 0 and saved(out) == 8


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_the_pool_workers_end_when_the_study_process_is_killed_outright(tmp_path):
    """SIGKILL of the study's process alone (an out-of-memory kill): its pool workers,
    re-parented, see it gone and end within a few seconds instead of running on; the
    study then resumes to all its cases."""
    import psutil

    path, out = study(tmp_path, LONG_STUDY), tmp_path / "out"
    proc = start(path, out, "--workers", "2")
    wait_saved(out, proc)
    workers = [
        c.pid
        for c in psutil.Process(proc.pid).children(recursive=True)
        if "resource_tracker" not in " ".join(c.cmdline())
    ]
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 15
    while time.time() < deadline and any(running(p) for p in workers):
        time.sleep(0.1)
    assert not [p for p in workers if running(p)]
    assert run(path, out) == 0 and saved(out) == 8


def test_ctrl_c_on_a_local_dask_cluster_prints_one_line(tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, LONG_STUDY), tmp_path / "out"
    proc = start(path, out, "--scheduler", "local")
    wait_saved(out, proc)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("interrupted: "), err


def dask_cluster(tmp_path, name):
    """A scheduler and one worker, each its own process, as `dask scheduler`/`dask worker`."""
    file = tmp_path / f"{name}.json"
    quiet = {
        "stdout": subprocess.DEVNULL,
        "stderr": subprocess.DEVNULL,
        "env": ENV,
        "start_new_session": True,
    }
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(file)], **quiet,
    )  # fmt: skip
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(file),
         "--nthreads", "1", "--no-dashboard"], **quiet,
    )  # fmt: skip
    STARTED.extend([scheduler, worker])
    import json

    from dask.distributed import Client

    deadline = time.time() + 120
    while time.time() < deadline and not file.exists():
        time.sleep(0.1)
    address = json.loads(file.read_text())["address"]
    with Client(address, timeout="60s") as client:
        client.wait_for_workers(1, timeout=120)
    return address, scheduler, worker


def test_a_lost_scheduler_stops_in_one_line_and_a_rerun_completes(tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path, LONG_STUDY), tmp_path / "out"
    address, scheduler, worker = dask_cluster(tmp_path, "first")
    try:
        proc = start(path, out, "--scheduler", address)
        wait_saved(out, proc)
        scheduler.kill()
        _, err = proc.communicate(timeout=120)
    finally:
        scheduler.kill()
        worker.kill()
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"lost the connection to the Dask scheduler at {address}" in lines[0]
    match = re.search(r"(\d+) of 8 cases are saved", lines[0])
    assert match and int(match.group(1)) == saved(out) < 8, err
    state = Ledger(out).load()
    errors = [r.get("error") or "" for rows in state.rows.values() for r in rows]
    assert not [e for e in errors if "Cancelled" in e]  # the lost tasks are not failures
    address, scheduler, worker = dask_cluster(tmp_path, "second")
    try:
        assert run(path, out, "--scheduler", address) == 0
    finally:
        scheduler.kill()
        worker.kill()
    ref = tmp_path / "ref"
    assert run(path, ref) == 0
    assert summary(out / "summary.csv") == summary(ref / "summary.csv")
    assert not list((out / "results").glob("*/method=-"))


class _Future:
    def __init__(self, key, outcome):
        self.key, self.outcome = key, outcome

    def result(self):
        if isinstance(self.outcome, BaseException):
            raise self.outcome
        return self.outcome

    def release(self):
        pass


class _Client:
    """A client whose tasks finish in order, the later ones cancelled once it is 'lost'."""

    def __init__(self, cancelled_after, status):
        self.cancelled_after, self.lost_status, self.status = cancelled_after, status, "running"
        self.submitted, self.cancelled = 0, []

    def submit(self, fn, task, pure, key):
        self.submitted += 1
        if self.submitted > self.cancelled_after:
            self.status = self.lost_status
            return _Future(key, CancelledError(f"{key} cancelled"))
        return _Future(key, {"batch_id": task["batch_id"], "task": task})

    def cancel(self, futures):
        self.cancelled += futures


def _tasks(tmp_path, n):
    item = {"analyses": [{"kind": "inverse-dynamics", "allocations": ["dc"]}]}
    return [
        {"root": str(tmp_path), "batch_id": f"b{k}", "items": [{**item, "case_id": f"c{k}"}]}
        for k in range(n)
    ]


class _Completed:
    def __init__(self):
        self.futures = []

    def add(self, fut):
        self.futures.append(fut)

    def __iter__(self):
        while self.futures:
            yield self.futures.pop(0)


@pytest.fixture
def fake_completed(monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    monkeypatch.setattr(distributed, "as_completed", _Completed)


def test_futures_cancelled_by_a_lost_scheduler_are_not_committed(tmp_path, fake_completed):
    from studies.dask_run import SchedulerLost, _run_tasks

    done = []
    client = _Client(cancelled_after=2, status="connecting")
    with pytest.raises(SchedulerLost, match="lost the connection to the Dask scheduler"):
        _run_tasks(client, iter(_tasks(tmp_path, 6)), 1, done.append)
    assert [r["batch_id"] for r in done] == ["b0", "b1"]  # the cancelled one is not recorded
    assert client.cancelled == []  # a closed client cannot cancel: no second error


def test_a_task_cancelled_under_a_live_client_is_transient(tmp_path, fake_completed):
    from studies.dask_run import _run_tasks

    done = []
    client = _Client(cancelled_after=1, status="running")
    _run_tasks(client, iter(_tasks(tmp_path, 3)), 1, done.append)
    failed = [r for r in done if "task" not in r]
    assert len(failed) == 2
    for r in failed:  # run again on resume, and no rows (no "method=-" file) in the dataset
        assert r["done"] == {} and r["files"] == [] and len(r["retry"]) == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--scheduler", "tcp://127.0.0.1:8786", "--connect-timeout", "inf"], "--connect-timeout"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--connect-timeout", "nan"], "--connect-timeout"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "expected a port from 1 to 65535, got 99999"),
        (["--scheduler", "tcp://127.0.0.1:0"], "expected a port from 1 to 65535, got 0"),
        (["--scheduler", ""], "--scheduler: expected 'local' or an address"),
    ],
)
def test_bad_scheduler_options_exit_2_in_one_line(tmp_path, capsys, extra, message):
    path, out = study(tmp_path), tmp_path / "out"
    start_time = time.perf_counter()
    assert run(path, out, *extra) == 2
    assert time.perf_counter() - start_time < 20  # no wait for a connection
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch):
    path = study(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert run(path, "") == 2
    assert "--out: expected a folder, got ''" in capsys.readouterr().err
    assert not (tmp_path / "study.json").exists() and not (tmp_path / "results").exists()


def test_a_connect_timeout_without_a_scheduler_address_is_warned_of(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--connect-timeout", "5") == 0
    assert "warning: --connect-timeout 5: ignored without --scheduler ADDRESS" in (
        capsys.readouterr().err
    )
