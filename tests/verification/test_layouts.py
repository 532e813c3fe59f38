"""The MuJoCo verification on layouts other than the paper's (MODEL.md §8): 3ppps.

The same physics checks as the paper case's (tests/verification/test_simulate.py):
every axis in position control shares the load as dc does with the servo
compliance in series with the rods, and a compliance-blind mp is far off.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import Axis, Mechanism, without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import ppps3, ppps4
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError
from verification.mjcf import build_mjcf
from verification.options import SimulationOptions, held_rank, with_servo_compliance
from verification.session import Session
from verification.simulate import Simulator

POSITION = SimulationOptions(force_controlled=())
#: The paper case's standard: each drive within 1 % of its largest dc value.
RTOL = 0.01
#: How far a compliance-blind allocation must be for the check to mean something.
DISCRIMINATION = 0.2
#: The paper case's absolute standard for a drive of a fraction of a newton (its 2x), N.
SMALL_DRIVE_ATOL = 0.1
#: Start-up window left out of the comparison on layouts with a passive carriage, s.
START_UP = 0.1
HOME = {"x": 0.0, "y": 0.0, "z": 1.2, "alpha": 0.0, "beta": 0.0, "gamma": 0.0}


def soft_bending(mech: Mechanism, name: str = "C", factor: float = 0.05) -> Mechanism:
    """``mech`` with rod ``name``'s second moment (its bending stiffness) times ``factor``."""
    return replace(
        mech,
        positioners=tuple(
            replace(p, rod=replace(p.rod, I=p.rod.I * factor)) if p.name == name else p
            for p in mech.positioners
        ),
    )


def motion(
    mech: Mechanism, seconds: float = 0.5, step: float = 0.01, home: dict | None = None
) -> Trajectory:
    """Half a period of a small 1 Hz sine in all six coordinates about a home pose.

    ``home`` overrides coordinates of :data:`HOME` (3ppps's), m and rad.
    """
    at = {**HOME, **(home or {})}
    t = np.arange(0.0, seconds + step / 2, step)
    w = 2 * np.pi
    amp = {"x": 0.004, "y": -0.003, "z": 0.01, "alpha": 0.002, "beta": -0.001, "gamma": 0.002}
    names = mech.coordinates.names
    q = np.column_stack([at[n] + amp[n] * np.sin(w * t) for n in names])
    qd = np.column_stack([amp[n] * w * np.cos(w * t) for n in names])
    qdd = np.column_stack([-amp[n] * w * w * np.sin(w * t) for n in names])
    return Trajectory.from_arrays(t, q, qd, qdd, coordinates=mech.coordinates)


def relative(a, b):
    """Largest |a − b| over the largest |b| per actuator, shape (k,)."""
    return np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)


@pytest.fixture(scope="module")
def soft():
    mech = soft_bending(without_friction(ppps3()))
    traj = motion(mech)
    return mech, traj, Simulator(mech, POSITION).run(traj)


def test_3ppps_in_position_control_matches_dc_with_series_servo_compliance(soft):
    mech, traj, sim = soft
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), traj, "dc")
    assert relative(sim.drive, compliant.drive).max() < RTOL
    # The horizontal axes carry the redundancy here (the three z rods share the
    # weight statically determinately), and the compliance-blind mp is far off.
    mp = inverse_dynamics(mech, traj, "mp")
    horizontal = [k for k, n in enumerate(mech.actuator_names) if not n.endswith("z")]
    assert relative(sim.drive[:, horizontal], mp.drive[:, horizontal]).max() > DISCRIMINATION
    assert sim.positioners == ("A", "B", "C")


def test_force_controlled_sets_are_checked_to_hold_the_3ppps_platform():
    mech = ppps3()
    assert held_rank(mech, ()) == 6
    assert held_rank(mech, ("Ax", "Ay", "Bx")) == 6
    # x of A and B, y of C: nothing holds the platform in x any more.
    assert held_rank(mech, ("Ax", "Bx", "Cx")) == 5
    with pytest.raises(
        ConfigError, match=r"force_controlled.*only 5 of its 6 directions.*such as Ax Ay Bx"
    ):
        Simulator(mech, SimulationOptions(force_controlled=("Ax", "Bx", "Cx")))
    with pytest.raises(ConfigError, match=r"'2x' is not an actuator; expected some of Ax"):
        Simulator(mech, SimulationOptions())  # the paper's default set names other joints


def rod_along_x(mech: Mechanism, name: str = "C") -> Mechanism:
    """Positioner ``name`` stacked z, y, x from the ground up: its rod slides along x.

    The rod's home reading is its x displacement at the home pose, 0.
    """

    def restack(p):
        by = {a.direction: a for a in p.axes}
        return replace(p, axes=tuple(by[d] for d in "zyx"), rod=replace(p.rod, home_height=0.0))

    return replace(
        mech, positioners=tuple(restack(p) if p.name == name else p for p in mech.positioners)
    )


