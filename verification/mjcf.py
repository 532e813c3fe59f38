"""A MuJoCo model (MJCF) generated from a mechanism description.

The model is built independently of the Newton–Euler code: MuJoCo computes
the dynamics of the tree and the closure forces itself. Its parts:

- every prismatic axis of a positioner is a slide joint, its carriage a body
  with the axis's mass, stacked from the ground up as in the mechanism; the
  top body is the rod, and its origin is the rod tip, which sits at S_i when
  the joints read the rigid displacements d_ij;
- the platform is a free body with the platform's mass, centre of mass and
  inertia, with a site at every spherical joint centre λ_i;
- each rod tip holds its spherical joint through a three-axis linear spring
  between the rod tip and S_i (a MuJoCo ``general`` actuator with a Cartesian
  site transmission: site S_i, reference site the rod tip, so its length is the
  tip deflection along a global axis). The spring carries force and no
  moment, so it is the spherical joint and the rod's tip compliance in one
  element: stiffness 1 / c_L across the rod and 1 / c_A along it (MODEL.md
  §5), set from the rod's extension as the simulation runs. This replaces the
  soft equality constraints a ``connect`` would need, whose own compliance
  would sit in series with the rods';
- active axes are position servos (a PD loop of stiffness k_p with velocity
  feed-forward: force = k_p (d_ref − d) + k_v (v_ref − v)) or force-controlled
  (a motor whose force is the setpoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.etree import ElementTree as ET

import numpy as np
from numpy.typing import NDArray

from dynamics.mechanism import AXIS_INDEX, Mechanism

Array = NDArray[np.float64]

#: Mass given to a massless carriage so that MuJoCo accepts the body, kg.
MIN_MASS = 1e-6
#: Rotational inertia of the translating carriages (never excited), kg·m².
CARRIAGE_INERTIA = 1e-3


@dataclass(frozen=True)
class ModelLayout:
    """Where each part of the mechanism sits in the generated MuJoCo model.

    Attributes
    ----------
    xml : str
        The MJCF document.
    joint_names : tuple of str
        Mechanism joint names (``"1z"`` …), also the MuJoCo joint names.
    spring_names : tuple of str
        Spring actuators ``"spring<i><e>"``, positioner-major, e in x, y, z.
    servo_names, motor_names : tuple of str
        Position-controlled actuators, by joint name in the machine's actuator
        order, and force-controlled ones in the order of ``force_controlled``
        (that of the setpoints' columns).
    rod_joints : tuple of str
        The joint that carries each positioner's rod, in positioner order.
    """

    xml: str
    joint_names: tuple[str, ...]
    spring_names: tuple[str, ...]
    servo_names: tuple[str, ...]
    motor_names: tuple[str, ...]
    rod_joints: tuple[str, ...]


def _vec(values: Array | list[float] | tuple[float, ...]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _quaternion(R: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix, shape (4,)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def build_mjcf(
    mech: Mechanism,
    platform_position: Array,
    platform_rotation: Array,
    force_controlled: tuple[str, ...],
    timestep: float,
) -> ModelLayout:
    """The MJCF of ``mech`` with the platform at a given pose.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    platform_position : ndarray, shape (3,)
        O_t in the global frame at the start, m.
    platform_rotation : ndarray, shape (3, 3)
        Platform orientation at the start.
    force_controlled : tuple of str
        Active joints driven by a force setpoint; the other active joints are
        position servos.
    timestep : float
        Integration step, s.

    Returns
    -------
    ModelLayout
        The document and the names of its parts. Spring stiffness, damping and
        servo gains are left at zero: :class:`verification.simulate.Simulator`
        sets them on the compiled model.
    """
    root = ET.Element("mujoco", model="posture-align")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=repr(float(timestep)),
        integrator="Euler",
        gravity=_vec(mech.gravity_vector),
    )
    world = ET.SubElement(root, "worldbody")
    actuators = ET.SubElement(root, "actuator")
    springs, servos, motors, rod_joints = [], [], [], []
    for pos in mech.positioners:
        parent, at = world, pos.origin
        for axis in pos.axes:
            name = pos.joint_name(axis)
            body = ET.SubElement(parent, "body", name=f"carriage{name}", pos=_vec(at))
            ET.SubElement(
                body,
                "joint",
                name=name,
                type="slide",
                axis=_vec(np.eye(3)[AXIS_INDEX[axis.direction]]),
            )
            ET.SubElement(
                body,
                "inertial",
                pos="0 0 0",
                mass=repr(max(axis.mass, MIN_MASS)),
                diaginertia=_vec([CARRIAGE_INERTIA] * 3),
            )
            parent, at = body, np.zeros(3)
        ET.SubElement(parent, "site", name=f"tip{pos.name}", pos="0 0 0")
        rod_joints.append(pos.joint_name(pos.axes[-1]))
    plat = mech.platform
    body = ET.SubElement(
        world,
        "body",
        name="platform",
        pos=_vec(platform_position),
        quat=_vec(_quaternion(platform_rotation)),
    )
    ET.SubElement(body, "freejoint", name="platform")
    I = plat.inertia  # noqa: E741 - the inertia tensor
    ET.SubElement(
        body,
        "inertial",
        pos=_vec(plat.com),
        mass=repr(float(plat.mass)),
        fullinertia=_vec([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]),
    )
    for pos in mech.positioners:
        ET.SubElement(body, "site", name=f"S{pos.name}", pos=_vec(pos.anchor))
    for pos in mech.positioners:
        for e, axis_name in enumerate("xyz"):
            name = f"spring{pos.name}{axis_name}"
            ET.SubElement(
                actuators,
                "general",
                name=name,
                site=f"S{pos.name}",
                refsite=f"tip{pos.name}",
                gear=_vec(list(np.eye(3)[e]) + [0.0, 0.0, 0.0]),
                gainprm="0",
                biastype="affine",
                biasprm="0 0 0",
            )
            springs.append(name)
    for name in mech.actuator_names:
        if name not in force_controlled:
            ET.SubElement(
                actuators,
                "general",
                name=f"servo{name}",
                joint=name,
                gainprm="0",
                biastype="affine",
                biasprm="0 0 0",
            )
            servos.append(name)
    # the motors in the order the setpoints' columns come in (force_controlled's), not
    # the actuators': a setpoint column k drives motor k
    for name in force_controlled:
        ET.SubElement(actuators, "motor", name=f"force{name}", joint=name, gear="1")
        motors.append(name)
    ET.indent(root)
    return ModelLayout(
        xml=ET.tostring(root, encoding="unicode"),
        joint_names=mech.joint_names,
        spring_names=tuple(springs),
        servo_names=tuple(servos),
        motor_names=tuple(motors),
        rod_joints=tuple(rod_joints),
    )
