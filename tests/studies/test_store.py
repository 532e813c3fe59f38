"""The results folder: durable writes, a torn ledger, one-line cells, --out checks."""

import csv
import json
import os
from pathlib import Path

import pytest

from posture_align.errors import ConfigError, PostureAlignError
from studies.ledger import LEDGER, Ledger
from studies.output import atomic_write_text
from studies.store import (
    StudyStore,
    check_out_dir,
    is_transient_rows,
    mark_transient,
    retry_count,
)


def rows(case="case-0000", status="ok", error=""):
    return [
        {
            "case": case,
            "analysis": "a",
            "method": "dc",
            "seconds": 0.1,
            "status": status,
            "error": error,
        }
    ]


def commit(root, case="case-0000"):
    """Commit one batch of one finished case, as the executor does."""
    Ledger(root).append({"batch": case, "files": [], "done": {case: rows(case)}})


@pytest.mark.parametrize("tail", [b"", b"{", b'{"batch": "x", "done": {"case-0001"', b"\xff\xfe"])
def test_a_torn_ledger_line_is_not_done_and_is_cut_off(tmp_path, tail):
    commit(tmp_path)
    commit(tmp_path, "case-0001")
    whole = (tmp_path / LEDGER).read_bytes()
    (tmp_path / LEDGER).write_bytes(whole[: whole.index(b"\n") + 1] + tail)  # killed mid-write
    store = StudyStore(tmp_path)
    assert store.done("case-0000") and not store.done("case-0001")
    [row] = store.read_rows("case-0001")
    assert row["status"] == "failed" and "no result recorded" in row["error"]
    ledger = Ledger(tmp_path)
    ledger.acquire()  # a new run: the torn tail goes before anything is appended
    try:
        assert (tmp_path / LEDGER).read_bytes() == whole[: whole.index(b"\n") + 1]
        commit(tmp_path, "case-0001")
    finally:
        ledger.release()
    assert StudyStore(tmp_path).done("case-0001")


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    first = Ledger(tmp_path)
    first.acquire()
    try:
        with pytest.raises(ConfigError, match="another posture-align run is writing"):
            Ledger(tmp_path).acquire()
    finally:
        first.release()
    Ledger(tmp_path).acquire()  # free again


def test_a_damaged_manifest_refuses_the_folder_with_a_clear_message(tmp_path):
    store = StudyStore(tmp_path)
    store.open("s", "abc", 3)
    store.open("s", "abc", 3)  # the same study: fine
    (tmp_path / "study.json").write_text('{"name": "s", "dig')
    with pytest.raises(ConfigError, match=r"study.json: unreadable or truncated"):
        store.open("s", "abc", 3)
    (tmp_path / "study.json").write_bytes(b"\xff")
    with pytest.raises(ConfigError, match=r"study.json: unreadable or truncated"):
        store.open("s", "abc", 3)


def test_a_changed_input_is_named(tmp_path):
    store = StudyStore(tmp_path)
    store.open("s", "d1", 2, {"traj.csv": "aaa", "base.toml": "bbb"}, "1.0")
    with pytest.raises(ConfigError, match=r"changed since: traj.csv\. Resuming would mix"):
        store.open("s", "d2", 2, {"traj.csv": "ccc", "base.toml": "bbb"}, "1.0")
    with pytest.raises(ConfigError, match=r"computed by posture-align 1.0, this is 2.0"):
        store.open("s", "d3", 2, {"traj.csv": "aaa", "base.toml": "bbb"}, "2.0")


def test_transient_failures_are_not_done(tmp_path):
    for case, error in [
        ("case-0000", "OSError: [Errno 28] disk full"),
        ("case-0001", "MemoryError: (x)"),
        ("case-0002", "stroke: leaves its stroke"),
    ]:
        rows_ = rows(case, "failed", error)
        key = "retry" if is_transient_rows(rows_) else "done"
        Ledger(tmp_path).append({"batch": case, "files": [], key: {case: mark_transient(rows_)}})
    store = StudyStore(tmp_path)
    assert not store.done("case-0000") and not store.done("case-0001")
    assert store.done("case-0002")  # a permanent failure stays
    [row] = store.read_rows("case-0000")
    assert row["status"] == "failed" and "computed again on resume" in row["error"]
    assert retry_count(tmp_path, ["case-0000", "case-0001", "case-0002"]) == 2
    commit(tmp_path)  # the retry succeeds
    store.refresh()
    assert store.done("case-0000") and store.read_rows("case-0000")[0]["status"] == "ok"
    assert retry_count(tmp_path, ["case-0000", "case-0001", "case-0002"]) == 1


def test_summary_error_cells_are_one_line(tmp_path):
    store = StudyStore(tmp_path)
    error = "ValueError: bad (Traceback (most recent call last):\n  File 'x'\nValueError: bad)"
    path = store.write_summary(rows(status="failed", error=error + "x" * 2000), [])
    text = path.read_text()
    assert len(text.splitlines()) == 2
    [row] = list(csv.DictReader(text.splitlines()))
    assert row["error"].startswith("ValueError: bad (Traceback") and len(row["error"]) < 600


