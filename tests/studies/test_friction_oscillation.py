"""A limit-aware allocation at a bound whose friction fixed point oscillates (a study's part).

Part 218 of a 1000-part study (Coulomb friction with μ_c drawn, qp holding 2z at
1900 N): at t = 7.5 s the plain iteration reversed its step at every iteration,
0.99 of the last, and after 50 iterations left 2z 0.24 N over its bound with the
friction not converged. The secant step (:func:`dynamics.fixed_point.relaxed`)
converges it, and the drive holds its bound.
"""

from __future__ import annotations

import numpy as np

from dynamics.newton_euler import inverse_dynamics
from studies.case import build_case
from studies.config import validate_case

PART_218 = {
    "mechanism": {
        "preset": "wang2023",
        "friction": {"model": "coulomb", "mu_c": 0.1316957395762636},
        "platform": {
            "mass": 515.9960092196559,
            "com": [-0.0290007230131981, -0.019076506194218825, -0.019781035021828555],
        },
        "rods": {"3": {"A": 0.00275}},
    },
    "trajectory": {"kind": "paper", "time": {"start": 0.0, "stop": 20.0, "step": 0.25}},
    "limits": {
        "internal_force": 500.0,
        "drive": {"2z": [-4000.0, 1900.0], "4z": [-4000.0, 1900.0]},
    },
    "allocation": {"method": "qp"},
}


def test_an_oscillating_friction_fixed_point_converges_and_the_bound_holds():
    case = build_case(validate_case(PART_218, "part-218"))
    r = inverse_dynamics(case.mechanism, case.motion, "qp", case.options)
    assert r.converged.all() and r.iterations < 50
    k = r.actuators.index("2z")
    # within the limits check's tolerance of 1e-9 × 4000 N; it sat 0.24 N over before
    assert r.drive[:, k].max() <= 1900.0 + 4e-6
    assert r.drive[:, k].max() > 1900.0 - 1e-3  # held at the bound, not below it
    # a passive axis's force balance: its component holds its friction, to the tolerance
    passive = np.flatnonzero(~case.mechanism.active_mask)
    jd = case.mechanism.joint_direction
    for j in passive:
        balance = r.transmitted_force[:, j, jd[j]] + r.friction[:, j]
        assert np.abs(balance).max() <= 1e-9 + 1e-12 * np.abs(r.friction[:, j]).max()
