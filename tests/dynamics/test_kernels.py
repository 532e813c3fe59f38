"""The compiled rigid-body kernels and the whole inverse dynamics against the numpy reference.

:mod:`dynamics.kernels` and :mod:`allocation.kernels` replace numpy passes
by numba kernels (:data:`allocation.kernels.COMPILED`). Each kernel is
compared with its numpy reference on the machines' own motions, and the
whole inverse dynamics with every kernel compiled against the one with none:
the paper's machine (closed-form pose), ``3ppps`` and ``4ppps`` (explicit),
a 5-DOF layout whose yaw follows from the closure (Newton), and the paper's
machine with an off-centre centre of mass and external loads (the terms the
presets leave at zero), each with friction off and with its default friction.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from allocation import kernels as allocation_kernels
from dynamics import force_kernels, kernels
from dynamics.kinematics import platform_state
from dynamics.mechanism import Mechanism, without_friction
from dynamics.newton_euler import BranchInertia, inverse_dynamics, normal_loads
from dynamics.pose import angular_rates, rotation
from dynamics.presets import PPPS3_HOME, ppps3, ppps4, wang2023
from tests._helpers import PAPER_HOME, motion

#: Round-off between two orders of the same sums: the kernels' results are
#: O(1) to O(1e4) (m, N); a few ulps of the largest value of each array,
#: grown by the 6 × 6 solves' condition (below 1e4 on these machines).
RTOL = 1e-12
#: With friction, the fixed point stops within FRICTION_TOL = 1e-9 N: two paths
#: that differ by round-off may stop one iteration apart, within that tolerance.
FRICTION_ATOL = 1e-8


def loaded_paper() -> Mechanism:
    """The paper's machine with its centre of mass off O_t and external loads."""
    mech = wang2023()
    platform = replace(mech.platform, com=np.array([0.12, -0.07, 0.05]))
    return replace(
        mech,
        platform=platform,
        external_force=np.array([150.0, -80.0, -400.0]),
        external_moment=np.array([30.0, 55.0, -20.0]),
    )


def yaw_closed() -> Mechanism:
    """3ppps with B's stack x, z (no y): 5 DOF, the yaw solved from the closure."""
    base = ppps3()
    positioners = list(base.positioners)
    positioners[1] = replace(positioners[1], axes=(positioners[1].axes[0], positioners[1].axes[2]))
    return replace(base, positioners=tuple(positioners))


MACHINES = {
    "wang2023": (wang2023, PAPER_HOME),
    "3ppps": (ppps3, PPPS3_HOME),
    "4ppps": (ppps4, PAPER_HOME),
    "5dof-yaw-closed": (yaw_closed, PPPS3_HOME),
    "paper-com-loads": (loaded_paper, PAPER_HOME),
}
#: One full block and a remainder, on an uneven grid of 5 s.
T = np.linspace(0.0, 5.0, 2 * allocation_kernels.BLOCK + 23)
T_SAMPLES = T.size


@pytest.fixture(autouse=True)
def every_size_compiled(monkeypatch):
    """The compiled path at any sample count (these motions are below MIN_SAMPLES)."""
    monkeypatch.setattr(allocation_kernels, "COMPILED", True)
    monkeypatch.setattr(allocation_kernels, "MIN_SAMPLES", 0)


@pytest.fixture
def numpy_path(monkeypatch):
    """Run the numpy reference everywhere (True) or the compiled kernels (False)."""

    def use(flag: bool) -> None:
        monkeypatch.setattr(allocation_kernels, "COMPILED", not flag)

    return use


def case(name: str, friction: bool):
    build, home = MACHINES[name]
    mech = build() if friction else without_friction(build())
    return mech, motion(mech, home, T, seed=3)


def close(actual, expected, atol=0.0):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape
    scale = np.max(np.abs(expected), initial=0.0)
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=atol + RTOL * scale)


@pytest.mark.parametrize("name", MACHINES)
def test_the_kinematic_kernels_are_the_numpy_reference(name, numpy_path):
    mech, traj = case(name, friction=False)
    numpy_path(True)
    ref = platform_state(mech, traj)
    numpy_path(False)
    ps = platform_state(mech, traj)
    for f in fields(ps):
        close(getattr(ps, f.name), getattr(ref, f.name))
    rates = kernels.ring_rates(ps.R, ps.omega, ps.omega_dot, mech.closure.anchors)
    expected = kernels.ring_rates_numpy(ps.R, ps.omega, ps.omega_dot, mech.closure.anchors)
    for got, want in zip(rates, expected, strict=True):
        close(got, want)
        assert got.strides == want.strides  # the samples last, as the reference stores them


@pytest.mark.parametrize("name", MACHINES)
def test_the_newton_euler_kernel_is_the_numpy_reference(name):
    mech, traj = case(name, friction=False)
    ps = platform_state(mech, traj)
    inertia, g = BranchInertia.of(mech), mech.gravity_vector
    plat = mech.platform
    args = (
        ps.R,
        ps.P,
        ps.a_P,
        ps.omega,
        ps.omega_dot,
        ps.S,
        ps.a_S,
        (plat.mass, plat.com, plat.inertia, g, mech.external_force, mech.external_moment),
        (mech.joint_positioner, inertia.mu, inertia.mass[:, None] * g),
    )
    got = force_kernels.wrench_levers_loads(*args)
    want = force_kernels.wrench_levers_loads_numpy(*args)
    for a, b in zip(got, want, strict=True):
        close(a, b)
    # the loads are the same products and differences: equal bit for bit
    np.testing.assert_array_equal(got[2], want[2])


