"""Output files are readable by colleagues: the umask's mode, never mkstemp's 0600."""

from __future__ import annotations

import os
import stat

import numpy as np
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


def test_the_streamed_csv_is_the_whole_csv(tmp_path, monkeypatch):
    import numpy as np

    import studies.output as output

    rng = np.random.default_rng(3)
    values = rng.normal(size=(50, 4)) * 10.0 ** rng.integers(-12, 12, size=(50, 4))
    values[0] = [0.0, -0.0, 1.0, 5e-324]  # zero, its sign, an integer, the smallest subnormal
    values[1] = [np.nan, np.inf, -np.inf, 1e22]
    text = [f"s{k}" for k in range(50)]
    output.write_numeric_csv(tmp_path / "whole.csv", ["a", "b", "c", "d"], values, text)
    monkeypatch.setattr(output, "CSV_CHUNK_ROWS", 7)  # many chunk boundaries, a short last one
    output.write_numeric_csv(tmp_path / "a.csv", ["a", "b", "c", "d"], values, text)
    streamed = (tmp_path / "a.csv").read_text()
    assert streamed == (tmp_path / "whole.csv").read_text()
    lines = streamed.splitlines()
    assert lines[0] == "a,b,c,d,status" and len(lines) == 51 and streamed.endswith("\n")
    assert [line.rsplit(",", 1)[1] for line in lines[1:]] == text
    back = np.array([[float(v) for v in line.split(",")[:4]] for line in lines[1:]])
    np.testing.assert_array_equal(back, values)  # round-trip precision, nan and inf included
    # -0.0 (a rounded-off zero) is written 0, as a colleague reads it: equal, sign dropped
    assert lines[1].split(",")[:2] == ["0", "0"] and not np.signbit(back[0, 1])


def test_a_csv_text_cell_that_would_need_quotes_is_refused(tmp_path):
    import numpy as np
    import pyarrow as pa
    import pytest

    import studies.output as output

    with pytest.raises(pa.ArrowInvalid):
        output.write_numeric_csv(tmp_path / "a.csv", ["a"], np.zeros((1, 1)), ["x,y"])
    assert not (tmp_path / "a.csv").exists()


def test_a_motion_the_memory_cannot_hold_is_refused_before_it_is_computed(
    tmp_path, capsys, monkeypatch
):
    import studies.resources as resources

    # Pretend the computer has 64 MiB: 2001 samples x 9 joints x 400 B = 7.2 MB fits,
    # 200001 samples (720 MB) do not.
    monkeypatch.setattr(resources, "physical_memory", lambda: 64 * 2**20)
    ok = tmp_path / "ok.toml"
    ok.write_text(
        '[trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 20.0, step = 0.01 }\n'
    )
    big = tmp_path / "big.toml"
    big.write_text(
        '[trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 20.0, step = 1e-4 }\n'
    )
    assert main(["inverse-dynamics", str(ok), "--out", str(tmp_path / "o1"), "--no-plots"]) == 0
    code = main(["inverse-dynamics", str(big), "--out", str(tmp_path / "o2"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2
    assert "trajectory.time: 200,001 samples would need about" in err and "GiB" in err
    assert not (tmp_path / "o2").exists()


def test_text_cells_of_any_script_and_empty_ones_are_written_as_given(tmp_path):
    """The text column goes to Arrow from its UTF-8 bytes (no pandas import): non-ASCII
    text, an empty string and None (an empty cell) are written as given, at a chunk edge."""
    import csv

    import studies.output as output
    from studies.output import write_numeric_csv

    n = output.CSV_CHUNK_ROWS + 2
    values = np.arange(2 * n, dtype=float).reshape(n, 2)
    text = ["ok"] * n
    text[0], text[1], text[output.CSV_CHUNK_ROWS] = "écart-Ω", "", None
    path = tmp_path / "t.csv"
    write_numeric_csv(path, ["a", "b"], values, text)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["a", "b", "status"] and len(rows) == n + 1
    assert rows[1][2] == "écart-Ω" and rows[2][2] == ""
    assert rows[output.CSV_CHUNK_ROWS + 1][2] == ""
    assert [float(x) for x in rows[-1][:2]] == list(values[-1]) and rows[-1][2] == "ok"
