"""Why a results folder is not this study's: the refusal names what differs.

:meth:`studies.store.StudyStore.open` refuses a folder whose ``study.json``
holds another digest; :func:`refusal` says why, in this order: the input
files, the posture-align version, the stored series, the sampling settings,
the study file's values; else the study's name.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from studies import standard_json

__all__ = ["refusal"]


def refusal(
    root: Path,
    old: dict[str, Any],
    name: str,
    inputs: dict[str, str],
    version: str,
    series: str | list[str] = "all",
    sampling: dict[str, Any] | None = None,
    source: dict[str, Any] | None = None,
) -> str:
    """The refusal of the folder ``root`` whose ``study.json`` (``old``) is not this study's.

    Names what differs, in this order: the input files, the version, the
    stored series, the sampling settings, the study file's values (a
    distribution, an inline base value); else the study's name.

    Parameters
    ----------
    root : Path
        The results folder.
    old : dict
        Its ``study.json``.
    name, inputs, version, series, sampling, source
        This run's study: its name, input files' SHA-256 by name, posture-align
        version, ``[study] series``, sampling settings and study file as read.

    Returns
    -------
    str
        The one-line refusal, with what to do.
    """
    advice = "choose another --out, or remove the folder to compute the study afresh"
    old_inputs = old.get("inputs")
    if old.get("name") == name and isinstance(old_inputs, dict):
        changed = sorted(
            f for f in set(old_inputs) | set(inputs) if old_inputs.get(f) != inputs.get(f)
        )
        if changed:
            return (
                f"{root}: holds results of study {name!r} computed from other "
                f"input files; changed since: {', '.join(changed)}. Resuming would mix "
                f"results of old and new inputs: {advice}"
            )
        if old.get("version") != version:
            return (
                f"{root}: holds results of study {name!r} computed by posture-align "
                f"{old.get('version')}, this is {version}; resuming would mix results of "
                f"two versions: {advice}"
            )
        if old.get("series", "all") != series:
            return (
                f"{root}: holds results of study {name!r} that store the time series "
                f"study.series = {json.dumps(old.get('series', 'all'))}, this run asks for "
                f"{json.dumps(series)}; resuming would mix rows with different series "
                f"columns: {advice}"
            )
        was = old.get("sampling")
        if isinstance(was, dict) and sampling is not None and was != sampling:
            named = "; ".join(
                f"sweep.{k} = {_setting(was.get(k))} there, {_setting(sampling.get(k))} "
                "in this run"
                for k in dict.fromkeys([*was, *sampling])
                if was.get(k) != sampling.get(k)
            )
            return (
                f"{root}: holds results of study {name!r} drawn with other sampling "
                f"settings ({named}; other settings may differ too); resuming would mix "
                f"cases of two sweeps: {advice}"
            )
        was_file = old.get("study_file")
        if isinstance(was_file, dict) and source is not None:
            now = json.loads(standard_json.dumps(source, default=str))
            differ = _differences(was_file, now)
            if differ:
                shown = "; ".join(differ[:4]) + (
                    f"; and {len(differ) - 4} more" if len(differ) > 4 else "")
                return (
                    f"{root}: holds results of study {name!r} from another study "
                    f"file ({shown}); resuming would mix cases of two studies: {advice}"
                )
    return (
        f"{root}: holds results of a different study ({old.get('name')!r}, "
        f"or this one with other settings; this run is study {name!r}); {advice}"
    )


def _setting(value: Any) -> str:
    return "not set" if value is None else json.dumps(value)


def _differences(was: Any, now: Any, path: str = "") -> list[str]:
    """``key = old there, new in this run`` for each differing leaf of two JSON values."""
    if isinstance(was, dict) and isinstance(now, dict):
        out: list[str] = []
        for key in dict.fromkeys([*was, *now]):
            sub = f"{path}.{key}" if path else str(key)
            if "." in str(key):
                sub = f'{path}."{key}"' if path else f'"{key}"'
            if key not in was or key not in now:
                out.append(f"{sub} = {_setting(was.get(key))} there, "
                           f"{_setting(now.get(key))} in this run")
            else:
                out += _differences(was[key], now[key], sub)
        return out
    if was != now:
        return [f"{path} = {_setting(was)} there, {_setting(now)} in this run"]
    return []
