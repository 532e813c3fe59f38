"""The ``ocp`` branch of ``posture-align plan``: optimal control, its outputs, ``--compare``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np

from posture_align.errors import ConfigError, InfeasibleError
from studies.commands.common import EXIT_OK

if TYPE_CHECKING:
    from planner.ocp import OcpProblem, OcpResult
    from planner.path import Path
    from studies.case import Case


def ocp_problem(case: Case) -> tuple[OcpProblem, Path]:
    """The optimal-control problem of a case, and the path TOPPRA would plan on.

    Rest-to-rest when ``[plan] start`` and ``goal`` are given (TOPPRA's path is
    then the spline through start, vias and goal); otherwise along ``[path]``.
    """
    from planner.ocp import OcpProblem
    from planner.path import path_from_waypoints
    from studies.commands.plan import build_path

    cfg = case.config.plan
    common: dict[str, Any] = dict(
        objective=cfg.objective,
        weights=cfg.weights,
        duration=cfg.duration,
        allocation=cfg.allocation,
        jerk=cfg.jerk or None,
    )
    if cfg.allocation not in ("free", "dc", "mp"):
        raise ConfigError(
            f"plan.allocation: {cfg.allocation!r} with method 'ocp'; expected free, dc or mp"
        )
    if (cfg.start is None) != (cfg.goal is None):
        missing = "goal" if cfg.goal is None else "start"
        raise ConfigError(
            f"plan.{missing}: required with plan.{'start' if missing == 'goal' else 'goal'} "
            "(a pose [z, alpha, beta], m and rad)"
        )
    if cfg.start is not None and cfg.goal is not None:
        if case.config.path is not None:
            raise ConfigError(
                "path: give either [path] or [plan] start/goal for method 'ocp', not both"
            )
        points = [cfg.start, *cfg.via, cfg.goal]
        straight = path_from_waypoints(points, case.mechanism)
        return OcpProblem(start=cfg.start, goal=cfg.goal, via=list(cfg.via), **common), straight
    if cfg.via:
        raise ConfigError("plan.via: only with plan.start and plan.goal")
    path = build_path(case.config.path, case.mechanism)
    return OcpProblem(path=path, **common), path


def ocp_options(case: Case) -> Any:
    """The :class:`planner.ocp.OcpOptions` of a case's ``[plan]``."""
    from planner.ocp import OcpOptions
    from planner.smooth_friction import FrictionSmoothing

    cfg = case.config.plan
    return OcpOptions(
        nodes=cfg.nodes,
        control=cfg.control,
        warm_start=cfg.warm_start,
        smoothing=FrictionSmoothing(velocity=cfg.friction_smoothing),
        jit=cfg.jit,
        recheck_density=cfg.recheck_density,
        recheck_allocation=cfg.recheck_allocation,
    )


def ocp_summary(result: OcpResult, case_name: str) -> dict[str, Any]:
    """The JSON-ready summary of an optimal-control plan."""
    rc = result.recheck
    return {
        "case": case_name,
        "planner": "ocp",
        "allocation": result.allocation,
        "objective": str(result.objective),
        "duration": float(result.T),
        "phase_durations": [float(x) for x in result.phase_durations],
        "nodes": int(result.t.size),
        "effort": float(result.effort),
        "energy": float(result.energy),
        "ipopt": {
            "status": result.ipopt_status,
            "iterations": int(result.iterations),
            "solve_seconds": float(result.solve_time),
            "setup_seconds": float(result.setup_time),
            "function_seconds": float(result.function_time),
            "initial_guess": result.guess,
        },
        "recheck_allocation": rc.allocation if rc else None,
        "recheck_samples": rc.samples if rc else 0,
        "max_violation": {c.kind: c.as_dict() for c in rc.checks} if rc else {},
    }


def write_ocp_trajectory(path: FilePath, result: OcpResult, density: int) -> None:
    """``trajectory.csv`` in the TOPPRA planner's columns (s = t / T when rest-to-rest)."""
    from studies.commands.plan import TRAJECTORY_COLUMNS
    from studies.output import write_numeric_csv

    d = result.dense(density)
    values = np.column_stack([d["t"], d["s"], d["sd"], d["sdd"], d["q"], d["qd"], d["qdd"]])
    write_numeric_csv(path, TRAJECTORY_COLUMNS, values)


