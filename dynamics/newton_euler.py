"""Newton–Euler inverse dynamics with friction coupling (MODEL.md §4).

For each sample: the platform's required wrench, the spherical-joint force
components fixed by the passive axes, the allocation of the rest by a chosen
strategy, then transmitted forces, normal loads, friction and driving forces.
Friction depends on the normal loads, which depend on the allocated forces:
the loop runs to a fixed point and reports the samples that do not converge.
"""

from __future__ import annotations

import logging
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import AllocationProblem, MethodOptions, SampleStatus, get_allocator, options_for
from allocation.linear import internal_force_norm
from allocation.platform_matrix import PlatformMatrix
from allocation.problem import status_array
from dynamics.fixed_point import relaxed
from dynamics.force_kernels import guide_loads, known_wrench_offset, wrench_levers_loads
from dynamics.friction import FrictionModel, NormalLoad, is_stateful
from dynamics.friction_engine import joint_friction
from dynamics.kinematics import JointState, PlatformState, joint_state, platform_state
from dynamics.limits import INTERNAL_FORCE, default_drive_bounds
from dynamics.mechanism import AXIS_INDEX, Mechanism
from dynamics.trajectory import Trajectory
from posture_align.errors import ConfigError

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: Fixed-point tolerance on the friction forces, N (MODEL.md §4).
FRICTION_TOL = 1e-9


@dataclass(frozen=True)
class BranchInertia:
    """Carriage inertia of every joint's branch, as diagonal mass matrices.

    The transmitted force of joint j is T_j = F_i + mu_j ⊙ a_Si − m_j g: every
    part the joint moves (its carriage and everything above it) accelerates
    with S_i projected on the axes at or below it (MODEL.md §1, §4, §8): for
    any stack, carriage k moves with the sum of the axis motions at or below
    it, so it contributes its mass along exactly those directions.

    Attributes
    ----------
    mu : ndarray, shape (n_joints, 3)
        Effective mass of the moved parts along x, y, z, kg.
    mass : ndarray, shape (n_joints,)
        Total mass of the moved parts, kg.
    """

    mu: Array
    mass: Array

    @classmethod
    def of(cls, mech: Mechanism) -> BranchInertia:
        """Compute the branch inertia of every joint of ``mech``."""
        mu = np.zeros((len(mech.joints), 3))
        mass = np.zeros(len(mech.joints))
        for j, (p, k) in enumerate(mech.joints):
            axes = mech.positioners[p].axes
            for m in range(k, len(axes)):
                dirs = [AXIS_INDEX[a.direction] for a in axes[: m + 1]]
                mu[j, dirs] += axes[m].mass
                mass[j] += axes[m].mass
        return cls(mu=mu, mass=mass)


@dataclass(frozen=True)
class InverseDynamicsResult:
    """Everything the inverse dynamics computes, with the sample axis first.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time, s.
    traj : Trajectory
        The input trajectory.
    platform : PlatformState
        Platform kinematics.
    joints : JointState
        Joint displacement, velocity, acceleration, shape (n, n_joints).
    joint_force : ndarray, shape (n, n_pos, 3)
        F_i, force of spherical joint i on the platform, global frame, N.
    transmitted_force : ndarray, shape (n, n_joints, 3)
        T_j, N.
    normal_load : ndarray, shape (n, n_joints)
        N_j on each guide, N.
    friction : ndarray, shape (n, n_joints)
        F_fr,j, N.
    drive : ndarray, shape (n, n_act)
        Driving forces of the actuators, N.
    internal_force : ndarray, shape (n,)
        ‖f_int‖₂, N.
    residual : ndarray, shape (n,)
        ‖G f − w‖₂, N (mixed N and N·m rows).
    friction_status : ndarray of SampleStatus, shape (n,)
        The friction fixed point's outcome per sample: ``OK``, or
        ``FRICTION_NOT_CONVERGED`` (see :attr:`converged`).
    iterations : int
        Fixed-point iterations used.
    status : ndarray of SampleStatus, shape (n,)
        The allocation's per-sample outcome.
    problem : AllocationProblem
        The last allocation problem solved.
    f : ndarray, shape (n, m)
        The allocated unknown components, N.
    method : str
        Allocation method name.
    joint_names : tuple of str
        Joint names, in the order of the joint axes of the arrays.
    message : str
        The allocation's note on non-OK samples.
    rod_axis : ndarray of int, shape (n_pos,)
        Global axis (0, 1, 2) of each positioner's rod: its top axis's direction.
    """

    t: Array
    traj: Trajectory
    platform: PlatformState
    joints: JointState
    joint_force: Array
    transmitted_force: Array
    normal_load: Array
    friction: Array
    drive: Array
    internal_force: Array
    residual: Array
    friction_status: NDArray[np.object_]
    iterations: int
    status: NDArray[np.object_]
    problem: AllocationProblem
    f: Array
    method: str
    joint_names: tuple[str, ...]
    message: str
    rod_axis: NDArray[np.intp]

    @cached_property
    def lateral_force(self) -> Array:
        """‖F_i,⊥‖, the force across each rod (bending load), shape (n, n_pos), N.

        Across the rod's own axis (:attr:`rod_axis`, the top axis's direction),
        not necessarily across z: the Euclidean norm of the two other components.
        """
        pos = np.arange(self.joint_force.shape[1])
        first, second = (self.rod_axis + 1) % 3, (self.rod_axis + 2) % 3
        lo, hi = np.minimum(first, second), np.maximum(first, second)
        return np.asarray(np.hypot(self.joint_force[:, pos, lo], self.joint_force[:, pos, hi]))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def actuators(self) -> tuple[str, ...]:
        """Names of the actuators, in the column order of :attr:`drive`."""
        return self.problem.actuator_names

    @property
    def converged(self) -> NDArray[np.bool_]:
        """Whether the friction fixed point converged at each sample, shape (n,)."""
        return np.asarray(self.friction_status == SampleStatus.OK)