@pytest.mark.parametrize("friction", [False, True], ids=["friction-off", "friction-on"])
@pytest.mark.parametrize("name", MACHINES)
@pytest.mark.parametrize("method", ["dc", "mp"])
def test_the_inverse_dynamics_compiled_is_the_numpy_reference(name, friction, method, numpy_path):
    mech, traj = case(name, friction)
    numpy_path(True)
    ref = inverse_dynamics(mech, traj, method)
    numpy_path(False)
    got = inverse_dynamics(mech, traj, method)
    atol = FRICTION_ATOL if friction else 0.0
    assert abs(got.iterations - ref.iterations) <= (1 if friction else 0)
    for field in (
        "joint_force",
        "transmitted_force",
        "normal_load",
        "friction",
        "drive",
        "f",
    ):
        close(getattr(got, field), getattr(ref, field), atol=atol)
    # ‖f_int‖ is a difference of forces O(1e3) N, small where dc is nearly mp:
    # its round-off is that of the forces, not of its own size
    close(got.internal_force, ref.internal_force, atol=atol + RTOL * np.max(np.abs(ref.f)))
    assert np.all(got.residual < 1e-9) and np.all(ref.residual < 1e-9)
    np.testing.assert_array_equal(got.status, ref.status)
    np.testing.assert_array_equal(got.friction_status, ref.friction_status)
    for f in fields(got.platform):
        close(getattr(got.platform, f.name), getattr(ref.platform, f.name))
    close(got.joints.d, ref.joints.d)
    close(got.problem.w, ref.problem.w, atol=atol)


def test_the_paper_machine_friction_off_has_the_centre_of_mass_terms():
    # the loaded machine differs from the paper's in w: the kernel's ρ terms are exercised
    mech, traj = case("paper-com-loads", friction=False)
    plain, _ = case("wang2023", friction=False)
    w = inverse_dynamics(mech, traj, "dc").problem.w
    w0 = inverse_dynamics(plain, traj, "dc").problem.w
    assert np.max(np.abs(w - w0)) > 10.0


def test_the_paper_rotation_and_rates_kernel_is_the_reference_bit_for_bit():
    rng = np.random.default_rng(7)
    q, qd, qdd = (rng.uniform(-0.5, 0.5, (T.size, 3)) for _ in range(3))
    R, omega, omega_dot = kernels.paper_rates(
        q[:, 1], q[:, 2], qd[:, 1], qd[:, 2], qdd[:, 1], qdd[:, 2]
    )
    np.testing.assert_array_equal(R, rotation(q[:, 1], q[:, 2]))
    expected = angular_rates(q[:, 2], qd[:, 1], qd[:, 2], qdd[:, 1], qdd[:, 2])
    np.testing.assert_array_equal(omega, expected[0])
    np.testing.assert_array_equal(omega_dot, expected[1])


def test_every_kernel_is_compiled_once_one_runs():
    # a kernel left a Python function would give the same numbers, 100 × slower
    mech, traj = case("wang2023", friction=False)
    inverse_dynamics(mech, traj, "dc")
    for module, count in ((kernels, 4), (force_kernels, 3)):
        names = [n for n in vars(module) if n.startswith("_") and n.endswith("_c")]
        assert len(names) == count
        assert all(hasattr(getattr(module, n), "py_func") for n in names), names


@pytest.mark.parametrize("name", ["wang2023", "paper-com-loads", "3ppps"])
def test_the_allocation_problem_kernel_is_the_reference_bit_for_bit(name):
    from dynamics.newton_euler import _Model

    mech, traj = case(name, friction=True)
    model = _Model(mech, traj)
    friction = np.random.default_rng(5).normal(size=(len(mech.joints), traj.n)) * 30.0
    pj, aj, jd = model.passive_joints, model.active_joints, mech.joint_direction
    args = (
        model.load_soa.reshape(-1, traj.n),
        friction,
        model.w_rows,
        model.matrix.lever_soa,
        (pj, 3 * pj + jd[pj], model.passive),
        (aj, 3 * aj + jd[aj]),
        3 * len(mech.positioners),
    )
    got, want = (
        force_kernels.known_wrench_offset(*args),
        force_kernels.known_wrench_offset_numpy(*args),
    )
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert pj.size == 0 or np.any(got[0] != 0.0)


@pytest.mark.parametrize("name", ["wang2023", "3ppps", "5dof-yaw-closed"])
def test_the_guide_loads_kernel_is_the_reference_bit_for_bit(name, numpy_path):
    # the paper's machine has both norms: Euclidean on the rods, sum of |·| below
    mech, _ = case(name, friction=True)
    T = np.random.default_rng(8).normal(size=(T_SAMPLES, len(mech.joints), 3)) * 1e3
    got = normal_loads(mech, T)
    numpy_path(True)
    np.testing.assert_array_equal(got, normal_loads(mech, T))
    assert got.shape == (T_SAMPLES, len(mech.joints)) and np.all(got > 0.0)
