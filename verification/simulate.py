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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dynamics.errors import ConfigError, SolverError
from dynamics.kinematics import joint_state, platform_state
from dynamics.mechanism import AXIS_INDEX, Mechanism, replace_axes
from dynamics.trajectory import Trajectory
from verification.mjcf import build_mjcf

Array = NDArray[np.float64]

#: The paper's experimental mode: these axes are force-controlled.
PAPER_FORCE_CONTROLLED = ("2x", "4z")


@dataclass(frozen=True)
class SimulationOptions:
    """How the forward simulation is set up.

    Attributes
    ----------
    force_controlled : tuple of str
        Active joints driven by force setpoints; the others track the planned
        joint trajectory with PD servos. ``()`` puts all five in position
        control.
    servo_stiffness : float
        k_p of every position loop, N/m.
    servo_damping : float
        Damping ratio of each loop against the mass it moves (its carriages,
        the rod and a 1 / n_pos share of the platform); sets k_v.
    spring_damping : float
        Damping ratio of the rod-tip springs against the rod's mass.
    timestep : float or None
        Integration step, s; None: 0.2 / ω_max, ω_max the fastest rod mode
        (rod mass on its axial spring and servo). Rounded down so that a
        whole number of steps spans every sample interval.
    settle : float
        Time held at the start pose, at rest, before the motion starts, s: the
        springs take up the static load there instead of in the first samples.
    progress : bool
        Show a progress bar on a terminal.
    """

    force_controlled: tuple[str, ...] = PAPER_FORCE_CONTROLLED
    servo_stiffness: float = 1e9
    servo_damping: float = 1.0
    spring_damping: float = 0.3
    timestep: float | None = None
    settle: float = 0.2
    progress: bool = False

    def validate(self, mech: Mechanism, field: str = "verify") -> None:
        """Refuse options that do not fit ``mech``, naming the field.

        Raises
        ------
        ConfigError
            For an unknown or passive joint in ``force_controlled``, more than
            the redundancy forced, or a non-positive number.
        """
        actuators = mech.actuator_names
        for name in self.force_controlled:
            if name not in actuators:
                raise ConfigError(
                    f"{field}.force_controlled: {name!r} is not an actuator; "
                    f"expected some of {' '.join(actuators)}"
                )
        redundancy = len(actuators) - 3
        if len(set(self.force_controlled)) > redundancy:
            raise ConfigError(
                f"{field}.force_controlled: {list(self.force_controlled)} force-controls "
                f"{len(self.force_controlled)} axes; at most the redundancy ({redundancy}) can "
                "be, or the platform is not held in position"
            )
        for key in ("servo_stiffness", "servo_damping", "spring_damping"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{field}.{key}: {value!r}; expected a finite number > 0")
        if self.timestep is not None and not (math.isfinite(self.timestep) and self.timestep > 0):
            raise ConfigError(f"{field}.timestep: {self.timestep!r}; expected a number > 0 s")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ConfigError(f"{field}.settle: {self.settle!r}; expected a number >= 0 s")

    @property
    def position_controlled_compliance(self) -> float:
        """1 / k_p, m/N: the compliance a position loop adds in series with its rod."""
        return 1.0 / self.servo_stiffness


@dataclass(frozen=True)
class SimulationResult:
    """What the simulation recorded at the trajectory's sample times.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times, s.
    drive : ndarray, shape (n, n_act)
        Actuator forces, N: the servo force of a position-controlled axis, the
        setpoint of a force-controlled one; in ``actuators`` order.
    joint_force : ndarray, shape (n, n_pos, 3)
        Force of each spherical joint on the platform (the tip springs), N.
    position : ndarray, shape (n, 3)
        Simulated O_t, m.
    rotation : ndarray, shape (n, 3, 3)
        Simulated platform orientation.
    joint_displacement : ndarray, shape (n, n_joints)
        Simulated joint readings, m, in joint-name order.
    actuators : tuple of str
        Actuator names.
    force_controlled : tuple of str
        The force-controlled ones.
    timestep : float
        Largest integration step used, s.
    steps : int
        Number of integration steps of the motion (the settling phase excluded).
    wall_time : float
        Seconds spent simulating.
    """

    t: Array
    drive: Array
    joint_force: Array
    position: Array
    rotation: Array
    joint_displacement: Array
    actuators: tuple[str, ...]
    force_controlled: tuple[str, ...]
    timestep: float
    steps: int
    wall_time: float
    options: SimulationOptions = field(default_factory=SimulationOptions)

    @property
    def position_controlled(self) -> tuple[str, ...]:
        """Actuators in position control."""
        return tuple(a for a in self.actuators if a not in self.force_controlled)


def with_servo_compliance(mech: Mechanism, options: SimulationOptions) -> Mechanism:
    """``mech`` with the simulation's servo compliance on its position-controlled axes.

    `dc` on this mechanism is the deformation-compatible allocation of the
    simulated machine: rods in series with the position loops.
    """
    c = options.position_controlled_compliance
    return replace_axes(
        mech,
        **{
            name: {"servo_compliance": c}
            for name in mech.actuator_names
            if name not in options.force_controlled
        },
    )


def quintic_hermite(
    h: float, s: Array, y0: Array, v0: Array, a0: Array, y1: Array, v1: Array, a1: Array
) -> tuple[Array, Array]:
    """Value and rate of the quintic through (y, ẏ, ÿ) at both ends of an interval.

    Parameters
    ----------
    h : float
        Interval length, s.
    s : ndarray, shape (k,)
        Normalised times in [0, 1].
    y0, v0, a0, y1, v1, a1 : ndarray, shape (m,)
        Value, rate and second rate at the start and the end.

    Returns
    -------
    y, v : ndarray, shape (k, m)
        The interpolant and its time derivative.
    """
    s = s[:, None]
    s2, s3, s4, s5 = s**2, s**3, s**4, s**5
    h00 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    h10 = s - 6 * s3 + 8 * s4 - 3 * s5
    h20 = 0.5 * (s2 - 3 * s3 + 3 * s4 - s5)
    h01 = 10 * s3 - 15 * s4 + 6 * s5
    h11 = -4 * s3 + 7 * s4 - 3 * s5
    h21 = 0.5 * (s3 - 2 * s4 + s5)
    y = h00 * y0 + h10 * h * v0 + h20 * h**2 * a0 + h01 * y1 + h11 * h * v1 + h21 * h**2 * a1
    d00 = -30 * s2 + 60 * s3 - 30 * s4
    d10 = 1 - 18 * s2 + 32 * s3 - 15 * s4
    d20 = 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4)
    d11 = -12 * s2 + 28 * s3 - 15 * s4
    d21 = 0.5 * (3 * s2 - 8 * s3 + 5 * s4)
    v = (d00 * y0 - d00 * y1) / h + d10 * v0 + d20 * h * a0 + d11 * v1 + d21 * h * a1
    return y, v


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
        mech = self.mech
        p, k = mech.joints[mech.joint_index(name)]
        pos = mech.positioners[p]
        return sum(a.mass for a in pos.axes[k:]) + mech.platform.mass / len(mech.positioners)

    def stiffness(self, d_rod: Array) -> tuple[Array, Array]:
        """Tip spring stiffness across and along each rod, N/m, shape (n_pos,) each."""
        lat, ax = [], []
        for p, pos in enumerate(self.mech.positioners):
            c_lat, c_ax = pos.rod.compliance(np.array([d_rod[p]]))
            lat.append(1.0 / c_lat[0])
            ax.append(1.0 / c_ax[0])
        return np.array(lat), np.array(ax)

    def auto_timestep(self, d_rod: Array) -> float:
        """A stable step for the stiffest rod, s.

        The smaller of 0.2 / ω_max, ω_max the fastest axial rod mode (rod mass
        on its spring and servo) at the shortest rod extension, and
        0.5 m_rod / k_v, since the servo damping is integrated explicitly.
        """
        opt = self.options
        kp = opt.servo_stiffness
        _, k_ax = self.stiffness(d_rod)
        masses = np.maximum([pos.axes[-1].mass for pos in self.mech.positioners], 1e-3)
        omega = np.sqrt((k_ax + kp) / masses)
        servo = [n for n in self.mech.actuator_names if n not in opt.force_controlled]
        kv = max(
            (2 * opt.servo_damping * math.sqrt(kp * self._moved_mass(n)) for n in servo),
            default=0.0,
        )
        damping_limit = 0.5 * float(masses.min()) / kv if kv > 0 else math.inf
        return float(min(0.2 / omega.max(), damping_limit))

    def run(self, traj: Trajectory, setpoint: Array | None = None) -> SimulationResult:
        """Simulate a trajectory (see :meth:`_run`), keeping MuJoCo's warnings off files."""
        import mujoco

        previous = mujoco.get_mju_user_warning()
        self.warnings: list[str] = []
        mujoco.set_mju_user_warning(self.warnings.append)
        try:
            return self._run(traj, setpoint)
        finally:
            mujoco.set_mju_user_warning(previous)

    def _run(self, traj: Trajectory, setpoint: Array | None = None) -> SimulationResult:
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
        """
        import mujoco
        from mujoco import rollout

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
        rod_index = [mech.joint_index(pos.joint_name(pos.axes[-1])) for pos in mech.positioners]
        dt_max = opt.timestep or self.auto_timestep(js.d[:, rod_index].min(axis=0))
        layout = build_mjcf(mech, ps.P[0], ps.R[0], forced, dt_max)
        model = mujoco.MjModel.from_xml_string(layout.xml)
        data = mujoco.MjData(model)

        def ids(kind: mujoco.mjtObj, names: tuple[str, ...] | list[str]) -> NDArray[np.intp]:
            return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.intp)

        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        spring_id = ids(act, layout.spring_names)
        servo_id = ids(act, [f"servo{n}" for n in layout.servo_names])
        motor_id = ids(act, [f"force{n}" for n in layout.motor_names])
        joint_id = ids(mujoco.mjtObj.mjOBJ_JOINT, list(mech.joint_names))
        qadr = model.jnt_qposadr[joint_id]
        vadr = model.jnt_dofadr[joint_id]
        servo_joint = np.array([mech.joint_index(n) for n in layout.servo_names], dtype=np.intp)
        drive_of = {n: i for i, n in enumerate(mech.actuator_names)}
        kp = opt.servo_stiffness
        kv = np.array(
            [
                2 * opt.servo_damping * math.sqrt(kp * self._moved_mass(n))
                for n in layout.servo_names
            ]
        )
        model.actuator_gainprm[servo_id, 0] = kp
        model.actuator_biasprm[servo_id, 1] = -kp
        model.actuator_biasprm[servo_id, 2] = -kv
        rod_mass = np.array([max(pos.axes[-1].mass, 1e-3) for pos in mech.positioners])
        axis_of_rod = np.array([AXIS_INDEX[p.axes[-1].direction] for p in mech.positioners])

        def set_springs(ahead: Array | float = 0.0) -> None:
            """Tip stiffness from the rod extensions, ``ahead`` (m) further along the plan."""
            k_lat, k_ax = self.stiffness(data.qpos[qadr[rod_index]] + ahead)
            k = np.repeat(k_lat[:, None], 3, axis=1)
            k[np.arange(k.shape[0]), axis_of_rod] = k_ax
            c = 2 * opt.spring_damping * np.sqrt(k * rod_mass[:, None])
            model.actuator_biasprm[spring_id, 1] = -k.ravel()
            model.actuator_biasprm[spring_id, 2] = -c.ravel()

        free_q = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "platform")]
        free_v = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "platform")]
        data.qpos[qadr] = js.d[0]
        set_springs()

        def servo_ctrl(d_ref: Array, v_ref: Array) -> Array:
            return d_ref + (kv / kp) * v_ref

        def check_stable(where: str, step: float) -> None:
            if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
                said = f" (MuJoCo: {self.warnings[-1].strip()})" if self.warnings else ""
                raise SolverError(
                    f"verify: the simulation went unstable {where} with a step of {step:.3g} s"
                    f"{said}; set a smaller verify.timestep (or leave it out for the automatic "
                    "one)"
                )

        # Settle at rest at the start pose: the springs take up the static load.
        settle_steps = int(math.ceil(opt.settle / dt_max))
        data.ctrl[servo_id] = servo_ctrl(js.d[0, servo_joint], 0.0 * kv)
        data.ctrl[motor_id] = sp[0]
        model.opt.timestep = dt_max
        for _ in range(settle_steps):
            mujoco.mj_step(model, data)
        check_stable("while settling at the start pose", dt_max)
        data.qvel[vadr] = js.v[0]
        data.qvel[free_v : free_v + 3] = ps.v_P[0]
        R_now = np.empty(9)
        mujoco.mju_quat2Mat(R_now, data.qpos[free_q + 3 : free_q + 7])
        data.qvel[free_v + 3 : free_v + 6] = R_now.reshape(3, 3).T @ ps.omega[0]

        n = traj.n
        drive = np.empty((n, len(mech.actuator_names)))
        joint_force = np.empty((n, len(mech.positioners), 3))
        position = np.empty((n, 3))
        rotation = np.empty((n, 3, 3))
        displacement = np.empty((n, len(mech.joint_names)))
        servo_cols = [drive_of[nm] for nm in layout.servo_names]
        motor_cols = [drive_of[nm] for nm in layout.motor_names]
        dd, dv, da = js.d[:, servo_joint], js.v[:, servo_joint], js.a[:, servo_joint]

        def record(k: int) -> None:
            data.ctrl[servo_id] = servo_ctrl(dd[k], dv[k])
            data.ctrl[motor_id] = sp[k]
            mujoco.mj_forward(model, data)
            drive[k, servo_cols] = data.actuator_force[servo_id]
            drive[k, motor_cols] = data.actuator_force[motor_id]
            joint_force[k] = data.actuator_force[spring_id].reshape(-1, 3)
            position[k] = data.qpos[free_q : free_q + 3]
            mujoco.mju_quat2Mat(R_now, data.qpos[free_q + 3 : free_q + 7])
            rotation[k] = R_now.reshape(3, 3)
            displacement[k] = data.qpos[qadr]

        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(model, spec))
        control = np.zeros((1, 0, model.nu))

        def advance(ctrl_servo: Array, ctrl_motor: Array) -> None:
            """Step through one sample interval in MuJoCo's C rollout loop."""
            nonlocal control
            m = ctrl_servo.shape[0]
            if control.shape[1] != m:
                control = np.zeros((1, m, model.nu))
            control[0][:, servo_id] = ctrl_servo
            control[0][:, motor_id] = ctrl_motor
            mujoco.mj_getState(model, data, state, spec)
            states, _ = rollout.rollout(model, data, state, control)
            mujoco.mj_setState(model, data, states[0, -1], spec)

        steps = 0
        start = time.perf_counter()
        intervals = range(n - 1)
        if opt.progress:
            from tqdm import tqdm

            intervals = tqdm(intervals, desc="simulating", unit="sample", disable=None)
        t = traj.t
        for k in intervals:
            record(k)
            # at the interval's midpoint, so that the stiffness does not lag the motion
            set_springs(0.5 * (js.d[k + 1, rod_index] - js.d[k, rod_index]))
            h = float(t[k + 1] - t[k])
            m = max(1, math.ceil(h / dt_max - 1e-9))
            model.opt.timestep = h / m
            s = np.arange(m) / m
            d_ref, v_ref = quintic_hermite(
                h, s, dd[k], dv[k], da[k], dd[k + 1], dv[k + 1], da[k + 1]
            )
            ctrl_servo = servo_ctrl(d_ref, v_ref)
            ctrl_motor = sp[k] + (sp[k + 1] - sp[k]) * s[:, None]
            advance(ctrl_servo, ctrl_motor)
            steps += m
            check_stable(f"between t = {t[k]:.6g} s and {t[k + 1]:.6g} s", h / m)
        record(n - 1)
        wall = time.perf_counter() - start
        return SimulationResult(
            t=np.array(t),
            drive=drive,
            joint_force=joint_force,
            position=position,
            rotation=rotation,
            joint_displacement=displacement,
            actuators=mech.actuator_names,
            force_controlled=forced,
            timestep=dt_max,
            steps=steps,
            wall_time=wall,
            options=opt,
        )
