"""The case configuration: schema, loading and field-level error messages.

A case file (TOML, YAML or JSON) describes the machine, the trajectory, the
allocation and the limits. Validation is done by pydantic in strict mode with
unknown keys forbidden, non-finite numbers refused and explicit nulls too (a
YAML key left blank, :mod:`studies.config_blank`); every failure becomes a
:class:`~posture_align.errors.ConfigError` whose message names the dotted
field, the value and what was expected, with a near-miss suggestion for
unknown keys.
The reference of every key, with units and defaults, is ``docs/config.md``.
"""

from __future__ import annotations

import logging
import math
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from posture_align.errors import ConfigError
from studies.config_blank import BLANK, refuse_blank
from studies.config_file import MAX_DEPTH as MAX_DEPTH  # re-exported: the limits of what is read
from studies.config_file import (
    MAX_ECHO,
    echo,
    read_mapping,
)
from studies.config_file import MAX_FILE_BYTES as MAX_FILE_BYTES
from studies.wording import count, did_you_mean, nearest_option

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

#: Problems listed in one error message; the rest are counted.
MAX_ERRORS = 20
#: Largest ``[plan] nodes`` (optimal-control intervals) and ``[plan] grid`` (TOPPRA points).
MAX_PLAN_NODES = 2000
MAX_PLAN_GRID = 100_000
#: A name that becomes part of a file name: letters, digits, ``_ . + -``, at most 64.
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")
SAFE_NAME_RULE = (
    "expected a plain name (letters, digits, '_', '.', '+', '-'; at most 64 characters, "
    "starting with a letter or digit; no path separators or '..')"
)


def check_safe_name(value: str, field: str) -> str:
    """Refuse a name that would not stay one plain file name inside the output folder.

    Raises
    ------
    ConfigError
        For path separators, ``..``, an absolute path, or characters outside
        letters, digits and ``_ . + -`` (at most 64, starting with a letter or digit).
    """
    if not SAFE_NAME.fullmatch(value) or ".." in value:
        raise ConfigError(f"{field}: {SAFE_NAME_RULE}, got {echo(value)}")
    return value


#: TOML and YAML give lists; strict mode would refuse them as tuples.
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Bounds = Annotated[list[float], Field(min_length=2, max_length=2)]
#: A pose: coordinates by name, or in the machine's order (checked by the machine).
#: A table is validated as a table, anything else as a list: one message per problem.
Pose = Annotated[
    Annotated[dict[str, float], Tag("dict[str, float]")]
    | Annotated[list[float], Tag("list[float]")],
    Discriminator(lambda v: "dict[str, float]" if isinstance(v, dict) else "list[float]"),
]
#: The keys of ``[trajectory]`` and ``[path]`` that name a pose coordinate (MODEL.md §8).
COORDINATE_KEYS = ("x", "y", "z", "alpha", "beta", "gamma")


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Model(BaseModel):
    model_config = _STRICT

    @field_validator("*", mode="before")
    @classmethod
    def _not_blank(cls, value: Any, info: ValidationInfo) -> Any:
        # a YAML key left blank, a JSON null: refused, never the default (studies.config_blank)
        return refuse_blank(cls, value, info)


class PlatformConfig(_Model):
    """``[mechanism.platform]``: mass (kg), com (m, frame t), inertia (kg·m² about the CoM)."""

    mass: float | None = Field(default=None, gt=0)
    com: Vec3 | None = None
    inertia: list[Any] | None = None

    @field_validator("inertia")
    @classmethod
    def _inertia_shape(cls, value: list[Any] | None) -> list[Any] | None:
        if value is None:
            return value
        ok_diag = len(value) == 3 and all(_is_number(v) for v in value)
        ok_full = len(value) == 3 and all(
            isinstance(r, list) and len(r) == 3 and all(_is_number(v) for v in r) for r in value
        )
        if not (ok_diag or ok_full):
            raise ValueError(
                "expected 3 finite numbers (the diagonal, kg·m²) or a 3×3 list of them"
            )
        return value


class RodConfig(_Model):
    """One rod's elastic data; every key optional (falls back to the preset)."""

    E: float | None = Field(default=None, gt=0)
    A: float | None = Field(default=None, gt=0)
    I: float | None = Field(default=None, gt=0)  # noqa: E741 - the symbol of MODEL.md
    free_length: float | None = Field(default=None, gt=0)
    guide_span: float | None = Field(default=None, ge=0)
    home_height: float | None = Field(default=None, gt=0)
    cantilever_factor: float | None = Field(default=None, gt=0)


