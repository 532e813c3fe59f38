"""``posture-align plan``: a planned motion (TOPPRA or optimal control), re-checked.

The command only reads the case, prints and writes: the problem is built and
planned by :mod:`studies.planning` through the one planner API, and the files
are written by :mod:`studies.output`.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path as FilePath
from typing import Any

from posture_align.errors import ConfigError
from studies.commands.common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    load_case_arg,
    output_provenance,
    output_set,
    write_case_file,
)
from studies.wording import count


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
        *limits_table(summary, at_s=True),
        "",
        "binding constraint along the path:",
    ]
    for b in summary["binding"]:
        rows.append(f"  s {b['s_start']:.4f} – {b['s_end']:.4f}  {b['constraint']}")
    return "\n".join(rows)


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
        *limits_table(summary, at_s=False),
    ]
    return "\n".join(rows)


#: What the limits table's columns are (planner.recheck), said under the table.
EXCESS_NOTE = (
    "beyond: how far the worst value is past its bound, in its unit (negative: the margin); "
    "%: of that bound (a stroke's: of its length; a bound at 0: of the drive's larger bound "
    "magnitude). The worst drive is the one furthest beyond relative to its larger bound "
    "magnitude max(|lower|, |upper|), and the re-check accepts a drive up to violation_tol "
    "x that beyond a bound"
)


def limits_table(summary: dict[str, Any], at_s: bool) -> list[str]:
    """The re-check's worst value of each kind of limit, one line each, and the note."""
    rows = [
        f"{'limit':<16}{'where':<8}{'worst value':>14}{'bound':>12}{'beyond':>12}{'%':>11}"
        + ("  at s    " if at_s else "  ")
        + "unit"
    ]
    for kind, c in summary["max_violation"].items():
        beyond = c["beyond"]
        own = c["excess"] if kind == "stroke" or c["bound"] == 0 else beyond / abs(c["bound"])
        rows.append(
            f"{kind:<16}{c['name']:<8}{c['value']:>14.6g}{c['bound']:>12.6g} {beyond:>11.4g}"
            f" {100 * own:>9.3g}%" + (f"  {c['s']:<8.4g}" if at_s else "") + f"  {c['unit']}"
        )
    return [*rows, EXCESS_NOTE]


#: A plan longer than this (s, a day) is said: a limit in the wrong unit, more often than not.
LONG_PLAN = 86400.0


def recheck_notes(summary: dict[str, Any], allocation: str, free: bool = False) -> list[str]:
    """Lines on re-check samples that forces.csv marks although the plan holds its limits.

    A limit-aware re-check allocation that finds no forces within every bound
    at a sample (or whose solver fails there) keeps its least-violation point,
    and the plan is accepted when that point is within ``violation_tol``; a
    sample whose friction fixed point did not settle keeps its last iterate.
    Either is said, with the count, rather than left to the file's status column.
    A ``free`` plan's re-check allocation, chosen sample by sample, may jump
    where the bounds leave it little room: a drive that changes by more than
    half its bound range between two samples is said too.
    """
    from studies.planning import DRIVE_STEP_NOTE

    lines = []
    duration = float(summary.get("duration", 0.0))
    if duration > LONG_PLAN:
        lines.append(
            f"warning: the plan takes {duration:.4g} s ({duration / 86400:.3g} days): a limit "
            "in the wrong unit? (limits.velocity m/s, limits.acceleration m/s², "
            "limits.drive N)"
        )
    step = summary.get("largest_drive_step") or {}
    if free and step.get("fraction", 0.0) > DRIVE_STEP_NOTE:
        lines.append(
            f"warning: the re-check's drive {step['actuator']} changes by {step['step']:.4g} N "
            f"between two samples at t = {step['t']:.6g} s ({100 * step['fraction']:.3g} % of "
            f"its {step['range']:.4g} N bound range): the free plan's allocation ({allocation}) "
            "is chosen at each sample on its own, nearest its reference within the bounds, and "
            "need not be smooth where they leave little room; for setpoints, plan with a fixed "
            "allocation (plan.allocation = dc) or give the bounds more room"
        )
    infeasible = int(summary.get("recheck_infeasible_samples", 0))
    if infeasible:
        lines.append(
            f"note: the re-check's allocation ({allocation}) finds no forces within every bound "
            f"at {count(infeasible, 'sample')} (forces.csv marks them); their least-violation "
            "forces are what the limits table measures"
        )
    unsettled = int(summary.get("friction_not_converged_samples", 0))
    if unsettled:
        lines.append(
            f"warning: the friction of {count(unsettled, 'sample')} of the re-check did not "
            "converge (summary.json friction_not_converged_samples; forces.csv keeps its last "
            "iterate there; see [mechanism.friction] and [dynamics] max_iter)"
        )
    return lines


