"""Library entry points that the command line and the Python API share.

Each takes what a user names (a case file, a study file, an output folder) and
returns a result object; none prints or exits. The command modules of
:mod:`studies.commands` format these results for the terminal.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from posture_align.errors import ConfigError

if TYPE_CHECKING:
    from studies.case import Case
    from studies.sweep import Study
    from verification.options import SimulationOptions
    from verification.verify import SimulationVerification

__all__ = [
    "SERVO_MODES",
    "StudyOutcome",
    "builtin_case_path",
    "example_study_path",
    "example_studies",
    "load_case",
    "resolve_study",
    "run_study",
    "simulation_options",
    "verify_case",
    "with_method",
]

#: ``--mode`` of ``verify`` → the force-controlled actuators.
SERVO_MODES: dict[str, tuple[str, ...]] = {"paper": ("2x", "4z"), "position": ()}
#: The actuators of the paper's machine, on which ``[verify]`` defaults to its servo modes.
PAPER_ACTUATORS = ("1z", "2x", "2z", "3z", "4z")


def builtin_case_path() -> Path:
    """The built-in paper case shipped with the package."""
    return Path(str(resources.files("studies") / "examples" / "paper.toml"))


def load_case(path: str | os.PathLike[str] | None = None, *, motion: bool = True) -> Case:
    """Read, validate and build a case file (TOML or YAML), as the command line does.

    Parameters
    ----------
    path : path-like, optional
        The case file; None loads the built-in paper case.
    motion : bool, optional
        Build its ``[trajectory]`` (default); False leaves it unread, as
        ``plan`` does (:func:`studies.case.build_case`).

    Returns
    -------
    Case
        The machine, trajectory, allocation, limits and the validated config.

    Raises
    ------
    ConfigError
        For a missing file or a configuration that fails validation or does
        not build (a trajectory the machine cannot follow), naming the file
        and the field.
    """
    from posture_align.errors import ConfigError
    from studies.case import build_case
    from studies.config import load_case as load_config
    from studies.layout_overrides import note_replaced
    from studies.sanity import note_case, note_limits, note_suspicious

    file = resolve_case(path) if path is not None else builtin_case_path()
    config = load_config(file)
    note_replaced(config.mechanism)  # a layout value an override table replaces is said
    try:
        case = build_case(config, base_dir=file.parent, name=file.stem, motion=motion)
    except ConfigError as exc:  # named by its file, as a validation error is, line by line
        if path is not None and exc.args:
            lines = str(exc.args[0]).split("\n")
            exc.args = (
                "\n".join(ln if ln.startswith(f"{file}: ") else f"{file}: {ln}" for ln in lines),
                *exc.args[1:],
            )
        raise
    note_suspicious(case.mechanism)  # a value that looks like a slip of units is said
    note_case(case.notes)  # and what the case's motion file tells
    note_limits(case.limits, case.mechanism.joint_names, case.mechanism.actuator_names)
    return case


def with_method(case: Case, method: str) -> Case:
    """The case with another allocation method, its options read from the case's config.

    Parameters
    ----------
    case : Case
        A loaded case.
    method : str
        A registered allocation method, ``polygon:<rule>`` naming the polygon's
        rule (as ``compare --methods`` and a study's ``allocations``); its
        backend is not imported here.

    Returns
    -------
    Case
        A copy with ``method`` and that method's typed options (the case's
        limits and the ``[allocation]`` keys it reads, the rule given).

    Raises
    ------
    ConfigError
        For an unknown method (listing the known ones), an unknown rule, or
        options it cannot read.
    """
    from dataclasses import replace

    from studies.allocation_keys import method_and_rule
    from studies.case import allocation_options

    name, rule = method_and_rule(method, "allocation.method")
    # The config records the method too, so that its provenance (summary.json's
    # config, case.json) reproduces the run it describes.
    update: dict[str, Any] = {"method": name} | ({} if rule is None else {"rule": rule})
    allocation = case.config.allocation.model_copy(update=update)
    config = case.config.model_copy(update={"allocation": allocation})
    return replace(
        case,
        method=name,
        # the case's own [allocation] decides which keys go to the method (allocation_keys)
        options=allocation_options(
            case.config, case.limits, name, **({} if rule is None else {"rule": rule})
        ),
        config=config,
    )


def example_cases() -> list[str]:
    """Names of the shipped example cases (``studies/examples/<name>.toml``, not the studies)."""
    folder = Path(str(resources.files("studies") / "examples"))
    return sorted(p.stem for p in folder.glob("*.toml") if not p.stem.startswith("study_"))


def resolve_case(arg: str | os.PathLike[str]) -> Path:
    """A case file path, or the name of a shipped example case (``plan``, ``3ppps``, ``tight``).

    A file of that name comes first; a name that is neither is refused, listing the
    examples (a path that names no file is refused by the reader, naming it).

    Raises
    ------
    ConfigError
        For a bare name (no folder, no suffix) that is no file and no example.
    """
    from difflib import get_close_matches

    path = Path(arg)
    if path.is_file() or len(path.parts) > 1:
        return path
    if path.suffix:
        shipped = Path(str(resources.files("studies") / "examples" / path.name))
        if shipped.is_file() and not path.exists():  # the example's file name, typed here
            if path.stem.startswith("study_"):  # a study: posture-align study <name>
                hint = f"a study, run as: posture-align study {path.stem[6:]}"
            else:
                hint = f"given by its name alone: {path.stem!r}"
            raise ConfigError(
                f"{arg}: no such file here; the shipped example of that name is {hint}"
            )
        return path
    example = Path(str(resources.files("studies") / "examples" / f"{path.name}.toml"))
    if example.is_file() and not path.name.startswith("study_"):
        return example  # a folder of that name (an output folder, --out plan) is no case
    if path.exists():
        return path  # a folder: the reader says so
    names = example_cases()
    near = get_close_matches(str(arg), names, n=1)
    raise ConfigError(
        f"{arg}: no such file, nor a shipped example case"
        + (f" (did you mean {near[0]!r}?)" if near else "")
        + f"; expected a case file (TOML, YAML, JSON) or one of {', '.join(names)}"
    )


def example_study_path(name: str) -> Path | None:
    """The shipped example study called ``name`` (``studies/examples/study_<name>.toml``)."""
    path = Path(str(resources.files("studies") / "examples" / f"study_{name}.toml"))
    return path if path.is_file() else None


def example_studies() -> list[str]:
    """Names of the shipped example studies."""
    folder = Path(str(resources.files("studies") / "examples"))
    return sorted(p.stem.removeprefix("study_") for p in folder.glob("study_*.toml"))


def resolve_study(arg: str | os.PathLike[str]) -> Path:
    """A study file path, or the name of a shipped example.

    Raises
    ------
    ConfigError
        If ``arg`` is neither a file nor an example's name (listing the examples).
    """
    from difflib import get_close_matches

    path = Path(arg)
    if path.is_file():
        return path
    example = example_study_path(str(arg))
    if example is not None:
        return example
    names = example_studies()
    if path.is_dir():
        raise ConfigError(
            f"{arg}: a folder, not a study file: expected a study file (TOML or YAML) or "
            f"the name of an example ({', '.join(names)})"
        )
    stem = path.stem.removeprefix("study_")
    if len(path.parts) == 1 and path.suffix and stem in names:  # an example's file name
        raise ConfigError(
            f"{arg}: no such study file here; the shipped example study {stem!r} is given "
            f"by its name alone: posture-align study {stem}"
        )
    near = get_close_matches(str(arg), names, n=1)
    raise ConfigError(
        f"{arg}: no such study file, and no example of that name "
        f"(examples: {', '.join(names)})" + (f"; did you mean {near[0]!r}?" if near else "")
    )


@dataclass(frozen=True)
class StudyOutcome:
    """What a finished study run produced.

    Attributes
    ----------
    name : str
        The study's name.
    out : Path
        Its results folder (``summary.csv``, ``report.html``, ``results/``).
    cases : int
        Number of cases in the study.
    ran, skipped : int
        Cases computed in this run, and cases found done from an earlier one.
    rows : list of dict
        Every summary row (case × analysis × method), in case order.
    seconds : float
        Wall time of this run, s.
    """

    name: str
    out: Path
    cases: int
    ran: int
    skipped: int
    rows: list[dict[str, Any]]
    seconds: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows whose computation failed."""
        return [r for r in self.rows if r["status"] == "failed"]

    @property
    def infeasible(self) -> list[dict[str, Any]]:
        """Rows with samples that no allocation holds within the limits, or beyond the limits."""
        return [r for r in self.rows if r["status"] == "infeasible"]

    def __repr__(self) -> str:
        """One line: the name, folder and counts (the rows are in ``rows``, not printed)."""
        return (
            f"StudyOutcome(name={self.name!r}, out={str(self.out)!r}, cases={self.cases}, "
            f"ran={self.ran}, skipped={self.skipped}, rows={len(self.rows)} "
            f"({len(self.infeasible)} infeasible, {len(self.failed)} failed), "
            f"seconds={self.seconds:.3g})"
        )


