"""One unit per case-file field (studies.units): the messages, the plots and the dataset agree.

A field's unit is named in a blank-value message (:mod:`studies.config_blank`),
on a report figure's axis (:mod:`studies.report_plots`) and in the units a
study writes to its dataset (:mod:`studies.dataset`). Each field of the case
schema is walked to a ``[sweep]`` path and all three are asked.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import BaseModel

from studies import config
from studies.config import CaseConfig
from studies.config_blank import expectation
from studies.dataset import summary_unit
from studies.report_plots import unit_of
from studies.units import DIMENSIONLESS, FIELD_UNITS, _inner_model, field_unit, path_unit

ROOT = Path(__file__).resolve().parents[2]


def _fields(model: type[BaseModel], prefix: str = "") -> Iterator[tuple[str, type, str]]:
    """(a path to the field, its model, its name) for every field below ``model``."""
    for name, info in model.model_fields.items():
        if name == "per_rod":  # [mechanism.rods.<name>]: a rod's table, named by positioner
            inner, _ = _inner_model(info.annotation)
            assert inner is not None
            # a positioner named as a rod field (3ppps has A, B, C) is a table too
            yield from _fields(inner, f"{prefix}3.")
            yield from _fields(inner, f"{prefix}A.")
            yield from _fields(inner, f"{prefix}I.")
            continue
        path = f"{prefix}{name}"
        yield path, model, name
        inner, selects = _inner_model(info.annotation)
        if inner is not None:
            yield from _fields(inner, f"{path}{'[0]' if selects else ''}.")


FIELDS = list(_fields(CaseConfig))


def test_the_walk_reaches_the_nested_fields():
    # the checks below see lists of tables and a rod's override table too
    paths = {p for p, _, _ in FIELDS}
    assert {
        "mechanism.positioners[0].axes[0].mass",
        "mechanism.rods.3.A",
        "mechanism.rods.A.E",
        "mechanism.rods.I.E",
        "mechanism.friction.axes[0].mu_c",
        "verify.measured.max_lag",
    } <= paths


@pytest.mark.parametrize(("path", "model", "name"), FIELDS, ids=[p for p, _, _ in FIELDS])
def test_every_field_has_one_unit_wherever_it_is_named(path, model, name):
    unit = field_unit(model, name)
    assert path_unit(CaseConfig, path) == (unit or "")
    assert unit_of(path) == (unit or "")
    assert summary_unit(path) == (unit or "")
    # an element of a vector or a bound pair has the field's unit
    assert summary_unit(f"{path}[1]") == unit_of(f"{path}[1]") == (unit or "")
    said = expectation(model, name)
    if unit is None or unit == DIMENSIONLESS:
        assert not said.endswith(" in 1"), said
    else:
        assert said.endswith(f" in {unit}"), said


def test_every_unit_is_of_a_field_the_schema_has():
    for key in FIELD_UNITS:
        model, _, name = key.partition(".")
        assert name in getattr(config, model).model_fields, key


def test_a_pose_field_is_not_a_time_though_it_shares_a_name():
    # [plan] start is a pose, [trajectory.time] start a time: a last-key lookup mixed them up
    assert unit_of("trajectory.time.start") == "s"
    assert unit_of("plan.start") == summary_unit("plan.start") == ""


def test_no_other_module_holds_a_table_of_field_units():
    # a dict literal mapping a field name to a unit anywhere else would be a second source
    units = set(FIELD_UNITS.values()) - {DIMENSIONLESS}
    names = {key.partition(".")[2] for key in FIELD_UNITS}
    found = []
    for path in (ROOT / "studies").rglob("*.py"):
        if path.name == "units.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Dict):
                pairs = [
                    (k.value, v.value)
                    for k, v in zip(node.keys, node.values, strict=True)
                    if isinstance(k, ast.Constant) and isinstance(v, ast.Constant)
                ]
                if any(k in names and v in units for k, v in pairs):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == []


def test_a_time_per_sample_reads_in_its_own_unit():
    from studies.summary import per_sample

    assert [per_sample(x) for x in (3.97e-5, 6.76e-3, 1.2)] == ["39.7 µs", "6.76 ms", "1.2 s"]
    assert [per_sample(x) for x in (9.996e-4, 0.9996)] == ["1 ms", "1 s"]  # rounded, then unit


def test_a_sampling_studys_draw_number_is_a_count():
    """docs/scale.md: "1" for counts and ratios, "" for text or a unit not known."""
    from studies.dataset import summary_unit

    assert summary_unit("sample") == "1"
    assert summary_unit("case") == "" and summary_unit("status") == ""
