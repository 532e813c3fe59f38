"""A batch's time series: one matrix per row, copied into the Arrow columns in one pass.

The fast path (:func:`studies.dataset._block_columns`) must give exactly the
table the column-by-column path gives, whatever mix of rows a batch holds.
"""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from studies.dataset import _block_columns, batch_table, write_batch
from studies.store import CaseSeries, StudyStore

NAMES = ["t", "drive_1z", "f_int"]


def matrix(n, seed):
    """A (n, 3) matrix of distinct values, as forces_columns gives (samples × columns)."""
    return np.random.default_rng(seed).normal(size=(n, len(NAMES)))


def columns(cols, names=NAMES):
    """The series of one row as analyses gives it: views of the matrix, and a text column."""
    series = {n: cols[:, k] for k, n in enumerate(names)}
    series["status"] = ["ok"] * cols.shape[0]
    return series


def record(case, series):
    row = {"case": case, "analysis": "a", "method": "dc", "peak": 1.5, "status": "ok"}
    return {"row": row, "config": "{}", "series": series}


def test_the_columns_of_one_matrix_are_kept_as_that_matrix():
    cols = matrix(7, 0)
    s = CaseSeries(columns(cols))
    assert s.matrix is cols  # not copied
    assert s.numeric == tuple(NAMES) and list(s) == [*NAMES, "status"]
    assert s["status"] == ["ok"] * 7
    for k, n in enumerate(NAMES):
        assert np.array_equal(s[n], cols[:, k])
    assert s.nbytes == cols.nbytes


def test_columns_of_separate_arrays_are_stacked_and_others_kept_as_given():
    cols = matrix(5, 1)
    given = {
        "t": cols[:, 0].copy(),
        "drive_1z": cols[:, 2],  # a column of the matrix, out of order: stacked
        "n": np.arange(5),  # integers: not float64, kept as given
        "short": np.zeros(3),  # another length: kept as given
        "list": [1.0, 2.0],
    }
    s = CaseSeries(given)
    assert s.numeric == ("t", "drive_1z") and s.matrix.shape == (5, 2)
    assert not np.shares_memory(s.matrix, cols)
    assert np.array_equal(s["drive_1z"], cols[:, 2]) and np.array_equal(s["t"], cols[:, 0])
    assert s["n"].dtype.kind == "i" and s["list"] == [1.0, 2.0] and len(s["short"]) == 3
    assert list(s) == list(given)


def plain(series):
    """The same series as a plain dict of arrays: the column-by-column path."""
    return None if series is None else {k: series[k] for k in series}


#: Rows of one batch, and the columns the one-pass path builds for them.
ROWS = {
    "same columns": (lambda: [CaseSeries(columns(matrix(n, n))) for n in (4, 6, 5)], NAMES),
    "a row without series": (
        lambda: [CaseSeries(columns(matrix(4, 0))), None, CaseSeries(columns(matrix(3, 1)))],
        NAMES,
    ),
    "columns in another order": (
        lambda: [
            CaseSeries(columns(matrix(4, 2))),
            CaseSeries(columns(matrix(5, 3), names=["f_int", "t", "drive_1z"])),
        ],
        NAMES,
    ),
    "a row lacking a column": (
        lambda: [
            CaseSeries(columns(matrix(4, 4))),
            CaseSeries(columns(matrix(2, 5)[:, :2].copy(), names=NAMES[:2])),
        ],
        NAMES[:2],
    ),
    "no samples": (
        lambda: [CaseSeries(columns(matrix(0, 6))), CaseSeries(columns(matrix(3, 7)))],
        NAMES,
    ),
    "plain dicts": (lambda: [columns(matrix(3, 8))], []),
}


@pytest.mark.parametrize("kind", list(ROWS))
def test_the_one_pass_table_equals_the_column_by_column_one(kind):
    make, one_pass = ROWS[kind]
    series = make()
    assert sorted(_block_columns(series, [*NAMES, "status"])) == sorted(one_pass)
    fast = batch_table([record(f"c{i}", s) for i, s in enumerate(series)], {}, {})
    slow = batch_table([record(f"c{i}", plain(s)) for i, s in enumerate(series)], {}, {})
    assert fast.schema == slow.schema
    assert fast.equals(slow)
    for i, s in enumerate(series):  # and each list is the row's own samples
        for n in NAMES:
            got = fast.column(f"series_{n}")[i].as_py()
            if s is None or n not in s:
                assert got is None
            else:
                assert np.array_equal(np.asarray(got, float), s[n])


def test_a_batch_written_from_matrices_reads_back_exactly(tmp_path):
    store = StudyStore(tmp_path)
    kept = {}
    for i in range(3):
        cols = matrix(2001, 10 + i)
        kept[f"c{i}"] = cols
        store.write_series(f"c{i}", "a-dc", columns(cols))
        store.write_config(f"c{i}", {"i": i})
        store.write_rows(f"c{i}", [record(f"c{i}", None)["row"]])
    records = [r for i in range(3) for r in store.take(f"c{i}")]
    [path] = write_batch(tmp_path, "b", records, {}, {})
    table = pq.read_table(tmp_path / path)
    assert table.schema.field("series_t").type == pa.list_(pa.float64())
    for row in table.to_pylist():
        cols = kept[row["case"]]
        for k, n in enumerate(NAMES):
            assert np.array_equal(np.asarray(row[f"series_{n}"]), cols[:, k])  # bit for bit
        assert row["series_status"] == ["ok"] * 2001


def test_a_task_that_failed_whole_leaves_the_batch_size_as_it_was(tmp_path):
    """A task raising out of its worker gives a result with no time: nothing to learn."""
    from studies.batch import Batcher, failure_result

    items = [
        {"case_id": f"case-{i:04d}", "analyses": [{"kind": "inverse-dynamics"}]} for i in range(9)
    ]
    batcher = Batcher(items, 1, None, {"root": str(tmp_path)})
    task = batcher.next_task()
    result = failure_result(task, ValueError("a bug"))
    assert result["done"]  # recorded as failed, not retried
    batcher.learn(result)
    assert batcher.per_case is None and batcher.size() == 1


def test_statistics_are_written_for_the_scalar_columns_only(tmp_path):
    store = StudyStore(tmp_path)
    store.write_series("c0", "a-dc", columns(matrix(50, 20)))
    store.write_rows("c0", [record("c0", None)["row"]])
    [path] = write_batch(tmp_path, "b", store.take("c0"), {}, {})
    group = pq.ParquetFile(tmp_path / path).metadata.row_group(0)
    stats = {
        group.column(i).path_in_schema: group.column(i).is_stats_set
        for i in range(group.num_columns)
    }
    assert stats["peak"] and stats["case"]  # a reader may skip a file by them
    assert not stats["series_t.list.element"] and not stats["series_status.list.element"]
    assert pq.read_table(tmp_path / path).column("peak").to_pylist() == [1.5]
