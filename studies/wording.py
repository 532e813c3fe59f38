"""Words of the messages the studies print: a count with its noun in the right number, hints."""

from __future__ import annotations

import difflib

from studies.config_file import MAX_ECHO

__all__ = ["count", "did_you_mean", "nearest_option", "verb"]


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


def nearest_option(value: str, expected: str) -> str:
    """``; did you mean 'lhs'?`` for a word that is one of ``expected``'s but for case or a slip.

    Parameters
    ----------
    value : str
        The word given (``"LHS"``, ``"sobel"``).
    expected : str
        The options as pydantic lists them (``"'grid', 'zip', 'random', 'sobol' or 'lhs'"``).

    Returns
    -------
    str
        The hint, or ``""`` when no option is near.
    """
    import re

    options = re.findall(r"'([^']*)'", expected)
    near = [o for o in options if o.lower() == value.strip().lower()]
    near = near or difflib.get_close_matches(value.lower(), options, n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


def did_you_mean(name: str, known: list[str] | tuple[str, ...], where: str = "") -> str:
    """The near-miss hint of an unknown key: ``"; did you mean 'where.key'?"``, or ``""``.

    Parameters
    ----------
    name : str
        The key as written (cut to ``MAX_ECHO`` characters before comparing).
    known : sequence of str
        The keys allowed there.
    where : str, optional
        The dotted table the key is in (``"mechanism.platform"``), prefixed to the suggestion.
    """
    near = difflib.get_close_matches(name[:MAX_ECHO], known, n=1, cutoff=0.6)
    if not near:
        return ""
    return f"; did you mean {'.'.join([where, near[0]] if where else [near[0]])!r}?"
