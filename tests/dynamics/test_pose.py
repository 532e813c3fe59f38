"""The pose coordinates as one object: names, the pose and its rates (dynamics.pose)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import Axis
from dynamics.pose import FULL_COORDINATES, Z_ALPHA_BETA, PoseCoordinates
from dynamics.presets import H_DEPTH, L_SPACING, W_SPACING
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError
from tests.conftest import smooth_motion

#: Round-off on positions and rates of order metres (per second, per second squared).
ROUND_OFF = 1e-13
#: Central differences on motions of unit time scale and amplitude ≲ 1 m: a first
#: difference with h = 1e-5 s has truncation ~h² ≈ 1e-10 and cancellation
#: ~1e-16 / h ≈ 1e-11; a second difference with h = 1e-3 s has truncation
#: ~h² ≈ 1e-6 times a fourth derivative of order 1e-2, cancellation ~1e-16 / h² ≈ 1e-10.
FD_STEP, FD_RATE = 1e-5, 1e-9
FD_STEP_2, FD_SECOND_RATE = 1e-3, 1e-7


def random_state(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [rng.uniform(1.0, 1.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)]
    )
    return q, rng.normal(size=(n, 3)), rng.normal(size=(n, 3))


def test_names_dimension_and_full_coordinates():
    assert Z_ALPHA_BETA.names == ("z", "alpha", "beta")
    assert Z_ALPHA_BETA.dimension == 3
    assert Z_ALPHA_BETA.full_names == FULL_COORDINATES == ("x", "y", "z", "alpha", "beta", "gamma")
    assert Z_ALPHA_BETA.dependent == ("x", "y", "gamma")
    assert Z_ALPHA_BETA.index("beta") == 2
    with pytest.raises(ConfigError, match="unknown coordinate 'gamma'"):
        Z_ALPHA_BETA.index("gamma")


def test_default_of_the_mechanism_and_the_trajectory(rigid):
    assert rigid.coordinates == Z_ALPHA_BETA
    assert rigid.coordinates.derived and not Z_ALPHA_BETA.derived
    assert Z_ALPHA_BETA.route(rigid.closure) == "paper"
    traj = smooth_motion(np.linspace(0.0, 1.0, 3))
    assert traj.coordinates == rigid.coordinates


@pytest.mark.parametrize(
    ("names", "why"),
    [
        (("z", "alpha", "delta"), "distinct names among"),
        (("z", "z", "beta"), "distinct names among"),
    ],
)
def test_other_coordinates_are_refused_by_name(names, why):
    with pytest.raises(ConfigError, match=why):
        PoseCoordinates(names)


def test_rates_are_the_kinematics(rigid):
    """platform_state is the pose object's rates plus the spherical joints."""
    q, qd, qdd = random_state(400)
    pr = Z_ALPHA_BETA.rates(q, qd, qdd, rigid.closure)
    ps = platform_state(rigid, Trajectory.from_arrays(np.arange(400.0), q, qd, qdd))
    for name in ("R", "P", "v_P", "a_P", "omega", "omega_dot", "zeta"):
        np.testing.assert_array_equal(getattr(pr, name), getattr(ps, name))
    np.testing.assert_array_equal(ps.S, pr.P[:, None] + pr.zeta)


def test_pose_is_eq_2_and_the_rates_pose(rigid):
    """x, y of the closure are the paper's Eq. 2; R = Ry(β) Rx(α); pose() = rates() at order 0."""
    q, qd, qdd = random_state(300, seed=1)
    P, R = Z_ALPHA_BETA.pose(q, rigid.closure)
    a, b = q[:, 1], q[:, 2]
    l, w, h = L_SPACING, W_SPACING, H_DEPTH
    x = -l * np.cos(b) / 2 + w * np.sin(a) * np.sin(b) / 2 + h * np.cos(a) * np.sin(b)
    y = w * np.cos(a) / 2 - h * np.sin(a)
    np.testing.assert_allclose(P, np.column_stack([x, y, q[:, 0]]), rtol=0, atol=ROUND_OFF)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    one, nil = np.ones_like(a), np.zeros_like(a)
    Rx = np.stack([one, nil, nil, nil, ca, -sa, nil, sa, ca], axis=1).reshape(-1, 3, 3)
    Ry = np.stack([cb, nil, sb, nil, one, nil, -sb, nil, cb], axis=1).reshape(-1, 3, 3)
    np.testing.assert_allclose(R, Ry @ Rx, rtol=0, atol=ROUND_OFF)
    pr = Z_ALPHA_BETA.rates(q, qd, qdd, rigid.closure)
    np.testing.assert_array_equal(pr.P, P)
    np.testing.assert_array_equal(pr.R, R)
    full = Z_ALPHA_BETA.full(q, rigid.closure)
    np.testing.assert_array_equal(full[:, :3], P)
    np.testing.assert_array_equal(full[:, 3:5], q[:, 1:])
    np.testing.assert_array_equal(full[:, 5], 0.0)


