"""``posture-align align``: from laser-tracker points to the move that aligns the part.

The computation is :mod:`studies.alignment` (MODEL.md §9) and, for the motion,
:mod:`studies.planning` through the one planner API; this module reads the
arguments, prints and writes (``align.json``, ``case.json``, ``points.png`` and the plan's
files), all as one output set (:mod:`studies.outset`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from posture_align.errors import ConfigError, InfeasibleError
from studies.commands.common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    EXIT_USAGE,
    case_file_config,
    load_case_arg,
    write_case_file,
)

if TYPE_CHECKING:
    from studies.align_simulate import Cycle, SimulateOptions, Simulation
    from studies.alignment import Alignment
    from studies.case import Case


def _mm(v: float | None) -> str:
    return "–" if v is None else f"{1e3 * v:.4g}"


def format_alignment(report: dict[str, Any]) -> str:
    """``align.json`` as terminal text: the four poses, the points, the joints, the verdict."""
    from studies.alignment import AlignStatus

    poses = ("measured_pose_free", "measured_pose", "target_pose", "reachable_pose")
    rows = [
        f"{'coordinate':<11}{'free fit':>14}{'on machine':>14}{'target':>14}{'reachable':>14}"
        f"  {'± (machine)':>12}"
    ]
    for n in ("x", "y", "z", "alpha", "beta", "gamma"):
        unit = "m" if n in "xyz" else "rad"
        rows.append(f"{n + ' (' + unit + ')':<11}"
                    + "".join(f"{report[p][n]:>14.7g}" for p in poses)
                    + f"  {report['std'][n]:>12.3g}")
    rows += [
        "",
        f"fit RMS {1e3 * report['rms_fit']:.4g} mm (free), {1e3 * report['rms_machine']:.4g} mm "
        f"(on the machine); free against machine fit RMS "
        f"{1e3 * report['rms_free_vs_machine']:.4g} mm",
        "",
        f"{'point':<10}{'residual':>10}{'free-mach':>11}{'before':>10}{'after':>10}  (mm)",
    ]
    for p in report["points"]:
        flag = "  outlier" if p["outlier"] else ("" if p["measured"] else "  not measured")
        rows.append(f"{p['point']:<10}{_mm(p['residual']):>10}{_mm(p['free_vs_machine']):>11}"
                    f"{_mm(p['deviation_before']):>10}{_mm(p['deviation_after']):>10}{flag}")
    for o in report["outliers"]:
        rows.append(f"outlier {o['point']}: residual {1e3 * o['residual']:.4g} mm = "
                    f"{o['ratio']:.3g} sigma in the fit of the points kept")
    if report["active_strokes"]:
        rows.append("strokes active at the reachable pose: " + ", ".join(report["active_strokes"]))
    # a move that cannot start has no "after": its prediction is not the verdict's
    moved = report["status"] != AlignStatus.START_BEYOND.value
    after = "the move" if moved else "the move, were it made"
    rows += [
        "",
        f"largest deviation {1e3 * report['max_deviation_before']:.4g} mm before, "
        f"{1e3 * report['max_deviation_after']:.4g} mm after {after}; tolerance "
        f"{1e3 * report['tolerance']:.4g} mm: {report['status']}"
        + ("" if report["uncertainty_within_tolerance"] else
           " (but the measured pose's uncertainty is not defined: see the covariance)"
           if report["max_uncertainty"] is None else
           f" (but the measured pose is uncertain by up to "
           f"{1e3 * report['max_uncertainty']:.3g} mm, 1 sigma: see the note)"),
    ]
    return "\n".join(rows)


def _plan(case: Case, alignment: Alignment, stage: Path, plots: bool) -> tuple[dict[str, Any],
                                                                             list[str], int]:
    """Plan the move and write the plan's files: its summary, the names written, the exit."""
    import numpy as np

    from studies.alignment import NO_MOTION, motion_case, start_goal
    from studies.output import write_forces_csv, write_json, write_trajectory_csv
    from studies.planning import plan_case, plan_summary
    from studies.summary import machine_facts
    from verification.machine_fit import also_beyond

    start, goal = start_goal(alignment, case.mechanism)
    beyond = alignment.start_beyond  # within the fit's noise, it starts on the stop instead
    if beyond:
        x = max(beyond, key=lambda b: b.excess)
        return {"status": f"not planned: the measured pose puts joint {x.joint} at d = "
                f"{x.needed:.6g} m, {1e3 * x.excess:.3g} mm beyond its stroke bound {x.bound:g} m "
                f"(see limits.stroke.{x.joint}){also_beyond(beyond, x)}"}, [], EXIT_USAGE
    if np.max(np.abs(goal - start)) < NO_MOTION:
        return {"status": "no motion needed: the measured pose is the reachable pose"}, [], EXIT_OK
    mcase = motion_case(case, alignment)
    try:
        problem, result = plan_case(mcase)
    except InfeasibleError as exc:
        return {"status": f"infeasible: {exc}"}, [], EXIT_INFEASIBLE
    summary = plan_summary(result, case.name)
    summary["machine"] = machine_facts(case.mechanism)
    write_trajectory_csv(stage / "trajectory.csv", result, case.mechanism.closure)
    write_forces_csv(stage / "forces.csv", result.evaluation)
    write_json(stage / "summary.json", summary)
    names = ["trajectory.csv", "forces.csv", "summary.json"]
    if plots:
        from studies.plots_plan import plot_drives_limits, plot_joint_limits, plot_phase

        title = f"{case.name}: align ({result.planner}, {result.allocation})"
        if result.toppra is not None:
            plot_phase(stage / "phase.png", result, title)
            names.append("phase.png")
        plot_joint_limits(stage / "joints.png", result.evaluation, problem.limits, title)
        plot_drives_limits(stage / "drives.png", result.evaluation, problem.limits, title)
        names += ["joints.png", "drives.png"]
    ok = result.ok(case.config.plan.violation_tol)
    status = "ok" if ok else (f"the re-check finds {result.check.worst.kind} "
                              f"{result.check.worst.name} beyond its bound by "
                              f"{100 * result.check.worst.excess:.3g} %")
    motion = {"status": status, "planner": result.planner, "duration": float(result.duration),
              "summary": summary}
    return motion, names, EXIT_OK if ok else EXIT_INFEASIBLE


