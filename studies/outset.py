"""A command's output files as one set: all of this run's, or all of the last run's.

A command (``inverse-dynamics``, ``plan``, ``compare``, ``verify``, ``align``)
writes into a staging folder beside ``--out`` and, when everything is written,
swaps it into place; a kill, a Ctrl-C or an error at any moment leaves either
the previous complete set or the new complete set in ``--out``, never a mix.
Files of an earlier run that this run does not write (``drives.png`` after
``--no-plots``) go with the old set and are named.

Layout beside ``DIR``::

    DIR/                      the current set, with DIR/.posture-align.json (what wrote it)
    .DIR.partial-<pid>/       this run's set while it is being written
    .DIR.old-<pid>/           the previous set during the swap (a moment)

Leftovers of a killed run (``.DIR.partial-*``, ``.DIR.old-*``) are cleaned up
by the next run; an old set caught in the swap is put back first.

A folder that this tool did not write (no ``.posture-align.json`` and files it
does not know) is never replaced: the new files are moved into it one by one,
and the command says so.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType

from posture_align.version import version
from studies import standard_json
from studies.invocation import command_line
from studies.store import check_out_dir

__all__ = ["MARKER", "OUTPUT_NAMES", "OutputSet"]

log = logging.getLogger(__name__)

#: The file that marks a folder as a set this tool wrote (written last into the set).
MARKER = ".posture-align.json"
#: Files the commands write; a folder holding only these is one of ours.
OUTPUT_NAMES = frozenset(
    {
        "forces.csv",
        "summary.json",
        "drives.png",
        "internal_force.png",
        "trajectory.csv",
        "setpoints.csv",
        "phase.png",
        "joints.png",
        "jerk.png",
        "comparison.csv",
        "comparison.json",
        "polygon.png",
        "margins.png",
        "verify.json",
        "simulation.csv",
        "sim_drives.png",
        "tracking.png",
        "sim_internal_force.png",
        "measured.csv",
        "measured.png",
        "align.json",
        "points.png",
        MARKER,
    }
)


class OutputSet:
    """Stage a command's outputs and put them in place as one set.

    Use as a context manager around the computation and the writing::

        with OutputSet(out, "inverse-dynamics") as stage:
            write_forces_csv(stage / "forces.csv", result)
            ...
        # here ``out`` holds the new set; ``removed`` names old files not rewritten

    Parameters
    ----------
    out : path-like
        The ``--out`` folder.
    command : str
        The command's name, recorded in the marker file.

    Raises
    ------
    ConfigError
        On entry, before any computation: ``out`` is a file, lies under a
        file, or cannot be written.
    """

    def __init__(self, out: str | os.PathLike[str], command: str) -> None:
        self.out = Path(out)
        self.command = command
        self.stage = self.out.parent / f".{self.out.name}.partial-{os.getpid()}"
        #: Files of the previous set that this run did not write (after a swap).
        self.removed: list[str] = []
        #: True when ``out`` was not ours and the files were moved into it one by one.
        self.merged = False

    # ------------------------------------------------------------------ leftovers

    def _leftovers(self, kind: str) -> list[Path]:
        parent = self.out.parent
        if not parent.is_dir():
            return []
        return sorted(parent.glob(f".{self.out.name}.{kind}-*"))

    def recover(self) -> None:
        """Put back an old set caught mid-swap by a kill, and clear stale staging folders."""
        old = self._leftovers("old")
        if old and not self.out.exists():
            os.replace(old[-1], self.out)
            log.warning(
                "restored the previous output set of %s after an interrupted run", self.out
            )
            old = old[:-1]
        for path in old + self._leftovers("partial"):
            shutil.rmtree(path, ignore_errors=True)

    # ------------------------------------------------------------------ protocol

    def __enter__(self) -> Path:
        check_out_dir(self.out)
        self.recover()
        self.stage.mkdir(parents=True)
        return self.stage

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if kind is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            if isinstance(exc, OSError) and str(exc.filename or "").startswith(str(self.stage)):
                # Name the output the user asked for, not the staging folder.
                final = str(self.out) + str(exc.filename)[len(str(self.stage)) :]
                raise OSError(exc.errno, exc.strerror, final) from exc
            return
        try:
            self._commit()
        finally:
            shutil.rmtree(self.stage, ignore_errors=True)

    # ------------------------------------------------------------------ commit

    def _ours(self) -> bool:
        if not self.out.exists():
            return True
        names = {p.name for p in self.out.iterdir()}
        per_method = {n for n in names if n.startswith("forces_") and n.endswith(".csv")}
        ours = set(OUTPUT_NAMES) | per_method
        try:  # the files the last set recorded are ours too
            marker = json.loads((self.out / MARKER).read_text(encoding="utf-8"))
            ours |= set(marker.get("files", []))
        except (OSError, ValueError, AttributeError):
            pass
        # A file nobody here wrote (notes, a colleague's file) makes the folder not ours.
        return names <= ours

    def _write_marker(self, files: Iterable[str]) -> None:
        marker = {
            "command": self.command,
            # the command line it ran (None from Python), and when: what makes this set again
            "argv": command_line(),
            "written_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "version": version(),
            "files": sorted(files),
        }
        path = self.stage / MARKER
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(standard_json.dumps(marker, indent=2) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def _commit(self) -> None:
        written = sorted(p.name for p in self.stage.iterdir())
        self._write_marker(written)
        if not self._ours():
            # Someone else's folder: never replace it; move our files in one by one.
            self.merged = True
            for name in [*written, MARKER]:
                target = self.out / name
                if target.is_dir():
                    shutil.rmtree(target)
                os.replace(self.stage / name, target)
            return
        if not self.out.exists():
            os.replace(self.stage, self.out)
            return
        before = {p.name for p in self.out.iterdir()} - {MARKER}
        self.removed = sorted(before - set(written))
        old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
        os.replace(self.out, old)
        os.replace(self.stage, self.out)
        shutil.rmtree(old, ignore_errors=True)
