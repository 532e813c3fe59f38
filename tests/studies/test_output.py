"""Output files are readable by colleagues: the umask's mode, never mkstemp's 0600."""

from __future__ import annotations

import os
import stat

import pytest

from studies.cli import main
from studies.output import atomic_write_text


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(path):
    return stat.S_IMODE(path.stat().st_mode)


def test_atomic_writes_take_the_umask(tmp_path, umask_022):
    atomic_write_text(tmp_path / "a.json", "{}")
    assert mode(tmp_path / "a.json") == 0o644
    os.umask(0o077)
    atomic_write_text(tmp_path / "b.json", "{}")
    assert mode(tmp_path / "b.json") == 0o600  # a private umask is respected too


def test_every_output_of_a_command_is_0644_under_umask_022(tmp_path, umask_022, capsys):
    out = tmp_path / "o"
    assert main(["inverse-dynamics", "--out", str(out)]) == 0
    files = [p for p in out.iterdir()]
    assert {p.name for p in files} >= {"forces.csv", "summary.json", "drives.png"}
    assert {p.name: mode(p) for p in files} == {p.name: 0o644 for p in files}
    assert mode(out) == 0o755
