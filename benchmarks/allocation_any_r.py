"""``qp`` and ``minmax`` per sample at r = 2, 3 and 6, measured in one run.

Run from the repository root, on one core::

    python benchmarks/allocation_any_r.py [--samples 100000]

Machines: ``wang2023`` (r = 2, the planar kernels), ``3ppps`` (r = 3) and
``4ppps`` (r = 6, both one Clarabel SOCP per sample, :mod:`allocation.conic`),
friction forces zero, default limits (MODEL.md §8), each on a short smooth
motion about its home pose sampled ``--samples`` times. Prints seconds,
microseconds per sample and the ratio to r = 2 of the same method.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from allocation import minmax, qp  # noqa: E402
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    args = ap.parse_args()
    print(
        f"{'method':7s} {'machine':9s} {'r':>2s} {'seconds':>9s} {'us/sample':>10s} {'x r=2':>7s}"
    )
    for method in (qp, minmax):
        base = None
        for name, make in MACHINES.items():
            mech = make()
            p = problem(mech, name, args.samples)
            t0 = time.perf_counter()
            out = method.allocate(p, {})
            dt = time.perf_counter() - t0
            per = dt / p.n * 1e6
            base = per if base is None else base
            ok = int(np.sum([str(s) == str(out.status[0]) for s in out.status]))
            name_m = method.__name__.split(".")[-1]
            print(
                f"{name_m:7s} {name:9s} {mech.redundancy:2d} {dt:9.3f} {per:10.2f} "
                f"{per / base:7.1f}   ({ok}/{p.n} samples {out.status[0]})"
            )


if __name__ == "__main__":
    main()
