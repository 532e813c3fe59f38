"""Words of the messages the studies print: a count with its noun in the right number."""

from __future__ import annotations

__all__ = ["count"]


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