def run_study(
    study: Study | str | os.PathLike[str],
    out: str | os.PathLike[str],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    connect_timeout: float = 10.0,
    batch: int | None = None,
) -> StudyOutcome:
    """Expand, validate and run (or resume) a study; write ``summary.csv`` and ``report.html``.

    Parameters
    ----------
    study : Study, path-like or str
        A loaded study, a study file, or the name of a shipped example
        (``paper``, ``mass``, …).
    out : path-like
        The results folder; a folder holding this same study is resumed, one
        holding its first samples (fewer ``samples``, mode ``random`` or
        ``sobol``) is extended to it (:mod:`studies.extend`).
    workers : int, optional
        Worker processes (default, and at most: the number of cores).
    scheduler : str, optional
        A Dask scheduler: ``"local"`` or an address.
    progress : bool
        Show a progress bar on stderr.
    connect_timeout : float
        Seconds to wait for the scheduler at an address.
    batch : int, optional
        Cases per worker task; default chosen from the measured time per case.

    Raises
    ------
    ConfigError
        For a bad study file or sweep, naming the field; an ``out`` that is
        not a writable folder; a malformed or unreachable scheduler; a folder
        holding another study or this one computed from other input files, or
        fewer samples of it that cannot be extended (mode ``lhs``, a grid).
    PostureAlignError
        When the summary or the report cannot be written.
    """
    import logging
    import warnings

    from posture_align.errors import PostureAlignError
    from studies.dask_run import check_connect_timeout
    from studies.executor import check_batch, check_scheduler, execute, worker_count
    from studies.extend import extend_folder
    from studies.output import atomic_write_text
    from studies.report import render
    from studies.store import StudyStore, check_out_dir, summary_columns
    from studies.study_extras import extra_report_html
    from studies.sweep import Study, load_study

    n_workers, warning = worker_count(workers)
    if warning and (scheduler is None or scheduler == "local"):  # else the cluster's workers
        logging.getLogger(__name__).warning("%s", warning)
    check_connect_timeout(connect_timeout)
    check_batch(batch)  # every option checked before the folder is touched (an extension)
    if scheduler is not None:
        check_scheduler(scheduler)
    check_out_dir(out)
    # absolute: the workers of a remote scheduler have working folders of their own
    folder = Path(out).absolute()
    spec = study if isinstance(study, Study) else load_study(resolve_study(study))
    sampling = _sampling_settings(spec)
    # a folder holding this study's first samples becomes this study (studies.extend)
    extend_folder(folder, spec, sampling)
    # the top folder this run makes (--out new/a/b: new), and whether a study was there
    made = next((p for p in (*reversed(folder.parents), folder) if not p.exists()), None)
    fresh = not (folder / "study.json").exists()
    # opened here (the executor finds it open) to record, or compare, the sampling settings
    StudyStore(folder).open(
        spec.name,
        spec.digest,
        len(spec.cases),
        spec.inputs,
        spec.version,
        spec.series,
        sampling=sampling,
        source=spec.source,
    )
    start = time.perf_counter()
    try:
        ran, skipped = execute(
            spec, folder, n_workers, scheduler, progress, connect_timeout, batch=batch
        )
    except ConfigError:  # before any case (no scheduler answered): the folder claims nothing
        if fresh:
            _forget_opened(folder, spec, made)
        raise
    seconds = time.perf_counter() - start
    store = StudyStore(folder)
    rows = [row for c in spec.cases for row in store.read_rows(c.case_id)]
    try:
        store.write_summary(rows, spec.paths)
        with warnings.catch_warnings(record=True) as caught:  # matplotlib's, logged
            warnings.simplefilter("always")
            report = render(
                spec.name,
                rows,
                summary_columns(rows, spec.paths),
                spec.paths,
                spec.source,
                seconds,
                extra_report_html(spec, rows),
                study=spec,
            )
        for w in caught:
            logging.getLogger(__name__).info("report: %s: %s", w.category.__name__, w.message)
        atomic_write_text(folder / "report.html", report)
    except OSError as exc:
        raise PostureAlignError(
            f"{folder}: cannot write the summary or the report: {exc}; the cases are saved, "
            "run the same command again to write them"
        ) from None
    return StudyOutcome(spec.name, folder, len(spec.cases), ran, skipped, rows, seconds)


