"""What produced an output: the version and the resolved case configuration.

Every ``summary.json``, ``verify.json`` and ``comparison.json`` carries
:func:`provenance`: ``version`` (:func:`posture_align.version.version`) and
``config``, the case's validated configuration with every default filled in
(``case.config.model_dump(mode="json")``). Written out as a case file (YAML,
of which JSON is a subset) it reproduces the run.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from posture_align.version import version

if TYPE_CHECKING:
    from studies.case import Case


def resolved_config(case: Case) -> dict[str, Any]:
    """The case's configuration with every default filled in, JSON-ready."""
    return dict(case.config.model_dump(mode="json"))


def provenance(case: Case) -> dict[str, Any]:
    """``{"version": ..., "config": ...}`` for an output's JSON."""
    return {"version": version(), "config": resolved_config(case)}


def parquet_metadata(units: dict[str, str], case: Case | None = None) -> dict[bytes, bytes]:
    """Schema metadata of a Parquet file: the version, the column units and the config (JSON)."""
    meta = {b"posture_align.version": version().encode()}
    meta[b"posture_align.units"] = json.dumps(units).encode()
    if case is not None:
        meta[b"posture_align.config"] = json.dumps(resolved_config(case)).encode()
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
