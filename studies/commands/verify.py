"""``posture-align verify``: the model against a MuJoCo simulation and against measured logs."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from studies.commands.common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    infeasible_exit,
    load_case_arg,
    output_provenance,
    output_set,
    write_case_file,
)
from studies.entry import SERVO_MODES
from studies.log_compare import CaseLog, read_case_log


def _format_deviations(summary: dict[str, Any], heading: str) -> list[str]:
    rows = [
        heading,
        f"  {'actuator':<9}{'control':<10}{'max |diff| N':>14}{'max %':>10}{'RMS N':>10}"
        f"{'99 % N':>10}{'at t s':>11}",
    ]
    for name, d in summary["drives"].items():
        pct = "–" if d["max_pct"] is None else f"{d['max_pct']:.4f}"
        rows.append(
            f"  {name:<9}{d['controlled']:<10}{d['max_abs_N']:>14.4f}{pct:>10}"
            f"{d['rms_N']:>10.4f}{d['p99_N']:>10.4f} {_time(d['t_max']):>10}"
        )
    return rows


def _time(t: float) -> str:
    """A time for a table column, s: 6 significant digits, and 0 for round-off (|t| < 1 ns)."""
    return f"{(t if abs(t) >= 1e-9 else 0.0):.6g}"


def _simulate(
    args: argparse.Namespace, case: Any, method: str, out: Path
) -> tuple[dict[str, Any], int]:
    from studies.entry import simulation_options, verify_case
    from studies.output import write_numeric_csv
    from studies.plots_verify import plot_sim_drives, plot_sim_internal_force, plot_tracking
    from verification.verify import simulation_columns

    opt = simulation_options(
        case,
        mode=args.mode,
        servo_stiffness=args.servo_stiffness,
        timestep=args.timestep,
        progress=True,
    )
    # --check-step adds the halved run to what [verify] check_step asks; it never removes it.
    result = verify_case(case, method, opt, check_step=True if args.check_step else None)
    summary = result.summary()
    names, values = simulation_columns(result)
    write_numeric_csv(out / "simulation.csv", names, values)
    if not args.no_plots:
        mode = (
            "all position-controlled"
            if not opt.force_controlled
            else ("force-controlled " + " ".join(opt.force_controlled))
        )
        plot_sim_drives(
            out / "sim_drives.png",
            result.comparison,
            f"MuJoCo against the model ({method}) — {case.name}, {mode}",
            result.compliant_comparison,
            case.limits.drive,
        )
        plot_tracking(
            out / "tracking.png",
            result.comparison,
            f"Platform tracking error in simulation — {case.name}, {mode}",
        )
        plot_sim_internal_force(
            out / "sim_internal_force.png",
            result.comparison,
            case.limits.internal_force,
            result.compliant_comparison,
            f"Internal force of the spherical-joint forces — {case.name}, {mode}",
        )
    sim = summary["simulation"]
    track = summary["model"]["tracking"]
    inner = summary["model"]["internal_force"]
    lines = [
        f"simulated {case.trajectory.t[-1] - case.trajectory.t[0]:.6g} s in "
        f"{sim['wall_time_s']:.2f} s ({sim['steps']} steps of {sim['timestep_s']:.3g} s); "
        f"force-controlled: {' '.join(sim['force_controlled']) or 'none'}",
        *_format_deviations(summary["model"], f"simulation against the model ({method}):"),
        *(
            []
            if summary["dc_with_servo_compliance"] is None
            else _format_deviations(
                summary["dc_with_servo_compliance"],
                "simulation against dc with the servo compliance (1/k_p = "
                f"{1.0 / opt.servo_stiffness:.3g} m/N) in series with the rods:",
            )
        ),
        f"tracking: max {track['max_position_error_mm']:.4g} mm, "
        f"{track['max_angle_error_deg']:.4g}° (design accuracy 0.5 mm, 0.5°: "
        f"{track['accuracy'].upper() if track['accuracy'] != 'within' else 'within'})",
        f"internal force: simulation max {inner['sim_max_N']:.4g} N at t = "
        f"{_time(inner['t_sim_max_s'])} s (99 % of samples within {inner['sim_p99_N']:.4g} N), "
        f"model ({method}) max {inner['model_max_N']:.4g} N at t = "
        f"{_time(inner['t_model_max_s'])} s"
        + (
            ""
            if summary["dc_with_servo_compliance"] is None
            else ", dc with the servo compliance max "
            f"{summary['dc_with_servo_compliance']['internal_force']['model_max_N']:.4g} N"
        ),
    ]
    if result.step_change is not None:
        lines.append(f"step halving: the drives change by at most {result.step_change:.3g} N")
    print("\n".join(lines))
    from studies.limits_check import limits_summary, mark_limits

    model = mark_limits(result.model, case.limits)
    summary["exceeds_limits"] = limits_summary(model, case.limits)
    return summary, infeasible_exit(model, f"simulation setpoints ({method})", case.limits)


def _measured(
    args: argparse.Namespace, case: Any, method: str, out: Path, given: CaseLog
) -> tuple[dict[str, Any], int]:
    import numpy as np

    from studies.log_compare import compare_case_log
    from studies.output import write_numeric_csv

    mcfg, log = given.config, given.log
    model, cmp = compare_case_log(case, given, method)
    summary = cmp.summary()
    from verification.denoise import noise_sigma

    n_log = log.t.size
    summary["denoise"] = {  # what was used, the level resolved, and the noise it estimated
        "wavelet": given.denoise.wavelet,
        "level": given.denoise.resolve_level(n_log, "verify.measured"),
        "rule": given.denoise.rule,
        "mode": given.denoise.mode,
        "noise_sigma_N": dict(
            zip(log.actuators, map(float, noise_sigma(log.drive, given.denoise)), strict=True)
        ),
    }
    from studies.limits_check import limits_summary, log_limits_summary

    summary["exceeds_limits"] = limits_summary(model, case.limits)
    summary["log_exceeds_limits"] = log_beyond = log_limits_summary(cmp, case.limits)
    names = ["t"]
    cols = [cmp.t]
    for a, name in enumerate(cmp.actuators):
        names += [f"raw_{name}", f"denoised_{name}", f"model_{name}"]
        cols += [cmp.raw[:, a], cmp.denoised[:, a], cmp.model[:, a]]
    write_numeric_csv(out / "measured.csv", names, np.column_stack(cols))
    if not args.no_plots:
        from studies.plots_measured import plot_measured

        plot_measured(
            out / "measured.png",
            cmp,
            f"Measured (denoised, {mcfg.wavelet}) against the model ({method}) — {case.name}",
            bounds=case.limits.drive,
        )
    rows = [
        f"measured log {given.path}: {log.t.size} samples, lag {_time(cmp.lag)} s "
        f"({'given' if mcfg.time_offset is not None else 'estimated'}), model {method} "
        "with friction",
        f"  {'actuator':<9}{'max dev N':>12}{'max dev %':>12}{'RMS N':>12}{'99 % N':>12}"
        f"{'at t s':>11}",
    ]
    p99, at = summary["p99_deviation_N"], summary["t_max_deviation_s"]
    for a, name in enumerate(cmp.actuators):
        pct = cmp.max_deviation_pct[a]
        pct_s = "–" if pct is None or not math.isfinite(pct) else f"{pct:.3f}"
        rows.append(
            f"  {name:<9}{cmp.max_deviation[a]:>12.3f}{pct_s:>12}{cmp.rms_deviation[a]:>12.3f}"
            f"{p99[name]:>12.3f} {_time(at[name]):>10}"
        )
    rows += [f"note: {n}" for n in cmp.notes]
    verdict = _acceptance(cmp, mcfg.acceptance_pct)
    if verdict is not None:
        summary["acceptance"] = verdict
        rows.append(verdict["line"])
    if log_beyond["count"]:
        worst = log_beyond["worst"]
        rows.append(
            f"the log leaves the drive bounds at {log_beyond['count']} of {cmp.t.size} samples "
            f"(denoised; first at t = {_time(log_beyond['first_t_s'])} s): worst "
            f"{worst['actuator']} "
            f"{worst['value_N']:.6g} N, {worst['excess_N']:.4g} N beyond its {worst['side']} "
            f"bound {worst['bound_N']:g} N at t = {_time(worst['t_s'])} s"
        )
    print("\n".join(rows))
    code = infeasible_exit(model, f"model for the log ({method})", case.limits)
    failed = log_beyond["count"] or (verdict is not None and verdict["beyond"])
    return summary, code if code != EXIT_OK or not failed else EXIT_INFEASIBLE


def _acceptance(cmp: Any, accept_pct: float | None) -> dict[str, Any] | None:
    """The verdict of ``[verify.measured] acceptance_pct`` on the comparison (None without it).

    Each actuator whose largest deviation has a percentage (it carries a
    share of the load) is within or beyond the accepted percentage of its
    peak model drive; one without (2x, a few N) is not judged.
    """
    if accept_pct is None:
        return None
    within: list[str] = []
    beyond: list[str] = []
    unjudged: list[str] = []
    for a, name in enumerate(cmp.actuators):
        pct = float(cmp.max_deviation_pct[a])
        (unjudged if not math.isfinite(pct) else within if pct <= accept_pct else beyond).append(
            name
        )
    pct_of = dict(zip(cmp.actuators, map(float, cmp.max_deviation_pct), strict=True))
    said = (
        f"beyond the accepted {accept_pct:g} %: "
        + ", ".join(f"{n} {pct_of[n]:.3g} %" for n in beyond)
        if beyond
        else f"within the accepted {accept_pct:g} %"
    )
    if unjudged:
        said += f" ({', '.join(unjudged)} not judged: under 1 % of the largest drive, read in N)"
    return {
        "accept_pct": accept_pct,
        "within": within,
        "beyond": beyond,
        "not_judged": unjudged,
        "line": f"acceptance: the log's largest deviations are {said}",
    }


def _as_run(args: argparse.Namespace, case: Any, method: str) -> Any:
    """The case with the command line's overrides written into its config.

    Its provenance (``verify.json``'s ``config``, ``case.json``) then
    describes the run made: the allocation, the servo modes, k_p, the step,
    the step check and the measured log's file and denoising.
    """
    cfg = case.config
    sim: dict[str, Any] = {}
    if args.mode is not None:
        sim["force_controlled"] = list(SERVO_MODES[args.mode])
    if args.servo_stiffness is not None:
        sim["servo_stiffness"] = args.servo_stiffness
    if args.timestep is not None:
        sim["timestep"] = args.timestep
    if args.check_step:
        sim["check_step"] = True
    log: dict[str, Any] = {}
    if args.measured is not None:
        log["file"] = str(Path(args.measured).resolve())
    if args.wavelet is not None:
        log["wavelet"] = args.wavelet
    if args.level is not None:
        log["level"] = args.level
    verify = cfg.verify.model_copy(
        update={**sim, "measured": cfg.verify.measured.model_copy(update=log)}
    )
    allocation = cfg.allocation.model_copy(update={"method": method})
    return replace(
        case, config=cfg.model_copy(update={"verify": verify, "allocation": allocation})
    )


def run(args: argparse.Namespace) -> int:
    """Verify one case by simulation and/or against a measured log."""
    from allocation import get_allocator
    from studies.output import write_json
    from studies.run import check_case_strokes

    case = load_case_arg(args.case)
    method = args.allocation or case.method
    get_allocator(method)
    check_case_strokes(case)
    measured = args.measured or case.config.verify.measured.file
    if args.measured is None and measured is not None and args.case:
        measured = str(Path(args.case).parent / measured)
    if args.no_simulation and measured is None:
        from posture_align.errors import ConfigError

        raise ConfigError(
            "verify: --no-simulation without --measured (or verify.measured.file) leaves "
            "nothing to verify"
        )
    # Read the log first: a mistake in it must not wait for the simulation.
    given = (
        None
        if measured is None
        else read_case_log(case, measured, wavelet=args.wavelet, level=args.level)
    )
    out = Path(args.out)
    with output_set(out, "verify") as stage:
        report: dict[str, Any] = {"case": case.name, "allocation": method}
        code = EXIT_OK
        if not args.no_simulation:
            report["simulation"], code = _simulate(args, case, method, stage)
        if given is not None:
            report["measured"], measured_code = _measured(args, case, method, stage, given)
            code = max(code, measured_code)
        ran = _as_run(args, case, method)
        report.update(output_provenance(ran, args.case))
        write_json(stage / "verify.json", report)
        write_case_file(stage, ran, args.case)
    beside = "the CSV files" if args.no_plots else "the CSV files and plots"
    print(f"wrote {out}/verify.json, {out}/case.json and {beside} beside it")
    return code


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "verify",
        help="check the model against a MuJoCo simulation and measured logs",
        description="Simulate the case's trajectory in MuJoCo (compliant rods, PD servos on "
        "the position-controlled axes, the allocation's setpoints on the force-controlled "
        "ones) and compare the simulated drives, tracking and internal force with the "
        "model, as the paper's Fig. 5 does; and/or compare a measured drive-force or "
        "motor-current log, wavelet-denoised and aligned in time, with the model. Writes "
        "DIR/verify.json, DIR/case.json (the resolved case), DIR/simulation.csv, "
        "DIR/measured.csv and plots. Friction is "
        "left out of the simulation and of the model it is compared with; the measured "
        "log is compared with the full model. See docs/verify.md.",
    )
    p.add_argument(
        "case",
        nargs="?",
        metavar="CASE",
        help="case file, or a shipped example's name; default: the paper case",
    )
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    p.add_argument(
        "--allocation",
        default=None,
        metavar="NAME",
        help="allocation compared and set on the force-controlled axes (default: the case's)",
    )
    p.add_argument(
        "--mode",
        choices=sorted(SERVO_MODES),
        default=None,
        help="paper: 2x and 4z force-controlled, the other actuators position-controlled "
        "(the paper's machine: 1z 2z 3z); position: every actuator position-controlled "
        "(default: verify.force_controlled, whose own default is paper on the paper's five "
        "actuators and position on any other machine)",
    )
    p.add_argument(
        "--servo-stiffness",
        type=float,
        default=None,
        metavar="N_PER_M",
        help="k_p of the position loops (default verify.servo_stiffness = 1e9 N/m)",
    )
    p.add_argument(
        "--timestep", type=float, default=None, metavar="S", help="integration step (default auto)"
    )
    p.add_argument(
        "--check-step",
        action="store_true",
        help="run again at half the step and report how much the drives change",
    )
    p.add_argument(
        "--measured",
        default=None,
        metavar="LOG.csv",
        help="measured log of drive forces (or currents, see verify.measured)",
    )
    p.add_argument("--wavelet", default=None, help="override verify.measured.wavelet")
    p.add_argument("--level", type=int, default=None, help="override verify.measured.level")
    p.add_argument("--no-simulation", action="store_true", help="only compare the measured log")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.set_defaults(func=run)
