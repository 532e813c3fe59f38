"""Initial guesses of the optimal-control planner: the quintic law or TOPPRA's motion."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from dynamics.hermite import QUINTIC_HERMITE
from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.trajectory import Trajectory
from planner.casadi_model import CasadiModel
from planner.ocp.problem import OcpOptions, OcpProblem
from planner.ocp.spec import validate
from planner.path import Path
from posture_align.errors import ConfigError, SolverError

__all__ = ["InitialGuess", "polynomial_guess", "polynomial_guess_on", "toppra_guess"]

Array = NDArray[np.float64]

#: Peak speed and acceleration of the quintic 10u³ − 15u⁴ + 6u⁵ on u ∈ [0, 1].
_QUINTIC_SPEED, _QUINTIC_ACCEL = 15.0 / 8.0, 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class InitialGuess:
    """A motion to start IPOPT from (it need not be feasible).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Times from 0, s, increasing.
    q, qd, qdd : ndarray, shape (n, dimension)
        Pose and its derivatives.
    s, sd, sdd : ndarray, shape (n,), optional
        Path parameter and its derivatives, for a fixed-path problem (without
        them such a problem starts from the polynomial guess).
    f : ndarray, shape (n, m), optional
        Joint-force components, N; default the ``dc`` allocation of the
        smooth model.
    source : str
        What produced it (reported in the result).
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    s: Array | None = None
    sd: Array | None = None
    sdd: Array | None = None
    f: Array | None = None
    source: str = "user"

    def slowed(self, factor: float) -> InitialGuess:
        """The same motion ``factor`` times slower (t·c, q̇/c, q̈/c²): inside the limits."""
        c = float(factor)
        return replace(
            self,
            t=self.t * c,
            qd=self.qd / c,
            qdd=self.qdd / c**2,
            sd=None if self.sd is None else self.sd / c,
            sdd=None if self.sdd is None else self.sdd / c**2,
        )

    @classmethod
    def from_trajectory(cls, traj: Trajectory, source: str = "trajectory") -> InitialGuess:
        """A guess from a sampled trajectory (times shifted to start at 0)."""
        return cls(t=traj.t - traj.t[0], q=traj.q, qd=traj.qd, qdd=traj.qdd, source=source)


#: Power coefficients of σ(u), the rest-to-rest rise from 0 to 1: the row of y1 of
#: the quintic Hermite interpolant.
RISE = QUINTIC_HERMITE[3]


def _quintic(u: Array) -> tuple[Array, Array, Array]:
    """The rest-to-rest law σ(u) = 10u³ − 15u⁴ + 6u⁵ and its first two derivatives.

    σ is the quintic Hermite interpolant from 0 to 1 at rest at both ends: its
    coefficients are the row of y1 of the shared :data:`dynamics.hermite.QUINTIC_HERMITE`
    (c_0 = c_1 = c_2 = 0). σ' = 30u²(1 − u)² and σ'' = 60u(1 − u)(1 − 2u) are
    its derivatives factored (a test checks them against the row); the
    factored forms keep the guess, and so the plans, as they were to the bit.
    """
    u = np.clip(u, 0.0, 1.0)
    c = RISE
    return (
        u**3 * (c[3] + c[4] * u + c[5] * u**2),
        30 * u**2 * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


def polynomial_guess(
    mech: Mechanism, limits: Limits, problem: OcpProblem, samples: int = 201
) -> InitialGuess:
    """A smooth rest-to-rest guess: the quintic time law along the path.

    Rest-to-rest problems follow the straight line between start and goal (a
    C² spline through start, vias and goal, :func:`planner.path.path_from_waypoints`);
    fixed-path problems the path. The duration is the shortest for which the
    law keeps every joint velocity within its limit, and the joint
    accelerations within theirs to first order.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Velocity and acceleration limits, shape (n_joints,).
    problem : OcpProblem
        The problem.
    samples : int
        Number of samples.

    Returns
    -------
    InitialGuess
        With ``s``, ``sd``, ``sdd`` the parameter of the followed path.
    """
    spec = validate(mech, limits, problem, OcpOptions())
    return polynomial_guess_on(mech, limits, spec.guide, samples)


def polynomial_guess_on(mech: Mechanism, limits: Limits, path: Path, samples: int) -> InitialGuess:
    """The quintic rest-to-rest law along ``path`` (see :func:`polynomial_guess`)."""
    model = CasadiModel(mech, friction=False)
    p = path.evaluate(np.linspace(0.0, 1.0, 401))
    _, v, a = model.kinematics.map(p.q.shape[0])(p.q.T, p.dq.T, p.ddq.T)
    speed = float(np.max(np.abs(np.array(v)) / limits.velocity[:, None]))
    curvature = float(np.max(np.abs(np.array(a)) / limits.acceleration[:, None]))
    T = max(
        _QUINTIC_SPEED * speed,
        math.sqrt(_QUINTIC_ACCEL * speed + _QUINTIC_SPEED**2 * curvature),
        1e-3,
    )
    t = np.linspace(0.0, T, samples)
    u, du, ddu = _quintic(t / T)
    du, ddu = du / T, ddu / T**2
    p = path.evaluate(u)
    return InitialGuess(
        t=t,
        q=p.q,
        qd=p.dq * du[:, None],
        qdd=p.ddq * du[:, None] ** 2 + p.dq * ddu[:, None],
        s=u,
        sd=du,
        sdd=ddu,
        source="polynomial",
    )


def toppra_guess(
    mech: Mechanism, limits: Limits, problem: OcpProblem, grid: int = 100
) -> InitialGuess:
    """TOPPRA's time-optimal motion on the straight (or fixed) path, as a guess.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        The limits.
    problem : OcpProblem
        The problem: its path (or the spline through its poses) and allocation.
    grid : int
        TOPPRA grid points.

    Returns
    -------
    InitialGuess
        The re-checked TOPPRA motion with its path parameter.

    Raises
    ------
    ConfigError
        If the TOPPRA planner is not available (toppra not installed).
    PostureAlignError
        What TOPPRA raises (an infeasible path, for example).
    """
    from planner import PLANNERS, PlanProblem

    try:
        toppra_plan = PLANNERS["toppra"]
    except SolverError:
        raise ConfigError(
            "plan.warm_start: 'toppra' needs the toppra package, not installed"
        ) from None
    spec = validate(mech, limits, problem, OcpOptions())
    result = toppra_plan(
        PlanProblem(
            mechanism=mech,
            limits=limits,
            path=spec.guide,
            allocation=spec.allocation,
            grid=grid,
            recheck_density=1,
            backoff=0,
            violation_tol=1e9,  # a guess: no back-off, whatever the re-check says
        )
    )
    r, traj = result.retimed, result.trajectory
    return InitialGuess(
        t=r.t, q=traj.q, qd=traj.qd, qdd=traj.qdd, s=r.s, sd=r.sd, sdd=r.sdd, source="toppra"
    )
