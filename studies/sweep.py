"""Study configuration: a base case, analyses, and a sweep over dotted config paths.

Every swept case is validated (and built) before anything runs, so a bad
dotted path or value is reported at once, naming it; every problem of the
file is reported together. The number of cases is counted (and capped at
``MAX_CASES``) before any is materialised. The study's digest covers the
content of every file its cases read and the tool version, so a resumed
study never mixes results computed from other inputs.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import logging
import math
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from posture_align.errors import ConfigError
from posture_align.version import version
from studies.config import (
    MAX_ECHO,
    MAX_ERRORS,
    SAFE_NAME,
    SAFE_NAME_RULE,
    CaseConfig,
    echo,
    error_lines,
    join_errors,
    read_mapping,
    validate_case,
)
from studies.config import POLYGON_RULES as POLYGON_RULES  # re-exported
from studies.sampling import (
    SAMPLING_MODES,
    Distribution,
    SamplingPlan,
    flat_values,
    sampling_plan,
    sweep_entries,
    sweep_table_problems,
    zip_length_problem,
)
from studies.series_select import analysis_columns, check_patterns, check_setting
from studies.study_digest import study_digest
from studies.sweep_checks import (
    case_problem,
    check_allocations,
    choice_problems,
    draw_problems,
    not_a_case_file,
    overridden_paths,
)
from studies.sweep_paths import overlapping_paths
from studies.sweep_paths import set_path as set_path  # re-exported
from studies.wording import count

log = logging.getLogger(__name__)

#: Most cases one study may expand to (counted before any case is built).
MAX_CASES = 10_000
#: A study file without ``[[analyses]]``: what the table looks like.
NO_ANALYSES = (
    "analyses: missing: a study needs at least one [[analyses]] table, e.g. "
    '[[analyses]] kind = "inverse-dynamics" allocations = ["dc", "mp"] (docs/study.md)'
)
_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class StudyHeader(BaseModel):
    """``[study]``."""

    model_config = _STRICT
    name: str = "study"
    base: str | None = None
    description: str = ""
    #: The time series stored: ``"all"``, ``"none"`` or names / glob patterns
    #: (:mod:`studies.series_select`).
    series: str | list[str] = "all"

    @field_validator("series", mode="before")
    @classmethod
    def _series(cls, value: Any) -> str | list[str]:
        return check_setting(value)


class AnalysisConfig(BaseModel):
    """One ``[[analyses]]`` entry."""

    model_config = _STRICT
    kind: Literal["inverse-dynamics", "compare", "plan"]
    allocations: list[str] | None = None
    method: Literal["toppra", "ocp"] | None = None
    label: str | None = None

    @field_validator("label")
    @classmethod
    def _plain_label(cls, value: str | None) -> str | None:
        # the label names the Parquet files of the analysis: it must stay one file name
        if value is not None and (not SAFE_NAME.fullmatch(value) or ".." in value):
            raise ValueError(SAFE_NAME_RULE)
        return value


class SweepConfig(BaseModel):
    """``[sweep]``: ``mode``, dotted paths mapped to value lists or distributions.

    ``samples`` and ``seed`` go with the sampling modes (:mod:`studies.sampling`).
    """

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)
    mode: Literal["grid", "zip", "random", "sobol", "lhs"] = "grid"
    samples: int | None = Field(default=None, ge=1, le=MAX_CASES)
    seed: int | None = Field(default=None, ge=0)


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
        Summary column → value: each swept dotted path, a list value one column
        per element (``path[0]``, :func:`studies.sampling.flat_columns`); in a
        sampling study also ``sample``, the index of the draw (the same draws at
        every grid point).
    data : dict
        The case configuration with the values applied (validated).
    limits : dict
        The case's resolved limits: ``drive`` (actuator → [low, high], N) and
        ``internal_force`` (N); for the report's limit lines.
    inputs : tuple of str
        The files the case is built from, as named (``study.base``, those it
        reads): the keys of :attr:`Study.inputs` its results depend on.
    """

    index: int
    case_id: str
    values: dict[str, Any]
    data: dict[str, Any]
    limits: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[str, ...] = ()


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
        The summary columns of the swept values, in file order: each dotted
        path, or one column per element of a list value (``path[0]`` …), and
        ``sample`` in a sampling study.
    cases : list of CaseSpec
        Every case, in expansion order.
    source : dict
        The study file as read (echoed in the report).
    base_dir : pathlib.Path
        Directory relative paths in the base case resolve against.
    digest : str
        Hash of everything that determines the results (for resuming): the
        analyses, every case mapping, the content of every file the cases
        read and the tool version.
    inputs : dict
        Each file the cases read (as named in the configuration) → the
        SHA-256 of its content; recorded in ``study.json`` so that a resume
        with a changed file names it.
    version : str
        The posture-align version that computes the results.
    sampling : SamplingPlan or None
        The draws of a sampling study (mode ``random``, ``sobol``, ``lhs``).
    sampled : list of str
        The summary columns of the sampled inputs (a subset of ``paths``).
    series : str or list of str
        The time series its rows store: ``"all"``, ``"none"`` or column
        names and glob patterns (``[study] series``, :mod:`studies.series_select`).
    notes : list of str
        What loading its cases warned about (:func:`studies.sanity.noted`).
    """

    name: str
    analyses: list[AnalysisConfig]
    paths: list[str]
    cases: list[CaseSpec]
    source: dict[str, Any]
    base_dir: Path
    digest: str
    inputs: dict[str, str] = field(default_factory=dict)
    version: str = ""
    sampling: SamplingPlan | None = None
    sampled: list[str] = field(default_factory=list)
    series: str | list[str] = "all"
    notes: list[str] = field(default_factory=list)


def count_cases(mode: str, values: dict[str, list[Any]]) -> int:
    """How many cases :func:`expand` gives, without expanding (0 for unequal zip lists)."""
    lengths = [len(v) for v in values.values()]
    if not lengths:
        return 1
    if mode == "zip":
        return lengths[0] if len(set(lengths)) == 1 else 0
    return math.prod(lengths)


def expand(mode: str, values: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The swept combinations: the Cartesian product (``grid``) or element-wise (``zip``).

    Raises
    ------
    ConfigError
        For zip lists of unequal length, or more than ``MAX_CASES`` combinations
        (counted before any is built).
    """
    paths = list(values)
    if not paths:
        return [{}]
    unequal = zip_length_problem(values) if mode == "zip" else None
    if unequal:
        raise ConfigError(unequal)
    n = count_cases(mode, values)
    if n > MAX_CASES:
        detail = " × ".join(str(len(v)) for v in values.values())
        raise ConfigError(
            f"sweep: {n} cases ({detail}, mode {mode!r}); a study has at most {MAX_CASES} "
            "cases: split it into several studies"
        )
    combos: Iterable[tuple[Any, ...]]
    if mode == "zip":
        combos = zip(*values.values(), strict=True)
    else:
        combos = itertools.product(*values.values())
    return [dict(zip(paths, c, strict=True)) for c in combos]


