"""``posture-align compare``: allocation strategies side by side on one case."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from studies.commands.common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    METHOD_NAMES,
    load_case_arg,
    output_provenance,
    output_set,
    write_case_file,
)

DEFAULT_METHODS = "dc,mp,qp,minmax,polygon"


def run(args: argparse.Namespace) -> int:
    """Run every method, write the table and the plots, print the table."""
    import sys

    from studies.compare import format_comparison, metrics, parse_methods, run_methods
    from studies.output import atomic_write_text, write_forces_csv, write_json
    from studies.wording import count

    case = load_case_arg(args.case)
    spec = args.methods
    if spec == DEFAULT_METHODS and case.mechanism.redundancy != 2:
        # polygon is the exact r = 2 method: the default list leaves it out elsewhere
        spec = ",".join(m for m in DEFAULT_METHODS.split(",") if m != "polygon")
        print(
            f"note: polygon needs redundancy 2 (this machine has {case.mechanism.redundancy}); "
            f"comparing {spec}",
            file=sys.stderr,
        )
    methods = parse_methods(spec)
    redundancy = case.mechanism.redundancy
    if redundancy != 2 and any(method == "polygon" for _, method, _ in methods):
        from posture_align.errors import ConfigError

        raise ConfigError(
            f"--methods: polygon needs a redundancy m - 6 = 2 (its feasible set is a polygon); "
            f"this machine has r = {redundancy}; expected methods that take any r, such as "
            "dc,mp,qp,minmax"
        )
    if args.at is not None and not case.trajectory.t[0] <= args.at <= case.trajectory.t[-1]:
        from posture_align.errors import ConfigError

        raise ConfigError(
            f"--at: t = {args.at:g} s is outside the trajectory "
            f"[{case.trajectory.t[0]:g}, {case.trajectory.t[-1]:g}] s"
        )
    out = Path(args.out)
    with output_set(out, "compare") as stage:
        runs = run_methods(case, methods)
        rows = [metrics(r, case) for r in runs]
        cols = list(rows[0])
        text = (
            ",".join(cols)
            + "\n"
            + "".join(
                ",".join(str(row[c]) if isinstance(row[c], str) else repr(row[c]) for c in cols)
                + "\n"
                for row in rows
            )
        )
        atomic_write_text(stage / "comparison.csv", text)
        write_json(
            stage / "comparison.json",
            {
                "case": case.name,
                "methods": [r.label for r in runs],
                **output_provenance(case, args.case),
            },
        )
        write_case_file(stage, case, args.case)
        for r in runs:
            write_forces_csv(stage / f"forces_{r.label.replace(':', '-')}.csv", r.result)
        print(f"case {case.name}: {case.trajectory.n} samples, methods {spec}")
        print(f"machine: {case.mechanism.mobility()}")
        print(format_comparison(rows))
        written = [out / "comparison.csv", out / "comparison.json", out / "case.json"]
        if not args.no_plots:
            from studies.plots_compare import (
                plot_drives_overlay,
                plot_internal_force,
                plot_polygon,
                polygon_sample,
            )

            plot_drives_overlay(stage / "drives.png", runs, case.limits.drive)
            plot_internal_force(stage / "internal_force.png", runs, case.limits.internal_force)
            written += [out / "drives.png", out / "internal_force.png"]
            if case.mechanism.redundancy != 2:  # the feasible set of λ is not planar
                from studies.plots_compare import plot_margins

                plot_margins(
                    stage / "margins.png", runs, case.limits.drive, case.limits.internal_force
                )
                written.append(out / "margins.png")
            else:
                at = args.at if args.at is not None else _busiest_time(runs)
                plot_polygon(
                    stage / "polygon.png", runs, at, case.limits.drive, case.limits.internal_force
                )
                written.append(out / "polygon.png")
                t_drawn = runs[0].result.t[polygon_sample(runs, at)]
                print(f"feasible polygon drawn at t = {t_drawn:.6g} s")
        print("wrote " + ", ".join(str(p) for p in written) + f" and forces_<method>.csv in {out}")
    bad = [row for row in rows if row["infeasible_samples"]]
    for row in bad:
        print(
            f"infeasible: {row['method']}: {count(row['infeasible_samples'], 'sample')} "
            "could not be allocated within the limits (status column of its forces CSV)",
            file=sys.stderr,
        )
    beyond = [row for row in rows if row["exceeds_limits_samples"]]
    for row in beyond:
        print(
            f"exceeds limits: {row['method']}: {count(row['exceeds_limits_samples'], 'sample')} "
            "beyond the [limits] (drives or internal force; status column of its forces CSV)",
            file=sys.stderr,
        )
    return EXIT_INFEASIBLE if bad or beyond else EXIT_OK


def _busiest_time(runs: list[Any]) -> float:
    """The time of the largest drive magnitude over all methods (default for --at)."""
    import numpy as np

    best = max(runs, key=lambda r: float(np.abs(r.result.drive).max()))
    k = int(np.argmax(np.abs(best.result.drive).max(axis=1)))
    return float(best.result.t[k])


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "compare",
        help="allocation strategies side by side on one case",
        description="Run the case's inverse dynamics once per allocation method and compare "
        "them: peak and RMS |drive| per actuator, peak internal force, peak rod lateral "
        "force, max residual, max bound violation, infeasible samples, time per sample. "
        "Writes DIR/comparison.csv, DIR/comparison.json, DIR/case.json (the resolved case), "
        "DIR/forces_<method>.csv, and the plots DIR/drives.png, "
        "DIR/internal_force.png and DIR/polygon.png (the feasible set of the redundancy "
        "parameters at one sample, with each method's choice; margins.png instead when "
        "r is not 2). Exit 3 if any method leaves samples infeasible or beyond the [limits].",
    )
    p.add_argument(
        "case",
        nargs="?",
        metavar="CASE",
        help="case file, or a shipped example's name (tight); default: the built-in paper case",
    )
    p.add_argument(
        "--methods",
        default=DEFAULT_METHODS,
        metavar="LIST",
        help="comma-separated methods of " + ", ".join(METHOD_NAMES) + ", polygon:RULE for "
        f"a polygon rule (default: {DEFAULT_METHODS})",
    )
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    p.add_argument(
        "--at",
        type=float,
        default=None,
        metavar="T",
        help="time (s) of the polygon plot; default: where the largest drive occurs",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.set_defaults(func=run)
