"""The CasADi model against the numpy model, and its derivatives against finite differences.

The two are independent formulations: numpy uses the paper's closed-form rates
(Eqs. 6–13) and a friction fixed point around the allocation, CasADi
differentiates positions along the motion and unrolls the passive-friction
fixed point. With Coulomb friction on every axis (the smooth sign made sharp,
at states whose joint speeds are far from zero) both must give the same
drives, joint forces and joint rates to rounding.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from allocation.linear import weighted_pinv_solve
from dynamics.friction import FrictionModel, FrictionParams
from dynamics.mechanism import replace_axes
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from planner.casadi_model import CasadiModel
from planner.smooth_friction import (
    FrictionSmoothing,
    smooth_abs,
    smooth_friction_force,
    smooth_sign,
)
from tests._helpers import CASADI_RTOL, mapped, random_states

#: Agreement of two formulations of the same model, relative to the force scale (~2e3 N).
RTOL = CASADI_RTOL
#: A smooth sign sharp enough to be the sign at |v| > 1e-6 m/s (tanh(1e8) = 1).
SHARP = FrictionSmoothing(velocity=1e-14, force=1e-9)


def coulomb_everywhere(mech):
    """Every axis Coulomb + viscous, with its own normal-load norm."""
    changes = {}
    for pos in mech.positioners:
        for axis in pos.axes:
            changes[pos.joint_name(axis)] = {
                "friction": FrictionParams(
                    model=FrictionModel.COULOMB,
                    mu_c=0.01,
                    F_c0=2.0,
                    sigma2=30.0,
                    normal=axis.friction.normal,
                )
            }
    return replace_axes(mech, **changes)


@pytest.fixture
def states():
    return random_states(30)


def test_joint_kinematics_match_numpy(rigid, states):
    q, qd, qdd = states
    n = q.shape[0]
    res = inverse_dynamics(rigid, Trajectory.from_arrays(np.arange(n), q, qd, qdd), "mp")
    d, v, a = mapped(CasadiModel(rigid).kinematics, n, q, qd, qdd)
    np.testing.assert_allclose(d, res.joints.d, rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, res.joints.v, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a, res.joints.a, rtol=0, atol=1e-13)


@pytest.mark.parametrize("method", ["dc", "mp"])
def test_drives_and_joint_forces_match_numpy_with_friction(machine, states, method):
    mech = coulomb_everywhere(machine)
    q, qd, qdd = states
    n = q.shape[0]
    res = inverse_dynamics(mech, Trajectory.from_arrays(np.arange(n), q, qd, qdd), method)
    model = CasadiModel(mech, SHARP, friction_passes=8)
    names = model.dynamics.name_out()
    out = dict(zip(names, mapped(model.dynamics, n, q, qd, qdd, res.f), strict=True))
    scale = np.abs(res.drive).max()
    # numpy's f holds the platform in the CasADi model's equations (G f = w) ...
    assert np.abs(out["residual"]).max() <= RTOL * scale
    # ... and gives the same drives, friction and internal force.
    np.testing.assert_allclose(out["drive"], res.drive, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(out["friction"], res.friction, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(
        np.sqrt(out["internal_force_sq"][:, 0]), res.internal_force, rtol=0, atol=RTOL * scale
    )
    # The allocation's own closed form in the CasADi model reproduces numpy's f.
    G = out["G"].reshape(n, model.m, 6).transpose(0, 2, 1)
    k = 1.0 / out["compliance"] if method == "dc" else np.ones((n, model.m))
    f = weighted_pinv_solve(G, out["w"], k)
    np.testing.assert_allclose(f, res.f, rtol=0, atol=RTOL * scale)


@pytest.mark.parametrize("allocation", ["dc", "mp"])
def test_allocated_dynamics_is_the_closed_form(rigid, states, allocation):
    """f = K Gᵀ λ with G f = w is the dc (mp) allocation of the numpy model."""
    q, qd, qdd = states
    n = q.shape[0]
    res = inverse_dynamics(rigid, Trajectory.from_arrays(np.arange(n), q, qd, qdd), allocation)
    model = CasadiModel(rigid)
    fn = model.allocated_dynamics(allocation)
    out = dict(zip(fn.name_out(), mapped(fn, n, q, qd, qdd, np.zeros((n, 6))), strict=True))
    G = out["G"].reshape(n, model.m, 6).transpose(0, 2, 1)
    k = model.reference_compliance / out["compliance"] if allocation == "dc" else 1.0
    GK = G * np.broadcast_to(k, (n, model.m))[:, None, :]
    lam = np.linalg.solve(GK @ np.swapaxes(G, 1, 2), out["w"][..., None])[..., 0]
    out = dict(zip(fn.name_out(), mapped(fn, n, q, qd, qdd, lam), strict=True))
    scale = np.abs(res.drive).max()
    np.testing.assert_allclose(out["f"], res.f, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(out["drive"], res.drive, rtol=0, atol=RTOL * scale)


def test_paper_worked_values(rigid):
    """MODEL.md §7 table, t = 5 s, dc: drives to the printed 1e-3 N."""
    t = np.array([5.0])
    q = np.array([[1.240 + 0.060 * np.sin(5.0), 5.0 / 300, 5.0 / 600]])
    qd = np.array([[0.060 * np.cos(5.0), 1 / 300, 1 / 600]])
    qdd = np.array([[-0.060 * np.sin(5.0), 0.0, 0.0]])
    res = inverse_dynamics(
        rigid,
        Trajectory.from_arrays(np.r_[t, 6.0], np.r_[q, q], np.r_[qd, qd], np.r_[qdd, qdd]),
        "dc",
    )
    model = CasadiModel(rigid)
    drive = np.array(model.dynamics(q[0], qd[0], qdd[0], res.f[0])[0]).ravel()
    np.testing.assert_allclose(drive, [1717.615, 0.023, 1714.726, 1704.317, 1706.444], atol=1e-3)


def test_jacobians_match_finite_differences(machine, states):
    """Derivatives of the smooth model (what IPOPT sees) against central differences."""
    model = CasadiModel(machine)  # the default smooth friction
    q, qd, qdd = (a[0] for a in states)
    f = inverse_dynamics(
        machine,
        Trajectory.from_arrays(
            [0.0, 1.0], np.stack([q, q]), np.stack([qd, qd]), np.stack([qdd, qdd])
        ),
        "dc",
    ).f[0]
    z = ca.SX.sym("z", 9 + model.m)
    out = model.dynamics(z[0:3], z[3:6], z[6:9], z[9:])
    rows = ca.vertcat(out[0], out[1], out[2], model.kinematics(z[0:3], z[3:6], z[6:9])[2])
    value = ca.Function("value", [z], [rows])
    jac = ca.Function("jacobian", [z], [ca.jacobian(rows, z)])
    z0 = np.concatenate([q, qd, qdd, f])
    step = np.concatenate([np.full(9, 1e-6), np.full(model.m, 1e-3)])
    fd = np.empty((rows.shape[0], z0.size))
    for i in range(z0.size):
        e = np.zeros(z0.size)
        e[i] = step[i]
        fd[:, i] = (np.array(value(z0 + e)) - np.array(value(z0 - e))).ravel() / (2 * step[i])
    exact = np.array(jac(z0))
    scale = np.maximum(np.abs(exact).max(axis=1, keepdims=True), 1.0)
    assert np.abs(exact - fd).max() / 1.0 <= 1e-5 * scale.max()
    np.testing.assert_allclose(exact / scale, fd / scale, rtol=0, atol=1e-6)


def test_joint_jerk_is_the_derivative_of_the_acceleration(rigid):
    model = CasadiModel(rigid)
    rng = np.random.default_rng(3)
    q, qd, qdd, qddd = (rng.uniform(-1, 1, 3) * s for s in ([0.05, 0.05, 0.05], 0.1, 0.5, 2.0))
    q = q + [1.2, 0.0, 0.0]
    h = 1e-5

    def a_at(dt):  # the Taylor motion q(t) through (q, qd, qdd, qddd) at t = 0
        qt = q + qd * dt + qdd * dt**2 / 2 + qddd * dt**3 / 6
        qdt = qd + qdd * dt + qddd * dt**2 / 2
        qddt = qdd + qddd * dt
        return np.array(model.kinematics(qt, qdt, qddt)[2]).ravel()

    fd = (a_at(h) - a_at(-h)) / (2 * h)
    exact = np.array(model.joint_jerk(q, qd, qdd, qddd)).ravel()
    np.testing.assert_allclose(exact, fd, rtol=0, atol=1e-7 * np.abs(exact).max())


def test_smooth_friction_tends_to_the_exact_models():
    from dynamics.friction import coulomb_force, stribeck

    v = np.array([-0.05, -1e-3, 2e-3, 0.07])
    N = np.array([100.0, 50.0, 20.0, 400.0])
    sharp = FrictionSmoothing(velocity=1e-9)
    coulomb = FrictionParams(model=FrictionModel.COULOMB, mu_c=0.01, F_c0=1.0, sigma2=20.0)
    np.testing.assert_allclose(
        smooth_friction_force(coulomb, v, N, sharp), coulomb_force(coulomb, v, N), rtol=1e-12
    )
    ep = FrictionParams(model=FrictionModel.ELASTOPLASTIC, mu_c=0.005, F_s=20.0, v_s=1e-3)
    steady = np.sign(v) * stribeck(ep, v, N) + ep.sigma2 * v
    np.testing.assert_allclose(smooth_friction_force(ep, v, N, sharp), steady, rtol=1e-12)
    # The substitutes: within their width of the exact functions.
    x = np.linspace(-3, 3, 61)
    assert np.all(np.abs(smooth_abs(x, 0.1) - np.abs(x)) <= 0.1)
    assert np.all(smooth_abs(x, 0.1) <= np.abs(x))
    far = x[np.abs(x) >= 0.3]
    assert np.all(np.abs(smooth_sign(far, 0.1) - np.sign(far)) < 5e-3)


def test_bad_smoothing_is_a_config_error():
    from posture_align.errors import ConfigError

    with pytest.raises(ConfigError, match="friction_smoothing.velocity"):
        FrictionSmoothing(velocity=0.0)
