"""Every JSON file the tool writes is standard JSON: a non-finite number is null, and said.

A platform mass of 1e300 kg overflows the forces to inf; ``summary.json`` must
still load in a standard reader (``jq``, ``JSON.parse``), which refuses
``Infinity`` and ``NaN``. The reader here is Python's with those refused.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from studies.cli import main
from studies.ledger import Ledger
from studies.standard_json import (
    NON_FINITE_KEY,
    NON_FINITE_NOTE,
    dumps,
    loads,
    without_non_finite,
)

HUGE = """
name = "huge"
[mechanism.platform]
mass = 1e300
[trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.1 }
"""


def _refuse(name: str) -> Any:
    raise ValueError(f"not standard JSON: {name}")


def strict_load(text: str) -> Any:
    """Parse ``text`` as a standard reader would: Infinity, -Infinity and NaN refused."""
    return json.loads(text, parse_constant=_refuse)


def test_the_strict_reader_refuses_what_pythons_json_writes():
    # the checks below can fail: json.dumps's default output is refused
    with pytest.raises(ValueError, match="Infinity"):
        strict_load(json.dumps({"a": math.inf}))


def test_a_non_finite_value_is_null_and_named_with_what_it_was():
    data = {
        "peak": {"1z": math.inf, "2x": 1.5},
        "times": (0.0, -math.inf),
        "residual": np.float64("nan"),
        "drives": np.array([1.0, np.inf]),
        "count": np.int64(3),
        "name": "x",
    }
    out = strict_load(dumps(data))
    assert out[NON_FINITE_KEY] == {
        "note": NON_FINITE_NOTE,
        "values": {
            "peak.1z": "Infinity",
            "times[1]": "-Infinity",
            "residual": "NaN",
            "drives[1]": "Infinity",
        },
    }
    assert out["peak"] == {"1z": None, "2x": 1.5}
    assert out["times"] == [0.0, None] and out["residual"] is None
    assert out["drives"] == [1.0, None] and out["count"] == 3 and out["name"] == "x"
    assert list(out)[0] == NON_FINITE_KEY  # the note leads the object


def test_finite_data_is_written_as_json_writes_it():
    data = {"a": [1.0, 2.5e-300, -0.0], "b": {"c": 1e308, "d": None, "e": True}}
    assert dumps(data, indent=2) == json.dumps(data, indent=2)
    assert without_non_finite(data) == (data, {})


def test_the_note_key_is_not_taken_from_the_data():
    with pytest.raises(ValueError, match=NON_FINITE_KEY):
        dumps({NON_FINITE_KEY: 1})


def _json_files(out: Path) -> list[Path]:
    return sorted(p for p in out.iterdir() if p.suffix == ".json")


def test_a_platform_of_1e300_kg_writes_standard_json(tmp_path, capsys, caplog):
    case = tmp_path / "huge.toml"
    case.write_text(textwrap.dedent(HUGE))
    out = tmp_path / "out"
    # beyond the paper's limits (exit 3), everything written first
    assert main(["inverse-dynamics", str(case), "--out", str(out), "--no-plots"]) == 3
    files = _json_files(out)
    assert {p.name for p in files} >= {"summary.json", "case.json", ".posture-align.json"}
    for path in files:
        strict_load(path.read_text(encoding="utf-8"))
    summary = strict_load((out / "summary.json").read_text(encoding="utf-8"))
    replaced = summary[NON_FINITE_KEY]["values"]
    # the overflowed values are null and named; a finite one is kept as a number
    assert replaced["peak_internal_force"] == "Infinity"
    assert summary["peak_internal_force"] is None
    for name, value in summary["rms_drive"].items():
        assert (value is None) == (f"rms_drive.{name}" in replaced)
    assert all(v is not None and v > 1e290 for v in summary["peak_drive"].values())
    assert summary["config"]["mechanism"]["platform"]["mass"] == 1e300
    assert "summary.json" in caplog.text and "not finite" in caplog.text


def test_a_comparison_of_1e300_kg_writes_standard_json(tmp_path, capsys):
    case = tmp_path / "huge.toml"
    case.write_text(textwrap.dedent(HUGE))
    out = tmp_path / "cmp"
    main(["compare", str(case), "--methods", "dc,mp", "--out", str(out), "--no-plots"])
    assert (out / "comparison.json").exists()
    for path in _json_files(out):
        strict_load(path.read_text(encoding="utf-8"))


def test_a_ledger_line_is_standard_json_and_its_rows_read_back_whole(tmp_path):
    # the ledger keeps each case's rows for summary.csv and the report's verdicts: an excess
    # of inf must come back inf (beyond every bound), not null (no value)
    rows = [{"method": "dc", "max_f_int_violation": math.inf, "mechanism.platform.mass": 1e304}]
    ledger = Ledger(tmp_path)
    ledger.acquire()
    try:
        ledger.append({"batch": "b0", "files": [], "done": {"c0": rows}, "retry": {}})
    finally:
        ledger.release()
    (line,) = ledger.path.read_text(encoding="utf-8").splitlines()
    entry = strict_load(line)
    assert entry["done"]["c0"][0]["max_f_int_violation"] is None
    assert entry[NON_FINITE_KEY]["values"] == {"done.c0[0].max_f_int_violation": "Infinity"}
    assert Ledger(tmp_path).load().rows == {"c0": rows}


def test_loads_restores_what_dumps_wrote():
    data = {
        "a": {"x.y": [math.inf, 1.0, None], "b[0]": -math.inf},
        "a.x": {"y": [None]},  # a path that would collide with a."x.y" were keys not quoted
        "n": math.nan,
    }
    back = loads(dumps(data))
    assert back["a"]["x.y"][0] == math.inf and back["a"]["x.y"][1:] == [1.0, None]
    assert back["a"]["b[0]"] == -math.inf and back["a.x"] == {"y": [None]}
    assert math.isnan(back["n"]) and NON_FINITE_KEY not in back
    assert loads(json.dumps({"a": 1})) == {"a": 1}


def test_keys_json_writes_otherwise_name_their_value():
    """A bool or None key is "true"/"null" in the text and in the note's path alike."""
    from studies import standard_json

    text = standard_json.dumps({True: float("inf"), None: float("nan"), "x": {False: 1.0}})
    assert json.loads(text)["non_finite"]["values"] == {"true": "Infinity", "null": "NaN"}
    back = standard_json.loads(text)
    assert back["true"] == float("inf") and back["null"] != back["null"]  # NaN
    assert back["x"] == {"false": 1.0}


def test_finite_data_is_written_as_the_walk_would_write_it():
    """The fast pass (json's own, numpy values turned into Python ones) gives the text the
    walk gives, for numpy scalars and arrays, nested, with the caller's default too."""
    import numpy as np

    from studies import standard_json

    data = {
        "a": np.float32(1.5),
        "b": np.arange(3),
        "c": {"d": [np.int64(4), np.float64(0.1), (1, 2)]},
        "e": object(),
    }
    cleaned, replaced = standard_json.without_non_finite(data)
    assert not replaced
    walk = json.dumps(cleaned, allow_nan=False, default=str, sort_keys=True)
    assert standard_json.dumps(data, default=str, sort_keys=True) == walk
