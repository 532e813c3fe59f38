"""IPOPT solve time and iterations of the optimal-control planner, cold and warm-started.

Run:  python benchmarks/ocp.py [--nodes 100] [--repeat 3] [--allocation free] [--jit]

The problem: rest-to-rest minimum time between two poses of the paper's
workspace, (1.24, 0, 0) → (1.30, 0.03, 0.02) (z m, α β rad; inside every
stroke), the paper's machine with its friction, the default limits.

BLAS/OpenMP are pinned to one thread before numpy and CasADi load, so the
figures are one core. For each start — cold (the quintic polynomial guess) and
warm (TOPPRA's time-optimal motion on the straight path) — the best of
``--repeat`` solves on one built problem is reported, with CasADi's time in
the function and derivative evaluations and the rest (IPOPT itself: the
factorisations and solves of its KKT systems, the line search).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

from dynamics.limits import Limits  # noqa: E402
from dynamics.presets import wang2023  # noqa: E402
from planner.ocp import (  # noqa: E402
    OcpOptions,
    OcpProblem,
    OcpSolver,
    evaluate_plan,
    toppra_guess,
)

START, GOAL = (1.24, 0.0, 0.0), (1.30, 0.03, 0.02)


def report(label, results) -> None:
    best = min(results, key=lambda r: r.solve_time)
    t = best.timing
    functions = best.function_time
    print(
        f"{label:<22}{best.iterations:>6}{best.solve_time:>9.3f}{functions:>9.3f}"
        f"{best.solve_time - functions:>9.3f}{t.get('nlp_hess_l', 0):>9.3f}"
        f"{t.get('nlp_jac_g', 0):>9.3f}{1e3 * best.solve_time / best.iterations:>9.1f}"
        f"   T = {best.T:.6f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--allocation", default="free", choices=("free", "dc", "mp"))
    parser.add_argument("--jit", action="store_true", help="compile the derivatives (gcc)")
    args = parser.parse_args()
    mech = wang2023()
    lim = Limits.defaults(mech)
    problem = OcpProblem(start=START, goal=GOAL, allocation=args.allocation)
    options = OcpOptions(nodes=args.nodes, jit=args.jit, warm_start="polynomial")
    start = time.perf_counter()
    solver = OcpSolver(mech, lim, problem, options)
    setup = time.perf_counter() - start
    start = time.perf_counter()
    guess = toppra_guess(mech, lim, problem, args.nodes)
    t_toppra = time.perf_counter() - start
    cold = [solver.solve() for _ in range(args.repeat)]
    warm = [solver.solve(guess) for _ in range(args.repeat)]
    check = evaluate_plan(mech, lim, warm[-1], 10).recheck
    assert check is not None
    print(
        f"rest-to-rest minimum time {START} -> {GOAL}, {args.nodes} nodes, allocation "
        f"{args.allocation}, friction on, one thread, best of {args.repeat}"
        + (", jit" if args.jit else "")
    )
    print(f"build (NLP, derivatives{', compile' if args.jit else ''}): {setup:.3f} s")
    print(f"TOPPRA guess on the straight path: {t_toppra:.3f} s, T = {guess.t[-1]:.6f} s")
    print(
        f"{'start':<22}{'iter':>6}{'solve s':>9}{'funcs s':>9}{'ipopt s':>9}{'hess s':>9}"
        f"{'jac s':>9}{'ms/iter':>9}"
    )
    report("cold (polynomial)", cold)
    report("warm (TOPPRA)", warm)
    worst = check.worst
    print(
        f"dense re-check ({check.samples} samples, {check.allocation}): worst {worst.kind} "
        f"{worst.name} {100 * worst.excess:+.3f} % of its limit"
    )


if __name__ == "__main__":
    main()
