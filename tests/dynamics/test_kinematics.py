import numpy as np
import pytest

from dynamics.kinematics import constraint_residual, joint_state, platform_state
from dynamics.presets import H_DEPTH, L_SPACING, W_SPACING
from dynamics.trajectory import Trajectory, trajectory_from_expressions
from tests.conftest import smooth_motion

#: Round-off on positions of order metres.
ROUND_OFF = 1e-14


def random_poses(n: int, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [rng.uniform(1.0, 1.5, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n)]
    )
    qd = rng.normal(size=(n, 3)) * [0.05, 0.02, 0.02]
    qdd = rng.normal(size=(n, 3)) * [0.1, 0.05, 0.05]
    return Trajectory.from_arrays(np.arange(n, dtype=float), q, qd, qdd)


def test_held_directions_stay_zero(rigid):
    ps = platform_state(rigid, random_poses(500))
    assert np.all(constraint_residual(rigid, ps) < ROUND_OFF)
    assert np.all(np.abs(ps.S[:, 0, :2]) < ROUND_OFF)  # S1x = S1y = 0
    assert np.all(np.abs(ps.S[:, 1, 1]) < ROUND_OFF)  # S2y = 0
    # their rates vanish too
    assert np.all(np.abs(ps.v_S[:, 0, :2]) < ROUND_OFF)
    assert np.all(np.abs(ps.a_S[:, 1, 1]) < ROUND_OFF)


def test_position_matches_paper_closed_form(rigid):
    """x, y from the constraints equal the paper's Eq. 2."""
    tr = random_poses(200, seed=1)
    ps = platform_state(rigid, tr)
    a, b = tr.q[:, 1], tr.q[:, 2]
    l, w, h = L_SPACING, W_SPACING, H_DEPTH
    x = -l * np.cos(b) / 2 + w * np.sin(a) * np.sin(b) / 2 + h * np.cos(a) * np.sin(b)
    y = w * np.cos(a) / 2 - h * np.sin(a)
    np.testing.assert_allclose(ps.P[:, 0], x, atol=ROUND_OFF)
    np.testing.assert_allclose(ps.P[:, 1], y, atol=ROUND_OFF)


def test_rotation_is_orthonormal(rigid):
    ps = platform_state(rigid, random_poses(100, seed=2))
    np.testing.assert_allclose(
        ps.R @ np.swapaxes(ps.R, 1, 2), np.broadcast_to(np.eye(3), ps.R.shape), atol=1e-15
    )
    np.testing.assert_allclose(np.linalg.det(ps.R), 1.0, atol=1e-14)


def test_home_pose_reads_joint_zeros(rigid):
    tr = Trajectory.from_arrays(
        np.array([0.0, 1.0]), np.array([[1.24, 0, 0]] * 2), np.zeros((2, 3)), np.zeros((2, 3))
    )
    js = joint_state(rigid, platform_state(rigid, tr))
    expect = np.array([1.0 if n.endswith("z") else 0.0 for n in rigid.joint_names])
    np.testing.assert_allclose(js.d[0], expect, atol=ROUND_OFF)


def test_rod_heights_satisfy_twist_identity(rigid):
    """d_1z + d_3z = d_2z + d_4z for every pose (MODEL.md §5)."""
    js = joint_state(rigid, platform_state(rigid, random_poses(500, seed=3)))
    i = {n: k for k, n in enumerate(rigid.joint_names)}
    np.testing.assert_allclose(
        js.d[:, i["1z"]] + js.d[:, i["3z"]], js.d[:, i["2z"]] + js.d[:, i["4z"]], atol=ROUND_OFF
    )


def test_worked_displacements_at_t5(rigid):
    """MODEL.md §7 worked values at t = 5 s of Eq. 69."""
    tr = trajectory_from_expressions(
        np.array([5.0, 6.0]), "1.240 + 0.060*sin(t)", "t/300", "t/600"
    )
    js = joint_state(rigid, platform_state(rigid, tr))
    expect = {
        "1z": 0.907049,
        "2z": 0.943799,
        "3z": 0.977963,
        "4z": 0.941213,
        "2x": 0.000153,
        "3x": 0.000438,
        "3y": -0.000285,
        "4y": -0.000285,
        "4x": 0.000285,
    }
    for name, value in expect.items():
        assert js.d[0, rigid.joint_names.index(name)] == pytest.approx(value, abs=1e-6)


def _fd_errors(mech, h):
    t0 = np.linspace(0.0, 6.0, 25)
    m, c, p = (
        joint_state(mech, platform_state(mech, smooth_motion(t0 + dt, seed=4)))
        for dt in (-h, 0.0, h)
    )
    e_v = np.max(np.abs((p.d - m.d) / (2 * h) - c.v))
    e_a = np.max(np.abs((p.v - m.v) / (2 * h) - c.a))
    e_a2 = np.max(np.abs((p.d - 2 * c.d + m.d) / h**2 - c.a))
    return e_v, e_a, e_a2


def test_joint_rates_match_finite_differences(rigid):
    """Central differences converge to the analytic rates at second order."""
    coarse = _fd_errors(rigid, 1e-2)
    fine = _fd_errors(rigid, 5e-3)
    for c, f in zip(coarse, fine, strict=True):
        assert f < 1e-5
        assert c / f == pytest.approx(4.0, rel=0.15)  # O(h²)