def _forget_opened(folder: Path, study: Study, made: Path | None) -> None:
    """Undo :meth:`StudyStore.open` of a folder that held no study, if no case is saved.

    A run that stops before its first case (a scheduler address that does not
    answer) leaves the folder as it found it, so that it does not hold "a
    different study" against the next run into it. Only the files the opening
    makes are removed (``study.json``, the lock, an empty ledger and an empty
    ``results/``), and the folders this run made (``made``, the top one, and
    those below it down to ``folder``) when they are then empty.
    """
    from studies.ledger import LEDGER, LOCK
    from studies.store import StudyStore

    store = StudyStore(folder)
    if any(store.done(c.case_id) for c in study.cases):
        return
    try:
        for name in ("study.json", LOCK, LEDGER):
            path = folder / name
            if path.is_file() and (name != LEDGER or path.stat().st_size == 0):
                path.unlink()
        ours = [p for p in (folder, *folder.parents) if made in (p, *p.parents)]
        for sub in (folder / "results", *ours):  # the deepest first
            if sub.is_dir() and not any(sub.iterdir()):
                sub.rmdir()
    except OSError:  # pragma: no cover - left as it is: the next run says what it finds
        pass


def _sampling_settings(study: Study) -> dict[str, Any]:
    """The sweep's ``mode``, and a sampling mode's ``seed`` and ``samples`` (for ``study.json``).

    Not part of the digest; recorded so that a refused folder names the setting changed.
    """
    if study.sampling is not None:
        plan = study.sampling
        return {"mode": plan.mode, "seed": plan.seed, "samples": plan.requested}
    sweep = study.source.get("sweep")
    mode = sweep.get("mode", "grid") if isinstance(sweep, dict) else "grid"
    return {"mode": mode}


