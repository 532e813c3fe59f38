"""QP layout: per-sample solves with warm start against one sparse block QP; polygon timings.

Run from the repository root, on one core::

    OMP_NUM_THREADS=1 python -m benchmarks.qp_layout            # 2001, 20001 and 1e5 samples
    OMP_NUM_THREADS=1 python -m benchmarks.qp_layout --quick    # 2001 samples only

Two cases on the paper's motion (MODEL.md §7), friction forces zero:

- ``paper``: the preset with the default bounds (MODEL.md §6) — no bound is
  active, so every QP returns f_ref (dc);
- ``tight``: rod 3 with half its section and 2z, 4z ≤ 1900 N (studies/examples/
  tight.toml) — dc's internal force (about 574 N) exceeds 500 N everywhere and
  the drive bounds bite, so the disc (cutting planes) and drive bounds are active.

Per-sample qp on 1e5 samples is not run (minutes); its rate is taken from the
20001-sample run.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from allocation import minmax, polygon, qp  # noqa: E402
from allocation.problem import AllocationProblem  # noqa: E402
from dynamics.mechanism import Mechanism  # noqa: E402
from dynamics.newton_euler import _Model  # noqa: E402
from dynamics.presets import wang2023  # noqa: E402
from dynamics.trajectory import paper_trajectory  # noqa: E402

DEFAULT_BLOCK = qp.BLOCK_SAMPLES
TIGHT = {"drive_bounds": {"2z": [-4000.0, 1900.0], "4z": [-4000.0, 1900.0]}}


def soft_rod3(mech: Mechanism) -> Mechanism:
    pos = list(mech.positioners)
    pos[2] = replace(pos[2], rod=replace(pos[2].rod, A=5.5e-3 / 2))
    return replace(mech, positioners=tuple(pos))


def problem(mech: Mechanism, n: int) -> AllocationProblem:
    traj = paper_trajectory(20.0 / (n - 1))
    return _Model(mech, traj).problem(np.zeros((traj.n, len(mech.joints))), traj.t)


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2001 samples only")
    args = ap.parse_args()
    sizes = [2001] if args.quick else [2001, 20001]
    cases = {"paper": (wang2023(), {}), "tight": (soft_rod3(wang2023()), TIGHT)}
    rates: dict[str, float] = {}
    blocks = (50, 200, 1000, 0)  # samples per block QP; 0: one block over all samples
    print("qp (OSQP) seconds: per sample with warm start | block QPs of B samples (B=all: one)")
    head = ["case", "samples", "sample"] + [f"B={b or 'all'}" for b in blocks] + ["max|df| N"]
    print(("{:6s} {:>8s}" + " {:>9s}" * (len(head) - 2)).format(*head))
    for name, (mech, opts) in cases.items():
        for n in sizes:
            p = problem(mech, n)
            ts, a_s = timed(qp.allocate, p, {**opts, "layout": "sample"})
            row, diff = [ts], 0.0
            for b in blocks:
                qp.BLOCK_SAMPLES = b or p.n
                tb, a_b = timed(qp.allocate, p, {**opts, "layout": "block"})
                row.append(tb)
                diff = max(diff, float(np.max(np.abs(a_s.f - a_b.f))))
            qp.BLOCK_SAMPLES = DEFAULT_BLOCK
            fmt = "{:6s} {:8d}" + " {:9.3f}" * len(row) + " {:9.2e}"
            print(fmt.format(name, p.n, *row, diff))
            rates[name] = p.n / ts
    n_big = 2001 if args.quick else 100_000
    print(f"\npolygon and block qp on {n_big} samples, seconds (samples/s)")
    for name, (mech, opts) in cases.items():
        p = problem(mech, n_big)
        row = [name]
        for rule in ("nearest", "center", "minmax"):
            t, _ = timed(polygon.allocate, p, {**opts, "rule": rule})
            row.append(f"{rule} {t:.3f} ({p.n / t:.3g})")
        t, _ = timed(qp.allocate, p, opts)
        row.append(f"qp-block {t:.3f} ({p.n / t:.3g})")
        t_near, _ = timed(polygon.allocate, p, opts)
        speedup = (p.n / t_near) / rates[name]
        row.append(f"nearest vs per-sample qp: {speedup:.0f}x")
        print("  ".join(row))
    p = problem(cases["tight"][0], 2001)
    t, _ = timed(minmax.allocate, p, TIGHT)
    print(f"\nminmax (clarabel, block) tight on {p.n} samples: {t:.3f} s")


if __name__ == "__main__":
    main()
