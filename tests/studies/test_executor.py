"""Faults while a study runs: changed inputs, damaged state, dead workers, schedulers, Ctrl-C."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from studies.executor import FAULT_ENV, available_cores
from studies.ledger import LEDGER, Ledger
from tests._helpers import TIMING

ROOT = Path(__file__).resolve().parents[2]

CSV_STUDY = """
[study]
name = "csv"
[base.trajectory]
kind = "csv"
file = "traj.csv"
[base.mechanism.friction]
model = "none"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc"]
[sweep]
"mechanism.platform.mass" = [400.0, 561.0, 800.0]
"""


def write_csv(path, amplitude):
    t = np.arange(0.0, 1.0 + 1e-9, 0.05)
    z = 1.24 + amplitude * np.sin(t)
    lines = [
        "t,z,alpha,beta",
        *(f"{a!r},{b!r},0.0,0.0" for a, b in zip(t.tolist(), z.tolist(), strict=True)),
    ]
    path.write_text("\n".join(lines) + "\n")


def summary(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def study(tmp_path, text=CSV_STUDY):
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(text))
    write_csv(tmp_path / "traj.csv", 0.01)
    return path


def run(path, out, *extra):
    return main(["study", str(path), "--out", str(out), "--no-progress", *extra])


def forget(out, case):
    """Drop the ledger lines that hold ``case``: as after a kill before they were written."""
    ledger = out / LEDGER
    lines = ledger.read_bytes().splitlines(keepends=True)
    ledger.write_bytes(b"".join(line for line in lines if f'"{case}"'.encode() not in line))


def saved(out):
    """Cases the ledger holds as finished."""
    return len(Ledger(out).load().done) if (out / LEDGER).exists() else 0


def test_a_changed_csv_refuses_the_resume_naming_it(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--workers", "2") == 0
    before = (out / "summary.csv").read_text()
    # as after a kill mid-study: one case not finished, no summary yet
    forget(out, "case-0002")
    (out / "summary.csv").unlink()
    write_csv(tmp_path / "traj.csv", 0.02)
    capsys.readouterr()
    assert run(path, out, "--workers", "2") == 2
    err = capsys.readouterr().err
    assert "changed since: traj.csv" in err and "mix" in err
    assert not (out / "summary.csv").exists()  # nothing mixed was written
    write_csv(tmp_path / "traj.csv", 0.01)  # the old input back: the resume goes on
    assert run(path, out, "--workers", "2") == 0
    assert (out / "summary.csv").read_text().splitlines()[0] == before.splitlines()[0]


def test_a_changed_base_file_is_named(tmp_path, capsys):
    (tmp_path / "base.toml").write_text(
        "[trajectory]\nkind = 'paper'\ntime = { start = 0.0, stop = 0.5, step = 0.05 }\n"
    )
    path = tmp_path / "s.toml"
    path.write_text(
        "[study]\nname = 'b'\nbase = 'base.toml'\n[[analyses]]\n"
        "kind = 'inverse-dynamics'\nallocations = ['dc']\n"
    )
    out = tmp_path / "out"
    assert run(path, out, "--workers", "1") == 0
    (tmp_path / "base.toml").write_text(
        "[trajectory]\nkind = 'paper'\ntime = { start = 0.0, stop = 0.6, step = 0.05 }\n"
    )
    assert run(path, out, "--workers", "1") == 2
    assert "changed since: base.toml" in capsys.readouterr().err


def test_a_torn_ledger_line_is_computed_again(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--workers", "2", "--batch", "1") == 0
    ref = summary(out / "summary.csv")
    data = (out / LEDGER).read_bytes()
    (out / LEDGER).write_bytes(data[: len(data) - 20])  # the last line cut short
    capsys.readouterr()
    assert run(path, out, "--workers", "2") == 0
    assert "1 case run, 2 already done" in capsys.readouterr().out
    assert summary(out / "summary.csv") == ref


def test_a_damaged_middle_ledger_line_reruns_only_its_batch(tmp_path, capsys, caplog):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--workers", "1", "--batch", "1") == 0
    ref = summary(out / "summary.csv")
    lines = (out / LEDGER).read_bytes().splitlines(keepends=True)
    assert len(lines) == 3  # one batch per case
    lines[1] = b"{not json, damaged from outside}\n"
    (out / LEDGER).write_bytes(b"".join(lines))
    capsys.readouterr()
    assert run(path, out, "--workers", "1") == 0
    assert "1 case run, 2 already done" in capsys.readouterr().out  # not the lines after it
    assert "line 2 is damaged" in caplog.text
    assert summary(out / "summary.csv") == ref


def test_a_truncated_manifest_is_refused_clearly(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    out.mkdir()
    (out / "study.json").write_text('{"name": "csv", "di')
    assert run(path, out, "--workers", "1") == 2
    assert "study.json: unreadable or truncated" in capsys.readouterr().err


def test_a_dead_worker_fails_only_its_case_and_is_retried(tmp_path, capsys, monkeypatch):
    path, out = study(tmp_path), tmp_path / "out"
    monkeypatch.setenv(FAULT_ENV, "die:case-0001")
    assert run(path, out, "--workers", "2") == 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert "1 cases failed for a transient reason" in captured.err
    rows = {r["case"]: r for r in summary(out / "summary.csv")}
    assert rows["case-0000"]["status"] == rows["case-0002"]["status"] == "ok"
    assert rows["case-0001"]["status"] == "failed"
    assert "worker process died" in rows["case-0001"]["error"]
    monkeypatch.delenv(FAULT_ENV)
    assert run(path, out, "--workers", "2") == 0
    assert "1 case run, 2 already done" in capsys.readouterr().out
    assert {r["status"] for r in summary(out / "summary.csv")} == {"ok"}


@pytest.mark.parametrize("fault", ["oserror", "memory"])
def test_os_and_memory_errors_are_transient(tmp_path, capsys, monkeypatch, fault):
    path, out = study(tmp_path), tmp_path / "out"
    monkeypatch.setenv(FAULT_ENV, f"{fault}:case-0000")
    assert run(path, out, "--workers", "2") == 1
    rows = {r["case"]: r for r in summary(out / "summary.csv")}
    assert rows["case-0000"]["status"] == "failed"
    assert "computed again on resume" in rows["case-0000"]["error"]
    monkeypatch.delenv(FAULT_ENV)
    assert run(path, out, "--workers", "2") == 0
    assert {r["status"] for r in summary(out / "summary.csv")} == {"ok"}


def test_an_unreachable_scheduler_exits_2_quietly(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path), tmp_path / "out"
    start = time.perf_counter()
    code = run(path, out, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5")
    assert code == 2 and time.perf_counter() - start < 30
    err = capsys.readouterr().err
    assert "no Dask scheduler answered within 0.5 s" in err
    assert "distributed." not in err and "Traceback" not in err
    # no case ran: the new folder is not left behind to claim "a different study" later
    assert not out.exists()
    (tmp_path / "empty").mkdir()  # an empty folder given is kept, and kept empty
    run(path, tmp_path / "empty", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5")
    assert list((tmp_path / "empty").iterdir()) == []
    # nested new folders go too; a folder of other files keeps them and only them
    run(path, tmp_path / "new" / "a" / "b", "--scheduler", "tcp://127.0.0.1:9",
        "--connect-timeout", "0.5")
    assert not (tmp_path / "new").exists()
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "notes.txt").write_text("mine")
    run(path, tmp_path / "notes", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5")
    assert [p.name for p in (tmp_path / "notes").iterdir()] == ["notes.txt"]
    capsys.readouterr()
    # --workers is the local pool's: with an address the cluster's workers run the cases
    run(path, out, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5", "--workers",
        "99")
    err = capsys.readouterr().err
    assert "--workers 99: ignored with --scheduler ADDRESS" in err and "cores available" not in err


def test_a_service_that_is_not_dask_exits_2_instead_of_hanging(tmp_path, capsys):
    # An HTTP server accepts the TCP connection and never speaks Dask: the handshake
    # would wait for ever; the whole connection is bounded by --connect-timeout + 5 s.
    import http.server
    import threading

    pytest.importorskip("dask.distributed")
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        path, out = study(tmp_path), tmp_path / "out"
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        start = time.perf_counter()
        code = run(path, out, "--scheduler", address, "--connect-timeout", "0.5")
        assert code == 2 and time.perf_counter() - start < 30
        err = capsys.readouterr().err
        assert "no Dask scheduler answered" in err and "Traceback" not in err
    finally:
        server.shutdown()


@pytest.mark.parametrize("address", ["not an address", "tcp://", "127.0.0.1", "tcp://h:x"])
def test_a_malformed_scheduler_exits_2_before_anything(tmp_path, capsys, address):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--scheduler", address) == 2
    assert "--scheduler: expected 'local' or an address" in capsys.readouterr().err
    assert not out.exists()


def test_workers_are_capped_at_the_cores(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--workers", "999") == 0
    captured = capsys.readouterr()
    cores = available_cores()
    assert f"--workers 999: only {cores} cores available; using {cores}" in captured.err
    assert f"{cores} workers" in captured.out


@pytest.mark.parametrize("where", ["file", "file/sub"])
def test_out_that_cannot_be_a_folder_exits_2_before_computing(tmp_path, capsys, where):
    path = study(tmp_path)
    (tmp_path / "file").write_text("")
    assert run(path, tmp_path / where) == 2
    assert "--out" in capsys.readouterr().err


def test_ctrl_c_stops_at_once_and_counts_the_saved_cases(tmp_path):
    text = CSV_STUDY.replace(
        '"mechanism.platform.mass" = [400.0, 561.0, 800.0]',
        '"mechanism.platform.mass" = [400.0, 450.0, 500.0, 561.0, 600.0, 700.0, 800.0, 900.0]',
    ).replace('kind = "csv"\nfile = "traj.csv"', 'kind = "paper"')
    path, out = study(tmp_path, text), tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "studies.cli",
            "study",
            str(path),
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and not saved(out):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    start = time.perf_counter()
    _, err = proc.communicate(timeout=60)
    assert time.perf_counter() - start < 20
    assert proc.returncode == 130, err
    match = re.search(r"interrupted: (\d+) of 8 cases are saved", err)
    assert match, err
    time.sleep(1.0)  # no worker goes on writing after the count
    assert int(match.group(1)) == saved(out)
    assert int(match.group(1)) < 8
    assert "Traceback" not in err


def test_sigint_at_random_moments_never_prints_a_traceback_and_a_rerun_resumes(tmp_path):
    # Moments drawn (seeded) from the start-up (imports, loading the study) to
    # the end of the run; each run is interrupted once, then finished by a rerun.
    text = CSV_STUDY.replace(
        '"mechanism.platform.mass" = [400.0, 561.0, 800.0]',
        '"mechanism.platform.mass" = [400.0, 450.0, 500.0, 561.0, 600.0, 700.0]',
    ).replace('kind = "csv"\nfile = "traj.csv"', 'kind = "paper"')
    path = study(tmp_path, text)
    ref = tmp_path / "ref"
    assert run(path, ref, "--workers", "1") == 0
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "studies.cli", "study", str(path), "--workers", "1"]
    # The moments span this machine's own uninterrupted run of the command
    # (start-up included), which a faster core or kernel shortens.
    start = time.perf_counter()
    whole = subprocess.run(
        [*cmd, "--out", str(tmp_path / "timed"), "--no-progress"], env=env,
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    length = time.perf_counter() - start
    assert whole.returncode == 0, whole.stderr
    delays = np.random.default_rng(15).uniform(0.05, 0.9 * length, size=4)
    interrupted = 0
    for k, delay in enumerate(sorted(delays)):
        out = tmp_path / f"out{k}"
        proc = subprocess.Popen(
            [*cmd, "--out", str(out)], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, start_new_session=True,
        )  # fmt: skip
        time.sleep(delay)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, (delay, err)
        assert proc.returncode in (0, 130, -signal.SIGINT), (delay, proc.returncode, err)
        if proc.returncode == -signal.SIGINT and "interrupted" not in err:
            # the Ctrl-C landed after the run had returned (the interpreter's
            # shutdown ends by SIGINT, as the CLI documents): all was written
            assert summary(out / "summary.csv") == summary(ref / "summary.csv"), delay
        elif proc.returncode != 0:
            assert "interrupted" in err, (delay, err)
            interrupted += 1
        again = subprocess.run(
            [*cmd, "--out", str(out), "--no-progress"], env=env, capture_output=True,
            text=True, timeout=300,
        )  # fmt: skip
        assert again.returncode == 0, (delay, again.stderr)
        assert summary(out / "summary.csv") == summary(ref / "summary.csv"), delay
        assert saved(out) == 6
    assert interrupted >= 2  # the moments did fall inside runs


def test_plain_study_json_records_inputs_and_version(tmp_path):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--workers", "1") == 0
    manifest = json.loads((out / "study.json").read_text())
    assert set(manifest["inputs"]) == {"traj.csv"} and manifest["version"]


def test_a_changed_measured_log_is_named(tmp_path, capsys):
    text = CSV_STUDY.replace(
        "[base.mechanism.friction]",
        '[base.verify.measured]\nfile = "log.csv"\n[base.mechanism.friction]',
    )
    path, out = study(tmp_path, text), tmp_path / "out"
    (tmp_path / "log.csv").write_text("t,1z\n0.0,1.0\n")
    assert run(path, out, "--workers", "2") == 0
    (tmp_path / "log.csv").write_text("t,1z\n0.0,2.0\n")
    assert run(path, out, "--workers", "2") == 2
    assert "changed since: log.csv" in capsys.readouterr().err


def test_dask_is_quiet_and_a_killed_worker_fails_only_its_case(tmp_path):
    pytest.importorskip("dask.distributed")
    path, out = study(tmp_path), tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT), FAULT_ENV: "die:case-0001"}
    args = [sys.executable, "-m", "studies.cli", "study", str(path), "--out", str(out)]
    args += ["--scheduler", "local", "--workers", "2", "--no-progress"]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "distributed" not in proc.stderr and "Traceback" not in proc.stderr
    rows = {r["case"]: r["status"] for r in summary(out / "summary.csv")}
    assert rows == {"case-0000": "ok", "case-0001": "failed", "case-0002": "ok"}
    state = Ledger(out).load()
    assert "case-0001" not in state.done and "case-0001" in state.rows  # to run again


def test_library_warnings_in_workers_are_not_printed(tmp_path, capfd, monkeypatch):
    path, out = study(tmp_path), tmp_path / "out"
    monkeypatch.setenv(FAULT_ENV, "warn:case-0000")
    assert run(path, out, "--workers", "2") == 0
    err = capfd.readouterr().err
    assert "RuntimeWarning" not in err and "invalid value" not in err


def test_a_scheduler_address_runs_the_study_as_local_processes_do(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    path = study(tmp_path)
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert run(path, local, "--workers", "2") == 0
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        assert run(path, remote, "--scheduler", address, "--batch", "2") == 0
    assert summary(local / "summary.csv") == summary(remote / "summary.csv")
    assert len(Ledger(remote).load().done) == 3


def test_batch_below_one_exits_2_before_anything(tmp_path, capsys):
    path, out = study(tmp_path), tmp_path / "out"
    assert run(path, out, "--batch", "0") == 2
    assert "--batch: expected at least 1" in capsys.readouterr().err
    assert not out.exists()


def test_the_run_reports_the_peak_memory_of_each_worker(tmp_path):
    from studies.executor import RunStats, execute
    from studies.sweep import load_study

    stats = RunStats()
    ran, skipped = execute(
        load_study(study(tmp_path)), tmp_path / "out", 2, None, False, stats=stats
    )
    assert (ran, skipped) == (3, 0) and stats.cases == 3 and sum(stats.batch_sizes) == 3
    assert 1 <= len(stats.peak_rss) <= 2
    assert all(50 * 2**20 < v < 4 * 2**30 for v in stats.peak_rss.values())  # a Python + numpy
    assert 0 < stats.compute <= stats.task_seconds


def test_a_terminated_pool_leaves_no_wakeup_pipe_open_for_the_exit_hook():
    # CPython 3.11's exit hook writes to every live pool's wake-up pipe without the
    # pool's lock; a manager thread closing it meanwhile printed "Bad file descriptor"
    # after a Ctrl-C. _terminate must return only once that thread has closed it.
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import process as cf_process

    from studies.executor import _terminate

    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))
    pool.submit(time.sleep, 30)
    time.sleep(0.5)  # the manager thread and the worker are up
    manager = pool._executor_manager_thread  # this pool's, not another test's
    assert manager is not None and manager.is_alive(), "no live manager thread: nothing seen"
    wakeup = cf_process._threads_wakeups[manager]
    _terminate(pool)
    assert not manager.is_alive() and wakeup._closed
