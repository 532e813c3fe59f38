"""Typed, frozen options of the allocation methods (allocation/options.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocation import (
    OPTION_CLASSES,
    OPTIONS,
    DcOptions,
    MinmaxOptions,
    MpOptions,
    PolygonOptions,
    QpOptions,
    WpinvOptions,
    options_for,
    polygon,
    qp,
    wpinv,
)
from dynamics.mechanism import without_friction
from dynamics.presets import wang2023
from posture_align.errors import ConfigError
from tests._helpers import TIGHT, make_problem


@pytest.fixture(scope="module")
def problem():
    return make_problem(without_friction(wang2023()), step=0.5)


def test_option_names_are_the_dataclass_fields():
    for method, cls in OPTION_CLASSES.items():
        assert OPTIONS[method] == tuple(f.name for f in dataclasses.fields(cls))
    assert OPTIONS["mp"] == OPTIONS["dc"] == OPTIONS["dc-full"] == ()
    assert OPTIONS["wpinv"] == ("weights",)
    assert OPTIONS["polygon"] == ("drive_bounds", "internal_force", "f_ref", "scale", "rule")


def test_options_are_frozen_and_read_as_mappings():
    opts = PolygonOptions(rule="center")
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.rule = "nearest"  # type: ignore[misc]
    assert opts["rule"] == "center" and dict(opts)["f_ref"] == "dc"
    assert dataclasses.replace(opts, rule="minmax").rule == "minmax"


@pytest.mark.parametrize(
    ("cls", "mapping", "field"),
    [
        (MpOptions, {"weights": [1.0]}, "allocation.weights: not an option of method 'mp'"),
        (DcOptions, {"rule": "center"}, "allocation.rule: not an option of method 'dc'"),
        (WpinvOptions, {"solver": "osqp"}, "allocation.solver"),
        (QpOptions, {"rule": "nearest"}, "allocation.rule"),
        (QpOptions, {"layout": "diagonal"}, "allocation.layout"),
        (QpOptions, {"solver_options": 3}, "allocation.solver_options"),
        (QpOptions, {"internal_force": 0.0}, "limits.internal_force"),
        (QpOptions, {"f_ref": "wpinv"}, "allocation.f_ref"),
        (MinmaxOptions, {"weights": [1] * 8}, "allocation.weights"),
        (PolygonOptions, {"rule": "centre"}, "allocation.rule"),
        (PolygonOptions, {"solver": "osqp"}, "allocation.solver"),
    ],
)
def test_from_mapping_refuses_by_field_name(cls, mapping, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        cls.from_mapping(mapping)


def test_options_of_another_method_are_refused():
    with pytest.raises(ConfigError, match="PolygonOptions are the options of method 'polygon'"):
        QpOptions.coerce(PolygonOptions())
    with pytest.raises(ConfigError, match="unknown method 'magic'"):
        options_for("magic", {})


def test_typed_and_mapping_options_give_the_same_forces(problem):
    w = [1, 1, 3, 1, 1, 2, 5, 1]
    a = qp.allocate(problem, {**TIGHT, "weights": w, "layout": "sample"})
    b = qp.allocate(problem, QpOptions(**TIGHT, weights=w, layout="sample"))
    np.testing.assert_array_equal(a.f, b.f)
    c = polygon.allocate(problem, PolygonOptions.from_mapping({"rule": "center", **TIGHT}))
    d = polygon.allocate(problem, {"rule": "center", **TIGHT})
    np.testing.assert_array_equal(c.f, d.f)
    np.testing.assert_array_equal(
        wpinv.allocate(problem, WpinvOptions(weights=w)).f,
        wpinv.allocate(problem, {"weights": w}).f,
    )


def test_options_are_deeply_frozen_and_hashable():
    from allocation import QpOptions

    settings = {"eps_abs": 1e-6}
    weights = np.ones(8)
    opts = QpOptions(solver_options=settings, weights=weights)
    settings["eps_abs"] = 1.0  # the caller's dict changes ...
    weights[0] = 5.0  # ... and so does the caller's array
    assert opts.solver_options["eps_abs"] == 1e-6  # the options do not
    assert opts.weights[0] == 1.0
    with pytest.raises(TypeError):
        opts.solver_options["eps_abs"] = 2.0  # type: ignore[index]
    with pytest.raises(ValueError):
        opts.weights[0] = 2.0
    same = QpOptions(solver_options={"eps_abs": 1e-6}, weights=np.ones(8))
    assert opts == same and hash(opts) == hash(same)
    assert opts != QpOptions(solver_options={"eps_abs": 1e-7}, weights=np.ones(8))
