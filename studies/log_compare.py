"""A case's model against a measured drive log: reading the log as the case says, comparing.

The ``verify --measured`` command and the API's :func:`compare_log` share these
steps: the log is read with the case's ``[verify.measured]`` keys (columns,
unit, force constants), its denoising checked before anything runs, the model
(the case with friction, the allocation compared) computed and the two
compared (:func:`verification.align.compare_measured`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynamics.newton_euler import InverseDynamicsResult
    from studies.case import Case
    from verification.align import MeasuredComparison

__all__ = ["CaseLog", "compare_case_log", "compare_log", "read_case_log"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CaseLog:
    """A measured log read with a case's keys, and its denoising checked.

    Attributes
    ----------
    path : Path
        The log file.
    log : MeasuredLog
        Its times (n,), s, and drives (n, k), N, in the machine's actuator order.
    denoise : DenoiseOptions
        The denoising, its level resolved for the log's length.
    config : MeasuredConfig
        The ``[verify.measured]`` keys used (with any override).
    """

    path: Path
    log: Any
    denoise: Any
    config: Any


def read_case_log(
    case: Case, path: str | PathLike[str], wavelet: str | None = None, level: int | None = None
) -> CaseLog:
    """Read ``path`` as the case's ``[verify.measured]`` says; ``wavelet``/``level`` override.

    Raises
    ------
    ConfigError
        For a bad key (a force constant of no actuator of the machine), or a
        log file the reader refuses (naming file, line and column).
    """
    from verification.denoise import DenoiseOptions
    from verification.measured import read_log

    mcfg = case.config.verify.measured
    if wavelet is not None:
        mcfg = mcfg.model_copy(update={"wavelet": wavelet})
    if level is not None:
        mcfg = mcfg.model_copy(update={"level": level})
    _check_force_constants(mcfg, case.mechanism.actuator_names)
    measured = read_log(
        Path(path),
        case.mechanism.actuator_names,
        time_column=mcfg.time_column,
        columns=mcfg.columns or None,
        unit=mcfg.unit,
        force_constant=mcfg.force_constant or None,
    )
    denoise = DenoiseOptions(
        wavelet=mcfg.wavelet, level=mcfg.level, rule=mcfg.rule, mode=mcfg.mode
    )
    denoise.validate("verify.measured")
    denoise.resolve_level(measured.n, "verify.measured")
    return CaseLog(path=Path(path), log=measured, denoise=denoise, config=mcfg)


def _check_force_constants(mcfg: Any, actuators: tuple[str, ...]) -> None:
    """Refuse a force constant of no actuator of the machine; say those a log in N ignores."""
    from posture_align.errors import ConfigError

    unknown = [name for name in mcfg.force_constant if name not in actuators]
    if unknown:
        raise ConfigError(
            f"verify.measured.force_constant.{unknown[0]}: {unknown[0]!r} is not an actuator "
            f"of this machine; expected one of {', '.join(actuators)}"
        )
    if mcfg.force_constant and mcfg.unit == "N":
        log.warning(
            "verify.measured.force_constant is given but unit = 'N': the log is read as "
            "forces in N and the force constants are not used (set unit = 'A' for currents)"
        )


def compare_case_log(
    case: Case, given: CaseLog, method: str
) -> tuple[InverseDynamicsResult, MeasuredComparison]:
    """The model of ``case`` with allocation ``method`` (friction on) and its comparison."""
    from studies.case import allocation_options
    from studies.run import run_inverse_dynamics
    from verification.align import compare_measured

    model_case = replace(
        case, method=method, options=allocation_options(case.config, case.limits, method)
    )
    model = run_inverse_dynamics(model_case)
    cmp = compare_measured(
        given.log,
        model.t,
        model.drive,
        denoise=given.denoise,
        time_offset=given.config.time_offset,
        max_lag=given.config.max_lag,
    )
    return model, cmp


def compare_log(
    case: Case, path: str | PathLike[str] | None = None, method: str | None = None
) -> MeasuredComparison:
    """Compare a measured drive log with the case's model, as ``verify --measured`` does.

    Parameters
    ----------
    case : Case
        The case (:func:`studies.entry.load_case`); its ``[verify.measured]``
        keys say how to read, denoise and align the log.
    path : path-like, optional
        The log (CSV, a time column and one per actuator); default
        ``[verify.measured] file``, taken as it is written (relative to the
        current folder, not to the case file's: give ``path`` for a case
        loaded from elsewhere).
    method : str, optional
        The allocation of the model; default the case's ``[allocation] method``.

    Returns
    -------
    MeasuredComparison
        The lag, the compared series (N) and the deviations per actuator, the
        channels that do not follow their model drive (``suspect``) and the
        notes; ``summary()`` gives the report's figures.

    Raises
    ------
    ConfigError
        For a missing log, a bad key or log file, or a log the lag cannot be
        found for (naming what to set).
    """
    from posture_align.errors import ConfigError

    given = path if path is not None else case.config.verify.measured.file
    if given is None:
        raise ConfigError(
            "verify.measured.file: no log given; expected a path (or the file key of "
            "[verify.measured])"
        )
    return compare_case_log(case, read_case_log(case, given), method or case.method)[1]