class RodsConfig(RodConfig):
    """``[mechanism.rods]``: values for every rod, and ``[mechanism.rods.<name>]`` overrides.

    A table under ``[mechanism.rods]`` is the override of the positioner of
    that name; a plain key is a value for every rod.
    """

    per_rod: dict[str, RodConfig] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _split_overrides(cls, data: Any) -> Any:
        if isinstance(data, dict):
            data = dict(data)
            per = {
                k: data.pop(k)
                for k in list(data)
                if isinstance(k, str) and k != "per_rod" and isinstance(data[k], dict)
            }
            if per:
                given = data.get("per_rod")
                data["per_rod"] = {**given, **per} if isinstance(given, dict) else per
        return data


#: A positioner name in a layout (:data:`dynamics.mechanism.POSITIONER_NAME`).
_POSITIONER_NAME = re.compile(r"[A-Za-z0-9_-]{1,32}")


class AxisConfig(_Model):
    """One axis of a layout's stack: global direction, motor or not, carriage mass (kg)."""

    direction: Literal["x", "y", "z"]
    active: bool
    mass: float = Field(ge=0)


class PositionerConfig(_Model):
    """``[[mechanism.positioners]]``: one positioner of a layout (MODEL.md §8).

    ``origin`` is O_i, the joint zeros in the global frame (m); ``anchor`` is
    λ_i, the spherical-joint centre in the platform frame (m); ``axes`` the
    stack from the ground up; ``rod`` the top axis's elastic data (keys not
    given take the paper's values, MODEL.md §2).
    """

    name: str
    origin: Vec3
    anchor: Vec3
    axes: list[AxisConfig] = Field(min_length=1)
    rod: RodConfig = Field(default_factory=RodConfig)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, value: str) -> str:
        if not _POSITIONER_NAME.fullmatch(value):
            raise ValueError(
                "expected 1 to 32 letters, digits, '_' or '-' (the name becomes part of "
                "joint and file names)"
            )
        return value


class FrictionAxisConfig(_Model):
    """Friction of one axis (MODEL.md §3); keys not given keep the preset's value."""

    model: Literal["none", "coulomb", "elastoplastic"] | None = None
    mu_c: float | None = Field(default=None, ge=0)
    F_c0: float | None = Field(default=None, ge=0)
    F_s: float | None = Field(default=None, ge=0)
    sigma0: float | None = Field(default=None, gt=0)
    sigma1: float | None = Field(default=None, ge=0)
    sigma2: float | None = Field(default=None, ge=0)
    v_s: float | None = Field(default=None, gt=0)
    j_s: float | None = Field(default=None, gt=0)
    k_ba: float | None = Field(default=None, gt=0, lt=1)
    normal: Literal["euclidean", "sum_abs"] | None = None
    z0: float | None = None


class FrictionConfig(FrictionAxisConfig):
    """``[mechanism.friction]``: keys for every axis; ``axes.<joint>`` tables override."""

    axes: dict[str, FrictionAxisConfig] = Field(default_factory=dict)


class ExternalConfig(_Model):
    """``[mechanism.external]``: force at O_t (N) and free moment (N·m), global frame."""

    force: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    moment: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])


class MechanismConfig(_Model):
    """``[mechanism]``."""

    preset: str = "wang2023"
    gravity: float | None = Field(default=None, ge=0)
    platform: PlatformConfig = Field(default_factory=PlatformConfig)
    positioners: list[PositionerConfig] | None = Field(default=None, min_length=1)
    rods: RodsConfig = Field(default_factory=RodsConfig)
    masses: dict[str, float] = Field(default_factory=dict)
    servo_compliance: dict[str, float] = Field(default_factory=dict)
    friction: FrictionConfig = Field(default_factory=FrictionConfig)
    external: ExternalConfig = Field(default_factory=ExternalConfig)
    #: The independent pose coordinates (MODEL.md §8); default: the machine's own choice.
    coordinates: list[str] | None = Field(default=None, min_length=1, max_length=6)


class TimeConfig(_Model):
    """``trajectory.time``: the time grid, s."""

    start: float = 0.0
    stop: float = 20.0
    step: float = 0.01


