"""The MuJoCo simulation against the model: the physics checks of issue 7."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.mechanism import Mechanism, without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import Trajectory, paper_trajectory, trajectory_from_expressions
from posture_align.errors import ConfigError, SolverError
from verification.compare import Accuracy, compare_simulation
from verification.options import SimulationOptions, with_servo_compliance
from verification.simulate import Simulator

POSITION = SimulationOptions(force_controlled=())
PAPER = SimulationOptions()


def head(traj: Trajectory, seconds: float) -> Trajectory:
    k = int(np.searchsorted(traj.t, traj.t[0] + seconds + 1e-9))
    return Trajectory.from_arrays(traj.t[:k], traj.q[:k], traj.qd[:k], traj.qdd[:k])


@pytest.fixture(scope="module")
def motion() -> Trajectory:
    """The first 1.5 s of the paper case, at 0.01 s."""
    return head(paper_trajectory(0.01), 1.5)


def soft_rod(mech: Mechanism, name: str = "3", factor: float = 0.05) -> Mechanism:
    """``mech`` with rod ``name``'s section (so its axial stiffness) times ``factor``."""
    return replace(
        mech,
        positioners=tuple(
            replace(p, rod=replace(p.rod, A=p.rod.A * factor)) if p.name == name else p
            for p in mech.positioners
        ),
    )


def simulate(mech, traj, options, method="dc"):
    model = inverse_dynamics(mech, traj, method)
    forced = [mech.actuator_names.index(a) for a in options.force_controlled]
    return Simulator(mech, options).run(traj, model.drive[:, forced]), model


def relative(a, b):
    """Largest |a − b| over the largest |b| per actuator, shape (k,)."""
    return np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)


@pytest.fixture(scope="module")
def nominal_position(motion):
    mech = without_friction(wang2023())
    return mech, simulate(mech, motion, POSITION)[0]


@pytest.fixture(scope="module")
def soft_position(motion):
    mech = soft_rod(without_friction(wang2023()))
    return mech, simulate(mech, motion, POSITION)[0]


def test_all_position_controlled_matches_dc_with_series_servo_compliance(soft_position, motion):
    mech, sim = soft_position
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), motion, "dc")
    mp = inverse_dynamics(mech, motion, "mp")
    z = [mech.actuator_names.index(a) for a in ("1z", "2z", "3z", "4z")]
    rel = relative(sim.drive[:, z], compliant.drive[:, z])
    assert rel.max() < 0.01
    # It is the compliances that decide: the compliance-blind mp is far off.
    assert relative(sim.drive[:, z], mp.drive[:, z]).max() > 0.2
    # and the horizontal axis, which carries a fraction of a newton, to within 0.1 N.
    k = mech.actuator_names.index("2x")
    assert np.abs(sim.drive[:, k] - compliant.drive[:, k]).max() < 0.1


@pytest.mark.parametrize("method", ["mp", "dc"])
def test_force_controlled_axes_at_an_allocations_setpoints(method, motion):
    # With 2x and 4z at the setpoints of an allocation the sharing is fixed:
    # the position-controlled drives follow that allocation, whichever it is.
    mech = soft_rod(without_friction(wang2023()))
    sim, model = simulate(mech, motion, PAPER, method)
    other = inverse_dynamics(mech, motion, "dc" if method == "mp" else "mp")
    held = [mech.actuator_names.index(a) for a in ("1z", "2z", "3z")]
    assert relative(sim.drive[:, held], model.drive[:, held]).max() < 0.01
    assert relative(sim.drive[:, held], other.drive[:, held]).max() > 0.1
    forced = [mech.actuator_names.index(a) for a in PAPER.force_controlled]
    np.testing.assert_allclose(sim.drive[:, forced], model.drive[:, forced], rtol=1e-12)


def test_force_setpoints_go_to_their_axes_whatever_the_order_they_are_named_in(motion):
    # 4z before 2x: setpoint column k drives force_controlled[k], by name, not the k-th
    # force-controlled actuator in the machine's order (which drove 2x with 4z's 1700 N)
    mech = soft_rod(without_friction(wang2023()))
    short = head(motion, 0.3)
    ordered, _ = simulate(mech, short, SimulationOptions(force_controlled=("2x", "4z")))
    swapped, model = simulate(mech, short, SimulationOptions(force_controlled=("4z", "2x")))
    np.testing.assert_allclose(swapped.drive, ordered.drive, rtol=1e-12, atol=1e-9)
    forced = [mech.actuator_names.index(a) for a in ("4z", "2x")]
    np.testing.assert_allclose(swapped.drive[:, forced], model.drive[:, forced], rtol=1e-12)