def _whole(value: str | None, field: str, least: int) -> int | None:
    """A whole-number option as given on the command line, or None when not given."""
    if value is None:
        return None
    try:
        number = int(value.strip())
    except ValueError:
        number = None
    if number is None or number < least:
        raise ConfigError(f"{field}: {value!r}; expected a whole number >= {least}"
                          + (" (measure-move cycles)" if field == "--simulate" else ""))
    return number


def _simulate_options(args: argparse.Namespace) -> SimulateOptions | None:
    """The ``--simulate`` settings, checked before any computation (None: not asked)."""
    from studies.align_simulate import DEFAULT_SEED, SimulateOptions

    cycles = _whole(args.simulate, "--simulate", 1)
    seed = _whole(args.seed, "--seed", 0)
    noise = None
    if args.noise is not None:
        try:
            noise = float(args.noise)
        except ValueError:
            raise ConfigError(
                f"--noise: {args.noise!r}; expected the tracker's standard uncertainty per "
                "coordinate, a number > 0 in m (25 µm is 2.5e-5)"
            ) from None
    if cycles is None:
        given = [o for o, v in (("--seed", args.seed), ("--noise", args.noise),
                                ("--tracking", args.tracking),
                                ("--all-cycles", args.all_cycles or None)) if v is not None]
        if given:
            raise ConfigError(f"{', '.join(given)}: only with --simulate N; expected "
                              "--simulate N as well")
        return None
    options = SimulateOptions(cycles=cycles, seed=DEFAULT_SEED if seed is None else seed,
                              noise=noise, tracking=args.tracking or "auto",
                              all_cycles=args.all_cycles, plan=not args.no_plan)
    options.validate()
    return options


def _mm_cell(v: float | None, width: int) -> str:
    return f"{'–' if v is None else f'{1e3 * v:.4g}':>{width}}"