def format_summary(summary: dict[str, Any]) -> str:
    """A plan's summary as terminal text, in its planner's layout."""
    return format_ocp(summary) if summary["planner"] == "ocp" else format_plan(summary)


def run(args: argparse.Namespace) -> int:
    """Plan one case and write its outputs."""
    from studies.limits_check import format_limits, limits_summary, mark_limits, plan_tolerance
    from studies.output import write_forces_csv, write_json, write_trajectory_csv
    from studies.planning import (
        compare_with_toppra,
        largest_drive_step,
        plan_case,
        plan_summary,
        warn_unread_resolution,
    )
    from studies.summary import machine_facts

    case = load_case_arg(args.case, motion=False)  # its motion is its [path] or poses
    cfg = case.config.plan
    if args.compare and cfg.method != "ocp":
        raise ConfigError("--compare: only with [plan] method = 'ocp' (it solves TOPPRA beside)")
    warn_unread_resolution(cfg, compare=args.compare == "toppra")
    step = args.export_step if args.export_step is not None else cfg.export_step
    if step is not None and not (math.isfinite(step) and step > 0):
        raise ConfigError(f"--export-step: expected a finite time step > 0 s, got {step!r}")
    if args.export_step is not None:  # recorded in the config, so its provenance has it
        from dataclasses import replace

        plan_cfg = cfg.model_copy(update={"export_step": step})
        case = replace(case, config=case.config.model_copy(update={"plan": plan_cfg}))
    out = FilePath(args.out)
    with output_set(out, "plan") as stage:
        try:
            problem, result = plan_case(case)
        except ConfigError as exc:  # a [path] or [plan] key: named with its file, as at load
            if not str(exc).startswith(("plan.", "path.")):
                raise
            raise ConfigError(f"{args.case}: {exc}") from None
        summary = plan_summary(result, case.name)
        summary["machine"] = machine_facts(case.mechanism)
        tol = plan_tolerance(problem.violation_tol)
        evaluation = mark_limits(result.evaluation, problem.limits, tol)
        summary["exceeds_limits"] = limits_summary(evaluation, problem.limits, tol)
        summary["largest_drive_step"] = largest_drive_step(
            evaluation.drive, evaluation.t, evaluation.problem.actuator_names, problem.limits.drive
        )
        summary.update(output_provenance(case, args.case))
        if result.toppra is not None and result.toppra.free_hull_gap is not None:
            summary["free_hull_gap_max"] = float(result.toppra.free_hull_gap.max(initial=0.0))
        if args.compare == "toppra":
            summary["compare"] = compare_with_toppra(problem, result)
            if cfg.jerk:  # toppra has no jerk constraint: it plans without them
                summary["compare"]["jerk_limits"] = (
                    "not applied to TOPPRA, which cannot take jerk limits: its duration is "
                    f"without plan.jerk ({', '.join(sorted(cfg.jerk))}), the ocp's with them"
                )
        write_trajectory_csv(stage / "trajectory.csv", result, case.mechanism.closure)
        write_forces_csv(stage / "forces.csv", evaluation)
        write_json(stage / "summary.json", summary)
        write_case_file(stage, case, args.case)
        written = [out / n for n in ("trajectory.csv", "forces.csv", "summary.json", "case.json")]
        if step is not None:
            from studies.output import write_numeric_csv
            from studies.setpoints import setpoints

            try:
                names, values = setpoints(problem, result, step)
            except ConfigError as exc:  # name the option given, when it was the command line's
                if args.export_step is None:
                    raise
                raise ConfigError(
                    str(exc).replace("plan.export_step:", "--export-step:", 1)
                ) from None
            write_numeric_csv(stage / "setpoints.csv", names, values)
            written.append(out / "setpoints.csv")
        if not args.no_plots:
            from studies.plots_plan import plot_drives_limits, plot_joint_limits, plot_phase

            title = f"{case.name} ({result.planner}, {result.allocation})"
            if result.ocp is not None:
                title = f"{case.name} (ocp, {result.allocation}, {result.ocp.objective})"
            plot_phase(stage / "phase.png", result, title)
            plot_joint_limits(stage / "joints.png", result.evaluation, problem.limits, title)
            plot_drives_limits(stage / "drives.png", result.evaluation, problem.limits, title, tol)
            written += [out / "phase.png", out / "joints.png", out / "drives.png"]
            if result.ocp is not None and result.ocp.jerk_limits is not None:
                from studies.plots_plan import plot_jerk

                plot_jerk(stage / "jerk.png", problem, result, title)
                written.append(out / "jerk.png")
    print(f"case {case.name}: {result.planner} plan, allocation {result.allocation}")
    print(f"machine               {summary['machine']['mobility']}")
    print(format_summary(summary))
    if "compare" in summary:
        c = summary["compare"]
        print(
            f"\n{'planner':<10}{'duration s':>14}\n{'toppra':<10}{c['toppra_duration']:>14.6g}\n"
            f"{'ocp':<10}{c['ocp_duration']:>14.6g}   ({100 * c['relative_difference']:+.3g} %"
            f" against toppra; {c['note']})"
        )
        if "jerk_limits" in c:
            print(f"note: jerk limits {c['jerk_limits']}")
    print("wrote " + ", ".join(str(p) for p in written))
    if result.toppra is not None and not result.toppra.friction_converged:
        print(
            f"warning: the friction iteration did not settle in "
            f"{result.toppra.friction_iterations} plans (plan.friction_iterations); every "
            "limit was still re-checked",
            file=sys.stderr,
        )
    for line in recheck_notes(summary, result.recheck_allocation, result.allocation == "free"):
        print(line, file=sys.stderr)
    if not result.ok(cfg.violation_tol):
        w = result.check.worst
        print(
            f"infeasible: the re-check finds {w.kind} {w.name} beyond its bound by "
            f"{100 * w.excess:.3g} % (allowed {100 * cfg.violation_tol:g} %)",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    if summary["exceeds_limits"]["count"]:
        print(format_limits(summary["exceeds_limits"]), file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "plan",
        help="time-optimal motion (TOPPRA along a [path], or optimal control), re-checked",
        description="With [plan] method = 'toppra' (default): time-optimal path "
        "parameterisation of the case's [path] (or of the spline through [plan] start, "
        "via, goal) under "
        "the joint velocity, acceleration, drive and internal-force limits, for the "
        "[plan] allocation (dc, dc-full, mp, wpinv, or free: any allocation). Friction is "
        "folded in by iteration; the motion is re-checked on the full model at "
        "plan.recheck_density samples per grid segment. Writes DIR/trajectory.csv, "
        "DIR/forces.csv, DIR/summary.json, DIR/case.json (the resolved case: feed it back to "
        "reproduce the run) and the plots phase.png, joints.png, drives.png (jerk.png too "
        "with [plan] jerk limits). "
        "With method = 'ocp': optimal control in CasADi/IPOPT, rest-to-rest from "
        "[plan] start to goal (through via), or along the [path]; the joint forces are "
        "decision variables (allocation 'free') or fixed by dc/mp; objective time, "
        "time+effort, time+energy or effort (at plan.duration); the same outputs and the "
        "same dense re-check. Exit 3 when no motion meets the limits, IPOPT fails or the "
        "re-check exceeds plan.violation_tol.",
    )
    p.add_argument(
        "case",
        metavar="CASE",
        help="case file (.toml, .yaml, .json) with a [path] table or [plan] start/goal, or a "
        "shipped example's name (plan)",
    )
    p.add_argument(
        "--export-step",
        type=float,
        default=None,
        metavar="DT",
        help="also write DIR/setpoints.csv: the planned motion and its drives at t = 0, DT, "
        "2 DT, ... and the final time (s; overrides [plan] export_step)",
    )
    p.add_argument(
        "--compare",
        choices=["toppra"],
        default=None,
        help="(ocp) also solve TOPPRA on the same path and limits and print both durations "
        "(TOPPRA cannot take plan.jerk: it plans without them, and says so)",
    )
    p.add_argument(
        "--out", default="out", metavar="DIR", help="output directory (created; default: ./out)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.set_defaults(func=run)
