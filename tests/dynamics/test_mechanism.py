"""The mechanism as data: equality by value, read-only arrays, the joint order."""

from __future__ import annotations

import copy
import pickle
from dataclasses import replace

import numpy as np
import pytest

from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import (
    Axis,
    Mechanism,
    Platform,
    Positioner,
    replace_axes,
    without_friction,
)
from dynamics.presets import ppps3, ppps4, wang2023
from posture_align.errors import ConfigError
from tests.conftest import smooth_motion

PAPER_JOINTS = ("1z", "2x", "2z", "3x", "3y", "3z", "4x", "4y", "4z")


# ---------------------------------------------------------------- equality


def test_equal_machines_compare_equal_and_hash_alike():
    a, b = wang2023(), wang2023()
    assert a == b
    assert hash(a) == hash(b)
    assert len({a, b}) == 1
    assert a.positioners[2] == b.positioners[2]
    assert a.platform == b.platform


def test_a_changed_value_compares_unequal():
    mech = wang2023()
    assert replace_axes(mech, **{"3x": {"mass": 80.0}}) != mech
    assert without_friction(mech) != mech
    assert without_friction(without_friction(mech)) == without_friction(mech)
    moved = replace(mech.positioners[0], origin=mech.positioners[0].origin + [0.0, 0.0, 1e-9])
    assert replace(mech, positioners=(moved, *mech.positioners[1:])) != mech
    assert replace(mech, external_force=np.array([0.0, 0.0, -1.0])) != mech
    heavier = replace(mech.platform, inertia=2 * mech.platform.inertia)
    assert replace(mech, platform=heavier) != mech
    assert mech != "wang2023"


# ---------------------------------------------------------------- read-only


def every_array(mech: Mechanism) -> dict[str, np.ndarray]:
    arrays = {
        "external_force": mech.external_force,
        "external_moment": mech.external_moment,
        "platform.com": mech.platform.com,
        "platform.inertia": mech.platform.inertia,
        "origins": mech.origins,
        "anchors": mech.anchors,
        "active_mask": mech.active_mask,
        "joint_direction": mech.joint_direction,
        "joint_positioner": mech.joint_positioner,
        "closure.origins": mech.closure.origins,
        "closure.anchors": mech.closure.anchors,
    }
    for pos in mech.positioners:
        arrays[f"{pos.name}.origin"] = pos.origin
        arrays[f"{pos.name}.anchor"] = pos.anchor
    return arrays


@pytest.mark.parametrize("make", [wang2023, lambda: without_friction(wang2023())])
def test_every_array_is_read_only(make):
    for name, array in every_array(make()).items():
        assert not array.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 0


@pytest.mark.parametrize(
    "copy_of", [lambda m: pickle.loads(pickle.dumps(m)), copy.deepcopy, copy.copy]
)
def test_copies_stay_equal_and_read_only(copy_of):
    mech = wang2023()
    mech.closure  # noqa: B018 - fill the caches, which are copied too
    other = copy_of(mech)
    assert other == mech
    for name, array in every_array(other).items():
        assert not array.flags.writeable, name


def test_a_cached_value_cannot_go_stale():
    """The arrays are copies: changing the caller's array after construction changes nothing."""
    origin = np.array([0.0, 0.0, 0.0])
    mech = wang2023()
    first = replace(mech.positioners[0], origin=origin)
    mech = replace(mech, positioners=(first, *mech.positioners[1:]))
    before = mech.origins.copy()
    origin[0] = 5.0
    np.testing.assert_array_equal(mech.positioners[0].origin, before[0])
    np.testing.assert_array_equal(mech.origins, before)


def test_replace_builds_read_only_copies():
    mech = wang2023()
    inertia = np.diag([1.0, 2.0, 3.0])
    other = replace(mech, platform=replace(mech.platform, inertia=inertia))
    assert not other.platform.inertia.flags.writeable
    assert other.platform.inertia is not inertia
    assert replace_axes(mech, **{"2x": {"mass": 1.0}}).positioners[1].axes[0].mass == 1.0