def simulation_options(
    case: Case,
    mode: str | None = None,
    servo_stiffness: float | None = None,
    timestep: float | None = None,
    progress: bool = False,
) -> SimulationOptions:
    """The simulation settings of a case's ``[verify]`` table, with overrides.

    Parameters
    ----------
    case : Case
        The case.
    mode : {"paper", "position"}, optional
        Servo modes: the paper's (2x, 4z force-controlled) or all positions
        held; None takes ``[verify] force_controlled``.
    servo_stiffness, timestep : float, optional
        Override k_p (N/m) and the integration step (s).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    SimulationOptions
        Servo modes, gains (N/m, N·s/m), the step (s, None: chosen from the
        fastest mode) and the settling time (s), checked against the machine.

    Raises
    ------
    ConfigError
        For an unknown mode, or force-controlled axes that leave the platform
        unheld or name no actuator.
    """
    from verification.options import SimulationOptions

    cfg = case.config.verify
    if mode is not None and mode not in SERVO_MODES:
        raise ConfigError(f"mode: expected one of {', '.join(SERVO_MODES)}, got {mode!r}")
    options = SimulationOptions(
        force_controlled=SERVO_MODES[mode] if mode is not None else _forced(case, cfg),
        servo_stiffness=cfg.servo_stiffness if servo_stiffness is None else servo_stiffness,
        servo_damping=cfg.servo_damping,
        spring_damping=cfg.spring_damping,
        timestep=cfg.timestep if timestep is None else timestep,
        settle=cfg.settle,
        progress=progress,
    )
    options.validate(case.mechanism)
    return options


