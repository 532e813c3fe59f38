"""What produced an output: the version and the resolved case configuration.

Every ``summary.json``, ``verify.json`` and ``comparison.json`` carries
:func:`provenance`: ``version`` (:func:`posture_align.version.version`),
``config``, the case's validated configuration with every default filled in
(:func:`resolved_config`; written out as a case file — YAML, of which JSON is
a subset — it reproduces the run), and ``resolved``: the machine and the
limits the run used, every value given (a key the case file leaves to its
preset, or to an automatic choice, is left out of ``config``; here it has the
preset's value), so a reader sees every rod, mass, friction parameter and
bound without the preset's source.
"""

from __future__ import annotations

import dataclasses
import enum
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from posture_align.version import version
from studies import standard_json

if TYPE_CHECKING:
    from studies.case import Case


#: Config fields that name a file relative to the case file's folder (section, key).
FILE_FIELDS = (
    ("trajectory", "file"),
    ("verify", "measured", "file"),
    ("align", "nominal"),
    ("align", "target"),
)


def with_absolute_files(config: dict[str, Any], base: Path) -> dict[str, Any]:
    """``config`` with the files it names (:data:`FILE_FIELDS`) absolute, changed in place.

    Parameters
    ----------
    config : dict
        A resolved configuration (:func:`resolved_config`).
    base : pathlib.Path
        The folder the relative names are relative to: the case file's.

    Returns
    -------
    dict
        ``config``, whose file names load from any folder.
    """
    for keys in FILE_FIELDS:
        table: Any = config
        for key in keys[:-1]:
            table = table.get(key) or {} if isinstance(table, dict) else {}
        value = table.get(keys[-1]) if isinstance(table, dict) else None
        if isinstance(value, str) and value and not Path(value).is_absolute():
            # the case file's folder first; a file found only as named (a study's measured
            # log may be, studies.sweep) where it was found
            here = base / value
            table[keys[-1]] = str(
                (here if here.exists() or not Path(value).exists() else Path(value)).resolve()
            )
    return config


def resolved_config(case: Case) -> dict[str, Any]:
    """The case's configuration with every default filled in, JSON-ready.

    A key that is None in the validated case (left to the preset or to an
    automatic choice: ``mechanism.platform.mass``, ``limits.internal_force``,
    ``plan.start``) is left out, as in a case file: a case file refuses an
    explicit null (:mod:`studies.config_blank`), and leaving the key out means
    the same.

    A case without a motion (no ``[trajectory]`` on a machine whose
    coordinates are not the paper's: a planning or alignment case,
    :attr:`studies.case.Case.motion`; or one loaded for ``plan``, which does
    not read it) has no ``trajectory`` table unless its file wrote one: the
    default one is the paper's motion, which such a machine refuses, so
    writing it would neither load back nor describe the run. A rod's overrides are the
    ``mechanism.rods.<name>`` tables of a case file (the model keeps them
    under ``per_rod``). ``name`` is the case's name,
    the file's stem when the file gives none: read back from ``case.json`` the
    case keeps its name. A ``trajectory`` table holds the keys its kind
    reads: no ``time`` for kind ``csv``, no ``derivatives`` for the others.
    """
    config = case.config.model_dump(mode="json", exclude_none=True)
    config.pop("name", None)
    rods = config.get("mechanism", {}).get("rods")
    if isinstance(rods, dict):  # overrides as a case file writes them: [mechanism.rods.<name>]
        rods.update(rods.pop("per_rod", None) or {})
    if case.motion is None and "trajectory" not in case.config.model_fields_set:
        del config["trajectory"]
    elif config["trajectory"]["kind"] == "csv":  # only the keys the kind reads: the file's
        config["trajectory"].pop("time", None)  # t column gives the times
    else:
        config["trajectory"].pop("derivatives", None)
    return {"name": case.name, **config}  # first, where a case.json read back has it


def _jsonable(value: Any) -> Any:
    """Dataclasses, arrays, enums and tuples as JSON values (numbers stay numbers)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.value
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def resolved_machine(case: Case) -> dict[str, Any]:
    """The machine and limits the run used, every value given, JSON-ready (SI units).

    ``mechanism`` is the machine's data (positioners, their axes, rods and
    friction, the platform); ``limits`` each bound by joint or actuator name:
    ``stroke`` [m, m], ``velocity`` m/s, ``acceleration`` m/s², ``drive``
    [N, N], ``internal_force`` N.
    """
    mech, lim = case.mechanism, case.limits
    joints, acts = mech.joint_names, mech.actuator_names
    return {
        "mechanism": _jsonable(mech),
        "limits": {
            "stroke": {j: lim.stroke[k].tolist() for k, j in enumerate(joints)},
            "velocity": {j: float(lim.velocity[k]) for k, j in enumerate(joints)},
            "acceleration": {j: float(lim.acceleration[k]) for k, j in enumerate(joints)},
            "drive": {a: lim.drive[k].tolist() for k, a in enumerate(acts)},
            "internal_force": float(lim.internal_force),
        },
    }


def provenance(case: Case) -> dict[str, Any]:
    """``{"version": ..., "config": ..., "resolved": ...}`` for an output's JSON."""
    return {
        "version": version(),
        "config": resolved_config(case),
        "resolved": resolved_machine(case),
    }


def parquet_metadata(units: dict[str, str], case: Case | None = None) -> dict[bytes, bytes]:
    """Schema metadata of a Parquet file: the version, the column units and the config (JSON)."""
    meta = {b"posture_align.version": version().encode()}
    meta[b"posture_align.units"] = json.dumps(units).encode()
    if case is not None:
        meta[b"posture_align.config"] = standard_json.dumps(resolved_config(case)).encode()
    return meta


_POSE_UNIT = {"x": "m", "y": "m", "z": "m", "alpha": "rad", "beta": "rad", "gamma": "rad"}


def column_unit(name: str) -> str:
    """The SI unit of a column of ``forces.csv``, ``trajectory.csv`` or a study series.

    ``"1"`` for a dimensionless column, ``""`` for text (``status``).
    """
    name = name.removeprefix("force_")
    base = name.removesuffix("_ddot").removesuffix("_dot")
    order = 2 if name.endswith("_ddot") else 1 if name.endswith("_dot") else 0
    if base in _POSE_UNIT:
        return _POSE_UNIT[base] + ("", "/s", "/s²")[order]
    fixed = {
        "t": "s",
        "s": "1",
        "s_dot": "1/s",
        "s_ddot": "1/s²",
        "f_int": "N",
        "residual": "N, N·m",
        "status": "",
    }
    if name in fixed:
        return fixed[name]
    for prefix, unit in (
        ("d_", "m"),
        ("v_", "m/s"),
        ("a_", "m/s²"),
        ("drive_", "N"),
        ("fric_", "N"),
        ("F", "N"),
    ):
        if name.startswith(prefix):
            return unit
    return ""
