"""Time of the MuJoCo verification run on the paper case (Eq. 69, 20 s at 0.01 s).

Run:  python benchmarks/verify_sim.py [--seconds 20] [--halve]

For each mode (the paper's: 2x and 4z force-controlled; and all five
position-controlled) it prints the integration step the simulator chose, the
number of steps, the wall time of the simulation alone (the model's inverse
dynamics excluded), microseconds per step, and the largest difference of the
simulated drives from the model (`dc`, frictionless) and, with every axis in
position control, from `dc` with the servo compliance in series. With
``--halve`` it also runs at half the step and prints the largest drive change.
One thread; MuJoCo runs single-threaded anyway.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from dynamics.presets import wang2023  # noqa: E402
from dynamics.trajectory import paper_trajectory  # noqa: E402
from verification.options import SimulationOptions  # noqa: E402
from verification.verify import verify_by_simulation  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--halve", action="store_true")
    args = parser.parse_args()
    full = paper_trajectory(0.01)
    k = int(np.searchsorted(full.t, args.seconds + 1e-9))
    from dynamics.trajectory import Trajectory

    traj = Trajectory.from_arrays(full.t[:k], full.q[:k], full.qd[:k], full.qdd[:k])
    print(f"paper case, {traj.t[-1]:.3g} s simulated, {traj.n} samples")
    print(
        f"{'mode':<10}{'step s':>10}{'steps':>10}{'wall s':>9}{'µs/step':>9}"
        f"{'vs dc N':>10}{'vs dc+servo N':>15}{'halving N':>11}"
    )
    for mode, forced in (("paper", ("2x", "4z")), ("position", ())):
        opt = SimulationOptions(force_controlled=forced)
        v = verify_by_simulation(wang2023(), traj, "dc", {}, opt, check_step=args.halve)
        sim = v.sim
        vs_dc = max(d.max_abs for d in v.comparison.deviations)
        vs_servo = (
            "–"
            if v.compliant_comparison is None
            else f"{max(d.max_abs for d in v.compliant_comparison.deviations):.3g}"
        )
        halving = "–" if v.step_change is None else f"{v.step_change:.2g}"
        print(
            f"{mode:<10}{sim.timestep:>10.3g}{sim.steps:>10}{sim.wall_time:>9.2f}"
            f"{1e6 * sim.wall_time / sim.steps:>9.2f}{vs_dc:>10.3g}{vs_servo:>15}{halving:>11}"
        )


if __name__ == "__main__":
    main()