def format_simulation(report: dict[str, Any]) -> str:
    """``simulate.json`` as terminal text: one row per cycle (mm) and the outcome."""
    s = report["settings"]
    noise = sorted(set(s["noise"].values()))
    sigma = (f"{1e3 * noise[0]:.3g} mm" if len(noise) == 1
             else f"{1e3 * noise[0]:.3g} to {1e3 * noise[-1]:.3g} mm")
    rows = [
        f"simulated measure -> move cycles: at most {s['cycles']}, noise sigma {sigma} per "
        f"coordinate ({s['noise_source']}), seed {s['seed']}",
        f"tracking: {report['tracking']}: {report['tracking_reason']}",
        "",
        f"{'':<6}{'---- true, before ----':>22}{'measured':>10}{'predicted':>11}"
        f"{'---- true, after ----':>22}",
        f"{'cycle':<6}{'max':>11}{'rms':>11}{'max':>10}{'max':>11}{'max':>11}{'rms':>11}"
        f"  {'within':<7}action  (mm)",
    ]
    for c in report["cycles"]:
        rows.append(
            f"{c['cycle']:<6}{_mm_cell(c['true_max_before'], 11)}"
            f"{_mm_cell(c['true_rms_before'], 11)}{_mm_cell(c['measured_max_before'], 10)}"
            f"{_mm_cell(c['predicted_max_after'], 11)}{_mm_cell(c['true_max_after'], 11)}"
            f"{_mm_cell(c['true_rms_after'], 11)}  "
            f"{'yes' if c['within_tolerance_after'] else 'no':<7}{c['action']}")
    floor, level = report["floor"]["max"], report["noise_level"]
    rows += [
        "",
        f"floor (what the machine cannot correct: reachable != target): {_mm(floor)} mm; "
        f"tolerance {_mm(report['tolerance'])} mm",
        f"noise level a move leaves (fit covariance, RMS over the points): {_mm(level)} mm",
        f"stopped: {report['stop']}",
        f"simulation: {report['message']}",
    ]
    return "\n".join(rows)


def _progress(cycle: Cycle, total: int) -> None:
    """One line per finished cycle on stderr."""
    import numpy as np

    after = (f", true deviation after {1e3 * np.nanmax(cycle.true_after):.4g} mm"
             if cycle.moved else "")
    print(f"cycle {cycle.index}/{total}: measured {1e3 * np.nanmax(cycle.measured_before):.4g} mm"
          f", {cycle.action} ({cycle.seconds:.2f} s){after}", file=sys.stderr, flush=True)


def _simulate(case: Case, args: argparse.Namespace, options: SimulateOptions,
              alignment: Alignment, files: dict[str, Any], stage: Path,
              plots: bool) -> tuple[dict[str, Any], Simulation, list[str]]:
    """Run the cycles and write ``simulate.json``, ``simulate.csv`` and ``convergence.png``."""
    from posture_align.version import version
    from studies.align_simulate import SIMULATE_VERSION, simulate_alignment
    from studies.alignment import read_inputs
    from studies.output import atomic_write_text, write_json
    from studies.provenance import resolved_machine

    nominal, measured, target = read_inputs(case, args.measured, Path(args.case).parent)
    sim = simulate_alignment(case, alignment, nominal, measured, target, options, _progress)
    # the config is case.json's: its files absolute, so it loads back from any folder
    report = {"format": SIMULATE_VERSION, "case": case.name, "version": version(),
              "config": case_file_config(case, args.case), "resolved": resolved_machine(case),
              "files": files, **sim.as_dict()}
    write_json(stage / "simulate.json", report)
    atomic_write_text(stage / "simulate.csv", sim.csv_text())
    names = ["simulate.json", "simulate.csv"]
    if plots:
        from studies.plots_align import plot_convergence

        plot_convergence(stage / "convergence.png", sim,
                         f"{case.name}: convergence of measure -> move cycles")
        names.append("convergence.png")
    return report, sim, names


