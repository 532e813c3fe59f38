"""A study's results as one Parquet dataset: ``DIR/results/``, partitioned by analysis and method.

Layout (hive partitioning: ``pyarrow.dataset.dataset(DIR / "results",
partitioning="hive")``, ``pandas.read_parquet(DIR / "results")`` and DuckDB's
``read_parquet(..., hive_partitioning = true)`` give ``analysis`` and
``method`` back as columns)::

    results/analysis=<label>/method=<method>/batch-<id>.parquet
    results/analysis=<label>/method=<method>/0-schema.parquet

One row per case × analysis × method: every column of ``summary.csv`` but
``analysis`` and ``method`` (they are the partition), ``config`` (the case's
resolved configuration, JSON) and its time series as list columns
``series_<name>`` (one list of samples per row; ``series_t`` the time, s).
Each batch of finished cases is one immutable file with one row group per
partition it touches, written to a temporary name, flushed to disk and renamed;
only files recorded in the study's ledger (:mod:`studies.ledger`) are results.
``0-schema.parquet`` is an empty file holding the schema of the whole dataset
(the union of the batch files' columns, types widened), written after each run:
a reader that takes the schema of the first file it finds (pyarrow, pandas)
then sees every column.

The schema metadata of every file holds ``posture_align.version``,
``posture_align.units`` (JSON: column → SI unit, ``"1"`` dimensionless,
``""`` text), ``posture_align.config`` (the study as resolved: the study file as
read, its swept paths and digest, and the resolved base case) and
``posture_align.batch`` (the batch id).
"""

from __future__ import annotations

import json
import logging
import os
import urllib.parse
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from posture_align.errors import PostureAlignError
from studies.output import fsync_dir, fsync_path, temporary_beside

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "RESULTS",
    "SCHEMA_FILE",
    "SERIES_PREFIX",
    "dataset_files",
    "partition_dir",
    "read_results",
    "summary_unit",
    "value_kinds",
    "write_batch",
    "write_schema_files",
]

log = logging.getLogger(__name__)

#: The dataset folder inside a study's results folder.
RESULTS = "results"
#: The empty file in each partition that carries the whole dataset's schema.
SCHEMA_FILE = "0-schema.parquet"
#: Prefix of the time-series (list) columns.
SERIES_PREFIX = "series_"
#: Partition columns, in path order.
PARTITIONS = ("analysis", "method")
#: Longest ``[sweep]`` list written out in the files' metadata.
MAX_LISTED = 16
#: Columns that are never a swept value or a metric.
TEXT_COLUMNS = ("case", "status", "error", "broken_limit", "config")


def summary_unit(name: str) -> str:
    """The SI unit of a ``summary.csv`` column (``"1"`` for counts, ``""`` for text/unknown).

    A metric's from :func:`studies.units.metric_unit`; a swept configuration
    path's (an element ``com[0]`` has its vector's) the field's
    (:func:`studies.units.path_unit`), as the validation messages give it.
    """
    from studies.config import CaseConfig
    from studies.units import metric_unit, path_unit

    if "." in name:
        return path_unit(CaseConfig, name)
    return metric_unit(name)


def column_units(names: Iterable[str]) -> dict[str, str]:
    """Every column's unit: series columns as in ``forces.csv``, the others as in the summary."""
    from studies.provenance import column_unit

    return {
        n: column_unit(n.removeprefix(SERIES_PREFIX))
        if n.startswith(SERIES_PREFIX)
        else summary_unit(n)
        for n in names
    }


def partition_dir(root: Path, analysis: str, method: str) -> Path:
    """The partition folder of an analysis label and a method (URI-encoded, as hive reads).

    Raises
    ------
    PostureAlignError
        For an empty name (no folder could hold it).
    """
    parts = []
    for key, value in zip(PARTITIONS, (analysis, method), strict=True):
        if not value:
            raise PostureAlignError(f"{key} {value!r}: not a name a result folder can have")
        parts.append(f"{key}={urllib.parse.quote(value, safe='')}")
    return Path(root) / RESULTS / parts[0] / parts[1]


