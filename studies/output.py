"""Files a run writes: ``forces.csv`` and ``summary.json``, written atomically."""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from allocation.problem import SampleStatus, status_not
from dynamics.newton_euler import InverseDynamicsResult
from dynamics.pose import FULL_COORDINATES
from studies.standard_json import encode

if TYPE_CHECKING:
    from dynamics.closure import Closure
    from planner.problem import PlanResult

log = logging.getLogger(__name__)

#: The pose columns of every output: all six coordinates of MODEL.md §8, x, y, z
#: (m) and α, β, γ (rad) of R = Rz(γ) Ry(β) Rx(α), whichever are independent.
POSE_COLUMNS = FULL_COORDINATES

#: Columns of a plan's ``trajectory.csv``: t, s, ṡ, s̈, then the six pose
#: coordinates, their first and their second time derivatives (also a plan's
#: time series in a study).
TRAJECTORY_COLUMNS = [
    "t",
    "s",
    "s_dot",
    "s_ddot",
    *POSE_COLUMNS,
    *(f"{n}_dot" for n in POSE_COLUMNS),
    *(f"{n}_ddot" for n in POSE_COLUMNS),
]


def trajectory_columns() -> list[str]:
    """Columns of a plan's ``trajectory.csv`` (:data:`TRAJECTORY_COLUMNS`), a new list."""
    return list(TRAJECTORY_COLUMNS)


def pose_values(result: InverseDynamicsResult) -> np.ndarray:
    """The six pose coordinates of every sample, shape (n, 6), m and rad (:data:`POSE_COLUMNS`).

    An independent coordinate is the trajectory's own value; a dependent
    translation is the platform's position P (the closure's, as the dynamics
    used it); a dependent angle is read from R = Rz(γ) Ry(β) Rx(α) (γ ≡ 0 for
    the paper's machine: R₁₀ is exactly 0).
    """
    ps, traj = result.platform, result.traj
    R = ps.R
    dependent = {
        "x": ps.P[:, 0],
        "y": ps.P[:, 1],
        "z": ps.P[:, 2],
        "alpha": np.arctan2(R[:, 2, 1], R[:, 2, 2]),
        "beta": np.arctan2(-R[:, 2, 0], np.hypot(R[:, 0, 0], R[:, 1, 0])),
        "gamma": np.arctan2(R[:, 1, 0], R[:, 0, 0]),
    }
    names = traj.coordinates.names
    # + 0.0 turns a -0.0 (atan2 of a negative zero) into 0.0 in the file
    return np.column_stack(
        [traj.q[:, names.index(n)] if n in names else dependent[n] + 0.0 for n in POSE_COLUMNS]
    )


def positioner_names(result: InverseDynamicsResult) -> list[str]:
    """The positioners of a result, in its order: its joint names without the direction."""
    return list(dict.fromkeys(name[:-1] for name in result.joint_names))


def forces_names(joints: Sequence[str], actuators: Sequence[str]) -> list[str]:
    """The column names of ``forces.csv`` (:func:`forces_columns`) for these joints and actuators.

    Known from the machine alone (:attr:`Mechanism.joint_names`,
    :attr:`Mechanism.actuator_names`), before anything runs: t, the pose, ``d_J
    v_J a_J`` per joint, ``F<positioner><x|y|z>``, ``drive_J``, ``fric_J``,
    ``f_int``, ``residual``.
    """
    positioners = dict.fromkeys(name[:-1] for name in joints)
    names = ["t", *POSE_COLUMNS]
    for name in joints:
        names += [f"d_{name}", f"v_{name}", f"a_{name}"]
    names += [f"F{pos}{axis}" for pos in positioners for axis in "xyz"]
    names += [f"drive_{name}" for name in actuators]
    names += [f"fric_{name}" for name in joints]
    names += ["f_int", "residual"]
    return names


def forces_columns(result: InverseDynamicsResult) -> tuple[list[str], np.ndarray]:
    """Column names and values of ``forces.csv``, shape (n, n_columns), SI units.

    t, the six pose coordinates (:data:`POSE_COLUMNS`), ``d_J v_J a_J`` per
    joint, ``F<positioner><x|y|z>`` per spherical joint, ``drive_J`` per
    actuator, ``fric_J`` per joint, then ``f_int`` and ``residual``.

    The values are column-major (Fortran order): each column is contiguous,
    as a study's batch copies them into its Arrow columns
    (:func:`studies.dataset.batch_table`, one plain copy per row); filled a
    block of columns at a time.
    """
    joints = result.joint_names
    positioners = positioner_names(result)
    actuators = result.problem.actuator_names
    names = forces_names(joints, actuators)
    n, nj, npos, nact = result.t.shape[0], len(joints), len(positioners), len(actuators)
    out = np.empty((n, len(names)), order="F")
    out[:, 0] = result.t
    out[:, 1:7] = pose_values(result)
    js, k = result.joints, 7
    for offset, values in enumerate((js.d, js.v, js.a)):
        out[:, k + offset : k + 3 * nj : 3] = values[:, :nj]
    k += 3 * nj
    out[:, k : k + 3 * npos] = result.joint_force[:, :npos, :].reshape(n, 3 * npos)
    k += 3 * npos
    out[:, k : k + nact] = result.drive[:, :nact]
    out[:, k + nact : k + nact + nj] = result.friction[:, :nj]
    out[:, -2] = result.internal_force
    out[:, -1] = result.residual
    return names, out


