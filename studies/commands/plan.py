"""``posture-align plan``: the time-optimal motion along a path, re-checked on the full model."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

from posture_align.errors import ConfigError
from studies.commands.common import EXIT_OK, load_case_arg

if TYPE_CHECKING:
    from dynamics.mechanism import Mechanism
    from planner.path import Path
    from planner.problem import PlanProblem, PlanResult
    from studies.case import Case
    from studies.config import PathConfig

#: Columns of ``trajectory.csv``, in order.
TRAJECTORY_COLUMNS = (
    "t s s_dot s_ddot z alpha beta z_dot alpha_dot beta_dot z_ddot alpha_ddot beta_ddot".split()
)


def build_path(cfg: PathConfig | None, mech: Mechanism) -> Path:
    """The ``[path]`` of a case.

    Raises
    ------
    ConfigError
        If the table is missing, a key its kind needs is missing, or a key of
        the other kind is given.
    """
    from planner.path import path_from_expressions, path_from_waypoints

    if cfg is None:
        raise ConfigError(
            "path: required by 'posture-align plan'; give a [path] table "
            "(kind = 'waypoints' with points, or kind = 'expression' with z, alpha, beta of s)"
        )
    exprs = ("z", "alpha", "beta")
    if cfg.kind == "waypoints":
        extra = [k for k in exprs if getattr(cfg, k) is not None]
        if extra:
            raise ConfigError(f"path.{extra[0]}: not used when path.kind = 'waypoints'")
        if cfg.points is None:
            raise ConfigError(
                "path.points: required when path.kind = 'waypoints' "
                "(a list of [z, alpha, beta], m and rad)"
            )
        return path_from_waypoints(cfg.points, mech)
    if cfg.points is not None:
        raise ConfigError("path.points: not used when path.kind = 'expression'")
    missing = [k for k in exprs if getattr(cfg, k) is None]
    if missing:
        raise ConfigError(
            f"path.{missing[0]}: required when path.kind = 'expression' (an expression of s)"
        )
    return path_from_expressions(cfg.z, cfg.alpha, cfg.beta)  # type: ignore[arg-type]


def build_plan_problem(case: Case) -> PlanProblem:
    """The :class:`~planner.problem.PlanProblem` of a case's ``[path]`` and ``[plan]``."""
    from planner.problem import PlanProblem

    cfg = case.config.plan
    options: dict[str, Any] = {}
    if cfg.allocation == "wpinv" and case.config.allocation.weights is not None:
        options["weights"] = case.config.allocation.weights
    return PlanProblem(
        mechanism=case.mechanism,
        limits=case.limits,
        path=build_path(case.config.path, case.mechanism),
        allocation=cfg.allocation,
        options=options,
        grid=cfg.grid,
        start_velocity=cfg.start_velocity,
        end_velocity=cfg.end_velocity,
        friction_iterations=cfg.friction_iterations,
        friction_rtol=cfg.friction_rtol,
        recheck_density=cfg.recheck_density,
        violation_tol=cfg.violation_tol,
        backoff=cfg.backoff,
        polygon_sides=cfg.polygon_sides,
        recheck_allocation=cfg.recheck_allocation,
        friction_tol=case.friction_tol,
        max_iter=case.max_iter,
    )


def write_trajectory_csv(path: FilePath, result: PlanResult) -> None:
    """Write ``trajectory.csv``: the dense samples, floats at full (round-trip) precision."""
    import numpy as np

    from studies.output import write_numeric_csv

    r, tr = result.retimed, result.trajectory
    values = np.column_stack([r.t, r.s, r.sd, r.sdd, tr.q, tr.qd, tr.qdd])
    write_numeric_csv(path, TRAJECTORY_COLUMNS, values)


def plan_summary(result: PlanResult, case_name: str) -> dict[str, Any]:
    """The JSON-ready summary of a plan (durations in s, forces in N)."""
    return {
        "case": case_name,
        "planner": result.planner,
        "allocation": result.allocation,
        "recheck_allocation": result.recheck_allocation,
        "duration": result.duration,
        "grid": result.grid,
        "recheck_samples": int(result.retimed.t.size),
        "iterations": {
            "friction": result.friction_iterations,
            "friction_converged": result.friction_converged,
            "backoffs": result.backoffs,
            "durations": list(result.durations),
        },
        "max_violation": {c.kind: c.as_dict() for c in result.check.checks},
        "recheck_infeasible_samples": result.check.infeasible_samples,
        "binding": [
            {"s_start": b.s_start, "s_end": b.s_end, "constraint": b.constraint}
            for b in result.binding
        ],
        "plan_seconds": result.seconds,
        "timings": result.timings,
    }


