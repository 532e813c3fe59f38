"""What every command shares: exit codes and loading a case from the command line."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynamics.limits import Limits
    from dynamics.newton_euler import InverseDynamicsResult
    from studies.case import Case

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INFEASIBLE = 0, 1, 2, 3

#: The allocation strategies' names, for ``--help`` without importing numpy
#: (``allocation.ALLOCATORS``, in its order; a test keeps the two the same).
METHOD_NAMES = ("mp", "wpinv", "dc", "dc-full", "qp", "minmax", "polygon")


def load_case_arg(case: str | None, motion: bool = True) -> Case:
    """Load and build the case named on the command line (the built-in one if None).

    ``motion=False`` leaves its ``[trajectory]`` unbuilt (``plan``).

    Raises
    ------
    ConfigError
        For a missing file or a configuration that fails validation.
    """
    from studies.entry import load_case

    return load_case(case, motion=motion)


@contextmanager
def output_set(out: Path, command: str) -> Iterator[Path]:
    """Stage a command's outputs and swap them into ``out`` as one set (:mod:`studies.outset`).

    ``out`` is checked before the body runs (so a bad ``--out`` fails before
    any computation); the body writes into the yielded staging folder. After
    the swap, files of an earlier run that this run did not write are named.
    A Ctrl-C in the body becomes a KeyboardInterrupt that says ``out`` was
    left as it was (printed by :func:`studies.cli.main`).
    """
    from studies.outset import OutputSet

    outputs = OutputSet(out, command)
    try:
        with outputs as stage:
            yield stage
    except KeyboardInterrupt as exc:
        if str(exc):
            raise
        # The staging folder is gone; a swap cut short is put back by the next run.
        raise KeyboardInterrupt(
            f"nothing of this run was kept; {out} holds what it held before"
        ) from None
    if outputs.removed:
        print(
            f"note: {out}: removed from an earlier run: {', '.join(outputs.removed)}",
            file=sys.stderr,
        )
    if outputs.merged:
        print(
            f"note: {out} holds files posture-align did not write; they were left alone and "
            "the new files written beside them",
            file=sys.stderr,
        )


def case_file_config(case: Case, source: str | None) -> dict[str, Any]:
    """The resolved case (every default filled in) as a case file for ``DIR/case.json``.

    The files it names (:data:`studies.provenance.FILE_FIELDS`), relative to
    the folder of the case file ``source``, are made absolute, so that the
    file loads back from the output folder (``posture-align COMMAND
    DIR/case.json``) and reproduces the run.
    """
    from studies.provenance import resolved_config, with_absolute_files

    return with_absolute_files(
        resolved_config(case), Path(source).parent if source else Path.cwd()
    )


def output_provenance(case: Case, source: str | None) -> dict[str, Any]:
    """``version``, ``config`` and ``resolved`` for an output's JSON, its files absolute.

    :func:`studies.provenance.provenance` with the ``config`` of ``case.json``
    (:func:`case_file_config`): a file the case names (a measured log, a CSV
    trajectory) is named so that a colleague finds it from any folder.
    """
    from studies.provenance import provenance

    return {**provenance(case), "config": case_file_config(case, source)}


def write_case_file(stage: Path, case: Case, source: str | None) -> Path:
    """Write ``stage/case.json`` (:func:`case_file_config`); returns its path."""
    from studies.output import write_json

    path = stage / "case.json"
    write_json(path, case_file_config(case, source))
    return path


def infeasible_exit(
    result: InverseDynamicsResult, label: str = "", limits: Limits | None = None
) -> int:
    """Print the note on non-OK samples (infeasible, exceeds-limits); exit 3 if any, else 0.

    With the ``limits`` the samples were marked against, the note gives the
    worst excess of each actuator beyond them (``worst excess 4z +0.09 N``).
    """
    import numpy as np

    from allocation import SampleStatus

    bad = np.flatnonzero(result.status != SampleStatus.OK)
    if bad.size == 0:
        return EXIT_OK
    k = int(bad[0])
    head = f"{label}: " if label else ""
    beyond = np.flatnonzero(result.status == SampleStatus.EXCEEDS_LIMITS)
    if beyond.size:
        j = int(beyond[0])
        worst = ""
        if limits is not None:
            from studies.limits_check import limits_summary, worst_excess

            worst = worst_excess(limits_summary(result, limits))
        print(
            f"exceeds limits: {head}{beyond.size} of {result.n} samples beyond the [limits] "
            f"(drives or internal force; first: sample {j}, t = {result.t[j]:.6g} s)"
            + (f"; {worst}" if worst else ""),
            file=sys.stderr,
        )
    if beyond.size == bad.size:
        return EXIT_INFEASIBLE
    bad = np.setdiff1d(bad, beyond)
    k = int(bad[0])
    message = result.message or "no allocation meets the bounds there"
    if message.startswith("infeasible at "):  # it gives the count and the first sample
        message = message.removeprefix("infeasible at ")
    else:
        message = (
            f"{bad.size} of {result.n} samples not allocated within the limits "
            f"(first: sample {k}, t = {result.t[k]:.6g} s, {result.status[k]}); {message}"
        )
    print(f"infeasible: {head}{message}", file=sys.stderr)
    return EXIT_INFEASIBLE