def forces_subset(result: InverseDynamicsResult, keep: Sequence[str]) -> np.ndarray:
    """The columns ``keep`` of :func:`forces_columns`, in that order, and only they computed.

    Shape (n, len(keep)), column-major; each column equals its column of
    :func:`forces_columns` exactly (the pose is computed only when one of
    its coordinates is kept).

    Raises
    ------
    ValueError
        For a name that is not a column of ``forces.csv``.
    """
    joints, actuators = result.joint_names, result.problem.actuator_names
    nj, npos = len(joints), len(positioner_names(result))
    # where each column of forces_columns comes from, in its order
    sources = [("t", 0), *(("pose", k) for k in range(len(POSE_COLUMNS)))]
    sources += [(q, j) for j in range(nj) for q in ("d", "v", "a")]
    sources += [("F", k) for k in range(3 * npos)]
    sources += [("drive", k) for k in range(len(actuators))]
    sources += [("fric", j) for j in range(nj)]
    sources += [("f_int", 0), ("residual", 0)]
    where = dict(zip(forces_names(joints, actuators), sources, strict=True))
    pose: np.ndarray | None = None
    out = np.empty((result.t.shape[0], len(keep)), order="F")
    for c, name in enumerate(keep):
        if name not in where:
            raise ValueError(f"{name!r}: not a column of forces.csv")
        block, k = where[name]
        if block == "pose":
            pose = pose_values(result) if pose is None else pose
            out[:, c] = pose[:, k]
        else:
            out[:, c] = _forces_column(result, block, k)
    return out