def format_plan(summary: dict[str, Any]) -> str:
    """The summary as terminal text: figures, the limits table, the binding constraints."""
    it = summary["iterations"]
    rows = [
        f"duration              {summary['duration']:.6g} s",
        f"grid                  {summary['grid']} points, re-checked at "
        f"{summary['recheck_samples']} samples ({summary['recheck_allocation']})",
        f"friction iterations   {it['friction']}"
        + ("" if it["friction_converged"] else " (NOT settled)")
        + f", back-offs {it['backoffs']}",
        f"plan time             {summary['plan_seconds']:.4g} s",
        "",
        f"{'limit':<16}{'where':<8}{'worst value':>14}{'bound':>12}  {'excess':>9}  at s",
    ]
    for kind, c in summary["max_violation"].items():
        rows.append(
            f"{kind:<16}{c['name']:<8}{c['value']:>14.6g}{c['bound']:>12.6g}  "
            f"{100 * c['excess']:>8.3g}%  {c['s']:.4g}   ({c['unit']})"
        )
    rows += ["", "binding constraint along the path:"]
    for b in summary["binding"]:
        rows.append(f"  s {b['s_start']:.4f} – {b['s_end']:.4f}  {b['constraint']}")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    """Plan one case and write its outputs."""
    from planner import get_planner
    from studies.output import write_forces_csv, write_json

    case = load_case_arg(args.case)
    method = case.config.plan.method
    if method == "ocp":
        from studies.commands.plan_ocp import run_ocp

        return run_ocp(case, args)
    if args.compare:
        raise ConfigError("--compare: only with [plan] method = 'ocp' (it solves TOPPRA beside)")
    planner = get_planner(method)
    problem = build_plan_problem(case)
    result = planner(problem)
    out = FilePath(args.out)
    summary = plan_summary(result, case.name)
    write_trajectory_csv(out / "trajectory.csv", result)
    write_forces_csv(out / "forces.csv", result.evaluation)
    write_json(out / "summary.json", summary)
    written = [out / "trajectory.csv", out / "forces.csv", out / "summary.json"]
    if not args.no_plots:
        from studies.plots_plan import plot_drives_limits, plot_joint_limits, plot_phase

        title = f"{case.name} ({result.planner}, {result.allocation})"
        plot_phase(out / "phase.png", result, title)
        plot_joint_limits(out / "joints.png", result.evaluation, problem.limits, title)
        plot_drives_limits(out / "drives.png", result.evaluation, problem.limits, title)
        written += [out / "phase.png", out / "joints.png", out / "drives.png"]
    print(f"case {case.name}: {result.planner} plan, allocation {result.allocation}")
    print(format_plan(summary))
    print("wrote " + ", ".join(str(p) for p in written))
    if not result.friction_converged:
        print(
            f"warning: the friction iteration did not settle in {result.friction_iterations} "
            "plans (plan.friction_iterations); every limit was still re-checked",
            file=sys.stderr,
        )
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "plan",
        help="time-optimal motion (TOPPRA along a [path], or optimal control), re-checked",
        description="With [plan] method = 'toppra' (default): time-optimal path "
        "parameterisation of the case's [path] under "
        "the joint velocity, acceleration, drive and internal-force limits, for the "
        "[plan] allocation (dc, dc-full, mp, wpinv, or free: any allocation). Friction is "
        "folded in by iteration; the motion is re-checked on the full model at "
        "plan.recheck_density samples per grid segment. Writes DIR/trajectory.csv, "
        "DIR/forces.csv, DIR/summary.json and the plots phase.png, joints.png, drives.png. "
        "With method = 'ocp': optimal control in CasADi/IPOPT, rest-to-rest from "
        "[plan] start to goal (through via), or along the [path]; the joint forces are "
        "decision variables (allocation 'free') or fixed by dc/mp; objective time, "
        "time+effort, time+energy or effort (at plan.duration); the same outputs. "
        "Exit 3 when no motion meets the limits or IPOPT fails.",
    )
    p.add_argument(
        "case",
        metavar="CASE",
        help="case file (.toml, .yaml) with a [path] table or [plan] start/goal",
    )
    p.add_argument(
        "--compare",
        choices=["toppra"],
        default=None,
        help="(ocp) also solve TOPPRA on the same path and limits and print both durations",
    )
    p.add_argument(
        "--out", default="out", metavar="DIR", help="output directory (created; default: ./out)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.set_defaults(func=run)
