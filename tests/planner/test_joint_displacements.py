"""The planner's position-only joint displacements against the full kinematics.

:func:`planner.path.joint_displacements` computes the pose, the joint centres
and d_ij without the rates; :func:`dynamics.kinematics.platform_state` with
zero rates, then :func:`dynamics.kinematics.joint_state`, is the second path
(it shares the pose's rotation and ring sums, by design: the two must agree
bit for bit, so a path's knots and stroke checks do not depend on which is used).
"""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.kinematics import joint_state, platform_state
from dynamics.presets import preset
from dynamics.trajectory import Trajectory, paper_trajectory
from planner.path import joint_displacements
from posture_align.errors import UnreachablePoseError
from tests.dynamics.test_pose import layout


def _full_kinematics(mech, q):
    zero = np.zeros_like(q)
    traj = Trajectory.from_arrays(
        np.arange(q.shape[0], dtype=float), q, zero, zero, "path", mech.coordinates
    )
    return joint_state(mech, platform_state(mech, traj)).d


def _poses(mech, rng, n=300):
    """Poses about the home height: small translations (m) and angles (rad)."""
    names = mech.coordinates.names
    base = np.array([1.2 if c == "z" else 0.0 for c in names])
    scale = np.array([0.02 if c in ("x", "y", "z") else 0.01 for c in names])
    return base + scale * rng.standard_normal((n, len(names)))


@pytest.mark.parametrize("name", ["3ppps", "4ppps"])
def test_equal_to_the_full_kinematics_on_the_presets(name):
    mech = preset(name)
    q = _poses(mech, np.random.default_rng(3))
    d = joint_displacements(mech, q)
    assert d.shape == (q.shape[0], len(mech.joints))
    assert np.array_equal(d, _full_kinematics(mech, q))


def test_equal_on_the_paper_route():
    mech = preset("wang2023")
    q = paper_trajectory(0.01).q
    assert mech.coordinates.route(mech.closure) == "paper"
    assert np.array_equal(joint_displacements(mech, q), _full_kinematics(mech, q))


@pytest.mark.parametrize("name", ["4dof", "gamma3"])
def test_equal_on_the_closure_route(name):
    mech = layout(name)
    assert mech.coordinates.route(mech.closure) == "closure"
    q = _poses(mech, np.random.default_rng(5), n=60)
    d = joint_displacements(mech, q)
    assert np.all(np.isfinite(d))
    assert np.array_equal(d, _full_kinematics(mech, q))


def test_an_unreachable_pose_names_its_sample():
    mech = layout("4dof")  # x, z, alpha, beta given; positioner 1 holds x
    q = _poses(mech, np.random.default_rng(7), n=4)
    q[2, 0] = 3.0  # x = 3 m: S_1·x = O_1·x would need |R λ_1·x| = 3 m, beyond |λ_1|
    with pytest.raises(UnreachablePoseError, match="path at sample 2"):
        joint_displacements(mech, q)
