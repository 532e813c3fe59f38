"""The transcription: multiple shooting with exact integration, as a structured NLP.

The control is piecewise constant over the intervals of a uniform grid per
phase: q̈ (s̈) drives a double integrator, or the jerk q⃛ (s⃛) a triple one, so
the shooting equations are exact polynomials (:func:`shoot`). Every block of
constraints — a node, the left side of an inner node, an interval, the total
duration — is written on its own few variables (:class:`planner.nlp.Block`) and
the blocks are assembled by :class:`planner.nlp.StructuredNlp`. The force
variables are in kN (:data:`F_SCALE`) and every inequality row is divided by
its bound; see :mod:`planner.ocp` for the rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from planner.casadi_model import CasadiModel
from planner.nlp import Block, StructuredNlp
from planner.ocp.guess import InitialGuess
from planner.ocp.problem import Control, Objective, OcpOptions
from planner.ocp.spec import Spec
from planner.ocp.symbolic_path import SymbolicPath
from planner.smooth_friction import smooth_abs

__all__ = [
    "F_SCALE",
    "Layout",
    "Transcription",
    "control_scale",
    "motion",
    "shoot",
    "transcribe",
]

Array = NDArray[np.float64]

#: Scale of the force variables, N.
F_SCALE = 1000.0


def shoot(X: Any, U: Any, h: Any, order: int) -> Any:
    """Exact step of a chain of ``order`` integrators driven by a constant control."""
    nq = U.shape[0]
    blocks = [X[i * nq : (i + 1) * nq, :] for i in range(order)]
    out = []
    for i in range(order):
        value = 0
        factorial = 1.0
        for j in range(i, order):
            value = value + blocks[j] * h ** (j - i) / factorial
            factorial *= j - i + 1
        value = value + U * h ** (order - i) / factorial
        out.append(value)
    return ca.vertcat(*out)


@dataclass
class Layout:
    """Where everything sits in the decision vector and in the constraint vector."""

    nx: int
    nu: int
    nf: int
    intervals: int
    phases: tuple[int, ...]
    row_names: list[str]
    row_nodes: NDArray[np.intp]
    row_scale: Array
    lbg: Array
    ubg: Array

    def split(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """X (nx, N+1), U (nu, N), F (nf, N+1), T (P,) from the decision vector."""
        N = self.intervals
        a = self.nx * (N + 1)
        b = a + self.nu * N
        c = b + self.nf * (N + 1)
        return (
            x[:a].reshape(N + 1, self.nx).T,
            x[a:b].reshape(N, self.nu).T,
            x[b:c].reshape(N + 1, self.nf).T,
            x[c:],
        )

    def join(self, X: Array, U: Array, F: Array, T: Array) -> Array:
        """The decision vector from its parts (the inverse of :meth:`split`)."""
        return np.concatenate([X.T.ravel(), U.T.ravel(), F.T.ravel(), np.asarray(T, float)])

    def steps(self, T: Array) -> Array:
        """The step h_k of every interval, s, from the phase durations."""
        return np.repeat(np.asarray(T, float) / np.array(self.phases), self.phases)


@dataclass(frozen=True)
class Transcription:
    """The assembled NLP and what reads its solution.

    Attributes
    ----------
    layout : Layout
        Where everything sits in the decision and constraint vectors.
    nlp : StructuredNlp
        The NLP with its assembled derivatives.
    nodes : casadi.Function
        (X, U at the nodes, F) → q, q̇, q̈, q⃛, f, drive, ‖f_int‖², v of the
        active joints, mapped over the N + 1 nodes.
    """

    layout: Layout
    nlp: StructuredNlp
    nodes: Any


def motion(
    path: SymbolicPath | None, x: Any, u: Any, jerk_mode: bool
) -> tuple[Any, Any, Any, Any]:
    """q, q̇, q̈, q⃛ at a node from the state and the control (of a fixed path when given).

    Without a path the state is (q, q̇[, q̈]) and the control q̈ (q⃛), each of
    the coordinates' dimension, the control's length.
    """
    if path is None:
        nq = u.shape[0]
        if jerk_mode:
            return x[0:nq], x[nq : 2 * nq], x[2 * nq : 3 * nq], u
        return x[0:nq], x[nq : 2 * nq], u, ca.DM.zeros(nq)
    s, sd = x[0], x[1]
    sdd, sddd = (x[2], u[0]) if jerk_mode else (u[0], 0.0)
    p0, p1, p2, p3 = path.symbolic(s)
    return (
        p0,
        p1 * sd,
        p2 * sd**2 + p1 * sdd,
        p3 * sd**3 + 3 * p2 * sd * sdd + p1 * sddd,
    )


def control_scale(spec: Spec, guess: InitialGuess) -> Array:
    """Typical size of the control of every coordinate, from the polynomial guess."""
    assert guess.sdd is not None
    series = guess.sdd[:, None] if spec.fixed_path else guess.qdd
    if spec.control is Control.JERK:
        series = np.diff(series, axis=0) / np.diff(guess.t)[:, None]
    peak = np.max(np.abs(series), axis=0)
    return np.asarray(np.maximum(peak, 1e-3 * float(peak.max()) + 1e-12))


def transcribe(
    mech: Mechanism,
    limits: Limits,
    spec: Spec,
    options: OcpOptions,
    model: CasadiModel,
    phases: tuple[int, ...],
    u_scale: Array,
) -> Transcription:
    """The NLP of a validated problem: its blocks, assembled, and where everything sits.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        The limits held at the nodes (and the middle of every interval).
    spec : Spec
        The validated problem.
    options : OcpOptions
        The options (``energy_width``, ``jit``).
    model : CasadiModel
        The smooth model.
    phases : tuple of int
        Intervals per phase.
    u_scale : ndarray, shape (nu,)
        Typical size of the control, for the regularisation.

    Returns
    -------
    Transcription
    """
    opts = options
    P = len(phases)
    N = sum(phases)
    jerk_mode = spec.control is Control.JERK
    order = 3 if jerk_mode else 2
    coordinates = mech.coordinates.names
    nq = 1 if spec.fixed_path else len(coordinates)
    nx, nu = nq * order, nq
    dyn = model.allocated_dynamics(spec.allocation)
    n_alloc = model.m if spec.allocation == "free" else 6
    lifted = spec.allocation != "mp"  # f_int = f − Gᵀμ with G f_int = 0
    nf = n_alloc + (6 if lifted else 0)
    names = mech.joint_names
    act = mech.actuator_names
    active = np.flatnonzero(mech.active_mask).tolist()
    jerk_rows = np.flatnonzero(np.isfinite(spec.jerk)).tolist() if spec.jerk is not None else []
    ones = np.ones(len(names))

    # One node: the joint-space motion from the state and control, then every row.
    xk, uk, fk = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("f", nf)
    q, qd, qdd, qddd = motion(spec.path, xk, uk, jerk_mode)
    out = dyn(q=q, qd=qd, qdd=qdd, x=F_SCALE * fk[:n_alloc])
    drive_scale = np.max(np.abs(limits.drive), axis=1)
    r = float(limits.internal_force)
    rows = [out["d"], out["v"] / limits.velocity, out["a"] / limits.acceleration]
    row_names = [f"stroke {n}" for n in names] + [f"velocity {n}" for n in names]
    row_names += [f"acceleration {n}" for n in names]
    row_scale = [ones, limits.velocity, limits.acceleration]
    lo = [limits.stroke[:, 0], -ones, -ones]
    hi = [limits.stroke[:, 1], ones, ones]
    jerk_expr = None
    if jerk_rows:
        assert spec.jerk is not None
        jerk_limit = spec.jerk[jerk_rows]
        jerk_expr = model.joint_jerk(q, qd, qdd, qddd)[jerk_rows] / jerk_limit
        rows.append(jerk_expr)
        row_names += [f"jerk {names[j]}" for j in jerk_rows]
        row_scale.append(jerk_limit)
        lo.append(-np.ones(len(jerk_rows)))
        hi.append(np.ones(len(jerk_rows)))
    wrench = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    rows += [out["residual"] / F_SCALE, out["drive"] / drive_scale]
    row_names += [f"equilibrium {c}" for c in wrench] + [f"drive {n}" for n in act]
    row_scale += [np.full(6, F_SCALE), drive_scale]
    lo += [np.zeros(6), limits.drive[:, 0] / drive_scale]
    hi += [np.zeros(6), limits.drive[:, 1] / drive_scale]
    fint: Any = 0.0
    if lifted:
        f_int = out["f"] / F_SCALE - ca.mtimes(out["G"].T, fk[n_alloc:])
        fint = ca.sumsqr(f_int) * (F_SCALE / r) ** 2
        rows += [ca.mtimes(out["G"], f_int), fint]
        row_names += [f"internal force projection {c}" for c in wrench]
        row_names.append("internal force (squared, per r²)")
        row_scale += [np.full(6, F_SCALE), np.ones(1)]
        lo += [np.zeros(6), np.array([-np.inf])]
        hi += [np.zeros(6), np.ones(1)]
    v_act = out["v"][active]
    nodes_fn = ca.Function(
        "nodes",
        [xk, uk, fk],
        [q, qd, qdd, qddd, out["f"], out["drive"], out["internal_force_sq"], v_act],
    ).map(N + 1)

    # Objective parameters: 1/J_ref, weights of time, effort, energy, regularisation.
    p = ca.SX.sym("p", 5)
    Ta, Tb = ca.SX.sym("Ta"), ca.SX.sym("Tb")
    coef = ca.SX.sym("coef", 2)  # trapezoid weights of the node: h_{k−1}/2, h_k/2 per T
    rate: Any = 0.0
    if spec.objective in (Objective.TIME_EFFORT, Objective.EFFORT):
        rate = rate + p[2] * ca.sumsqr(out["drive"])
    if spec.objective is Objective.TIME_ENERGY:
        power = ca.sum1(smooth_abs(out["drive"] * v_act, opts.energy_width))
        rate = rate + p[3] * power
    node_obj = p[0] * rate * (coef[0] * Ta + coef[1] * Tb)
    if spec.allocation == "free":
        node_obj = node_obj + p[4] * fint / (N + 1)

    # Indices of the decision vector: X, U, F node-major, then T.
    iX = np.arange(nx * (N + 1)).reshape(N + 1, nx)
    iU = nx * (N + 1) + np.arange(nu * N).reshape(N, nu)
    iF = nx * (N + 1) + nu * N + np.arange(nf * (N + 1)).reshape(N + 1, nf)
    iT = nx * (N + 1) + nu * N + nf * (N + 1) + np.arange(P)
    n_x = int(iT[-1]) + 1
    phase_of = np.repeat(np.arange(P), phases)  # phase of every interval
    inv_n = 1.0 / np.array(phases, float)
    k_all = np.arange(N + 1)
    before = phase_of[np.maximum(k_all - 1, 0)]
    after = phase_of[np.minimum(k_all, N - 1)]
    node_const = np.column_stack(
        [
            np.where(k_all > 0, 0.5 * inv_n[before], 0.0),
            np.where(k_all < N, 0.5 * inv_n[after], 0.0),
        ]
    )
    blocks = [
        Block(
            name="node",
            z=ca.vertcat(xk, uk, fk, Ta, Tb),
            c=coef,
            rows=ca.vertcat(*rows),
            obj=node_obj,
            index=np.hstack(
                [iX, iU[np.minimum(k_all, N - 1)], iF, iT[before, None], iT[after, None]]
            ),
            const=node_const,
            lo=np.concatenate(lo),
            hi=np.concatenate(hi),
            row_names=row_names,
            row_scale=np.concatenate(row_scale),
            nodes=k_all,
        )
    ]
    # The other side of every inner node: the joint accelerations (jerks) with the
    # previous interval's control (q̈ or q⃛ jumps at a node; on a curved path so does
    # the joint acceleration).
    left_rows = jerk_expr if jerk_mode else out["a"] / limits.acceleration
    if left_rows is not None and N > 1:
        if jerk_mode:
            assert spec.jerk is not None
            left_names = [f"jerk {names[j]} (left of node)" for j in jerk_rows]
            left_scale = spec.jerk[jerk_rows]
        else:
            left_names = [f"acceleration {n} (left of node)" for n in names]
            left_scale = limits.acceleration
        inner = np.arange(1, N)
        blocks.append(
            Block(
                name="left",
                z=ca.vertcat(xk, uk),
                c=ca.SX.sym("none", 0),
                rows=left_rows,
                obj=ca.SX(0.0),
                index=np.hstack([iX[inner], iU[inner - 1]]),
                const=np.zeros((N - 1, 0)),
                lo=-np.ones(len(left_names)),
                hi=np.ones(len(left_names)),
                row_names=left_names,
                row_scale=np.asarray(left_scale, float),
                nodes=inner,
            )
        )
    # Shooting: exact integration over every interval; the time and smoothness terms.
    xk1, Tk, inv = ca.SX.sym("x1", nx), ca.SX.sym("T"), ca.SX.sym("inv_n")
    h = Tk * inv
    defect = xk1 - shoot(xk, uk, h, order)
    # Joint speeds and accelerations at the middle of the interval too: on a curved
    # path (or with the jerk as control) they peak between the nodes.
    q_mid, qd_mid, qdd_mid, _ = motion(spec.path, shoot(xk, uk, h / 2, order), uk, jerk_mode)
    _, v_mid, a_mid = model.kinematics(q_mid, qd_mid, qdd_mid)
    mid = ca.vertcat(v_mid / limits.velocity, a_mid / limits.acceleration)
    interval_obj = p[0] * p[1] * h + p[4] * ca.sumsqr(uk / u_scale) / N
    state_names = (
        ["s", "ds", "dds"][:nx]
        if spec.fixed_path
        else [f"{d} {c}" for d in ("q", "qd", "qdd")[:order] for c in coordinates]
    )
    k_int = np.arange(N)
    blocks.append(
        Block(
            name="interval",
            z=ca.vertcat(xk, xk1, uk, Tk),
            c=inv,
            rows=ca.vertcat(defect, mid),
            obj=interval_obj,
            index=np.hstack([iX[:-1], iX[1:], iU, iT[phase_of, None]]),
            const=inv_n[phase_of, None],
            lo=np.concatenate([np.zeros(nx), -ones, -ones]),
            hi=np.concatenate([np.zeros(nx), ones, ones]),
            row_names=[f"continuity {n}" for n in state_names]
            + [f"velocity {n} (middle of interval)" for n in names]
            + [f"acceleration {n} (middle of interval)" for n in names],
            row_scale=np.concatenate([np.ones(nx), limits.velocity, limits.acceleration]),
            nodes=k_int + 1,
        )
    )
    if spec.objective is Objective.EFFORT and P > 1:
        assert spec.duration is not None
        T_all = ca.SX.sym("T", P)
        blocks.append(
            Block(
                name="duration",
                z=T_all,
                c=ca.SX.sym("none", 0),
                rows=ca.sum1(T_all),
                obj=ca.SX(0.0),
                index=iT[None, :],
                const=np.zeros((1, 0)),
                lo=np.array([spec.duration]),
                hi=np.array([spec.duration]),
                row_names=["total duration"],
                row_scale=np.ones(1),
                nodes=np.array([N]),
            )
        )
    nlp = StructuredNlp(blocks, n_x, p, jit=opts.jit)
    layout = Layout(
        nx=nx,
        nu=nu,
        nf=nf,
        intervals=N,
        phases=phases,
        row_names=[n for b in blocks for _ in range(b.n) for n in b.row_names],
        row_nodes=np.concatenate([np.repeat(b.nodes, len(b.row_names)) for b in blocks]),
        row_scale=np.concatenate([np.tile(b.row_scale, b.n) for b in blocks]),
        lbg=np.concatenate([np.tile(b.lo, b.n) for b in blocks]),
        ubg=np.concatenate([np.tile(b.hi, b.n) for b in blocks]),
    )
    return Transcription(layout=layout, nlp=nlp, nodes=nodes_fn)
