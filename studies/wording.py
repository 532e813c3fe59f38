"""Words of the messages the studies print: a count with its noun in the right number."""

from __future__ import annotations

__all__ = ["count", "verb"]


def count(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and its noun, singular for exactly one: ``1 case``, ``3 cases``, ``0 cases``.

    Parameters
    ----------
    n : int
        How many.
    noun : str
        The singular (``"case"``, ``"other case"``).
    plural : str, optional
        The plural when it is not the singular + ``s`` (``"analyses"``).
    """
    return f"{n} {noun if n == 1 else plural or noun + 's'}"


def verb(n: int, singular: str, plural: str) -> str:
    """The verb that agrees with ``n`` of something: ``singular`` for exactly one.

    Parameters
    ----------
    n : int
        How many.
    singular, plural : str
        The verb's two forms (``"exceeds"``, ``"exceed"``; ``"has"``, ``"have"``).
    """
    return singular if n == 1 else plural


def samples_exceed_limits(n: int) -> str:
    """The note of ``n`` samples beyond the [limits]: ``1 sample exceeds the [limits] …``."""
    exceed = verb(n, "exceeds", "exceed")
    return f"{count(n, 'sample')} {exceed} the [limits] (drives or internal force)"
