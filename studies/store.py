"""Where a study's results live, written so that an interruption loses nothing.

Layout of ``DIR``::

    study.json     name, digest of what determines the results, case count, inputs, version,
                   the sweep's sampling settings (mode, seed, samples; not in the digest),
                   ``extended``: what it held before more samples (:mod:`studies.extend`)
    results/       one Parquet dataset: a row per case × analysis × method with its metrics,
                   its resolved configuration and its time series, partitioned by analysis
                   and method, one file per batch of cases (:mod:`studies.dataset`)
    ledger.jsonl   the committed batches: which cases are finished, their summary rows and
                   their files; the rows of cases that failed for a transient reason (an
                   OSError, MemoryError, a dead worker): not done, run again
                   (:mod:`studies.ledger`)
    summary.csv    every row, in case order (rebuilt at the end of each run)
    report.html    the report

Every file is written to a temporary name, flushed to disk (fsync) and renamed
into place, and a batch counts only once its ledger line is on the disk; so a
study killed at any moment loses no finished batch and counts none twice: on
resume the files of an uncommitted batch are removed and its cases run again.

A :class:`StudyStore` also collects the outputs of the cases a worker runs
(:meth:`StudyStore.write_rows`, :meth:`StudyStore.write_series`) until their
batch is written.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import os
import re
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import CancelledError
from pathlib import Path
from typing import Any

import numpy as np

from posture_align.errors import ConfigError, PostureAlignError
from studies import standard_json
from studies.config import SAFE_NAME
from studies.ledger import Ledger, LedgerState
from studies.output import atomic_write_text

log = logging.getLogger(__name__)

#: Exceptions whose failure of a case says nothing about the case: it is run again on resume.
#: (``CancelledError``: a task cancelled under it, a Dask scheduler lost with its futures.)
TRANSIENT_ERRORS: tuple[type[BaseException], ...] = (OSError, MemoryError, CancelledError)
#: Characters of an ``error`` cell in ``summary.csv`` (one line).
MAX_ERROR_CELL = 500

#: Columns every summary row has, in this order, before the swept paths and metrics.
LEAD_COLUMNS = ("case", "analysis", "method")
TAIL_COLUMNS = ("seconds", "status", "error")


class StudyStore:
    """The results directory of one study."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._state: LedgerState | None = None
        #: Outputs of the cases being run, until their batch is written.
        self.rows: dict[str, list[dict[str, Any]]] = {}
        self.configs: dict[str, dict[str, str]] = {}  # case → row name ("": the case's) → JSON
        self.series: dict[str, dict[str, CaseSeries]] = {}

    def open(
        self,
        name: str,
        digest: str,
        n_cases: int,
        inputs: dict[str, str] | None = None,
        version: str = "",
        series: str | list[str] = "all",
        sampling: dict[str, Any] | None = None,
        source: dict[str, Any] | None = None,
    ) -> None:
        """Create the directory, or check it holds this same study (for resuming).

        ``series`` (``[study] series``) is recorded when it is not ``"all"``;
        ``sampling`` (the sweep's ``mode``, and ``seed`` and ``samples`` of a
        sampling mode) and ``source`` (the study file as read) when given, so
        that a refusal names the setting changed.

        Raises
        ------
        ConfigError
            If the directory holds another study, or this one computed from
            other input files (named), by another posture-align version, or
            storing other time series (``study.series``), or its
            ``study.json`` is unreadable.
        """
        manifest = self.root / "study.json"
        if manifest.exists():
            old = self._manifest(manifest)
            if old.get("digest") != digest:
                raise ConfigError(
                    self.mismatch(old, name, inputs or {}, version, series, sampling, source)
                )
            return
        from datetime import UTC, datetime

        from studies.invocation import command_line

        record: dict[str, Any] = {
            "name": name,
            "digest": digest,
            "cases": n_cases,
            "version": version,
            "inputs": inputs or {},
            # when and by what command line (None from Python) the study was begun
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "argv": command_line(),
        }
        if series != "all":
            record["series"] = series
        if sampling is not None:
            record["sampling"] = sampling
        if source is not None:
            record["study_file"] = json.loads(standard_json.dumps(source, default=str))
        try:
            atomic_write_text(manifest, standard_json.dumps(record, indent=2) + "\n")
        except OSError as exc:
            raise ConfigError(
                f"--out {self.root}: cannot make the folder or its study.json: "
                f"{exc.strerror or exc}"
            ) from None

    def _manifest(self, manifest: Path) -> dict[str, Any]:
        try:
            old = standard_json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(
                f"{manifest}: unreadable or truncated ({type(exc).__name__}: {exc}); the "
                "results in this folder cannot be matched to a study: choose another --out, "
                "or remove the folder to start over"
            ) from None
        if not isinstance(old, dict):
            raise ConfigError(
                f"{manifest}: not a study manifest; choose another --out or remove the folder"
            )
        return old

    def mismatch(
        self,
        old: dict[str, Any],
        name: str,
        inputs: dict[str, str],
        version: str,
        series: str | list[str] = "all",
        sampling: dict[str, Any] | None = None,
        source: dict[str, Any] | None = None,
    ) -> str:
        """The refusal of this folder when its ``study.json`` (``old``) is not this study's.

        :func:`studies.store_refusal.refusal`: names what differs.
        """
        from studies.store_refusal import refusal

        return refusal(self.root, old, name, inputs, version, series, sampling, source)

    def state(self) -> LedgerState:
        """What the ledger holds (read once, then kept; :meth:`refresh` reads it again)."""
        if self._state is None:
            self._state = Ledger(self.root).load()
        return self._state

    def refresh(self) -> None:
        """Forget the ledger read so far: the next question reads it again."""
        self._state = None

    def done(self, case_id: str) -> bool:
        """Whether the case finished: a committed batch holds its rows.

        A case whose batch was written but not committed (a crash between the
        two) is not done: it is computed again, its files removed.
        """
        return case_id in self.state().done

    def read_rows(self, case_id: str) -> list[dict[str, Any]]:
        """The summary rows of a case: finished, else failed transiently in the last run.

        A case with neither (never run, or killed before its batch was
        committed) gives one ``failed`` row that says so, never no row at all.
        """
        rows = self.state().rows.get(case_id)
        if rows:
            return rows
        return [
            {
                "case": case_id,
                "analysis": "-",
                "method": "-",
                "seconds": None,
                "status": "failed",
                "error": "no result recorded (the case did not finish); rerun to compute it",
            }
        ]

    # --- the outputs of the cases being run (by a worker), kept until their batch is written

    def write_rows(self, case_id: str, rows: list[dict[str, Any]]) -> None:
        """Record the case's summary rows (the last output of a case)."""
        _plain(case_id, "case id")
        self.rows[case_id] = rows

    def write_config(self, case_id: str, config: dict[str, Any], row: str | None = None) -> None:
        """Record a resolved configuration of the case (stored with its rows, as JSON).

        With ``row``, a ``<analysis>-<method>`` name (:func:`series_name`), it
        is that row's: it selects the row's method. Without, it is the case's,
        for the rows that have none of their own.
        """
        _plain(case_id, "case id")
        text = standard_json.dumps(config, default=str, sort_keys=True)
        self.configs.setdefault(case_id, {})["" if row is None else row] = text

    def write_series(
        self, case_id: str, name: str, columns: Mapping[str, Any], case: Any = None
    ) -> None:
        """Record a time series of the case (``<analysis>-<method>``), column → samples.

        It is written with the case's row into the batch file
        (:func:`studies.dataset.write_batch`) as ``series_<column>`` lists;
        ``case`` is accepted for the callers' sake, the configuration comes
        from :meth:`write_config`. The float columns are kept as one matrix
        (:class:`CaseSeries`): the columns of one array, as
        :func:`studies.output.forces_columns` gives them, without a copy; a
        :class:`CaseSeries` is kept as it is (:meth:`CaseSeries.from_matrix`).
        """
        _plain(case_id, "case id")
        _plain(name, "series name")
        series = columns if isinstance(columns, CaseSeries) else CaseSeries(columns)
        self.series.setdefault(case_id, {})[name] = series

    def take(self, case_id: str) -> list[dict[str, Any]]:
        """The records of a finished case for :func:`studies.dataset.write_batch`; forgets them.

        One record per row: the row, its configuration (JSON: the one written
        for the row's ``<analysis>-<method>`` name, else the case's) and the
        time series written under that name.
        """
        rows = self.rows.pop(case_id, [])
        configs = self.configs.pop(case_id, {})
        series = self.series.pop(case_id, {})
        names = [series_name(str(r["analysis"]), str(r["method"])) for r in rows]
        return [
            {"row": r, "config": configs.get(n, configs.get("")), "series": series.get(n)}
            for r, n in zip(rows, names, strict=True)
        ]

    def write_summary(self, rows: list[dict[str, Any]], paths: list[str]) -> Path:
        """Write ``summary.csv``: one row per case × analysis × method."""
        cols = summary_columns(rows, paths)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=cols, extrasaction="raise", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {c: _cell(row.get(c), MAX_ERROR_CELL if c == "error" else None) for c in cols}
            )
        path = self.root / "summary.csv"
        atomic_write_text(path, buf.getvalue())
        return path


