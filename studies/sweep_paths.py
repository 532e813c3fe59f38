"""The dotted paths of a ``[sweep]``: setting them in a case, and the rules between them.

A sweep key is either one of the sweep's own settings (:data:`SWEEP_SETTINGS`)
or a dotted path into the case (``"mechanism.platform.mass"``). Two swept
paths must name disjoint parts of the case: a table swept whole and a key
inside it (``mechanism.rods.3`` and ``mechanism.rods.3.E``) would have each
case set one over the other while the summary recorded both, so such a pair
is refused (:func:`overlapping_paths`), as are two spellings of one field.
"""

from __future__ import annotations

import copy
import difflib
from collections.abc import Iterable
from typing import Any

from posture_align.errors import ConfigError
from studies.config import CaseConfig, RodConfig
from studies.config_file import MAX_ECHO, echo
from studies.wording import did_you_mean

#: The keys of ``[sweep]`` that are settings, not swept paths (``SweepConfig``'s fields).
SWEEP_SETTINGS = ("mode", "samples", "seed")
#: Lists of tables whose entries a sweep names by their ``name``.
NAMED_LISTS = ("positioners",)


def _short(name: str) -> str:
    """A user-written path cut to ``MAX_ECHO`` characters for a message."""
    return name if len(name) <= MAX_ECHO else f"{name[:MAX_ECHO]}…"


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``path = "a.b.c"``, creating tables on the way.

    In a list of named tables (``[[mechanism.positioners]]``) a key is the
    ``name`` of an entry: ``mechanism.positioners.B.rod.A`` is the rod area of
    the positioner named ``B``. The value is copied: a table or list set in
    one case is never shared with another.

    Raises
    ------
    ConfigError
        ``sweep.<path>: ...`` for a key under a plain value, a name no entry of
        the list has (with the nearest name, and the names), or a list of
        named tables the base case does not write out.
    """
    keys = _case_file_spelling(data, path.split("."))
    node: Any = data
    for i, key in enumerate(keys[:-1]):
        where = ".".join(keys[: i + 1])
        if isinstance(node, list):
            node = _named_entry(node, key, path, ".".join(keys[:i]))
            continue
        if key not in node and key in NAMED_LISTS:
            raise ConfigError(
                f"sweep.{_short(path)}: the base case has no {where} (write the layout out in "
                f"[[{where}]] to sweep its entries by name)"
            )
        nxt = node.setdefault(key, {})
        if not isinstance(nxt, dict | list):
            raise ConfigError(f"sweep.{_short(path)}: {where} is a value, not a table")
        node = nxt
    if isinstance(node, list):
        raise ConfigError(
            f"sweep.{_short(path)}: {'.'.join(keys[:-1])} is a list; name an entry and a key "
            f"in it ({'.'.join(keys[:-1])}.<name>.<key>)"
        )
    node[keys[-1]] = copy.deepcopy(value)


def _named_entry(items: list[Any], name: str, path: str, where: str) -> dict[str, Any]:
    """The entry of ``items`` whose ``name`` is ``name``; a miss names the nearest and all."""
    names = [str(e.get("name")) for e in items if isinstance(e, dict) and "name" in e]
    for entry in items:
        if isinstance(entry, dict) and entry.get("name") == name:
            return entry
    near = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
    hint = f"; did you mean {where}.{near[0]}?" if near else ""
    raise ConfigError(
        f"sweep.{_short(path)}: no entry of {where} is named {echo(name)}{hint} "
        f"(the names: {' '.join(names) or 'none'})"
    )


def setting_typo(key: str) -> tuple[str, str] | None:
    """The setting a ``[sweep]`` key looks like a misspelling of, and the message; else None.

    A key without a dot that is neither a setting nor a top-level case table
    (``"trajectory"`` swept whole is a path) and is close to a setting
    (``sed`` for ``seed``) is said to be unknown, with the suggestion.

    Returns
    -------
    tuple of str, or None
        The setting (``"seed"``) and ``sweep.<key>: unknown key; did you mean 'seed'? (…)``.
    """
    if "." in key or key in SWEEP_SETTINGS or key in CaseConfig.model_fields:
        return None
    near = difflib.get_close_matches(key[:MAX_ECHO], SWEEP_SETTINGS, n=1, cutoff=0.6)
    if not near:
        return None
    return near[0], (
        f"sweep.{_short(key)}: unknown key{did_you_mean(key, SWEEP_SETTINGS)} (the settings "
        f"of [sweep]: {', '.join(SWEEP_SETTINGS)}; any other key is a dotted case-file path)"
    )


def _case_file_spelling(data: dict[str, Any], keys: list[str]) -> list[str]:
    """A rod override's keys as a case file writes them, and ``data``'s rods likewise.

    ``mechanism.rods.per_rod.<name>.<key>`` (the model's spelling, which an
    older ``case.json`` wrote) becomes ``mechanism.rods.<name>.<key>``, and a
    ``per_rod`` table in ``data`` is merged into the ``<name>`` tables beside
    it (these win, as :class:`studies.config.RodsConfig` reads them): one
    table per rod, so that a swept key is never lost to a shallow merge of
    the two spellings.
    """
    if keys[:2] != ["mechanism", "rods"]:
        return keys
    rods = data.get("mechanism", {}).get("rods")
    if isinstance(rods, dict) and isinstance(rods.get("per_rod"), dict):
        for name, table in rods.pop("per_rod").items():
            mine = rods.get(name)
            if isinstance(table, dict) and isinstance(mine, dict):
                rods[name] = {**table, **mine}
            elif mine is None:
                rods[name] = table
    if len(keys) > 3 and keys[2] == "per_rod":
        return keys[:2] + keys[3:]
    return keys


def field_key(path: str, table: bool = False) -> tuple[str, ...]:
    """The field a swept path sets, one spelling for all: its keys, ``per_rod`` made explicit.

    ``[mechanism.rods.<name>]`` is read as ``mechanism.rods.per_rod.<name>``
    (:class:`studies.config.RodsConfig`): a key with keys below it is a rod's
    table, even when the rod is named as a rod field (``A``, ``E``, ``I``:
    3ppps's rods are A, B and C); the other keys of ``mechanism.rods`` are
    values for every rod.
    """
    keys = path.split(".")
    if keys[:2] == ["mechanism", "rods"] and len(keys) > 2 and keys[2] != "per_rod":
        if len(keys) > 3 or table or keys[2] not in RodConfig.model_fields:
            keys.insert(2, "per_rod")
    return tuple(keys)


def overlapping_paths(paths: Iterable[str], tables: Iterable[str] = ()) -> list[str]:
    """One line per swept path that names the same field as another, or a part of one.

    Parameters
    ----------
    paths : iterable of str
        The swept dotted paths (grid, zip and sampled alike), in file order.
    tables : iterable of str, optional
        The paths whose every value is a table (:func:`field_key`).

    Returns
    -------
    list of str
        ``sweep.<inner>: inside sweep.<outer>, which is swept too (…)`` for a
        key inside a table swept whole; ``sweep.<b>: the same field as
        sweep.<a>: sweep it once`` for two spellings of one field.
    """
    listed, tabled = list(paths), set(tables)
    first: dict[tuple[str, ...], str] = {}
    for path in listed:
        first.setdefault(field_key(path, path in tabled), path)
    lines = []
    for path in listed:
        key = field_key(path, path in tabled)
        if first[key] != path:
            lines.append(
                f"sweep.{_short(path)}: the same field as sweep.{_short(first[key])}: "
                "sweep it once"
            )
            continue
        depth = next((n for n in range(1, len(key)) if key[:n] in first), 0)
        if depth:
            outer = first[key[:depth]]
            lines.append(
                f"sweep.{_short(path)}: inside sweep.{_short(outer)}, which is swept too "
                "(each case would set one over the other, and the summary would record "
                f"values that did not run): sweep {_short(path)} alone, or put "
                f"{'.'.join(key[depth:])} inside the values of {_short(outer)}"
            )
    return lines
