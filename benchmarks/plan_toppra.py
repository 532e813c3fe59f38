"""Plan time of TOPPRA on the paper's path geometry, against kinematic-only TOPPRA.

Run:  python benchmarks/plan_toppra.py [--grid 500] [--repeat 5] [--clock wall|cpu]

The path is the paper's Eq. 69 traced over t ∈ [0, 20] as a geometric path,
z = 1.240 + 0.060 sin(20 s), α = 20 s / 300, β = 20 s / 600, s ∈ [0, 1], on a
grid of ``--grid`` points. BLAS is pinned to one thread before numpy loads;
each figure is the best of ``--repeat`` runs, all measured in this one run, the
fast ones in turns (one run of each, ``--repeat`` rounds) so that the load of a
shared machine weighs on them alike:

- kinematic only, this planner: the joint velocity and acceleration limits of
  all 9 joints (J and h from the project's kinematics) and toppra;
- kinematic only, stock toppra: ``JointVelocityConstraint`` and
  ``JointAccelerationConstraint`` on a cubic spline through the 9 joint
  displacements at the grid points;
- with dynamics (friction off, one toppra pass), for ``dc`` and ``free``: the
  Newton–Euler path coefficients, the velocity, acceleration, drive and
  internal-force rows, and toppra — the figure compared with the goal of at
  most 3 × the kinematic-only time;
- the same rows from toppra's ``SecondOrderConstraint`` with a per-point
  inverse-dynamics callback (the alternative to the batched custom constraint);
- the whole ``plan()`` with the preset's friction: friction iteration, dense
  re-check on the full model at 10 × the grid;
- the whole ``plan`` as the command runs it (goal: at most 3 × the kinematic-only
  time): that ``plan()``, then its outputs evaluated — the trajectory.csv and
  forces.csv samples (:func:`studies.output.trajectory_values`,
  :func:`studies.output.forces_columns`) and the limit marks — and, apart,
  writing the two CSV files, and the phase plane (toppra's feasible and
  controllable sets, which only ``phase.png`` reads and which are computed
  when first read). Its parts are printed from the planner's own
  timings, so the figure says where the time goes;
- inside its evaluation, on the plan's own samples: one inverse dynamics with
  the preset's friction (the fixed point to 1e-9 N; the plan runs one per
  friction plan), and one integration of the elastoplastic friction of the
  passive axes at the evaluated normal loads, by the pure-Python reference
  (:func:`dynamics.friction.elastoplastic_force`, axis by axis) and by the
  compiled kernel (:func:`dynamics.friction_kernel.elastoplastic_forces`, all
  axes in one call);
- the floor of the command as built: its every part as measured but the
  evaluation, and of the evaluation only the compiled friction integrations
  its fixed point runs (one per iteration) — what the command would take if
  everything else in the evaluation cost nothing;
- once, before anything else: the first compiled friction integration in the
  process, numba's import and the load of its on-disk cache (what a process
  pays once when it switches from the Python reference to the kernel,
  :mod:`dynamics.friction_engine`; a single ``plan`` of this size stays in
  Python and never pays it). Loading the kernel first makes every figure
  below use it. Not in the best-of figures.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path as FilePath  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402
import toppra  # noqa: E402
import toppra.algorithm  # noqa: E402
import toppra.constraint  # noqa: E402

from dynamics.friction import elastoplastic_force, is_stateful  # noqa: E402
from dynamics.kinematics import joint_state, platform_state  # noqa: E402
from dynamics.limits import Limits  # noqa: E402
from dynamics.mechanism import without_friction  # noqa: E402
from dynamics.newton_euler import inverse_dynamics  # noqa: E402
from dynamics.presets import wang2023  # noqa: E402
from dynamics.trajectory import Trajectory  # noqa: E402
from planner import PlanProblem, get_planner  # noqa: E402
from planner.coefficients import path_coefficients  # noqa: E402
from planner.constraints import GridLimits, acceleration_rows, velocity_bound  # noqa: E402
from planner.path import path_from_expressions  # noqa: E402
from planner.stage import Stage, build_rows  # noqa: E402
from planner.toppra_ import _UnitPath, solve  # noqa: E402
from studies.limits_check import limits_summary, mark_limits, plan_tolerance  # noqa: E402
from studies.output import (  # noqa: E402
    forces_columns,
    trajectory_values,
    write_forces_csv,
    write_trajectory_csv,
)

PAPER_PATH = ("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")
#: The clock of the figures (``--clock``): wall time, or this process's CPU time.
CLOCK = time.perf_counter


def best_of(repeat: int, fn):
    """The shortest of ``repeat`` runs of ``fn`` and that run's result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        start = CLOCK()
        value = fn()
        took = CLOCK() - start
        if took < best:
            best, out = took, value
    return best, out