class TrajectoryConfig(_Model):
    """``[trajectory]``: ``paper`` (Eq. 69), ``expression`` of t, or ``csv`` samples.

    An expression per independent coordinate of the machine, by name (``x`` …
    ``gamma``, :data:`COORDINATE_KEYS`).
    """

    kind: Literal["paper", "expression", "csv"] = "paper"
    time: TimeConfig = Field(default_factory=TimeConfig)
    x: str | None = None
    y: str | None = None
    z: str | None = None
    alpha: str | None = None
    beta: str | None = None
    gamma: str | None = None
    file: str | None = None
    smoothing: float | None = Field(default=None, ge=0)
    derivatives: Literal["auto", "spline", "columns"] = "auto"


class AllocationConfig(_Model):
    """``[allocation]``: the strategy and its options."""

    method: str = "dc"
    weights: dict[str, float] | None = None
    f_ref: Literal["dc", "mp"] | None = None
    solver: str | None = None
    layout: Literal["block", "sample"] | None = None
    rule: Literal["nearest", "center", "minmax"] | None = None
    scale: dict[str, float] | None = None
    optimum_rtol: float | None = Field(default=None, ge=0.0, le=0.1)


#: The polygon rules an allocation ``polygon:<rule>`` may name.
POLYGON_RULES: tuple[str, ...] = tuple(
    a
    for t in typing.get_args(AllocationConfig.model_fields["rule"].annotation)
    for a in typing.get_args(t)
)


class LimitsConfig(_Model):
    """``[limits]``: strokes (m), velocities (m/s), accelerations (m/s²), drives (N)."""

    stroke: dict[str, Bounds] = Field(default_factory=dict)
    velocity: dict[str, float] = Field(default_factory=dict)
    acceleration: dict[str, float] = Field(default_factory=dict)
    drive: dict[str, Bounds] = Field(default_factory=dict)
    internal_force: float | None = Field(default=None, gt=0)


class DynamicsConfig(_Model):
    """``[dynamics]``: the friction fixed point."""

    friction_tol: float = Field(default=1e-9, gt=0)
    max_iter: int = Field(default=50, ge=1)


class PathConfig(_Model):
    """``[path]``: a geometric path q(s), s ∈ [0, 1], for planning.

    ``points`` are rows in the order ``coordinates`` names (default: the
    machine's); expressions of s by coordinate name, as in ``[trajectory]``.
    """

    kind: Literal["waypoints", "expression"] = "waypoints"
    points: list[list[float]] | None = None
    coordinates: list[str] | None = None
    x: str | None = None
    y: str | None = None
    z: str | None = None
    alpha: str | None = None
    beta: str | None = None
    gamma: str | None = None


class PlanConfig(_Model):
    """``[plan]``: the planner and its settings."""

    method: Literal["toppra", "ocp"] = "toppra"
    allocation: str = "dc"
    grid: int = Field(default=200, ge=2, le=MAX_PLAN_GRID)
    start_velocity: float = Field(default=0.0, ge=0)
    end_velocity: float = Field(default=0.0, ge=0)
    friction_iterations: int = Field(default=10, ge=1)
    recheck_density: int = Field(default=10, ge=10)
    friction_rtol: float = Field(default=1e-3, gt=0)
    violation_tol: float = Field(default=5e-3, ge=0)
    backoff: int = Field(default=3, ge=0)
    polygon_sides: int = Field(default=16, ge=3)
    recheck_allocation: str | None = None
    nodes: int = Field(default=100, ge=3, le=MAX_PLAN_NODES)
    objective: Literal["time", "time+effort", "time+energy", "effort"] = "time"
    weights: dict[str, float] = Field(default_factory=dict)
    duration: float | None = Field(default=None, gt=0)
    # poses: tables by coordinate name, or lists in the machine's order (PoseCoordinates.vector)
    start: Pose | None = None
    goal: Pose | None = None
    via: list[Pose] = Field(default_factory=list)
    jerk: dict[str, float] = Field(default_factory=dict)
    # ocp only (planner.ocp.OcpOptions): the control, the initial guess, the width of
    # the smooth friction sign (m/s) and compiling the derivatives with the C compiler.
    control: Literal["acceleration", "jerk"] | None = None
    warm_start: Literal["auto", "toppra", "polynomial"] = "auto"
    friction_smoothing: float = Field(default=1e-4, gt=0)
    jit: bool = False
    # setpoints.csv on a uniform grid of this step, s (plan --export-step; None: not written)
    export_step: float | None = Field(default=None, gt=0, allow_inf_nan=False)


