"""Samples per second of the rigid inverse dynamics (friction off) on the paper case.

Run:  python benchmarks/inverse_dynamics.py [--samples 100000] [--repeat 5]

BLAS is pinned to one thread before numpy loads, so the figures are one core.
Every allocation runs with its default limits (MODEL.md §6), which the paper
case meets: qp, minmax and polygon then do their bound checks but rarely move.
Each method is timed end to end (kinematics, Newton–Euler, allocation,
internal force) and for the allocation step alone; the best of ``--repeat``
runs is reported, and ratios are taken within this one run. Beside them, as a
yardstick measured in the same run (and so under the same load): one batched
``numpy.linalg.solve`` of as many 6 × 6 systems as there are samples. Goal
(``dc`` end to end): at least 10⁶ samples/s at 10⁵ samples.

The kinematics, the Newton–Euler set-up and the linear allocations run
compiled kernels (numba, :mod:`dynamics.kernels`, :mod:`allocation.kernels`);
``dc`` end to end is also timed on the numpy reference path
(``allocation.kernels.COMPILED = False``, as ``POSTURE_ALIGN_NUMPY=1``), and
the first call of the process (numba's import and the kernels loaded from
their on-disk cache, or compiled if it is cold) is reported beside. Below
``allocation.kernels.MIN_SAMPLES`` samples the numpy path runs.

The allocator: this process fixes glibc's allocator thresholds first, as
the ``posture-align`` command does (:func:`studies.malloc_tuning.tune`,
trim 1 GiB); a script gets them from ``posture_align.tune_allocator()``.
With ``dc`` among the methods, ``dc`` end to end is then also timed in
fresh processes, ``--allocator-rounds`` pairs of them taken in turns: one
with glibc's default thresholds (``POSTURE_ALIGN_MALLOC=keep``, what a
script gets without the call) and one fixing them at its start, each with
its minor page faults per call; the medians are printed.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from allocation import get_allocator, kernels  # noqa: E402
from dynamics.mechanism import without_friction  # noqa: E402
from dynamics.newton_euler import _Model, inverse_dynamics  # noqa: E402
from dynamics.presets import wang2023  # noqa: E402
from dynamics.trajectory import paper_trajectory  # noqa: E402
from studies.malloc_tuning import tune  # noqa: E402

METHODS = (
    "dc",
    "dc-full",
    "mp",
    "wpinv",
    "polygon",
    "polygon:center",
    "polygon:minmax",
    "qp",
    "minmax",
)


#: Goal of ``dc`` end to end, samples per second on one core (issue 17).
GOAL = 1e6


def best_of(repeat: int, fn) -> float:
    """Best wall time of ``repeat`` runs (one run when it takes over 2 s)."""
    return best_wall_and_cpu(repeat, fn)[0]


def faults_per_call(fn: Callable[[], object], calls: int = 5) -> float:
    """Minor page faults of this process per call of ``fn`` (mean of ``calls``)."""
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(calls):
        fn()
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start) / calls


def best_wall_and_cpu(repeat: int, fn) -> tuple[float, float]:
    """Best wall time and best process CPU time of ``repeat`` runs, s.

    The CPU time is this process's (user and system, page faults included):
    on a shared machine it is less sensitive to the other processes than the
    wall time, though not to their use of the caches and memory bus.
    """
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start)
        if wall[-1] > 2.0:
            break
    return min(wall), min(cpu)


def dc_probe(samples: int, repeat: int) -> dict[str, float | bool]:
    """``dc`` end to end in this (fresh) process: best wall s, faults per call, tuned or not."""
    tuned = tune()  # at the start, as the command; a no-op with POSTURE_ALIGN_MALLOC=keep
    mech = without_friction(wang2023())
    traj = paper_trajectory(step=20.0 / (samples - 1))

    def dc() -> None:
        inverse_dynamics(mech, traj, "dc")

    dc()  # numba and the kernels load
    wall = best_of(repeat, dc)
    return {"wall": wall, "faults": faults_per_call(dc), "tuned": tuned}


def allocator_rounds(samples: int, repeat: int, rounds: int) -> dict[str, list[dict]]:
    """:func:`dc_probe` in fresh processes, default and tuned thresholds in turns."""
    found: dict[str, list[dict]] = {"default": [], "tuned": []}
    for k in range(rounds):
        order = ("default", "tuned") if k % 2 == 0 else ("tuned", "default")
        for which in order:
            env = {**os.environ, "POSTURE_ALIGN_MALLOC": "keep" if which == "default" else ""}
            out = subprocess.run(
                [sys.executable, __file__, "--samples", str(samples), "--repeat", str(repeat)]
                + ["--dc-probe"],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            found[which].append(json.loads(out.stdout.splitlines()[-1]))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument(
        "--allocator-rounds",
        type=int,
        default=2,
        help="pairs of fresh processes timing dc with glibc's default and fixed thresholds",
    )
    parser.add_argument("--dc-probe", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.dc_probe:
        print(json.dumps(dc_probe(args.samples, args.repeat)))
        return
    tuned = tune()  # as the posture-align command, before anything is computed
    mech = without_friction(wang2023())
    traj = paper_trajectory(step=20.0 / (args.samples - 1))
    n = traj.n
    start = time.perf_counter()
    inverse_dynamics(mech, traj, "dc")  # the first call: numba and the kernels load
    t_first = time.perf_counter() - start
    model = _Model(mech, traj)
    problem = model.problem(np.zeros((n, len(mech.joints))), traj.t)
    t_model = best_of(args.repeat, lambda: _Model(mech, traj))
    rng = np.random.default_rng(0)
    M = rng.normal(size=(n, 6, 6))
    A = M @ np.swapaxes(M, 1, 2) + 6.0 * np.eye(6)
    b = rng.normal(size=(n, 6, 1))
    t_solve, cpu_solve = best_wall_and_cpu(args.repeat, lambda: np.linalg.solve(A, b))
    print(f"paper case, {n} samples, friction off, one BLAS thread, best of {args.repeat}")
    path = "compiled" if kernels.compiled(n) else f"numpy: below {kernels.MIN_SAMPLES} samples"
    print(f"first call of the process ({path}; numba's import and cache load): {t_first:.3f} s")
    print(f"yardstick: numpy.linalg.solve of {n} 6×6 systems: {t_solve:.4f} s")
    print(f"kinematics + Newton–Euler set-up: {t_model:.4f} s ({n / t_model:,.0f} samples/s)")
    print(
        f"{'method':<16}{'end to end s':>14}{'samples/s':>14}{'allocation s':>14}{'samples/s':>14}"
    )
    alloc_time = {}
    for label in args.methods.split(","):
        method, _, rule = label.partition(":")
        options = {"rule": rule} if rule else {}
        allocator = get_allocator(method)
        t_all = best_of(
            args.repeat, lambda m=method, o=options: inverse_dynamics(mech, traj, m, o)
        )
        t_alloc = best_of(args.repeat, lambda a=allocator, o=options: a(problem, o))
        method = label
        alloc_time[method] = t_alloc
        print(
            f"{method:<16}{t_all:>14.4f}{n / t_all:>14,.0f}{t_alloc:>14.4f}{n / t_alloc:>14,.0f}"
        )
        if method == "dc":
            verdict = "met" if n / t_all >= GOAL else f"missed by {GOAL * t_all / n:.2f} ×"
            print(
                f"  dc end to end = {t_all / t_solve:.2f} × the 6×6 solve; goal "
                f"{GOAL:,.0f} samples/s: {verdict}"
            )
            _, cpu_all = best_wall_and_cpu(args.repeat, lambda: inverse_dynamics(mech, traj, "dc"))
            print(
                f"  dc end to end, process CPU time: {cpu_all:.4f} s ({n / cpu_all:,.0f} "
                f"samples/s) = {cpu_all / cpu_solve:.2f} × the solve's ({cpu_solve:.4f} s)"
            )
            if not tuned:
                print("  (allocator thresholds not set: not glibc, or POSTURE_ALIGN_MALLOC)")
            if kernels.compiled(n):
                kernels.COMPILED = False
                t_ref = best_of(args.repeat, lambda: inverse_dynamics(mech, traj, "dc"))
                kernels.COMPILED = True
                print(
                    f"  dc end to end, numpy reference path: {t_ref:.4f} s "
                    f"({n / t_ref:,.0f} samples/s, {t_ref / t_solve:.2f} × the solve; "
                    f"compiled {t_ref / t_all:.2f} × faster)"
                )
            else:
                print(f"  (the numpy path ran: below {kernels.MIN_SAMPLES} samples a call)")
    if "dc" in alloc_time and args.allocator_rounds > 0:
        found = allocator_rounds(args.samples, args.repeat, args.allocator_rounds)
        if all(r["tuned"] for r in found["tuned"]):
            wall = {k: statistics.median(r["wall"] for r in v) for k, v in found.items()}
            faults = {k: statistics.median(r["faults"] for r in v) for k, v in found.items()}
            print(
                f"dc end to end in fresh processes, {args.allocator_rounds} of each in turns "
                f"(medians of their best of {args.repeat}): glibc's default thresholds "
                f"{wall['default']:.4f} s ({n / wall['default']:,.0f} samples/s, "
                f"{faults['default']:,.0f} page faults a call); fixed at the start as the "
                f"command fixes them {wall['tuned']:.4f} s ({n / wall['tuned']:,.0f} samples/s, "
                f"{faults['tuned']:,.0f} a call): {wall['default'] / wall['tuned']:.2f} × faster"
            )
            for k, v in found.items():
                print(f"  {k}: " + ", ".join(f"{r['wall']:.4f} s/{r['faults']:,.0f}" for r in v))
    if "dc" in alloc_time and "mp" in alloc_time:
        print(
            f"dc/mp allocation time ratio: {alloc_time['dc'] / alloc_time['mp']:.3f} "
            "(paper: 13.85 / 31.68 = 0.437)"
        )


if __name__ == "__main__":
    main()