def test_model_stacks_any_order_and_springs_the_rod_along_its_own_axis():
    import mujoco

    mech = rod_along_x(without_friction(ppps3()))
    assert isinstance(mech.positioners[2].axes[-1], Axis)
    traj = motion(mech, seconds=0.02)
    ps = platform_state(mech, traj)
    layout = build_mjcf(mech, ps.P[0], ps.R[0], (), 1e-4)
    model = mujoco.MjModel.from_xml_string(layout.xml)
    # The bodies of C nest from the ground up in its stack order, each on its own axis.
    chain = []
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "carriageCx")
    while body:
        chain.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body))
        body = int(model.body_parentid[body])
    assert chain == ["carriageCx", "carriageCy", "carriageCz"]
    for name, axis in (("Cz", [0, 0, 1]), ("Cy", [0, 1, 0]), ("Cx", [1, 0, 0])):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_array_equal(model.jnt_axis[j], axis)
    assert layout.rod_joints == ("Az", "Bz", "Cx")
    # The tip spring is axial (1 / c_A) along x for C, lateral (1 / c_L) across it.
    session = Session(mech, POSITION, ps, joint_state(mech, ps), np.zeros((traj.n, 0)), 1e-4, [])
    k = -session.model.actuator_biasprm[session.spring_id, 1].reshape(3, 3)
    d_rod = session.data.qpos[session.qadr[session.rod_index]]
    for p, axis in enumerate((2, 2, 0)):
        c_lat, c_ax = mech.positioners[p].rod.compliance(np.array([d_rod[p]]))
        assert k[p, axis] == pytest.approx(1 / c_ax[0], rel=1e-12)
        across = [e for e in range(3) if e != axis]
        np.testing.assert_allclose(k[p, across], 1 / c_lat[0], rtol=1e-12)


def test_4ppps_in_position_control_matches_dc_with_series_servo_compliance():
    """r = 6, the paper's geometry with every positioner a full y, x, z stack."""
    mech = soft_bending(without_friction(ppps4()), "3")
    home = {"x": -4.410 / 2, "y": 2.050 / 2, "z": 1.24}
    traj = motion(mech, home=home)
    sim = Simulator(mech, POSITION).run(traj)
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), traj, "dc")
    mp = inverse_dynamics(mech, traj, "mp")
    error = np.abs(sim.drive - compliant.drive).max(axis=0)
    peak = np.abs(compliant.drive).max(axis=0)
    # The paper case's standard: 1 % of each drive's peak, and 0.1 N for the
    # axes that carry about a newton (there 1 % would be below the simulation's
    # dynamic ripple, as for the paper's 2x).
    assert np.all((error < RTOL * peak) | (error < SMALL_DRIVE_ATOL)), error / peak
    assert relative(sim.drive, mp.drive).max() > DISCRIMINATION


def _without(mech: Mechanism, joint: str) -> Mechanism:
    """``mech`` with axis ``joint`` (e.g. "By") removed from its positioner's stack."""
    name, direction = joint[:-1], joint[-1]
    return replace(
        mech,
        positioners=tuple(
            replace(p, axes=tuple(a for a in p.axes if a.direction != direction))
            if p.name == name
            else p
            for p in mech.positioners
        ),
    )


def _layouts() -> dict[str, Mechanism]:
    from dynamics.mechanism import replace_axes

    base = ppps3()
    return {
        # 6 DOF with a passive axis (r = 2)
        "3ppps-Bx-passive": replace_axes(base, Bx={"active": False}),
        # 4 DOF: C a z rod alone, so x and y of C are held; y and gamma follow from closure
        "4dof": _without(_without(base, "Cx"), "Cy"),
        # 5 DOF: B lacks y, the yaw follows from closure
        "5dof-yaw": _without(base, "By"),
    }


@pytest.mark.parametrize("name", sorted(_layouts()))
def test_position_mode_matches_dc_with_servo_compliance_on_other_layouts(name):
    # MODEL.md §8's three kinds beyond the paper's: the simulated machine (its own
    # MuJoCo model, no shared code with Newton-Euler) shares the load as dc does
    # with the servo compliance in series, to the paper case's 1 % standard.
    mech = soft_bending(without_friction(_layouts()[name]))
    traj = motion(mech)
    ps = platform_state(mech, traj)
    if mech.n_constraints:  # the dependent coordinates really move with the closure
        assert np.ptp(mech.coordinates.full(traj.q, mech.closure), axis=0).max() > 1e-4
    sim = Simulator(mech, POSITION).run(traj)
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), traj, "dc")
    small = np.abs(compliant.drive).max(axis=0) < SMALL_DRIVE_ATOL / RTOL
    # The motion starts at speed from a settled rest, and a passive carriage (a free
    # mass between springs) rings for a few tens of ms: up to 1.1 N on Ax at t = 0.01 s
    # with Bx passive. That start-up window is what `[verify] exclude_start` is for;
    # after it the drives hold the 1 % standard.
    settled = traj.t >= START_UP
    err = np.abs(sim.drive[settled] - compliant.drive[settled]).max(axis=0)
    scale = np.abs(compliant.drive).max(axis=0)
    assert np.all(np.where(small, err < SMALL_DRIVE_ATOL, err < RTOL * scale)), dict(
        zip(mech.actuator_names, err / scale, strict=True)
    )
    assert ps.P.shape == (traj.n, 3)
