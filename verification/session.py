"""One simulation run in MuJoCo: the compiled model, its state and the stepping.

:class:`verification.simulate.Simulator` builds a :class:`Session` per run and
drives it: :meth:`Session.settle` at the start pose, then for every sample
interval :meth:`Session.record` and :meth:`Session.advance`. The session owns
the MuJoCo objects, sets the servo gains and the rod stiffness on the model,
applies the external load, and turns MuJoCo's warnings into errors.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dynamics.kinematics import JointState, PlatformState
from dynamics.mechanism import AXIS_INDEX, Mechanism
from posture_align.errors import ConfigError, SolverError
from verification.mjcf import build_mjcf
from verification.options import SimulationOptions, servo_damping_gain, tip_stiffness

Array = NDArray[np.float64]


class Session:
    """A compiled MuJoCo model of the mechanism, set up for one planned motion.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    options : SimulationOptions
        Servo modes, gains and integration settings (validated).
    ps, js : PlatformState, JointState
        The planned platform and joint motion, n samples.
    setpoint : ndarray, shape (n, n_force)
        Force setpoints of the force-controlled axes, N.
    timestep : float
        Largest integration step, s.
    warnings : list of str
        Where MuJoCo's warning messages are collected.
    """

    def __init__(
        self,
        mech: Mechanism,
        options: SimulationOptions,
        ps: PlatformState,
        js: JointState,
        setpoint: Array,
        timestep: float,
        warnings: list[str],
    ) -> None:
        import mujoco

        opt = options
        self.mech, self.options = mech, options
        self.ps, self.js, self.setpoint = ps, js, setpoint
        self.timestep, self.warnings = timestep, warnings
        layout = build_mjcf(mech, ps.P[0], ps.R[0], tuple(opt.force_controlled), timestep)
        try:
            self.model = mujoco.MjModel.from_xml_string(layout.xml)
        except ValueError as exc:
            raise ConfigError(f"verify: MuJoCo refused the mechanism: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.layout = layout
        self.spring_id = self._ids(mujoco.mjtObj.mjOBJ_ACTUATOR, layout.spring_names)
        self.servo_id = self._ids(
            mujoco.mjtObj.mjOBJ_ACTUATOR, [f"servo{n}" for n in layout.servo_names]
        )
        self.motor_id = self._ids(
            mujoco.mjtObj.mjOBJ_ACTUATOR, [f"force{n}" for n in layout.motor_names]
        )
        joint_id = self._ids(mujoco.mjtObj.mjOBJ_JOINT, list(mech.joint_names))
        self.qadr = self.model.jnt_qposadr[joint_id]
        self.vadr = self.model.jnt_dofadr[joint_id]
        platform = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "platform")
        self.free_q = int(self.model.jnt_qposadr[platform])
        self.free_v = int(self.model.jnt_dofadr[platform])
        self.platform_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.rod_index = [
            mech.joint_index(pos.joint_name(pos.axes[-1])) for pos in mech.positioners
        ]
        self.rod_axis = np.array([AXIS_INDEX[p.axes[-1].direction] for p in mech.positioners])
        self.rod_mass = np.array([pos.axes[-1].mass for pos in mech.positioners])
        self.servo_joint = np.array(
            [mech.joint_index(n) for n in layout.servo_names], dtype=np.intp
        )
        self.kp = opt.servo_stiffness
        self.kv = np.array([servo_damping_gain(mech, opt, n) for n in layout.servo_names])
        self.model.actuator_gainprm[self.servo_id, 0] = self.kp
        self.model.actuator_biasprm[self.servo_id, 1] = -self.kp
        self.model.actuator_biasprm[self.servo_id, 2] = -self.kv
        # Controls for the rollout: ctrl, then xfrc_applied (the external load).
        self.control_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.state = np.empty(mujoco.mj_stateSize(self.model, self.state_spec))
        self.control_row = np.empty(mujoco.mj_stateSize(self.model, self.control_spec))
        self.R = np.empty(9)
        self.data.qpos[self.qadr] = js.d[0]
        self.set_springs()

    def _ids(self, kind: object, names: tuple[str, ...] | list[str]) -> NDArray[np.intp]:
        import mujoco

        return np.array([mujoco.mj_name2id(self.model, kind, n) for n in names], dtype=np.intp)

    # ------------------------------------------------------------------ model settings

    def set_springs(self, ahead: Array | float = 0.0, t: float | None = None) -> None:
        """Tip stiffness and damping from the rod extensions, ``ahead`` (m) along the plan."""
        d_rod = self.data.qpos[self.qadr[self.rod_index]] + ahead
        try:
            k_lat, k_ax = tip_stiffness(self.mech, d_rod)
        except ConfigError as exc:
            when = "" if t is None else f" at t = {t:.6g} s"
            raise SolverError(
                f"verify: the simulated rods left their guides{when} ({exc}); the simulation "
                "diverged: check verify.force_controlled and verify.timestep"
            ) from exc
        k = np.repeat(k_lat[:, None], 3, axis=1)
        k[np.arange(k.shape[0]), self.rod_axis] = k_ax
        c = 2 * self.options.spring_damping * np.sqrt(k * self.rod_mass[:, None])
        self.model.actuator_biasprm[self.spring_id, 1] = -k.ravel()
        self.model.actuator_biasprm[self.spring_id, 2] = -c.ravel()

    def servo_ctrl(self, d_ref: Array, v_ref: Array) -> Array:
        """Servo controls for reference positions and rates: d_ref + (k_v / k_p) v_ref."""
        return np.asarray(d_ref + (self.kv / self.kp) * v_ref)

    def external_load(self) -> Array:
        """The platform's xfrc_applied, shape (6,): F_ext and M_ext + (O_t − C) × F_ext."""
        mech = self.mech
        import mujoco

        mujoco.mju_quat2Mat(self.R, self.data.qpos[self.free_q + 3 : self.free_q + 7])
        lever = -self.R.reshape(3, 3) @ mech.platform.com
        force = mech.external_force
        return np.concatenate([force, mech.external_moment + np.cross(lever, force)])

    def set_inputs(self, servo: Array, motor: Array) -> None:
        """Write servo controls, motor setpoints and the external load into the data."""
        self.data.ctrl[self.servo_id] = servo
        self.data.ctrl[self.motor_id] = motor
        self.data.xfrc_applied[self.platform_body] = self.external_load()

    def check_stable(self, where: str, step: float) -> None:
        """Raise SolverError if MuJoCo raised any warning (it then resets or freezes the state)."""
        import mujoco

        names = {int(v): k for k, v in mujoco.mjtWarning.__members__.items()}
        raised = [names.get(i, str(i)) for i, w in enumerate(self.data.warning) if w.number]
        if raised:
            said = self.warnings[-1].strip() if self.warnings else ", ".join(raised)
            raise SolverError(
                f"verify: the simulation went unstable {where} with a step of {step:.3g} s "
                f"(MuJoCo: {said}); set a smaller verify.timestep (or leave it out for the "
                "automatic one)"
            )

    # ------------------------------------------------------------------ running

    def settle(self, seconds: float) -> None:
        """Hold the start pose at rest for ``seconds``, then set the planned velocities."""
        js, ps, data = self.js, self.ps, self.data
        steps = int(math.ceil(seconds / self.timestep))
        self.model.opt.timestep = self.timestep
        if steps:
            servo = self.servo_ctrl(js.d[0, self.servo_joint], np.zeros_like(self.kv))
            self.set_inputs(servo, self.setpoint[0])
            self._rollout(np.repeat(servo[None], steps, 0), np.repeat(self.setpoint[:1], steps, 0))
            self.check_stable("while settling at the start pose", self.timestep)
        data.qvel[self.vadr] = js.v[0]
        data.qvel[self.free_v : self.free_v + 3] = ps.v_P[0]
        import mujoco

        mujoco.mju_quat2Mat(self.R, data.qpos[self.free_q + 3 : self.free_q + 7])
        # A free joint's angular velocity is in the body frame.
        data.qvel[self.free_v + 3 : self.free_v + 6] = self.R.reshape(3, 3).T @ ps.omega[0]

    def record(self, k: int) -> tuple[Array, Array, Array, Array, Array]:
        """The simulated drives, joint forces, O_t, rotation and joint readings at sample k.

        Returns
        -------
        drive_servo, drive_motor : ndarray
            Forces of the servos and the motors, N.
        joint_force : ndarray, shape (n_pos, 3)
            Forces of the spherical joints on the platform, N.
        position : ndarray, shape (3,)
            O_t, m.
        rotation : ndarray, shape (3, 3)
            Platform orientation.
        """
        import mujoco

        js, data = self.js, self.data
        self.set_inputs(
            self.servo_ctrl(js.d[k, self.servo_joint], js.v[k, self.servo_joint]),
            self.setpoint[k],
        )
        mujoco.mj_forward(self.model, data)
        mujoco.mju_quat2Mat(self.R, data.qpos[self.free_q + 3 : self.free_q + 7])
        return (
            np.concatenate(
                [data.actuator_force[self.servo_id], data.actuator_force[self.motor_id]]
            ),
            data.actuator_force[self.spring_id].reshape(-1, 3).copy(),
            data.qpos[self.free_q : self.free_q + 3].copy(),
            self.R.reshape(3, 3).copy(),
            data.qpos[self.qadr].copy(),
        )

    def advance(self, k: int, t0: float, t1: float) -> int:
        """Integrate from sample k at t0 to sample k + 1 at t1; the number of steps taken."""
        from dynamics.hermite import quintic_hermite

        js, sp = self.js, self.setpoint
        # At the interval's midpoint, so that the stiffness does not lag the motion.
        self.set_springs(0.5 * (js.d[k + 1, self.rod_index] - js.d[k, self.rod_index]), t0)
        h = t1 - t0
        m = max(1, math.ceil(h / self.timestep - 1e-9))
        self.model.opt.timestep = h / m
        s = np.arange(m) / m
        j = self.servo_joint
        d_ref, v_ref = quintic_hermite(
            h,
            s,
            js.d[k, j],
            js.v[k, j],
            js.a[k, j],
            js.d[k + 1, j],
            js.v[k + 1, j],
            js.a[k + 1, j],
        )
        self._rollout(self.servo_ctrl(d_ref, v_ref), sp[k] + (sp[k + 1] - sp[k]) * s[:, None])
        self.check_stable(f"between t = {t0:.6g} s and {t1:.6g} s", h / m)
        return m

    def _rollout(self, servo: Array, motor: Array) -> None:
        """Step through the rows of ``servo`` and ``motor`` in MuJoCo's C rollout loop."""
        import mujoco
        from mujoco import rollout

        model, data = self.model, self.data
        self.set_inputs(servo[0], motor[0])
        mujoco.mj_getState(model, data, self.control_row, self.control_spec)
        control = np.repeat(self.control_row[None, None], servo.shape[0], axis=1)
        control[0][:, self.servo_id] = servo
        control[0][:, self.motor_id] = motor
        mujoco.mj_getState(model, data, self.state, self.state_spec)
        states, _ = rollout.rollout(
            model, data, self.state, control, control_spec=self.control_spec
        )
        mujoco.mj_setState(model, data, states[0, -1], self.state_spec)