def _sweep_values(
    sweep: SweepConfig,
) -> tuple[dict[str, list[Any]], list[Distribution], list[str]]:
    """The swept paths' value lists, the sampled paths' distributions, and the problems."""
    return sweep_entries(sweep.mode, sweep.model_extra or {}, sweep.samples, sweep.seed)


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _case_inputs(
    cfg: CaseConfig, base_dir: Path, analyses: list[AnalysisConfig]
) -> dict[str, Path]:
    """The files a case reads, as named in its configuration → where they are.

    The CSV trajectory (unless only plans run: they do not read it) is relative to the base
    case's folder; a measured log, which no analysis reads, counts when found there or as named.
    """
    from studies.analyses import runs_motion

    out = {}
    if runs_motion(analyses) and cfg.trajectory.kind == "csv" and cfg.trajectory.file:
        p = Path(cfg.trajectory.file)
        out[cfg.trajectory.file] = p if p.is_absolute() else base_dir / p
    if cfg.verify.measured.file is not None:
        p = Path(cfg.verify.measured.file)
        found = [q for q in (base_dir / p, p) if q.is_file()]
        if found:
            out[cfg.verify.measured.file] = found[0]
    return out


def _digest_inputs(files: dict[str, Path]) -> tuple[dict[str, str], list[str]]:
    digests, errors = {}, []
    for name, where in sorted(files.items()):
        try:
            digests[name] = _file_digest(where)
        except OSError as exc:
            errors.append(f"{name}: cannot read: {exc.strerror or exc}")
    return digests, errors