class MeasuredConfig(_Model):
    """``[verify.measured]``: a measured drive-force log and how to denoise and align it."""

    file: str | None = None
    time_column: str = "t"
    columns: dict[str, str] = Field(default_factory=dict)
    unit: Literal["N", "A"] = "N"
    force_constant: dict[str, float] = Field(default_factory=dict)
    wavelet: str = "sym8"
    level: int | None = Field(default=None, ge=1)
    rule: Literal["universal", "bayes"] = "universal"
    mode: Literal["soft", "hard"] = "soft"
    time_offset: float | None = None
    max_lag: float = Field(default=1.0, gt=0)
    #: Largest accepted max deviation, % of each actuator's peak |model drive| (None: no verdict).
    acceptance_pct: float | None = Field(default=None, gt=0)


class VerifyConfig(_Model):
    """``[verify]``: the forward simulation (MuJoCo) and the measured-log comparison."""

    #: None: the paper's 2x, 4z on a machine that has them, else every actuator held.
    force_controlled: list[str] | None = None
    servo_stiffness: float = Field(default=1e9, gt=0)
    servo_damping: float = Field(default=1.0, gt=0)
    spring_damping: float = Field(default=1.0, gt=0)
    timestep: float | None = Field(default=None, gt=0)
    settle: float = Field(default=0.2, ge=0)
    check_step: bool = False
    exclude_start: float = Field(default=0.0, ge=0)
    measured: MeasuredConfig = Field(default_factory=MeasuredConfig)


class AlignConfig(_Model):
    """``[align]``: laser-tracker points, the target and the accuracy (MODEL.md §9).

    ``nominal`` and ``target`` are CSV files (``point, x, y, z``, m) relative
    to the case file; ``target_pose`` a pose by coordinate name (the machine's
    independent coordinates, or all six) instead of ``target``.
    """

    nominal: str | None = None
    target: str | None = None
    target_pose: dict[str, float] | None = None
    sigma: float = Field(default=5e-5, gt=0)
    outlier_sigma: float = Field(default=3.0, gt=0)
    tolerance: float = Field(default=5e-4, gt=0)


class CaseConfig(_Model):
    """A whole case file."""

    name: str | None = None
    mechanism: MechanismConfig = Field(default_factory=MechanismConfig)
    trajectory: TrajectoryConfig = Field(default_factory=TrajectoryConfig)
    allocation: AllocationConfig = Field(default_factory=AllocationConfig)
    limits: LimitsConfig = Field(default_factory=LimitsConfig)
    dynamics: DynamicsConfig = Field(default_factory=DynamicsConfig)
    path: PathConfig | None = None
    plan: PlanConfig = Field(default_factory=PlanConfig)
    verify: VerifyConfig = Field(default_factory=VerifyConfig)
    align: AlignConfig = Field(default_factory=AlignConfig)


# --------------------------------------------------------------------------- errors


def _unwrap(tp: Any) -> list[Any]:
    """The concrete types inside Optional/Union annotations."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [t for a in typing.get_args(tp) for t in _unwrap(a)]
    return [tp]


def _model_at(root: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The model class that owns the last key of ``loc``, if it is a model."""
    current: Any = root
    for key in loc:
        nxt = None
        for tp in _unwrap(current):
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                if key in tp.model_fields:
                    nxt = tp.model_fields[key].annotation
                    break
            elif typing.get_origin(tp) is dict:
                nxt = typing.get_args(tp)[1]
                break
            elif typing.get_origin(tp) is list and isinstance(key, int):
                nxt = typing.get_args(tp)[0]
                break
        if nxt is None:
            return None
        current = nxt
    for tp in _unwrap(current):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            return tp
    return None


def _dotted(loc: tuple[Any, ...]) -> str:
    """``mechanism.positioners[0].axes[1].mass``: keys dotted, list indices in brackets."""
    out = ""
    for k in loc:
        if k == "per_rod":
            continue
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else str(k))
    return out


def _is_tag(key: Any) -> bool:
    return isinstance(key, str) and ("[" in key or key in ("float", "str", "int", "per_rod"))


