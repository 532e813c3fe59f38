"""Helpers shared by several test modules (import them; do not copy them)."""

from __future__ import annotations

import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np

from dynamics.limits import Limits
from dynamics.trajectory import Trajectory

# --------------------------------------------------------------------------- planning

#: A bound large enough never to bind, in any unit.
HUGE = 1e6
#: Summary columns that measure time: they differ between any two runs of a study.
TIMING = frozenset({"seconds", "seconds_per_sample"})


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


# --------------------------------------------------------------------------- measured logs
# Synthetic measured logs shared by the verification tests.
#
# The synthetic log is a smooth "model" drive (a few actuators near 1.7 kN
# varying by tens of N at about 1 rad/s, like the paper's motion, plus a light
# 2x drive) sampled for 20 s at 1 kHz, with seeded Gaussian noise of σ = 1 % of
# each actuator's level, the noise of the paper's measured drives.

ACTUATORS = ("1z", "2x", "2z", "3z")
LEVEL = np.array([1700.0, 20.0, 1650.0, 1750.0])
#: Noise of the synthetic log: 1 % of each actuator's level, N.
SIGMA = 0.01 * LEVEL
#: Log spacing (1 kHz) and the model's (the project's default 0.01 s), s.
H_LOG, H_MODEL = 1e-3, 1e-2
#: A lag that is no multiple of the log spacing (137.3 samples), s.
TAU = 0.1373
#: The denoised noise left in the band the default level-6 approximation keeps
#: (below 1/2⁷ of the sampling rate) is σ/√2⁶ = σ/8 for white noise; 0.16 σ
#: leaves room for the thresholds' bias and the edges, and fails if the
#: details are not thresholded (σ/√2 at level 1) or the level is not reached.
DENOISED_RMS_BOUND = 0.16


def truth(t: np.ndarray) -> np.ndarray:
    """The model drives at times t (s), shape (n, 4), N."""
    return np.column_stack(
        [
            1700.0 + 60.0 * np.sin(t),
            20.0 + 8.0 * np.sin(0.5 * t),
            1650.0 + 55.0 * np.sin(t + 0.4),
            1750.0 + 40.0 * np.sin(t) + 10.0 * np.sin(3.0 * t),
        ]
    )


def log_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 20001)


def model_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 2001)


def noisy(t: np.ndarray, seed: int = 0, lag: float = 0.0) -> np.ndarray:
    """The log: truth delayed by ``lag`` (log(t) = model(t - lag)) plus noise."""
    rng = np.random.default_rng(seed)
    return truth(t - lag) + rng.normal(size=(t.size, len(ACTUATORS))) * SIGMA


def rms(error: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(error**2, axis=0))


def write_log(path: Path, t: np.ndarray, drive: np.ndarray, names: list[str]) -> Path:
    """A CSV with a comment, a blank line and an ignored column, like a logger's."""
    lines = ["# drive log, 1 kHz", "", ",".join([" T ", "note", *names])]
    lines += [
        ",".join([repr(float(ti)), "x", *(repr(float(v)) for v in row)])
        for ti, row in zip(t, drive, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def small_log(path: Path, rows: list[str], header: str = "t,1z,2x") -> Path:
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def good_rows(n: int = 10) -> list[str]:
    return [f"{0.1 * i!r},{1700.0 + i},{5.0 + i}" for i in range(n)]


# --------------------------------------------------------------------------- layouts

#: The paper's geometry for 4ppps: O_t at the home pose, z = 1.240 m.
PAPER_HOME = (-4.410 / 2, 2.050 / 2, 1.240, 0.0, 0.0, 0.0)
#: Amplitudes of the motion per coordinate: m for x, y, z and rad for the angles.
AMPLITUDE = {"x": 0.02, "y": 0.02, "z": 0.03, "alpha": 0.01, "beta": 0.01, "gamma": 0.01}


def motion(mech, home, t, seed=0):
    """Two sines with random phases about ``home`` in each of ``mech``'s coordinates."""
    names = mech.coordinates.names
    full = ("x", "y", "z", "alpha", "beta", "gamma")
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.3, 1.0, size=(len(names), 2))
    w = rng.uniform(0.5, 2.0, size=(len(names), 2))
    ph = rng.uniform(0.0, 2 * np.pi, size=(len(names), 2))
    arg = w[None] * t[:, None, None] + ph[None]
    a = amp * np.array([AMPLITUDE[n] for n in names])[:, None]
    q = np.array([home[full.index(n)] for n in names]) + np.sum(a * np.sin(arg), axis=2)
    qd = np.sum(a * w * np.cos(arg), axis=2)
    qdd = -np.sum(a * w * w * np.sin(arg), axis=2)
    return Trajectory.from_arrays(t, q, qd, qdd, coordinates=mech.coordinates)
