"""The resume ledger of a study: which cases are finished, and in which result files.

``DIR/ledger.jsonl`` holds one JSON line per committed batch::

    {"batch": "<id>", "files": ["results/analysis=…/method=…/batch-<id>.parquet", …],
     "done": {"case-0001": [rows…], …}, "retry": {"case-0007": [rows…]}}

A batch is committed when its line is on the disk (appended in one write,
then fsync): its files hold the rows of its ``done`` cases. ``retry`` cases
failed for a transient reason (I/O, memory, a dead worker): their rows are
kept for ``summary.csv`` but not in the dataset, and they run again on resume.
A later line wins over an earlier one for the same case.

A crash between writing a batch's files and its line leaves files no line
names: they are removed when the study is next opened
(:func:`studies.dataset.remove_uncommitted`) and their cases run again, so
nothing is lost and nothing is counted twice. A last line cut short by a
crash is dropped (and cut off the file before anything is appended). A
complete line that is not a JSON object (damage from outside: a crash tears
only the last line) is ignored with a warning, and the lines after it are
kept: its batch's files are then uncommitted and its cases run again.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from posture_align.errors import ConfigError
from studies import standard_json
from studies.output import fsync_dir

__all__ = ["LEDGER", "Ledger", "LedgerState"]

log = logging.getLogger(__name__)

#: The ledger's file name in the study folder.
LEDGER = "ledger.jsonl"
#: Lock held by the run that writes the folder.
LOCK = ".lock"


@dataclass
class LedgerState:
    """What the ledger says: per case its latest rows and whether it is done.

    Attributes
    ----------
    rows : dict
        Case id → its summary rows (finished, or failed transiently).
    done : set of str
        Cases finished (their rows are in the dataset).
    files : set of str
        Committed result files, relative to the study folder.
    """

    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    done: set[str] = field(default_factory=set)
    files: set[str] = field(default_factory=set)

    def add(self, entry: dict[str, Any]) -> None:
        """Apply one committed batch."""
        self.files.update(entry.get("files", []))
        for case, rows in entry.get("done", {}).items():
            self.rows[case] = rows
            self.done.add(case)
        for case, rows in entry.get("retry", {}).items():
            if case not in self.done:
                self.rows[case] = rows


class Ledger:
    """The ledger file of the study folder ``root``."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.path = self.root / LEDGER
        self._lock: IO[bytes] | None = None

    def load(self) -> LedgerState:
        """Read every committed batch (a torn last line is ignored)."""
        state = LedgerState()
        for entry in self._entries()[0]:
            state.add(entry)
        return state

    def _entries(self) -> tuple[list[dict[str, Any]], int]:
        """The valid entries and the byte length of the file up to the last valid one."""
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return [], 0
        entries, good, pos = [], 0, 0
        for number, line in enumerate(data.splitlines(keepends=True), 1):
            pos += len(line)
            if not line.endswith(b"\n"):
                break  # a line cut short by a crash
            try:
                entry = standard_json.loads(line)
            except (UnicodeDecodeError, ValueError):
                entry = None
            if not isinstance(entry, dict):
                # not a crash's (only the last line can be torn): damage from outside.
                # The lines after it are commits of their own and are kept.
                log.warning(
                    "%s: line %d is damaged (not a JSON object) and ignored: the cases of "
                    "that batch, if any, are computed again",
                    self.path,
                    number,
                )
                continue
            entries.append(entry)
            good = pos
        return entries, good

    def acquire(self) -> None:
        """Lock the folder for this run; cut off a torn last line.

        Raises
        ------
        ConfigError
            When another run holds the folder.
        """
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        fh = open(self.root / LOCK, "ab")  # noqa: SIM115 - held until release()
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise ConfigError(
                f"{self.root}: another posture-align run is writing to this folder; wait for "
                "it to finish, or choose another --out"
            ) from None
        self._lock = fh
        _, good = self._entries()
        if self.path.exists() and self.path.stat().st_size != good:
            with open(self.path, "r+b") as ledger:
                ledger.truncate(good)
                os.fsync(ledger.fileno())

    def release(self) -> None:
        """Unlock the folder."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def append(self, entry: dict[str, Any]) -> None:
        """Commit one batch: its line written in one call and flushed to the disk."""
        text = standard_json.dumps(entry, default=str, separators=(",", ":"))
        line = (text + "\n").encode()
        created = not self.path.exists()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        if created:
            fsync_dir(self.root)
