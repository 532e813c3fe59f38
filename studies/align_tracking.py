"""How the machine executes a planned move in ``posture-align align --simulate``.

The *ideal machine* (:func:`joint_move`) changes its actuated joints by the
planned increments from where the part truly is; the *MuJoCo* tracking
(:func:`simulate_motion`) simulates the planned motion as ``posture-align
verify`` does and gives the rigid error of the move, applied on top
(:func:`compose`). :func:`resolve_tracking` picks one and says why.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from posture_align.errors import ConfigError, SolverError
from verification.machine_fit import (
    full_pose,
    independent,
    joint_displacements,
    joint_jacobian,
    pose_jacobian,
)
from verification.tracker import euler_from_matrix, matrix_from_euler

if TYPE_CHECKING:
    from dynamics.mechanism import Mechanism
    from dynamics.trajectory import Trajectory
    from planner.problem import PlanResult
    from studies.case import Case
    from verification.options import SimulationOptions

__all__ = ["HOLD_SAMPLES", "TRACKING", "compose", "joint_move", "resolve_tracking",
           "simulate_motion", "with_hold"]

Array = NDArray[np.float64]

#: ``--tracking``: MuJoCo where available (auto), MuJoCo, or the ideal machine.
TRACKING = ("auto", "mujoco", "ideal")
#: Samples of the hold at the goal appended to a motion simulated in MuJoCo.
HOLD_SAMPLES = 10
#: Residual scale of the forward kinematics, m (only for the solver's numerics).
_SCALE = 1e-3


def joint_move(mech: Mechanism, q6_true: Array, start6: Array, end6: Array) -> Array:
    """The pose the ideal machine reaches by the planned joint increments from where it is.

    The pose q6 on the machine whose actuated joint displacements are
    d(q6_true) + d(end6) − d(start6) (least squares over the independent
    coordinates when the actuators are redundant; exact to second order in
    the error of the start).

    Parameters
    ----------
    mech : Mechanism
        The machine.
    q6_true, start6, end6 : numpy.ndarray, shape (6,)
        Where the part is, and the planned start and end poses, m and rad.

    Returns
    -------
    numpy.ndarray, shape (6,)
        The actual final pose (= ``end6`` to round-off when ``q6_true`` is ``start6``).
    """
    act = np.array([mech.joint_index(a) for a in mech.actuator_names], dtype=np.intp)
    cmd = (joint_displacements(mech, q6_true) + joint_displacements(mech, end6)
           - joint_displacements(mech, start6))[act]
    last = {"q6": np.asarray(end6, dtype=float)}

    def pose(q: Array) -> Array:
        last["q6"] = full_pose(mech, q, last["q6"])
        return last["q6"]

    def fun(q: Array) -> Array:
        return np.asarray((joint_displacements(mech, pose(q))[act] - cmd) / _SCALE)

    def jac(q: Array) -> Array:
        q6 = pose(q)
        return np.asarray(joint_jacobian(mech, q6)[act] @ pose_jacobian(mech, q6) / _SCALE)

    q0 = independent(mech, end6) + independent(mech, q6_true) - independent(mech, start6)
    sol = least_squares(fun, q0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=200)
    if not np.all(np.isfinite(sol.x)):
        raise SolverError(f"--simulate: the machine's forward kinematics failed: {sol.message}")
    return pose(np.asarray(sol.x, dtype=float))


def compose(error: tuple[Array, Array], q6: Array) -> Array:
    """The pose E·T of a rigid error E = (R_e, p_e) applied to the pose T = q6."""
    Re, pe = error
    R = Re @ matrix_from_euler(q6[3:])
    return np.concatenate([Re @ q6[:3] + pe, euler_from_matrix(R)])


def with_hold(traj: Trajectory, seconds: float) -> Trajectory:
    """The motion held at rest at its last pose for ``seconds`` more (HOLD_SAMPLES samples)."""
    from dynamics.trajectory import Trajectory

    if seconds <= 0:
        return traj
    extra = traj.t[-1] + seconds * np.arange(1, HOLD_SAMPLES + 1) / HOLD_SAMPLES
    zeros = np.zeros((HOLD_SAMPLES, traj.q.shape[1]))
    return Trajectory.from_arrays(
        np.r_[traj.t, extra], np.vstack([traj.q, np.repeat(traj.q[-1:], HOLD_SAMPLES, 0)]),
        np.vstack([traj.qd, zeros]), np.vstack([traj.qdd, zeros]),
        field="--simulate", coordinates=traj.coordinates)


def simulate_motion(mcase: Case, result: PlanResult, options: SimulationOptions,
                     points: Array) -> tuple[tuple[Array, Array], dict[str, Any]]:
    """Simulate a planned motion in MuJoCo: the rigid error of the move and its figures.

    The error is E_end · E_start⁻¹, E_k = (R_sim R_planᵀ, P_sim − R_sim R_planᵀ P_plan)
    at the settled start (sample 0) and at the end of the hold.

    Parameters
    ----------
    mcase : Case
        The case of the motion (:func:`studies.alignment.motion_case`).
    result : PlanResult
        Its plan; simulated with ``verify_case`` and the plan's allocation
        (the re-check's for ``free``), held at the goal for ``[verify] settle`` s.
    options : SimulationOptions
        The simulation settings.
    points : numpy.ndarray, shape (K, 3)
        The points at the planned end pose, global frame, m.

    Returns
    -------
    error : tuple of numpy.ndarray, shapes (3, 3) and (3,)
        (R_e, p_e) of the move, to apply with :func:`compose`.
    info : dict
        ``points_max`` (m: the largest distance the error moves ``points``),
        ``position_max`` (m) and ``angle_max`` (rad) during the motion,
        ``accuracy`` (verify's verdict), ``force_controlled``, ``timestep``
        (s), ``wall_time`` (s).

    Raises
    ------
    SolverError
        If the simulation goes unstable.
    """
    from studies.entry import verify_case

    method = result.recheck_allocation if result.allocation == "free" else result.allocation
    held = with_hold(result.trajectory, mcase.config.verify.settle)
    v = verify_case(replace(mcase, motion=held), method, options, check_step=False)
    sim, plan = v.sim, v.model.platform

    def err(k: int) -> tuple[Array, Array]:
        Re = sim.rotation[k] @ plan.R[k].T
        return Re, sim.position[k] - Re @ plan.P[k]

    (R0, p0), (R1, p1) = err(0), err(-1)
    Re = R1 @ R0.T
    error = (Re, p1 - Re @ p0)
    moved = points @ Re.T + error[1]
    cmp = v.comparison
    info = {
        "points_max": float(np.linalg.norm(moved - points, axis=1).max()),
        "position_max": float(cmp.position_error.max()),
        "angle_max": float(cmp.angle_error.max()),
        "accuracy": str(cmp.accuracy),
        "force_controlled": list(sim.force_controlled),
        "timestep": sim.timestep,
        "wall_time": sim.wall_time,
    }
    return error, info


def resolve_tracking(case: Case, requested: str, plan: bool) -> tuple[str, str,
                                                                       SimulationOptions | None]:
    """The tracking used, why, and the simulation settings (None for the ideal machine).

    Raises
    ------
    ConfigError
        For ``mujoco`` asked where it cannot run (no plan, MuJoCo not
        installed, ``[verify]`` settings that do not fit the machine).
    """
    if requested == "ideal":
        return "ideal", "the ideal machine, as asked (--tracking ideal)", None
    reason = None
    options = None
    if not plan:
        reason = "no motion is planned (--no-plan), so none can be simulated"
    elif importlib.util.find_spec("mujoco") is None:
        reason = "MuJoCo is not installed"
    else:
        from studies.entry import simulation_options

        try:
            options = simulation_options(case)
        except ConfigError as exc:
            reason = f"the MuJoCo simulation cannot run this machine ({exc})"
    if reason is None:
        forced = " ".join(options.force_controlled) if options else ""
        return "mujoco", ("the MuJoCo simulation of posture-align verify ([verify] settings; "
                          f"force-controlled: {forced or 'none'})"), options
    if requested == "mujoco":
        raise ConfigError(f"--tracking mujoco: {reason}; use --tracking ideal or auto")
    return "ideal", f"the ideal machine: {reason}", None
