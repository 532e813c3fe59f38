"""Inverse dynamics and the linear allocations on layouts other than the paper's (MODEL.md §8).

Each layout is built from the dataclasses (``dataclasses.replace`` of the
``3ppps`` and ``4ppps`` positioners and axes); each motion is a sum of smooth
sines in the machine's own independent coordinates (``mech.coordinates``),
the dependent ones following from the closure. The checks are physics: the
platform's Newton–Euler equations on the assembled joint forces, the power
balance against the energy of the platform and of every carriage (each
moving with the axes at or below it, computed here from the stacks), the
closed-form ``dc`` against the assembled ``dc-full``, every method agreeing
where the redundancy is 0, and the friction fixed point.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.kinematics import platform_state
from dynamics.mechanism import AXIS_INDEX, Mechanism, replace_axes, without_friction
from dynamics.newton_euler import FRICTION_TOL, InverseDynamicsResult, inverse_dynamics
from dynamics.presets import PPPS3_HOME, ppps3, ppps4
from dynamics.trajectory import Trajectory
from tests._helpers import PAPER_HOME, motion

LINEAR = ["mp", "wpinv", "dc", "dc-full"]
#: Residual of G f = w and of the platform's equations: forces of order 2e3 N
#: and levers of order 2 m in double precision give about 1e-12; 1e-9 as in
#: tests/dynamics/test_newton_euler.py.
RESIDUAL_TOL = 1e-9
#: dc against dc-full: two solves of the same linear problem, one 6 × 6 Gram
#: system and one assembled (3 n_pos + 6 + k)-square system, of forces O(2e3) N.
DC_ATOL, DC_RTOL = 1e-8, 1e-10
#: Power balance: central differences of the energy at steps h and h/2; the
#: error must be O(h²) (ratio 4 within 20 %) and below 1e-6 of the power at
#: h = 1e-3 s (the paper machine's test, tests/dynamics/test_newton_euler.py).
POWER_STEPS = (2e-3, 1e-3)
POWER_RTOL = 1e-6


def restack(mech: Mechanism, name: str, directions: str) -> Mechanism:
    """``mech`` with positioner ``name``'s stack made of its axes along ``directions``."""
    positioners = []
    for pos in mech.positioners:
        if pos.name == name:
            by_dir = {a.direction: a for a in pos.axes}
            pos = replace(pos, axes=tuple(by_dir[d] for d in directions))
        positioners.append(pos)
    return replace(mech, positioners=tuple(positioners))


def horizontal_rod() -> Mechanism:
    """3ppps with positioner C's stack z, x, y: its rod is the y axis (home d_Cy = 0)."""
    mech = restack(ppps3(), "C", "zxy")
    positioners = list(mech.positioners)
    c = positioners[2]
    positioners[2] = replace(c, rod=replace(c.rod, home_height=0.0))
    return replace(mech, positioners=tuple(positioners))


def _layouts() -> dict[str, tuple[Mechanism, tuple[float, ...], int, int]]:
    """Layout name → (machine, home pose (x, y, z, α, β, γ), DOF, redundancy r)."""
    base = ppps3()
    return {
        # 6 DOF, one passive axis: m = 8, r = 2
        "3ppps-Bx-passive": (replace_axes(base, Bx={"active": False}), PPPS3_HOME, 6, 2),
        # A lacks x and y (c = 2): 4 DOF x z alpha beta, y and the yaw from closure; r = 2
        "4dof": (
            replace_axes(restack(base, "A", "z"), Cx={"active": False}),
            PPPS3_HOME,
            4,
            2,
        ),
        # B lacks y (c = 1): 5 DOF, the yaw follows from closure; m = 9, r = 3
        "5dof-yaw-closed": (restack(base, "B", "xz"), PPPS3_HOME, 5, 3),
        # three passive axes: m = 6, r = 0, G square
        "3ppps-r0": (
            replace_axes(base, Ax={"active": False}, Ay={"active": False}, Bx={"active": False}),
            PPPS3_HOME,
            6,
            0,
        ),
        # a rod along y (c_A along y, the lateral force across y)
        "3ppps-C-rod-y": (horizontal_rod(), PPPS3_HOME, 6, 3),
        "4ppps": (ppps4(), PAPER_HOME, 6, 6),
    }


LAYOUTS = _layouts()
NAMES = list(LAYOUTS)


def machine(name: str, friction: bool = False) -> Mechanism:
    """The layout ``name`` with its default friction, or with friction off."""
    mech = LAYOUTS[name][0]
    return mech if friction else without_friction(mech)


