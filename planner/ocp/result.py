"""A solved optimal-control problem: the motion at the nodes, sampled exactly, re-checked."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates
from dynamics.trajectory import Trajectory
from planner.casadi_model import CasadiModel
from planner.ocp.problem import Control, Objective, OcpStatus, positive_int
from planner.ocp.symbolic_path import SymbolicPath
from planner.recheck import Recheck, recheck, recheck_allocation
from planner.retime import Retimed

__all__ = ["OcpResult", "evaluate_plan"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class OcpResult:
    """A solved optimal-control problem, at the nodes.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Node times, s (n = nodes).
    q, qd, qdd : ndarray, shape (n, dimension)
        Pose and its derivatives at the nodes; in acceleration mode q̈ is the
        value just after the node (the control of the interval it starts).
    f : ndarray, shape (n, m)
        Joint-force components, N (``mech.component_names``).
    drive : ndarray, shape (n, n_act)
        Driving forces of the smooth model, N.
    internal_force : ndarray, shape (n,)
        ‖f_int‖₂, N.
    T : float
        Duration, s.
    phase_durations : ndarray, shape (P,)
        Duration of every phase between consecutive poses, s.
    states : ndarray, shape (n, nx)
        Shooting states at the nodes: (q, q̇[, q̈]) or (s, ṡ[, s̈]).
    controls : ndarray, shape (n − 1, nu)
        The piecewise-constant control of every interval.
    control : Control
        Which derivative the control is.
    allocation : str
        ``free``, ``dc`` or ``mp``.
    objective : Objective
        What was minimised.
    objective_value : float
        Its value: weights · (T s, effort N²·s, energy J).
    effort : float
        ∫ Σ drive² dt, N²·s (trapezoid on the nodes).
    energy : float
        ∫ Σ |drive · v| dt, J (smooth absolute value, trapezoid).
    status : OcpStatus
        ``optimal`` or ``acceptable``.
    ipopt_status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    solve_time : float
        Wall time of the IPOPT solve, s.
    setup_time : float
        Wall time of building the problem, s.
    timing : dict of str to float
        ``total`` (= ``solve_time``) and CasADi's wall time per function, s:
        ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``.
        The rest of the total is IPOPT itself, mostly its linear solves.
    guess : str
        Source of the initial guess (``toppra``, ``polynomial``, ``user``, ...).
    path : SymbolicPath or None
        The fixed path.
    jerk_limits : ndarray, shape (n_joints,), or None
        Joint jerk limits, m/s³.
    coordinates : PoseCoordinates
        Which coordinates q is in (the machine's).
    recheck : Recheck or None
        The dense re-check with the exact model (filled by
        :func:`evaluate_plan`, which :func:`~planner.ocp.solve.solve_ocp` calls).
    evaluation : InverseDynamicsResult or None
        The exact model at the re-check's samples.
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    f: Array
    drive: Array
    internal_force: Array
    T: float
    phase_durations: Array
    states: Array
    controls: Array
    control: Control
    allocation: str
    objective: Objective
    objective_value: float
    effort: float
    energy: float
    status: OcpStatus
    ipopt_status: str
    iterations: int
    solve_time: float
    setup_time: float
    timing: dict[str, float]
    guess: str
    path: SymbolicPath | None = None
    jerk_limits: Array | None = None
    coordinates: PoseCoordinates = Z_ALPHA_BETA
    recheck: Recheck | None = None
    evaluation: InverseDynamicsResult | None = None

    @property
    def function_time(self) -> float:
        """Wall time of CasADi's function and derivative evaluations in the solve, s."""
        return float(sum(v for k, v in self.timing.items() if k.startswith("nlp_")))

    def dense(self, density: int = 10) -> dict[str, Array]:
        """Exact samples of the planned motion: ``density`` per interval, and the end.

        Parameters
        ----------
        density : int
            Samples per interval, >= 1.

        Returns
        -------
        dict of str to ndarray
            ``t`` (k,) s; ``q``, ``qd``, ``qdd``, ``qddd`` (k, 3); and for a
            fixed path ``s``, ``sd``, ``sdd`` (k,); otherwise ``s`` = t / T.
        """
        positive_int(density, "density", 1)
        order = 3 if self.control is Control.JERK else 2
        nq = self.controls.shape[1]
        h = np.diff(self.t)
        tau = (h[:, None] * (np.arange(density) / density)[None, :]).ravel()
        k = np.repeat(np.arange(h.size), density)
        t = np.concatenate([self.t[k] + tau, self.t[-1:]])
        tau = np.concatenate([tau, h[-1:]])
        k = np.concatenate([k, [h.size - 1]])
        X, u = self.states[k], self.controls[k]
        blocks = [X[:, i * nq : (i + 1) * nq] for i in range(order)] + [u]
        # The Taylor polynomial of the chain of integrators, exact within an interval.
        derivatives = []
        for i in range(order + 1):
            value = np.zeros_like(u)
            factorial = 1.0
            for j in range(i, order + 1):
                value = value + blocks[j] * tau[:, None] ** (j - i) / factorial
                factorial *= j - i + 1
            derivatives.append(value)
        # the end sample is the last node itself: its states exactly (0 at rest), not the
        # last interval's polynomial at its end, whose 1e-20 would make friction slide there
        for i in range(order):
            derivatives[i][-1] = self.states[-1, i * nq : (i + 1) * nq]
        derivatives += [np.zeros_like(u)] * (4 - len(derivatives))
        if self.path is None:
            q, qd, qdd, qddd = derivatives
            return {
                "t": t,
                "s": t / t[-1],
                "sd": np.full(t.size, 1.0 / t[-1]),
                "sdd": np.zeros(t.size),
                "q": q,
                "qd": qd,
                "qdd": qdd,
                "qddd": qddd,
            }
        s, sd, sdd, sddd = (np.asarray(d[:, 0]) for d in derivatives)
        s = np.clip(s, 0.0, 1.0)
        p = self.path.jet(s)
        return {
            "t": t,
            "s": s,
            "sd": sd,
            "sdd": sdd,
            "q": p[0],
            "qd": p[1] * sd[:, None],
            "qdd": p[2] * (sd**2)[:, None] + p[1] * sdd[:, None],
            "qddd": p[3] * (sd**3)[:, None]
            + 3 * p[2] * (sd * sdd)[:, None]
            + p[1] * sddd[:, None],
        }

    def to_trajectory(self, density: int = 10) -> Trajectory:
        """The planned motion sampled exactly, ``density`` samples per interval and the end."""
        d = self.dense(density)
        return Trajectory.from_arrays(d["t"], d["q"], d["qd"], d["qdd"], "plan", self.coordinates)

    def retimed(self, density: int = 10) -> Retimed:
        """The same samples as a path parameterisation (s = t / T when rest-to-rest)."""
        d = self.dense(density)
        return Retimed(
            t=d["t"],
            s=d["s"],
            sd=d["sd"],
            sdd=d["sdd"],
            grid_index=np.arange(self.t.size, dtype=np.intp) * density,
        )


def evaluate_plan(
    mech: Mechanism,
    limits: Limits,
    result: OcpResult,
    density: int = 10,
    allocation: str | None = None,
) -> OcpResult:
    """Evaluate the exact model densely on a planned motion and measure every limit.

    The samples are ``density`` per interval (:meth:`OcpResult.dense`); the
    limits are measured by :func:`planner.recheck.recheck`, the one re-check of
    every planner, with the joint jerks when the plan has jerk limits.

    Parameters
    ----------
    mech : Mechanism
        The machine, with its exact friction models (the elastoplastic bristle
        states are integrated along the motion).
    limits : Limits
        The limits the plan must hold.
    result : OcpResult
        The plan.
    density : int
        Samples per interval, >= 10.
    allocation : str, optional
        Allocation of the re-check of a ``free`` plan; default the first
        registered of :data:`planner.recheck.FREE_RECHECK` (``polygon`` and
        ``qp`` get the drive and internal-force bounds). A ``dc`` or ``mp``
        plan re-checks itself.

    Returns
    -------
    OcpResult
        ``result`` with ``recheck`` and ``evaluation`` filled.
    """
    positive_int(density, "plan.recheck_density", 10)
    method, options = recheck_allocation(
        result.allocation, limits, allocation, redundancy=mech.redundancy
    )
    d = result.dense(density)
    traj = Trajectory.from_arrays(d["t"], d["q"], d["qd"], d["qdd"], "plan", mech.coordinates)
    evaluation = inverse_dynamics(mech, traj, method, options)
    jerk = None
    if result.jerk_limits is not None:
        joint_jerk = CasadiModel(mech, friction=False).joint_jerk.map(d["t"].size)
        jerk = np.array(joint_jerk(d["q"].T, d["qd"].T, d["qdd"].T, d["qddd"].T)).T
    check = recheck(evaluation, limits, result.retimed(density), jerk, result.jerk_limits)
    return replace(result, recheck=check, evaluation=evaluation)
