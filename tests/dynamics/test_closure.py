"""The pose of any layout from its closure (dynamics.closure, MODEL.md §8)."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.closure import (
    FULL,
    ClosedCoordinates,
    Closure,
    angular_acceleration,
    angular_velocity,
    rotation,
)
from dynamics.pose import Z_ALPHA_BETA, angular_rates
from dynamics.pose import rotation as rotation_gamma0
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from posture_align.errors import ConfigError

#: Round-off on quantities of order metres (or their rates) built from a few
#: dozen floating-point operations on inputs of order 1–5 m.
ROUND_OFF = 1e-12
#: Closure residual after the solve, m: the solver's own tolerance (1e-13 per metre
#: of layout size, here ≤ 2.2 m).
RESIDUAL = 3e-13
#: Central differences of the solved pose along a motion of unit time scale:
#: first difference with h = 1e-5 s (truncation ~h² ≈ 1e-10, cancellation
#: ~1e-16 / h ≈ 1e-11); second difference with h = 1e-3 s (truncation ~h² ≈ 1e-6
#: times a fourth derivative of order 1, cancellation ~1e-16 / h² ≈ 1e-10).
FD_STEP, FD_RATE = 1e-5, 1e-8
FD_STEP_2, FD_SECOND_RATE = 1e-3, 1e-5

#: MODEL.md §8's 3ppps geometry: λ in the platform frame, O = λ with z = 0.
LAMBDA_3PPPS = np.array([(-1.5, -0.8, -0.2), (1.5, -0.8, -0.2), (0.0, 0.8, -0.2)])
ORIGIN_3PPPS = LAMBDA_3PPPS * (1.0, 1.0, 0.0)
HOME_3PPPS = {"x": 0.0, "y": 0.0, "z": 1.2, "alpha": 0.0, "beta": 0.0, "gamma": 0.0}


def paper_closure() -> Closure:
    m = wang2023()
    return Closure.from_stacks(
        [p.origin for p in m.positioners],
        [p.anchor for p in m.positioners],
        [[a.direction for a in p.axes] for p in m.positioners],
        [p.name for p in m.positioners],
    )


def ppps_closure(stacks: list[str]) -> Closure:
    """The 3ppps geometry with the given stacks (one string of directions per positioner)."""
    return Closure.from_stacks(ORIGIN_3PPPS, LAMBDA_3PPPS, [list(s) for s in stacks], "ABC")


#: Layouts on the 3ppps geometry: (stacks, DOF, default independent names).
LAYOUTS = {
    # 3-PPPS: every stack x, y, z; no constraint.
    "3ppps": (["xyz", "xyz", "xyz"], 6, FULL),
    # A is a PS (z only): S_A held in x and y; 4 DOF. The two rows (1 along x,
    # 1 along y) are independent (their translation columns differ). The default
    # keeps x and makes the yaw γ follow from S_A staying put.
    "A-pinned": (["z", "xyz", "xyz"], 4, ("x", "z", "alpha", "beta")),
    # B lacks y, far (1.5 m) from the centre in x: 5 DOF, γ follows from closure.
    "B-lateral": (["xyz", "xz", "xyz"], 5, ("x", "y", "z", "alpha", "beta")),
}


def random_independent(cc: ClosedCoordinates, n: int, rng: np.random.Generator, spread: float):
    """Independent coordinates near the 3ppps home pose, with random rates."""
    k = cc.dimension
    base = np.array([HOME_3PPPS[name] for name in cc.names or ()])
    q = base + rng.uniform(-spread, spread, (n, k))
    return q, rng.normal(size=(n, k)), rng.normal(size=(n, k))


def smooth_motion(cc: ClosedCoordinates, t: np.ndarray, rng: np.random.Generator, home: dict):
    """q(t) = home + Σ a sin(w t + φ) per independent coordinate, and exact q̇, q̈."""
    k = cc.dimension
    a = rng.uniform(0.02, 0.08, (2, k))
    w = rng.uniform(0.5, 2.0, (2, k))
    ph = rng.uniform(0.0, 2 * np.pi, (2, k))
    base = np.array([home[name] for name in cc.names or ()])
    arg = w[:, None, :] * t[None, :, None] + ph[:, None, :]
    q = base + np.sum(a[:, None] * np.sin(arg), axis=0)
    qd = np.sum(a[:, None] * w[:, None] * np.cos(arg), axis=0)
    qdd = -np.sum(a[:, None] * w[:, None] ** 2 * np.sin(arg), axis=0)
    return q, qd, qdd


# ------------------------------------------------------------------ rotation, ω


def test_rotation_and_rates_reduce_to_section_1_at_gamma_zero():
    rng = np.random.default_rng(0)
    n = 200
    q6 = np.column_stack([rng.normal(size=(n, 3)), rng.uniform(-1, 1, (n, 2)), np.zeros(n)])
    qd6, qdd6 = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    a, b = q6[:, 3], q6[:, 4]
    np.testing.assert_allclose(rotation(a, b, 0 * a), rotation_gamma0(a, b), atol=1e-15)
    omega, omega_dot = angular_rates(b, qd6[:, 3], qd6[:, 4], qdd6[:, 3], qdd6[:, 4])
    qd6[:, 5] = qdd6[:, 5] = 0.0
    np.testing.assert_allclose(angular_velocity(q6, qd6), omega, atol=ROUND_OFF)
    np.testing.assert_allclose(angular_acceleration(q6, qd6, qdd6), omega_dot, atol=ROUND_OFF)


def test_angular_velocity_is_the_rotation_rate_and_its_derivative_exact():
    """Ṙ Rᵀ = [ω]× by central differences of R, and ω̇ by central differences of ω."""
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 3.0, 31)
    c = rng.uniform(-1, 1, (3, 3))

    def angles(t):  # θ(t) = c0 + c1 sin t + c2 t², exact rates below
        return c[0] + c[1] * np.sin(t)[:, None] + c[2] * (t**2)[:, None]

    def full(theta):
        return np.column_stack([np.zeros((theta.shape[0], 3)), theta])

    q6 = full(angles(t))
    qd6 = full(c[1] * np.cos(t)[:, None] + 2 * c[2] * t[:, None])
    qdd6 = full(-c[1] * np.sin(t)[:, None] + 2 * c[2])
    h = FD_STEP
    Rp, Rm = (rotation(*angles(t + s).T) for s in (h, -h))
    W = (Rp - Rm) / (2 * h) @ np.swapaxes(rotation(*angles(t).T), 1, 2)
    omega_fd = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    np.testing.assert_allclose(angular_velocity(q6, qd6), omega_fd, atol=FD_RATE)
    np.testing.assert_allclose(W + np.swapaxes(W, 1, 2), 0.0, atol=FD_RATE)
    qd_at = [full(c[1] * np.cos(t + s)[:, None] + 2 * c[2] * (t + s)[:, None]) for s in (h, -h)]
    wp = angular_velocity(full(angles(t + h)), qd_at[0])
    wm = angular_velocity(full(angles(t - h)), qd_at[1])
    omega_dot = angular_acceleration(q6, qd6, qdd6)
    np.testing.assert_allclose(omega_dot, (wp - wm) / (2 * h), atol=FD_RATE)


# ------------------------------------------------------------------ constraint derivatives


@pytest.mark.parametrize("layout", ["A-pinned", "B-lateral"])
def test_jacobian_and_curvature_against_finite_differences(layout):
    """J by central differences of c; q̇ᵀHq̇ by those of J q̇ and by the ω form."""
    rng = np.random.default_rng(2)
    cl = ppps_closure(LAYOUTS[layout][0])
    n = 50
    q6 = np.column_stack([rng.normal(size=(n, 3)), rng.uniform(-1, 1, (n, 3))])
    qd6 = rng.normal(size=(n, 6))
    h = FD_STEP
    J = cl.jacobian(q6)
    for j in range(6):
        step = np.zeros(6)
        step[j] = h
        fd = (cl.residual(q6 + step) - cl.residual(q6 - step)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, atol=FD_RATE)
    Jqd = [np.einsum("nkj,nj->nk", cl.jacobian(q6 + s * h * qd6), qd6) for s in (1, -1)]
    curvature = cl.curvature(q6, qd6)
    np.testing.assert_allclose(curvature, (Jqd[0] - Jqd[1]) / (2 * h), atol=FD_RATE)
    # and d²c(q + s q̇)/ds² at s = 0, the Hessian's quadratic form itself.
    h = FD_STEP_2
    c_p, c_0, c_m = (cl.residual(q6 + s * h * qd6) for s in (1, 0, -1))
    fd = (c_p - 2 * c_0 + c_m) / h**2  # truncation ~h² |q̇|⁴: relative
    np.testing.assert_allclose(curvature, fd, rtol=FD_SECOND_RATE, atol=FD_SECOND_RATE)


# ------------------------------------------------------------------ the paper's machine


def test_paper_machine_mobility_and_default_choice():
    cl = paper_closure()
    assert [cl.label(k) for k in range(cl.count)] == [
        "positioner 1 along x",
        "positioner 1 along y",
        "positioner 2 along y",
    ]
    assert (cl.rank, cl.degrees_of_freedom) == (3, 3)
    cc = ClosedCoordinates(cl)
    assert cc.names == ("z", "alpha", "beta") == Z_ALPHA_BETA.names
    assert cc.dependent == ("x", "y", "gamma") == Z_ALPHA_BETA.dependent


def _agrees_with_eq2(q, qd, qdd):
    machine = wang2023()
    sol = ClosedCoordinates(paper_closure()).solve(q, qd, qdd)
    ref = Z_ALPHA_BETA.rates(q, qd, qdd, machine.closure)
    assert np.max(np.abs(sol.residual)) <= RESIDUAL
    for name in ("P", "v_P", "a_P", "omega", "omega_dot", "R"):
        np.testing.assert_allclose(getattr(sol, name), getattr(ref, name), atol=ROUND_OFF)
    np.testing.assert_array_equal(sol.q[:, 2:5], q)  # independent coordinates untouched
    for arr in (sol.q, sol.qd, sol.qdd):
        np.testing.assert_allclose(arr[:, 5], 0.0, atol=ROUND_OFF)  # γ ≡ 0


def test_paper_machine_reproduces_eq2_on_random_states():
    rng = np.random.default_rng(3)
    n = 2000
    q = np.column_stack(
        [rng.uniform(1.0, 1.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)]
    )
    _agrees_with_eq2(q, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))


def test_paper_machine_reproduces_eq2_on_the_paper_trajectory():
    traj = paper_trajectory()
    _agrees_with_eq2(traj.q, traj.qd, traj.qdd)


# ------------------------------------------------------------------ other layouts


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_layout_mobility_and_default_choice(layout):
    stacks, dof, names = LAYOUTS[layout]
    cl = ppps_closure(stacks)
    assert cl.degrees_of_freedom == dof == 6 - cl.count
    cc = ClosedCoordinates(cl)
    assert cc.names == names
    assert set(cc.dependent) == set(FULL) - set(names)


def test_six_dof_layout_skips_newton():
    rng = np.random.default_rng(4)
    cc = ClosedCoordinates(ppps_closure(LAYOUTS["3ppps"][0]))
    q, qd, qdd = random_independent(cc, 100, rng, 0.3)
    sol = cc.solve(q, qd, qdd)
    assert sol.iterations == 0 and sol.residual.shape == (100, 0)
    np.testing.assert_array_equal(np.hstack([sol.q, sol.qd, sol.qdd]), np.hstack([q, qd, qdd]))


@pytest.mark.parametrize(
    "layout, names",
    [
        ("A-pinned", None),
        ("A-pinned", ("z", "alpha", "beta", "gamma")),
        ("B-lateral", None),
        ("B-lateral", ("gamma", "z", "alpha", "beta", "x")),
    ],
)
def test_layout_solve_closes_and_rates_match_finite_differences(layout, names):
    """Residual at round-off; q̇, q̈ against central differences of the solved pose,
    with the second difference converging at second order under step halving."""
    rng = np.random.default_rng(5)
    cc = ClosedCoordinates(ppps_closure(LAYOUTS[layout][0]), names)
    t = np.linspace(0.0, 4.0, 41)
    motion = smooth_motion(cc, t, rng, HOME_3PPPS)
    sol = cc.solve(*motion)
    assert np.max(np.abs(sol.residual)) <= RESIDUAL
    assert sol.iterations <= 6
    if "gamma" in cc.dependent:
        assert np.ptp(sol.q[:, 5]) > 1e-2  # a yaw that closure makes, not a zero

    def pose(s):
        return cc.solve(*smooth_motion(cc, t + s, np.random.default_rng(5), HOME_3PPPS)).q

    h = FD_STEP
    np.testing.assert_allclose(sol.qd, (pose(h) - pose(-h)) / (2 * h), atol=FD_RATE)
    errors = []
    for h in (FD_STEP_2 * 4, FD_STEP_2 * 2, FD_STEP_2):
        fd = (pose(h) - 2 * sol.q + pose(-h)) / h**2
        errors.append(np.max(np.abs(sol.qdd - fd)))
    assert errors[-1] <= FD_SECOND_RATE
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5  # ≈ 4: O(h²)
    # The ζ-rates of the held rows vanish: v_S·e = a_S·e = 0 along every constraint.
    p, e = np.array(cc.closure.held).T
    zeta = np.einsum("nij,kj->nki", sol.R, cc.closure.anchors[p])
    w, wd = sol.omega[:, None, :], sol.omega_dot[:, None, :]
    v_S = sol.v_P[:, None, :] + np.cross(w, zeta)
    a_S = sol.a_P[:, None, :] + np.cross(wd, zeta) + np.cross(w, np.cross(w, zeta))
    k = np.arange(len(e))
    np.testing.assert_allclose(v_S[:, k, e], 0.0, atol=ROUND_OFF)
    np.testing.assert_allclose(a_S[:, k, e], 0.0, atol=ROUND_OFF)


def test_the_guess_selects_the_branch():
    """B-lateral's (R λ_B)·y = const has two yaws, near 0 and near π: the guess picks one."""
    rng = np.random.default_rng(6)
    cc = ClosedCoordinates(ppps_closure(LAYOUTS["B-lateral"][0]))
    q, _, _ = random_independent(cc, 20, rng, 0.1)
    near, far = cc.solve(q), cc.solve(q, guess=[0.0, 0.0, 0.0, 0.0, 0.0, np.pi])
    assert np.max(np.abs(near.residual)) <= RESIDUAL and np.max(np.abs(far.residual)) <= RESIDUAL
    assert np.all(np.abs(near.q[:, 5]) < 0.5) and np.all(np.abs(far.q[:, 5] - np.pi) < 1.5)