def run(
    name: str,
    method: str,
    t: np.ndarray,
    seed: int = 0,
    *,
    mech: Mechanism | None = None,
    friction: bool = False,
    options: object = None,
    max_iter: int = 50,
) -> InverseDynamicsResult:
    """Inverse dynamics of layout ``name`` (or of ``mech``) on :func:`motion`."""
    mech = mech or machine(name, friction)
    traj = motion(mech, LAYOUTS[name][1], t, seed)
    return inverse_dynamics(mech, traj, method, options, max_iter=max_iter)


# --------------------------------------------------------------------------- layouts


@pytest.mark.parametrize("name", NAMES)
def test_layout_mobility(name):
    mech, _, dof, r = LAYOUTS[name]
    mech.check_held()
    assert mech.dof == dof == mech.coordinates.dimension
    assert mech.redundancy == r


def test_the_yaw_follows_from_closure():
    """On the 5-DOF layout γ is dependent, and the closure holds S_B on its y plane."""
    mech = machine("5dof-yaw-closed")
    assert "gamma" not in mech.coordinates.names
    r = run("5dof-yaw-closed", "dc", np.linspace(0.0, 6.0, 61), seed=1)
    b = mech.positioner_names.index("B")
    np.testing.assert_allclose(r.platform.S[:, b, 1], mech.origins[b, 1], atol=1e-12)
    np.testing.assert_allclose(r.platform.v_S[:, b, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.platform.a_S[:, b, 1], 0.0, atol=1e-12)
    assert np.ptp(r.platform.omega[:, 2]) > 1e-4  # the platform does turn about z


# --------------------------------------------------------------------------- equilibrium


@pytest.mark.parametrize("method", LINEAR)
@pytest.mark.parametrize("name", NAMES)
def test_equilibrium_at_round_off(name, method):
    """G f = w, and the platform's Newton–Euler equations on the assembled F_i."""
    mech = replace(
        machine(name),
        external_force=np.array([120.0, -80.0, -300.0]),
        external_moment=np.array([40.0, 25.0, -10.0]),
    )
    r = run(name, method, np.linspace(0.0, 8.0, 81), seed=2, mech=mech)
    assert r.residual.max() < RESIDUAL_TOL
    ps, plat = r.platform, mech.platform
    force = r.joint_force.sum(axis=1) + plat.mass * mech.gravity_vector + mech.external_force
    np.testing.assert_allclose(force, plat.mass * ps.a_P, atol=RESIDUAL_TOL)  # CoM at O_t
    I_b = ps.R @ plat.inertia @ np.swapaxes(ps.R, 1, 2)
    moment = np.cross(ps.zeta, r.joint_force).sum(axis=1) + mech.external_moment
    Iw = np.einsum("nij,nj->ni", I_b, ps.omega)
    inertial = np.einsum("nij,nj->ni", I_b, ps.omega_dot) + np.cross(ps.omega, Iw)
    np.testing.assert_allclose(moment, inertial, atol=RESIDUAL_TOL)


# --------------------------------------------------------------------------- power


def _energy(mech: Mechanism, traj: Trajectory) -> np.ndarray:
    """Kinetic plus potential energy of the platform and every carriage, shape (n,), J.

    Carriage k of a stack moves with S_i along the directions of the axes at
    or below it (MODEL.md §8), written out here from the stacks.
    """
    ps = platform_state(mech, traj)
    plat = mech.platform
    rho = ps.R @ plat.com
    v_C = ps.v_P + np.cross(ps.omega, rho)
    I_b = ps.R @ plat.inertia @ np.swapaxes(ps.R, 1, 2)
    E = 0.5 * plat.mass * np.sum(v_C**2, axis=1)
    E += 0.5 * np.einsum("ni,nij,nj->n", ps.omega, I_b, ps.omega)
    E += plat.mass * mech.gravity * (ps.P[:, 2] + rho[:, 2])
    for p, pos in enumerate(mech.positioners):
        for k, axis in enumerate(pos.axes):
            moves = [AXIS_INDEX[a.direction] for a in pos.axes[: k + 1]]
            E += 0.5 * axis.mass * np.sum(ps.v_S[:, p, moves] ** 2, axis=1)
            if AXIS_INDEX["z"] in moves:
                E += axis.mass * mech.gravity * ps.S[:, p, 2]
    return E


@pytest.mark.parametrize("method", LINEAR)
@pytest.mark.parametrize("name", NAMES)
def test_power_balance_without_friction(name, method):
    """Σ drive·v + F_ext·v_P + M_ext·ω = dE/dt, the error O(h²) under step halving."""
    base = machine(name)
    mech = replace(
        base,
        external_force=np.array([120.0, -80.0, -300.0]),
        external_moment=np.array([40.0, 25.0, -10.0]),
        platform=replace(base.platform, com=np.array([0.3, -0.1, -0.05])),
    )
    home = LAYOUTS[name][1]
    t0 = np.linspace(0.5, 8.0, 40)
    r = inverse_dynamics(mech, motion(mech, home, t0, seed=10), method)
    act = mech.active_mask
    power = (
        np.sum(r.drive * r.joints.v[:, act], axis=1)
        + r.platform.v_P @ mech.external_force
        + r.platform.omega @ mech.external_moment
    )
    errs = []
    for h in POWER_STEPS:
        later = _energy(mech, motion(mech, home, t0 + h, seed=10))
        earlier = _energy(mech, motion(mech, home, t0 - h, seed=10))
        errs.append(np.max(np.abs((later - earlier) / (2 * h) - power)))
    assert errs[1] < POWER_RTOL * np.max(np.abs(power))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


# --------------------------------------------------------------------------- allocation


@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_dc_equals_dc_full(name, friction):
    t = np.linspace(0.0, 6.0, 61)
    a = run(name, "dc", t, seed=3, friction=friction)
    b = run(name, "dc-full", t, seed=3, friction=friction)
    np.testing.assert_allclose(a.joint_force, b.joint_force, atol=DC_ATOL, rtol=DC_RTOL)
    np.testing.assert_allclose(a.drive, b.drive, atol=DC_ATOL, rtol=DC_RTOL)


@pytest.mark.parametrize("name", [n for n in NAMES if LAYOUTS[n][3] > 0])
def test_dc_is_the_compliance_weighted_solution_and_mp_has_no_internal_force(name):
    t = np.linspace(0.0, 6.0, 31)
    dc = run(name, "dc", t, seed=4)
    wp = run(name, "wpinv", t, seed=4, options={"weights": dc.problem.compliance})
    np.testing.assert_allclose(wp.f, dc.f, rtol=1e-12, atol=1e-9)
    assert run(name, "mp", t, seed=4).internal_force.max() < 1e-9
    assert dc.internal_force.max() > 1e-3  # the rods' compliances differ across and along


def test_every_method_agrees_without_redundancy():
    """r = 0: G is square, so every method (limit-aware ones included) returns G⁻¹ w."""
    t = np.linspace(0.0, 6.0, 31)
    name = "3ppps-r0"
    ref = run(name, "mp", t, seed=5)
    rng = np.random.default_rng(0)
    weights = rng.uniform(0.1, 10.0, size=ref.f.shape[1])
    cases = [("wpinv", {"weights": weights}), ("dc", None), ("dc-full", None)]
    cases += [("qp", None), ("minmax", None)]
    for method, options in cases:
        r = run(name, method, t, seed=5, options=options)
        np.testing.assert_allclose(r.f, ref.f, rtol=1e-12, atol=1e-9, err_msg=method)
        assert r.internal_force.max() < 1e-9
    G = ref.problem.G
    np.testing.assert_allclose(
        np.linalg.solve(G, ref.problem.w[..., None])[..., 0], ref.f, rtol=1e-12, atol=1e-9
    )


def test_without_redundancy_an_unmet_bound_is_reported_by_name():
    t = np.linspace(0.0, 3.0, 7)
    ref = run("3ppps-r0", "mp", t, seed=5)
    k = ref.actuators.index("Cz")
    bound = float(ref.drive[:, k].min()) - 50.0
    for method in ("qp", "minmax"):
        r = run("3ppps-r0", method, t, seed=5, options={"drive_bounds": {"Cz": [-4000, bound]}})
        assert (r.status == "infeasible").all()
        assert f"drive Cz upper {bound:g} N cannot hold" in r.message
        np.testing.assert_allclose(r.f, ref.f, rtol=1e-12, atol=1e-9)


# --------------------------------------------------------------------------- the rod's axis


def test_dc_compliance_follows_the_rod_axis_and_the_servo():
    """C's rod is along y: c_A along y, c_L across it, from d_Cy; Cx's servo adds along x."""
    servo = 2e-8
    mech = replace_axes(machine("3ppps-C-rod-y"), Cx={"servo_compliance": servo})
    r = run("3ppps-C-rod-y", "dc", np.linspace(0.0, 4.0, 21), seed=6, mech=mech)
    c = mech.positioner_names.index("C")
    rod = mech.positioners[c].rod
    c_lat, c_ax = rod.compliance(r.joints.d[:, mech.joint_index("Cy")])
    got = r.problem.compliance_full[:, 3 * c : 3 * c + 3]
    np.testing.assert_allclose(got[:, 1], c_ax, rtol=1e-15)
    np.testing.assert_allclose(got[:, 0], c_lat + servo, rtol=1e-15)
    np.testing.assert_allclose(got[:, 2], c_lat, rtol=1e-15)
    assert np.all(c_ax < 0.1 * c_lat)  # so the axial direction is the stiff one


def test_lateral_force_is_across_each_rods_axis():
    name = "3ppps-C-rod-y"
    r = run(name, "dc", np.linspace(0.0, 4.0, 21), seed=7)
    F = r.joint_force
    mech = machine(name)
    c = mech.positioner_names.index("C")
    np.testing.assert_array_equal(r.lateral_force[:, c], np.hypot(F[:, c, 0], F[:, c, 2]))
    for p in range(c):
        np.testing.assert_array_equal(r.lateral_force[:, p], np.hypot(F[:, p, 0], F[:, p, 1]))
    assert r.lateral_force[:, c].min() > 1e3  # C's rod carries its share of the weight across


# --------------------------------------------------------------------------- friction


@pytest.mark.parametrize("name", NAMES)
def test_friction_fixed_point_converges(name):
    """With the default friction the fixed point settles, and every passive axis balances it."""
    mech = machine(name, friction=True)
    r = run(name, "dc", np.linspace(0.0, 6.0, 121), seed=8, mech=mech)
    assert r.converged.all()
    assert r.residual.max() < RESIDUAL_TOL
    passive = np.flatnonzero(~mech.active_mask)
    for j in passive:
        e = mech.joint_direction[j]
        balance = r.transmitted_force[:, j, e] + r.friction[:, j]
        assert np.abs(balance).max() <= FRICTION_TOL + 1e-12 * np.abs(r.friction[:, j]).max()
    assert np.abs(r.friction).max() > 1.0  # friction really acts
    if passive.size:
        assert np.abs(r.friction[:, passive]).max() > 1.0
    one = run(name, "dc", np.linspace(0.0, 6.0, 121), seed=8, mech=mech, max_iter=1)
    assert not one.converged.all() and r.iterations > 1


@pytest.mark.parametrize("name", NAMES)
def test_normal_load_is_the_guide_reaction_across_each_axis(name):
    """N_j from T_j = F_i + Σ m_k (a_k − g) over the carriages j moves, written out per stack.

    Carriage k accelerates with a_S along the directions at or below it; the
    guide of axis j reacts T_j's components across n_j, j's own direction,
    whose norm is the axis's setting (Euclidean for a rod, sum for a carriage).
    """
    mech = machine(name, friction=True)
    r = run(name, "dc", np.linspace(0.0, 6.0, 61), seed=9, mech=mech)
    g = mech.gravity_vector
    for j, (p, k) in enumerate(mech.joints):
        axes = mech.positioners[p].axes
        T = r.joint_force[:, p, :].copy()
        for m in range(k, len(axes)):
            moves = [AXIS_INDEX[a.direction] for a in axes[: m + 1]]
            a_m = np.zeros_like(T)
            a_m[:, moves] = r.platform.a_S[:, p, moves]
            T += axes[m].mass * (a_m - g)
        np.testing.assert_allclose(r.transmitted_force[:, j], T, rtol=1e-12, atol=1e-9)
        across = np.delete(T, AXIS_INDEX[axes[k].direction], axis=1)
        euclidean = axes[k].friction.normal == "euclidean"
        N = np.hypot(across[:, 0], across[:, 1]) if euclidean else np.abs(across).sum(axis=1)
        np.testing.assert_allclose(r.normal_load[:, j], N, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_allocators_see_the_layouts_unknowns(name):
    """The allocation problem's columns are every component not along a passive axis."""
    mech = machine(name)
    r = run(name, "mp", np.linspace(0.0, 1.0, 3))
    assert r.problem.component_names == mech.component_names
    assert r.f.shape == (3, mech.n_unknowns) and r.drive.shape == (3, len(mech.actuator_names))
