"""``posture-align inverse-dynamics``: forces along a trajectory."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from studies.commands.common import (
    METHOD_NAMES,
    infeasible_exit,
    load_case_arg,
    output_provenance,
    output_set,
    write_case_file,
)


def run(args: argparse.Namespace) -> int:
    """Run the inverse dynamics of one case and write its outputs."""
    from studies.entry import with_method
    from studies.output import write_forces_csv, write_json
    from studies.plots import plot_drives
    from studies.run import run_inverse_dynamics
    from studies.summary import format_table, machine_facts, summarize
    from studies.wording import count

    case = load_case_arg(args.case)
    if args.method:
        case = with_method(case, args.method)
    out = Path(args.out)
    with output_set(out, "inverse-dynamics") as stage:
        start = time.perf_counter()
        result = run_inverse_dynamics(case)
        seconds = time.perf_counter() - start
        summary = summarize(result, seconds, case.limits)
        summary["case"] = case.name
        summary["machine"] = machine_facts(case.mechanism)
        summary.update(output_provenance(case, args.case))
        write_forces_csv(stage / "forces.csv", result)
        write_json(stage / "summary.json", summary)
        write_case_file(stage, case, args.case)
        if not args.no_plots:
            title = f"Driving forces — {case.name} ({case.method})"
            plot_drives(stage / "drives.png", result, title, case.limits)
    print(f"case {case.name}: {result.n} samples, allocation {case.method}")
    print(format_table(summary))
    print(
        f"wrote {out / 'forces.csv'}, {out / 'summary.json'}, {out / 'case.json'}"
        + ("" if args.no_plots else f", {out / 'drives.png'}")
    )
    if summary["friction_not_converged"]:
        print(
            "warning: friction did not converge at "
            f"{count(summary['friction_not_converged'], 'sample')} "
            f"(first at t = {summary['friction_not_converged_times'][0]:.6g} s)",
            file=sys.stderr,
        )
    return infeasible_exit(result)  # its table above gives the worst excess


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "inverse-dynamics",
        help="driving, joint and internal forces along a trajectory",
        description="Compute spherical-joint forces, driving forces of the actuators, "
        "friction, internal force and the equilibrium residual at every sample "
        "of a case's trajectory. Writes DIR/forces.csv (one row per sample, SI "
        "units), DIR/summary.json, DIR/case.json (the resolved case: feed it back to "
        "reproduce the run) and DIR/drives.png, and prints a summary. "
        "Without CASE it runs the built-in paper case (Eq. 69, t in [0, 20] s).",
    )
    p.add_argument(
        "case",
        nargs="?",
        metavar="CASE",
        help="case file (.toml, .yaml, .json), or a shipped example's name (3ppps); default: "
        "the "
        "built-in paper case",
    )
    p.add_argument(
        "--out", default="out", metavar="DIR", help="output directory (created; default: ./out)"
    )
    p.add_argument(
        "--method",
        default=None,
        metavar="NAME",
        help="override [allocation] method: one of " + ", ".join(METHOD_NAMES)
        + " (polygon only for a redundancy of 2; polygon:RULE names its rule)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    p.set_defaults(func=run)
