"""The results dataset: one Parquet dataset that round-trips summary.csv and survives crashes."""

import ast
import csv
import json
import textwrap

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from studies.cli import main
from studies.dataset import (
    SCHEMA_FILE,
    partition_dir,
    read_results,
    write_batch,
    write_schema_files,
)
from studies.ledger import LEDGER, Ledger
from studies.store import _cell
from tests._helpers import TIMING

# Mixed kinds on purpose: an int among the float masses, a vector, text (an
# expression) and a case that leaves its stroke (a failed row, no metrics).
STUDY = """
[study]
name = "ds"
[base.trajectory]
kind = "expression"
time = { start = 0.0, stop = 1.0, step = 0.05 }
alpha = "0"
beta = "0"
[base.mechanism.friction]
model = "none"
[base.limits]
internal_force = 5000.0
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "polygon:center"]
[sweep]
mode = "zip"
"mechanism.platform.mass" = [400, 561.0, 800.0, 500.0]
"mechanism.platform.com" = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0, 0, 0]]
"trajectory.z" = ["1.24 + 0.05*sin(t)", "1.24 + 0.5*sin(t)", "1.24 - 0.05*sin(t)", "1.24"]
"""


def write_study(tmp_path, text=STUDY):
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(text))
    return path


def run(path, out, *extra):
    return main(["study", str(path), "--out", str(out), "--no-progress", *extra])


def summary(path, timing=False):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if timing or k not in TIMING} for r in rows]


def dataset_rows(out):
    table = ds.dataset(out / "results", partitioning="hive").to_table()
    return table.to_pylist()


def same_cell(text, value):
    """A summary.csv cell against the dataset's value of it."""
    if value is None:
        return text == ""
    if isinstance(value, list):
        return np.allclose(ast.literal_eval(text), value, rtol=0, atol=0)
    if isinstance(value, bool):
        return text == str(value)
    if isinstance(value, int | float):
        return float(text) == float(value)
    return text == _cell(value, 500 if len(text) > 500 else None)


def test_the_dataset_round_trips_every_column_of_the_summary(tmp_path):
    out = tmp_path / "out"
    assert run(write_study(tmp_path), out, "--workers", "2") == 1  # one case fails
    csv_rows = summary(out / "summary.csv", timing=True)
    by_key = {(r["case"], r["analysis"], r["method"]): r for r in dataset_rows(out)}
    assert len(by_key) == len(csv_rows) == 8  # each row once
    assert {r["status"] for r in csv_rows} == {"ok", "failed"}
    for row in csv_rows:
        value = by_key[(row["case"], row["analysis"], row["method"])]
        for column, text in row.items():
            assert column in value, column
            assert same_cell(text, value[column]), (row["case"], column, text, value[column])
    # the read in one call has every column, typed: the swept vector one number per
    # element (as in summary.csv), the text text
    schema = ds.dataset(out / "results", partitioning="hive").schema
    for k in range(3):
        assert schema.field(f"mechanism.platform.com[{k}]").type == pa.float64()
    assert schema.field("mechanism.platform.mass").type == pa.float64()
    assert schema.field("trajectory.z").type == pa.string()
    assert schema.field("series_drive_1z").type == pa.list_(pa.float64())
    ok = by_key[("case-0000", "inverse-dynamics", "dc")]
    assert len(ok["series_t"]) == 21 and ok["series_status"] == ["ok"] * 21
    assert by_key[("case-0001", "inverse-dynamics", "dc")]["series_t"] is None  # failed
    assert read_results(out).num_rows == 8


def test_the_metadata_carries_units_version_and_config(tmp_path):
    out = tmp_path / "out"
    run(write_study(tmp_path), out, "--workers", "1")
    schema = ds.dataset(out / "results", partitioning="hive").schema
    units = json.loads(schema.metadata[b"posture_align.units"])
    assert units["peak_drive_1z"] == "N" and units["seconds"] == "s"
    assert units["mechanism.platform.mass"] == "kg" and units["series_t"] == "s"
    assert units["mechanism.platform.com[1]"] == "m"  # an element has its vector's unit
    assert units["drive_excess_2z"] == "N"
    assert units["series_d_2x"] == "m" and units["infeasible_samples"] == "1"
    assert set(schema.names) - {"analysis", "method"} <= set(units)
    for path in sorted((out / "results").rglob("*.parquet")):
        meta = pq.read_schema(path).metadata
        assert set(json.loads(meta[b"posture_align.units"])) == set(pq.read_schema(path).names)
        config = json.loads(meta[b"posture_align.config"])
        assert config["paths"] == [  # the sweep's summary columns, a vector per element
            "mechanism.platform.mass",
            "mechanism.platform.com[0]",
            "mechanism.platform.com[1]",
            "mechanism.platform.com[2]",
            "trajectory.z",
        ]
        assert config["base"]["mechanism"]["friction"]["model"] == "none"
        assert config["digest"] == json.loads((out / "study.json").read_text())["digest"]
        assert meta[b"posture_align.version"]
    rows = {(r["case"], r["method"]): r for r in dataset_rows(out)}
    case = json.loads(rows[("case-0002", "dc")]["config"])  # the case's own, resolved
    assert case["mechanism"]["platform"]["mass"] == 800.0
    assert case["mechanism"]["platform"]["com"] == [0.0, 0.02, 0.0]
    assert case["dynamics"]["friction_tol"] == 1e-9  # a default, filled in


