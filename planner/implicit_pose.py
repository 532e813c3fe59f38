"""The pose of a layout whose closure ties an angle, as CasADi expressions (MODEL.md §8).

:meth:`dynamics.pose.PoseCoordinates.pose_expr` gives the pose in closed form
when every dependent coordinate is explicit (a 6-DOF machine, translations
held directly, the paper's γ ≡ 0). When the closure ties an angle in a way
with no closed form, the dependent coordinates q_d solve

    c_k(q) = (P + R λ_p − O_p)·e = 0 ,    R = Rz(γ) Ry(β) Rx(α),

the constraints of :class:`dynamics.closure.Closure`, for given independent
coordinates q_i. Here Newton's iteration

    q_d ← q_d − J_d⁻¹ c(q_i, q_d)

is unrolled :data:`NEWTON_STEPS` times from q_d = 0 (R = I: the start of
:meth:`dynamics.closure.ClosedCoordinates.solve`) in ``SX``. The result is
an explicit, differentiable expression of q_i: the Newton map's derivative
vanishes at the root, so the derivatives of the unrolled iterate tend to the
implicit-function derivatives (J_d q̇_d = −J_i q̇_i and its time derivative)
as fast as the iterate tends to the root. A CasADi ``rootfinder`` would give
the same, but it cannot be evaluated on ``SX`` symbols, which the model and
the transcription are built of.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from dynamics.closure import FULL, ClosedCoordinates
from dynamics.closure import Closure as ClosureConstraints
from dynamics.pose import rotation_entries

__all__ = ["NEWTON_STEPS", "implicit_pose_expr", "rotation_zyx"]

#: Unrolled Newton steps. The error squares each step: from R = I, poses
#: within a few tenths of a radian reach round-off in 4–5 steps, and their
#: first and second derivatives (rates, accelerations) one or two steps later.
NEWTON_STEPS = 8


def rotation_zyx(alpha: Any, beta: Any, gamma: Any) -> ca.SX:
    """R = Rz(γ) Ry(β) Rx(α), a 3 × 3 ``SX``, from :func:`dynamics.pose.rotation_entries`."""
    rows = rotation_entries(alpha, beta, ca, gamma)
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def _residual(closure: Any, q6: list[Any]) -> ca.SX:
    """c_k(q) of every constraint, in ``closure.held`` order, shape (c,)."""
    R = rotation_zyx(q6[3], q6[4], q6[5])
    P = ca.vertcat(*q6[:3])
    rows = []
    for p, e in closure.held:
        S = P + ca.mtimes(R, ca.DM(np.asarray(closure.anchors[p], dtype=float)))
        rows.append(S[e] - float(closure.origins[p, e]))
    return ca.vertcat(*rows)


def implicit_pose_expr(
    names: tuple[str, ...], closure: Any, q: Any
) -> tuple[list[Any], list[list[Any]], list[list[Any]]]:
    """P, R and the ζ_p from the independent coordinates, the closure solved by unrolled Newton.

    Parameters
    ----------
    names : tuple of str
        The independent coordinates, ``q[k]`` the k-th of them.
    closure : Closure
        The layout's constraints (``origins``, ``anchors``, ``held``), as
        :attr:`dynamics.mechanism.Mechanism.closure`.
    q : CasADi column
        The independent coordinates, m and rad.

    Returns
    -------
    P : list of 3
        x, y, z of O_t in the global frame, m.
    R : list of 3 lists of 3
        ``R[i][j]``, the rotation from the platform frame to the global frame.
    zeta : list of n_pos lists of 3
        ζ_p = R λ_p, m.

    Raises
    ------
    ConfigError
        For a choice of coordinates the closure does not fix, or dependent
        constraints, as :meth:`dynamics.closure.Closure.split` words it.
    """
    constraints = ClosureConstraints(
        np.asarray(closure.origins),
        np.asarray(closure.anchors),
        tuple(closure.held),
        tuple(getattr(closure, "names", ())),
    )
    dependent = ClosedCoordinates(constraints, tuple(names)).dependent
    qi = ca.SX.sym("qi", len(names))
    qd = ca.SX.sym("qd", len(dependent))

    def full(ind: Any, dep: Any) -> list[Any]:
        q6: list[Any] = [0.0] * 6
        for k, n in enumerate(names):
            q6[FULL.index(n)] = ind[k]
        for k, n in enumerate(dependent):
            q6[FULL.index(n)] = dep[k]
        return q6

    r = _residual(closure, full(qi, qd))
    step = ca.Function("newton", [qi, qd], [qd - ca.solve(ca.jacobian(r, qd), r)])
    y: Any = ca.SX.zeros(len(dependent))
    for _ in range(NEWTON_STEPS):
        y = step(q, y)
    q6 = full(q, y)
    R = rotation_zyx(q6[3], q6[4], q6[5])
    zeta = [ca.mtimes(R, ca.DM(np.asarray(lam, dtype=float))) for lam in closure.anchors]
    return (
        list(q6[:3]),
        [[R[i, j] for j in range(3)] for i in range(3)],
        [[z[i] for i in range(3)] for z in zeta],
    )
