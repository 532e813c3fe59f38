"""Helpers shared by several test modules (import them; do not copy them)."""

from __future__ import annotations

import textwrap
from dataclasses import replace

import numpy as np

from dynamics.limits import Limits

# --------------------------------------------------------------------------- planning

#: A bound large enough never to bind, in any unit.
HUGE = 1e6


def z_only_limits(mech, vmax=0.1, amax=0.5):
    """Only the rods' speed and acceleration bind; every other limit is huge."""
    z = np.array([name.endswith("z") for name in mech.joint_names])
    lim = Limits.defaults(mech)
    return replace(
        lim,
        velocity=np.where(z, vmax, HUGE),
        acceleration=np.where(z, amax, HUGE),
        drive=np.array([[-HUGE, HUGE]] * len(mech.actuator_names)),
        internal_force=HUGE,
    )


# --------------------------------------------------------------------------- allocation

# The tight case of studies/examples/tight.toml.
TIGHT = {"drive_bounds": {"2z": [-4000.0, 1900.0], "4z": [-4000.0, 1900.0]}}
# A case that is infeasible at part of the motion: a 3 N internal-force bound
# with 1z held below its rigid-case load.
CLASH = {"internal_force": 3.0, "drive_bounds": {"1z": [-4000.0, 1715.0]}}
# Equilibrium: f = f_mp + N λ holds G f = w to rounding (forces of O(2e3) N).
TOL_RESIDUAL = 1e-8
# Bounds: the solvers' tolerance (1e-9 of the scaled variables) and the disc's
# cutting-plane stop (1e-9 of r) keep every bound to well within 1e-6 N.
TOL_BOUND = 1e-6
# Two backends (OSQP, Clarabel), each at ~1e-9 of the scaled variables: agree
# to 1e-6 of the force scale (about 2e3 N).
RTOL_BACKENDS = 1e-6
FORCE_SCALE = 2e3


def soft_rod3(mech):
    """Rod 3 with half its section (MODEL.md §7): dc then has ‖f_int‖ ≈ 574 N."""
    pos = list(mech.positioners)
    pos[2] = replace(pos[2], rod=replace(pos[2].rod, A=5.5e-3 / 2))
    return replace(mech, positioners=tuple(pos))


def make_problem(mech, step=0.1):
    """The allocation problem of the paper's motion with zero friction forces."""
    from dynamics.newton_euler import _Model
    from dynamics.trajectory import paper_trajectory

    traj = paper_trajectory(step)
    return _Model(mech, traj).problem(np.zeros((traj.n, len(mech.joints))), traj.t)


def check_bounds(problem, alloc, options):
    """Every OK sample holds the platform and keeps every bound."""
    from allocation import SampleStatus
    from allocation.bounds import bounds_from_options
    from allocation.linear import internal_force_norm

    b = bounds_from_options(problem, options)
    ok = alloc.status == SampleStatus.OK
    drive = problem.drive(alloc.f)[ok]
    assert np.all(problem.residual(alloc.f) < TOL_RESIDUAL)
    assert np.all(drive <= b.upper + TOL_BOUND) and np.all(drive >= b.lower - TOL_BOUND)
    f_int = internal_force_norm(problem.matrix, alloc.f)[ok]
    assert np.all(f_int <= b.internal_force + TOL_BOUND)


# --------------------------------------------------------------------------- command line


def write(tmp_path, text, name="case.toml"):
    """Write a (dedented) case file into ``tmp_path`` and return its path."""
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def run(capsys, *args):
    """Run the CLI in-process: exit code, stdout, stderr."""
    from studies.cli import main

    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


# --------------------------------------------------------------------------- CasADi model

#: Agreement of the CasADi model with the numpy model (both exact to rounding).
CASADI_RTOL = 1e-9


def random_states(n, seed=0):
    """n random platform states (q, q', q'') inside the paper machine's strokes."""
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [rng.uniform(1.0, 1.4, n), rng.uniform(-0.05, 0.05, n), rng.uniform(-0.05, 0.05, n)]
    )
    qd = rng.uniform(-0.1, 0.1, (n, 3)) * [1.0, 0.3, 0.3]
    qdd = rng.uniform(-0.5, 0.5, (n, 3)) * [1.0, 0.3, 0.3]
    return q, qd, qdd


def mapped(fn, n, *args):
    """Evaluate a CasADi function on n samples (sample axis first in and out)."""
    import casadi as ca

    out = fn.map(n)(*[np.asarray(a).T for a in args])
    if isinstance(out, ca.DM):
        out = (out,)
    return [np.array(o).T for o in out]
