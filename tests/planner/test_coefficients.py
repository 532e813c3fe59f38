"""The decomposition drive = a s̈ + b ṡ² + c against a direct evaluation of the model."""

import numpy as np
import pytest

from allocation.bounds import bounds_from_options
from allocation.nullspace import family, nullspace_basis
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from planner.coefficients import path_coefficients
from planner.path import path_from_expressions

# Forces of ~2 kN computed through ~10 floating-point stages: 1e-9 relative.
FORCE_RTOL = 1e-9
PAPER = ("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")


@pytest.mark.parametrize("allocation", ["dc", "mp", "wpinv", "dc-full"])
def test_affine_in_sdd_quadratic_in_sd(rigid, allocation):
    path = path_from_expressions(*PAPER)
    s = np.linspace(0, 1, 60)
    pts = path.evaluate(s)
    coef = path_coefficients(rigid, pts, allocation)
    rng = np.random.default_rng(3)
    sd, sdd = rng.uniform(0, 2, s.size), rng.uniform(-5, 5, s.size)
    traj = Trajectory.from_arrays(
        s, pts.q, pts.dq * sd[:, None], pts.dq * sdd[:, None] + pts.ddq * sd[:, None] ** 2
    )
    direct = inverse_dynamics(rigid, traj, allocation)
    scale = np.abs(direct.drive).max()
    np.testing.assert_allclose(coef.drive(sdd, sd**2), direct.drive, atol=FORCE_RTOL * scale)
    lam = np.einsum("nmd,nm->nd", coef.null_basis, direct.f)
    np.testing.assert_allclose(coef.lam(sdd, sd**2), lam, atol=FORCE_RTOL * scale)
    np.testing.assert_allclose(np.linalg.norm(lam, axis=1), direct.internal_force, atol=1e-9)
    # One basis: the path's λ are the allocations' coordinates of the same forces.
    fam = family(direct.problem, bounds_from_options(direct.problem, {}))
    np.testing.assert_allclose(
        coef.lam(sdd, sd**2), fam.coordinates(direct.f), atol=FORCE_RTOL * scale
    )
    # Joint kinematics: v = J ṡ, a = J s̈ + h ṡ².
    np.testing.assert_allclose(coef.J * sd[:, None], direct.joints.v, atol=1e-14)
    np.testing.assert_allclose(
        coef.J * sdd[:, None] + coef.h * sd[:, None] ** 2, direct.joints.a, atol=1e-12
    )


def test_friction_is_switched_off(machine):
    path = path_from_expressions(*PAPER)
    pts = path.evaluate(np.linspace(0, 1, 20))
    a = path_coefficients(machine, pts, "dc")
    b = path_coefficients(without_friction(machine), pts, "dc")
    np.testing.assert_array_equal(a.drive_c, b.drive_c)


def test_J_and_h_are_path_derivatives_of_the_joints(rigid):
    from planner.path import joint_displacements

    path = path_from_expressions(*PAPER)
    s, h = np.linspace(0.05, 0.95, 19), 1e-5
    coef = path_coefficients(rigid, path.evaluate(s), "mp")
    d = [joint_displacements(rigid, path.evaluate(s + k * h).q) for k in (-1, 0, 1)]
    np.testing.assert_allclose(coef.J, (d[2] - d[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(coef.h, (d[2] - 2 * d[1] + d[0]) / h**2, atol=2e-4)


def test_null_basis_is_orthonormal_and_spans_null_G(rigid):
    path = path_from_expressions(*PAPER)
    traj = path.evaluate(np.linspace(0, 1, 50)).trajectory()
    problem = inverse_dynamics(rigid, traj, "mp").problem
    G = problem.G
    N = nullspace_basis(problem.matrix, problem.w)[0]
    np.testing.assert_allclose(G @ N, 0, atol=1e-12)
    np.testing.assert_allclose(
        np.swapaxes(N, 1, 2) @ N, np.broadcast_to(np.eye(2), (50, 2, 2)), atol=1e-12
    )
