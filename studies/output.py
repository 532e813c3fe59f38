"""Files a run writes: ``forces.csv`` and ``summary.json``, written atomically."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.newton_euler import InverseDynamicsResult
from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates

if TYPE_CHECKING:
    from planner.problem import PlanResult

_TRANSLATIONS = ("x", "y", "z")


def trajectory_columns(coordinates: PoseCoordinates) -> list[str]:
    """Columns of a plan's ``trajectory.csv``: t, s, ṡ, s̈, then q, q̇, q̈ by coordinate name."""
    names = coordinates.names
    return [
        "t",
        "s",
        "s_dot",
        "s_ddot",
        *names,
        *(f"{n}_dot" for n in names),
        *(f"{n}_ddot" for n in names),
    ]


#: :func:`trajectory_columns` of the paper's coordinates, in order (a plan's
#: ``trajectory.csv`` and its time series in a study).
TRAJECTORY_COLUMNS = trajectory_columns(Z_ALPHA_BETA)


def pose_columns(coordinates: PoseCoordinates) -> list[str]:
    """The pose columns of ``forces.csv``: the coordinates, then the dependent translations."""
    return [*coordinates.names, *_dependent_translations(coordinates)]


def _dependent_translations(coordinates: PoseCoordinates) -> list[str]:
    return [n for n in coordinates.dependent if n in _TRANSLATIONS]


def forces_columns(result: InverseDynamicsResult) -> tuple[list[str], np.ndarray]:
    """Column names and values of ``forces.csv``, shape (n, n_columns), SI units."""
    mech_joints = result.joint_names
    ps, js = result.platform, result.joints
    coords = result.traj.coordinates
    names = ["t", *pose_columns(coords)]
    cols = [result.t, *result.traj.q.T]
    cols += [ps.P[:, _TRANSLATIONS.index(n)] for n in _dependent_translations(coords)]
    for j, name in enumerate(mech_joints):
        names += [f"d_{name}", f"v_{name}", f"a_{name}"]
        cols += [js.d[:, j], js.v[:, j], js.a[:, j]]
    npos = result.joint_force.shape[1]
    for i in range(npos):
        for e, axis in enumerate("xyz"):
            names.append(f"F{i + 1}{axis}")
            cols.append(result.joint_force[:, i, e])
    for a, name in enumerate(result.problem.actuator_names):
        names.append(f"drive_{name}")
        cols.append(result.drive[:, a])
    for j, name in enumerate(mech_joints):
        names.append(f"fric_{name}")
        cols.append(result.friction[:, j])
    names += ["f_int", "residual"]
    cols += [result.internal_force, result.residual]
    return names, np.column_stack(cols)


def trajectory_values(result: PlanResult) -> np.ndarray:
    """A plan's dense samples in :func:`trajectory_columns` order, shape (k, 4 + 3 dimension), SI.

    t (s), s, ṡ (1/s), s̈ (1/s²), then q, q̇, q̈ (m, rad and their rates); for a
    rest-to-rest plan s = t / T.
    """
    r, tr = result.retimed, result.trajectory
    return np.column_stack([r.t, r.s, r.sd, r.sdd, tr.q, tr.qd, tr.qdd])


def write_trajectory_csv(path: Path, result: PlanResult) -> None:
    """Write ``trajectory.csv``: the dense samples, floats at full (round-trip) precision."""
    columns = trajectory_columns(result.trajectory.coordinates)
    write_numeric_csv(path, columns, trajectory_values(result))


def status_column(result: InverseDynamicsResult) -> list[str]:
    """The ``status`` column: the allocation's per-sample outcome (``ok``, ``infeasible``, ...)."""
    return [str(s) for s in result.status]


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_numeric_csv(
    path: Path,
    names: Sequence[str],
    values: np.ndarray,
    text: Sequence[str] | None = None,
    text_name: str = "status",
) -> None:
    """Write a CSV of floats at full (round-trip) precision, atomically.

    Parameters
    ----------
    path : pathlib.Path
        Where to write.
    names : sequence of str
        Column names of ``values``.
    values : ndarray, shape (n, len(names))
        One row per line.
    text : sequence of str, optional
        A last text column of n entries, named ``text_name``.
    text_name : str
        Name of the text column.
    """
    header = [*names, text_name] if text is not None else list(names)
    cells = [",".join(repr(float(v)) for v in row) for row in values]
    if text is not None:
        cells = [f"{c},{s}" for c, s in zip(cells, text, strict=True)]
    atomic_write_text(path, "\n".join([",".join(header), *cells]) + "\n")


def write_forces_csv(path: Path, result: InverseDynamicsResult) -> None:
    """Write ``forces.csv``: one row per sample at full (round-trip) precision, then status."""
    names, values = forces_columns(result)
    write_numeric_csv(path, names, values, status_column(result))


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write a JSON file atomically."""
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")
