"""The built-in machines against MODEL.md §1–§3 and §8."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.friction import FrictionModel
from dynamics.mechanism import UNIT, Mechanism
from dynamics.pose import PoseCoordinates
from dynamics.presets import PRESETS, default_friction, ppps3, ppps4, preset, wang2023
from posture_align.errors import ConfigError

#: Values are typed in from MODEL.md: equal to round-off.
TOL = 1e-12


def stacks(mech: Mechanism) -> dict[str, tuple[tuple[str, bool, float], ...]]:
    return {
        pos.name: tuple((a.direction, a.active, a.mass) for a in pos.axes)
        for pos in mech.positioners
    }


def test_preset_lists_every_known_name():
    assert set(PRESETS) == {"wang2023", "3ppps", "4ppps"}
    with pytest.raises(ConfigError, match="known: 3ppps, 4ppps, wang2023"):
        preset("5ppps")


def test_3ppps_is_the_machine_of_model_section_8():
    mech = preset("3ppps")
    assert mech == ppps3()
    full = (("x", True, 90.0), ("y", True, 60.0), ("z", True, 35.0))
    assert stacks(mech) == {"A": full, "B": full, "C": full}
    np.testing.assert_allclose(
        mech.anchors, [[-1.5, -0.8, -0.2], [1.5, -0.8, -0.2], [0.0, 0.8, -0.2]], atol=TOL
    )
    np.testing.assert_allclose(
        mech.origins, [[-1.5, -0.8, 0.0], [1.5, -0.8, 0.0], [0.0, 0.8, 0.0]], atol=TOL
    )
    assert mech.platform.mass == 420.0
    np.testing.assert_array_equal(mech.platform.com, np.zeros(3))
    # uniform box 3.4 × 1.9 × 0.2 m of 420 kg: m (b² + c²) / 12, ...
    a, b, c = 3.4, 1.9, 0.2
    expected = 420.0 / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(mech.platform.inertia, expected, rtol=TOL)
    np.testing.assert_allclose(np.diag(mech.platform.inertia), [127.75, 406.0, 530.95], rtol=TOL)
    for pos in mech.positioners:
        assert pos.rod == wang2023().positioners[0].rod
    assert mech.actuator_names == mech.joint_names


def test_3ppps_home_pose_gives_unit_heights_and_zero_carriages():
    """P = (0, 0, 1.2), R = I: d_ij = (S_i − O_i)·n_j is 1.000 for z and 0 for x, y."""
    mech = ppps3()
    P = np.array([0.0, 0.0, 1.2])
    for pos in mech.positioners:
        S = P + np.eye(3) @ pos.anchor
        d = {e: float((S - pos.origin) @ UNIT[e]) for e in "xyz"}
        assert d["z"] == pytest.approx(1.000, abs=TOL)
        assert d["x"] == pytest.approx(0.0, abs=TOL)
        assert d["y"] == pytest.approx(0.0, abs=TOL)


def test_4ppps_is_the_papers_geometry_with_full_active_stacks():
    mech, paper = preset("4ppps"), wang2023()
    assert mech == ppps4()
    full = (("y", True, 35.2), ("x", True, 75.9), ("z", True, 33.3))
    assert stacks(mech) == {n: full for n in "1234"}
    np.testing.assert_array_equal(mech.origins, paper.origins)
    np.testing.assert_array_equal(mech.anchors, paper.anchors)
    assert mech.platform == paper.platform
    assert mech.gravity == paper.gravity
    assert len(mech.actuator_names) == 12


@pytest.mark.parametrize("make", [ppps3, ppps4])
def test_friction_is_the_default_by_activity_and_role(make):
    for pos in make().positioners:
        for k, axis in enumerate(pos.axes):
            assert axis.friction == default_friction(axis.active, rod=k == len(pos.axes) - 1)
            assert axis.friction.model is FrictionModel.COULOMB


def test_a_horizontal_rod_gets_the_rods_normal_load():
    # The rule is the role in the stack (MODEL.md §3: rods Euclidean, carriages the sum of
    # absolute values), not the direction: a z carriage under an x rod is a carriage.
    from dynamics.friction import NormalLoad

    assert default_friction(True, rod=True).normal is NormalLoad.EUCLIDEAN
    assert default_friction(True, rod=False).normal is NormalLoad.SUM_ABS


def test_wang2023_keeps_its_names_and_stacks():
    mech = wang2023()
    assert mech.positioner_names == ("1", "2", "3", "4")
    assert stacks(mech)["3"] == (("y", False, 35.2), ("x", False, 75.9), ("z", True, 33.3))


@pytest.mark.parametrize(
    ("name", "names"),
    [
        ("wang2023", ("z", "alpha", "beta")),
        ("3ppps", ("x", "y", "z", "alpha", "beta", "gamma")),
        ("4ppps", ("x", "y", "z", "alpha", "beta", "gamma")),
    ],
)
def test_each_preset_has_its_coordinates(name, names):
    """The closure's default choice: the paper's z alpha beta (Z_ALPHA_BETA), or all six."""
    from dynamics.pose import FULL_COORDINATES, Z_ALPHA_BETA

    mech = preset(name)
    assert mech.coordinates.names == names
    assert mech.coordinates == (Z_ALPHA_BETA if name == "wang2023" else PoseCoordinates(names))
    assert mech.coordinates.dimension == mech.dof
    assert mech.coordinates.route(mech.closure) == ("paper" if name == "wang2023" else "explicit")
    assert names == Z_ALPHA_BETA.names or names == FULL_COORDINATES
