"""The results folder: durable writes, damaged state files, one-line cells, --out checks."""

import csv
import json
import os

import pytest

from posture_align.errors import ConfigError, PostureAlignError
from studies.output import atomic_write_text
from studies.store import StudyStore, check_out_dir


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


@pytest.mark.parametrize("content", ["", "[", '[{"case": "case-0000"', "{}", "[]", "[1, 2]"])
def test_a_damaged_result_is_not_done_and_reads_as_one_failed_row(tmp_path, content):
    store = StudyStore(tmp_path)
    store.write_rows("case-0000", rows())
    assert store.done("case-0000")
    (store.case_dir("case-0000") / "result.json").write_text(content)
    assert not store.done("case-0000")
    [row] = store.read_rows("case-0000")
    assert row["status"] == "failed" and "no result recorded" in row["error"]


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
    store = StudyStore(tmp_path)
    store.write_rows("case-0000", rows(status="failed", error="OSError: [Errno 28] disk full"))
    store.write_rows("case-0001", rows("case-0001", "failed", "MemoryError: (x)"))
    store.write_rows("case-0002", rows("case-0002", "failed", "stroke: leaves its stroke"))
    assert not store.done("case-0000") and not store.done("case-0001")
    assert store.done("case-0002")  # a permanent failure stays
    [row] = store.read_rows("case-0000")
    assert row["status"] == "failed" and "computed again on resume" in row["error"]
    store.write_rows("case-0000", rows())  # the retry succeeds
    assert store.done("case-0000") and not (store.case_dir("case-0000") / "retry.json").exists()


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
        store.case_dir("../x")
    assert not (tmp_path / "escape.parquet").exists()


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