def test_arrays_of_the_wrong_shape_are_refused():
    mech = wang2023()
    with pytest.raises(ConfigError, match=r"positioners\.1\.origin: shape \(2,\)"):
        replace(mech.positioners[0], origin=[0.0, 0.0])
    with pytest.raises(ConfigError, match=r"platform\.inertia: shape \(3,\)"):
        Platform(mass=1.0, com=np.zeros(3), inertia=np.ones(3))
    with pytest.raises(ConfigError, match=r"mechanism\.external_force: shape \(4,\)"):
        replace(mech, external_force=np.zeros(4))


# ---------------------------------------------------------------- joint order


def test_paper_joint_order():
    mech = wang2023()
    assert mech.joint_names == PAPER_JOINTS
    assert mech.actuator_names == ("1z", "2x", "2z", "3z", "4z")


def many_positioners(count: int) -> Mechanism:
    """The paper's machine with PPPS positioners 5 .. count added around it."""
    mech = wang2023()
    template = mech.positioners[3]
    extra = tuple(
        replace(
            template,
            name=str(i),
            origin=template.origin + [0.1 * i, 0.0, 0.0],
            anchor=template.anchor + [0.1 * i, 0.0, 0.0],
        )
        for i in range(5, count + 1)
    )
    return replace(mech, positioners=mech.positioners + extra)


def test_joints_are_ordered_by_positioner_then_direction_not_by_text():
    """With 11 positioners, "10z" comes after "9z" and "2x" before "10x", as built."""
    mech = many_positioners(11)
    expected = PAPER_JOINTS + tuple(f"{i}{d}" for i in range(5, 12) for d in "xyz")
    assert mech.joint_names == expected
    assert mech.joint_names.index("2x") < mech.joint_names.index("10x")
    assert [mech.positioners[p].name for p, _ in mech.joints] == [name[:-1] for name in expected]
    assert mech.actuator_names[-3:] == ("9z", "10z", "11z")
    assert mech.joint_index("10y") == expected.index("10y")


def test_joint_order_follows_the_machine_not_the_name():
    """Positioners listed 10, 2: their joints come in that order."""
    mech = wang2023()
    second, fourth = mech.positioners[1], mech.positioners[3]
    ten = replace(fourth, name="10")
    two = replace(second, name="2")
    machine = replace(mech, positioners=(mech.positioners[0], ten, mech.positioners[2], two))
    assert machine.joint_names == ("1z", "10x", "10y", "10z", "3x", "3y", "3z", "2x", "2z")


def test_joint_state_columns_follow_the_joint_names():
    """d of every joint is (S_i − O_i)·n_j of its own positioner, on an 11-positioner machine."""
    mech = without_friction(many_positioners(11))
    ps = platform_state(mech, smooth_motion(np.linspace(0.0, 2.0, 21), seed=3))
    js = joint_state(mech, ps)
    for j, name in enumerate(mech.joint_names):
        p = next(k for k, pos in enumerate(mech.positioners) if pos.name == name[:-1])
        e = "xyz".index(name[-1])
        np.testing.assert_array_equal(js.d[:, j], ps.S[:, p, e] - mech.origins[p, e])


def test_two_positioners_of_the_same_name_are_refused():
    mech = wang2023()
    twin = replace(mech.positioners[3], name="3")
    with pytest.raises(ConfigError, match="name '3' occurs twice"):
        replace(mech, positioners=(*mech.positioners[:3], twin))


def test_a_direction_twice_in_one_stack_is_refused_naming_the_positioner():
    with pytest.raises(ConfigError, match=r"positioners\.7\.axes: direction 'z' twice"):
        Positioner(
            name="7",
            axes=(Axis("z", True, 1.0), Axis("z", True, 1.0)),
            origin=np.zeros(3),
            anchor=np.zeros(3),
        )


# ---------------------------------------------------------------- names


def test_joint_and_component_names_follow_the_positioner_names():
    mech = ppps3()
    assert mech.positioner_names == ("A", "B", "C")
    assert mech.joint_names == ("Ax", "Ay", "Az", "Bx", "By", "Bz", "Cx", "Cy", "Cz")
    assert mech.component_names == tuple(f"F{n}" for n in mech.joint_names)
    assert mech.joint_index("By") == 4


@pytest.mark.parametrize("name", ["", "a/b", "..", "A B", "x" * 33, "ü", 3])
def test_a_name_that_is_not_plain_is_refused(name):
    with pytest.raises(ConfigError, match="letters, digits, '_' or '-'"):
        Positioner(name=name, axes=(Axis("z", True, 1.0),), origin=np.zeros(3), anchor=np.zeros(3))