# ------------------------------------------------------------------ refusals


def test_refuses_the_wrong_number_unknown_or_repeated_names():
    cl = paper_closure()
    with pytest.raises(ConfigError, match="are 2; .* expected 3 names"):
        cl.split(("z", "alpha"))
    with pytest.raises(ConfigError, match="expected distinct names"):
        cl.split(("z", "z", "beta"))
    with pytest.raises(ConfigError, match="expected distinct names"):
        cl.split(("z", "alpha", "roll"))


def test_refuses_a_singular_choice_naming_the_coordinates():
    """x is fixed by closure on the paper's machine; z then is left to nothing."""
    with pytest.raises(ConfigError, match=r"x alpha beta: J_d .* y z gamma is singular.*ties x"):
        ClosedCoordinates(paper_closure(), ("x", "alpha", "beta"))


def test_refuses_dependent_constraints_naming_them():
    """Positioner 3 of the paper's geometry also without y: its row repeats positioner 2's."""
    m = wang2023()
    cl = Closure.from_stacks(
        [p.origin for p in m.positioners],
        [p.anchor for p in m.positioners],
        ["z", "xz", "xz", "yxz"],
        [p.name for p in m.positioners],
    )
    assert (cl.count, cl.rank) == (4, 3)
    with pytest.raises(ConfigError, match="dependent at R = I: positioner 3 along y "):
        ClosedCoordinates(cl)


def test_refuses_a_pose_the_closure_cannot_reach():
    """B-lateral: S_B·y = O_B·y with y given; |y| beyond |λ_B| cannot close."""
    cc = ClosedCoordinates(ppps_closure(LAYOUTS["B-lateral"][0]))
    q = np.tile([0.0, 0.0, 1.2, 0.0, 0.0], (4, 1))
    q[2, 1] = 3.0  # y = 3 m: the yaw would need |Rλ_B·y| = 3.8 m > |λ_B| = 1.71 m
    with pytest.raises(ConfigError, match="sample 2 .* closure cannot reach: residual"):
        cc.solve(q)


def test_refuses_bad_arrays():
    cc = ClosedCoordinates(paper_closure())
    with pytest.raises(ConfigError, match=r"q: expected finite numbers of shape \(n, 3\)"):
        cc.solve(np.zeros((5, 2)))
    with pytest.raises(ConfigError, match="guess"):
        cc.solve(np.zeros((5, 3)), guess=np.zeros(5))
    with pytest.raises(ConfigError, match="closure.held"):
        Closure(np.zeros((2, 3)), np.zeros((2, 3)), ((2, 0),))
