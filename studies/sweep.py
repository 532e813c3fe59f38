"""Study configuration: a base case, analyses, and a sweep over dotted config paths.

Every swept case is validated (and built) before anything runs, so a bad
dotted path or value is reported at once, naming it.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from posture_align.errors import ConfigError
from studies.config import _message, read_mapping, validate_case

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class StudyHeader(BaseModel):
    """``[study]``."""

    model_config = _STRICT
    name: str = "study"
    base: str | None = None
    description: str = ""


class AnalysisConfig(BaseModel):
    """One ``[[analyses]]`` entry."""

    model_config = _STRICT
    kind: Literal["inverse-dynamics", "compare", "plan"]
    allocations: list[str] | None = None
    method: Literal["toppra", "ocp"] | None = None
    label: str | None = None


class SweepConfig(BaseModel):
    """``[sweep]``: ``mode`` and dotted paths mapped to value lists."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)
    mode: Literal["grid", "zip"] = "grid"


class StudyFile(BaseModel):
    """A whole study file."""

    model_config = _STRICT
    study: StudyHeader = Field(default_factory=StudyHeader)
    base: dict[str, Any] | None = None
    analyses: list[AnalysisConfig] = Field(min_length=1)
    sweep: SweepConfig = Field(default_factory=SweepConfig)


@dataclass(frozen=True)
class CaseSpec:
    """One case of a study: its id, the swept values and the full case mapping.

    Attributes
    ----------
    index : int
        Position in the expansion.
    case_id : str
        ``case-0007``: the directory name of its results.
    values : dict
        Swept dotted path → value.
    data : dict
        The case configuration with the values applied (validated).
    """

    index: int
    case_id: str
    values: dict[str, Any]
    data: dict[str, Any]


@dataclass(frozen=True)
class Study:
    """A validated study.

    Attributes
    ----------
    name : str
        Study name.
    analyses : list of AnalysisConfig
        What to compute on every case.
    paths : list of str
        The swept dotted paths, in file order.
    cases : list of CaseSpec
        Every case, in expansion order.
    source : dict
        The study file as read (echoed in the report).
    base_dir : pathlib.Path
        Directory relative paths in the base case resolve against.
    digest : str
        Hash of everything that determines the results (for resuming).
    """

    name: str
    analyses: list[AnalysisConfig]
    paths: list[str]
    cases: list[CaseSpec]
    source: dict[str, Any]
    base_dir: Path
    digest: str


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``path = "a.b.c"``, creating tables on the way."""
    keys = path.split(".")
    node = data
    for i, key in enumerate(keys[:-1]):
        nxt = node.setdefault(key, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"sweep.{path}: {'.'.join(keys[: i + 1])} is a value, not a table")
        node = nxt
    node[keys[-1]] = value


def expand(mode: str, values: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The swept combinations: the Cartesian product (``grid``) or element-wise (``zip``)."""
    paths = list(values)
    if not paths:
        return [{}]
    if mode == "zip":
        lengths = {p: len(v) for p, v in values.items()}
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{p}: {n}" for p, n in lengths.items())
            raise ConfigError(f"sweep: mode 'zip' needs lists of equal length, got {detail}")
        combos: Iterable[tuple[Any, ...]] = zip(*values.values(), strict=True)
    else:
        combos = itertools.product(*values.values())
    return [dict(zip(paths, c, strict=True)) for c in combos]


def _sweep_values(sweep: SweepConfig) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for path, vals in (sweep.model_extra or {}).items():
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"sweep.{path}: expected a non-empty list of values, got {vals!r}")
        if not all(p for p in path.split(".")):
            raise ConfigError(f"sweep.{path}: not a dotted path")
        out[path] = vals
    return out


def load_study(path: Path) -> Study:
    """Read, expand and validate a study file; every case is validated before returning.

    Raises
    ------
    ConfigError
        Naming the study field, or the swept dotted path and value that make a
        case invalid.
    """
    source = read_mapping(path)
    try:
        sf = StudyFile.model_validate(source)
    except ValidationError as exc:
        lines = [_message(StudyFile, e, "") for e in exc.errors(include_url=False)]
        raise ConfigError(f"{path}: " + f"\n{path}: ".join(dict.fromkeys(lines))) from None
    base_dir = path.parent
    if sf.base is not None and sf.study.base is not None:
        raise ConfigError(f"{path}: study.base and an inline [base] table are both given")
    if sf.study.base is not None:
        base_path = Path(sf.study.base)
        base_path = base_path if base_path.is_absolute() else path.parent / base_path
        base = read_mapping(base_path)
        base_dir = base_path.parent
    else:
        base = sf.base or {}
    validate_case(base, f"{path}: base")
    values = _sweep_values(sf.sweep)
    cases = []
    for i, combo in enumerate(expand(sf.sweep.mode, values)):
        data = copy.deepcopy(base)
        for p, v in combo.items():
            set_path(data, p, v)
        label = ", ".join(f"{p} = {v!r}" for p, v in combo.items()) or "the base case"
        try:
            cfg = validate_case(data, f"sweep ({label})")
            from studies.case import build_case

            build_case(cfg, base_dir, name=f"case-{i:04d}")
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        cases.append(CaseSpec(i, f"case-{i:04d}", combo, data))
    _check_analyses(sf.analyses)
    digest = hashlib.sha256(
        json.dumps(
            {"analyses": [a.model_dump() for a in sf.analyses], "cases": [c.data for c in cases]},
            sort_keys=True,
            default=str,
        ).encode()
    ).hexdigest()[:16]
    return Study(sf.study.name, sf.analyses, list(values), cases, source, base_dir, digest)


def _check_analyses(analyses: list[AnalysisConfig]) -> None:
    from allocation import get_allocator

    for k, a in enumerate(analyses):
        for m in a.allocations or []:
            method = m.partition(":")[0]
            if a.kind == "plan" and method == "free":
                continue
            try:
                get_allocator(method)
            except ConfigError as exc:
                raise ConfigError(f"analyses[{k}].allocations: {exc}") from None
        if a.kind == "plan" and a.method is None:
            raise ConfigError(f"analyses[{k}].method: required for kind 'plan' (toppra or ocp)")
