"""Forward simulation of a planned trajectory in MuJoCo, independent of the Newton–Euler code.

The position-controlled axes track the planned joint trajectory with stiff PD
servos; the force-controlled axes apply the setpoints an allocation chose
(the paper's experiment: 1z, 2z, 3z in position control, 2x and 4z in force
control). The simulated actuator forces, spherical-joint forces and platform
pose are recorded at the trajectory's sample times. Friction is not
simulated: compare with the frictionless model (MuJoCo's dry friction is
load-independent and has no bristle state, so it cannot stand for MODEL.md
§3).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import Mechanism
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError
from verification.options import (
    SimulationOptions,
    SimulationResult,
    moved_mass,
    servo_damping_gain,
    tip_stiffness,
)
from verification.session import Session

__all__ = ["MAX_STEPS", "Simulator"]

Array = NDArray[np.float64]

#: Largest number of integration steps a run may take.
MAX_STEPS = 50_000_000


class Simulator:
    """A MuJoCo model of a mechanism, ready to run planned trajectories.

    Parameters
    ----------
    mech : Mechanism
        The machine (its friction is ignored).
    options : SimulationOptions
        Servo modes, gains and integration settings.
    """

    def __init__(self, mech: Mechanism, options: SimulationOptions) -> None:
        options.validate(mech)
        self.mech = mech
        self.options = options

    def _moved_mass(self, name: str) -> float:
        """Mass a loop on joint ``name`` moves: its stack from that axis up, a platform share."""
        return moved_mass(self.mech, name)

    def servo_damping_gain(self, name: str) -> float:
        """k_v of the loop on ``name`` from the damping ratio and its moved mass, N·s/m."""
        return servo_damping_gain(self.mech, self.options, name)

    def stiffness(self, d_rod: Array) -> tuple[Array, Array]:
        """Tip spring stiffness across and along each rod, N/m, shape (n_pos,) each."""
        return tip_stiffness(self.mech, d_rod)

    def auto_timestep(self, d_rod: Array) -> float:
        """A stable step for the stiffest mode, s.

        The smaller of 0.2 / ω_max, ω_max the fastest mode of the lightest body
        of a positioner on its stiffest tip spring and servo, at the shortest
        rod extension, and 0.5 m / k_v (a quarter of the explicit limit
        2 m / k_v), since the servo damping is integrated explicitly.
        """
        opt = self.options
        kp = opt.servo_stiffness
        k_lat, k_ax = self.stiffness(d_rod)
        lightest = np.array([min(a.mass for a in pos.axes) for pos in self.mech.positioners])
        omega = np.sqrt((np.maximum(k_lat, k_ax) + kp) / lightest)
        servo = [n for n in self.mech.actuator_names if n not in opt.force_controlled]
        kv = max((self.servo_damping_gain(n) for n in servo), default=0.0)
        damping_limit = 0.5 * float(lightest.min()) / kv if kv > 0 else math.inf
        return float(min(0.2 / omega.max(), damping_limit))

    def run(self, traj: Trajectory, setpoint: Array | None = None) -> SimulationResult:
        """Simulate a trajectory.

        Parameters
        ----------
        traj : Trajectory
            The planned motion, n samples.
        setpoint : ndarray, shape (n, n_force), optional
            Force setpoints of the force-controlled axes at the samples, N, in
            ``options.force_controlled`` order; required when there are any.

        Returns
        -------
        SimulationResult
            Forces and pose at the sample times.

        Raises
        ------
        ConfigError
            For missing setpoints or a run of more than :data:`MAX_STEPS` steps.
        SolverError
            If the simulation goes unstable (the time named).
        """
        import mujoco

        mech, opt = self.mech, self.options
        forced = tuple(opt.force_controlled)
        if forced and (setpoint is None or np.shape(setpoint) != (traj.n, len(forced))):
            raise ConfigError(
                f"verify: force setpoints of shape ({traj.n}, {len(forced)}) are needed for "
                f"the force-controlled axes {' '.join(forced)}; got "
                f"{None if setpoint is None else np.shape(setpoint)}"
            )
        sp = np.zeros((traj.n, 0)) if setpoint is None else np.asarray(setpoint, float)
        ps = platform_state(mech, traj)
        js = joint_state(mech, ps)
        rods = [mech.joint_index(pos.joint_name(pos.axes[-1])) for pos in mech.positioners]
        dt = opt.timestep or self.auto_timestep(js.d[:, rods].min(axis=0))
        steps_needed = (traj.t[-1] - traj.t[0] + opt.settle) / dt
        if steps_needed > MAX_STEPS:
            raise ConfigError(
                f"verify: {steps_needed:.3g} steps of {dt:.3g} s would be needed (more than "
                f"{MAX_STEPS:.0e}); set a larger verify.timestep, stiffer-free masses or a "
                "shorter trajectory"
            )
        warnings: list[str] = []
        previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(warnings.append)  # not into MUJOCO_LOG.TXT
        try:
            return self._run(Session(mech, opt, ps, js, sp, dt, warnings), traj)
        finally:
            mujoco.set_mju_user_warning(previous)

    def _run(self, session: Session, traj: Trajectory) -> SimulationResult:
        """Settle, then record and advance sample by sample."""
        mech, opt = self.mech, self.options
        n = traj.n
        drive = np.empty((n, len(mech.actuator_names)))
        joint_force = np.empty((n, len(mech.positioners), 3))
        position = np.empty((n, 3))
        rotation = np.empty((n, 3, 3))
        displacement = np.empty((n, len(mech.joint_names)))
        layout = session.layout
        columns = [
            mech.actuator_names.index(a) for a in (*layout.servo_names, *layout.motor_names)
        ]
        session.settle(opt.settle)
        intervals: Iterable[int] = range(n - 1)
        if opt.progress:
            from tqdm import tqdm

            intervals = tqdm(intervals, desc="simulating", unit="sample", disable=None)
        t = traj.t
        steps = 0
        start = time.perf_counter()

        def record(k: int) -> None:
            drive[k, columns], joint_force[k], position[k], rotation[k], displacement[k] = (
                session.record(k)
            )

        for k in intervals:
            record(k)
            steps += session.advance(k, float(t[k]), float(t[k + 1]))
        record(n - 1)
        return SimulationResult(
            t=np.array(t),
            drive=drive,
            joint_force=joint_force,
            position=position,
            rotation=rotation,
            joint_displacement=displacement,
            actuators=mech.actuator_names,
            force_controlled=tuple(opt.force_controlled),
            timestep=session.timestep,
            steps=steps,
            wall_time=time.perf_counter() - start,
            options=opt,
            positioners=tuple(pos.name for pos in mech.positioners),
        )