def test_series_and_case_names_cannot_leave_the_folder(tmp_path):
    store = StudyStore(tmp_path / "out")
    with pytest.raises(PostureAlignError, match="not a plain file name"):
        store.write_series("case-0000", "../../escape", {"t": [0.0]})
    with pytest.raises(PostureAlignError, match="not a plain file name"):
        store.write_rows("../x", rows())
    assert not (tmp_path / "out").exists()  # nothing is written until the batch is


def test_a_case_s_outputs_are_taken_with_its_rows(tmp_path):
    store = StudyStore(tmp_path)
    store.write_series("case-0000", "a-polygon-center", {"t": [0.0, 1.0]})
    store.write_config("case-0000", {"m": 1})
    store.write_rows("case-0000", [{**rows()[0], "method": "polygon:center"}])
    [record] = store.take("case-0000")
    assert record["series"]["t"] == [0.0, 1.0] and record["config"] == '{"m": 1}'
    assert store.take("case-0000") == []  # forgotten once taken


def test_durable_write_replaces_whole_files(tmp_path):
    path = tmp_path / "a" / "f.json"
    atomic_write_text(path, json.dumps({"x": 1}))
    atomic_write_text(path, json.dumps({"x": 2}))
    assert json.loads(path.read_text()) == {"x": 2}
    assert [p.name for p in path.parent.iterdir()] == ["f.json"]


def test_out_checks(tmp_path):
    check_out_dir(tmp_path / "new" / "deeper")  # creatable: fine, nothing made
    assert not (tmp_path / "new").exists()
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_out_dir(tmp_path / "file")
    with pytest.raises(ConfigError, match="is a file, so no folder can be made"):
        check_out_dir(tmp_path / "file" / "sub")
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(ConfigError, match="is not writable"):
                check_out_dir(ro / "out")
        finally:
            ro.chmod(0o700)


def test_a_read_only_out_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # as for a non-root user
    with pytest.raises(ConfigError, match="is not writable"):
        check_out_dir(tmp_path / "out")


def test_a_dangling_symlink_out_is_refused_in_one_line(tmp_path):
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "dir")
    with pytest.raises(ConfigError, match="symbolic link to .*nowhere.*which does not exist"):
        check_out_dir(tmp_path / "dangling")
    assert not (tmp_path / "nowhere").exists()


def test_an_out_the_system_refuses_is_a_config_error_and_leaves_nothing(tmp_path):
    long = tmp_path / "x" / ("a" * 300)
    with pytest.raises(ConfigError, match=r"^--out .*: cannot make a folder there: File name"):
        check_out_dir(long)
    assert not (tmp_path / "x").exists()  # the folders made to probe are removed
    if os.path.isdir("/proc/self"):
        with pytest.raises(ConfigError, match="--out /proc/nope: cannot make a folder there"):
            check_out_dir(Path("/proc/nope"))


def test_a_failure_to_write_study_json_names_out(tmp_path, monkeypatch):
    import studies.store as store_module

    def refuse(path, text):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(store_module, "atomic_write_text", refuse)
    with pytest.raises(ConfigError, match="--out .*study.json: No space left on device"):
        StudyStore(tmp_path / "out").open("s", "d", 1)


def test_a_changed_sampling_setting_is_named(tmp_path):
    drawn = {"mode": "random", "seed": 1, "samples": 90}
    StudyStore(tmp_path).open("kill", "d1", 90, sampling=drawn)
    assert json.loads((tmp_path / "study.json").read_text())["sampling"] == drawn
    also = "; other settings may differ too"
    with pytest.raises(ConfigError, match=rf"sweep\.seed = 1 there, 2 in this run{also}\)"):
        StudyStore(tmp_path).open("kill", "d2", 90, sampling={**drawn, "seed": 2})
    with pytest.raises(ConfigError, match=rf"sweep\.samples = 90 there, 91 in this run{also}\)"):
        StudyStore(tmp_path).open("kill", "d3", 91, sampling={**drawn, "samples": 91})
    StudyStore(tmp_path).open("kill", "d1", 90, sampling=drawn)  # the same study resumes


def test_a_folder_without_sampling_settings_keeps_the_general_message(tmp_path):
    StudyStore(tmp_path).open("kill", "d1", 90)  # as written before the field existed
    with pytest.raises(ConfigError, match=r"a different study \('kill', or this one with other"):
        StudyStore(tmp_path).open("kill", "d2", 90, sampling={"mode": "random", "seed": 2})


def test_run_study_records_the_sampling_settings_and_names_a_changed_seed(tmp_path):
    from studies.entry import run_study
    from studies.sweep import load_study

    text = """
[study]
name = "kill"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.5 }
[base.mechanism.friction]
model = "none"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["mp"]
[sweep]
mode = "random"
samples = 2
seed = 1
"mechanism.platform.mass" = { normal = [561.0, 20.0] }
"""
    path = tmp_path / "s.toml"
    path.write_text(text)
    run_study(load_study(path), tmp_path / "o", workers=1)
    manifest = json.loads((tmp_path / "o" / "study.json").read_text())
    assert manifest["sampling"] == {"mode": "random", "seed": 1, "samples": 2}
    path.write_text(text.replace("seed = 1", "seed = 2"))
    with pytest.raises(ConfigError, match=r"sweep\.seed = 1 there, 2 in this run"):
        run_study(load_study(path), tmp_path / "o", workers=1)
