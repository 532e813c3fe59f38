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


# ---------------------------------------------------------------- any layout
#
# Three layouts built from the 3ppps preset's positioners A, B, C (stacks x, y, z):
# the preset itself (6 DOF, no closure), "4dof" (A lacks x, B lacks y: the
# default choice x z alpha beta leaves y and gamma to the closure) and "gamma3"
# (A only z, C lacks x: three constraints like the paper's, but with the two
# held x joints apart along y, so gamma is not 0 and follows from the closure).

#: Stacks of A, B, C per layout.
LAYOUT_STACKS = {
    "3ppps": ("xyz", "xyz", "xyz"),
    "4dof": ("yz", "xz", "xyz"),
    "gamma3": ("z", "xyz", "yz"),
}
#: Their default choice of independent coordinates (Closure.split()).
LAYOUT_DEFAULTS = {
    "3ppps": FULL_COORDINATES,
    "4dof": ("x", "z", "alpha", "beta"),
    "gamma3": ("z", "alpha", "beta"),
}
#: Closure residual after the solve, m: the closure's round-off (1e-13 per metre).
CLOSURE_ROUND_OFF = 1e-13


def layout(name: str, coordinates: PoseCoordinates | None = None):
    """A machine of :data:`LAYOUT_STACKS` from the 3ppps preset by ``replace``."""
    from dynamics.presets import ppps3

    base = ppps3()
    positioners = tuple(
        replace(pos, axes=tuple(a for a in pos.axes if a.direction in stack))
        for pos, stack in zip(base.positioners, LAYOUT_STACKS[name], strict=True)
    )
    if coordinates is None:
        return replace(base, positioners=positioners)
    return replace(base, positioners=positioners, coordinates=coordinates)


def sine_motion(coordinates: PoseCoordinates, t: np.ndarray, seed: int = 0) -> Trajectory:
    """q_k = base_k + A_k sin(w_k t + φ_k), exact rates; z about 1.2 m, ±0.03 m, ±0.05 rad."""
    rng = np.random.default_rng(seed)
    k = coordinates.dimension
    base = np.array([1.2 if n == "z" else 0.0 for n in coordinates.names])
    amp = np.array([0.03 if n in "xyz" else 0.05 for n in coordinates.names])
    w, ph = rng.uniform(0.5, 2.0, k), rng.uniform(0.0, 2 * np.pi, k)
    s, c = np.sin(np.outer(t, w) + ph), np.cos(np.outer(t, w) + ph)
    return Trajectory.from_arrays(
        t, base + amp * s, amp * w * c, -amp * w**2 * s, coordinates=coordinates
    )


@pytest.mark.parametrize("name", sorted(LAYOUT_STACKS))
def test_the_default_choice_of_each_layout(name):
    mech = layout(name)
    assert mech.coordinates.names == LAYOUT_DEFAULTS[name]
    assert mech.coordinates.derived
    assert mech.dof == mech.coordinates.dimension == 6 - len(mech.closure.held)
    assert f"coordinates {' '.join(LAYOUT_DEFAULTS[name])};" in mech.mobility()


def test_the_routes():
    assert Z_ALPHA_BETA.route(layout("gamma3").closure) == "closure"
    assert layout("3ppps").coordinates.route(layout("3ppps").closure) == "explicit"
    four = layout("4dof")
    assert four.coordinates.route(four.closure) == "closure"
    explicit = PoseCoordinates(("z", "alpha", "beta", "gamma"))
    assert explicit.route(four.closure) == "explicit"


@pytest.mark.parametrize(
    ("name", "names", "why"),
    [
        ("4dof", ("z", "alpha", "beta"), "are 3; the closure leaves 4 degrees of freedom"),
        ("3ppps", ("x", "y", "z", "alpha", "beta"), "are 5; the closure leaves 6"),
        ("4dof", ("x", "y", "alpha", "beta"), "J_d of the dependent z gamma is singular"),
        ("gamma3", ("x", "y", "alpha"), "J_d of the dependent z beta gamma is singular"),
    ],
)
def test_a_choice_that_does_not_fit_the_layout_is_refused_naming_the_cause(name, names, why):
    with pytest.raises(ConfigError, match=why):
        layout(name, PoseCoordinates(names))


def test_a_given_choice_is_kept_by_replace_and_the_default_is_chosen_anew(rigid):
    from dynamics.mechanism import replace_axes, without_friction

    given = layout("4dof", PoseCoordinates(("z", "alpha", "beta", "gamma")))
    assert given.coordinates.names == ("z", "alpha", "beta", "gamma")
    assert not given.coordinates.derived
    assert without_friction(given).coordinates == given.coordinates
    assert replace_axes(given, Az={"mass": 40.0}).coordinates == given.coordinates
    assert without_friction(rigid).coordinates == Z_ALPHA_BETA
    six = replace(layout("4dof"), positioners=layout("3ppps").positioners)
    assert six.coordinates.names == FULL_COORDINATES