class CaseSeries(Mapping[str, Any]):
    """The time series of one row (a case × analysis × method): column → samples.

    The float64 columns of the first float column's length are held as one
    matrix :attr:`matrix`, shape (n_samples, n_columns), one column each in
    :attr:`numeric` order (SI units, as the columns were given): a batch copies
    a row's series into its Arrow columns in one pass
    (:func:`studies.dataset.batch_table`) rather than column by column. When
    the given columns are the columns of one array in order (``cols[:, k]``
    of :func:`studies.output.forces_columns`), that array is the matrix, not
    copied; else they are stacked once. Every other column (text, a list, an
    other length or type) is kept as given, in :attr:`other`.

    Read as a mapping, the columns come in the order given; a float column is
    a view of its column of :attr:`matrix`.

    Parameters
    ----------
    columns : mapping
        Column name → samples: a 1-D array, or a list (kept as given).
    """

    def __init__(self, columns: Mapping[str, Any]) -> None:
        given = {k: np.asarray(v) if not isinstance(v, list) else v for k, v in columns.items()}
        arrays = {
            k: v
            for k, v in given.items()
            if isinstance(v, np.ndarray) and v.ndim == 1 and v.dtype == np.float64
        }
        n = len(next(iter(arrays.values()))) if arrays else 0
        floats = {k: v for k, v in arrays.items() if len(v) == n}
        self.order: tuple[str, ...] = tuple(given)
        self.numeric: tuple[str, ...] = tuple(floats)
        self.matrix: np.ndarray = _as_matrix(list(floats.values()))
        self._index = {k: j for j, k in enumerate(floats)}
        self.other: dict[str, Any] = {k: v for k, v in given.items() if k not in self._index}

    @classmethod
    def from_matrix(
        cls, names: Sequence[str], matrix: np.ndarray, other: Mapping[str, Any] | None = None
    ) -> CaseSeries:
        """The series of a matrix's columns, then ``other`` columns, without a look at each.

        Equal to ``CaseSeries({**{n: matrix[:, k] for k, n in enumerate(names)}, **other})``
        for a float64 ``matrix`` of shape (n_samples, len(names)) and ``other``
        columns that are not float64 arrays of n_samples (text, lists), and
        the matrix not copied.

        Raises
        ------
        ValueError
            For a matrix that is not 2-D float64 with one column per name, or
            a name given twice.
        """
        other = dict(other or {})
        if (
            matrix.dtype != np.float64
            or matrix.ndim != 2
            or matrix.shape[1] != len(names)
            or len({*names, *other}) != len(names) + len(other)
        ):
            raise ValueError(
                f"series: a float64 matrix of {len(names)} distinct columns expected, got "
                f"{matrix.dtype} {matrix.shape} for {len(names)} names and {len(other)} others"
            )
        series = cls({})
        series.order = (*names, *other)
        series.numeric = tuple(names)
        series.matrix = matrix
        series._index = {k: j for j, k in enumerate(names)}
        series.other = other
        return series

    def __getitem__(self, name: str) -> Any:
        if name in self._index:
            return self.matrix[:, self._index[name]]
        return self.other[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.order)

    def __len__(self) -> int:
        return len(self.order)

    @property
    def nbytes(self) -> int:
        """Bytes of the float matrix and of the other array columns (lists not counted)."""
        return int(self.matrix.nbytes) + sum(
            int(getattr(v, "nbytes", 0)) for v in self.other.values()
        )


