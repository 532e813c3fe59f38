"""Fixed-cycle setpoints of a plan: the planned motion itself on a uniform time grid.

``plan --export-step DT`` (``[plan] export_step``) writes ``setpoints.csv``:
t = 0, DT, 2 DT, … and a last row at the plan's final time T, with ``d_J v_J
a_J`` per joint (m, m/s, m/s²) and ``drive_A`` per actuator (N). The motion is
the plan's own time law, not a spline refitted through ``trajectory.csv``:

- TOPPRA: on each grid segment s̈ = u_i is constant, so at τ = t − t_i
  s = s_i + ṡ_i τ + u_i τ²/2 and ṡ = ṡ_i + u_i τ (:mod:`planner.retime`),
  mapped through the path (q = q(s), q̇ = q' ṡ, q̈ = q' s̈ + q'' ṡ²);
- the optimal control: the chain of integrators' Taylor polynomial within each
  interval (:meth:`planner.ocp.result.OcpResult.dense`), at the given times.

At the times of ``trajectory.csv`` the export equals it (to rounding). The
drives are the inverse dynamics of the exported samples by the plan's own
(re-check) allocation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError

if TYPE_CHECKING:
    from planner.ocp.result import OcpResult
    from planner.problem import PlanProblem, PlanResult

Array = NDArray[np.float64]


def export_times(duration: float, step: float) -> Array:
    """T = 0, step, 2 step, … below ``duration``, then ``duration`` itself, s.

    A grid point within 1e-9 step of the end is dropped (the end row stands for it).

    Raises
    ------
    ConfigError
        If ``step`` is not finite and > 0, or is longer than the plan.
    """
    if not (isinstance(step, int | float) and math.isfinite(step) and step > 0):
        raise ConfigError(f"plan.export_step: expected a finite time step > 0 s, got {step!r}")
    if step > duration:
        digits = next(  # digits enough to tell the two apart
            (d for d in range(6, 17) if f"{step:.{d}g}" != f"{duration:.{d}g}"), 17
        )
        raise ConfigError(
            f"plan.export_step: {step:.{digits}g} s is longer than the plan "
            f"({duration:.{digits}g} s); expected a step <= the plan's duration"
        )
    n = int(math.floor(duration / step * (1 + 1e-12)))
    # k DT to the digits DT is written with: 351 x 0.004 is 1.404, not 1.4040000000000001
    t = np.round(step * np.arange(n + 1), _decimals(step))
    t = t[t < duration - 1e-9 * step]
    return np.concatenate([t, [duration]])


def _decimals(step: float) -> int:
    """Decimal places of the shortest ``repr`` of ``step``: 3 for 0.004, 5 for 1e-05."""
    mantissa, _, exponent = repr(float(step)).partition("e")
    places = len(mantissa.partition(".")[2].rstrip("0"))
    return max(0, places - int(exponent or 0))


def _toppra_motion(problem: PlanProblem, result: PlanResult, t: Array) -> Trajectory:
    from planner.retime import Retimed

    tg, s, sd, u = result.t_grid, result.s, result.sd, result.sdd
    i = np.clip(np.searchsorted(tg, t, side="right") - 1, 0, u.size - 1)
    tau = t - tg[i]
    ss = np.clip(s[i] + sd[i] * tau + 0.5 * u[i] * tau**2, s[0], s[-1])
    sds = np.maximum(sd[i] + u[i] * tau, 0.0)
    # the end is the plan's own last point: s = 1 and its end velocity exactly (at rest 0,
    # not the 1e-18 the last segment's formula leaves, whose friction would slide)
    end = t >= tg[-1]
    ss[end], sds[end] = s[-1], sd[-1]
    r = Retimed(t=t, s=ss, sd=sds, sdd=u[i], grid_index=np.zeros(0, dtype=np.intp))
    return r.trajectory(problem.geometric_path())


def _ocp_motion(ocp: OcpResult, t: Array) -> Trajectory:
    from planner.ocp.problem import Control

    order = 3 if ocp.control is Control.JERK else 2
    nq = ocp.controls.shape[1]
    k = np.clip(np.searchsorted(ocp.t, t, side="right") - 1, 0, ocp.t.size - 2)
    tau = t - ocp.t[k]
    X, u = ocp.states[k], ocp.controls[k]
    blocks = [X[:, i * nq : (i + 1) * nq] for i in range(order)] + [u]
    derivatives = []
    for i in range(3):
        value = np.zeros_like(u)
        factorial = 1.0
        for j in range(i, order + 1):
            value = value + blocks[j] * tau[:, None] ** (j - i) / factorial
            factorial *= j - i + 1
        derivatives.append(value)
    end = t >= ocp.t[-1]
    if end.any():  # the last node's own states (at rest exactly 0), not the last interval's
        last = ocp.states[-1]  # polynomial at its end, whose 1e-17 would slide the friction
        for i in range(order):
            derivatives[i][end] = last[i * nq : (i + 1) * nq]
    if ocp.path is None:
        q, qd, qdd = derivatives
    else:
        s, sd, sdd = (np.asarray(d[:, 0]) for d in derivatives)
        p = ocp.path.jet(np.clip(s, 0.0, 1.0))
        q = p[0]
        qd = p[1] * sd[:, None]
        qdd = p[2] * (sd**2)[:, None] + p[1] * sdd[:, None]
    return Trajectory.from_arrays(t, q, qd, qdd, "plan", ocp.coordinates)


def planned_motion(problem: PlanProblem, result: PlanResult, t: Array) -> Trajectory:
    """The plan's own motion at times ``t`` (s, within [0, T]), shape (len(t), ...)."""
    if result.ocp is not None:
        return _ocp_motion(result.ocp, np.asarray(t, dtype=float))
    return _toppra_motion(problem, result, np.asarray(t, dtype=float))


def setpoints(problem: PlanProblem, result: PlanResult, step: float) -> tuple[list[str], Array]:
    """Columns and values of ``setpoints.csv``, shape (k, 1 + 3 n_joints + n_act), SI."""
    from dynamics.kinematics import joint_state, platform_state
    from dynamics.newton_euler import inverse_dynamics
    from planner.recheck import recheck_allocation
    from studies.resources import check_samples

    mech = problem.mechanism
    if isinstance(step, int | float) and math.isfinite(step) and step > 0:
        # refused before any array of that length is made
        rows = float(result.duration) / step + 2.0
        check_samples(int(min(rows, 2**62)), len(mech.joints), "plan.export_step")
    # the plan's last sample time, as forces.csv and trajectory.csv have it
    t = export_times(float(result.trajectory.t[-1]), step)
    traj = planned_motion(problem, result, t)
    method, options = recheck_allocation(
        problem.allocation,
        problem.limits,
        problem.recheck_allocation,
        problem.recheck_options,
        problem.options,
        mech.redundancy,
    )
    dyn = inverse_dynamics(
        mech, traj, method, options, tol=problem.friction_tol, max_iter=problem.max_iter
    )
    js = joint_state(mech, platform_state(mech, traj))
    names, cols = ["t"], [t]
    for j, name in enumerate(mech.joint_names):
        names += [f"d_{name}", f"v_{name}", f"a_{name}"]
        cols += [js.d[:, j], js.v[:, j], js.a[:, j]]
    for a, name in enumerate(mech.actuator_names):
        names.append(f"drive_{name}")
        cols.append(dyn.drive[:, a])
    return names, np.column_stack(cols)