def test_softening_a_rod_shifts_the_sharing_as_dc_predicts(
    nominal_position, soft_position, motion
):
    mech, sim = nominal_position
    soft_mech, soft_sim = soft_position
    shift_sim = soft_sim.drive - sim.drive
    shift_dc = (
        inverse_dynamics(with_servo_compliance(soft_mech, POSITION), motion, "dc").drive
        - inverse_dynamics(with_servo_compliance(mech, POSITION), motion, "dc").drive
    )
    shift_mp = (
        inverse_dynamics(soft_mech, motion, "mp").drive
        - inverse_dynamics(mech, motion, "mp").drive
    )
    names = mech.actuator_names
    three = names.index("3z")
    # The softer rod sheds load; its neighbours in the twist mode take it up.
    assert shift_sim[:, three].max() < -300.0
    assert shift_sim[:, names.index("2z")].min() > 300.0
    assert np.abs(shift_sim - shift_dc).max() < 0.01 * np.abs(shift_dc).max()
    # mp does not see the compliance: the simulated shift is nothing like its (zero) one.
    assert np.abs(shift_sim - shift_mp).max() > 800.0
    # The paper's rigid-servo dc predicts a shift of the same sign, larger.
    rigid_shift = (
        inverse_dynamics(soft_mech, motion, "dc").drive
        - inverse_dynamics(mech, motion, "dc").drive
    )
    assert np.all(np.sign(rigid_shift[:, three]) == np.sign(shift_sim[:, three]))


def test_static_pose_carries_the_weight():
    # At rest the four vertical drives carry the platform and the rods: an
    # independent check of MuJoCo's gravity, masses and springs.
    mech = without_friction(wang2023())
    t = np.linspace(0.0, 0.2, 21)
    traj = trajectory_from_expressions(t, "1.24", "0.01", "-0.02")
    sim, _ = simulate(mech, traj, POSITION)
    weight = (mech.platform.mass + sum(p.axes[-1].mass for p in mech.positioners)) * mech.gravity
    z = [mech.actuator_names.index(a) for a in ("1z", "2z", "3z", "4z")]
    np.testing.assert_allclose(sim.drive[:, z].sum(axis=1), weight, rtol=1e-9)
    # and the spherical joints hold the platform alone.
    np.testing.assert_allclose(
        sim.joint_force[:, :, 2].sum(axis=1), mech.platform.mass * mech.gravity, rtol=1e-9
    )


def test_halving_the_step_changes_the_drives_by_little(motion):
    mech = soft_rod(without_friction(wang2023()))
    short = head(motion, 0.5)
    coarse = Simulator(mech, replace(POSITION, timestep=4e-5)).run(short)
    fine = Simulator(mech, replace(POSITION, timestep=2e-5)).run(short)
    finer = Simulator(mech, replace(POSITION, timestep=1e-5)).run(short)
    first = np.abs(coarse.drive - fine.drive).max()
    second = np.abs(fine.drive - finer.drive).max()
    assert second < 1e-2  # N, on drives of 0.8–2.6 kN
    assert second <= first


def test_an_unstable_step_is_reported_not_hidden(motion):
    mech = without_friction(wang2023())
    with pytest.raises(SolverError, match="unstable"):
        Simulator(mech, replace(POSITION, timestep=2e-4)).run(head(motion, 0.1))


def test_tracking_and_internal_force_are_reported(soft_position, motion):
    mech, sim = soft_position
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), motion, "dc")
    cmp = compare_simulation(sim, compliant)
    assert cmp.accuracy == Accuracy.WITHIN
    assert 0 < cmp.position_error.max() < 1e-4  # a few µm of deflection, m
    # The internal force of the simulated joint forces is dc's (hundreds of N here).
    assert cmp.internal_force_model.max() > 100.0
    np.testing.assert_allclose(
        cmp.internal_force_sim, cmp.internal_force_model, rtol=0.01, atol=0.5
    )
    summary = cmp.summary()
    assert summary["tracking"]["accuracy"] == "within"
    assert summary["drives"]["1z"]["max_pct"] < 1.0


@pytest.mark.parametrize(
    ("options", "match"),
    [
        (SimulationOptions(force_controlled=("3x",)), r"verify\.force_controlled: '3x'"),
        (SimulationOptions(force_controlled=("1z", "2x", "4z")), "at most the redundancy"),
        (SimulationOptions(servo_stiffness=-1.0), r"verify\.servo_stiffness"),
        (SimulationOptions(timestep=0.0), r"verify\.timestep"),
        (SimulationOptions(force_controlled=("2x", "2x")), "2x named more than once"),
        (SimulationOptions(force_controlled=("1z", "2z")), "only 5 of its 6 directions"),
    ],
)
def test_bad_options_are_refused_by_name(options, match):
    with pytest.raises(ConfigError, match=match):
        options.validate(wang2023())


