"""dynamics.limits: defaults by axis, compared by value, read-only."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.limits import Limits
from dynamics.mechanism import replace_axes
from dynamics.presets import wang2023
from posture_align.errors import ConfigError


def test_limits_compare_by_value_and_are_read_only():
    mech = wang2023()
    a, b = Limits.defaults(mech), Limits.defaults(mech)
    assert a == b and hash(a) == hash(b)
    tighter = replace(a, drive=a.drive * 0.5)
    assert tighter != a
    with pytest.raises(ValueError):
        a.drive[0, 0] = 0.0
    # A caller's array cannot change the limits after the fact.
    drive = np.array(a.drive)
    held = replace(a, drive=drive)
    drive[0, 0] = -1.0
    assert held.drive[0, 0] == a.drive[0, 0]


def test_defaults_follow_the_axis_not_the_name():
    # 3y driven: a y axis gets the x/y drive bound and the carriage stroke, as 2x does.
    mech = replace_axes(wang2023(), **{"3y": {"active": True}})
    lim = Limits.defaults(mech)
    drive = dict(zip(mech.actuator_names, map(tuple, lim.drive), strict=True))
    assert drive["3y"] == drive["2x"] == (-1500.0, 1500.0)
    assert drive["1z"] == (-4000.0, 4000.0)


def test_a_shape_mismatch_is_named():
    lim = Limits.defaults(wang2023())
    with pytest.raises(ConfigError, match="limits.velocity"):
        replace(lim, velocity=np.ones(3))