def study_config(study: Any) -> dict[str, Any]:
    """The study as resolved, for the files' metadata: the file as read, paths, digest, base.

    ``base`` is the base case validated with every default filled in (a case
    file: JSON is YAML); a case's own resolved configuration is its row's
    ``config``. A ``[sweep]`` list longer than :data:`MAX_LISTED` is given by
    its length (its values are the column of that path): every file carries
    this metadata, and a 10⁴-value list in each would slow every read.
    """
    from studies.config import read_mapping, validate_case

    source = dict(study.source) if isinstance(study.source, dict) else {}
    if isinstance(source.get("sweep"), dict):
        source["sweep"] = {
            k: f"<{len(v)} values: the column {k!r}>"
            if isinstance(v, list) and len(v) > MAX_LISTED
            else v
            for k, v in source["sweep"].items()
        }
    out: dict[str, Any] = {
        "name": study.name,
        "digest": study.digest,
        "paths": list(study.paths),
        "cases": len(study.cases),
        "study": source,
    }
    header = study.source.get("study") if isinstance(study.source, dict) else None
    base_file = header.get("base") if isinstance(header, dict) else None
    try:
        if isinstance(base_file, str):
            base = read_mapping(Path(study.base_dir) / Path(base_file).name)
        else:
            base = study.source.get("base") or {}
        out["base"] = validate_case(base, "base").model_dump(mode="json", exclude_none=True)
    except Exception as exc:  # noqa: BLE001 - provenance is best effort: say why it is missing
        out["base"] = None
        log.info("study metadata: the base case could not be resolved: %s", exc)
    return out


def _kind(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return "bool"
    if isinstance(v, int | np.integer):
        return "int"
    if isinstance(v, float | np.floating):
        return "float"
    if isinstance(v, str):
        return "str"
    if isinstance(v, list | tuple | np.ndarray) and all(
        _kind(x) in ("int", "float") for x in np.asarray(v, dtype=object).ravel()
    ):
        return "vector"
    return "other"


def value_kinds(values: Iterable[Any]) -> list[str]:
    """The kinds of the non-missing values, sorted (what :func:`write_batch` types a column by)."""
    return sorted({_kind(v) for v in values if v is not None})


def _array(values: list[Any], kinds: set[str]) -> pa.Array:
    """One column: bool, int64, float64, string, list<float64>; anything mixed as text."""
    import pyarrow as pa

    if not kinds:
        return pa.nulls(len(values))
    if kinds == {"bool"}:
        return pa.array(values, pa.bool_())
    if kinds == {"int"}:
        return pa.array([None if v is None else int(v) for v in values], pa.int64())
    if kinds <= {"int", "float"}:
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    if kinds == {"str"}:
        return pa.array(values, pa.string())
    if kinds == {"vector"}:
        return pa.array(
            [None if v is None else np.asarray(v, float).ravel() for v in values],
            pa.list_(pa.float64()),
        )
    return pa.array([None if v is None else str(v) for v in values], pa.string())


def _series_array(series: list[Any]) -> pa.Array:
    """A list column from one array (or None) per row: float64 or text samples."""
    import pyarrow as pa

    first = next((s for s in series if s is not None and len(s)), None)
    if first is not None and np.asarray(first).dtype.kind not in "fiub":
        return pa.array(series, pa.list_(pa.string()))
    # flat values and offsets: no conversion sample by sample; reshape(-1) keeps a
    # strided column a view, so that its values are copied once, by the concatenation
    parts = [np.asarray(s, dtype=float).reshape(-1) for s in series if s is not None]
    lengths = iter(p.size for p in parts)
    offsets = np.zeros(len(series) + 1, np.int64)
    offsets[1:] = np.cumsum([0 if s is None else next(lengths) for s in series])
    values = pa.array(np.concatenate(parts) if parts else np.zeros(0), pa.float64())
    nulls = [s is None for s in series]
    mask = pa.array(nulls, pa.bool_()) if any(nulls) else None
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), values, mask=mask)


def _block_columns(series: list[Any], names: list[str]) -> dict[str, pa.Array]:
    """The list columns of ``names`` that every row holds in its float matrix, built at once.

    Each row's series is a :class:`studies.store.CaseSeries` (or None: a null
    list in every column). A name is taken when every row with series holds it
    among its float columns (:attr:`~studies.store.CaseSeries.numeric`); the
    values of all these columns are then copied into one (columns, samples)
    buffer, one pass per row (its matrix transposed), and each column is a
    zero-copy :meth:`pyarrow.ListArray.from_arrays` over its row of the buffer
    with the offsets shared. The lists equal those :func:`_series_array` makes.
    """
    import pyarrow as pa

    from studies.store import CaseSeries

    present = [s for s in series if s is not None]
    if not present or not all(isinstance(s, CaseSeries) for s in present):
        return {}
    held = set.intersection(*(set(s.numeric) for s in present))
    block = [n for n in names if n in held]
    if not block:
        return {}
    lengths = [0 if s is None else s.matrix.shape[0] for s in series]
    offsets = np.zeros(len(series) + 1, np.int64)
    offsets[1:] = np.cumsum(lengths)
    flat = np.empty((len(block), int(offsets[-1])))
    for s, start, stop in zip(series, offsets[:-1], offsets[1:], strict=True):
        if s is None:
            continue
        if s.numeric == tuple(block):
            flat[:, start:stop] = s.matrix.T
        else:
            flat[:, start:stop] = s.matrix[:, [s.numeric.index(n) for n in block]].T
    nulls = [s is None for s in series]
    mask = pa.array(nulls, pa.bool_()) if any(nulls) else None
    shared = pa.array(offsets, pa.int32())
    return {
        n: pa.ListArray.from_arrays(shared, pa.array(flat[k], pa.float64()), mask=mask)
        for k, n in enumerate(block)
    }