class _Model:
    """The friction-independent parts of the inverse dynamics on one trajectory."""

    def __init__(
        self,
        mech: Mechanism,
        traj: Trajectory,
        kinematics: tuple[PlatformState, JointState] | None = None,
    ) -> None:
        mech.check_held()  # a machine built in Python too: never an allocation of a free platform
        self.mech = mech
        if kinematics is None:
            ps = platform_state(mech, traj)
            js = joint_state(mech, ps)
        else:
            ps, js = kinematics
            if ps.P.shape[0] != traj.n or js.d.shape != (traj.n, len(mech.joints)):
                raise ValueError(
                    f"kinematics of {ps.P.shape[0]} samples and {js.d.shape[1]} joints given "
                    f"for a trajectory of {traj.n} samples and {len(mech.joints)} joints"
                )
        self.ps, self.js = ps, js
        self.t = traj.t
        npos = len(mech.positioners)
        plat, inertia, jp = mech.platform, BranchInertia.of(mech), mech.joint_positioner
        g = mech.gravity_vector
        # the required wrench (F; M), the lever arms r_i = S_i − C and the branch
        # loads mu ⊙ a_S − m g, all with the samples last (rows contiguous): one pass
        w_rows, lever_rows, load = wrench_levers_loads(
            ps.R,
            ps.P,
            ps.a_P,
            ps.omega,
            ps.omega_dot,
            ps.S,
            ps.a_S,
            (plat.mass, plat.com, plat.inertia, g, mech.external_force, mech.external_moment),
            (jp, inertia.mu, inertia.mass[:, None] * g),
        )
        self.w_rows = w_rows
        self.w_full = w_rows.T
        # the three PlatformMatrix share the lever rows (an (n, n_pos, 3) view)
        lever = lever_rows.transpose(2, 0, 1)
        every = np.arange(3 * npos)
        self.matrix_full = PlatformMatrix(lever, every // 3, every % 3)
        # (n_joints, 3, n) is the largest array here; self.load is its (n, n_joints, 3) view
        self.load_soa = load
        self.load = load.transpose(2, 0, 1)
        comp = np.array([3 * p + e for p, e in mech.components])
        self.unknown = comp
        self.matrix = PlatformMatrix(lever, comp // 3, comp % 3)
        self.passive_joints = np.flatnonzero(~mech.active_mask)
        self.passive = 3 * jp[self.passive_joints] + mech.joint_direction[self.passive_joints]
        self.active_joints = np.flatnonzero(mech.active_mask)
        self.compliance_full = self._compliance()
        # the unknowns' compliances, friction-independent: gathered once, (n, m) view
        self.compliance = self.compliance_full.T[comp].T
        D = np.zeros((self.active_joints.size, comp.size))
        for a, j in enumerate(self.active_joints):
            D[a, list(comp).index(3 * jp[j] + mech.joint_direction[j])] = 1.0
        self.drive_matrix = D
        self.default_drive_bounds = default_drive_bounds(mech)

    def _compliance(self) -> Array:
        """The compliance of every component for `dc`, shape (n, 3 n_pos), m/N (MODEL.md §5, §8).

        c_A along the rod's axis (the top axis's direction, not necessarily z),
        c_L across it, both from the rod's own joint displacement; an active
        axis's servo compliance adds along that axis.
        """
        mech = self.mech
        n = self.js.d.shape[0]
        c = np.empty((3 * len(mech.positioners), n))  # samples last: rows contiguous
        for p, pos in enumerate(mech.positioners):
            rod_axis = AXIS_INDEX[pos.axes[-1].direction]
            j = mech.joint_names.index(pos.joint_name(pos.axes[-1]))
            try:
                c_lat, c_ax = pos.rod.compliance(self.js.d[:, j])
            except ConfigError as exc:  # which rod, and when
                L_f = pos.rod.free_length + (self.js.d[:, j] - pos.rod.home_height)
                k = int(np.argmax(L_f <= 0.0))
                raise ConfigError(
                    f"mechanism.positioners.{pos.name}.rod: {exc} (joint "
                    f"{mech.joint_names[j]} at d = {self.js.d[k, j]:.6g} m, t = "
                    f"{self.t[k]:.6g} s)"
                ) from None
            for e in range(3):
                c[3 * p + e] = c_ax if e == rod_axis else c_lat
            for axis in pos.axes:
                if axis.active and axis.servo_compliance:
                    c[3 * p + AXIS_INDEX[axis.direction]] += axis.servo_compliance
        return c.T

    def problem(self, friction: Array, t: Array) -> AllocationProblem:
        """The allocation problem with the given friction forces, shape (n, n_joints)."""
        mech = self.mech
        # rows with the samples last (contiguous): whole columns of (n, k) arrays
        # are far slower to gather; the arrays handed on are (n, k) views of them
        load = self.load_soa.reshape(-1, self.load_soa.shape[2])  # row 3 j + e
        pj, aj = self.passive_joints, self.active_joints
        jd = mech.joint_direction
        known, w, offset = known_wrench_offset(
            load,
            friction.T,
            self.w_rows,
            self.matrix.lever_soa,
            (pj, 3 * pj + jd[pj], self.passive),
            (aj, 3 * aj + jd[aj]),
            self.compliance_full.shape[1],
        )
        return AllocationProblem(
            matrix=self.matrix,
            w=w.T,
            compliance=self.compliance,
            drive_matrix=self.drive_matrix,
            drive_offset=offset.T,
            matrix_full=self.matrix_full,
            w_full=self.w_full,
            compliance_full=self.compliance_full,
            unknown=self.unknown,
            known_value=known.T,
            passive=self.passive,
            component_names=mech.component_names,
            actuator_names=mech.actuator_names,
            t=t,
            default_drive_bounds=self.default_drive_bounds,
            default_internal_force=INTERNAL_FORCE,
        )


class MotionDynamics:
    """The method- and friction-independent part of the inverse dynamics of one motion.

    The platform and joint states, the required wrench, the lever arms, the
    branch loads and the compliances of one machine on one trajectory: what
    every allocation method computes first. Handed to :func:`inverse_dynamics`
    as ``motion``, it is computed once for several methods on the same motion
    (a study's case, the ``compare`` command); the methods only read it.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    traj : Trajectory
        The motion.
    kinematics : (PlatformState, JointState), optional
        ``platform_state(mech, traj)`` and ``joint_state`` of it, when the
        caller has them; default computed here.
    read_only : bool, optional
        Make every array of the set-up (those given in ``kinematics`` too)
        read-only, so that no holder of a result that shares them can change
        another's (default False).

    Raises
    ------
    ValueError
        If ``kinematics`` does not have the trajectory's samples and the
        machine's joints.
    """

    def __init__(
        self,
        mech: Mechanism,
        traj: Trajectory,
        kinematics: tuple[PlatformState, JointState] | None = None,
        *,
        read_only: bool = False,
    ) -> None:
        self.mechanism = mech
        # by a weak reference: a cache of this object does not keep the motion alive
        self._trajectory = weakref.ref(traj)
        self._model = _Model(mech, traj, kinematics)
        if read_only:
            _read_only(self._model, set())

    def of(self, mech: Mechanism, traj: Trajectory) -> bool:
        """Whether this is the set-up of this very machine and trajectory (the same objects)."""
        return self.mechanism is mech and self._trajectory() is traj

    @property
    def platform(self) -> PlatformState:
        """The platform's kinematics along the motion."""
        return self._model.ps

    @property
    def joints(self) -> JointState:
        """The joints' displacements and rates along the motion."""
        return self._model.js


def _read_only(obj: object, seen: set[int]) -> None:
    """Make every array reachable from ``obj`` (attributes, fields, sequences) read-only."""
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        obj.flags.writeable = False
        return
    if isinstance(obj, list | tuple):
        children = list(obj)
    elif isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, _Model | PlatformState | JointState | PlatformMatrix):
        children = list(vars(obj).values())
    else:
        return
    for child in children:
        _read_only(child, seen)


def normal_loads(mech: Mechanism, transmitted: Array) -> Array:
    """Normal load on every guide from the transmitted forces (MODEL.md §3, §8).

    For any stack: T_j is the force that the guide and the motor of axis j
    together apply to everything j moves (its carriage and the axes above
    it: their inertia, weight and friction, and F_i), so the guide reacts
    T_j's two components across n_j, j's own direction (the part along n_j
    is the drive or, on a passive axis, the friction). Which norm of them
    is the axis's setting (:class:`dynamics.friction.NormalLoad`).

    Parameters
    ----------
    mech : Mechanism
        The machine (each axis's friction says which norm to use).
    transmitted : ndarray, shape (n, n_joints, 3)
        T_j, N.

    Returns
    -------
    ndarray, shape (n, n_joints)
        N_j, N: the Euclidean norm (``euclidean``) or the sum of absolute values
        (``sum_abs``) of T_j across the axis.
    """
    axes = [mech.positioners[p].axes[k] for p, k in mech.joints]
    across = np.array([[e for e in range(3) if e != AXIS_INDEX[a.direction]] for a in axes])
    euclidean = np.array([a.friction.normal is NormalLoad.EUCLIDEAN for a in axes], dtype=bool)
    compiled = guide_loads(transmitted, across.reshape(-1, 2), euclidean)
    if compiled is not None:  # the same, bit for bit
        return compiled
    out = np.empty(transmitted.shape[1::-1])  # samples last, returned as its (n, n_joints) view
    for j, (p, k) in enumerate(mech.joints):
        axis = mech.positioners[p].axes[k]
        a, b = (e for e in range(3) if e != AXIS_INDEX[axis.direction])
        Ta, Tb = transmitted[:, j, a], transmitted[:, j, b]
        if axis.friction.normal is NormalLoad.EUCLIDEAN:
            np.hypot(Ta, Tb, out=out[j])
        else:
            np.add(np.abs(Ta), np.abs(Tb), out=out[j])
    return out.T


def inverse_dynamics(
    mech: Mechanism,
    traj: Trajectory,
    method: str = "dc",
    options: MethodOptions | Mapping[str, Any] | None = None,
    *,
    tol: float = FRICTION_TOL,
    max_iter: int = 50,
    motion: MotionDynamics | None = None,
) -> InverseDynamicsResult:
    """Driving forces, joint forces and friction along a trajectory.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    traj : Trajectory
        Samples of the machine's independent coordinates
        (:attr:`Mechanism.coordinates`, e.g. z, α, β for the paper's machine,
        all six for ``3ppps``) with derivatives, shape (n, dimension).
    method : str
        Allocation strategy name (see :data:`allocation.ALLOCATORS`).
    options : MethodOptions or mapping, optional
        Options of the strategy: its typed options object
        (:mod:`allocation.options`) or a mapping of them. Drive and
        internal-force bounds the options do not give default to the
        machine's (:func:`dynamics.limits.default_drive_bounds`, by axis).
    tol : float
        Fixed-point tolerance on the friction forces, N.
    max_iter : int
        Largest number of fixed-point iterations.
    motion : MotionDynamics, optional
        The motion's method-independent part, when the caller runs several
        methods on it: of this very ``mech`` and ``traj`` (the same objects);
        read, never written, and shared by the result (its platform and joint
        states). Default: computed here.

    Returns
    -------
    InverseDynamicsResult
        With ``converged`` False at samples whose friction did not settle.
    """
    allocator = get_allocator(method)
    typed = options_for(method, options)
    if motion is None:
        model, shared = _Model(mech, traj), False
    elif motion.of(mech, traj):
        model, shared = motion._model, True
    else:
        raise ValueError("motion: the MotionDynamics of another machine or trajectory")
    t = traj.t
    jp, jd = mech.joint_positioner, mech.joint_direction
    friction = np.zeros((len(mech.joints), traj.n)).T  # samples last, as friction_of returns
    friction_of = joint_friction(mech, t, model.js.v)
    frictionless = all(
        mech.positioners[p].axes[k].friction.model is FrictionModel.NONE for p, k in mech.joints
    )
    # the components G f does not solve for, and each joint's positioner
    known = np.setdiff1d(np.arange(3 * len(mech.positioners)), model.unknown)
    iteration = 0
    last_step: Array | None = None
    with model.matrix.keeping_factor():  # the iterations share G K Gᵀ's factor
        while iteration < max_iter:
            iteration += 1
            problem = model.problem(friction, t)
            alloc = allocator(problem, typed)
            # F_i and T_j with the samples last (rows contiguous), as (n, ...) views;
            # each row written once: the known and the solved components, then
            # T_j = F_p(j) + the branch load in one pass per joint
            F_flat = np.empty((3 * len(mech.positioners), traj.n))
            F_flat[known] = problem.known_value.T[known]
            F_flat[problem.unknown] = alloc.f.T
            F_rows = F_flat.reshape(len(mech.positioners), 3, traj.n)
            # frictionless, this is the only iteration and the branch loads of a
            # model of this call's own are not needed again: T is summed into them
            # in place (no fresh 3 n_joints n array)
            in_place = frictionless and not shared
            T_rows = model.load_soa if in_place else np.empty_like(model.load_soa)
            for j, p in enumerate(jp):
                np.add(F_rows[p], model.load_soa[j], out=T_rows[j])
            F, T = F_rows.transpose(2, 0, 1), T_rows.transpose(2, 0, 1)
            N = normal_loads(mech, T)
            if frictionless:  # every axis's friction is 0 whatever the loads: no fixed point
                delta = np.zeros(traj.n)
                break
            new = friction_of(N)
            step = new.T - friction.T  # (n_joints, n): the samples last
            delta = np.max(np.abs(step), axis=0)
            if np.all(delta <= tol):
                friction = new
                break
            friction, last_step = relaxed(friction, new, step, last_step, delta > tol)
    converged = delta <= tol
    if not np.all(converged):
        log.warning(
            "friction did not converge at %d of %d samples after %d iteration%s",
            int(np.sum(~converged)),
            traj.n,
            iteration,
            "" if iteration == 1 else "s",
        )
    aj = model.active_joints
    drive = (T_rows[aj, jd[aj]] + friction.T[aj]).T
    f_int = internal_force_norm(problem.matrix, alloc.f)
    status, message = alloc.status, alloc.message
    broken = ~np.all(np.isfinite(alloc.f), axis=1)
    if np.any(broken):  # a singular pose (G loses rank): never a silent NaN
        status = status.copy()
        status[broken] = SampleStatus.SOLVER_FAILED
        k = int(np.flatnonzero(broken)[0])
        message = (
            f"{int(broken.sum())} samples have no finite joint forces (the platform matrix "
            f"G is singular there: a pose where the components no longer hold the platform; "
            f"first at t = {t[k]:.6g} s)" + (f"; {message}" if message else "")
        )
    return InverseDynamicsResult(
        t=t,
        traj=traj,
        platform=model.ps,
        joints=model.js,
        joint_force=F,
        transmitted_force=T,
        normal_load=N,
        friction=friction,
        drive=drive,
        internal_force=f_int,
        residual=problem.residual(alloc.f),
        friction_status=friction_status(converged),
        iterations=iteration,
        status=status,
        problem=problem,
        f=alloc.f,
        method=method,
        joint_names=mech.joint_names,
        message=message,
        rod_axis=np.array([AXIS_INDEX[pos.axes[-1].direction] for pos in mech.positioners]),
    )


def friction_status(converged: NDArray[np.bool_]) -> NDArray[np.object_]:
    """``SampleStatus`` per sample from the fixed point's convergence, shape (n,), objects.

    Built with :func:`allocation.problem.status_array`: ``np.where`` or
    ``np.full`` on members would store their text as plain strings instead.
    """
    out = status_array(converged.shape[0])
    out[~converged] = SampleStatus.FRICTION_NOT_CONVERGED
    return out


def stateful_friction(mech: Mechanism) -> bool:
    """Whether any axis carries friction with a state (integrated along the trajectory)."""
    return any(is_stateful(a.friction) for pos in mech.positioners for a in pos.axes)


__all__ = [
    "FRICTION_TOL",
    "BranchInertia",
    "InverseDynamicsResult",
    "MotionDynamics",
    "SampleStatus",
    "inverse_dynamics",
    "normal_loads",
    "stateful_friction",
]