def _as_matrix(columns: list[np.ndarray]) -> np.ndarray:
    """1-D float64 columns of one length as one (n, k) matrix, theirs if they are its columns.

    ``columns[j]`` is column ``j`` of a 2-D array ``a`` of shape (n, k) when it
    is a view of ``a`` starting at ``a[0, j]`` with ``a``'s row stride; then
    ``a`` is returned as it is (no copy), else the columns stacked.
    """
    if not columns:
        return np.zeros((0, 0))
    base = columns[0].base
    if (
        isinstance(base, np.ndarray)
        and base.ndim == 2
        and base.dtype == np.float64
        and base.shape == (len(columns[0]), len(columns))
        and all(
            c.base is base
            and c.strides == (base.strides[0],)
            and c.ctypes.data == base.ctypes.data + j * base.strides[1]
            for j, c in enumerate(columns)
        )
    ):
        return base
    return np.column_stack(columns)


def series_name(analysis: str, method: str) -> str:
    """The name a case's time series is written under: ``<analysis>-<method>``."""
    return f"{analysis}-{method.replace(':', '-')}"


def retry_count(root: Path, case_ids: list[str]) -> int:
    """How many of the cases failed transiently in the last run (run again on resume)."""
    state = StudyStore(root).state()
    return sum(1 for c in case_ids if c not in state.done and c in state.rows)


def is_transient_rows(rows: list[dict[str, Any]]) -> bool:
    """Whether a case's rows record a transient failure (the case is not done)."""
    return any(_transient_row(r) for r in rows)