def batch_table(
    records: Sequence[dict[str, Any]], kinds: dict[str, list[str]], metadata: dict[bytes, bytes]
) -> pa.Table:
    """The table of one partition of one batch.

    Parameters
    ----------
    records : sequence of dict
        ``row`` (a summary row), ``config`` (JSON text or None) and
        ``series`` (column → array of samples, or None).
    kinds : dict
        Column → the value kinds it has anywhere in the study (the swept
        values), so that every batch types it the same.
    metadata : dict
        Schema metadata shared by the study's files; the units are added.
    """
    import pyarrow as pa

    columns: list[str] = []
    for rec in records:
        for k in rec["row"]:
            if k not in PARTITIONS and k not in columns:
                columns.append(k)
    data: dict[str, pa.Array] = {}
    for name in columns:
        values = [rec["row"].get(name) for rec in records]
        data[name] = _array(values, set(value_kinds(values)) | set(kinds.get(name, ())))
    data["config"] = pa.array([rec.get("config") for rec in records], pa.string())
    names: list[str] = []
    for rec in records:
        for k in rec.get("series") or {}:
            if k not in names:
                names.append(k)
    series = [rec.get("series") or None for rec in records]
    block = _block_columns(series, names)
    for name in names:
        data[SERIES_PREFIX + name] = (
            block[name]
            if name in block
            else _series_array([None if s is None else s.get(name) for s in series])
        )
    meta = {**metadata, b"posture_align.units": json.dumps(column_units(data)).encode()}
    return pa.table(data).replace_schema_metadata(meta)


def _write_parquet(table: pa.Table, path: Path, durable: bool = True) -> None:
    """One row group; floats byte-stream-split, LZ4: fast to write, about 0.6 of the raw size.

    Statistics (a column chunk's min, max and nulls) are written for the scalar
    columns, which a reader may filter on, not for the samples of the list
    columns: computing them over every sample cost about an eighth of the write.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    floats: list[str] = []
    others: list[str] = []
    scalars: list[str] = []
    for field in table.schema:
        nested = pa.types.is_list(field.type)
        leaf = field.type.value_type if nested else field.type
        name = f"{field.name}.list.element" if nested else field.name
        (floats if pa.types.is_floating(leaf) else others).append(name)
        if not nested:
            scalars.append(name)
    fd, tmp = temporary_beside(path)
    os.close(fd)
    try:
        pq.write_table(
            table,
            tmp,
            row_group_size=max(1, table.num_rows),
            compression="lz4",
            use_dictionary=others,
            use_byte_stream_split=floats or False,
            write_statistics=scalars or False,
        )
        if durable:
            fsync_path(tmp)
        os.replace(tmp, path)
        if durable:
            fsync_dir(path.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_batch(
    root: Path,
    batch_id: str,
    records: Sequence[dict[str, Any]],
    kinds: dict[str, list[str]],
    metadata: dict[bytes, bytes],
    durable: bool = True,
) -> list[str]:
    """Write one batch of finished rows: one new file per partition; returns their paths.

    The paths are relative to ``root`` (``results/analysis=…/method=…/batch-<id>.parquet``).
    Each file appears whole (a temporary name, then a rename); with
    ``durable=False`` it is not flushed to the disk here: whoever commits
    the batch calls :func:`make_durable` first (a worker then does not wait
    for the disk).
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for rec in records:
        key = (str(rec["row"]["analysis"]), str(rec["row"]["method"]))
        groups.setdefault(key, []).append(rec)
    meta = {**metadata, b"posture_align.batch": batch_id.encode()}
    written = []
    for (analysis, method), recs in groups.items():
        path = partition_dir(root, analysis, method) / f"batch-{batch_id}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_parquet(batch_table(recs, kinds, meta), path, durable)
        written.append(path.relative_to(root).as_posix())
    return written