def test_the_general_path_is_the_closed_form_on_the_paper_machine(rigid):
    """dynamics.closure's Newton solve equals the paper's closed form (Eq. 2) to 1e-12."""
    from dynamics.closure import ClosedCoordinates

    q, qd, qdd = random_state(300, seed=7)
    pr = Z_ALPHA_BETA.rates(q, qd, qdd, rigid.closure)
    cp = ClosedCoordinates(rigid.closure, Z_ALPHA_BETA.names).solve(q, qd, qdd)
    for name in ("R", "P", "v_P", "a_P", "omega", "omega_dot"):
        np.testing.assert_allclose(getattr(cp, name), getattr(pr, name), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cp.q[:, 5], 0.0, rtol=0, atol=1e-12)  # γ ≡ 0
    q6, qd6, qdd6 = Z_ALPHA_BETA.full_rates(q, qd, qdd, rigid.closure)
    np.testing.assert_array_equal(q6, Z_ALPHA_BETA.full(q, rigid.closure))
    for mine, solved in ((q6, cp.q), (qd6, cp.qd), (qdd6, cp.qdd)):
        np.testing.assert_allclose(mine, solved, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(LAYOUT_STACKS))
def test_full_rates_are_finite_differences_of_the_solved_pose(name):
    """q̇6, q̈6 of any layout against central differences of full(); the pose agrees."""
    mech = layout(name)
    coords = mech.coordinates
    t = np.linspace(0.0, 3.0, 31)
    h, h2 = FD_STEP, FD_STEP_2
    motion = {dt: sine_motion(coords, t + dt, seed=3) for dt in (-h2, -h, 0.0, h, h2)}
    full = {dt: coords.full(tr.q, mech.closure) for dt, tr in motion.items()}
    mid = motion[0.0]
    q6, qd6, qdd6 = coords.full_rates(mid.q, mid.qd, mid.qdd, mech.closure)
    np.testing.assert_array_equal(q6, full[0.0])
    np.testing.assert_allclose(qd6, (full[h] - full[-h]) / (2 * h), rtol=0, atol=FD_RATE)
    second = (full[h2] - 2 * full[0.0] + full[-h2]) / h2**2
    np.testing.assert_allclose(qdd6, second, rtol=0, atol=FD_SECOND_RATE)
    P, R = coords.pose(mid.q, mech.closure)
    np.testing.assert_allclose(P, q6[:, :3], rtol=0, atol=ROUND_OFF)
    from dynamics.closure import rotation as rotation6

    np.testing.assert_allclose(R, rotation6(*q6[:, 3:].T), rtol=0, atol=ROUND_OFF)
    residual = mech.closure.residual(q6)
    assert np.abs(residual).max(initial=0.0) <= CLOSURE_ROUND_OFF
    if name == "gamma3":
        assert np.abs(q6[:, 5]).max() > 1e-3  # γ really follows from the closure


@pytest.mark.parametrize(
    ("name", "names"),
    [
        ("3ppps", None),
        ("4dof", ("z", "alpha", "beta", "gamma")),
        ("4dof", ("gamma", "beta", "z", "alpha")),
    ],
)
def test_generic_pose_of_explicit_layouts_is_the_numpy_pose_and_the_casadi_pose(name, names):
    """pose_expr where the dependent coordinates are explicit: R = Rz(γ) Ry(β) Rx(α)."""
    import casadi as ca

    mech = layout(name, None if names is None else PoseCoordinates(names))
    coords = mech.coordinates
    tr = sine_motion(coords, np.linspace(0.0, 4.0, 60), seed=4)
    P, R = coords.pose(tr.q, mech.closure)
    Pg, Rg, zeta = coords.pose_expr(list(tr.q.T), mech.closure, np)
    n = tr.n
    np.testing.assert_allclose(
        np.stack([np.broadcast_to(c, (n,)) for c in Pg], axis=1), P, rtol=0, atol=ROUND_OFF
    )
    entries = np.array([[np.broadcast_to(e, (n,)) for e in row] for row in Rg])
    np.testing.assert_array_equal(np.moveaxis(entries, -1, 0), R)
    from dynamics.closure import rotation as rotation6

    q6 = coords.full(tr.q, mech.closure)
    np.testing.assert_allclose(R, rotation6(*q6[:, 3:].T), rtol=0, atol=ROUND_OFF)
    zeta_np = np.einsum("nij,pj->npi", R, mech.closure.anchors)
    np.testing.assert_allclose(np.moveaxis(np.array(zeta), -1, 0), zeta_np, atol=ROUND_OFF)
    qs = ca.SX.sym("q", coords.dimension)
    Ps, Rs, _ = coords.pose_expr(qs, mech.closure, ca)
    fn = ca.Function("pose", [qs], [ca.vertcat(*Ps), ca.vertcat(*[ca.horzcat(*r) for r in Rs])])
    for k in range(0, n, 15):
        Pk, Rk = fn(tr.q[k])
        np.testing.assert_allclose(np.array(Pk).ravel(), P[k], rtol=0, atol=ROUND_OFF)
        np.testing.assert_allclose(np.array(Rk), R[k], rtol=0, atol=ROUND_OFF)


@pytest.mark.parametrize("name", ["4dof", "gamma3"])
def test_generic_pose_with_an_implicit_closure_is_refused_naming_the_coordinates(name):
    mech = layout(name)
    names = " ".join(mech.coordinates.names)
    with pytest.raises(
        ConfigError, match=rf"coordinates: {names} .*solved symbolically for gamma"
    ):
        mech.coordinates.pose_expr(list(np.zeros((mech.dof, 1))), mech.closure, np)
