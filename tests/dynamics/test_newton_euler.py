from dataclasses import replace

import numpy as np
import pytest

from allocation.linear import weighted_pinv_solve
from dynamics.kinematics import platform_state
from dynamics.newton_euler import BranchInertia, inverse_dynamics
from dynamics.presets import PLATFORM_MASS, ROD_MASS
from dynamics.trajectory import Trajectory, paper_trajectory, trajectory_from_expressions
from tests.conftest import smooth_motion

METHODS = ["mp", "wpinv", "dc", "dc-full"]
#: Residual of G f = w: forces of order 2e3 N, double precision.
RESIDUAL_TOL = 1e-9


def paper_at(times):
    return trajectory_from_expressions(
        np.asarray(times, float), "1.240 + 0.060*sin(t)", "t/300", "t/600"
    )


def soften_rod(mech, index, **changes):
    pos = list(mech.positioners)
    pos[index - 1] = replace(pos[index - 1], rod=replace(pos[index - 1].rod, **changes))
    return replace(mech, positioners=tuple(pos))


# MODEL.md §7 worked values (friction off), printed to 1e-3 N.
WORKED = [
    (0.0, "mp", [1700.789, 0.009, 1700.790, 1700.791, 1700.790], 0.0),
    (5.0, "mp", [1717.424, -0.001, 1714.917, 1704.126, 1706.634], 0.0),
    (5.0, "dc", [1717.615, 0.023, 1714.726, 1704.317, 1706.444], 0.382),
    (10.0, "mp", [1719.724, -0.032, 1714.719, 1693.186, 1698.191], 0.0),
    (10.0, "dc", [1720.456, 0.061, 1713.987, 1693.916, 1697.461], 1.468),
]


@pytest.mark.parametrize(("t", "method", "drive", "f_int"), WORKED)
def test_worked_values(rigid, t, method, drive, f_int):
    r = inverse_dynamics(rigid, paper_at([t, t + 1.0]), method)
    np.testing.assert_allclose(r.drive[0], drive, atol=1.5e-3)
    assert r.internal_force[0] == pytest.approx(f_int, abs=1.5e-3)


def test_worked_value_soft_rod(rigid):
    soft = soften_rod(rigid, 3, A=5.5e-3 / 2)
    r = inverse_dynamics(soft, paper_at([5.0, 6.0]), "dc")
    np.testing.assert_allclose(
        r.drive[0], [1430.208, 0.132, 2002.134, 1416.908, 1993.852], atol=1.5e-3
    )
    assert r.internal_force[0] == pytest.approx(574.435, abs=1.5e-3)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("friction", [True, False])
