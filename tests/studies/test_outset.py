"""Output sets: a command's files are all this run's or all the last run's, never a mix."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from posture_align.errors import ConfigError
from studies.outset import MARKER, OutputSet


def write_set(out, files, command="test"):
    with OutputSet(out, command) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
    return stage


def listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_set_lands_whole_with_its_marker(tmp_path):
    out = tmp_path / "o"
    write_set(out, {"forces.csv": "a", "summary.json": "{}"})
    assert listing(out) == sorted([MARKER, "forces.csv", "summary.json"])
    marker = json.loads((out / MARKER).read_text())
    assert marker["command"] == "test" and marker["files"] == ["forces.csv", "summary.json"]
    assert [p for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []


def test_files_an_earlier_run_wrote_go_with_it(tmp_path):
    out = tmp_path / "o"
    write_set(out, {"forces.csv": "a", "drives.png": "png"})
    with OutputSet(out, "test") as stage:
        (stage / "forces.csv").write_text("b")
    assert listing(out) == sorted([MARKER, "forces.csv"])
    assert (out / "forces.csv").read_text() == "b"


def test_removed_names_the_old_files(tmp_path):
    out = tmp_path / "o"
    write_set(out, {"forces.csv": "a", "drives.png": "png"})
    outputs = OutputSet(out, "test")
    with outputs as stage:
        (stage / "forces.csv").write_text("b")
    assert outputs.removed == ["drives.png"]


def test_an_error_leaves_the_old_set(tmp_path):
    out = tmp_path / "o"
    write_set(out, {"forces.csv": "old"})
    with pytest.raises(KeyboardInterrupt), OutputSet(out, "test") as stage:
        (stage / "forces.csv").write_text("new")
        raise KeyboardInterrupt
    assert (out / "forces.csv").read_text() == "old"
    assert [p for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []


def test_a_kill_mid_swap_is_repaired_by_the_next_run(tmp_path):
    out = tmp_path / "o"
    old = tmp_path / ".o.old-99999"
    old.mkdir()
    (old / "forces.csv").write_text("old")
    (tmp_path / ".o.partial-99998").mkdir()
    with OutputSet(out, "test"):
        # the old set is back before anything is computed
        assert (out / "forces.csv").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_someone_elses_folder_is_never_replaced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    outputs = OutputSet(out, "test")
    with outputs as stage:
        (stage / "forces.csv").write_text("a")
    assert outputs.merged
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "forces.csv").read_text() == "a"


def test_a_bad_out_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"), OutputSet(tmp_path / "file", "t"):
        pytest.fail("the body must not run")
    with pytest.raises(ConfigError, match="is a file"), OutputSet(tmp_path / "file" / "o", "t"):
        pytest.fail("the body must not run")


WRITER = textwrap.dedent(
    """
    import sys, time
    from studies.outset import OutputSet
    out, tag = sys.argv[1], sys.argv[2]
    with OutputSet(out, "test") as stage:
        for k in range(40):
            (stage / f"f{k:02d}.csv").write_text(tag)
            time.sleep(0.002)
    print("done", flush=True)
    """
)


def test_sigkill_at_any_moment_leaves_one_whole_set(tmp_path):
    # The old set has 40 files tagged 'old'; runs writing 'new' are killed at random moments.
    out = tmp_path / "o"
    names = [f"f{k:02d}.csv" for k in range(40)]
    write_set(out, dict.fromkeys(names, "old"))
    seen = set()
    for delay in (0.0, 0.02, 0.05, 0.08, 0.11, 0.15, 0.4):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(out), "new"], stdout=subprocess.PIPE
        )
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        OutputSet(out, "test").recover()  # what the next run does first
        assert sorted(p.name for p in out.iterdir()) == sorted([*names, MARKER])
        tags = {(out / name).read_text() for name in names}
        assert tags in ({"old"}, {"new"})  # one whole set, never a mix
        seen |= tags
        assert [p for p in tmp_path.iterdir() if p.name != "o"] == []
        write_set(out, dict.fromkeys(names, "old"))
    assert "old" in seen  # the early kills did hit the writing


def test_a_file_someone_adds_to_an_owned_folder_survives(tmp_path):
    out = tmp_path / "o"
    write_set(out, {"forces.csv": "a", "drives.png": "png"})
    (out / "notes.txt").write_text("mine")  # a colleague's file, after our set landed
    outputs = OutputSet(out, "test")
    with outputs as stage:
        (stage / "forces.csv").write_text("b")
    assert (out / "notes.txt").read_text() == "mine"
    assert outputs.merged and (out / "forces.csv").read_text() == "b"


def test_the_marker_records_the_command_line_and_when(tmp_path, monkeypatch):
    """The arguments studies.cli.main ran (not sys.argv: a program calling main with its
    own list records that list); a Python caller of the library records none."""
    import json

    from studies.cli import main
    from studies.outset import OutputSet

    args = ["inverse-dynamics", "--out", str(tmp_path / "o"), "--no-plots"]
    monkeypatch.setattr("sys.argv", ["python", "-m", "other", "--secret-flag"])
    assert main(args) == 0
    marker = json.loads((tmp_path / "o" / ".posture-align.json").read_text())
    assert marker["argv"] == ["posture-align", *args]
    assert marker["written_utc"].endswith("+00:00") and marker["command"] == "inverse-dynamics"
    with OutputSet(tmp_path / "p", "api") as stage:  # the library, called from Python
        (stage / "x.txt").write_text("x")
    assert json.loads((tmp_path / "p" / ".posture-align.json").read_text())["argv"] is None