def make_durable(root: Path, files: Iterable[str]) -> None:
    """Flush written files and their folders' entries to the disk (before they are committed)."""
    folders = set()
    for f in files:
        path = Path(root) / f
        fsync_path(path)
        folders.add(path.parent)
    for folder in folders:
        fsync_dir(folder)


def dataset_files(root: Path) -> list[Path]:
    """Every file under ``DIR/results`` (batch, schema and temporary files), sorted."""
    folder = Path(root) / RESULTS
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []


def remove_batch(root: Path, batch_id: str) -> None:
    """Remove whatever files a batch wrote (a task that failed before it was committed)."""
    folder = Path(root) / RESULTS
    if folder.is_dir():
        for path in folder.glob(f"*/*/batch-{batch_id}.parquet"):
            path.unlink(missing_ok=True)


def remove_uncommitted(root: Path, committed: set[str]) -> list[str]:
    """Remove the files of batches the ledger does not hold (torn writes); returns their paths."""
    removed = []
    for path in dataset_files(root):
        rel = path.relative_to(root).as_posix()
        if path.name == SCHEMA_FILE or rel in committed:
            continue
        path.unlink(missing_ok=True)
        removed.append(rel)
    if removed:
        log.info("removed %d result files no run committed (torn writes)", len(removed))
    return removed


def _partitioning() -> Any:
    import pyarrow as pa
    import pyarrow.dataset as ds

    return ds.partitioning(pa.schema([(p, pa.string()) for p in PARTITIONS]), flavor="hive")


def unified_schema(root: Path, files: Sequence[str]) -> pa.Schema:
    """The schema of the whole dataset: every file's columns, types widened, then the partitions.

    Raises
    ------
    PostureAlignError
        When two files give one column types that do not widen to one
        (text in one, numbers in another).
    """
    from concurrent.futures import ThreadPoolExecutor

    import pyarrow as pa
    import pyarrow.parquet as pq

    with ThreadPoolExecutor(8) as pool:  # footers read in parallel: the reads release the GIL
        schemas = list(pool.map(lambda f: pq.read_schema(Path(root) / f), files))
    schemas = schemas or [pa.schema([])]
    try:
        merged = pa.unify_schemas(schemas, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise PostureAlignError(
            f"{Path(root) / RESULTS}: files disagree on a column: {exc}"
        ) from None
    meta = schemas[-1].metadata if schemas else None
    units: dict[str, str] = {}
    for s in schemas:
        units.update(json.loads((s.metadata or {}).get(b"posture_align.units", b"{}")))
    fields = [f for f in merged if f.name not in PARTITIONS]
    fields += [pa.field(p, pa.string()) for p in PARTITIONS]
    meta = {k: v for k, v in (meta or {}).items() if k != b"posture_align.batch"}
    meta[b"posture_align.units"] = json.dumps(units).encode()
    return pa.schema(fields, metadata=meta)


def write_schema_files(root: Path, files: Sequence[str]) -> None:
    """Write ``0-schema.parquet`` (no rows, the whole dataset's schema) into each partition."""
    import pyarrow as pa

    if not files:
        return
    schema = unified_schema(root, files)
    data = pa.schema([f for f in schema if f.name not in PARTITIONS], metadata=schema.metadata)
    folders = {(Path(root) / f).parent for f in files}
    for folder in sorted(folders):
        _write_parquet(data.empty_table(), folder / SCHEMA_FILE)


def read_results(
    root: Path | str, columns: list[str] | None = None, files: Sequence[str] | None = None
) -> pa.Table:
    """The study's results as one table: the committed batch files, schemas unified.

    Parameters
    ----------
    root : path-like
        The study's results folder (``DIR``).
    columns : list of str, optional
        The columns to read (default every one; ``series_*`` are the large ones).
    files : sequence of str, optional
        Batch files relative to ``root``; default those the ledger holds.
    """
    import pyarrow.dataset as ds

    root = Path(root)
    if files is None:
        from studies.ledger import Ledger

        files = sorted(Ledger(root).load().files)
    if not files:  # nothing committed yet: no rows, the columns asked for
        import pyarrow as pa

        return pa.table({c: pa.nulls(0) for c in columns or []})
    schema = unified_schema(root, files)
    dataset = ds.dataset(
        [str(root / f) for f in files],
        schema=schema,
        format="parquet",
        partitioning=_partitioning(),
        partition_base_dir=str(root / RESULTS),
    )
    return dataset.to_table(columns=columns)
