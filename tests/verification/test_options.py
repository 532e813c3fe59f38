"""Options, result and gains of a simulation (verification.options), and the module layering."""

from __future__ import annotations

import ast
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import verification
from dynamics.mechanism import without_friction
from dynamics.presets import wang2023
from posture_align.errors import ConfigError
from verification.options import (
    SimulationOptions,
    moved_mass,
    servo_damping_gain,
    tip_stiffness,
)
from verification.simulate import Simulator

ROOT = Path(verification.__file__).parent


def imported_modules(module: str) -> set[str]:
    """Every module ``verification/<module>.py`` imports: top level, local, TYPE_CHECKING."""
    tree = ast.parse((ROOT / f"{module}.py").read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


@pytest.mark.parametrize(
    ("module", "below"),
    [
        ("options", {"verification.session", "verification.simulate", "verification.verify"}),
        ("session", {"verification.simulate", "verification.verify"}),
        ("simulate", {"verification.verify"}),
    ],
)
def test_the_simulation_modules_import_one_way(module, below):
    """simulate → session → options, never back (not even inside a function)."""
    assert not imported_modules(module) & below


def test_gains_are_the_simulators():
    mech = without_friction(wang2023())
    options = SimulationOptions(servo_stiffness=2e8, servo_damping=0.7)
    sim = Simulator(mech, options)
    # 3z moves its rod and a quarter of the platform; 2x its carriage, its rod and a quarter.
    assert moved_mass(mech, "3z") == pytest.approx(33.3 + 561.0 / 4, rel=1e-15)
    assert moved_mass(mech, "2x") == pytest.approx(75.9 + 33.3 + 561.0 / 4, rel=1e-15)
    for name in mech.actuator_names:
        gain = servo_damping_gain(mech, options, name)
        assert gain == sim.servo_damping_gain(name)
        assert gain == pytest.approx(2 * 0.7 * math.sqrt(2e8 * moved_mass(mech, name)))
    d_rod = np.array([0.9, 0.95, 1.0, 1.05])
    lateral, axial = tip_stiffness(mech, d_rod)
    np.testing.assert_array_equal(lateral, sim.stiffness(d_rod)[0])
    rod = mech.positioners[0].rod
    c_lat, c_ax = rod.compliance(d_rod)
    np.testing.assert_allclose(lateral, 1 / c_lat, rtol=1e-15)
    np.testing.assert_allclose(axial, 1 / c_ax, rtol=1e-15)


def test_force_controlled_beyond_the_redundancy_is_refused():
    """Five actuators, three coordinates: at most two axes can be force-controlled."""
    mech = wang2023()
    assert mech.coordinates.dimension == 3
    with pytest.raises(ConfigError, match=r"at most the redundancy \(2\)"):
        replace(SimulationOptions(), force_controlled=("2x", "4z", "3z")).validate(mech)
