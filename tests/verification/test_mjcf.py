"""The generated MuJoCo model: bodies, joints and actuators of the mechanism."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.presets import wang2023
from verification.mjcf import build_mjcf


def test_generated_model_has_the_mechanisms_masses_and_joints():
    import mujoco

    mech = wang2023()
    layout = build_mjcf(mech, np.array([0.0, 1.025, 1.24]), np.eye(3), ("2x", "4z"), 1e-4)
    model = mujoco.MjModel.from_xml_string(layout.xml)
    total = mech.platform.mass + sum(a.mass for p in mech.positioners for a in p.axes)
    assert model.body_mass.sum() == pytest.approx(total)
    assert model.njnt == len(mech.joint_names) + 1
    assert layout.servo_names == ("1z", "2z", "3z")
    assert layout.motor_names == ("2x", "4z")
    assert len(layout.spring_names) == 12