def format_ocp(summary: dict[str, Any]) -> str:
    """The summary as terminal text."""
    ip = summary["ipopt"]
    rows = [
        f"duration              {summary['duration']:.6g} s",
        f"nodes                 {summary['nodes']}, re-checked at {summary['recheck_samples']} "
        f"samples ({summary['recheck_allocation']})",
        f"IPOPT                 {ip['status']}, {ip['iterations']} iterations, "
        f"{ip['solve_seconds']:.3g} s (functions {ip['function_seconds']:.3g} s, set-up "
        f"{ip['setup_seconds']:.3g} s; start from {ip['initial_guess']})",
        f"effort, energy        {summary['effort']:.6g} N²·s, {summary['energy']:.6g} J",
        "",
        f"{'limit':<16}{'where':<8}{'worst value':>14}{'bound':>12}  {'excess':>9}",
    ]
    for kind, c in summary["max_violation"].items():
        rows.append(
            f"{kind:<16}{c['name']:<8}{c['value']:>14.6g}{c['bound']:>12.6g}  "
            f"{100 * c['excess']:>8.3g}%   ({c['unit']})"
        )
    return "\n".join(rows)


def run_ocp(case: Case, args: argparse.Namespace) -> int:
    """Solve the case's optimal-control problem and write the planner outputs."""
    from planner.ocp import solve_ocp
    from studies.output import write_forces_csv, write_json

    problem, toppra_path = ocp_problem(case)
    result = solve_ocp(case.mechanism, case.limits, problem, ocp_options(case))
    rc = result.recheck
    if rc is None:  # pragma: no cover - solve_ocp always re-checks
        raise InfeasibleError("the optimal-control plan was not re-checked")
    out = FilePath(args.out)
    summary = ocp_summary(result, case.name)
    if args.compare == "toppra":
        summary["compare"] = _compare_toppra(case, toppra_path, result)
    write_ocp_trajectory(out / "trajectory.csv", result, case.config.plan.recheck_density)
    write_forces_csv(out / "forces.csv", rc.evaluation)
    write_json(out / "summary.json", summary)
    written = [out / "trajectory.csv", out / "forces.csv", out / "summary.json"]
    if not args.no_plots:
        from studies.plots_plan import plot_drives_limits, plot_joint_limits

        title = f"{case.name} (ocp, {result.allocation}, {result.objective})"
        plot_joint_limits(out / "joints.png", rc.evaluation, case.limits, title)
        plot_drives_limits(out / "drives.png", rc.evaluation, case.limits, title)
        written += [out / "joints.png", out / "drives.png"]
    print(f"case {case.name}: ocp plan, allocation {result.allocation}")
    print(format_ocp(summary))
    if "compare" in summary:
        c = summary["compare"]
        print(
            f"\n{'planner':<10}{'duration s':>14}\n{'toppra':<10}{c['toppra_duration']:>14.6g}\n"
            f"{'ocp':<10}{c['ocp_duration']:>14.6g}   ({100 * c['relative_difference']:+.3g} %"
            f" against toppra; {c['note']})"
        )
    print("wrote " + ", ".join(str(p) for p in written))
    if not rc.ok(case.config.plan.violation_tol):
        w = rc.worst
        print(
            f"infeasible: the re-check finds {w.kind} {w.name} beyond its bound by "
            f"{100 * w.excess:.3g} % (allowed {100 * case.config.plan.violation_tol:g} %)",
            file=sys.stderr,
        )
        return 3
    return EXIT_OK


def _compare_toppra(case: Case, path: Path, result: OcpResult) -> dict[str, Any]:
    """Solve TOPPRA on the same path and limits; both durations and their difference."""
    from dataclasses import replace

    from planner import get_planner
    from studies.commands.plan import build_plan_problem

    cfg = case.config.plan
    allocation = cfg.allocation
    toppra_case = case if case.config.path is not None else None
    if toppra_case is None:
        from studies.config import PathConfig

        cfg_path = PathConfig(
            kind="waypoints",
            points=[list(cfg.start or []), *map(list, cfg.via), list(cfg.goal or [])],
        )
        toppra_case = replace(case, config=case.config.model_copy(update={"path": cfg_path}))
    problem = replace(build_plan_problem(toppra_case), allocation=allocation)
    del path
    toppra = get_planner("toppra")(problem)
    rel = (result.T - toppra.duration) / toppra.duration
    note = (
        "the same fixed path"
        if case.config.path is not None
        else "TOPPRA on the spline through start, vias and goal; ocp may leave it"
    )
    return {
        "toppra_duration": float(toppra.duration),
        "ocp_duration": float(result.T),
        "relative_difference": float(rel),
        "note": note,
    }
