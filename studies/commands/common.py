"""What every command shares: exit codes and loading a case from the command line."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from studies.case import Case

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INFEASIBLE = 0, 1, 2, 3


def builtin_case_path() -> Path:
    """The built-in paper case shipped with the package."""
    return Path(str(resources.files("studies") / "examples" / "paper.toml"))


def load_case_arg(case: str | None) -> Case:
    """Load and build the case named on the command line (the built-in one if None).

    Raises
    ------
    ConfigError
        For a missing file or a configuration that fails validation.
    """
    from studies.case import build_case
    from studies.config import load_case

    path = Path(case) if case else builtin_case_path()
    return build_case(load_case(path), base_dir=path.parent, name=path.stem)
