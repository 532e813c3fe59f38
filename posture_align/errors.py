"""The project's exception hierarchy.

Every error the library raises on purpose derives from :class:`PostureAlignError`,
so the command line can tell a user mistake (exit 2) from an infeasible problem
(exit 3) from a bug (a traceback).
"""

from __future__ import annotations


class PostureAlignError(Exception):
    """Root of every error raised on purpose by posture-align."""


class ConfigError(PostureAlignError, ValueError):
    """Bad user input: a configuration field, a file, an expression.

    The message names the field, the value and what was expected.
    """


class UnreachablePoseError(ConfigError):
    """A pose the closure of the machine cannot reach, at one sample of a motion.

    Attributes
    ----------
    sample : int
        The first sample (0-based) that cannot be reached, so a caller that
        knows the time can name it.
    """

    def __init__(self, message: str, sample: int) -> None:
        super().__init__(message)
        self.sample = sample

    def __reduce__(self) -> tuple[type, tuple[str, int]]:
        # pickled with its sample (a Dask or process-pool worker hands it on)
        return type(self), (str(self.args[0]), self.sample)


class InfeasibleError(PostureAlignError):
    """The problem has no solution within the given limits (exit code 3).

    Attributes
    ----------
    limit : str or None
        The one limit every motion would break, by its case-file path
        (``"limits.drive.2z"``), when the problem knows it: a fixed allocation
        whose drive at rest is outside its bounds somewhere on the path. None
        when no single limit is to blame (or it is not known).
    """

    def __init__(self, message: str, limit: str | None = None) -> None:
        super().__init__(message)
        self.limit = limit

    def __reduce__(self) -> tuple[type, tuple[str, str | None]]:
        return type(self), (str(self.args[0]), self.limit)


class SolverError(PostureAlignError):
    """A numerical solver failed to return a usable solution."""


class UnknownNameError(ConfigError, KeyError):
    """A name a registry does not hold (a method, a planner).

    A :class:`ConfigError` that is also a ``KeyError``, so ``Mapping.get`` understands it.
    """

    def __str__(self) -> str:
        # KeyError would print the message in quotes.
        return str(self.args[0]) if self.args else ""
