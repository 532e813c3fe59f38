"""The allocation problem every strategy receives, and the result it returns.

At each sample the unknown spherical-joint force components f (shape (m,),
m = 8 for the paper's machine) must satisfy the platform equations G f = w
(MODEL.md §4). The family of solutions has dimension m − 6; a strategy picks
one member. The symbols map to MODEL.md: ``G`` and ``w`` of §4, the
compliances c of §5, ``drive = D f + d0`` of §5 (`qp`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from allocation import kernels
from allocation.platform_matrix import PlatformMatrix

Array = NDArray[np.float64]


class SampleStatus(StrEnum):
    """Outcome at one sample, with readable values (the ``status`` column of ``forces.csv``).

    ``OK``, ``INFEASIBLE`` and ``SOLVER_FAILED`` are an allocation's outcomes;
    ``FRICTION_NOT_CONVERGED`` is the Newton–Euler driver's, for a sample
    whose friction fixed point did not settle
    (``InverseDynamicsResult.friction_status``). ``EXCEEDS_LIMITS`` is the
    limits check's (``studies.limits_check``), not an allocation's: a sample
    allocated ``OK`` whose drives or internal force leave the case's limits.
    It never replaces ``INFEASIBLE`` or ``SOLVER_FAILED``.
    """

    OK = "ok"
    INFEASIBLE = "infeasible"
    SOLVER_FAILED = "solver-failed"
    FRICTION_NOT_CONVERGED = "friction-not-converged"
    EXCEEDS_LIMITS = "exceeds-limits"


def status_array(n: int, fill: SampleStatus = SampleStatus.OK) -> NDArray[np.object_]:
    """An object array of ``n`` :class:`SampleStatus` members, all ``fill``.

    Not ``np.full(n, fill, dtype=object)``: that converts a ``StrEnum`` member
    through a ``<U`` array and stores plain strings. Assign single members
    into the result (``status[mask] = SampleStatus.INFEASIBLE`` keeps them).
    """
    out = np.empty(n, dtype=object)
    out.fill(fill)
    return out


def status_count(status: NDArray[np.object_], value: SampleStatus) -> int:
    """How many entries of the status array ``status`` (shape (n,)) are ``value``.

    By ``list.count``, which tells the members apart by identity before any
    ``==``: about 5 times as fast as ``np.sum(status == value)`` on an object
    array (17 µs against 76 µs at 2001 samples), the same count.
    """
    return int(status.tolist().count(value))


def status_not(status: NDArray[np.object_], value: SampleStatus) -> NDArray[np.bool_]:
    """``status != value`` (shape (n,)), with no element compared where every entry is ``value``.

    The common case of a run where every sample is ``OK``: one
    :func:`status_count` instead of a comparison of every element.
    """
    if status_count(status, value) == status.shape[0]:
        return np.zeros(status.shape, dtype=bool)
    return np.asarray(status != value)


@dataclass(frozen=True)
class AllocationProblem:
    """A batch of allocation problems, one per sample.

    Attributes
    ----------
    matrix : PlatformMatrix
        G in sparse-column form; :attr:`G` is its dense (n, 6, m) array:
        column c is [e; (S_i − C) × e] for component c.
    w : ndarray, shape (n, 6)
        Required wrench less the known (passive, external) parts, N and N·m.
    compliance : ndarray, shape (n, m)
        Rod tip compliance along each unknown component, m/N.
    drive_matrix : ndarray, shape (n_act, m)
        D in drive = D f + d0 (selects each actuator's component).
    drive_offset : ndarray, shape (n, n_act)
        d0: carriage inertia, weight and friction of each actuator, N.
    matrix_full : PlatformMatrix
        G over every component of every joint force (:attr:`G_full`, shape
        (n, 6, 3 n_pos)).
    w_full : ndarray, shape (n, 6)
        Required wrench less the external load only.
    compliance_full : ndarray, shape (n, 3 n_pos)
        Tip compliance along every component, m/N.
    unknown : ndarray of int, shape (m,)
        Positions of the unknown components among the 3 n_pos.
    known_value : ndarray, shape (n, 3 n_pos)
        Values of the components fixed by passive axes (0 elsewhere), N.
    passive : ndarray of int, shape (k,)
        Positions among the 3 n_pos of the components along passive axes.
    component_names : tuple of str
        Names of the unknown components, e.g. ``"F1x"``.
    actuator_names : tuple of str
        Names of the actuators, e.g. ``"1z"``.
    t : ndarray, shape (n,)
        Sample times, s (for messages).
    default_drive_bounds : ndarray, shape (n_act, 2), optional
        The machine's default drive bounds [lower, upper] per actuator, N
        (the Newton–Euler driver fills them from
        :func:`dynamics.limits.default_drive_bounds`, by axis direction). The
        limit-aware strategies use them for the actuators whose bounds the
        options do not give; None: every bound must be given.
    default_internal_force : float, optional
        The machine's default bound on ‖f_int‖₂, N (None: it must be given).
    """

    matrix: PlatformMatrix
    w: Array
    compliance: Array
    drive_matrix: Array
    drive_offset: Array
    matrix_full: PlatformMatrix
    w_full: Array
    compliance_full: Array
    unknown: NDArray[np.intp]
    known_value: Array
    passive: NDArray[np.intp]
    component_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    t: Array
    default_drive_bounds: Array | None = None
    default_internal_force: float | None = None

    @cached_property
    def G(self) -> Array:
        """Dense platform matrix, shape (n, 6, m)."""
        return self.matrix.dense()

    @cached_property
    def G_full(self) -> Array:
        """Dense platform matrix over every component, shape (n, 6, 3 n_pos)."""
        return self.matrix_full.dense()

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.matrix.n

    @property
    def m(self) -> int:
        """Number of unknown components."""
        return self.matrix.m

    def residual(self, f: Array) -> Array:
        """‖G f − w‖₂ per sample, shape (n,); f has shape (n, m).

        Compiled (:func:`allocation.kernels.residual_norm`) unless
        :data:`allocation.kernels.COMPILED` is False; this numpy formula is the reference.
        """
        fT = np.ascontiguousarray(f.T)
        if kernels.compiled(fT.shape[1]):
            return kernels.residual_norm(self.matrix, fT, self.w.T)
        r = self.matrix.matvec_soa(fT) - self.w.T
        return np.asarray(np.sqrt(np.einsum("in,in->n", r, r)))

    def drive(self, f: Array) -> Array:
        """Driving forces D f + d0, shape (n, n_act), N."""
        return np.asarray(f @ self.drive_matrix.T + self.drive_offset)


@dataclass(frozen=True)
class Allocation:
    """What a strategy returns.

    Attributes
    ----------
    f : ndarray, shape (n, m)
        The chosen components, N.
    status : ndarray of SampleStatus, shape (n,)
        Per-sample outcome.
    message : str
        Human-readable note on non-OK samples ('' when all are OK).
    """

    f: Array
    status: NDArray[np.object_]
    message: str = ""

    @classmethod
    def ok(cls, f: Array) -> Allocation:
        """An allocation whose every sample is OK."""
        return cls(f=f, status=status_array(f.shape[0]))
