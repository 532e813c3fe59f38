"""A case's motion: the ``[trajectory]`` table to a :class:`~dynamics.trajectory.Trajectory`.

Also the coordinate formulas that ``[trajectory]`` and ``[path]`` share, and
the memos of motions built from formulas or read from CSV files (a sweep's
cases share them).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from dynamics.pose import Z_ALPHA_BETA, Closure, PoseCoordinates
from dynamics.trajectory import (
    PAPER_ALPHA,
    PAPER_BETA,
    PAPER_Z,
    Trajectory,
    time_grid,
    trajectory_from_formulas,
)
from dynamics.trajectory_csv import read_csv_motion
from posture_align.errors import ConfigError
from studies.config import COORDINATE_KEYS, TimeConfig, TrajectoryConfig
from studies.memo import BuiltMemo, canonical
from studies.resources import check_samples

__all__ = ["CSV_MOTIONS", "MOTIONS", "build_trajectory", "coordinate_formulas"]

#: The motions built from formulas, by configuration and coordinates (:func:`build_trajectory`),
#: at most 64 MiB of samples (a sweep over the time step must not keep every grid).
MOTIONS = BuiltMemo(64, 64 * 2**20, lambda m: sum(a.nbytes for a in (m.t, m.q, m.qd, m.qdd)))

#: The motions read from CSV files, with their notes, by the file's content,
#: the reading options, coordinates and closure: a study's cases replaying one
#: file parse it once per process (a changed file is read anew).
CSV_MOTIONS = BuiltMemo(16, 64 * 2**20, lambda read: MOTIONS.weigh(read[0]))


def _csv_key(
    file: Path, cfg: TrajectoryConfig, coordinates: PoseCoordinates, closure: Closure | None
) -> str | None:
    """The key of a CSV motion in :data:`CSV_MOTIONS`; None when the file cannot be read."""
    try:
        content = hashlib.blake2b(file.read_bytes(), digest_size=16).hexdigest()
    except OSError:
        return None  # the reader says why
    machine = (
        "-"
        if closure is None
        else f"{closure.origins.tobytes().hex()} {closure.anchors.tobytes().hex()} {closure.held}"
    )
    return (
        f"{file} {content} {cfg.smoothing!r} {cfg.derivatives} {coordinates!r} "
        f"{machine}"
    )


def coordinate_formulas(
    cfg: Any,
    table: str,
    coordinates: PoseCoordinates,
    *,
    used: bool,
    variable: str,
) -> dict[str, str]:
    """The formulas of the coordinates in a ``[trajectory]`` or ``[path]`` table.

    The one place that reads the coordinate keys of a case file: the table's
    fields named after the pose coordinates (``x`` … ``gamma``,
    :data:`~studies.config.COORDINATE_KEYS`), of which exactly the machine's
    independent coordinates must be given.

    Parameters
    ----------
    cfg : TrajectoryConfig or PathConfig
        The table; its ``kind`` is named in messages.
    table : str
        ``"trajectory"`` or ``"path"``, for messages.
    coordinates : PoseCoordinates
        The machine's coordinates, whose names are the keys.
    used : bool
        Whether the table's kind takes formulas (else none may be given).
    variable : str
        The formulas' variable (``t`` or ``s``), for messages.

    Returns
    -------
    dict of str to str
        Coordinate name → formula, in the coordinates' order; empty if not ``used``.

    Raises
    ------
    ConfigError
        Naming each formula given where none is used, a formula of a
        coordinate that is not one of the machine's independent coordinates,
        or the first missing where all are needed; listing the machine's
        coordinates.
    """
    given = {n: getattr(cfg, n) for n in COORDINATE_KEYS if getattr(cfg, n, None) is not None}
    names = " ".join(coordinates.names)
    if not used:
        if given:  # each, one line
            raise ConfigError(
                "\n".join(f"{table}.{n}: not used when {table}.kind = {cfg.kind!r}" for n in given)
            )
        return {}
    extra = [n for n in given if n not in coordinates.names]
    if extra:
        raise ConfigError(
            f"{table}.{extra[0]}: not an independent coordinate of this machine; give "
            f"an expression of {variable} for each of its coordinates, {names} "
            "(mechanism.coordinates chooses them)"
        )
    missing = [n for n in coordinates.names if n not in given]
    if missing:
        also = f"; {' '.join(missing[1:])} too" if len(missing) > 1 else ""
        raise ConfigError(
            f"{table}.{missing[0]}: required when {table}.kind = 'expression' (an "
            f"expression of {variable} for each of the machine's coordinates, {names}){also}"
        )
    return {n: str(given[n]) for n in coordinates.names}


def build_trajectory(
    cfg: TrajectoryConfig,
    base_dir: Path,
    coordinates: PoseCoordinates = Z_ALPHA_BETA,
    joints: int = 9,
    notes: list[str] | None = None,
    closure: Closure | None = None,
) -> Trajectory:
    """The trajectory of a case; relative CSV paths are relative to the case file.

    Parameters
    ----------
    cfg : TrajectoryConfig
        The ``[trajectory]`` table.
    base_dir : pathlib.Path
        The case file's folder.
    coordinates : PoseCoordinates
        The machine's independent coordinates.
    joints : int
        The machine's number of joints, for the memory bound
        (:func:`studies.resources.check_samples`).
    notes : list of str, optional
        Gains what the CSV reader tells of the file's rates
        (:func:`dynamics.trajectory_csv.read_csv_motion`); else they are dropped.
    closure : Closure, optional
        The machine's closure: a CSV file's columns of the coordinates it
        gives are compared with it (a note when they differ).

    Raises
    ------
    ConfigError
        For coordinate keys that are not the machine's (see
        :func:`coordinate_formulas`), the paper's motion on a machine whose
        coordinates are not z, alpha, beta, a bad file or formula, or more
        samples than the memory holds.
    """
    problems = _unread_keys(cfg)
    if cfg.kind != "expression":
        try:
            coordinate_formulas(cfg, "trajectory", coordinates, used=False, variable="t")
        except ConfigError as error:
            problems.insert(0, str(error))
    if cfg.kind == "csv" and cfg.file is None:
        problems.append("trajectory.file: required when trajectory.kind = 'csv'")
    if problems:  # every key the kind does not read or needs, one line each
        raise ConfigError("\n".join(problems))
    if cfg.kind == "csv" and cfg.file is not None:
        path = Path(cfg.file)
        file = path if path.is_absolute() else base_dir / path

        def read() -> tuple[Trajectory, tuple[str, ...]]:
            motion, said = read_csv_motion(
                file,
                smoothing=cfg.smoothing,
                coordinates=coordinates,
                derivatives=cfg.derivatives,
                closure=closure,
            )
            return motion, tuple(said)

        key = _csv_key(file, cfg, coordinates, closure)
        traj, told = read() if key is None else CSV_MOTIONS.get(key, read)
        check_samples(traj.n, joints, "trajectory.file")
        if notes is not None:
            notes += told
        return traj
    t = time_grid(cfg.time.start, cfg.time.stop, cfg.time.step)
    check_samples(t.size, joints, "trajectory.time")
    if cfg.kind == "paper":
        if coordinates.names != Z_ALPHA_BETA.names:
            raise ConfigError(
                "trajectory.kind: 'paper' is the paper's motion in z alpha beta (Eq. 69); "
                f"this machine's coordinates are {' '.join(coordinates.names)}: give "
                "kind = 'expression' with an expression of t for each, or kind = 'csv'"
            )
        formulas = {"z": PAPER_Z, "alpha": PAPER_ALPHA, "beta": PAPER_BETA}
    else:
        formulas = coordinate_formulas(cfg, "trajectory", coordinates, used=True, variable="t")
    motion: Trajectory = MOTIONS.get(
        f"{canonical(cfg)} {coordinates!r}",
        lambda: trajectory_from_formulas(t, formulas, coordinates=coordinates),
    )
    return motion


#: The ``[trajectory]`` keys only kind ``csv`` reads, and their defaults.
_CSV_KEYS: dict[str, Any] = {"file": None, "smoothing": None, "derivatives": "auto"}


def _unread_keys(cfg: TrajectoryConfig) -> list[str]:
    """What is wrong with each key the trajectory's kind does not read, one line each.

    A key at its default is taken as not given: a ``case.json`` of an
    earlier version has every key.
    """
    if cfg.kind == "csv":
        if cfg.time != TimeConfig():
            return [
                "trajectory.time: not used when trajectory.kind = 'csv' (the file's t "
                "column gives the times)"
            ]
        return []
    return [
        f"trajectory.{key} = {getattr(cfg, key)!r}: not used when trajectory.kind = "
        f"{cfg.kind!r} (it is read with kind 'csv')"
        for key, default in _CSV_KEYS.items()
        if getattr(cfg, key) != default
    ]
