"""Measured drive-force logs: a CSV of time and one drive per actuator.

A log is a CSV file with a header row: a time column (s) and one column per
actuator holding either the driving force (N) or the motor current (A), which
is converted to a force with the actuator's force constant (N/A). A
``forces.csv`` written by ``posture-align inverse-dynamics`` (drive columns
``drive_1z`` ...) reads back as a log, which is how the tests close the loop.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from os import PathLike

import numpy as np
from numpy.typing import NDArray

from dynamics.trajectory_csv import check_file_times, parse_cells
from posture_align.errors import ConfigError

__all__ = ["MIN_ROWS", "UNITS", "MeasuredLog", "read_log"]

#: Fewest data rows a log may have: the denoising and the lag search need a few.
MIN_ROWS = 8
#: What the drive columns of a file may hold: forces (N) or motor currents (A).
UNITS = ("N", "A")
#: Prefix of the drive columns in the project's own ``forces.csv``.
_DRIVE_PREFIX = "drive_"


@dataclass(frozen=True, eq=False)
class MeasuredLog:
    """A measured drive-force log, converted to forces.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Sample times as in the file, strictly increasing, s.
    drive : numpy.ndarray, shape (n, k)
        Driving force of each actuator, N (converted from current when the
        file held currents).
    actuators : tuple of str
        The k actuator names (``"1z"``, ``"2x"``, ...), in the column order of
        ``drive``.
    path : str
        The file the log was read from.
    unit : str
        What the file's drive columns held: ``"N"`` or ``"A"``.
    """

    t: NDArray[np.float64]
    drive: NDArray[np.float64]
    actuators: tuple[str, ...]
    path: str
    unit: str

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])


def read_log(
    path: str | PathLike[str],
    actuators: Sequence[str],
    *,
    time_column: str = "t",
    columns: Mapping[str, str] | None = None,
    unit: str = "N",
    force_constant: Mapping[str, float] | None = None,
    field: str = "verify.measured",
) -> MeasuredLog:
    """Read a measured drive log from a CSV file.

    The file has a header row; column names are matched case-insensitively
    with surrounding whitespace stripped, and columns that are not asked for
    are ignored (a text ``status`` column, say). Blank lines and lines whose
    first non-blank character is ``#`` are skipped anywhere in the file.
    Quoted cells may not span lines.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    actuators : sequence of str
        The k actuator names to read (``"1z"``, ``"2x"``, ...), distinct.
    time_column : str, optional
        Name of the time column (s).
    columns : mapping of str to str, optional
        Actuator name -> column name in the file. An actuator not in it is
        looked up as a column named like the actuator (``1z``), else as
        ``drive_1z`` (the spelling of ``forces.csv``).
    unit : {"N", "A"}, optional
        What the drive columns hold: forces in N, or motor currents in A.
    force_constant : mapping of str to float, optional
        Actuator name -> force constant, N/A; needed (finite, > 0) for every
        actuator when ``unit = "A"``, ignored when ``unit = "N"``. Extra keys
        are allowed (a machine file may list every actuator).
    field : str, optional
        Configuration field named in error messages.

    Returns
    -------
    MeasuredLog
        Times (n,) in s and drives (n, k) in N, read-only.

    Raises
    ------
    ConfigError
        If an argument is invalid, the file cannot be read, a column is
        missing or ambiguous (every missing one and the file's columns are
        named), a value is not a finite number (row and column named), the
        times are not strictly increasing (the row and both times named), or
        there are fewer than :data:`MIN_ROWS` data rows.
    """
    names = _check_actuators(actuators, field)
    wanted = _column_names(names, columns, field)
    _check_unit(unit, field)
    constants = _force_constants(names, force_constant, field) if unit == "A" else None
    where = f"{field}: {str(path)!r}"
    lines, table = _read_table(path, time_column, names, wanted, where, field)
    t, drive = table[:, 0].copy(), table[:, 1:].copy()
    check_file_times(t, lines, where, time_column, minimum=MIN_ROWS)
    if constants is not None:
        drive = drive * constants
    t.setflags(write=False)
    drive.setflags(write=False)
    return MeasuredLog(t=t, drive=drive, actuators=names, path=str(path), unit=unit)


def _check_actuators(actuators: Sequence[str], field: str) -> tuple[str, ...]:
    """The actuator names as a tuple: non-empty strings, at least one, distinct."""
    if isinstance(actuators, str):
        raise ConfigError(
            f"{field}.actuators = {actuators!r}; expected a list of actuator names "
            "such as ['1z', '2x']"
        )
    names = tuple(actuators)
    bad = [name for name in names if not isinstance(name, str) or not name.strip()]
    if not names or bad:
        raise ConfigError(
            f"{field}.actuators = {list(names)!r}; expected one or more non-empty "
            "actuator names such as '1z'"
        )
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ConfigError(
            f"{field}.actuators = {list(names)!r} names {', '.join(twice)} more than once; "
            "expected distinct actuators"
        )
    return names


def _column_names(
    actuators: tuple[str, ...], columns: Mapping[str, str] | None, field: str
) -> dict[str, tuple[str, ...]]:
    """Candidate column names per actuator (as spelled, stripped), in order of preference."""
    columns = dict(columns or {})
    for key, value in columns.items():
        if key not in actuators:
            raise ConfigError(
                f"{field}.columns.{key}: {key!r} is not one of the actuators read; "
                f"expected one of {', '.join(actuators)}"
            )
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(
                f"{field}.columns.{key} = {value!r}; expected the name of a column of the file"
            )
    return {
        name: (columns[name].strip(),) if name in columns else (name, _DRIVE_PREFIX + name)
        for name in actuators
    }


def _check_unit(unit: str, field: str) -> None:
    """Raise unless ``unit`` is one of :data:`UNITS`."""
    if unit not in UNITS:
        raise ConfigError(
            f"{field}.unit = {unit!r}; expected 'N' (driving forces) or 'A' (motor currents, "
            "converted with force_constant)"
        )


def _force_constants(
    actuators: tuple[str, ...], force_constant: Mapping[str, float] | None, field: str
) -> NDArray[np.float64]:
    """The force constants (k,), N/A, of the actuators, each finite and > 0."""
    given = dict(force_constant or {})
    values = []
    for name in actuators:
        where = f"{field}.force_constant.{name}"
        if name not in given:
            raise ConfigError(
                f"{where} is missing; expected a finite force constant > 0 (N/A) for every "
                f"actuator when unit = 'A' (given for: {', '.join(map(str, given)) or 'none'})"
            )
        value = given[name]
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and value > 0.0):
            raise ConfigError(f"{where} = {value!r}; expected a finite force constant > 0 (N/A)")
        values.append(float(value))
    return np.array(values, dtype=np.float64)


def _is_number(cell: str) -> bool:
    """Whether a CSV cell reads as a float."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _normalise(name: str) -> str:
    """A column name as it is matched: stripped and lower-case."""
    return name.strip().lower()


