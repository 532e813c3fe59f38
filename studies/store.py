"""Where a study's results live, written so that an interruption loses nothing.

Layout of ``DIR``::

    study.json                 name, digest of what determines the results, case count
    cases/<case-id>/*.parquet  per-case time series, one file per analysis × method
    cases/<case-id>/result.json the case's summary rows — written last: it marks the case done
    summary.csv                every row, in case order (rebuilt at the end of each run)
    report.html                the report

Every file is written to a temporary name and renamed into place, so a case
killed mid-way leaves no partial result and is simply run again on resume.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from posture_align.errors import ConfigError
from studies.output import atomic_write_text

#: Columns every summary row has, in this order, before the swept paths and metrics.
LEAD_COLUMNS = ("case", "analysis", "method")
TAIL_COLUMNS = ("seconds", "status", "error")


class StudyStore:
    """The results directory of one study."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def case_dir(self, case_id: str) -> Path:
        """Directory of one case's results."""
        return self.root / "cases" / case_id

    def open(self, name: str, digest: str, n_cases: int) -> None:
        """Create the directory, or check it holds this same study (for resuming)."""
        manifest = self.root / "study.json"
        if manifest.exists():
            old = json.loads(manifest.read_text(encoding="utf-8"))
            if old.get("digest") != digest:
                raise ConfigError(
                    f"{self.root}: holds results of a different study ({old.get('name')!r}, "
                    "or this one with other settings); choose another --out or remove it"
                )
            return
        atomic_write_text(
            manifest,
            json.dumps({"name": name, "digest": digest, "cases": n_cases}, indent=2) + "\n",
        )

    def done(self, case_id: str) -> bool:
        """Whether the case finished (its result.json exists)."""
        return (self.case_dir(case_id) / "result.json").is_file()

    def write_rows(self, case_id: str, rows: list[dict[str, Any]]) -> None:
        """Record the case's summary rows: the last write of a case."""
        atomic_write_text(
            self.case_dir(case_id) / "result.json",
            json.dumps(rows, indent=1, default=_jsonable) + "\n",
        )

    def read_rows(self, case_id: str) -> list[dict[str, Any]]:
        """The summary rows of a finished case."""
        data: list[dict[str, Any]] = json.loads(
            (self.case_dir(case_id) / "result.json").read_text(encoding="utf-8")
        )
        return data

    def write_series(self, case_id: str, name: str, columns: dict[str, Any]) -> Path:
        """Write a per-case time series as Parquet (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = self.case_dir(case_id) / f"{name}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        table = pa.table(
            {k: np.asarray(v) if not isinstance(v, list) else v for k, v in columns.items()}
        )
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        os.close(fd)
        try:
            pq.write_table(table, tmp)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def write_summary(self, rows: list[dict[str, Any]], paths: list[str]) -> Path:
        """Write ``summary.csv``: one row per case × analysis × method."""
        cols = summary_columns(rows, paths)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=cols, extrasaction="raise", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _cell(row.get(c)) for c in cols})
        path = self.root / "summary.csv"
        atomic_write_text(path, buf.getvalue())
        return path


def summary_columns(rows: list[dict[str, Any]], paths: list[str]) -> list[str]:
    """Summary columns: lead, swept paths, metrics (first-seen order), seconds, status, error."""
    fixed = set(LEAD_COLUMNS) | set(TAIL_COLUMNS) | set(paths)
    metrics: list[str] = []
    for row in rows:
        for k in row:
            if k not in fixed and k not in metrics:
                metrics.append(k)
    return [*LEAD_COLUMNS, *paths, *metrics, *TAIL_COLUMNS]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