def _clean_loc(loc: tuple[Any, ...], data: Any) -> tuple[Any, ...]:
    """The keys of ``loc`` the user wrote.

    pydantic adds union members (``float``, ``list[float]``) and moved keys
    (``per_rod``); they are dropped unless the input has such a key there.
    """
    out = []
    node = data
    for k in loc:
        if isinstance(node, dict) and k in node:
            out.append(k)
            node = node[k]
        elif isinstance(node, list) and isinstance(k, int) and 0 <= k < len(node):
            out.append(k)
            node = node[k]
        elif not _is_tag(k):  # a key the input lacks (a missing field): named, not descended
            out.append(k)
            node = _NO_DATA
    return tuple(out)


_NO_DATA: Any = object()


def error_field(err: Any, data: Any) -> str:
    """The dotted field a pydantic error (of ``exc.errors()``) is about, as the user wrote it."""
    return _dotted(_clean_loc(tuple(err["loc"]), data))


def _message(root: type[BaseModel], err: Any, prefix: str, data: Any = _NO_DATA) -> str:
    loc = _clean_loc(tuple(err["loc"]), data)
    field = prefix + _dotted(loc)
    if len(field) > MAX_ECHO:
        field = f"{field[:MAX_ECHO]}…"
    value = err.get("input")
    if err["type"] == "extra_forbidden" and loc:
        owner = _model_at(root, loc[:-1])
        known = [k for k in owner.model_fields if k != "per_rod"] if owner else []
        hint = ""  # the key exactly, one table down (mass: mechanism.platform.mass), first
        for name in known:
            inner = _model_at(owner, (name,)) if owner else None
            if inner is not None and loc[-1] in inner.model_fields:
                there = ".".join(filter(None, [_dotted(loc[:-1]), name, str(loc[-1])]))
                hint = f"; did you mean {there!r}?"
                break
        hint = hint or did_you_mean(str(loc[-1]), known, _dotted(loc[:-1]))
        allowed = f" (allowed here: {', '.join(known)})" if known else ""
        return f"{field}: unknown key{hint}{allowed}"
    if err["type"] == "missing":  # the input is the table it is missing from: not echoed
        return f"{field}: field required"
    if err["type"] == BLANK:  # says what the field expects; the value, None, is in the words
        return f"{field}: {err['msg']}"
    msg = str(err["msg"]).removeprefix("Value error, ")
    near = ""  # mode = "LHS": did you mean 'lhs'?
    if err["type"] == "literal_error" and isinstance(value, str):
        near = nearest_option(value, str(err.get("ctx", {}).get("expected", "")))
    return f"{field}: {msg[:1].lower()}{msg[1:]}, got {echo(value)}{near}"


def error_lines(
    root: type[BaseModel], exc: ValidationError, data: Any = _NO_DATA, prefix: str = ""
) -> list[str]:
    """One message per problem pydantic found in ``data`` (duplicates dropped).

    At most ``MAX_ERRORS`` lines, the rest counted.
    """
    errors = exc.errors(include_url=False)
    lines = list(dict.fromkeys(_message(root, e, prefix, data) for e in errors))
    if len(lines) > MAX_ERRORS:
        lines = [*lines[:MAX_ERRORS], f"… and {count(len(lines) - MAX_ERRORS, 'more problem')}"]
    return lines


def join_errors(source: str, lines: list[str]) -> str:
    """The lines of a ConfigError, each prefixed by ``source``."""
    return f"{source}: " + f"\n{source}: ".join(lines)


def validate_case(data: dict[str, Any], source: str = "case") -> CaseConfig:
    """Validate a parsed case mapping.

    Raises
    ------
    ConfigError
        One line per problem (every problem at once, at most ``MAX_ERRORS``),
        each naming the dotted field and the value.
    """
    try:
        return CaseConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(join_errors(source, error_lines(CaseConfig, exc, data))) from None


def load_case(path: str | Path) -> CaseConfig:
    """Read and validate a case file.

    A file that sets no value at all (empty, or only comments) validates to
    every default, the built-in paper case: that is said, as it is more
    often a file truncated or saved empty than a wish for the defaults.
    """
    p = Path(path)
    data = read_mapping(p)
    if not data:
        logging.getLogger(__name__).warning(
            "%s sets no value (an empty file, or only comments): every value is the "
            "default, so this is the built-in paper case (Wang, Li, Sun 2023)", p
        )
    return validate_case(data, str(p))
