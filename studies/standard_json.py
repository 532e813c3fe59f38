"""Standard JSON for every file the tool writes: a non-finite number becomes null, and is said.

Python's :func:`json.dumps` writes ``Infinity``, ``-Infinity`` and ``NaN``,
which no standard JSON reader accepts (``jq``, JavaScript's ``JSON.parse``,
most JSON libraries). A run can give such numbers — a platform mass far beyond
any machine's overflows the forces to inf, and their RMS and the internal
force with them — and its ``summary.json`` must still load. :func:`dumps`
writes every non-finite number as ``null`` and adds, at the top of the
object, :data:`NON_FINITE_KEY`: a note saying why, and each replaced value
by its dotted path with what it was::

    "non_finite": {
      "note": "not finite numbers (an overflow or an undefined result): written as null ...",
      "values": {"rms_drive.1z": "Infinity", "peak_internal_force": "Infinity"}
    }

A key that is not a plain name (letters, digits, ``_``, ``-``) is quoted in
a path: ``done.case-0001[0]."mechanism.platform.mass"``, so that a path names
one value. :func:`loads` reads such a file back with the values restored (the
study's ledger keeps its rows' metrics this way, ``inf`` included, which its
``summary.csv`` and report verdicts need); any other standard reader sees
null.

An object with no such number is written as :func:`json.dumps` writes it,
without that key; anything else that is not JSON is refused as
:func:`json.dumps` refuses it (``allow_nan=False``, so a non-finite number
can never slip through).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["NON_FINITE_KEY", "NON_FINITE_NOTE", "dumps", "encode", "loads", "without_non_finite"]

#: The key of an object's note on the non-finite numbers written as null.
NON_FINITE_KEY = "non_finite"
#: What that note says.
NON_FINITE_NOTE = (
    "not finite numbers (an overflow or an undefined result): written as null, as standard "
    "JSON has no Infinity or NaN; 'values' gives each by its path and what it was"
)


#: A key written as it is in a path; any other is quoted (JSON string syntax).
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _child(path: str, key: Any) -> str:
    # a key as json writes it: True -> "true", None -> "null", 1.5 -> "1.5"
    text = json.dumps(key) if isinstance(key, bool) or key is None else str(key)
    if not _PLAIN_KEY.fullmatch(text):
        text = json.dumps(text, ensure_ascii=False)
    return f"{path}.{text}" if path else text


def _name(x: float) -> str:
    if math.isnan(x):
        return "NaN"
    return "Infinity" if x > 0 else "-Infinity"


def without_non_finite(value: Any, path: str = "") -> tuple[Any, dict[str, str]]:
    """``value`` with every non-finite number None, and where each was.

    Parameters
    ----------
    value : object
        A JSON-ready value: mappings, lists, tuples, numbers (numpy scalars
        and arrays too, turned into Python ones), strings, None.
    path : str
        The dotted path of ``value`` (``""`` at the top).

    Returns
    -------
    cleaned : object
        A copy with each non-finite float None (tuples and arrays become
        lists); anything else as it was.
    replaced : dict
        Dotted path (``peak_drive.1z``, ``times[3]``, a key other than a plain
        name quoted) → ``"Infinity"``, ``"-Infinity"`` or ``"NaN"``, in the
        order met.
    """
    replaced: dict[str, str] = {}
    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    if isinstance(value, float):
        if math.isfinite(value):
            return value, replaced
        replaced[path or "(value)"] = _name(value)
        return None, replaced
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            out[k], found = without_non_finite(v, _child(path, k))
            replaced.update(found)
        return out, replaced
    if isinstance(value, list | tuple):
        items = []
        for i, v in enumerate(value):
            item, found = without_non_finite(v, f"{path}[{i}]")
            items.append(item)
            replaced.update(found)
        return items, replaced
    return value, replaced


def encode(data: Mapping[str, Any], **kwargs: Any) -> tuple[str, dict[str, str]]:
    """``data`` as standard JSON text (see the module), and the values written as null.

    Parameters
    ----------
    data : mapping
        The object to write; it must not have a key :data:`NON_FINITE_KEY`.
    **kwargs
        Passed on to :func:`json.dumps` (``indent``, ``sort_keys``,
        ``separators``, ``default``); ``allow_nan`` is always False.

    Returns
    -------
    text : str
        The JSON text.
    replaced : dict
        Dotted path → what the value was (:func:`without_non_finite`); empty
        when every number is finite.

    Raises
    ------
    ValueError
        For a ``data`` that already has a key :data:`NON_FINITE_KEY`, or
        (from :func:`json.dumps`) a non-finite number a ``default`` made.
    """
    if NON_FINITE_KEY in data:
        raise ValueError(f"{NON_FINITE_KEY!r}: a key this writer keeps for its own note")
    try:  # the usual case, every number finite: json's own pass, no walk in Python
        return json.dumps(data, allow_nan=False, **{**kwargs, "default": _numbers(kwargs)}), {}
    except ValueError:  # a non-finite number (or what json refuses anyway): the walk below
        pass
    cleaned, replaced = without_non_finite(data)
    if replaced:
        cleaned = {NON_FINITE_KEY: {"note": NON_FINITE_NOTE, "values": replaced}, **cleaned}
    return json.dumps(cleaned, allow_nan=False, **kwargs), replaced


def _numbers(kwargs: Mapping[str, Any]) -> Any:
    """A ``default`` for :func:`json.dumps` that turns numpy values into Python ones first.

    As :func:`without_non_finite` does before its ``json.dumps``, so that both
    passes write the same text; anything else goes to the caller's ``default``.
    """
    default = kwargs.get("default")

    def convert(value: Any) -> Any:
        if isinstance(value, np.ndarray | np.generic):
            return value.tolist()
        if default is None:
            raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")
        return default(value)

    return convert


def dumps(data: Mapping[str, Any], **kwargs: Any) -> str:
    """``data`` as standard JSON text: non-finite numbers null, with a note (:func:`encode`)."""
    return encode(data, **kwargs)[0]


def _restore(value: Any, path: str, values: Mapping[str, str]) -> Any:
    if value is None and path in values:
        return float(values[path].lower().replace("infinity", "inf"))
    if isinstance(value, dict):
        return {k: _restore(v, _child(path, k), values) for k, v in value.items()}
    if isinstance(value, list):
        return [_restore(v, f"{path}[{i}]", values) for i, v in enumerate(value)]
    return value


def loads(text: str | bytes) -> Any:
    """Read what :func:`dumps` wrote: the values written as null restored, the note dropped.

    Text without a :data:`NON_FINITE_KEY` note (or not an object) is read as
    :func:`json.loads` reads it.
    """
    data = json.loads(text)
    if not isinstance(data, dict) or not isinstance(data.get(NON_FINITE_KEY), dict):
        return data
    values = data.pop(NON_FINITE_KEY).get("values", {})
    return _restore(data, "", values) if isinstance(values, dict) else data