def interleaved(repeat: int, fns: dict):
    """``best_of`` for each of ``fns``, taken in turns, so that a burst of load
    on the shared machine hits every figure alike: name -> (seconds, result)."""
    best = {name: (float("inf"), None) for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            took, value = best_of(1, fn)
            if took < best[name][0]:
                best[name] = (took, value)
    return best


def kinematic_only(mech, lim, path, s):
    """This planner with the joint velocity and acceleration limits only."""
    p = path.evaluate(s)
    zero = np.zeros_like(p.q)
    rate = joint_state(mech, platform_state(mech, Trajectory.from_arrays(s, p.q, p.dq, zero)))
    curve = joint_state(mech, platform_state(mech, Trajectory.from_arrays(s, p.q, p.dq, p.ddq)))
    coef = SimpleNamespace(J=rate.v, h=curve.a, joint_names=mech.joint_names)
    glim = GridLimits.of(lim, s.size)
    xmax, vjoint = velocity_bound(coef, glim)
    stage = solve(Stage(acceleration_rows(coef, glim), xmax, vjoint), path, s, 0.0, 0.0)
    return stage


def stock_toppra(mech, lim, path, s):
    """toppra's own joint constraints on a cubic spline of the 9 joint displacements."""
    p = path.evaluate(s)
    zero = np.zeros_like(p.q)
    d = joint_state(mech, platform_state(mech, Trajectory.from_arrays(s, p.q, zero, zero))).d
    spline = toppra.SplineInterpolator(s, d)
    vel = toppra.constraint.JointVelocityConstraint(lim.velocity)
    acc = toppra.constraint.JointAccelerationConstraint(lim.acceleration)
    inst = toppra.algorithm.TOPPRA([vel, acc], spline, gridpoints=s, solver_wrapper="seidel")
    sdd, sd, _, _ = inst.compute_parameterization(0.0, 0.0, return_data=True)
    return sd


def with_dynamics(mech, lim, path, s, allocation):
    """Path coefficients, every row, one toppra pass (friction off)."""
    coef = path_coefficients(mech, path.evaluate(s), "mp" if allocation == "free" else allocation)
    stage = build_rows(coef, GridLimits.of(lim, s.size), allocation == "free", 16)
    return solve(stage, path, s, 0.0, 0.0)


def second_order(mech, lim, path, s):
    """toppra's SecondOrderConstraint: inverse dynamics called per grid point (3 per point)."""
    rigid = without_friction(mech)

    def inv_dyn(q, qd, qdd):
        traj = Trajectory.from_arrays([0.0, 1.0], [q, q], [qd, qd], [qdd, qdd])
        return inverse_dynamics(rigid, traj, "dc").drive[0]

    n_act = lim.drive.shape[0]
    F = np.vstack([np.eye(n_act), -np.eye(n_act)])
    g = np.concatenate([lim.drive[:, 1], -lim.drive[:, 0]])
    drive = toppra.constraint.SecondOrderConstraint(
        inv_dyn, lambda q: F, lambda q: g, dof=3, discretization_scheme=1
    )
    return drive.compute_constraint_params(_UnitPath(path), s)


def whole_plan(problem: PlanProblem):
    """``plan()`` and the outputs the ``plan`` command evaluates from it (no files)."""
    start = CLOCK()
    result = get_planner("toppra")(problem)
    planned = CLOCK()
    tol = plan_tolerance(problem.violation_tol)
    evaluation = mark_limits(result.evaluation, problem.limits, tol)
    limits_summary(evaluation, problem.limits, tol)
    trajectory_values(result, problem.mechanism.closure)
    forces_columns(evaluation)
    return result, planned - start, CLOCK() - planned


def first_kernel_call() -> float:
    """Seconds to import the compiled friction kernel (numba) and run it once, tiny input."""
    start = time.perf_counter()
    from dynamics.friction_kernel import elastoplastic_forces
    from dynamics.presets import default_friction

    elastoplastic_forces([default_friction(False, False)], [0.0, 1.0], [[0.0], [1e-3]], 1.0)
    return time.perf_counter() - start


def stateful_axes(mech, evaluation):
    """Parameters, velocities (k, c) and evaluated normal loads (k, c) of the stateful axes."""
    axes = [mech.positioners[p].axes[k].friction for p, k in mech.joints]
    cols = [j for j, fp in enumerate(axes) if is_stateful(fp)]
    v, N = evaluation.joints.v[:, cols], evaluation.normal_load[:, cols]
    return [axes[j] for j in cols], v, N


def reference_friction(params, t, v, N):
    """The pure-Python reference, axis by axis."""
    return [elastoplastic_force(p, t, v[:, j], N[:, j]) for j, p in enumerate(params)]


def write_outputs(result, closure, folder: FilePath) -> None:
    """The two CSV files of the ``plan`` command."""
    write_trajectory_csv(folder / "trajectory.csv", result, closure)
    write_forces_csv(folder / "forces.csv", result.evaluation)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall time, or the process's CPU time (less hit by other jobs on a shared machine; "
        "the plan's own parts stay wall time)",
    )
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    t_first = first_kernel_call()
    mech = wang2023()
    rigid = without_friction(mech)
    lim = Limits.defaults(mech)
    path = path_from_expressions(*PAPER_PATH)
    s = np.linspace(0.0, 1.0, args.grid)
    n = args.grid

    problem = PlanProblem(mechanism=mech, limits=lim, path=path, grid=n)
    # the plan's own evaluation, for the evaluation and friction rows
    ev0 = get_planner("toppra")(problem).evaluation
    params, v_ep, N_ep = stateful_axes(mech, ev0)
    from dynamics.friction_kernel import elastoplastic_forces

    best = interleaved(
        args.repeat,
        {
            "kin": lambda: kinematic_only(rigid, lim, path, s),
            "stock": lambda: stock_toppra(rigid, lim, path, s),
            "dc": lambda: with_dynamics(rigid, lim, path, s, "dc"),
            "free": lambda: with_dynamics(rigid, lim, path, s, "free"),
            "coef": lambda: path_coefficients(rigid, path.evaluate(s), "dc"),
            "plan": lambda: get_planner("toppra")(problem),
            "whole": lambda: whole_plan(problem),
            "id": lambda: inverse_dynamics(
                mech,
                ev0.traj,
                ev0.method,
                problem.options,
                tol=problem.friction_tol,
                max_iter=problem.max_iter,
            ),
            "kernel": lambda: elastoplastic_forces(params, ev0.t, v_ep, N_ep),
        },
    )
    (t_kin, kin), (t_stock, _), (t_dc, dc), (t_free, _), (t_coef, _) = (
        best[k] for k in ("kin", "stock", "dc", "free", "coef")
    )
    t_plan = best["plan"][0]
    t_whole, (result, t_planned, t_outputs) = best["whole"]
    t_id, ev = best["id"]
    t_kernel, (F_kernel, _) = best["kernel"]
    assert np.array_equal(ev.drive, ev0.drive)  # the plan's own evaluation, repeated
    t_so, _ = best_of(max(1, args.repeat // 2), lambda: second_order(mech, lim, path, s))
    t_ref, ref = best_of(
        max(1, args.repeat // 2), lambda: reference_friction(params, ev.t, v_ep, N_ep)
    )
    F_ref = np.stack([F for F, _ in ref], axis=1)
    kernel_dev = float(np.max(np.abs(F_kernel - F_ref)) / np.max(np.abs(F_ref)))

    def phase_plane():
        fresh = get_planner("toppra")(problem)
        start = CLOCK()
        assert fresh.toppra.max_velocity.size and fresh.toppra.controllable.size  # first read
        return CLOCK() - start

    t_phase = min(phase_plane() for _ in range(max(1, args.repeat // 2)))
    with tempfile.TemporaryDirectory() as tmp:
        t_write, _ = best_of(
            max(1, args.repeat // 2),
            lambda: write_outputs(result, mech.closure, FilePath(tmp)),
        )

    def dur(stage) -> float:
        sd = np.sqrt(stage.x)
        return float(np.sum(2 * np.diff(s) / (sd[:-1] + sd[1:])))

    print(
        f"paper path (Eq. 69 as q(s)), grid {n}, one BLAS thread, best of {args.repeat}, "
        f"{args.clock} clock (the plan() parts: wall)"
    )
    print(f"{'stage':<58}{'time ms':>10}{'× kin.':>8}")
    rows = [
        ("kinematic only: this planner (9 joints, v and a)", t_kin),
        ("kinematic only: stock toppra joint constraints", t_stock),
        ("with dynamics, dc: coefficients + rows + toppra", t_dc),
        ("with dynamics, free: coefficients + projection + toppra", t_free),
        ("  of which Newton–Euler path coefficients (dc, batched)", t_coef),
        ("drive rows by toppra SecondOrderConstraint (per point)", t_so),
        ("whole plan(), preset friction, dense re-check", t_plan),
        ("whole plan command: plan() + outputs evaluated", t_whole),
    ]
    parts = dict(result.timings)
    total = parts.pop("total")
    for name, t in parts.items():
        rows.append((f"  of which plan() {name}", t))
    rows.append(
        ("  of which plan() other (stroke check, retime, rows)", total - sum(parts.values()))
    )
    rows.append(("  of which outputs (trajectory, forces, limit marks)", t_outputs))
    rows.append(("phase plane for phase.png: feasible, controllable sets (apart)", t_phase))
    rows.append(("writing trajectory.csv and forces.csv (apart)", t_write))
    rows.append((f"one evaluation, {ev.n} samples, {ev.iterations} fixed-point iterations", t_id))
    rows.append((f"  friction of {len(params)} elastoplastic axes: Python reference", t_ref))
    rows.append((f"  friction of {len(params)} elastoplastic axes: compiled kernel", t_kernel))
    for label, t in rows:
        print(f"{label:<58}{1e3 * t:>10.2f}{t / t_kin:>8.2f}")
    print(
        f"goal: dynamics ≤ 3 × kinematic only — dc {t_dc / t_kin:.2f} ×, "
        f"free {t_free / t_kin:.2f} ×; whole plan command {t_whole / t_kin:.2f} × "
        f"({'met' if t_whole <= 3 * t_kin else 'missed'}; the parts are of its best run)"
    )
    print(
        f"durations: kinematic only {dur(kin):.4f} s, dc {dur(dc):.4f} s, "
        f"whole plan {result.duration:.4f} s ({result.toppra.friction_iterations} friction "
        f"plans, {result.toppra.backoffs} back-offs, worst re-checked excess "
        f"{100 * result.check.largest_excess:.3g} %)"
    )
    print("whole plan stages (s): " + ", ".join(f"{k} {v:.3f}" for k, v in result.timings.items()))
    fixed = ("coefficients", "toppra", "certificate")
    floor = sum(parts.get(k, 0.0) for k in fixed)
    print(
        f"without any evaluation the plan's coefficients, toppra and friction certificate "
        f"take {floor / t_kin:.2f} × kinematic only"
    )
    # the floor of the command as it is built: every part but the evaluation as
    # measured, and of the evaluation only its compiled friction integrations
    evaluations = result.toppra.friction_iterations + result.toppra.backoffs
    if evaluations == 1:  # the evaluation time is this one evaluation's
        rest = t_whole - parts.get("evaluation", 0.0)
        integration = ev.iterations * t_kernel
        print(
            f"floor: the plan command without its evaluation but for the {ev.iterations} "
            f"compiled friction integrations of its fixed point ({1e3 * integration:.1f} ms) "
            f"would take {(rest + integration) / t_kin:.2f} × kinematic only"
        )
    else:
        print(f"floor: not computed ({evaluations} evaluations in the plan, not one)")
    print(
        f"friction kernel: {t_ref / t_kernel:.0f} × faster than the reference, largest deviation "
        f"{kernel_dev:.1e} of the largest force; first use in a process (numba import, cache "
        f"load) {1e3 * t_first:.0f} ms, outside the best-of figures"
    )


if __name__ == "__main__":
    main()
