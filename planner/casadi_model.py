"""The machine's kinematics and Newton–Euler inverse dynamics as CasADi ``SX`` functions.

This is a second, independent formulation of :mod:`dynamics.kinematics` and
:mod:`dynamics.newton_euler` for symbolic q, q̇, q̈ and joint-force components
f, used by the optimal-control planner (:mod:`planner.ocp`). Where the numpy
model uses the paper's closed-form rates (Eqs. 6–13), this one differentiates
positions by automatic differentiation along the motion:

    v = (∂x/∂q) q̇ ,    a = ∂(∂x/∂q q̇)/∂q q̇ + (∂x/∂q) q̈

for every point x(q) (spherical joints S_i, platform centre of mass C), and the
angular velocity from Ṙ Rᵀ = [ω]×. The tests check that both formulations
agree to rounding.

Friction is the smooth form of :mod:`planner.smooth_friction`. The passive
components of the joint forces (MODEL.md §4), F_i · n_j = −F_fr,j − load_j · n_j,
depend on friction, whose normal load depends on the joint forces again; the
fixed point is unrolled a fixed number of passes. The map contracts by about
mu_c per pass (0.005 for the preset): 5 passes (the default here, for the
comparison with numpy) leave about 1e-11 of the friction, the 2 of the planner
about 3e-5 of it (< 1e-3 N).

Symbols (MODEL.md §4–§5): ``G`` (6 × m) and ``w`` (6,) of G f = w over the m
unknown components f; ``c`` (m,) the rod-tip compliances along them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from dynamics.friction import NormalLoad
from dynamics.mechanism import AXIS_INDEX, Mechanism
from dynamics.newton_euler import BranchInertia
from planner.implicit_pose import implicit_pose_expr
from planner.smooth_friction import (
    FrictionSmoothing,
    smooth_abs,
    smooth_friction_force,
    smooth_norm2,
)
from posture_align.errors import ConfigError

__all__ = ["CasadiModel"]

#: Default number of unrolled passes of the passive-friction fixed point.
FRICTION_PASSES = 5


def _rates(x: ca.SX, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Velocity and acceleration of a point x(q) along a motion, by forward AD."""
    v = ca.jtimes(x, q, qd)
    a = ca.jtimes(v, q, qd) + ca.jtimes(x, q, qdd)
    return v, a


