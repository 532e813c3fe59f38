"""Reading a case or study file: TOML, YAML or JSON text to a mapping, every failure a ConfigError.

JSON is read so that the resolved case an output folder keeps (``case.json``,
the ``config`` of a ``summary.json``) loads back as a case file.

The limits of what is read (size, nesting) and :func:`echo`, the cut ``repr``
of a value in error messages, live here; :mod:`studies.config` validates.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

import yaml

from posture_align.errors import ConfigError

#: Largest case or study file read, bytes: a configuration, not a data set.
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Deepest nesting of tables and lists in a case or study file.
MAX_DEPTH = 32
#: Characters of a value echoed in an error message.
MAX_ECHO = 200


def echo(value: Any, limit: int = MAX_ECHO) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a repr that fails must not hide the real error
        text = f"<{type(value).__name__}>"
    if len(text) > limit:
        return f"{text[:limit]}… ({len(text)} characters)"
    return text


def _yaml_problem(exc: yaml.MarkedYAMLError) -> str:
    """A YAML parse error on one line: ``line 4, column 4: expected …, but found … (while …)``.

    PyYAML's own text spans several lines, with the offending line quoted and
    a caret under it; lines and columns here count from 1, as editors do.
    """

    def at(mark: Any) -> str:
        return f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""

    problem = " ".join(str(exc.problem or "").split()) or "cannot be read"
    where = at(exc.problem_mark)
    context = " ".join(str(exc.context or "").split())
    mark = exc.context_mark
    started = f" ({context} that starts at {at(mark)})" if context and mark else (
        f" ({context})" if context else ""
    )
    text = f"{where}: {problem}{started}" if where else f"{problem}{started}"
    return text if len(text) <= 400 else text[:399] + "…"  # a long quoted scalar, cut


class _YamlLoader(yaml.SafeLoader):
    """A safe loader with YAML 1.2-style floats and no aliases.

    ``2.05e11`` and ``1e-3`` are numbers, not strings. Aliases (``*name``, and
    the ``<<`` merges that use them) are refused: a few hundred bytes of nested
    aliases expand to billions of nodes.
    """

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D102 - PyYAML's hook
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _AliasError(
                f"line {event.start_mark.line + 1}: YAML aliases (*{event.anchor}) are not "
                "supported in case and study files; write the values out"
            )
        return super().compose_node(parent, index)


class _AliasError(Exception):
    """An alias met while composing (turned into a ConfigError by :func:`read_mapping`)."""


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _read_text(path: Path) -> str:
    """The file's text, with every way of not being a readable UTF-8 file as a ConfigError."""
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a case or study file")
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(
                f"{path}: {size} bytes; a case or study file is at most {MAX_FILE_BYTES} bytes"
            )
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})"
        ) from None


def _json_constant(name: str) -> float:
    """Refuse ``NaN`` and ``Infinity``, which are not JSON (Python's reader takes them)."""
    raise ValueError(f"{name} is not a JSON number; write a finite number")


def read_mapping(path: Path) -> dict[str, Any]:
    """Parse a TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON (``.json``) file into a mapping.

    Any other suffix is read as TOML.

    Raises
    ------
    ConfigError
        For a missing, unreadable, oversized (``MAX_FILE_BYTES``) or non-UTF-8
        file, a syntax error (JSON: with its line and column; ``NaN`` and
        ``Infinity`` are not JSON), a YAML alias, nesting deeper than
        ``MAX_DEPTH``, or a top level that is not a table.
    """
    text = _read_text(path)
    suffix = path.suffix.lower()
    kind = path.suffix.lstrip(".") or "toml"
    try:
        if suffix in (".yaml", ".yml"):
            data = yaml.load(text, Loader=_YamlLoader)  # noqa: S506 - a SafeLoader
        elif suffix == ".json":
            data = json.loads(text, parse_constant=_json_constant)
        else:
            data = tomllib.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{path}: not valid JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except yaml.MarkedYAMLError as exc:
        raise ConfigError(f"{path}: not valid {kind}: {_yaml_problem(exc)}") from None
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:  # before ValueError: TOML's is one
        if suffix == ".csv":  # a motion or a log given where a case file is asked for
            raise ConfigError(
                f"{path}: a CSV file is not a case file (TOML, YAML or JSON); to run a "
                f"sampled motion, write a case with [trajectory] kind = \"csv\" and "
                f"file = {str(path)!r}"
            ) from None
        raise ConfigError(f"{path}: not valid {kind}: {echo(str(exc), 400)}") from None
    except ValueError as exc:  # NaN or Infinity in a JSON file (_json_constant)
        if suffix != ".json":
            raise
        raise ConfigError(f"{path}: not valid JSON: {exc}") from None
    except _AliasError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except RecursionError:
        raise ConfigError(
            f"{path}: nested too deeply (at most {MAX_DEPTH} levels of tables and lists)"
        ) from None
    if data is None:
        data = {}
    data = _string_keys(data, path)
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: expected a table of keys at the top, got {type(data).__name__}"
        )
    return data


def _string_keys(data: Any, path: Path, depth: int = 0) -> Any:
    """Mapping keys as strings (YAML reads ``3:`` as the integer 3); refuse deep nesting."""
    if depth > MAX_DEPTH:
        raise ConfigError(
            f"{path}: nested too deeply (at most {MAX_DEPTH} levels of tables and lists)"
        )
    if isinstance(data, dict):
        return {str(k): _string_keys(v, path, depth + 1) for k, v in data.items()}
    if isinstance(data, list):
        return [_string_keys(v, path, depth + 1) for v in data]
    return data
