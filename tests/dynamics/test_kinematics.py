import numpy as np
import pytest

from dynamics.kinematics import constraint_residual, joint_state, platform_state
from dynamics.presets import H_DEPTH, L_SPACING, PPPS3_HOME, W_SPACING
from dynamics.trajectory import Trajectory, trajectory_from_expressions
from tests.conftest import smooth_motion
from tests.dynamics.test_pose import LAYOUT_STACKS, layout, sine_motion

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


# ---------------------------------------------------------------- any layout

#: Central differences with h = 1e-5 s on motions of unit time scale (see
#: tests/dynamics/test_pose.py): truncation ~1e-10, cancellation ~1e-11.
FD_STEP, FD_RATE = 1e-5, 1e-9
#: Closure residual after platform_state, m: the closure's round-off (1e-13 per metre).
CLOSURE_ROUND_OFF = 1e-13


def _layout_states(name, h):
    mech = layout(name)
    t = np.linspace(0.0, 3.0, 41)
    motions = {dt: sine_motion(mech.coordinates, t + dt, seed=6) for dt in (-h, 0.0, h)}
    states = {dt: platform_state(mech, tr) for dt, tr in motions.items()}
    return mech, states, {dt: joint_state(mech, ps) for dt, ps in states.items()}


@pytest.mark.parametrize("name", sorted(LAYOUT_STACKS))
def test_any_layout_closes_and_its_rates_are_finite_differences(name):
    """platform_state of 3ppps, a 4-DOF layout and one whose γ follows from the closure."""
    h = FD_STEP
    mech, ps, js = _layout_states(name, h)
    mid = ps[0.0]
    for state in ps.values():
        assert np.all(constraint_residual(mech, state) <= CLOSURE_ROUND_OFF)
    np.testing.assert_allclose(mid.v_P, (ps[h].P - ps[-h].P) / (2 * h), rtol=0, atol=FD_RATE)
    np.testing.assert_allclose(mid.a_P, (ps[h].v_P - ps[-h].v_P) / (2 * h), rtol=0, atol=FD_RATE)
    skew = np.einsum("nij,nkj->nik", (ps[h].R - ps[-h].R) / (2 * h), mid.R)  # Ṙ Rᵀ = [ω]×
    omega_fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    np.testing.assert_allclose(mid.omega, omega_fd, rtol=0, atol=FD_RATE)
    omega_dot_fd = (ps[h].omega - ps[-h].omega) / (2 * h)
    np.testing.assert_allclose(mid.omega_dot, omega_dot_fd, rtol=0, atol=FD_RATE)
    np.testing.assert_allclose(mid.S, mid.P[:, None] + mid.zeta, rtol=0, atol=0)
    v_fd = (js[h].d - js[-h].d) / (2 * h)
    np.testing.assert_allclose(js[0.0].v, v_fd, rtol=0, atol=FD_RATE)
    np.testing.assert_allclose(js[0.0].a, (js[h].v - js[-h].v) / (2 * h), rtol=0, atol=FD_RATE)


@pytest.mark.parametrize("name", sorted(LAYOUT_STACKS))
def test_joint_displacements_are_the_projections_on_the_axes(name):
    """d_ij = (S_i − O_i)·n_j, in joint-name order, for any layout."""
    mech, ps, js = _layout_states(name, FD_STEP)
    mid = ps[0.0]
    for j, joint in enumerate(mech.joint_names):
        p = mech.positioner_names.index(joint[:-1])
        e = "xyz".index(joint[-1])
        np.testing.assert_array_equal(js[0.0].d[:, j], mid.S[:, p, e] - mech.origins[p, e])


def test_the_3ppps_home_pose_reads_its_joint_zeros():
    """P = (0, 0, 1.2), R = I: every d_z = 1.000, d_x = d_y = 0 (MODEL.md §8)."""
    mech = layout("3ppps")
    home = np.array([PPPS3_HOME] * 2)
    tr = Trajectory.from_arrays(
        np.array([0.0, 1.0]),
        home,
        np.zeros((2, 6)),
        np.zeros((2, 6)),
        coordinates=mech.coordinates,
    )
    js = joint_state(mech, platform_state(mech, tr))
    expect = np.array([1.0 if n.endswith("z") else 0.0 for n in mech.joint_names])
    np.testing.assert_allclose(js.d, np.broadcast_to(expect, js.d.shape), rtol=0, atol=ROUND_OFF)
