"""Verification by simulation: the model's drives, the simulated machine, and their comparison."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dynamics.mechanism import Mechanism, without_friction
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from dynamics.trajectory import Trajectory
from verification.compare import SimulationComparison, compare_simulation, step_change
from verification.options import SimulationOptions, SimulationResult, with_servo_compliance
from verification.simulate import Simulator


@dataclass(frozen=True)
class SimulationVerification:
    """Everything a verification by simulation produced.

    Attributes
    ----------
    model : InverseDynamicsResult
        The frictionless model with the chosen allocation; the
        force-controlled axes' setpoints come from it.
    sim : SimulationResult
        The simulated run.
    comparison : SimulationComparison
        ``sim`` against ``model``.
    compliant_model : InverseDynamicsResult or None
        With every axis in position control: `dc` of the simulated machine,
        rods in series with the servos. None when some axes are
        force-controlled: their setpoints then fix the sharing.
    compliant_comparison : SimulationComparison or None
        ``sim`` against ``compliant_model``.
    halved : SimulationResult or None
        The same run at half the step, if asked for.
    step_change : float or None
        Largest drive change between ``sim`` and ``halved``, N.
    """

    model: InverseDynamicsResult
    sim: SimulationResult
    comparison: SimulationComparison
    compliant_model: InverseDynamicsResult | None
    compliant_comparison: SimulationComparison | None
    halved: SimulationResult | None
    step_change: float | None

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: both comparisons, the run's step and time, the step check."""
        sim = self.sim
        return {
            "model": self.comparison.summary(),
            "dc_with_servo_compliance": None
            if self.compliant_comparison is None
            else self.compliant_comparison.summary(),
            "simulation": {
                "timestep_s": sim.timestep,
                "steps": sim.steps,
                "wall_time_s": sim.wall_time,
                "force_controlled": list(sim.force_controlled),
                "position_controlled": list(sim.position_controlled),
                "servo_stiffness_N_per_m": sim.options.servo_stiffness,
                "friction": "none (the model is compared without friction)",
            },
            "step_halving": None
            if self.step_change is None
            else {
                "max_drive_change_N": self.step_change,
                "halved_timestep_s": None if self.halved is None else self.halved.timestep,
            },
        }


def verify_by_simulation(
    mech: Mechanism,
    traj: Trajectory,
    method: str,
    options: Mapping[str, Any],
    sim_options: SimulationOptions,
    exclude_start: float = 0.0,
    check_step: bool = False,
) -> SimulationVerification:
    """Simulate a trajectory with the force setpoints of an allocation and compare.

    Parameters
    ----------
    mech : Mechanism
        The machine; friction is removed from model and simulation alike.
    traj : Trajectory
        The planned motion.
    method, options : str, mapping
        The allocation whose forces are compared (and set on the
        force-controlled axes).
    sim_options : SimulationOptions
        Servo modes and integration settings.
    exclude_start : float, optional
        Start-up window left out of the comparison, s.
    check_step : bool, optional
        Run again at half the step and report the largest drive change.

    Returns
    -------
    SimulationVerification
        Model, simulation and comparisons.
    """
    rigid = without_friction(mech)
    model = inverse_dynamics(rigid, traj, method, options)
    compliant = None
    if not sim_options.force_controlled:
        compliant = inverse_dynamics(with_servo_compliance(rigid, sim_options), traj, "dc")
    forced = [mech.actuator_names.index(a) for a in sim_options.force_controlled]
    setpoint = model.drive[:, forced]
    sim = Simulator(rigid, sim_options).run(traj, setpoint)
    halved, change = None, None
    if check_step:
        finer = replace(sim_options, timestep=sim.timestep / 2)
        halved = Simulator(rigid, finer).run(traj, setpoint)
        change = step_change(sim, halved)
    return SimulationVerification(
        model=model,
        sim=sim,
        comparison=compare_simulation(sim, model, exclude_start),
        compliant_model=compliant,
        compliant_comparison=None
        if compliant is None
        else compare_simulation(sim, compliant, exclude_start),
        halved=halved,
        step_change=change,
    )


def simulation_columns(v: SimulationVerification) -> tuple[list[str], np.ndarray]:
    """Columns of ``simulation.csv``: simulated and model drives, joint forces, pose errors."""
    sim, cmp = v.sim, v.comparison
    keep = np.isin(sim.t, cmp.t)
    names = ["t"]
    cols = [sim.t[keep]]
    for a, name in enumerate(sim.actuators):
        names += [f"sim_drive_{name}", f"model_drive_{name}"]
        cols += [sim.drive[keep, a], v.model.drive[keep, a]]
        if v.compliant_model is not None:
            names.append(f"dc_servo_drive_{name}")
            cols.append(v.compliant_model.drive[keep, a])
    positioners = sim.positioners or tuple(str(i + 1) for i in range(sim.joint_force.shape[1]))
    for i, positioner in enumerate(positioners):
        for e, axis in enumerate("xyz"):
            names.append(f"sim_F{positioner}{axis}")
            cols.append(sim.joint_force[keep, i, e])
    names += ["position_error", "angle_error", "sim_f_int", "model_f_int"]
    cols += [
        cmp.position_error,
        cmp.angle_error,
        cmp.internal_force_sim,
        cmp.internal_force_model,
    ]
    if v.compliant_comparison is not None:
        names.append("dc_servo_f_int")
        cols.append(v.compliant_comparison.internal_force_model)
    return names, np.column_stack(cols)
