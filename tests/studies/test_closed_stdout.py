"""A reader that closes standard output early (``| head``) does not break a command."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "studies" / "examples"


@pytest.mark.parametrize(
    ("argv", "files"),
    [
        (["compare", str(EXAMPLES / "3ppps.toml"), "--no-plots"], ["comparison.csv", "case.json"]),
        (["inverse-dynamics"], ["forces.csv", "summary.json"]),
        (["study", "paper", "--workers", "1", "--no-progress"], ["summary.csv", "report.html"]),
    ],
)
def test_a_closed_pipe_neither_fails_the_command_nor_loses_its_files(tmp_path, argv, files):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "studies.cli", *argv, "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # as `| head -0` would: every print meets a closed pipe
    err = proc.stderr.read()
    code = proc.wait(timeout=300)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 0, err
    for name in files:
        assert (out / name).is_file(), name
