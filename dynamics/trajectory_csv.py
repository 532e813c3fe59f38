"""A :class:`~dynamics.trajectory.Trajectory` from a CSV file of sampled coordinates.

Positions by name, in any order; the rates from an interpolating (or
smoothing) spline through them, or from the file's own ``<coordinate>_dot``
and ``<coordinate>_ddot`` columns (a plan's ``trajectory.csv``). The cell and
time checks are shared with the measured logs (:mod:`verification.measured`).
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Sequence
from os import PathLike
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from dynamics.pose import FULL_COORDINATES, Z_ALPHA_BETA, Closure, PoseCoordinates
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError

if TYPE_CHECKING:  # scipy is imported where splines are fitted, not on every start
    from scipy.interpolate import BSpline

__all__ = ["check_file_times", "parse_cells", "read_csv_motion", "trajectory_from_csv"]

log = logging.getLogger(__name__)

_QUINTIC_ROWS = 6
_SMOOTHING_ROWS = 5


def trajectory_from_csv(
    path: str | PathLike[str],
    field: str = "trajectory.file",
    smoothing: float | None = None,
    coordinates: PoseCoordinates = Z_ALPHA_BETA,
    derivatives: Literal["auto", "spline", "columns"] = "auto",
) -> Trajectory:
    """Trajectory from a CSV file of sampled coordinates; its notes logged as warnings.

    :func:`read_csv_motion`, each of its notes (rate columns not used, rates
    that do not fit their positions) logged as a warning of this module's
    logger at every call. Parameters, return and errors as there.
    """
    motion, notes = read_csv_motion(path, field, smoothing, coordinates, derivatives)
    for note in notes:
        log.warning("%s", note)
    return motion


def read_csv_motion(
    path: str | PathLike[str],
    field: str = "trajectory.file",
    smoothing: float | None = None,
    coordinates: PoseCoordinates = Z_ALPHA_BETA,
    derivatives: Literal["auto", "spline", "columns"] = "auto",
    closure: Closure | None = None,
) -> tuple[Trajectory, list[str]]:
    """Trajectory from a CSV file of sampled coordinates, and what to tell of its rates.

    The file has a header row naming at least the columns ``t`` (s) and the
    coordinates by name (``x``, ``y``, ``z`` in m; ``alpha``, ``beta``,
    ``gamma`` in rad; e.g. ``t,z,alpha,beta`` for the paper's machine), in any
    order and case, each once; other columns are ignored, as are blank lines. Derivatives
    come from a spline through the samples, evaluated at the file's own
    times: an interpolating spline of degree 5 (C4) with 6 or more rows, else
    of the largest odd degree below the number of rows (3 for 4–5 rows, 1 for 2–3 rows).
    Or, from the file itself: its columns ``<coordinate>_dot`` (m/s, rad/s)
    and ``<coordinate>_ddot`` (m/s², rad/s²) of every coordinate, as a plan's
    ``trajectory.csv`` has them. A planned motion's accelerations jump at its
    grid points (TOPPRA's s̈ is constant per segment), which no smooth spline
    through its positions reproduces: its drives would be off by several
    newtons there.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    field : str, optional
        Configuration field of the file, named in error messages; its table
        (``trajectory`` of ``trajectory.file``) names ``smoothing`` and
        ``derivatives``.
    smoothing : float or None, optional
        If given (>= 0), fit a cubic smoothing spline with this regularisation
        ``lam`` (:func:`scipy.interpolate.make_smoothing_spline`) instead of
        interpolating, for noisy measured data; needs at least 5 rows.
    coordinates : PoseCoordinates, optional
        The coordinate columns to read.
    derivatives : {"auto", "spline", "columns"}, optional
        Where q̇ and q̈ come from: the file's derivative columns
        (``"columns"``, which the file must have), the spline (``"spline"``),
        or the columns when the file has both of every coordinate and no
        ``smoothing`` is asked for, else the spline (``"auto"``, default).
    closure : Closure, optional
        The machine's closure (:attr:`dynamics.mechanism.Mechanism.closure`):
        then the file's columns of the pose coordinates the machine does not
        move by itself (x, y, gamma for the paper's machine), which are never
        read, are compared with the values the closure gives them, and a
        note names those that differ (the file may be another machine's
        motion). Default: not compared.

    Returns
    -------
    Trajectory
        q from the spline at the file's times (equal to the file's values
        when interpolating; the file's values with its derivative columns),
        q̇ and q̈ from its derivatives or the file's columns.
    list of str
        Notes for the user, each naming the file: rate columns the file has
        that are not used (some missing, or a ``smoothing``), rates that
        do not fit their positions (:func:`_rates_misfit`: a column in mm/s,
        in degrees, of the wrong sign or of another coordinate), or, with
        ``closure``, dependent coordinates that are not the closure's.

    Raises
    ------
    ConfigError
        If the file cannot be read, a column is missing or named twice, a value is not a
        finite number (the row is named), there are fewer than 2 rows, the
        times are not strictly increasing (the row is named), ``smoothing``
        is invalid, or ``derivatives`` is ``"columns"`` with columns missing
        or given with ``smoothing``.
    """
    section = field.rpartition(".")[0] or field
    if smoothing is not None:
        if isinstance(smoothing, bool) or not (
            isinstance(smoothing, int | float) and math.isfinite(smoothing) and smoothing >= 0
        ):
            raise ConfigError(
                f"{section}.smoothing = {smoothing!r}; expected None or a finite number >= 0"
            )
    if derivatives not in ("auto", "spline", "columns"):
        raise ConfigError(
            f"{section}.derivatives = {derivatives!r}; expected 'auto', 'spline' or 'columns'"
        )
    rates = [f"{c}_{d}" for d in ("dot", "ddot") for c in coordinates.names]
    where = f"{field}: {str(path)!r}"
    if derivatives == "columns" and smoothing is not None:
        raise ConfigError(
            f"{section}.derivatives = 'columns' takes the file's rates as they are and "
            f"{section}.smoothing = {smoothing!r} smooths the positions to derive them: give one "
            "of the two"
        )
    wanted = () if derivatives == "spline" or smoothing is not None else rates
    dependent = (
        [] if closure is None else [c for c in FULL_COORDINATES if c not in coordinates.names]
    )
    lines, table, read, header = _read_columns(path, field, coordinates, wanted, dependent)
    present = {name: column for name, column in read.items() if name in rates}
    compared = {name: read[name] for name in dependent if name in read}
    times, values = table[:, 0], table[:, 1:]
    check_file_times(times, lines, where, "t", minimum=2)
    if derivatives == "columns" and len(present) < len(rates):
        missing = [r for r in rates if r not in present]
        raise ConfigError(
            f"{where}: derivatives = 'columns' needs the column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)}; expected <coordinate>_dot and <coordinate>_ddot of each of "
            f"{', '.join(coordinates.names)} (as a plan's trajectory.csv has them)"
        )
    if wanted and len(present) == len(rates):  # the file's own rates: a planned motion's
        log.info("%s: q̇ and q̈ from the file's columns %s", where, " ".join(rates))
        d = len(coordinates.names)
        rate = np.column_stack([present[r] for r in rates])
        qd, qdd = rate[:, :d], rate[:, d:]
        told = [
            f"{where}: {m}; the file's rates are used as given: check the columns' units "
            f"(m/s, rad/s, m/s², rad/s²) and names, or set {section}.derivatives = 'spline' "
            "to derive them from the positions"
            for m in _rates_misfit(times, values, qd, qdd, coordinates.names)
        ]
        motion = Trajectory.from_arrays(times, values, qd, qdd, field, coordinates)
        told += _dependent_misfit(times, values, coordinates, closure, compared, where)
        return motion, told
    notes: list[str] = []
    given = [r for r in rates if r in header]
    if derivatives == "auto" and given:  # rate columns the spline replaces: said, not dropped
        why = (
            f"{section}.smoothing = {smoothing!r} smooths the positions; set "
            f"{section}.derivatives = 'spline' to say so"
            if smoothing is not None
            else f"the file lacks {', '.join(r for r in rates if r not in header)}"
        )
        notes.append(
            f"{where}: q̇ and q̈ from a spline through the positions, not the file's "
            f"{' '.join(given)} ({why})"
        )
    splines = _fit_splines(times, values, smoothing, where)
    q, qd, qdd = (
        np.column_stack([_derivative(spline, order)(times) for spline in splines])
        for order in range(3)
    )
    motion = Trajectory.from_arrays(times, q, qd, qdd, field, coordinates)
    notes += _dependent_misfit(times, values, coordinates, closure, compared, where)
    return motion, notes


#: Largest difference between a file's dependent coordinate and the closure's that goes
#: unsaid, relative to the column's largest magnitude (at least 1): 1e-5, 10 µm or 10 µrad
#: on the paper machine — a file written with 6 significant digits is off by up to 5e-6
#: of its values, a plan's own file by round-off, another machine's by millimetres.
DEPENDENT_RTOL = 1e-5


def _dependent_misfit(
    times: NDArray[np.float64],
    values: NDArray[np.float64],
    coordinates: PoseCoordinates,
    closure: Closure | None,
    columns: dict[str, NDArray[np.float64]],
    where: str,
) -> list[str]:
    """A note when the file's dependent coordinates are not those the closure gives.

    Parameters
    ----------
    times : ndarray, shape (n,)
        The file's times, s.
    values : ndarray, shape (n, dimension)
        Its positions of ``coordinates``, as written (not smoothed), m and rad.
    coordinates : PoseCoordinates
        The machine's independent coordinates.
    closure : Closure or None
        The machine's closure; None: nothing compared.
    columns : dict
        The file's columns of the other pose coordinates, by name, shape (n,),
        NaN where a cell is not a number (such a cell is not compared).

    Returns
    -------
    list of str
        One note naming each column whose difference exceeds
        :data:`DEPENDENT_RTOL` of its largest magnitude (at least 1), with the
        gap and its time; empty when they agree, or when the closure cannot be
        solved at the file's positions (the run that needs it says why).
    """
    if closure is None or not columns:
        return []
    zero = np.zeros_like(values)
    try:  # the positions as written: a smoothing of them is not the file's motion
        pose = coordinates.full_rates(values, zero, zero, closure)[0]
    except (ConfigError, ArithmeticError, ValueError):
        return []
    off = []
    for name, column in columns.items():
        gap = np.abs(column - pose[:, FULL_COORDINATES.index(name)])
        if not np.any(np.isfinite(gap)):
            continue
        k = int(np.nanargmax(gap))
        if gap[k] > DEPENDENT_RTOL * max(1.0, float(np.nanmax(np.abs(column)))):
            unit = "m" if name in FULL_COORDINATES[:3] else "rad"
            off.append(f"{name} by up to {gap[k]:.3g} {unit} (t = {times[k]:.6g} s)")
    if not off:
        return []
    many = len(columns) > 1
    return [
        f"{where}: its column{'s' if many else ''} {', '.join(columns)} "
        f"{'are' if many else 'is'} not read (this machine moves {', '.join(coordinates.names)}; "
        f"its {', '.join(coordinates.dependent)} follow from its closure), and the file's "
        f"differ from the closure's: {'; '.join(off)}; check that the file is this machine's "
        "motion"
    ]


def _read_columns(
    path: str | PathLike[str],
    field: str,
    coordinates: PoseCoordinates,
    optional: Sequence[str] = (),
    lenient: Sequence[str] = (),
) -> tuple[list[int], NDArray[np.float64], dict[str, NDArray[np.float64]], list[str]]:
    """Read the t and coordinate columns, and those of ``optional`` and ``lenient`` the header has.

    Returns the file line numbers, a (n, 1 + dimension) table, each
    optional column found, by name, shape (n,), and the header's names in
    lower case. A ``lenient`` column (one only compared, never used) is
    among the optional ones, NaN at a cell that is not a finite number, when
    any cell is one; one named twice is left out.
    """
    where = f"{field}: {str(path)!r}"
    required = ("t", *coordinates.names)
    lines: list[int] = []
    rows: list[list[float]] = []
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = next((row for row in reader if any(cell.strip() for cell in row)), None)
            if header is None:
                raise ConfigError(
                    f"{where} is empty; expected a header with {', '.join(required)}"
                )
            names = [cell.strip().lower() for cell in header]
            missing = [name for name in required if name not in names]
            if missing:
                raise ConfigError(
                    f"{where}: header {header} lacks the column{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(missing)}; "
                    f"expected columns {', '.join(required)}"
                )
            found = [name for name in optional if name in names]
            read = (*required, *found)
            twice = next((name for name in read if names.count(name) > 1), None)
            if twice is not None:
                at = [i + 1 for i, name in enumerate(names) if name == twice]
                raise ConfigError(
                    f"{where}: column {twice!r} appears {len(at)} times (columns "
                    f"{', '.join(map(str, at))}, names compared in lower case); expected it once"
                )
            columns = [names.index(name) for name in read]
            loose = [n for n in lenient if n not in read and names.count(n) == 1]
            loose_at = [names.index(name) for name in loose]
            loose_cells: list[list[str]] = []
            for row in reader:
                if not any(cell.strip() for cell in row):
                    continue
                at_line = f"{where}: line {reader.line_num}"
                cells = parse_cells(row, columns[: len(required)], required, at_line)
                try:
                    cells += parse_cells(row, columns[len(required) :], found, at_line)
                except ConfigError as error:  # a rate the spline would not need
                    raise ConfigError(
                        f"{error}; or set derivatives = 'spline' to derive the rates from the "
                        "positions instead"
                    ) from None
                rows.append(cells)
                lines.append(reader.line_num)
                loose_cells.append([row[c] if c < len(row) else "" for c in loose_at])
    except OSError as error:
        raise ConfigError(
            f"{where} cannot be read ({error.strerror or error}); expected a CSV file"
        ) from error
    except (UnicodeDecodeError, csv.Error) as error:
        raise ConfigError(f"{where} is not a readable CSV text file ({error})") from error
    table = np.array(rows, dtype=np.float64).reshape(-1, len(read))
    extra = {name: table[:, len(required) + k] for k, name in enumerate(found)}
    for k, name in enumerate(loose):  # a cell that is not a finite number is NaN there
        column = np.array([_loose_number(row[k]) for row in loose_cells])
        if np.any(np.isfinite(column)):
            extra[name] = column
    return lines, table[:, : len(required)], extra, names


#: How far an integrated rate may scale from its position's change before it is told, as a
#: factor either way: a unit slip is 1000 (mm), 57 (degrees), -1 (a sign) or a swapped
#: column; a plan's own file (TOPPRA's steps of s̈, a coarse grid) stays within 1.1.
_MISFIT_FACTOR = 1.25
#: How far, as a fraction of its span, the scaled integral may stray from the position's
#: change (a rate of another shape: lagging, of another coordinate: 0.8-1.1); a plan's file, up
#: to 0.46 on a grid far too coarse for its path (the paper path at grid 3).
_MISFIT_SHAPE = 0.5
#: Motion below which a coordinate is not judged (m, rad; m/s, rad/s): 10 µm, 10 µrad.
_STILL = 1e-5


def _rates_misfit(
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    qdd: NDArray[np.float64],
    names: Sequence[str],
) -> list[str]:
    """The rates of a file that do not belong to its positions, one line each.

    Each rate is integrated by the trapezoid rule over the file's times and
    the change of what it is the rate of (q̇ of q, then q̈ of q̇) is fitted
    to it by least squares, ``change ≈ k × integral``. A rate is named when
    k is beyond :data:`_MISFIT_FACTOR` either way or negative (another unit,
    the other sign, another coordinate's), when the fitted integral strays
    from the change by more than :data:`_MISFIT_SHAPE` of its span (another
    shape), or when it moves the coordinate while the positions hold it, or
    the reverse. A coordinate that moves less than :data:`_STILL` either way
    is not judged, nor a file of fewer than 6 rows, nor q̈ where q̇ was told
    or where q̇ changes by less than a tenth of its size.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times, s.
    q, qd, qdd : ndarray, shape (n, dimension)
        The file's positions and rates.
    names : sequence of str
        The coordinates' names.

    Returns
    -------
    list of str
        E.g. ``"z_dot does not fit z: integrated, it moves z 1000 times as far as
        the z column does"``.
    """
    if t.size < _QUINTIC_ROWS:  # too few rows for a trapezoid integral to judge by
        return []
    steps = np.diff(t)[:, None]
    out: list[str] = []
    told: set[int] = set()
    for rate, of, suffix, what in ((qd, q, "_dot", ""), (qdd, qd, "_ddot", "_dot")):
        rise = np.vstack([np.zeros_like(of[:1]), np.cumsum(steps * (rate[1:] + rate[:-1]) / 2, 0)])
        change = of - of[0]
        for k, name in enumerate(names):
            moved, changed = float(np.max(np.abs(rise[:, k]))), float(np.max(np.abs(change[:, k])))
            if k in told or max(moved, changed) <= _STILL:
                continue
            if suffix == "_ddot" and changed < 0.1 * float(np.max(np.abs(of[:, k]))):
                continue  # a near-constant q̇ (a cruise, noise about one): nothing to judge q̈ by
            col, of_col = f"{name}{suffix}", f"{name}{what}"
            if min(moved, changed) <= 1e-3 * max(moved, changed):
                why = (
                    f"integrated, it moves {of_col} by {moved:.3g} while the {of_col} column "
                    "holds still"
                    if moved > changed
                    else f"the {of_col} column changes by {changed:.3g} while {col} is 0"
                )
            else:
                factor = float(rise[:, k] @ change[:, k] / (rise[:, k] @ rise[:, k]))
                stray = float(np.max(np.abs(change[:, k] - factor * rise[:, k]))) / changed
                if factor <= 0.0:
                    why = f"integrated, it moves {of_col} the other way from the {of_col} column"
                elif not 1.0 / _MISFIT_FACTOR <= factor <= _MISFIT_FACTOR:
                    why = (
                        f"integrated, it moves {of_col} {1.0 / factor:.3g} times as far as the "
                        f"{of_col} column does"
                    )
                elif stray > _MISFIT_SHAPE:
                    why = (
                        f"integrated, it strays from the {of_col} column by {stray:.0%} of its "
                        "span (another shape, or another coordinate's)"
                    )
                else:
                    continue
            told.add(k)
            out.append(f"{col} does not fit {of_col}: {why}")
    return out


def check_file_times(
    times: NDArray[np.float64], lines: list[int], where: str, name: str, minimum: int
) -> None:
    """Refuse a file's time column with too few rows or times that do not increase.

    Parameters
    ----------
    times : ndarray, shape (n,)
        The times read, s.
    lines : list of int
        The file row of each time, for messages.
    where : str
        The field and file, for messages.
    name : str
        The time column's name.
    minimum : int
        Fewest rows accepted.

    Raises
    ------
    ConfigError
        Naming the count, or the row, its time and the previous one.
    """
    if times.size < minimum:
        rows = f"{times.size} data row{'' if times.size == 1 else 's'}"
        raise ConfigError(f"{where} has {rows}; expected at least {minimum}")
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        i = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise ConfigError(
            f"{where}: line {lines[i]}: {name} = {float(times[i])!r} s is not after "
            f"{float(times[i - 1])!r} s on line {lines[i - 1]}; expected strictly increasing times"
        )


def _loose_number(cell: str) -> float:
    """A cell of a column that is only compared: its number, or NaN when it is not a finite one."""
    try:
        value = float(cell)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def parse_cells(
    row: list[str], columns: list[int], names: Sequence[str], where: str
) -> list[float]:
    """The cells of one CSV row at ``columns`` as finite floats.

    Parameters
    ----------
    row : list of str
        The row's cells.
    columns : list of int
        Positions of the cells to read.
    names : sequence of str
        Their column names, for messages.
    where : str
        File and line, for messages.

    Raises
    ------
    ConfigError
        Naming the row, the column and the cell for a missing, non-numeric or
        non-finite cell.
    """
    values = []
    for column, name in zip(columns, names, strict=True):
        cell = row[column].strip() if column < len(row) else ""
        try:
            value = float(cell)
        except ValueError:
            raise ConfigError(f"{where}: {name} = {cell!r}; expected a number") from None
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {name} = {cell!r}; expected a finite number")
        values.append(value)
    return values


def _fit_splines(
    t: NDArray[np.float64], y: NDArray[np.float64], smoothing: float | None, where: str
) -> list[BSpline]:
    """One spline per column of ``y`` (shape (n, dimension)) over ``t`` (shape (n,))."""
    from scipy.interpolate import make_interp_spline, make_smoothing_spline

    if smoothing is None:
        degree = 5 if t.size >= _QUINTIC_ROWS else (3 if t.size >= 4 else 1)
        return [make_interp_spline(t, y[:, j], k=degree) for j in range(y.shape[1])]
    if t.size < _SMOOTHING_ROWS:
        raise ConfigError(
            f"{where} has {t.size} data row{'' if t.size == 1 else 's'}; smoothing needs at "
            f"least {_SMOOTHING_ROWS}"
        )
    try:
        return [make_smoothing_spline(t, y[:, j], lam=float(smoothing)) for j in range(y.shape[1])]
    except ValueError as error:
        raise ConfigError(f"{where}: smoothing = {smoothing!r} failed ({error})") from error


def _derivative(spline: BSpline, order: int) -> BSpline:
    """Differentiate ``spline`` ``order`` times; zero beyond its degree."""
    if order == 0:
        return spline
    if order > spline.k:
        from scipy.interpolate import BSpline

        return BSpline(spline.t, np.zeros_like(spline.c), spline.k)
    return spline.derivative(order)