#: ``progress(name, checked, cases)`` of :func:`load_study`.
Checking = Callable[[str, int, int], None]
#: Cases validated between two calls of a ``progress`` callback.
CHECK_STEP = 500


def load_study(path: str | Path, progress: Checking | None = None) -> Study:
    """Read, expand and validate a study file; every case is validated before returning.

    Every problem found is reported together: the study file's fields, the
    base case, the analyses, and (for up to ``MAX_ERRORS`` lines) the swept
    cases that are invalid; a problem of every case once (``sweep (every
    case): …``), a sampled path whose draws its field cannot take (a wrong
    length or type) once, naming the path and the distribution.

    Parameters
    ----------
    path : str or Path
        The study file.
    progress : callable, optional
        ``progress(name, checked, cases)``: called once the number of cases
        is known, before they are drawn and validated (``checked`` 0), then
        every :data:`CHECK_STEP` cases validated and at the end.

    Raises
    ------
    ConfigError
        Naming the study field, or the swept dotted path and value that make a
        case invalid; for more than ``MAX_CASES`` cases.
    """
    from dataclasses import replace

    from studies.sanity import forget, noted

    forget()  # each study says its own load-time notes, and keeps them for its report
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        study = _load_study(Path(path), progress or (lambda name, checked, cases: None))
    study = replace(study, notes=noted())
    for w in caught:
        log.info("%s: %s (while loading the study)", w.category.__name__, w.message)
    return study