def mark_transient(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with ``[transient: computed again on resume]`` in their transient errors."""
    return [{**r, "error": _mark_transient(r["error"])} if _transient_row(r) else r for r in rows]


def check_out_dir(path: str | os.PathLike[str]) -> None:
    """Check that ``path`` is, or can be created as, a writable folder; create nothing.

    Besides the checks of the path's kind and permissions, the missing folders
    are made and a file written in the deepest, then all of it removed: what
    only the system can tell (a read-only or virtual file system, a name too
    long) is found here, before anything is computed.

    Raises
    ------
    ConfigError
        When ``path`` is empty (``--out ''``: not the current folder), is a
        file, a symbolic link to nothing, lies under a file, the folder (or the
        nearest existing one above it) is not writable, or making the folder or
        a file in it fails; one line that names ``--out``, the path and the
        reason.
    """
    if not str(path).strip():
        raise ConfigError(f"--out: expected a folder, got {str(path)!r}")
    try:
        _check_out_dir(Path(path))
    except OSError as exc:
        reason = exc.strerror or str(exc)
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
        raise ConfigError(f"--out {path}: cannot make a folder there: {reason}{where}") from None


def _check_out_dir(where: Path) -> None:
    if where.is_symlink() and not where.exists():
        raise ConfigError(
            f"--out {where}: a symbolic link to {os.readlink(where)}, which does not exist"
        )
    if where.exists() and not where.is_dir():
        raise ConfigError(f"--out {where}: is a file, not a folder")
    probe = where
    missing: list[Path] = []
    while not probe.exists():
        if probe.parent == probe:
            break
        missing.append(probe)
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(f"--out {where}: {probe} is a file, so no folder can be made under it")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {where}: {probe} is not writable")
    made: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            made.append(folder)
        fd, tmp = tempfile.mkstemp(dir=where, prefix=".posture-align-probe.")
        os.close(fd)
        os.unlink(tmp)
    finally:
        for folder in reversed(made):
            with contextlib.suppress(OSError):
                folder.rmdir()


def is_transient(exc: BaseException) -> bool:
    """Whether a case that raised ``exc`` may succeed when run again."""
    from concurrent.futures.process import BrokenProcessPool

    return isinstance(exc, TRANSIENT_ERRORS + (BrokenProcessPool,))


def _transient_names() -> frozenset[str]:
    names = set()
    todo: list[type[BaseException]] = list(TRANSIENT_ERRORS)
    while todo:
        cls = todo.pop()
        names.add(cls.__name__)
        todo += cls.__subclasses__()
    return frozenset(names)


_TRANSIENT_MARK = "[transient: computed again on resume]"
_ERROR_HEAD = re.compile(r"([A-Za-z_][A-Za-z0-9_]*): ")


def _transient_row(row: dict[str, Any]) -> bool:
    """Whether the row failed for a transient reason (its error names such an exception)."""
    if row.get("status") != "failed":
        return False
    error = str(row.get("error") or "")
    if _TRANSIENT_MARK in error:
        return True
    head = _ERROR_HEAD.match(error)
    return head is not None and head.group(1) in _transient_names()


def _mark_transient(error: str) -> str:
    return error if _TRANSIENT_MARK in error else f"{error} {_TRANSIENT_MARK}"


def transient_rows(case_id: str, labels: list[str], exc: BaseException) -> list[dict[str, Any]]:
    """The rows of a case whose worker failed with ``exc`` (a dead process, no memory)."""
    from concurrent.futures.process import BrokenProcessPool

    what = (
        "its worker process died (killed, out of memory?)"
        if isinstance(exc, BrokenProcessPool)
        else f"{type(exc).__name__}: {exc}"
    )
    return [
        {
            "case": case_id,
            "analysis": label,
            "method": "-",
            "seconds": None,
            "status": "failed",
            "error": _mark_transient(what),
        }
        for label in labels
    ]


def _plain(name: str, what: str) -> None:
    if not SAFE_NAME.fullmatch(name) or ".." in name:
        raise PostureAlignError(f"{what} {name!r}: not a plain file name")


def summary_columns(rows: list[dict[str, Any]], paths: list[str]) -> list[str]:
    """Summary columns: lead, swept paths, metrics (first-seen order), seconds, status, error."""
    fixed = set(LEAD_COLUMNS) | set(TAIL_COLUMNS) | set(paths)
    metrics: list[str] = []
    for row in rows:
        for k in row:
            if k not in fixed and k not in metrics:
                metrics.append(k)
    return [*LEAD_COLUMNS, *paths, *metrics, *TAIL_COLUMNS]


def _cell(v: Any, limit: int | None = None) -> str:
    """One CSV cell on one line: numbers round-trip, line breaks folded, text cut at ``limit``."""
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    text = " ".join(line.strip() for line in str(v).splitlines() if line.strip())
    if limit is not None and len(text) > limit:
        text = text[:limit] + "…"
    return text