def test_rates_are_finite_differences_of_the_pose(rigid):
    """v_P, a_P and ω, ω̇ against central differences of pose() along a smooth motion."""
    t = np.linspace(0.0, 3.0, 31)
    h, h2 = FD_STEP, FD_STEP_2
    motion = {dt: smooth_motion(t + dt, seed=5) for dt in (-h2, -h, 0.0, h, h2)}
    P, R = {}, {}
    for dt, tr in motion.items():
        P[dt], R[dt] = Z_ALPHA_BETA.pose(tr.q, rigid.closure)
    mid = motion[0.0]
    pr = Z_ALPHA_BETA.rates(mid.q, mid.qd, mid.qdd, rigid.closure)
    v_fd = (P[h] - P[-h]) / (2 * h)
    a_fd = (P[h2] - 2 * P[0.0] + P[-h2]) / h2**2
    np.testing.assert_allclose(pr.v_P, v_fd, rtol=0, atol=FD_RATE)
    np.testing.assert_allclose(pr.a_P, a_fd, rtol=0, atol=FD_SECOND_RATE)
    # Ṙ Rᵀ = [ω]×, global frame.
    skew = np.einsum("nij,nkj->nik", (R[h] - R[-h]) / (2 * h), R[0.0])
    omega_fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    np.testing.assert_allclose(pr.omega, omega_fd, rtol=0, atol=FD_RATE)
    omega = {
        dt: Z_ALPHA_BETA.rates(tr.q, tr.qd, tr.qdd, rigid.closure).omega
        for dt, tr in motion.items()
    }
    np.testing.assert_allclose(
        pr.omega_dot, (omega[h] - omega[-h]) / (2 * h), rtol=0, atol=FD_RATE
    )


def test_a_layout_that_does_not_fit_is_refused(rigid):
    """A machine whose first positioner also moves in x has 4 DOF: z alpha beta refused by name."""
    first = rigid.positioners[0]
    moved = replace(first, axes=(Axis("x", True, 75.9), *first.axes))
    with pytest.raises(ConfigError, match="are 3; the closure leaves 4 degrees of freedom"):
        replace(rigid, positioners=(moved, *rigid.positioners[1:]), coordinates=Z_ALPHA_BETA)
    # the default choice is re-derived by replace: x joins the independent coordinates
    loose = replace(rigid, positioners=(moved, *rigid.positioners[1:]))
    assert loose.coordinates.names == ("x", "z", "alpha", "beta")
    with pytest.raises(ConfigError, match="do not follow from held joints in closed form"):
        Z_ALPHA_BETA.holding(loose.closure)
    with pytest.raises(ConfigError, match="coordinates z alpha beta do not match"):
        joint_state(loose, platform_state(loose, smooth_motion(np.linspace(0, 1, 3))))


def test_generic_pose_is_the_numpy_pose_and_the_casadi_pose(rigid):
    """pose_expr on numpy columns and on CasADi symbols gives pose()'s P, R and ζ_p."""
    import casadi as ca

    from dynamics.pose import rotation, rotation_entries

    q, _, _ = random_state(200, seed=3)
    P, R = Z_ALPHA_BETA.pose(q, rigid.closure)
    Pg, Rg, zeta = Z_ALPHA_BETA.pose_expr(list(q.T), rigid.closure, np)
    n = q.shape[0]
    column = [np.broadcast_to(c, (n,)) for c in Pg]
    np.testing.assert_allclose(np.stack(column, axis=1), P, rtol=0, atol=ROUND_OFF)
    entries = np.array([[np.broadcast_to(e, (n,)) for e in row] for row in Rg])
    # the rotation is the same formula to the bit, in numpy and in generic form
    np.testing.assert_array_equal(np.moveaxis(entries, -1, 0), R)
    np.testing.assert_array_equal(rotation(q[:, 1], q[:, 2]), R)
    one = rotation_entries(0.3, -0.2)  # scalars too
    np.testing.assert_array_equal(np.array(one, float), rotation(np.array(0.3), np.array(-0.2)))
    zeta_np = np.einsum("nij,pj->npi", R, rigid.closure.anchors)
    np.testing.assert_allclose(np.moveaxis(np.array(zeta), -1, 0), zeta_np, atol=ROUND_OFF)
    qs = ca.SX.sym("q", 3)
    Ps, Rs, _ = Z_ALPHA_BETA.pose_expr(qs, rigid.closure, ca)
    fn = ca.Function("pose", [qs], [ca.vertcat(*Ps), ca.vertcat(*[ca.horzcat(*r) for r in Rs])])
    for k in range(0, n, 40):
        Pk, Rk = fn(q[k])
        np.testing.assert_allclose(np.array(Pk).ravel(), P[k], rtol=0, atol=ROUND_OFF)
        np.testing.assert_allclose(np.array(Rk), R[k], rtol=0, atol=ROUND_OFF)


def test_a_pose_by_name_or_in_order():
    by_order = Z_ALPHA_BETA.vector([1.24, 0.01, 0.02], "plan.start")
    by_name = Z_ALPHA_BETA.vector({"beta": 0.02, "z": 1.24, "alpha": 0.01}, "plan.start")
    np.testing.assert_array_equal(by_order, [1.24, 0.01, 0.02])
    np.testing.assert_array_equal(by_name, by_order)
    for bad in ([1.24, 0.0], {"z": 1.24, "alpha": 0.0}, [1.24, 0.0, float("nan")], "x"):
        with pytest.raises(ConfigError, match=r"plan.goal: .*\[z, alpha, beta\].* of 3 finite"):
            Z_ALPHA_BETA.vector(bad, "plan.goal")