def test_a_positioner_without_axes_is_refused():
    with pytest.raises(ConfigError, match=r"positioners\.A\.axes: empty"):
        Positioner(name="A", axes=(), origin=np.zeros(3), anchor=np.zeros(3))


# ---------------------------------------------------------------- mobility


@pytest.mark.parametrize(
    ("make", "c", "m", "r"),
    [(wang2023, 3, 8, 2), (ppps3, 0, 9, 3), (ppps4, 0, 12, 6)],
)
def test_constraints_unknowns_and_redundancy(make, c, m, r):
    mech = make()
    assert mech.n_constraints == c
    assert mech.dof == 6 - c
    assert mech.n_unknowns == m == len(mech.component_names)
    assert mech.redundancy == r
    mech.check_held()


def test_wang2023_unknowns_are_the_papers():
    names = wang2023().component_names
    assert names == ("F1x", "F1y", "F1z", "F2x", "F2y", "F2z", "F3z", "F4z")


def with_passive(mech: Mechanism, direction: str) -> Mechanism:
    """``mech`` with every axis along ``direction`` passive."""
    changes = {
        pos.joint_name(a): {"active": False}
        for pos in mech.positioners
        for a in pos.axes
        if a.direction == direction
    }
    return replace_axes(mech, **changes)


@pytest.mark.parametrize("direction", ["x", "y"])
def test_a_platform_free_along_a_direction_is_refused_naming_it(direction):
    mech = with_passive(ppps3(), direction)
    with pytest.raises(ConfigError, match=f"every {direction} axis is passive") as err:
        mech.check_held()
    assert f"nothing holds the platform along {direction}" in str(err.value)
    assert "hold 5 of the 6 wrench directions" in str(err.value)


def test_a_platform_free_in_rotation_is_refused_naming_it():
    """Three full x, y, z stacks with their joints on a line along x: nothing resists
    rotation about that line (6 DOF, no closure: the coordinates are fine)."""
    positioners = tuple(
        Positioner(
            name=n,
            axes=tuple(Axis(d, True, 1.0) for d in "xyz"),
            origin=np.array([x, 0.0, 0.0]),
            anchor=np.array([x, 0.0, 0.0]),
        )
        for n, x in (("A", -1.0), ("B", 0.0), ("C", 1.0))
    )
    mech = Mechanism(positioners=positioners, platform=ppps3().platform)
    with pytest.raises(ConfigError, match="rotation about x"):
        mech.check_held()


def test_a_free_motion_off_the_unit_directions_is_described():
    """Every x axis of 3ppps passive and B's y too: the free motions mix."""
    mech = with_passive(ppps3(), "x")
    mech = replace_axes(mech, By={"active": False}, Cy={"active": False})
    with pytest.raises(ConfigError, match="not held") as err:
        mech.check_held()
    assert "along x" in str(err.value)
    assert "hold 4 of the 6" in str(err.value)


def test_mobility_states_dof_coordinates_actuators_and_redundancy():
    line = wang2023().mobility()
    assert line == (
        "3 DOF (6 - 3 constraints); coordinates z alpha beta; 5 actuators 1z 2x 2z 3z 4z; "
        "8 unknown force components; redundancy r = 2"
    )
    assert "6 DOF (6 - 0 constraints)" in ppps3().mobility()
    assert "redundancy r = 6" in ppps4().mobility()


def test_dependent_constraints_are_refused_on_construction_naming_them():
    """Three z rods only: six constraints of rank 3 (the x and y rows repeat)."""
    positioners = tuple(
        Positioner(
            name=n,
            axes=(Axis("z", True, 1.0),),
            origin=np.array([x, y, 0.0]),
            anchor=np.array([x, y, 0.0]),
        )
        for n, x, y in (("A", -1.0, 0.0), ("B", 1.0, 0.0), ("C", 0.0, 1.0))
    )
    with pytest.raises(ConfigError, match="constraints are dependent at R = I: positioner B"):
        Mechanism(positioners=positioners, platform=ppps3().platform)


def test_mobility_names_the_coordinates_of_any_layout():
    assert "coordinates z alpha beta;" in wang2023().mobility()
    assert "6 DOF (6 - 0 constraints); coordinates x y z alpha beta gamma;" in ppps3().mobility()