def test_equilibrium_residual_at_round_off(machine, rigid, method, friction):
    mech = machine if friction else rigid
    r = inverse_dynamics(mech, smooth_motion(np.linspace(0, 10, 301), seed=5), method)
    assert r.converged.all()
    assert r.residual.max() < RESIDUAL_TOL
    # the platform's Newton equation, checked on the assembled joint forces
    ps = r.platform
    g = mech.gravity_vector
    lhs = r.joint_force.sum(axis=1) + mech.platform.mass * g + mech.external_force
    np.testing.assert_allclose(lhs, mech.platform.mass * ps.a_P, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_passive_axes_balance_friction(machine, method):
    """T_j · n_j = −F_fr,j on every passive axis, to the fixed-point tolerance."""
    r = inverse_dynamics(machine, smooth_motion(np.linspace(0, 10, 301), seed=6), method)
    for j in np.flatnonzero(~machine.active_mask):
        e = machine.joint_direction[j]
        np.testing.assert_allclose(r.transmitted_force[:, j, e], -r.friction[:, j], atol=1e-8)
    assert np.abs(r.friction[:, ~machine.active_mask]).max() > 1.0  # friction really acts


def test_static_pose_vertical_drives_carry_the_weight(machine):
    tr = Trajectory.from_arrays(
        np.array([0.0, 1.0]),
        np.array([[1.24, 0.01, -0.02]] * 2),
        np.zeros((2, 3)),
        np.zeros((2, 3)),
    )
    for method in METHODS:
        r = inverse_dynamics(machine, tr, method)
        vertical = [k for k, n in enumerate(machine.actuator_names) if n.endswith("z")]
        total = r.drive[:, vertical].sum(axis=1)
        np.testing.assert_allclose(total, (PLATFORM_MASS + 4 * ROD_MASS) * 9.8, rtol=1e-13)


def test_dc_equals_dc_full(machine):
    tr = smooth_motion(np.linspace(0, 10, 201), seed=7)
    for mech in (machine, soften_rod(machine, 2, I=1.0e-6, E=1.5e11)):
        a = inverse_dynamics(mech, tr, "dc")
        b = inverse_dynamics(mech, tr, "dc-full")
        np.testing.assert_allclose(a.joint_force, b.joint_force, atol=1e-8, rtol=1e-10)
        np.testing.assert_allclose(a.drive, b.drive, atol=1e-8, rtol=1e-10)


def test_dc_equals_wpinv_with_compliance_weights(rigid):
    tr = smooth_motion(np.linspace(0, 10, 201), seed=8)
    dc = inverse_dynamics(rigid, tr, "dc")
    wp = inverse_dynamics(rigid, tr, "wpinv", {"weights": dc.problem.compliance})
    np.testing.assert_allclose(wp.f, dc.f, rtol=1e-12, atol=1e-9)


def test_wpinv_with_unit_weights_is_mp(rigid):
    tr = smooth_motion(np.linspace(0, 5, 51), seed=9)
    np.testing.assert_allclose(
        inverse_dynamics(rigid, tr, "wpinv").f,
        inverse_dynamics(rigid, tr, "mp").f,
        rtol=1e-13,
        atol=1e-10,
    )


def test_mp_has_no_internal_force_and_dc_does(rigid):
    tr = paper_trajectory(step=0.1)
    assert inverse_dynamics(rigid, tr, "mp").internal_force.max() < 1e-9
    assert inverse_dynamics(rigid, tr, "dc").internal_force.max() > 1.0


def test_softer_rod_sheds_load_under_dc_only(rigid):
    tr = paper_trajectory(step=0.5)
    k3 = rigid.actuator_names.index("3z")
    soft = soften_rod(rigid, 3, A=5.5e-3 / 4)
    for method, moves in (("dc", True), ("mp", False)):
        before = inverse_dynamics(rigid, tr, method).drive[:, k3]
        after = inverse_dynamics(soft, tr, method).drive[:, k3]
        if moves:
            assert np.all(after < before - 100.0)
        else:
            np.testing.assert_allclose(after, before, rtol=1e-14)


def _energy(mech, tr):
    """Kinetic plus potential energy of the platform and the carriages, J."""
    ps = platform_state(mech, tr)
    plat = mech.platform
    rho = ps.R @ plat.com
    v_C = ps.v_P + np.cross(ps.omega, rho)
    I_b = ps.R @ plat.inertia @ np.swapaxes(ps.R, 1, 2)
    E = 0.5 * plat.mass * np.sum(v_C**2, axis=1)
    E += 0.5 * np.einsum("ni,nij,nj->n", ps.omega, I_b, ps.omega)
    E += plat.mass * mech.gravity * (ps.P[:, 2] + rho[:, 2])
    mu = BranchInertia.of(mech).mu
    for p, pos in enumerate(mech.positioners):
        j = mech.joint_names.index(pos.joint_name(pos.axes[0]))  # ground-most: all parts move
        E += 0.5 * np.sum(mu[j] * ps.v_S[:, p, :] ** 2, axis=1)
        E += mu[j, 2] * mech.gravity * ps.S[:, p, 2]
    return E


@pytest.mark.parametrize("method", METHODS)
def test_power_balance_without_friction(rigid, method):
    """Σ drive·v + F_ext·v_P + M_ext·ω = dE/dt (central differences, O(h²) refinement)."""
    mech = replace(
        rigid,
        external_force=np.array([120.0, -80.0, -300.0]),
        external_moment=np.array([40.0, 25.0, -10.0]),
        platform=replace(rigid.platform, com=np.array([0.3, -0.1, -0.05])),
    )
    t0 = np.linspace(0.5, 8.0, 40)
    r = inverse_dynamics(mech, smooth_motion(t0, seed=10), method)
    act = mech.active_mask
    power = (
        np.sum(r.drive * r.joints.v[:, act], axis=1)
        + r.platform.v_P @ mech.external_force
        + r.platform.omega @ mech.external_moment
    )
    errs = []
    for h in (2e-3, 1e-3):
        dE = (
            _energy(mech, smooth_motion(t0 + h, seed=10))
            - _energy(mech, smooth_motion(t0 - h, seed=10))
        ) / (2 * h)
        errs.append(np.max(np.abs(dE - power)))
    scale = np.max(np.abs(power))
    assert errs[1] < 1e-6 * scale
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


def test_non_converged_samples_are_reported(machine):
    r = inverse_dynamics(machine, smooth_motion(np.linspace(0, 5, 101), seed=11), "dc", max_iter=1)
    assert not r.converged.all()
    r = inverse_dynamics(machine, smooth_motion(np.linspace(0, 5, 101), seed=11), "dc")
    assert r.converged.all() and r.iterations > 1


def test_unknown_method_lists_known(rigid):
    from posture_align.errors import ConfigError

    with pytest.raises(ConfigError, match="known: mp, wpinv, dc, dc-full"):
        inverse_dynamics(rigid, paper_trajectory(step=1.0), "nope")


def test_kernel_minimises_weighted_norm():
    """Any step in the null space of G increases Σ f²/k (independent of the closed form)."""
    rng = np.random.default_rng(12)
    G = rng.normal(size=(50, 6, 8))
    w = rng.normal(size=(50, 6))
    k = rng.uniform(0.1, 2.0, size=(50, 8))
    f = weighted_pinv_solve(G, w, k)
    np.testing.assert_allclose(np.einsum("nrm,nm->nr", G, f), w, atol=1e-10)
    for n in range(50):
        null = np.linalg.svd(G[n])[2][6:].T
        for _ in range(5):
            g = f[n] + null @ rng.normal(size=2) * 0.1
            assert np.sum(g**2 / k[n]) > np.sum(f[n] ** 2 / k[n])


def test_every_stored_status_is_a_sample_status_member(machine):
    from allocation import SampleStatus
    from tests._helpers import CLASH, soft_rod3

    r = inverse_dynamics(machine, smooth_motion(np.linspace(0, 5, 101), seed=11), "dc", max_iter=1)
    r_qp = inverse_dynamics(soft_rod3(machine), paper_trajectory(0.5), "qp", CLASH)
    for status in (r.status, r.friction_status, r_qp.status, r_qp.friction_status):
        assert status.dtype == object
        assert all(type(s) is SampleStatus for s in status)
    assert SampleStatus.FRICTION_NOT_CONVERGED in set(r.friction_status)
    np.testing.assert_array_equal(r.converged, r.friction_status == SampleStatus.OK)
    # the readable values (the status column of forces.csv) are unchanged
    assert {str(s) for s in r_qp.status} == {"ok", "infeasible"}


def _read_only(obj, seen: set[int]) -> None:
    """Make every array reachable from ``obj`` (attributes, fields, sequences) read-only."""
    import dataclasses

    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        obj.flags.writeable = False
        return
    children = list(getattr(obj, "__dict__", {}).values())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        children += [getattr(obj, f.name) for f in dataclasses.fields(obj)]
    if isinstance(obj, list | tuple):
        children += list(obj)
    for child in children:
        _read_only(child, seen)


@pytest.mark.parametrize("friction", [True, False])
def test_every_method_only_reads_a_shared_motion_set_up(machine, rigid, friction):
    # A study's case hands one MotionDynamics to each of its methods: none may
    # write into it (an in-place write would change the next method's forces).
    from allocation import ALLOCATORS
    from dynamics.newton_euler import MotionDynamics

    mech, tr = (machine if friction else rigid), paper_trajectory(step=1.0)
    motion = MotionDynamics(mech, tr)
    _read_only(motion._model, set())
    for method in sorted(ALLOCATORS):
        shared = inverse_dynamics(mech, tr, method, motion=motion)  # raises on a write
        own = inverse_dynamics(mech, tr, method)
        assert shared.platform is motion.platform
        np.testing.assert_array_equal(shared.f, own.f)
        np.testing.assert_array_equal(shared.drive, own.drive)
    with pytest.raises(ValueError, match="another machine or trajectory"):
        inverse_dynamics(mech, paper_trajectory(step=1.0), "dc", motion=motion)
