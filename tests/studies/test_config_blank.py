"""A key given without a value (YAML blank, JSON null) is refused, never read as the default.

A forgotten platform mass must not run as the paper's 561 kg, nor a blank
internal-force bound as 500 N: one line naming the field and what it expects,
exit 2. The resolved case the commands write has no nulls, and loads back.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from posture_align.errors import ConfigError
from studies.case import build_case
from studies.config import load_case, validate_case
from studies.provenance import resolved_config
from tests._helpers import run

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"
DEFAULT = ", or leave the key out for the default"

#: A case with one key given no value, and the line that refuses it.
BLANKS = [
    (
        {"mechanism": {"platform": {"mass": None}}},
        "mechanism.platform.mass: blank (null); expected a number in kg" + DEFAULT,
    ),
    (
        {"limits": {"internal_force": None}},
        "limits.internal_force: blank (null); expected a number in N" + DEFAULT,
    ),
    (
        {"allocation": {"method": None}},
        "allocation.method: blank (null); expected a string" + DEFAULT,
    ),
    (
        {"mechanism": {"rods": {"3": {"A": None}}}},
        "mechanism.rods.3.A: blank (null); expected a number in m²" + DEFAULT,
    ),
    (
        {"mechanism": {"gravity": None}},
        "mechanism.gravity: blank (null); expected a number in m/s²" + DEFAULT,
    ),
    (
        {"plan": {"start": None}},
        "plan.start: blank (null); expected a pose (a table by coordinate name, or a list)"
        + DEFAULT,
    ),
    (
        {"verify": {"measured": {"time_offset": None}}},
        "verify.measured.time_offset: blank (null); expected a number in s" + DEFAULT,
    ),
    ({"trajectory": None}, "trajectory: blank (null); expected a table" + DEFAULT),
]


def _yaml_blank(data: dict) -> str:
    """``data`` as YAML with every None a key left blank (``mass:``), as a user writes it."""
    return yaml.safe_dump(data).replace(": null\n", ":\n")


@pytest.mark.parametrize(("data", "line"), BLANKS, ids=[b[1].split(":")[0] for b in BLANKS])
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_a_blank_value_is_exit_2_with_one_line(tmp_path, capsys, data, line, suffix):
    case = tmp_path / f"case{suffix}"
    text = _yaml_blank(data) if suffix == ".yaml" else json.dumps(data)
    assert "null" not in text if suffix == ".yaml" else "null" in text
    case.write_text(text)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2
    assert err.strip().splitlines() == [f"error: {case}: {line}"]
    assert not (tmp_path / "o").exists()


def test_yaml_null_and_tilde_are_blank_too():
    for text in ("mass: null", "mass: ~", "mass:"):
        data = {"mechanism": {"platform": yaml.safe_load(text)}}
        with pytest.raises(ConfigError, match=r"mechanism\.platform\.mass: blank \(null\)"):
            validate_case(data, "c")


def test_every_blank_is_named_at_once_and_a_required_key_has_no_default():
    data = {
        "limits": {"internal_force": None},
        "mechanism": {
            "platform": {"mass": None},
            "positioners": [{"name": "A", "origin": None, "anchor": [0, 0, 0], "axes": []}],
        },
    }
    with pytest.raises(ConfigError) as err:
        validate_case(data, "c")
    lines = str(err.value).splitlines()
    assert "c: mechanism.platform.mass: blank (null); expected a number in kg" + DEFAULT in lines
    assert "c: limits.internal_force: blank (null); expected a number in N" + DEFAULT in lines
    # origin has no default: the message does not offer one
    assert "c: mechanism.positioners[0].origin: blank (null); expected 3 numbers in m" in lines


def test_keys_left_out_still_take_their_defaults():
    case = build_case(validate_case({"trajectory": {"time": {"stop": 0.2}}}))
    assert case.mechanism.platform.mass == 561.0 and case.limits.internal_force == 500.0


def _nulls(value: object, where: str = "") -> list[str]:
    if isinstance(value, dict):
        return [n for k, v in value.items() for n in _nulls(v, f"{where}.{k}")]
    if isinstance(value, list):
        return [n for i, v in enumerate(value) for n in _nulls(v, f"{where}[{i}]")]
    return [where] if value is None else []


CASES = sorted(p for p in EXAMPLES.glob("*.toml") if not p.name.startswith("study_"))


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_the_resolved_case_of_every_example_has_no_null_and_loads_back(path):
    case = build_case(load_case(path), path.parent, name=path.stem)
    config = resolved_config(case)
    assert _nulls(config) == []
    again = build_case(validate_case(config, "case.json"), Path("/"), name="case")
    assert resolved_config(again) == config


@pytest.mark.parametrize(
    ("command", "case", "extra"),
    [
        ("inverse-dynamics", EXAMPLES / "4dof.toml", ()),
        ("plan", EXAMPLES / "plan.toml", ()),
        ("compare", EXAMPLES / "3ppps.toml", ("--methods", "dc,mp")),
        ("align", EXAMPLES / "align" / "case.toml",
         ("--measured", EXAMPLES / "align" / "measured.csv")),
    ],
)  # fmt: skip
def test_written_case_json_has_no_null_and_loads(tmp_path, capsys, command, case, extra):
    args = (*extra, "--no-plots", "--out")
    code, _, err = run(capsys, command, case, *args, tmp_path / "a")
    assert code == 0, err
    written = json.loads((tmp_path / "a" / "case.json").read_text())
    assert _nulls(written) == []
    assert "internal_force" not in written["limits"]  # left to the default: left out
    code, _, err = run(capsys, command, tmp_path / "a" / "case.json", *args, tmp_path / "b")
    assert code == 0, err
    again = (tmp_path / "b" / "case.json").read_bytes()
    assert again == (tmp_path / "a" / "case.json").read_bytes()
