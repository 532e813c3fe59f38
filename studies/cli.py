"""The ``posture-align`` command line.

Exit codes: 0 success, 2 bad input (configuration, file, expression, stroke),
3 an infeasible problem, 1 an unexpected failure.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from dynamics.errors import ConfigError, InfeasibleError, PostureAlignError

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INFEASIBLE = 0, 1, 2, 3
log = logging.getLogger("posture_align")


def builtin_case_path() -> Path:
    """The built-in paper case shipped with the package."""
    return Path(str(resources.files("studies") / "examples" / "paper.toml"))


def _load(case: str | None) -> object:
    from studies.case import build_case
    from studies.config import load_case

    path = Path(case) if case else builtin_case_path()
    cfg = load_case(path)
    return build_case(cfg, base_dir=path.parent, name=path.stem)


def cmd_inverse_dynamics(args: argparse.Namespace) -> int:
    """Run the inverse dynamics of one case and write its outputs."""
    from studies.case import Case
    from studies.output import write_forces_csv, write_json
    from studies.plots import plot_drives
    from studies.run import run_inverse_dynamics
    from studies.summary import format_table, summarize

    case = _load(args.case)
    assert isinstance(case, Case)  # for mypy: _load returns a Case
    if args.method:
        from allocation import get_allocator

        get_allocator(args.method)
        from dataclasses import replace

        case = replace(case, method=args.method)
    out = Path(args.out)
    start = time.perf_counter()
    result = run_inverse_dynamics(case)
    seconds = time.perf_counter() - start
    summary = summarize(result, seconds)
    summary["case"] = case.name
    write_forces_csv(out / "forces.csv", result)
    write_json(out / "summary.json", summary)
    if not args.no_plots:
        plot_drives(out / "drives.png", result, f"Driving forces — {case.name} ({case.method})")
    print(f"case {case.name}: {result.n} samples, allocation {case.method}")
    print(format_table(summary))
    print(
        f"wrote {out / 'forces.csv'}, {out / 'summary.json'}"
        + ("" if args.no_plots else f", {out / 'drives.png'}")
    )
    if summary["friction_not_converged"]:
        print(
            f"warning: friction did not converge at {summary['friction_not_converged']} "
            f"samples (first at t = {summary['friction_not_converged_times'][0]:.6g} s)",
            file=sys.stderr,
        )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command."""
    parser = argparse.ArgumentParser(
        prog="posture-align",
        description="Inverse dynamics and force allocation of redundantly actuated posture "
        "alignment mechanisms (PS-PPS-2PPPS preset 'wang2023').",
        epilog="Exit codes: 0 ok, 2 bad input, 3 infeasible. Config reference: docs/config.md.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser(
        "inverse-dynamics",
        help="driving, joint and internal forces along a trajectory",
        description="Compute spherical-joint forces, driving forces of the 5 actuators, "
        "friction, internal force and the equilibrium residual at every sample "
        "of a case's trajectory. Writes DIR/forces.csv (one row per sample, SI "
        "units), DIR/summary.json and DIR/drives.png, and prints a summary. "
        "Without CASE it runs the built-in paper case (Eq. 69, t in [0, 20] s).",
    )
    p.add_argument(
        "case",
        nargs="?",
        metavar="CASE",
        help="case file (.toml, .yaml); default: the built-in paper case",
    )
    p.add_argument(
        "--out", default="out", metavar="DIR", help="output directory (created; default: ./out)"
    )
    p.add_argument(
        "--method",
        default=None,
        metavar="NAME",
        help="override [allocation] method (mp, wpinv, dc, dc-full)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    p.set_defaults(func=cmd_inverse_dynamics)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except InfeasibleError as exc:
        print(f"infeasible: {exc}", file=sys.stderr)
        return EXIT_INFEASIBLE
    except PostureAlignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