@dataclass
class CasadiModel:
    """Kinematics and inverse dynamics of a mechanism as CasADi functions.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    smoothing : FrictionSmoothing
        Widths of the smooth friction substitutes.
    friction : bool
        False to leave friction out (the rigid model).
    friction_passes : int
        Unrolled passes of the passive-friction fixed point.

    Attributes
    ----------
    kinematics : casadi.Function
        ``(q, qd, qdd) -> (d, v, a)``: q (dimension,), the machine's coordinates
        (:attr:`Mechanism.coordinates`; the paper's z m, α rad, β rad), and its
        derivatives to joint displacements (m), velocities (m/s) and
        accelerations (m/s²) of every joint, shape (n_joints,), joint-name order.
    joint_jerk : casadi.Function
        ``(q, qd, qdd, qddd) -> jerk``: joint jerks, shape (n_joints,), m/s³.
    dynamics : casadi.Function
        ``allocated_dynamics("free")``: ``(q, qd, qdd, x) -> (drive, residual,
        internal_force_sq, G, w, compliance, friction, passive, f, d, v, a)``
        for the unknown components x = f (shape (m,), N, order of
        ``mech.component_names``): driving forces (n_act,) N; G f − w (6,)
        N, N·m; ‖(I − G⁺G) f‖² N²; G (6, m); w (6,); compliances c (m,) m/N;
        friction of every joint (n_joints,) N; the passive components (k,) N;
        f itself; the joint kinematics as in ``kinematics``.
    """

    mech: Mechanism
    smoothing: FrictionSmoothing = field(default_factory=FrictionSmoothing)
    friction: bool = True
    friction_passes: int = FRICTION_PASSES
    kinematics: ca.Function = field(init=False, repr=False)
    joint_jerk: ca.Function = field(init=False, repr=False)
    dynamics: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.friction_passes, bool) or not (
            isinstance(self.friction_passes, int) and self.friction_passes >= 1
        ):
            raise ConfigError(
                f"friction_passes: expected an integer >= 1, got {self.friction_passes!r}"
            )
        mech = self.mech
        jp, jd = mech.joint_positioner, mech.joint_direction
        self.n_joints = len(mech.joints)
        self.n_act = int(np.count_nonzero(mech.active_mask))
        self.m = len(mech.components)
        self.unknown = [3 * p + e for p, e in mech.components]
        self.passive_joints = [int(j) for j in np.flatnonzero(~mech.active_mask)]
        self.passive = [3 * int(jp[j]) + int(jd[j]) for j in self.passive_joints]
        self._functions: dict[str, ca.Function] = {}
        self.nq = mech.coordinates.dimension
        q, qd, qdd, qddd = (ca.SX.sym(n, self.nq) for n in ("q", "qd", "qdd", "qddd"))
        kin = self._kinematics(q, qd, qdd)
        d, v, a = kin["d"], kin["v"], kin["a"]
        jerk = ca.jtimes(a, q, qd) + ca.jtimes(a, qd, qdd) + ca.jtimes(a, qdd, qddd)
        self.kinematics = ca.Function(
            "kinematics", [q, qd, qdd], [d, v, a], ["q", "qd", "qdd"], ["d", "v", "a"]
        )
        self.joint_jerk = ca.Function(
            "joint_jerk", [q, qd, qdd, qddd], [jerk], ["q", "qd", "qdd", "qddd"], ["jerk"]
        )
        self.dynamics = self.allocated_dynamics("free")

    def allocated_dynamics(self, allocation: str) -> ca.Function:
        """The inverse dynamics with the joint forces given by an allocation.

        Parameters
        ----------
        allocation : {"free", "dc", "mp"}
            ``free``: the input x is f itself (m,), N. ``dc``: x is λ (6,) and
            f = K Gᵀ λ with K = c_ref / c (c_ref the smallest compliance at the
            home height, so K is dimensionless and λ is in N); with G f = w this
            is the closed form f = K Gᵀ (G K Gᵀ)⁻¹ w of MODEL.md §5. ``mp``:
            f = Gᵀ λ, the Moore–Penrose solution once G f = w holds.

        Returns
        -------
        casadi.Function
            ``(q, qd, qdd, x) -> (drive, residual, internal_force_sq, G, w,
            compliance, friction, passive, f, d, v, a)``; see the class
            docstring, plus f (m,) N and the joint kinematics (n_joints,).
        """
        if allocation in self._functions:
            return self._functions[allocation]
        if allocation not in ("free", "dc", "mp"):
            raise ConfigError(
                f"plan.allocation: {allocation!r} is not an allocation of the optimal-control "
                "planner; expected free, dc or mp"
            )
        q, qd, qdd = (ca.SX.sym(n, self.nq) for n in ("q", "qd", "qdd"))
        kin = self._kinematics(q, qd, qdd)
        plat = self._platform(kin)
        compliance = self._compliance(kin["d"])
        if allocation == "free":
            x = ca.SX.sym("f", self.m)
            f = x
        else:
            x = ca.SX.sym("lam", 6)
            GT = plat["G"].T
            if allocation == "dc":
                GT = ca.diag(self.reference_compliance / compliance) @ GT
            f = ca.mtimes(GT, x)
        out = self._dynamics(kin, plat, f)
        out.update(compliance=compliance, f=f, d=kin["d"], v=kin["v"], a=kin["a"])
        names = [
            "drive",
            "residual",
            "internal_force_sq",
            "G",
            "w",
            "compliance",
            "friction",
            "passive",
            "f",
            "d",
            "v",
            "a",
        ]
        fn = ca.Function(
            f"dynamics_{allocation}",
            [q, qd, qdd, x],
            [out[n] for n in names],
            ["q", "qd", "qdd", "x"],
            names,
        )
        self._functions[allocation] = fn
        return fn

    @property
    def reference_compliance(self) -> float:
        """c_ref: the smallest compliance of the unknown components at the home height, m/N."""
        c = []
        for pos in self.mech.positioners:
            c_lateral, c_axial = pos.rod.compliance(np.array([pos.rod.home_height]))
            c += [float(c_lateral[0]), float(c_axial[0])]
        return float(min(c))

    # ------------------------------------------------------------------ kinematics

    def _kinematics(self, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> dict[str, Any]:
        mech = self.mech
        # The pose from the machine's coordinates: the formula of the numpy model,
        # or, where its closure ties an angle implicitly, the unrolled Newton solve.
        try:
            P, rows, zetas = mech.coordinates.pose_expr(q, mech.closure, ca)
        except ConfigError:
            P, rows, zetas = implicit_pose_expr(mech.coordinates.names, mech.closure, q)
        R = ca.vertcat(*[ca.horzcat(*row) for row in rows])
        zeta = [ca.vertcat(*z) for z in zetas]
        P_vec = ca.vertcat(*P)
        C = P_vec + ca.mtimes(R, ca.DM(mech.platform.com))
        S = [P_vec + z for z in zeta]
        S_rates = [_rates(s, q, qd, qdd) for s in S]
        v_C, a_C = _rates(C, q, qd, qdd)
        # [ω]× = Ṙ Rᵀ, and ω̇ = ∂ω/∂q q̇ + ∂ω/∂q̇ q̈.
        R_dot = ca.reshape(ca.jtimes(ca.vec(R), q, qd), 3, 3)
        Omega = ca.mtimes(R_dot, R.T)
        omega = ca.vertcat(Omega[2, 1], Omega[0, 2], Omega[1, 0])
        omega_dot = ca.jtimes(omega, q, qd) + ca.jtimes(omega, qd, qdd)
        jp, jd = mech.joint_positioner, mech.joint_direction
        d = ca.vertcat(*[S[p][e] - float(mech.origins[p, e]) for p, e in zip(jp, jd, strict=True)])
        v = ca.vertcat(*[S_rates[p][0][e] for p, e in zip(jp, jd, strict=True)])
        a = ca.vertcat(*[S_rates[p][1][e] for p, e in zip(jp, jd, strict=True)])
        return {
            "R": R,
            "C": C,
            "a_C": a_C,
            "S": S,
            "a_S": [r[1] for r in S_rates],
            "omega": omega,
            "omega_dot": omega_dot,
            "d": d,
            "v": v,
            "a": a,
        }

    # ------------------------------------------------------------------ dynamics

    def _compliance(self, d: ca.SX) -> ca.SX:
        """Compliances of the unknown components from the rod heights (MODEL.md §5).

        The formulas of :meth:`dynamics.mechanism.Rod.compliance`, which cannot take
        symbols (it refuses L_f <= 0 numerically; the strokes keep L_f > 0 here).
        """
        mech = self.mech
        out = []
        for p, e in mech.components:
            pos = mech.positioners[p]
            rod = pos.rod
            j = mech.joint_names.index(pos.joint_name(pos.axes[-1]))
            L_f = rod.free_length + (d[j] - rod.home_height)
            if e == AXIS_INDEX[pos.axes[-1].direction]:
                c = (L_f + rod.guide_span) / (rod.E * rod.A)
            else:
                c = L_f**3 / (rod.cantilever_factor * rod.E * rod.I)
            servo = sum(
                a.servo_compliance for a in pos.axes if a.active and AXIS_INDEX[a.direction] == e
            )
            out.append(c + servo)
        return ca.vertcat(*out)

    def _platform(self, kin: dict[str, Any]) -> dict[str, Any]:
        """G over all 3 n_pos components, the required wrench and the branch loads."""
        mech = self.mech
        plat = mech.platform
        g = ca.DM(mech.gravity_vector)
        R, C, a_C = kin["R"], kin["C"], kin["a_C"]
        omega, omega_dot = kin["omega"], kin["omega_dot"]
        I_b = ca.mtimes([R, ca.DM(plat.inertia), R.T])
        F_ext = ca.DM(mech.external_force)
        M_ext = ca.DM(mech.external_moment)
        P_minus_C = ca.mtimes(R, ca.DM(-plat.com))
        F_req = plat.mass * (a_C - g) - F_ext
        M_req = (
            ca.mtimes(I_b, omega_dot)
            + ca.cross(omega, ca.mtimes(I_b, omega))
            - M_ext
            - ca.cross(P_minus_C, F_ext)
        )
        unit = np.eye(3)
        columns = []
        for S_p in kin["S"]:
            for e in range(3):
                columns.append(ca.vertcat(ca.DM(unit[e]), ca.cross(S_p - C, ca.DM(unit[e]))))
        inertia = BranchInertia.of(mech)
        jp = mech.joint_positioner
        load = [
            ca.DM(inertia.mu[j]) * kin["a_S"][jp[j]] - float(inertia.mass[j]) * g
            for j in range(self.n_joints)
        ]
        G_full = ca.horzcat(*columns)
        return {
            "G_full": G_full,
            "w_full": ca.vertcat(F_req, M_req),
            "load": load,
            "G": G_full[:, self.unknown],
        }

    def _dynamics(self, kin: dict[str, Any], plat: dict[str, Any], f: ca.SX) -> dict[str, Any]:
        mech = self.mech
        npos = len(mech.positioners)
        jd = mech.joint_direction
        G_full, w_full, load = plat["G_full"], plat["w_full"], plat["load"]
        unknown, passive, passive_joints = self.unknown, self.passive, self.passive_joints
        v = kin["v"]

        def joint_forces(p_known: list[ca.SX]) -> list[ca.SX]:
            entries: list[ca.SX] = [ca.SX(0.0)] * (3 * npos)
            for k, c in enumerate(unknown):
                entries[c] = f[k]
            for k, c in enumerate(passive):
                entries[c] = p_known[k]
            return entries

        def friction_of(entries: list[ca.SX]) -> list[ca.SX]:
            out = []
            for j, (p, k) in enumerate(mech.joints):
                axis = mech.positioners[p].axes[k]
                if not self.friction:
                    out.append(ca.SX(0.0))
                    continue
                T = ca.vertcat(*entries[3 * p : 3 * p + 3]) + load[j]
                across = [e for e in range(3) if e != AXIS_INDEX[axis.direction]]
                eps = self.smoothing.force
                if axis.friction.normal is NormalLoad.EUCLIDEAN:
                    N = smooth_norm2(T[across[0]], T[across[1]], eps)
                else:
                    N = smooth_abs(T[across[0]], eps) + smooth_abs(T[across[1]], eps)
                out.append(smooth_friction_force(axis.friction, v[j], N, self.smoothing))
            return out

        p_known = [-load[j][int(jd[j])] for j in passive_joints]
        fr = [ca.SX(0.0)] * self.n_joints
        for _ in range(self.friction_passes if self.friction else 0):
            fr = friction_of(joint_forces(p_known))
            p_known = [-fr[j] - load[j][int(jd[j])] for j in passive_joints]
        entries = joint_forces(p_known)
        fr = friction_of(entries)
        F_all = ca.vertcat(*entries)
        G = plat["G"]
        w = w_full - ca.mtimes(G_full[:, passive], ca.vertcat(*p_known))
        residual = ca.mtimes(G, f) - w
        # f_int = (I − G⁺G) f with G⁺ = Gᵀ (G Gᵀ)⁻¹.
        y = ca.solve(ca.mtimes(G, G.T), ca.mtimes(G, f))
        f_int = f - ca.mtimes(G.T, y)
        drive = ca.vertcat(
            *[
                F_all[3 * int(mech.joint_positioner[j]) + int(jd[j])] + load[j][int(jd[j])] + fr[j]
                for j in np.flatnonzero(mech.active_mask).tolist()
            ]
        )
        return {
            "drive": drive,
            "residual": residual,
            "internal_force_sq": ca.sumsqr(f_int),
            "G": G,
            "w": w,
            "friction": ca.vertcat(*fr),
            "passive": ca.vertcat(*p_known),
        }
