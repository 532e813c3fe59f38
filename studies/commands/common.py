"""What every command shares: exit codes and loading a case from the command line."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dynamics.newton_euler import InverseDynamicsResult
    from studies.case import Case

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INFEASIBLE = 0, 1, 2, 3


def load_case_arg(case: str | None) -> Case:
    """Load and build the case named on the command line (the built-in one if None).

    Raises
    ------
    ConfigError
        For a missing file or a configuration that fails validation.
    """
    from studies.entry import load_case

    return load_case(case)


def infeasible_exit(result: InverseDynamicsResult, label: str = "") -> int:
    """Print the allocation's note on non-OK samples; exit 3 if there are any, else 0."""
    import sys

    import numpy as np

    from allocation import SampleStatus

    bad = np.flatnonzero(result.status != SampleStatus.OK)
    if bad.size == 0:
        return EXIT_OK
    k = int(bad[0])
    head = f"{label}: " if label else ""
    print(
        f"infeasible: {head}{bad.size} of {result.n} samples not allocated within the limits "
        f"(first: sample {k}, t = {result.t[k]:.6g} s, {result.status[k]}); "
        f"{result.message or 'no allocation meets the bounds there'}",
        file=sys.stderr,
    )
    return EXIT_INFEASIBLE
