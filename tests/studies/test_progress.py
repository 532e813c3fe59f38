"""Tests for studies.progress: the time left of a study leaves out the workers' start-up."""

from __future__ import annotations

import tqdm.std

import studies.progress as progress_module
from studies.progress import RUNNING, STARTING, CaseProgress


def test_the_time_left_is_of_the_cases_after_the_first_result(monkeypatch, capsys):
    clock = [0.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: clock[0])
    monkeypatch.setattr(progress_module, "_terminal", lambda: True)  # redrawn at every update
    progress = CaseProgress(1000, 0, enabled=True)
    assert progress._bar.desc == STARTING
    clock[0] = 56.0  # the workers' start-up (numba compiling its kernels): one case back
    progress.update(1)
    bar = progress._bar
    assert bar.desc == RUNNING and bar.n == 1
    assert bar.format_dict["elapsed"] == 0.0  # no rate yet: no time left promised
    for k in range(1, 6):  # then 20 cases a second
        clock[0] = 56.0 + k
        progress.update(20)
    meter = bar.format_dict
    left = (1000 - bar.n) / meter["rate"]
    assert bar.n == progress.n == 101
    assert 40.0 < left < 50.0  # 899 cases at 20 a second, not 15 hours at 1 per 56 s
    progress.close()
    err = capsys.readouterr().err
    assert "workers starting" in err and "101/1000" in err


def test_a_resumed_study_starts_at_its_cases_done(capsys):
    progress = CaseProgress(1000, 443, enabled=True)
    assert progress._bar.n == 443
    progress.update(7)
    assert progress.n == 450 and progress._bar.n == 450 and progress._bar.initial == 450
    progress.update(50)
    assert progress._bar.n == 500
    progress.close()
    quiet = CaseProgress(1000, 443, enabled=False)  # --no-progress: counted, nothing shown
    quiet.update(7)
    quiet.close()
    assert quiet.n == 450
    assert "443/1000" in capsys.readouterr().err


def test_to_a_log_file_the_bar_is_redrawn_at_most_every_30_s(monkeypatch, capsys):
    clock = [0.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: clock[0])
    progress = CaseProgress(1000, 0, enabled=True)  # stderr captured: not a terminal
    for k in range(1, 101):  # 100 results, one a second
        clock[0] = float(k)
        progress.update(10)
    progress.close()
    err = capsys.readouterr().err
    assert err.count("\r") < 10  # the first lines, one every 30 s and the last
    assert "1000/1000" in err


def test_with_two_workers_the_clock_restarts_at_the_second_worker_s_first_result(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: clock[0])
    monkeypatch.setattr(progress_module, "_terminal", lambda: True)
    progress = CaseProgress(1000, 0, enabled=True, workers=2)
    clock[0] = 56.0
    progress.update(10)  # worker 1's first batch, its start-up in it
    assert progress._bar.desc == STARTING
    clock[0] = 57.0
    progress.update(10)  # worker 2's, a moment later: the start-up is over
    assert progress._bar.desc == RUNNING and progress._bar.n == 20
    for k in range(1, 4):
        clock[0] = 57.0 + k
        progress.update(10)  # 10 cases a second from here
    left = (1000 - progress._bar.n) / progress._bar.format_dict["rate"]
    assert 90.0 < left < 100.0
    progress.close()
    # fewer cases left than workers: the first result ends the start-up
    few = CaseProgress(1000, 999, enabled=True, workers=4)
    few.update(1)
    assert few._bar.desc == RUNNING
    few.close()