def run(args: argparse.Namespace) -> int:
    """Align one case's part from its measured points and write the outputs."""
    from posture_align.version import version
    from studies.alignment import ALIGN_VERSION, align_case, resolve_file
    from studies.output import write_json
    from studies.outset import OutputSet
    from studies.provenance import resolved_machine
    from studies.store import check_out_dir

    sim_options = _simulate_options(args)  # a bad --simulate fails before anything else
    check_out_dir(Path(args.out))  # a bad --out fails before any computation
    case = load_case_arg(args.case, motion=False)  # it plans its own motion
    base, cfg = Path(args.case).parent, case.config.align
    alignment = align_case(case, args.measured, base)
    report: dict[str, Any] = {
        "version": version(),
        "format": ALIGN_VERSION,
        "case": case.name,
        # the validated case with every default filled in and its files absolute (case.json):
        # as a case file it reproduces the run from any folder
        "config": case_file_config(case, args.case),
        "resolved": resolved_machine(case),
        "files": {
            "nominal": str(resolve_file(base, cfg.nominal, "align.nominal")),
            "target": None if cfg.target is None else str(resolve_file(base, cfg.target,
                                                                       "align.target")),
            "measured": str(args.measured),
        },
        **alignment.as_dict(),
    }
    out = Path(args.out)
    exit_code = EXIT_OK
    written: list[str] = []
    outputs = OutputSet(out, "align")
    with outputs as stage:
        if not args.no_plan:
            motion, names, exit_code = _plan(case, alignment, stage, not args.no_plots)
            report["motion"] = motion
            written += names
        write_json(stage / "align.json", report)
        write_case_file(stage, case, args.case)
        written += ["align.json", "case.json"]
        if not args.no_plots:
            from studies.plots_align import plot_points

            plot_points(stage / "points.png", alignment, f"{case.name}: point deviations")
            written.append("points.png")
        simulated: Simulation | None = None
        sim_report: dict[str, Any] = {}
        if sim_options is not None:
            sim_report, simulated, names = _simulate(case, args, sim_options, alignment,
                                                     report["files"], stage, not args.no_plots)
            written += names
    print(f"case {case.name}: align, machine {' '.join(alignment.coordinates)} independent")
    for note in alignment.notes:
        print(f"note: {note}")
    print(format_alignment(report))
    planned = report.get("motion")
    if planned is not None:
        line = planned["status"]
        if "duration" in planned:
            line = f"{planned['planner']} plan, duration {planned['duration']:.6g} s: {line}"
        print(f"motion: {line}")
    if simulated is not None:
        print()
        print(format_simulation(sim_report))
    print("wrote " + ", ".join(str(out / n) for n in written))
    if outputs.removed:
        print(f"note: {out}: removed from an earlier run: {', '.join(outputs.removed)}",
              file=sys.stderr)
    if exit_code == EXIT_USAGE:
        print(f"error: motion: {report['motion']['status']}", file=sys.stderr)
        return exit_code
    sim_code = EXIT_OK
    if simulated is not None and not simulated.within_tolerance:
        print(f"infeasible: simulate: {simulated.message()}", file=sys.stderr)
        sim_code = EXIT_INFEASIBLE
    alignment.require_within_tolerance()  # exit 3 naming the stroke, or what remains
    if exit_code != EXIT_OK:
        print(f"infeasible: motion: {report['motion']['status']}", file=sys.stderr)
    return max(exit_code, sim_code)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "align",
        help="measured tracker points -> pose on the machine, reachable target, the move",
        description="Fit the measured laser-tracker points to the nominal ones ([align] "
        "nominal), free (six coordinates, outliers dropped) and on the machine (its "
        "independent coordinates, the rest from the closure); the target pose ([align] target "
        "points or target_pose); the pose the machine can reach closest to it within the "
        "strokes, and the deviation of every point before and after. Then plans the move with "
        "the case's [plan] settings (rest-to-rest, every limit). Writes DIR/align.json, "
        "DIR/case.json (the resolved case, its files absolute: feed it back with the same "
        "--measured to reproduce the run), DIR/points.png and the plan's trajectory.csv, "
        "forces.csv, summary.json and plots. "
        "Exit 2 for bad input, 3 when a point stays beyond [align] tolerance after the move "
        "(a stroke or the machine's mobility; named) or no motion meets the limits, or when "
        "--simulate ends with a point truly beyond it. See docs/align.md.",
    )
    p.add_argument(
        "case", metavar="CASE", help="case file (.toml, .yaml, .json) with an [align] table"
    )
    p.add_argument("--measured", required=True, metavar="MEASURED.csv",
                   help="the tracker's points: columns point, x, y, z (m), optional sigma (m)")
    p.add_argument("--out", default="out", metavar="DIR",
                   help="output directory (created; default: ./out)")
    p.add_argument("--no-plan", action="store_true", help="skip the motion (align.json only)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--simulate", metavar="N", default=None,
                   help="then simulate N measure -> move cycles from the fitted pose: synthetic "
                   "tracker points with noise, the fit, the plan, the machine's own tracking "
                   "(MuJoCo where available); stops at a measurement within tolerance. Writes "
                   "DIR/simulate.json, simulate.csv, convergence.png")
    p.add_argument("--seed", metavar="S", default=None,
                   help="seed of the simulated measurement noise (default: fixed, reproducible)")
    p.add_argument("--noise", metavar="SIGMA", default=None,
                   help="simulated tracker sigma per coordinate, m (default: the measurement's "
                   "sigma column, else [align] sigma)")
    p.add_argument("--tracking", choices=("auto", "mujoco", "ideal"), default=None,
                   help="how the simulated machine moves: auto (MuJoCo where available, "
                   "default), mujoco, or ideal (the planned joint increments exactly)")
    p.add_argument("--all-cycles", action="store_true",
                   help="run all N cycles, also after a measurement within tolerance")
    p.set_defaults(func=run)
