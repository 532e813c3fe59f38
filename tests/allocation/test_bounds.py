"""Default and given bounds of the limit-aware allocations (allocation/bounds.py).

The defaults come from one place, dynamics.limits, keyed on the axis
direction; the Newton–Euler driver hands them to the allocation problem.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import qpsolvers

from allocation import Allocation, SampleStatus
from allocation.bounds import bounds_from_options
from dynamics.limits import Limits, default_drive_bounds
from dynamics.mechanism import replace_axes, without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from posture_align.errors import ConfigError
from tests._helpers import check_bounds, make_problem

# Every bound of the y-actuated machine, given in full (N).
ALL_BOUNDS = {
    "1z": [-4000.0, 4000.0],
    "2z": [-4000.0, 4000.0],
    "3y": [-1200.0, 1200.0],
    "3z": [-4000.0, 4000.0],
    "4z": [-4000.0, 1700.0],  # below dc's peak on the paper motion: the bound acts
}


def y_actuated():
    """The paper's machine with 3y driven and 2x following: 5 actuators, one along y, r = 2."""
    mech = replace_axes(wang2023(), **{"3y": {"active": True}, "2x": {"active": False}})
    return without_friction(mech)


def test_defaults_are_keyed_on_the_axis_direction():
    mech = y_actuated()
    assert mech.actuator_names == ("1z", "2z", "3y", "3z", "4z")
    expected = [[-4000, 4000], [-4000, 4000], [-1500, 1500], [-4000, 4000], [-4000, 4000]]
    np.testing.assert_array_equal(default_drive_bounds(mech), expected)
    np.testing.assert_array_equal(Limits.defaults(mech).drive, expected)


def test_allocation_defaults_and_limits_defaults_agree_for_a_y_actuator():
    # Before: Limits.defaults gave 3y ±4000 N while allocation.bounds refused it.
    mech = y_actuated()
    problem = make_problem(mech, step=1.0)
    b = bounds_from_options(problem, {})
    lim = Limits.defaults(mech)
    np.testing.assert_array_equal(np.stack([b.lower, b.upper], axis=1), lim.drive)
    assert b.internal_force == lim.internal_force


@pytest.mark.parametrize(
    ("method", "extra"),
    [
        ("qp", {}),
        pytest.param(
            "minmax",
            {},
            marks=pytest.mark.skipif(
                "clarabel" not in qpsolvers.available_solvers, reason="clarabel not installed"
            ),
        ),
        ("polygon", {}),
        ("polygon", {"rule": "center"}),
    ],
)
def test_limit_aware_methods_run_on_a_machine_with_a_y_actuator(method, extra):
    # Before: the default drive bounds were computed (and refused for 3y)
    # before the given ones were applied, even with every bound given.
    mech = y_actuated()
    options = {"drive_bounds": ALL_BOUNDS, "internal_force": 400.0, **extra}
    r = inverse_dynamics(mech, paper_trajectory(0.5), method, options)
    assert np.all(r.status == SampleStatus.OK), r.message
    check_bounds(r.problem, Allocation(r.f, r.status), options)
    assert np.max(inverse_dynamics(mech, paper_trajectory(0.5), "dc").drive[:, 4]) > 1700.0


def test_a_problem_without_defaults_needs_every_bound():
    problem = replace(
        make_problem(without_friction(wang2023()), step=1.0),
        default_drive_bounds=None,
        default_internal_force=None,
    )
    with pytest.raises(ConfigError, match=r"limits\.drive\.2x: no default bound"):
        bounds_from_options(problem, {"drive_bounds": {"1z": [-1.0, 1.0]}, "internal_force": 1})
    with pytest.raises(ConfigError, match=r"limits\.internal_force: no default bound"):
        bounds_from_options(problem, {"drive_bounds": np.zeros((5, 2))})
    b = bounds_from_options(problem, {"drive_bounds": np.zeros((5, 2)), "internal_force": 2.0})
    assert b.internal_force == 2.0


def test_given_bounds_override_the_defaults_by_name():
    problem = make_problem(without_friction(wang2023()), step=1.0)
    b = bounds_from_options(problem, {"drive_bounds": {"2x": [-10.0, 20.0]}})
    np.testing.assert_array_equal(b.lower, [-4000, -10, -4000, -4000, -4000])
    np.testing.assert_array_equal(b.upper, [4000, 20, 4000, 4000, 4000])


@pytest.mark.parametrize("method", ["qp", "minmax"])
def test_limit_aware_methods_run_with_3y_driven_beside_2x(method):
    # 3y driven as well as 2x: 6 actuators, a redundancy of 3, every bound given.
    mech = without_friction(replace_axes(wang2023(), **{"3y": {"active": True}}))
    bounds = {**ALL_BOUNDS, "2x": [-1500.0, 1500.0]}
    options = {"drive_bounds": bounds, "internal_force": 400.0}
    r = inverse_dynamics(mech, paper_trajectory(0.5), method, options)
    assert mech.actuator_names == ("1z", "2x", "2z", "3y", "3z", "4z")
    assert np.all(r.status == SampleStatus.OK), r.message
    check_bounds(r.problem, Allocation(r.f, r.status), options)