def data_lines(
    path: str | PathLike[str], where: str, kind: str = "log"
) -> list[tuple[int, list[str]]]:
    """The non-blank, non-comment lines of a CSV file as (line number, cells).

    Parameters
    ----------
    path : path-like
        The file.
    where : str
        The field and file, for messages.
    kind : str
        What the file is (``"log"``, ``"point"``), for messages.

    Raises
    ------
    ConfigError
        For a missing, unreadable or non-text file, naming it.
    """
    rows: list[tuple[int, list[str]]] = []
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            for number, line in enumerate(handle, start=1):
                text = line.strip()
                if not text or text.startswith("#"):
                    continue
                rows.append((number, next(csv.reader([line]))))
    except FileNotFoundError as error:
        raise ConfigError(f"{where} does not exist; expected a CSV {kind} file") from error
    except OSError as error:
        raise ConfigError(
            f"{where} cannot be read ({error.strerror or error}); expected a CSV {kind} file"
        ) from error
    except (UnicodeDecodeError, csv.Error) as error:
        raise ConfigError(f"{where} is not a readable CSV text file ({error})") from error
    check_widths(rows, where)
    return rows


def check_widths(rows: list[tuple[int, list[str]]], where: str) -> None:
    """Refuse a data row with more cells than the header (the first row) has.

    A cell more is a value with no column: a decimal comma (``1234,5``), a
    stray delimiter or a column the header lost. Which cell belongs where is
    then a guess, so it is refused, naming the line. A row with fewer cells
    is its reader's to refuse, naming the empty column.

    Raises
    ------
    ConfigError
        Naming the first such line, its cell count and the header's.
    """
    if not rows:
        return
    (_, header), width = rows[0], len(rows[0][1])
    for number, cells in rows[1:]:
        if len(cells) > width and any(cell.strip() for cell in cells[width:]):
            raise ConfigError(
                f"{where}: line {number} has {len(cells)} cells and the header {width} "
                f"({', '.join(cell.strip() for cell in header)}); expected one cell per "
                "column (a decimal comma, or a delimiter too many?)"
            )