def _forces_column(result: InverseDynamicsResult, block: str, k: int) -> np.ndarray:
    """Column ``k`` of one block of :func:`forces_columns` (not the pose)."""
    js = result.joints
    if block in ("d", "v", "a"):
        return np.asarray(getattr(js, block)[:, k])
    if block == "F":
        return result.joint_force[:, k // 3, k % 3]
    if block == "drive":
        return result.drive[:, k]
    if block == "fric":
        return result.friction[:, k]
    return {"t": result.t, "f_int": result.internal_force, "residual": result.residual}[block]


def trajectory_values(result: PlanResult, closure: Closure) -> np.ndarray:
    """A plan's dense samples in :data:`TRAJECTORY_COLUMNS` order, shape (k, 22), SI.

    t (s), s, ṡ (1/s), s̈ (1/s²), then the six pose coordinates, their first
    and second time derivatives (m, rad and their rates), the dependent ones
    from the machine's ``closure`` (exact, MODEL.md §8), taken from the plan's
    evaluation of these samples where it holds them; for a rest-to-rest plan
    s = t / T.
    """
    r, tr = result.retimed, result.trajectory
    ev, coords = result.evaluation, tr.coordinates
    if ev is not None and ev.traj is tr and coords.route(closure) != "closure":
        # the re-check evaluated these very samples: its P, v_P, a_P and the
        # independent angles are the whole pose (what full_rates would recompute)
        ps = ev.platform
        q6, qd6, qdd6 = (
            _with_angles(x, y, coords.names)
            for x, y in ((ps.P, tr.q), (ps.v_P, tr.qd), (ps.a_P, tr.qdd))
        )
    else:
        q6, qd6, qdd6 = coords.full_rates(tr.q, tr.qd, tr.qdd, closure)
    return np.column_stack([r.t, r.s, r.sd, r.sdd, q6, qd6, qdd6])


def _with_angles(P: np.ndarray, q: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """x, y, z from ``P`` (n, 3) and α, β, γ from the columns of ``q`` they are, else 0: (n, 6)."""
    out = np.zeros((P.shape[0], 6))
    out[:, :3] = P
    for k, name in enumerate(names):
        if name in POSE_COLUMNS[3:]:
            out[:, POSE_COLUMNS.index(name)] = q[:, k]
    return out


def write_trajectory_csv(path: Path, result: PlanResult, closure: Closure) -> None:
    """Write ``trajectory.csv``: the dense samples, floats at full (round-trip) precision.

    ``closure`` is the machine's (:attr:`Mechanism.closure`), which gives the
    dependent coordinates.
    """
    write_numeric_csv(path, TRAJECTORY_COLUMNS, trajectory_values(result, closure))


def status_column(result: InverseDynamicsResult) -> list[str]:
    """The ``status`` column: the allocation's per-sample outcome (``ok``, ``infeasible``, ...).

    ``str`` of each sample's status, shape (n,): every sample ``"ok"``, then
    the few that are not set one by one.
    """
    status = result.status
    out = np.empty(status.shape, dtype=object)
    out.fill(str(SampleStatus.OK))
    bad = np.flatnonzero(status_not(status, SampleStatus.OK))
    if bad.size:
        out[bad] = [str(s) for s in status[bad]]
    return list(out.tolist())


#: Rows formatted at a time by the CSV writers (bounds the memory of a large file).
CSV_CHUNK_ROWS = 10_000


def file_mode() -> int:
    """The mode a new file gets under the process's umask: 0o644 under 022, never 0o600.

    ``tempfile.mkstemp`` creates its files 0o600 whatever the umask, so a file
    renamed into place from it would not be readable by colleagues on a
    shared drive; every writer here sets this mode on its temporary file.
    """
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def temporary_beside(path: Path) -> tuple[int, str]:
    """A new temporary file in ``path``'s folder with the umask's mode: (descriptor, name)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.fchmod(fd, file_mode())
    return fd, tmp


def fsync_path(path: str | Path) -> None:
    """Flush a file (or a folder's entries) to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """Flush a folder's entries (a rename into it) to the disk, where the system allows it."""
    try:
        fsync_path(path)
    except OSError:  # pragma: no cover - folders cannot be fsync'ed on some systems
        pass


def atomic_write_text(path: Path, text: str | Iterable[str]) -> None:
    """Write ``text`` to ``path``: a temporary file, fsync, rename, fsync of the folder.

    Whatever happens — a kill, a crash of the machine — ``path`` holds either
    its old content or all of ``text``; its mode is the umask's (:func:`file_mode`).
    ``text`` may be an iterable of chunks, written as they come (a large CSV is
    never held as one string).
    """
    fd, tmp = temporary_beside(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            for chunk in [text] if isinstance(text, str) else text:
                fh.write(chunk)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is None:  # a failed write names no file: name the output
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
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
    if text is not None and len(text) != len(values):
        raise ValueError(f"{path.name}: {len(text)} text cells for {len(values)} rows")

    import pyarrow as pa
    import pyarrow.csv as pa_csv

    # Arrow's writer formats a double as its shortest round-trip text (``0``,
    # ``0.00001``, ``1.5e+22``): a plan's two CSVs in 77 ms against 271 ms by repr;
    # "none" quoting refuses a text cell that would need quotes rather than write it
    options = pa_csv.WriteOptions(include_header=False, quoting_style="none")
    width = len(header)

    def lines() -> Iterator[str]:
        yield ",".join(header) + "\n"
        for start in range(0, len(values), CSV_CHUNK_ROWS):
            # + 0.0 turns -0.0 (a rounded-off 0, e.g. a sine's sign at t = 0) into 0
            block = np.asarray(values[start : start + CSV_CHUNK_ROWS], dtype=float) + 0.0
            columns = [_float_array(pa, block[:, k]) for k in range(block.shape[1])]
            if text is not None:
                columns.append(_string_array(pa, text[start : start + CSV_CHUNK_ROWS]))
            batch = pa.RecordBatch.from_arrays(columns, names=[f"c{k}" for k in range(width)])
            sink = pa.BufferOutputStream()
            pa_csv.write_csv(batch, sink, options)
            yield sink.getvalue().to_pybytes().decode("utf-8")

    atomic_write_text(path, lines())


def _float_array(pa: Any, x: NDArray[np.float64]) -> Any:
    """An Arrow float64 array over ``x`` (n,), built from its buffer.

    Not ``pa.array``, which looks for pandas objects first and so imports
    pandas wherever it is installed (0.2 s of a small command's start).
    """
    data = np.ascontiguousarray(x, dtype=np.float64)
    return pa.Array.from_buffers(pa.float64(), data.size, [None, pa.py_buffer(data)])


def _string_array(pa: Any, texts: Sequence[str | None]) -> Any:
    """An Arrow string array of ``texts`` (None: an empty cell), from its UTF-8 bytes and offsets.

    64-bit offsets (``large_string``), so no size of text can wrap them; no
    pandas import, unlike ``pa.array``.
    """
    encoded = [b"" if s is None else str(s).encode("utf-8") for s in texts]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int64)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.LargeStringArray.from_buffers(
        len(encoded), pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))
    )


def write_forces_csv(path: Path, result: InverseDynamicsResult) -> None:
    """Write ``forces.csv``: one row per sample at full (round-trip) precision, then status."""
    names, values = forces_columns(result)
    write_numeric_csv(path, names, values, status_column(result))


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write a standard JSON file atomically (:func:`studies.standard_json.dumps`).

    A number that is not finite (an overflow: ``mechanism.platform.mass =
    1e300``) is written as null, named in the file's ``non_finite`` note and
    in a logged warning: never as ``Infinity`` or ``NaN``, which standard JSON
    readers refuse.
    """
    text, replaced = encode(data, indent=2)
    atomic_write_text(path, text + "\n")
    if replaced:
        shown = ", ".join(list(replaced)[:6]) + (" …" if len(replaced) > 6 else "")
        log.warning(
            "%s: %d values not finite (overflow or undefined), written as null: %s",
            path.name,
            len(replaced),
            shown,
        )
