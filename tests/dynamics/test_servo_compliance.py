"""Servo compliance in series with the rods: dc, dc-full and the CasADi model agree."""

from __future__ import annotations

import numpy as np

from dynamics.mechanism import replace_axes
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from tests._helpers import CASADI_RTOL as RTOL
from tests._helpers import mapped, random_states


def held(mech, compliance=2e-9, axes=("1z", "2x", "2z", "3z")):
    """``mech`` with position loops of the given compliance on some axes (4z left rigid)."""
    return replace_axes(mech, **{a: {"servo_compliance": compliance} for a in axes})


def test_servo_compliance_adds_to_the_rod_compliance(rigid):
    q, qd, qdd = random_states(20, seed=3)
    traj = Trajectory.from_arrays(np.arange(20.0), q, qd, qdd)
    plain = inverse_dynamics(rigid, traj, "dc")
    served = inverse_dynamics(held(rigid), traj, "dc")
    names = rigid.component_names
    c0, c1 = plain.problem.compliance, served.problem.compliance
    for k, name in enumerate(names):
        extra = 2e-9 if name in ("F1z", "F2x", "F2z", "F3z") else 0.0
        np.testing.assert_allclose(c1[:, k], c0[:, k] + extra, rtol=1e-15, atol=0)
    # The softer held axes shed load onto the rigid 4z, by far more than rounding.
    four = rigid.actuator_names.index("4z")
    assert np.all(served.drive[:, four] - plain.drive[:, four] > 10.0)


def test_assembled_system_agrees_with_the_closed_form(rigid):
    q, qd, qdd = random_states(20, seed=4)
    traj = Trajectory.from_arrays(np.arange(20.0), q, qd, qdd)
    mech = held(rigid)
    closed = inverse_dynamics(mech, traj, "dc")
    full = inverse_dynamics(mech, traj, "dc-full")
    scale = np.abs(closed.drive).max()
    np.testing.assert_allclose(full.f, closed.f, rtol=0, atol=1e-9 * scale)


def test_casadi_model_has_the_same_compliances(rigid):
    from planner.casadi_model import CasadiModel

    q, qd, qdd = random_states(20, seed=5)
    n = q.shape[0]
    mech = held(rigid)
    res = inverse_dynamics(mech, Trajectory.from_arrays(np.arange(n), q, qd, qdd), "dc")
    model = CasadiModel(mech)
    out = dict(
        zip(
            model.dynamics.name_out(),
            mapped(model.dynamics, n, q, qd, qdd, res.f),
            strict=True,
        )
    )
    np.testing.assert_allclose(out["compliance"], res.problem.compliance, rtol=1e-12, atol=0)
    scale = np.abs(res.drive).max()
    np.testing.assert_allclose(out["drive"], res.drive, rtol=0, atol=RTOL * scale)