def _forced(case: Case, cfg: Any) -> tuple[str, ...]:
    """``[verify] force_controlled``, or its default for this machine.

    The default is the paper's set (2x, 4z) on a machine whose actuators are
    the paper's five (1z 2x 2z 3z 4z), and otherwise none: every actuator held
    in position, which holds any platform the machine can hold. (On 4ppps,
    which has a 2x and a 4z among its twelve, the paper's set would leave four
    of its six redundancies to the simulated compliances, unannounced.)
    """
    if cfg.force_controlled is not None:
        return tuple(cfg.force_controlled)
    paper = SERVO_MODES["paper"]
    return paper if set(case.mechanism.actuator_names) == set(PAPER_ACTUATORS) else ()


def verify_case(
    case: Case,
    method: str | None = None,
    options: SimulationOptions | Mapping[str, Any] | None = None,
    check_step: bool | None = None,
) -> SimulationVerification:
    """Simulate a case's trajectory in MuJoCo and compare it with the model.

    Parameters
    ----------
    case : Case
        The case (machine, trajectory, ``[allocation]``, ``[verify]``).
    method : str, optional
        The allocation compared (and set on the force-controlled axes);
        default the case's ``[allocation] method``.
    options : SimulationOptions or mapping, optional
        Simulation settings, or keyword overrides of :func:`simulation_options`
        (``mode``, ``servo_stiffness``, ``timestep``, ``progress``).
    check_step : bool, optional
        Run again at half the step; default ``[verify] check_step``.

    Returns
    -------
    SimulationVerification
        The model, the simulation and their comparison (drives in N, tracking
        in m and rad, internal force in N); ``summary()`` gives the report.

    Raises
    ------
    ConfigError
        For an unknown method or simulation setting (naming it), bad
        ``[verify]`` settings, or a motion that leaves a stroke.
    SolverError
        If MuJoCo reports an unstable or diverging run.
    """
    from studies.case import allocation_options
    from studies.run import check_case_strokes
    from verification.options import SimulationOptions
    from verification.verify import verify_by_simulation

    check_case_strokes(case)
    cfg = case.config.verify
    name = method or case.method
    if not isinstance(options, SimulationOptions):
        given = dict(options or {})
        known = ("mode", "servo_stiffness", "timestep", "progress")
        for key in given:
            if key not in known:
                raise ConfigError(
                    f"verify options: unknown setting {key!r}; known: {', '.join(known)}, "
                    "or pass a SimulationOptions"
                )
        options = simulation_options(case, **given)
    return verify_by_simulation(
        case.mechanism,
        case.trajectory,
        name,
        allocation_options(case.config, case.limits, name),
        options,
        exclude_start=cfg.exclude_start,
        check_step=cfg.check_step if check_step is None else check_step,
    )