def _load_study(path: Path, progress: Checking) -> Study:
    source = read_mapping(path)
    not_a_case_file(path, source)
    errors: list[str] = []
    sf: StudyFile | None = None
    try:
        sf = StudyFile.model_validate(source)
    except ValidationError as exc:
        lines = error_lines(StudyFile, exc, source)
        errors += [NO_ANALYSES if line == "analyses: field required" else line for line in lines]
    # the base, read even when other study fields are wrong, so its problems show too
    header = source.get("study")
    header = header if isinstance(header, dict) else {}
    base_name = header.get("base") if isinstance(header.get("base"), str) else None
    inline = source.get("base")
    # absolute: a worker of a remote scheduler reads the files from a folder of its own
    base_dir = path.absolute().parent
    files: dict[str, Path] = {}
    base: dict[str, Any] | None = None
    if base_name is not None and inline is not None:
        errors.append("study.base and an inline [base] table are both given")
    elif base_name is not None:
        base_path = Path(base_name)
        base_path = base_path if base_path.is_absolute() else base_dir / base_path
        base_dir = base_path.parent
        files[base_name] = base_path
        try:
            base = read_mapping(base_path)
        except ConfigError as exc:
            errors.append(f"study.base: {exc}")
    elif isinstance(inline, dict):
        base = inline
    elif inline is None:
        base = {}
    base_ok = False
    if base is not None:
        try:
            validate_case(base, "base")
            base_ok = True
        except ConfigError as exc:
            errors += str(exc).splitlines()
    values: dict[str, list[Any]] = {}
    dists: list[Distribution] = []
    if sf is not None:
        values, dists, sweep_errors = _sweep_values(sf.sweep)
        swept = {*values, *(d.path for d in dists)}
        errors += sweep_errors
        tables = [
            p
            for p, listed in values.items()
            if listed and all(isinstance(v, dict) for v in listed)
        ]
        tables += [
            d.path
            for d in dists
            if d.kind == "choice" and all(isinstance(v, dict) for v in d.choices)
        ]
        errors += overlapping_paths((p for p in sf.sweep.model_extra or {} if p in swept), tables)
        errors += check_allocations(sf.analyses)
        errors += overridden_paths(sorted(swept), sf.analyses)
        # a method inside a table swept whole ("allocation" = [{ method = "qp" }]) too
        listed_of = {**values, **{d.path: d.choices for d in dists if d.kind == "choice"}}
        inside = {f"{p}.{k}": p for p in tables for v in listed_of[p] for k in v}
        for line in overridden_paths(sorted(set(inside) - swept), sf.analyses):
            key = line.split(":", 1)[0].removeprefix("sweep.")
            field = key.removeprefix(inside[key] + ".")
            errors.append(f"sweep.{inside[key]} (its {field}){line.removeprefix('sweep.' + key)}")
    else:  # the paths' problems are listed with those of the settings (samples = 0)
        errors += sweep_table_problems(source.get("sweep"))
    if sf is not None and base is not None and base_ok and errors:
        # a problem of the sweep itself is said before thousands of cases are expanded,
        # with what setting each path's first value in the base case says
        for p, listed in values.items():
            try:
                set_path(copy.deepcopy(base), p, listed[0])
            except ConfigError as exc:
                errors.append(str(exc))
            except (IndexError, TypeError):
                pass  # an empty or malformed list: already said
        raise ConfigError(join_errors(str(path), _capped(errors)))
    if sf is None or base is None or not base_ok:
        raise ConfigError(join_errors(str(path), _capped(errors)))
    plan: SamplingPlan | None = None
    try:
        if sf.sweep.mode in SAMPLING_MODES:
            plan = sampling_plan(sf.sweep.mode, sf.sweep.samples or 1, sf.sweep.seed, dists)
            plan.check_count(count_cases("grid", values), MAX_CASES)
            combos = expand("grid", values)
        else:
            combos = expand(sf.sweep.mode, values)
    except ConfigError as exc:
        raise ConfigError(join_errors(str(path), _capped([*errors, str(exc)]))) from None
    n_cases = len(combos) * (plan.samples if plan is not None else 1)
    progress(sf.study.name, 0, n_cases)
    keyed = plan.combine(combos) if plan is not None else [(c, c, "") for c in combos]
    if plan is not None and keyed:  # a draw its field cannot take is said once, not per draw
        first = copy.deepcopy(base)
        try:
            for p, v in keyed[0][0].items():
                set_path(first, p, v)
            errors += draw_problems(first, plan.distributions)
            errors += choice_problems(first, plan.distributions)
        except ConfigError:
            pass  # the case's own check says it
        if errors:
            raise ConfigError(join_errors(str(path), _capped(errors)))
    cases = []
    case_errors: dict[str, list[str]] = {}  # problem → the cases that have it
    drawn = plan.distributions if plan is not None else []
    pick = isinstance(sf.study.series, list)  # the series columns are checked against the cases'
    known: dict[str, list[str]] = {}
    for i, (combo, shown, key) in enumerate(keyed):
        data = copy.deepcopy(base)
        label = ", ".join(f"{_short(p)} = {echo(v)}" for p, v in combo.items()) or "the base case"
        limits: dict[str, Any] = {}
        read: dict[str, Path] = {}
        try:
            for p, v in combo.items():
                set_path(data, p, v)
            cfg = validate_case(data, "\0")
            limits = _build(cfg, base_dir, i, sf.analyses, known if pick else None)
            read = _case_inputs(cfg, base_dir, sf.analyses)
            files.update(read)
        except ConfigError as exc:
            for line in str(exc).splitlines():
                problem = case_problem(line.removeprefix("\0: "), combo, drawn)
                case_errors.setdefault(problem, []).append(label)
            if len(case_errors) > MAX_ERRORS:
                break
        case_id = f"case-{i:04d}" + (f"-{key}" if key else "")
        built_from = (*([base_name] if base_name is not None else []), *read)
        cases.append(CaseSpec(i, case_id, flat_values(shown), data, limits, built_from))
        if (i + 1) % CHECK_STEP == 0:
            progress(sf.study.name, i + 1, n_cases)
    progress(sf.study.name, len(cases), n_cases)
    for problem, labels in case_errors.items():
        if len(labels) == len(keyed) > 1:
            errors.append(f"sweep (every case): {problem}")
        else:
            more = f" and {count(len(labels) - 1, 'other case')}" if len(labels) > 1 else ""
            errors.append(f"sweep ({labels[0]}{more}): {problem}")
    if not errors:
        errors += check_patterns(sf.study.series, known)
    if errors:
        raise ConfigError(join_errors(str(path), _capped(errors)))
    inputs, input_errors = _digest_inputs(files)
    if input_errors:
        raise ConfigError(join_errors(str(path), input_errors))
    tool_version = version()
    columns = list(dict.fromkeys(k for c in cases for k in c.values))
    sampled = [c for c in columns if plan is not None and plan.samples_column(c)]
    dumped = [a.model_dump() for a in sf.analyses]
    cased = [c.data for c in cases]
    digest = study_digest(dumped, cased, inputs, tool_version, sf.study.series)
    return Study(
        sf.study.name,
        sf.analyses,
        columns if cases else list(values),
        cases,
        source,
        base_dir,
        digest,
        inputs,
        tool_version,
        plan,
        sampled,
        sf.study.series,
    )


