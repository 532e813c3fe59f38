"""TOPPRA's ``free`` allocation at r = 2, 3 and 6 against kinematic-only TOPPRA, one run.

Run:  python benchmarks/plan_free_any_r.py [--grid 500] [--repeat 3] [--stride 8] [--block 32]
      [--cpu]

Machines (friction off): ``wang2023`` (r = 2, the exact Fourier–Motzkin
projection) on the paper's path, ``3ppps`` (r = 3) and ``4ppps`` (r = 6, the
certified inner polygon, :func:`planner.free.inner_hull`) on a short move
about the home pose. Three sets of limits: the defaults; ``tight`` — every z
drive bounded just above its largest static load on the path, so the drive
rows bind at every grid point and every point needs its polygon; ``all`` —
every drive bounded ±(its largest static load + 20 N), many live rows whose
λ-part has full rank (curved boundaries). Each figure is the best of
``--repeat`` (the two alternating, so that both see the same load): path
coefficients + rows + one toppra pass, against the joint velocity and
acceleration rows + toppra on the same grid. Prints the times,
their ratio (goal at r = 6: at most 5 ×), the durations, the largest
certified hull gap and the number of support programmes (Clarabel SOCPs)
solved. ``--stride`` sets :data:`planner.free_any.ANCHOR_STRIDE` (1: every
grid point solves its own programmes) and ``--block`` the programmes per
block-diagonal Clarabel call, to compare the choices in one run; ``--cpu``
times the process's CPU time instead of the wall clock (steadier on a shared
machine).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

import planner.free_any as free_any  # noqa: E402
import planner.support as support  # noqa: E402
from dynamics.limits import Limits  # noqa: E402
from dynamics.mechanism import without_friction  # noqa: E402
from dynamics.presets import ppps3, ppps4, wang2023  # noqa: E402
from planner.coefficients import path_coefficients  # noqa: E402
from planner.constraints import GridLimits, acceleration_rows, velocity_bound  # noqa: E402
from planner.free import acceleration_box, inner_hull  # noqa: E402
from planner.path import path_from_expressions  # noqa: E402
from planner.stage import Stage, build_rows  # noqa: E402
from planner.toppra_ import solve  # noqa: E402

MOVES = {
    "wang2023": {"z": "1.240 + 0.060*sin(20*s)", "alpha": "20*s/300", "beta": "20*s/600"},
    "3ppps": {
        "x": "0.02*s", "y": "-0.01*s", "z": "1.2 + 0.03*s",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.02*s",
    },
    "4ppps": {
        "x": "-2.205 + 0.02*s", "y": "1.025 - 0.01*s", "z": "1.24 + 0.03*s",
        "alpha": "0.01*s", "beta": "-0.01*s", "gamma": "0.005*s",
    },
}  # fmt: skip
MACHINES = {"wang2023": wang2023, "3ppps": ppps3, "4ppps": ppps4}
#: Newtons above the largest static load of each z drive in the tight case.
TIGHT_MARGIN = {"wang2023": 60.0, "3ppps": 30.0, "4ppps": 15.0}


def all_drives(mech, lim, path, margin=20.0):
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 30)), "dc")
    top = np.abs(coef.drive_c).max(axis=0) + margin
    drive = lim.drive.copy()
    drive[:, 0], drive[:, 1] = -top, top
    return replace(lim, drive=drive)


CLOCK = time.perf_counter


def best_of(repeat, fns, *args):
    """The best time and the result of each function, alternating them so both see one load."""
    times, out = [[] for _ in fns], [None] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t0 = CLOCK()
            out[k] = fn(*args)
            times[k].append(CLOCK() - t0)
    return [min(t) for t in times], out


def tight(mech, lim, path, margin):
    coef = path_coefficients(mech, path.evaluate(np.linspace(0, 1, 30)), "dc")
    drive = lim.drive.copy()
    for k, name in enumerate(mech.actuator_names):
        if name.endswith("z"):
            drive[k, 1] = float(np.abs(coef.drive_c[:, k]).max()) + margin
    return replace(lim, drive=drive)


def kinematic(mech, lim, path, s):
    coef = path_coefficients(mech, path.evaluate(s), "mp")
    glim = GridLimits.of(lim, s.size)
    xmax, vjoint = velocity_bound(coef, glim)
    return solve(Stage(acceleration_rows(coef, glim), xmax, vjoint), path, s, 0.0, 0.0)


def free(mech, lim, path, s):
    coef = path_coefficients(mech, path.evaluate(s), "mp")
    stage = build_rows(coef, GridLimits.of(lim, s.size), True, 16)
    return solve(stage, path, s, 0.0, 0.0)


def duration(stage, s) -> float:
    sd = np.sqrt(stage.x)
    return float(np.sum(2 * np.diff(s) / (sd[:-1] + sd[1:])))


def largest_gap(mech, lim, path, s) -> tuple[float, int]:
    """The largest certified gap, and how many support programmes the polygons took."""
    if mech.redundancy == 2:
        return 0.0, 0  # exact projection
    coef = path_coefficients(mech, path.evaluate(s), "mp")
    glim = GridLimits.of(lim, s.size)
    xmax, _ = velocity_bound(coef, glim)
    count = [0]
    solve_support = free_any.solve_support

    def counted(rows, theta, block=support.BLOCK, tol=None):
        count[0] += theta.shape[0]
        return solve_support(rows, theta, block, tol)

    free_any.solve_support = counted
    try:
        hull = inner_hull(coef, glim, xmax, acceleration_box(coef, glim, xmax))
    finally:
        free_any.solve_support = solve_support
    return float(hull.gap.max(initial=0.0)), count[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--stride", type=int, default=free_any.ANCHOR_STRIDE)
    ap.add_argument("--block", type=int, default=support.BLOCK)
    ap.add_argument("--cpu", action="store_true", help="process CPU time, not wall-clock")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter
    free_any.ANCHOR_STRIDE = args.stride
    support.BLOCK = args.block
    solve_support = support.solve_support

    def blocked(rows, theta, block=args.block, tol=None):
        return solve_support(rows, theta, block, tol)

    free_any.solve_support = blocked
    s = np.linspace(0.0, 1.0, args.grid)
    print(
        f"grid {args.grid}, one BLAS thread, best of {args.repeat}, anchor stride "
        f"{args.stride}, {args.block} programmes per Clarabel call; "
        f"{'CPU' if args.cpu else 'wall-clock'} times in ms"
    )
    head = f"{'machine':9s} {'r':>2s} {'limits':8s} {'kin.':>9s} {'free':>9s} {'x kin.':>7s}"
    print(head + f" {'T kin. s':>9s} {'T free s':>9s} {'gap':>8s} {'SOCPs':>6s}")
    for name, make in MACHINES.items():
        mech = without_friction(make())
        move = MOVES[name]
        path = path_from_expressions(
            *[move[c] for c in mech.coordinates.names], coordinates=mech.coordinates
        )
        defaults = Limits.defaults(mech)
        for label, lim in (
            ("default", defaults),
            ("tight", tight(mech, defaults, path, TIGHT_MARGIN[name])),
            ("all", all_drives(mech, defaults, path)),
        ):
            (t_kin, t_free), (kin, fr) = best_of(
                args.repeat, (kinematic, free), mech, lim, path, s
            )
            gap, socps = largest_gap(mech, lim, path, s)
            print(
                f"{name:9s} {mech.redundancy:2d} {label:8s} {1e3 * t_kin:9.1f} "
                f"{1e3 * t_free:9.1f} {t_free / t_kin:7.2f} {duration(kin, s):9.4f} "
                f"{duration(fr, s):9.4f} {gap:8.1e} {socps:6d}"
            )


if __name__ == "__main__":
    main()
