"""``posture-align study``: batch studies from a config file, resumable, local or on Dask."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from studies.commands.common import EXIT_FAILURE, EXIT_INFEASIBLE, EXIT_OK, EXIT_USAGE
from studies.wording import count


def run(args: argparse.Namespace) -> int:
    """Expand, validate, run (or resume) the study, then write summary.csv and report.html."""
    from studies.dask_run import (
        CONNECT_TIMEOUT,
        SchedulerLost,
        WorkersLost,
        check_connect_timeout,
    )
    from studies.entry import resolve_study, run_study
    from studies.executor import check_batch, check_scheduler, worker_count
    from studies.interrupt import exit_code
    from studies.store import StudyStore, check_out_dir, retry_count
    from studies.sweep import load_study

    workers, warning = worker_count(args.workers)
    remote = args.scheduler is not None and args.scheduler != "local"
    if remote and args.workers is not None:  # the cluster's own workers run it
        print(
            f"warning: --workers {args.workers}: ignored with --scheduler ADDRESS (the "
            "scheduler's own workers run the cases)",
            file=sys.stderr,
        )
    elif warning:
        print(f"warning: {warning}", file=sys.stderr)
    if args.connect_timeout is not None:
        check_connect_timeout(args.connect_timeout)
        if args.scheduler is None or args.scheduler == "local":
            print(
                f"warning: --connect-timeout {args.connect_timeout:g}: ignored without "
                "--scheduler ADDRESS (it is how long to wait for a scheduler at an address)",
                file=sys.stderr,
            )
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    check_batch(args.batch)
    check_out_dir(args.out)
    out = Path(args.out)
    checking = _Checking(not args.no_progress)
    try:
        study = load_study(resolve_study(args.study), checking)
    finally:  # stopped early (too many invalid cases, an error): no count left on the line
        checking.clear()
    if args.scheduler is None or args.scheduler == "local":
        where = count(workers, "worker") + (", Dask LocalCluster" if args.scheduler else "")
    else:  # the cluster's own workers, whatever --workers says
        where = f"on the workers of the Dask scheduler at {args.scheduler}"
    print(
        f"study {study.name}: {count(len(study.cases), 'case')} × "
        f"{count(len(study.analyses), 'analysis', 'analyses')}, {where}"
    )

    def saved() -> str:
        store = StudyStore(out)
        done = sum(store.done(c.case_id) for c in study.cases)
        return f"{done} of {len(study.cases)} cases are saved in {out}"

    try:
        outcome = run_study(
            study,
            out,
            workers,
            args.scheduler,
            progress=not args.no_progress,
            connect_timeout=CONNECT_TIMEOUT
            if args.connect_timeout is None
            else args.connect_timeout,
            batch=args.batch,
        )
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (studies.interrupt)
        print(f"interrupted: {saved()}; run the same command again to resume", file=sys.stderr)
        return exit_code()
    except SchedulerLost as exc:
        print(
            f"error: {exc}; {saved()}; run the same command again, with the scheduler back, "
            "to resume",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    except WorkersLost as exc:  # as a scheduler without workers at the start: exit 2
        print(
            f"error: {exc}; {saved()}; start workers with `dask worker {args.scheduler}`, "
            "then run the same command again to resume",
            file=sys.stderr,
        )
        return EXIT_USAGE
    failed, infeasible = outcome.failed, outcome.infeasible
    print(
        f"{count(outcome.ran, 'case')} run, {outcome.skipped} already done; "
        f"{count(len(outcome.rows), 'row')}, "
        f"{len(failed)} failed, {len(infeasible)} infeasible; {outcome.seconds:.1f} s"
    )
    print(f"wrote {out / 'summary.csv'}, {out / 'report.html'}")
    for r in failed[:5]:
        print(f"failed: {r['case']} {r['analysis']} {r['method']}: {r['error']}", file=sys.stderr)
    retry = retry_count(out, [c.case_id for c in study.cases])
    if retry:
        print(
            f"{retry} cases failed for a transient reason (I/O, memory, a dead worker); "
            "run the same command again to compute them",
            file=sys.stderr,
        )
    if failed:
        return EXIT_FAILURE
    if infeasible:  # a tolerance study's usual finding: said, so a script can tell it apart
        print(
            f"note: exit {EXIT_INFEASIBLE}: {count(len(infeasible), 'row')} beyond a limit or "
            "infeasible — the study's finding, not an error (report.html says which and how "
            f"likely); exit {EXIT_OK} only when every row holds every limit",
            file=sys.stderr,
        )
    return EXIT_INFEASIBLE if infeasible else EXIT_OK


class _Checking:
    """What a study's loading is doing: its case count first, then the cases checked.

    The count of cases checked is shown on a terminal only, on one line of
    stderr overwritten as it goes and cleared at the end.
    """

    def __init__(self, progress: bool) -> None:
        self.progress = progress and sys.stderr.isatty()
        self.shown = False

    def __call__(self, name: str, checked: int, cases: int) -> None:
        if checked == 0:
            print(f"study {name}: expanding and checking {count(cases, 'case')} …", flush=True)
        elif self.progress and checked < cases:
            print(f"\r  checked {checked} of {cases} cases", end="", file=sys.stderr, flush=True)
            self.shown = True
        else:
            self.clear()

    def clear(self) -> None:
        """Clear the count from its line, if one is shown."""
        if self.shown:
            print("\r" + " " * 40 + "\r", end="", file=sys.stderr, flush=True)
            self.shown = False


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "study",
        help="batch study: sweeps, analyses, resumable, local or Dask",
        description="Run a study: a base case, analyses (inverse-dynamics, compare, plan) and "
        "a sweep over dotted config paths (grid or zip, or drawn from distributions: random, "
        "sobol, lhs). Results are written in batches "
        "of finished cases to one Parquet dataset, DIR/results/ (metrics, configuration and "
        "the time series [study] series keeps: all, none or a list of names and glob "
        "patterns; partitioned by analysis and method); rerunning the same command "
        "resumes an interrupted study. Writes DIR/summary.csv and DIR/report.html. "
        "STUDY is a file or the name of a shipped example "
        "(studies/examples/study_<name>.toml). Exit 0 when every case succeeded, 3 when "
        "some were infeasible, 1 when some failed, 2 for a bad study file, an --out that is "
        "not a writable folder, an unreachable scheduler or one left without workers for "
        "--connect-timeout seconds; 130 on Ctrl-C, 143 on SIGTERM.",
    )
    p.add_argument("study", metavar="STUDY", help="study file (.toml/.yaml) or example name")
    p.add_argument(
        "--out", default="out/study", metavar="DIR", help="results directory (default ./out/study)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes (default and at most: the available cores)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS|local",
        help="run on Dask: 'local' starts a LocalCluster, an address connects",
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="how long to wait for a Dask scheduler at an address, and for a worker when it "
        "has none, at the start or after losing them all (default 10; only with "
        "--scheduler ADDRESS)",
    )
    p.add_argument(
        "--batch",
        type=int,
        default=None,
        metavar="N",
        help="cases per worker task and per file of the results dataset (default: chosen "
        "from the measured time per case, about 2 s of work per task)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
