"""The planner's path coefficients on machines other than ``wang2023``, checked independently.

Machines: the presets ``3ppps`` and ``4ppps`` and the example layouts
``4dof.toml`` (y and γ from closure) and ``wang2023_layout.toml``. Each path
is the machine's motion of tests/dynamics/test_layout_physics.py with t
replaced by 4 s, so s ∈ [0, 1] covers 4 s of it.

- q'(s), q''(s) of the path and J = d d/ds, h = d² d/ds² of every joint
  against central differences, the joint displacements computed here from
  the pose (d = (P + R λ − O)·n), with the O(h²) behaviour under step halving;
- drive = a s̈ + b ṡ² + c and ‖λ‖ against the inverse dynamics of the
  *time* trajectory q(s(t)) written as one formula of t, whose derivatives
  the expression engine takes exactly: an independent chain rule.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import trajectory_from_expressions
from planner.coefficients import path_coefficients
from planner.path import path_from_expressions
from tests.dynamics.test_layout_physics import (
    FD_H,
    cancellation,
    load,
    reference,
    second_order,
)

NAMES = ["3ppps", "4ppps", "example-4dof", "example-wang2023_layout"]
#: Path time scale: s = t / SPAN.
SPAN = 4.0
#: The time law s(t) (within [0.1, 0.9] for t ∈ [0, π]) and the sample times, s.
TIME_LAW = "(0.1 + 0.8*sin(0.5*t))"
T = np.linspace(0.2, 3.0, 15)
S = np.linspace(0.1, 0.9, 17)
#: Steps in s: SPAN times the time steps of the kinematics' differences (the same truncation).
S_STEPS = tuple(h / SPAN for h in FD_H)
#: Forces of ~5e3 N through ~10 floating-point stages, three evaluations
#: combined linearly: 1e-9 relative (tests/planner/test_coefficients.py).
FORCE_RTOL = 1e-9


def _substitute(text: str, by: str) -> str:
    return re.sub(r"\bt\b", by, text)


def path_of(name: str):
    machine = load(name)
    mech = without_friction(machine.mech)
    texts = [_substitute(machine.formulas[n], f"({SPAN}*s)") for n in mech.coordinates.names]
    return mech, texts, path_from_expressions(*texts, coordinates=mech.coordinates)


def displacements(mech, q):
    """d of every joint at poses q, from the six pose coordinates, computed here."""
    q6 = mech.coordinates.full(q, mech.closure)
    zero = np.zeros_like(q6)
    return reference(mech, q6, zero, zero).d


@pytest.mark.parametrize("name", NAMES)
def test_path_and_joint_derivatives_are_the_limits_of_central_differences(name):
    mech, _, path = path_of(name)
    mid = path.evaluate(S)
    coef = path_coefficients(mech, mid, "mp")
    d0 = displacements(mech, mid.q)
    fd: dict[str, list[np.ndarray]] = {k: [] for k in ("dq", "ddq", "ddq2", "J", "h")}
    for h in S_STEPS:
        lo, hi = path.evaluate(S - h), path.evaluate(S + h)
        fd["dq"].append((hi.q - lo.q) / (2 * h))
        fd["ddq"].append((hi.dq - lo.dq) / (2 * h))
        fd["ddq2"].append((hi.q - 2 * mid.q + lo.q) / h**2)
        d_lo, d_hi = displacements(mech, lo.q), displacements(mech, hi.q)
        fd["J"].append((d_hi - d_lo) / (2 * h))
        fd["h"].append((d_hi - 2 * d0 + d_lo) / h**2)
    h = S_STEPS[1]
    second_order(mid.dq, fd["dq"], cancellation(mid.q, h), f"{name}: q'")
    second_order(mid.ddq, fd["ddq"], cancellation(mid.dq, h), f"{name}: q'' from q'")
    second_order(mid.ddq, fd["ddq2"], cancellation(mid.q, h, 2), f"{name}: q'' from q")
    second_order(coef.J, fd["J"], cancellation(d0, h), f"{name}: J")
    second_order(coef.h, fd["h"], cancellation(d0, h, 2), f"{name}: h")


@pytest.mark.parametrize("allocation", ["dc", "mp"])
@pytest.mark.parametrize("name", NAMES)
def test_drive_coefficients_are_the_dynamics_of_the_timed_path(name, allocation):
    """a s̈ + b ṡ² + c at s(t) = the inverse dynamics of q(s(t)) as a formula of t."""
    mech, _, path = path_of(name)
    s = 0.1 + 0.8 * np.sin(0.5 * T)
    sd, sdd = 0.4 * np.cos(0.5 * T), -0.2 * np.sin(0.5 * T)
    coef = path_coefficients(mech, path.evaluate(s), allocation)
    formulas = load(name).formulas
    timed = [_substitute(formulas[n], f"({SPAN}*{TIME_LAW})") for n in mech.coordinates.names]
    traj = trajectory_from_expressions(
        T, coordinates=mech.coordinates, **dict(zip(mech.coordinates.names, timed, strict=True))
    )
    direct = inverse_dynamics(mech, traj, allocation)
    scale = np.abs(direct.drive).max()
    assert scale > 500.0
    np.testing.assert_allclose(
        coef.drive(sdd, sd**2), direct.drive, rtol=0, atol=FORCE_RTOL * scale
    )
    lam = coef.lam(sdd, sd**2)
    np.testing.assert_allclose(
        np.linalg.norm(lam, axis=1), direct.internal_force, rtol=0, atol=FORCE_RTOL * scale
    )
    np.testing.assert_allclose(coef.J * sd[:, None], direct.joints.v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(
        coef.J * sdd[:, None] + coef.h * sd[:, None] ** 2, direct.joints.a, rtol=0, atol=1e-12
    )
    # the speed-dependent part is there: b ṡ² changes the drives by more than the tolerance
    assert np.abs(coef.drive_b * (sd**2)[:, None]).max() > 1e3 * FORCE_RTOL * scale