def _short(name: str) -> str:
    """A user-written path cut to ``MAX_ECHO`` characters for a message."""
    return name if len(name) <= MAX_ECHO else f"{name[:MAX_ECHO]}…"


def _capped(lines: list[str]) -> list[str]:
    if len(lines) > MAX_ERRORS:
        return [*lines[:MAX_ERRORS], f"… and {count(len(lines) - MAX_ERRORS, 'more problem')}"]
    return lines


def _build(
    cfg: CaseConfig,
    base_dir: Path,
    index: int,
    analyses: list[AnalysisConfig],
    known: dict[str, list[str]] | None = None,
) -> dict[str, Any]:
    """Build the case, and the planning problem of each plan analysis, without running them.

    Returns the case's resolved limits (:attr:`CaseSpec.limits`). ``known``,
    when given, gains the series columns each analysis would store for this
    case (:func:`studies.series_select.analysis_columns`).
    """
    from dataclasses import replace

    from studies.analyses import runs_motion
    from studies.case import build_case
    from studies.layout_overrides import note_replaced
    from studies.sanity import note_case, note_limits, note_suspicious

    note_replaced(cfg.mechanism)  # said here, at load, once; not again in the workers
    # plans only never run [trajectory]; a CSV motion is compared with case 0's machine only
    case = build_case(cfg, base_dir, f"case-{index:04d}", runs_motion(analyses), not index)
    note_suspicious(case.mechanism)
    note_case(case.notes)
    note_limits(case.limits, case.mechanism.joint_names, case.mechanism.actuator_names)
    for k, a in enumerate(analyses):
        if a.kind != "plan" and case.motion is None:  # run on the case's motion: it needs one
            try:
                _ = case.trajectory  # raises, naming what [trajectory] to give
            except ConfigError as exc:
                raise ConfigError(f"analyses[{k}] ({a.kind}): {exc}") from None
    if known is not None:
        from studies.analyses import analysis_labels

        dumped = [a.model_dump() for a in analyses]
        columns = analysis_columns(case.mechanism, dumped, analysis_labels(dumped))
        for label, cols in columns.items():
            known[label] = list(dict.fromkeys([*known.get(label, []), *cols]))
    limits = {
        "drive": {
            name: [float(lo), float(hi)]
            for name, (lo, hi) in zip(
                case.mechanism.actuator_names, case.limits.drive, strict=True
            )
        },
        "internal_force": float(case.limits.internal_force),
    }
    for k, a in enumerate(analyses):
        if a.kind != "plan" or a.method is None:
            continue
        for allocation in a.allocations or [cfg.plan.allocation]:
            plan = cfg.plan.model_copy(update={"method": a.method, "allocation": allocation})
            planned = replace(case, config=cfg.model_copy(update={"plan": plan}))
            try:
                _plan_problem(planned)
            except ConfigError as exc:
                raise ConfigError(f"analyses[{k}] ({a.method}, {allocation}): {exc}") from None
    return limits


def _plan_problem(case: Any) -> None:
    """Build (not solve) the planning problem of a case: its [path] and [plan] checked."""
    from studies.planning import build_plan_problem

    build_plan_problem(case)
