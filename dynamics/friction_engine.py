"""The friction of a motion's joints, and which integrator runs the stateful friction.

:func:`joint_friction` gives every joint's friction as a function of the normal
loads, for the friction fixed point of the inverse dynamics. The stateful
(elastoplastic) axes run on the Python reference or on the compiled kernel.

The two give the same values (the kernel repeats the reference's operations
in its order, on its sub-step grid: :mod:`dynamics.friction_kernel`; the
tests compare them to 1e-12 and they agree bit for bit here), so the choice
is one of cost only. The kernel is about 15 times faster per step (its numpy
sub-step grid included; ``benchmarks/plan_toppra.py``), but its first use in
a process costs about 0.6 s on an idle core (numba's import, then its set-up
and the load of the on-disk cache): more than a short command spends
integrating in Python (the paper's ``inverse-dynamics`` case, 2001 samples,
some 50k steps in all, well under 0.1 s). So a process integrates in Python
until the steps it has integrated there would have cost about as much as
that first use (:data:`PYTHON_STEP_BUDGET`), and with the kernel from then
on, or at once when the kernel is already loaded. That is the ski-rental
rule: a process never spends more than about twice the cheaper of the two
choices, whatever it goes on to compute.

A process-wide count is kept without a lock: two threads may both integrate
in Python near the switch, which changes the cost a little, never a value
(beyond round-off).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import kernels as allocation_kernels
from dynamics.friction import (
    FrictionModel,
    FrictionParams,
    coulomb_force,
    elastoplastic_force,
    is_stateful,
)
from dynamics.mechanism import Mechanism

__all__ = [
    "PYTHON_STEP_BUDGET",
    "StatefulFriction",
    "joint_friction",
    "stateful_friction_forces",
]

Array = NDArray[np.float64]

#: Backward-Euler steps (sub-steps × axes) a process integrates in Python before
#: it switches to the compiled kernel: about 0.6 s of numba's first use over
#: about 1.2 µs per Python step.
PYTHON_STEP_BUDGET = 500_000
_KERNEL = "dynamics.friction_kernel"
_python_steps = 0


class StatefulFriction:
    """Elastoplastic friction of several axes along one motion, as a function of the normal loads.

    Each call chooses the integrator as :func:`stateful_friction_forces` does
    (the module docstring); the compiled one keeps what the motion alone gives
    (:class:`dynamics.friction_kernel.ElastoplasticMotion`) across the calls,
    as the friction fixed point makes one per iteration on the same motion.

    Parameters
    ----------
    params : sequence of FrictionParams
        Friction parameters of each axis, length c.
    t : ndarray, shape (n,)
        Sample times, s, strictly increasing.
    v : ndarray, shape (n, c)
        Axis velocities at the samples, m/s.
    substeps : int, optional
        Backward-Euler sub-steps per sample interval, >= 1.
    """

    def __init__(
        self, params: Sequence[FrictionParams], t: Array, v: Array, substeps: int = 1
    ) -> None:
        self.params, self.t, self.v, self.substeps = list(params), t, v, substeps
        self._motion: Any = None

    def __call__(self, N: Array) -> Array:
        """Friction forces (n, c), N, at the normal loads ``N`` (n, c), N, >= 0.

        Column j is :func:`dynamics.friction.elastoplastic_force` of
        ``params[j]``; raises ``ConfigError`` as it does.
        """
        global _python_steps
        params, t, v, substeps = self.params, self.t, self.v, self.substeps
        steps = max(np.shape(t)[0] - 1, 0) * substeps * len(params)
        python = not allocation_kernels.COMPILED or (
            _KERNEL not in sys.modules and _python_steps + steps <= PYTHON_STEP_BUDGET
        )
        if python:
            _python_steps += steps
            out = np.zeros(np.shape(v))
            for j, p in enumerate(params):
                out[:, j] = elastoplastic_force(p, t, v[:, j], N[:, j], substeps)[0]
            return out
        if self._motion is None:
            from dynamics.friction_kernel import ElastoplasticMotion

            self._motion = ElastoplasticMotion(params, t, v, substeps)
        return np.asarray(self._motion.forces(N)[0])


def stateful_friction_forces(
    params: Sequence[FrictionParams], t: Array, v: Array, N: Array, substeps: int = 1
) -> Array:
    """Elastoplastic friction of several axes along a sampled motion.

    Parameters
    ----------
    params : sequence of FrictionParams
        Friction parameters of each axis, length c.
    t : ndarray, shape (n,)
        Sample times, s, strictly increasing.
    v : ndarray, shape (n, c)
        Axis velocities at the samples, m/s.
    N : ndarray, shape (n, c)
        Normal loads at the samples, N, >= 0.
    substeps : int, optional
        Backward-Euler sub-steps per sample interval, >= 1.

    Returns
    -------
    ndarray, shape (n, c)
        Friction forces, N: column j is
        :func:`dynamics.friction.elastoplastic_force` of ``params[j]``, by the
        reference or by :func:`dynamics.friction_kernel.elastoplastic_forces`
        (see the module docstring for which).

    Raises
    ------
    ConfigError
        As :func:`dynamics.friction.elastoplastic_force`.
    """
    return StatefulFriction(params, t, v, substeps)(N)


def joint_friction(mech: Mechanism, t: Array, v: Array) -> Callable[[Array], Array]:
    """Friction of every joint along one motion, as a function of the normal loads.

    Parameters
    ----------
    mech : Mechanism
        The machine (each axis's friction).
    t : ndarray, shape (n,)
        Sample times, s.
    v : ndarray, shape (n, n_joints)
        Joint velocities, m/s.

    Returns
    -------
    callable
        ``N`` (n, n_joints), N -> friction forces (n, n_joints), N: the same
        values as :func:`dynamics.friction.friction_force` axis by axis. What does not change
        between the fixed point's iterations (the grouping of the axes, their
        velocity columns, the stateful axes' sub-step velocities) is set up
        once here. Coulomb axes that share their parameters are evaluated
        together; the stateful (elastoplastic) ones by
        :class:`StatefulFriction`, in one compiled
        call once the process has integrated enough of them to pay for numba.
    """
    params = [mech.positioners[p].axes[k].friction for p, k in mech.joints]
    coulomb: dict[tuple[float, ...], list[int]] = {}
    for j, fp in enumerate(params):
        if fp.model is FrictionModel.COULOMB:
            coulomb.setdefault((fp.F_c0, fp.mu_c, fp.sigma2), []).append(j)
    groups = [(params[cols[0]], cols, v[:, cols]) for cols in coulomb.values()]
    stateful = [j for j, fp in enumerate(params) if is_stateful(fp)]
    stateful_friction = StatefulFriction([params[j] for j in stateful], t, v[:, stateful])

    def friction_of(N: Array) -> Array:
        """Friction forces (n, n_joints), N, at normal loads ``N`` (n, n_joints), N."""
        out = np.zeros(v.shape[::-1])  # samples last, returned as its (n, n_joints) view
        for fp, cols, v_cols in groups:
            out[cols] = coulomb_force(fp, v_cols, N[:, cols]).T
        if stateful:
            out[stateful] = stateful_friction(N[:, stateful]).T
        return out.T

    return friction_of
