"""``posture-align study``: batch studies from a config file, resumable, local or on Dask."""

from __future__ import annotations

import argparse
import os
import sys
import time
from importlib import resources
from pathlib import Path

from posture_align.errors import ConfigError
from studies.commands.common import EXIT_FAILURE, EXIT_INFEASIBLE, EXIT_OK


def example_path(name: str) -> Path | None:
    """The shipped example study called ``name`` (``studies/examples/study_<name>.toml``)."""
    path = Path(str(resources.files("studies") / "examples" / f"study_{name}.toml"))
    return path if path.is_file() else None


def examples() -> list[str]:
    """Names of the shipped example studies."""
    folder = Path(str(resources.files("studies") / "examples"))
    return sorted(p.stem.removeprefix("study_") for p in folder.glob("study_*.toml"))


def resolve(arg: str) -> Path:
    """A study file path, or the name of a shipped example."""
    path = Path(arg)
    if path.is_file():
        return path
    example = example_path(arg)
    if example is not None:
        return example
    raise ConfigError(
        f"{arg}: no such study file, and no example of that name "
        f"(examples: {', '.join(examples())})"
    )


def run(args: argparse.Namespace) -> int:
    """Expand, validate, run (or resume) the study, then write summary.csv and report.html."""
    from studies.executor import execute
    from studies.report import render
    from studies.store import StudyStore, summary_columns
    from studies.study_extras import extra_report_html
    from studies.sweep import load_study

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers: expected at least 1, got {args.workers}")
    study = load_study(resolve(args.study))
    out = Path(args.out)
    workers = args.workers or os.cpu_count() or 1
    start = time.perf_counter()
    print(
        f"study {study.name}: {len(study.cases)} cases × {len(study.analyses)} analyses, "
        f"{workers} workers" + (f", Dask scheduler {args.scheduler}" if args.scheduler else "")
    )
    try:
        ran, skipped = execute(study, out, workers, args.scheduler, progress=not args.no_progress)
    except KeyboardInterrupt:
        store = StudyStore(out)
        done = sum(store.done(c.case_id) for c in study.cases)
        print(
            f"interrupted: {done} of {len(study.cases)} cases are saved in {out}; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    seconds = time.perf_counter() - start
    store = StudyStore(out)
    rows = [row for c in study.cases for row in store.read_rows(c.case_id)]
    columns = summary_columns(rows, study.paths)
    store.write_summary(rows, study.paths)
    from studies.output import atomic_write_text

    atomic_write_text(
        out / "report.html",
        render(
            study.name,
            rows,
            columns,
            study.paths,
            study.source,
            seconds,
            extra_report_html(study, rows),
        ),
    )
    failed = [r for r in rows if r["status"] == "failed"]
    infeasible = [r for r in rows if r["status"] == "infeasible"]
    print(
        f"{ran} cases run, {skipped} already done; {len(rows)} rows, "
        f"{len(failed)} failed, {len(infeasible)} infeasible; {seconds:.1f} s"
    )
    print(f"wrote {out / 'summary.csv'}, {out / 'report.html'}")
    for r in failed[:5]:
        print(f"failed: {r['case']} {r['analysis']} {r['method']}: {r['error']}", file=sys.stderr)
    if failed:
        return EXIT_FAILURE
    return EXIT_INFEASIBLE if infeasible else EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    """Add the command to the ``posture-align`` parser."""
    p = sub.add_parser(
        "study",
        help="batch study: sweeps, analyses, resumable, local or Dask",
        description="Run a study: a base case, analyses (inverse-dynamics, compare, plan) and "
        "a sweep over dotted config paths (grid or zip). Each case's results are written "
        "when it finishes (Parquet time series and its summary rows); rerunning the same "
        "command resumes an interrupted study. Writes DIR/summary.csv and DIR/report.html. "
        "STUDY is a file or the name of a shipped example "
        "(studies/examples/study_<name>.toml). Exit 0 when every case succeeded, 3 when "
        "some were infeasible, 1 when some failed, 2 for a bad study file.",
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
        help="worker processes (default: all cores)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS|local",
        help="run on Dask: 'local' starts a LocalCluster, an address connects",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