def test_missing_setpoints_are_refused(motion):
    with pytest.raises(ConfigError, match="force setpoints"):
        Simulator(without_friction(wang2023()), PAPER).run(motion)


def test_the_papers_and_single_force_sets_hold_the_platform():
    from verification.options import held_rank

    mech = wang2023()
    for forced in ((), ("2x",), ("4z",), ("2x", "4z"), ("2x", "1z")):
        assert held_rank(mech, forced) == 6
    # z held at two joints only: the platform can turn about the line through them.
    for forced in (("1z", "2z"), ("3z", "4z"), ("1z", "3z")):
        assert held_rank(mech, forced) == 5


def test_a_massless_carriage_is_refused_by_name():
    from dynamics.mechanism import replace_axes

    mech = replace_axes(wang2023(), **{"3x": {"mass": 0.0}})
    with pytest.raises(ConfigError, match=r"mechanism\.masses\.3x: 0.0 kg cannot be simulated"):
        PAPER.validate(mech)


def test_external_load_is_simulated(motion):
    # A drilling load at O_t and a free moment: the model carries them, and so
    # must the simulation, in both servo modes.
    mech = replace(
        without_friction(wang2023()),
        external_force=np.array([200.0, -80.0, -500.0]),
        external_moment=np.array([0.0, 300.0, 40.0]),
    )
    short = head(motion, 0.5)
    sim, model = simulate(mech, short, PAPER)
    held = [mech.actuator_names.index(a) for a in ("1z", "2z", "3z")]
    assert relative(sim.drive[:, held], model.drive[:, held]).max() < 1e-3
    plain = inverse_dynamics(without_friction(wang2023()), short, "dc")
    assert relative(plain.drive[:, held], model.drive[:, held]).max() > 0.05
    sim, _ = simulate(mech, short, POSITION)
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), short, "dc")
    z = [mech.actuator_names.index(a) for a in ("1z", "2z", "3z", "4z")]
    assert relative(sim.drive[:, z], compliant.drive[:, z]).max() < 1e-3
    # 2x takes about half of the 200 N push (0.12 N off, measured).
    k = mech.actuator_names.index("2x")
    assert np.abs(compliant.drive[:, k]).min() > 90.0
    assert np.abs(sim.drive[:, k] - compliant.drive[:, k]).max() < 0.5


def test_a_rotated_start_with_an_angular_rate(motion):
    # Starting tilted and turning: the free joint's angular velocity must be
    # given in the body frame, or the first samples carry a start-up jolt.
    mech = without_friction(wang2023())
    t = np.linspace(0.0, 0.3, 31)
    traj = trajectory_from_expressions(
        t, "1.24 + 0.02*sin(t)", "0.05 + 0.02*sin(2*t)", "0.08 + 0.03*sin(1.5*t)"
    )
    sim, _ = simulate(mech, traj, POSITION)
    compliant = inverse_dynamics(with_servo_compliance(mech, POSITION), traj, "dc")
    # Measured: 0.01 N after the first 50 ms with the body frame, 0.09 N with
    # the world frame (and 0.5 N instead of 0.1 N on 2z, 4z before).
    after = slice(5, None)
    assert np.abs(sim.drive[after] - compliant.drive[after]).max() < 0.05


def test_simulation_columns_name_the_positioners_not_their_places():
    """Positioners numbered 5 to 8: the joint-force columns say sim_F5x ... sim_F8z."""
    from verification.verify import simulation_columns, verify_by_simulation

    mech = without_friction(wang2023())
    renumbered = replace(
        mech, positioners=tuple(replace(p, name=str(int(p.name) + 4)) for p in mech.positioners)
    )
    options = SimulationOptions(force_controlled=("6x", "8z"), settle=0.05)
    traj = head(paper_trajectory(0.01), 0.05)
    result = verify_by_simulation(renumbered, traj, "dc", {}, options)
    assert result.sim.positioners == ("5", "6", "7", "8")
    names, table = simulation_columns(result)
    forces = [n for n in names if n.startswith("sim_F")]
    assert forces == [f"sim_F{i}{e}" for i in range(5, 9) for e in "xyz"]
    assert table.shape == (traj.n, len(names))