def test_a_torn_batch_is_removed_and_its_cases_run_once(tmp_path, capsys):
    path = write_study(tmp_path)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run(path, ref, "--workers", "1", "--batch", "2")
    run(path, out, "--workers", "1", "--batch", "2")
    lines = (out / LEDGER).read_bytes().splitlines(keepends=True)
    assert len(lines) == 2
    # a crash after the last batch's files were renamed into place, before its ledger
    # line was complete: half the line on the disk, and a temporary file of another batch
    (out / LEDGER).write_bytes(lines[0] + lines[1][: len(lines[1]) // 2])
    (out / "summary.csv").unlink()
    torn = partition_dir(out, "inverse-dynamics", "dc") / ".batch-x.parquet.tmp"
    torn.write_bytes(b"PAR1 half a file")
    capsys.readouterr()
    assert run(path, out, "--workers", "1", "--batch", "2") == 1
    assert "2 cases run, 2 already done" in capsys.readouterr().out
    assert not torn.exists()
    keys = [(r["case"], r["analysis"], r["method"]) for r in dataset_rows(out)]
    assert len(keys) == len(set(keys)) == 8  # no case missing, none twice
    assert summary(out / "summary.csv") == summary(ref / "summary.csv")
    state = Ledger(out).load()
    files = {p.relative_to(out).as_posix() for p in (out / "results").rglob("batch-*.parquet")}
    assert files == state.files  # every file on disk is committed


def test_files_written_but_never_committed_are_ignored_then_removed(tmp_path):
    path = write_study(tmp_path)
    out = tmp_path / "out"
    run(path, out, "--workers", "1", "--batch", "4")
    lines = (out / LEDGER).read_bytes().splitlines(keepends=True)
    assert len(lines) == 1
    committed = Ledger(out).load().files
    (out / LEDGER).write_bytes(b"")  # as if killed just before the ledger line
    assert read_results(out).num_rows == 0  # what the ledger holds, not what lies there
    assert run(path, out, "--workers", "1", "--batch", "4") == 1
    assert not committed & Ledger(out).load().files  # the old files went
    assert all((out / f).is_file() for f in Ledger(out).load().files)
    assert len(dataset_rows(out)) == 8


def test_batches_give_the_same_results_as_single_cases(tmp_path):
    path = write_study(tmp_path)
    one, four = tmp_path / "one", tmp_path / "four"
    run(path, one, "--workers", "2", "--batch", "1")
    run(path, four, "--workers", "1", "--batch", "4")
    assert summary(one / "summary.csv") == summary(four / "summary.csv")
    assert len(Ledger(one).load().files) == 8 and len(Ledger(four).load().files) == 2

    def rows(out):
        got = sorted(dataset_rows(out), key=lambda r: (r["case"], r["method"]))
        return [{k: v for k, v in r.items() if k not in TIMING} for r in got]

    assert rows(one) == rows(four)


def test_a_column_only_some_files_have_is_read_from_all(tmp_path):
    """The first file a reader finds lacks a column: the schema file makes it known."""
    meta = {b"posture_align.version": b"x"}
    row = {"case": "c0", "analysis": "a", "method": "dc", "n": 1, "status": "ok"}
    files = write_batch(tmp_path, "1", [{"row": row, "config": None, "series": None}], {}, meta)
    late = {**row, "case": "c1", "analysis": "b", "n": 2.5, "extra": "x"}
    series = {"t": np.array([0.0, 1.0])}
    files += write_batch(
        tmp_path, "2", [{"row": late, "config": "{}", "series": series}], {}, meta
    )
    write_schema_files(tmp_path, files)
    assert (partition_dir(tmp_path, "a", "dc") / SCHEMA_FILE).is_file()
    table = ds.dataset(tmp_path / "results", partitioning="hive").to_table()
    assert table.schema.field("n").type == pa.float64()  # int widened by the float
    got = {r["case"]: r for r in table.to_pylist()}
    assert got["c0"]["extra"] is None and got["c1"]["extra"] == "x"
    assert got["c1"]["series_t"] == [0.0, 1.0] and got["c0"]["n"] == 1.0
    assert pq.read_table(tmp_path / "results").num_rows == 2


@pytest.mark.parametrize("name", ["", "../x"])
def test_partition_names_stay_inside_the_dataset(tmp_path, name):
    if not name:
        with pytest.raises(Exception, match="not a name"):
            partition_dir(tmp_path, "a", name)
        return
    folder = partition_dir(tmp_path, "a", name)
    assert folder.parent.parent == tmp_path / "results" and "/" not in folder.name
