"""``qp`` and ``minmax`` per sample at r = 2, 3 and 6, measured in one run.

Run from the repository root, on one core::

    python benchmarks/allocation_any_r.py [--samples 100000] [--repeat 1] [--methods qp minmax]

``--repeat k`` times each case k times and keeps the fastest (on a shared
machine the load changes within a run; the minimum is the least disturbed).

Machines: ``wang2023`` (r = 2, the planar kernels), ``3ppps`` (r = 3) and
``4ppps`` (r = 6, both :mod:`allocation.conic`), friction forces zero, each
on a short smooth motion about its home pose sampled ``--samples`` times,
with four sets of limits:

- ``default`` (MODEL.md §8): no bound binds, so ``qp`` answers every sample
  by its unconstrained minimiser, without a solver, at every r (at r ≠ 2
  without a null-space basis: :func:`allocation.conic.free_answer`);
- ``tight``: the upper bound of the drive λ moves most at dc's smallest drive
  on the motion less 5 % of its reach r ‖A_k‖: ``qp`` moves every sample; at
  r ≠ 2 the one-row shortcut of :func:`allocation.conic.shortcut` answers
  them, at r = 2 OSQP does;
- ``two-rows``: the same for the two drives λ moves most: two rows bind; at
  r ≠ 2 the two-row shortcut answers them, at r = 2 OSQP does;
- ``three-rows``: the same for three drives. At r ≠ 2 no shortcut applies and
  Clarabel solves every sample; at r = 2 (two dimensions) no point keeps the
  three bounds, so every sample is infeasible there and the ratio to r = 2 is
  not like for like (the row is there to time the cone solver at r = 3, 6).

Prints seconds, microseconds per sample, the ratio to r = 2 of the same
method and limits, and how many samples are ``ok``.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from allocation import dc, minmax, qp  # noqa: E402
from allocation.bounds import bounds_from_options  # noqa: E402
from allocation.nullspace import family  # noqa: E402
from allocation.problem import AllocationProblem  # noqa: E402
from dynamics.mechanism import Mechanism  # noqa: E402
from dynamics.newton_euler import _Model  # noqa: E402
from dynamics.presets import ppps3, ppps4, wang2023  # noqa: E402
from dynamics.trajectory import Trajectory  # noqa: E402
from planner.path import path_from_expressions  # noqa: E402

#: A short motion per machine in its independent coordinates, t = 20 s · s.
MOVES = {
    "wang2023": {"z": "1.240 + 0.060*sin(20*s)", "alpha": "20*s/300", "beta": "20*s/600"},
    "3ppps": {
        "x": "0.02*sin(6*s)", "y": "-0.01*s", "z": "1.2 + 0.03*sin(10*s)",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.02*s",
    },
    "4ppps": {
        "x": "-2.205 + 0.02*sin(6*s)", "y": "1.025 - 0.01*s", "z": "1.24 + 0.03*sin(10*s)",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.005*s",
    },
}  # fmt: skip
MACHINES = {"wang2023": wang2023, "3ppps": ppps3, "4ppps": ppps4}


def problem(mech: Mechanism, name: str, n: int) -> AllocationProblem:
    move = MOVES[name]
    path = path_from_expressions(
        *[move[c] for c in mech.coordinates.names], coordinates=mech.coordinates
    )
    s = np.linspace(0.0, 1.0, n)
    p = path.evaluate(s)
    T = 20.0
    traj = Trajectory.from_arrays(T * s, p.q, p.dq / T, p.ddq / T**2, coordinates=mech.coordinates)
    return _Model(mech, traj).problem(np.zeros((n, len(mech.joints))), traj.t)


def tight_options(p: AllocationProblem, rows: int) -> dict[str, object]:
    """Upper bounds on the ``rows`` drives that move most with λ, just below dc's drive.

    Each at dc's smallest drive on the motion less 5 % of the drive's reach
    r ‖A_k‖ (the most λ can move it), so qp must move every sample.
    """
    fam = family(p, bounds_from_options(p, {}))
    drive = fam.drive(fam.coordinates(dc.allocate(p).f))
    reach = fam.radius[:, None] * np.linalg.norm(fam.A, axis=2)
    picks = np.argsort(-reach.min(axis=0))[:rows]
    bounds = {
        p.actuator_names[k]: [
            float(fam.lower[0, k]),
            float(drive[:, k].min() - 0.05 * reach[:, k].min()),
        ]
        for k in picks
    }
    return {"drive_bounds": bounds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=1, help="time each case k times, keep the best")
    ap.add_argument("--methods", nargs="+", default=["qp", "minmax"], choices=["qp", "minmax"])
    args = ap.parse_args()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(
        f"{'method':7s} {'limits':10s} {'machine':9s} {'r':>2s} {'seconds':>9s} "
        f"{'us/sample':>10s} {'x r=2':>7s}"
    )
    problems = {}
    for name, make in MACHINES.items():
        mech = make()
        p = problem(mech, name, args.samples)
        rows = {"tight": 1, "two-rows": 2, "three-rows": 3}
        problems[name] = (mech, p, {label: tight_options(p, k) for label, k in rows.items()})
    for method in [{"qp": qp, "minmax": minmax}[m] for m in args.methods]:
        for label in ("default", "tight", "two-rows", "three-rows"):
            base = None
            for name, (mech, p, tight) in problems.items():
                opts = tight.get(label, {})
                dt = float("inf")
                for _ in range(max(args.repeat, 1)):
                    t0 = time.perf_counter()
                    out = method.allocate(p, opts)
                    dt = min(dt, time.perf_counter() - t0)
                per = dt / p.n * 1e6
                base = per if base is None else base
                ok = int(np.sum([str(s) == "ok" for s in out.status]))
                name_m = method.__name__.split(".")[-1]
                print(
                    f"{name_m:7s} {label:10s} {name:9s} {mech.redundancy:2d} {dt:9.3f} "
                    f"{per:10.2f} {per / base:7.1f}   ({ok}/{p.n} samples ok)"
                )
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