def _read_table(
    path: str | PathLike[str],
    time_column: str,
    actuators: tuple[str, ...],
    wanted: dict[str, tuple[str, ...]],
    where: str,
    field: str,
) -> tuple[list[int], NDArray[np.float64]]:
    """File line numbers (n,) and the table (n, 1 + k) of time and drive columns."""
    rows = data_lines(path, where)
    if not rows:
        raise ConfigError(
            f"{where} has no header; expected a header row with {time_column!r} and "
            "a column per actuator"
        )
    (_, header), data = rows[0], rows[1:]
    index = _locate(header, time_column, actuators, wanted, where, field)
    labels = [header[i].strip() for i in index]
    table = np.empty((len(data), len(index)), dtype=np.float64)
    for r, (number, cells) in enumerate(data):
        try:
            table[r] = parse_cells(cells, index, labels, f"{where}: line {number}")
        except ConfigError as exc:
            if r > 0 or all(_is_number(cell) for cell in cells if cell.strip()):
                raise
            # the first row under the header holds text: a units row (s, N, ...)?
            raise ConfigError(
                f"{exc} (a units row under the header? make it a comment: start it with #)"
            ) from None
    return [number for number, _ in data], table


def _locate(
    header: list[str],
    time_column: str,
    actuators: tuple[str, ...],
    wanted: dict[str, tuple[str, ...]],
    where: str,
    field: str,
) -> list[int]:
    """Column indices of the time and of each actuator's drive, in that order."""
    names = [_normalise(cell) for cell in header]
    requests: list[tuple[str, tuple[str, ...]]] = [
        (f"{field}.time_column", (time_column.strip(),)),
        *((name, wanted[name]) for name in actuators),
    ]
    index: list[int] = []
    reader: dict[int, str] = {}
    missing: list[str] = []
    for label, candidates in requests:
        present = [c for c in candidates if _normalise(c) in names]
        if len(present) > 1:  # "1z" and "drive_1z": which one is the drive is a guess
            raise ConfigError(
                f"{where}: columns {' and '.join(repr(c) for c in present)} could each be "
                f"{label}'s drive; expected one of them (set {field}.columns.{label} to the "
                "one to read)"
            )
        found = next((_normalise(c) for c in candidates if _normalise(c) in names), None)
        if found is None:
            tried = " or ".join(repr(c) for c in candidates)
            missing.append(f"{label} ({tried})")
            continue
        if names.count(found) > 1:
            positions = [i + 1 for i, name in enumerate(names) if name == found]
            raise ConfigError(
                f"{where}: column {found!r} appears {len(positions)} times (columns "
                f"{', '.join(map(str, positions))}); expected it once"
            )
        column = names.index(found)
        if column in reader:
            raise ConfigError(
                f"{where}: {reader[column]} and {label} would both read column "
                f"{header[column].strip()!r}; expected one column each (set {field}.columns)"
            )
        reader[column] = label
        index.append(column)
    if missing:
        time_missing = missing[0].startswith(f"{field}.time_column ")
        drives_missing = len(missing) > int(time_missing)
        hints = ([f"set {field}.time_column to the time column's name"] if time_missing else [])
        hints += [f"set {field}.columns to map actuators to columns"] if drives_missing else []
        delimiter = next((d for d in (";", "\t", "|") if any(d in c for c in header)), None)
        if delimiter is not None:  # cells holding several names: not a comma-separated file
            hints = [f"write the file with commas (its header is separated by {delimiter!r})"]
        raise ConfigError(
            f"{where} lacks column(s) for {'; '.join(missing)}; the file has columns "
            f"{', '.join(cell.strip() for cell in header)}; expected them, or "
            + " and ".join(hints)
        )
    return index
