"""Parallel speed-up of a study: inverse-dynamics cases on 2 workers against 1, and at scale.

Run:  python benchmarks/study_scaling.py [--cases 200] [--samples 2001] [--workers 1,2]
                                         [--executors processes,dask,dask-threads]
                                         [--batch N] [--repeat 1] [--ceiling]
                                         [--series all|none|t,drive_*,...]
      python benchmarks/study_scaling.py --large 10000 [--workers 2]
      python benchmarks/study_scaling.py --profile-batch 20 [--series none|all|t,drive_*,...]

Each case is the paper's motion (``--samples`` samples) with a different
platform mass, dc and mp. For each executor and worker count it prints the
cases per second, the compute per case (the rows' own seconds: the inverse
dynamics and metrics of both methods) and the overhead per case, split into
the part inside the worker tasks (building the case, writing the batch's
Parquet files) and the rest (process start-up, scheduling, the ledger, the
tail where workers wait), all as worker-seconds per case; and the peak
resident memory of each worker. Then the same in processor time per case:
the analyses (the task thread's CPU in the cases, less building the case),
building the case (validated and built in this process, warm: a lower
bound of its cost in a worker between two cases), writing the batch's
files, the workers' other threads while a task ran (a Dask worker's event
loop and heartbeats) and this process (start-up, scheduling, the ledger);
the overhead is all but the analyses. ``processes``: the local process pool
(one process per worker); ``dask``: a Dask ``LocalCluster``, one process per
worker with one thread; ``dask-threads``: one Dask worker process with one
thread per worker (the GIL shared), reached through its scheduler address.

``--profile-batch N`` runs batches of N cases in this process as a worker
does (``studies.batch.run_batch``, after a warm-up batch) and splits their
thread's CPU per case by function: the inverse dynamics (with the case's
kinematics and Newton–Euler set-up, computed once for its methods), building the case,
the batch's Arrow table, the Parquet write, the metrics, the forces matrix
(whole, or the columns ``--series`` keeps), the status texts, validating
the case and the rest (the series, the configuration JSON, the rows); the
overhead is all but the inverse dynamics. It prints the batch files' size
on disk per case too. It needs no free core and holds under load better
than the runs above.

``--series`` sets the study's ``[study] series`` (default ``all``: every
time series stored; ``none``; or comma-separated column names and glob
patterns, e.g. ``t,drive_*,f_int,status``), for every mode.

``--ceiling`` adds to each round (with ``--workers`` holding 1 and 2)
what the machine itself gives this work on 2 processes against 1 at that
moment: the workers' own job (``studies.batch.run_batch`` in batches of
``--batch`` or 50 cases, files written; no pool, scheduler or ledger) run
bare on every other case of the study, in one process and then dealt to two
processes started together; the rate is the cases over the time from their
common start to the last one's end, and each process's first batch, with
its first calls, is timed as a study worker's first task is. Rounds
alternate their order (odd rounds run the bare job first and 2 workers
before 1), so that a drift of the machine falls on both sides; the medians
over ``--repeat`` rounds are printed. The bare ratio is not a bound (the
machine drifts within a round), but over rounds the study's ratio against
it is what the study machinery — pool or Dask, batching, scheduling, the
ledger — is answerable for.

``--large N`` runs one study of N cases on the largest worker count with the
default executor and prints its rate, the time 10^4 cases take at that rate,
the peak memory per worker and the dataset's size on disk.

The machine's load average is printed with every figure: other processes on
the same cores take their share, and the speed-up cannot exceed the cores
that are free.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

from studies.executor import RunStats, execute
from studies.sweep import load_study

STUDY = """
[study]
name = "scaling"
{series}[base.trajectory]
kind = "paper"
time = {{ start = 0.0, stop = 20.0, step = {step} }}
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "mp"]
[sweep]
"mechanism.platform.mass" = {masses}
"""


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def series_line(series: str) -> str:
    """The ``[study] series`` line of ``--series`` (none for the default ``all``)."""
    import json

    if series == "all":
        return ""
    value = series if series == "none" else [p.strip() for p in series.split(",") if p.strip()]
    return f"series = {json.dumps(value)}\n"


def study_file(tmp: Path, cases: int, samples: int, series: str = "all") -> Path:
    masses = [400.0 + 400.0 * k / max(cases, 1) for k in range(cases)]
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / f"study-{cases}.toml"
    path.write_text(
        STUDY.format(step=20.0 / (samples - 1), masses=masses, series=series_line(series))
    )
    return path


def run(study, out: Path, workers: int, executor: str, batch: int | None) -> tuple:
    stats = RunStats()
    cluster = None
    scheduler = None
    usage = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()  # a cluster's start-up counts
    if executor == "dask":
        scheduler = "local"
    elif executor == "dask-threads":
        from dask.distributed import LocalCluster

        cluster = LocalCluster(
            n_workers=1,
            threads_per_worker=workers,
            processes=True,
            protocol="tcp://",
            dashboard_address=None,
        )
        scheduler = cluster.scheduler_address
    try:
        execute(study, out, workers, scheduler, progress=False, batch=batch, stats=stats)
    finally:
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    client, workers_cpu = (
        a.ru_utime + a.ru_stime - (b.ru_utime + b.ru_stime)
        for a, b in zip(after, usage, strict=True)
    )
    return wall, stats, client, workers_cpu


def report(
    label: str,
    cases: int,
    wall: float,
    workers: int,
    stats: RunStats,
    client_cpu: float,
    workers_cpu: float,
    build_ms: float,
) -> tuple[float, float]:
    """Print a run's figures; returns its cases per second, and after its start-up."""
    compute = stats.compute / cases
    inside = (stats.task_seconds - stats.compute) / cases
    outside = (wall * workers - stats.task_seconds) / cases
    rss = ", ".join(f"{v / 2**20:.0f}" for v in sorted(stats.peak_rss.values()))
    sizes = sorted(stats.batch_sizes)
    start_up = (
        stats.first_start - stats.opened
        if stats.first_start is not None and stats.opened is not None
        else 0.0
    )
    print(
        f"{label}: {cases / wall:.2f} cases/s ({wall:.1f} s for {cases}); compute "
        f"{compute * 1e3:.1f} ms/case; overhead {(inside + outside) * 1e3:.1f} ms/case "
        f"({100 * (inside + outside) / compute:.0f} % of compute: {inside * 1e3:.1f} in the "
        f"tasks, {outside * 1e3:.1f} start-up/scheduling/tail); {stats.tasks} tasks of "
        f"{sizes[0]}-{sizes[-1]} cases; peak RSS per worker {rss} MiB; {load()}",
        flush=True,
    )
    print(
        f"    start-up {start_up:.2f} s (until a worker began the first task: the pool or "
        f"cluster, the workers' imports); {cases / max(wall - start_up, 1e-9):.2f} cases/s "
        "after it",
        flush=True,
    )
    # processor time: what the study costs whatever else runs on the cores
    per = 1e3 / cases
    case_cpu = stats.cases_cpu * per - build_ms
    files = (stats.thread_cpu - stats.cases_cpu) * per
    others = (stats.task_cpu - stats.thread_cpu) * per
    all_workers = workers_cpu * per
    client = client_cpu * per
    overhead = build_ms + files + others + client
    print(
        f"    CPU per case: {case_cpu:.1f} ms computing the analyses, {build_ms:.1f} ms "
        f"building the case (timed in this process), {files:.1f} ms writing the batch's "
        f"files, {others:.1f} ms in the workers' other threads while tasks ran (Dask's "
        f"event loop), {client:.1f} ms in this process (start-up, scheduling, ledger, "
        f"progress); overhead {overhead:.1f} ms = {overhead / case_cpu * 100:.1f} % of the "
        f"computing ({(overhead - build_ms) / case_cpu * 100:.1f} % without building); "
        f"{all_workers:.1f} ms in all worker processes (their start-up included, known once "
        "they exit)",
        flush=True,
    )
    return cases / wall, cases / max(wall - start_up, 1e-9)


def build_cpu(study, count: int = 20) -> float:
    """CPU per case of validating and building a case as a worker does, ms (timed here)."""
    from studies.case import build_case
    from studies.config import validate_case

    specs = study.cases[: max(1, count)]
    build_case(validate_case(specs[0].data, specs[0].case_id), study.base_dir)  # imports
    start = time.process_time()
    for spec in specs:
        build_case(validate_case(spec.data, spec.case_id), study.base_dir, name=spec.case_id)
    return (time.process_time() - start) * 1e3 / len(specs)


def bare_worker(study_path: str, which: slice, n: int, barrier, queue) -> None:
    """The workers' job alone: the study's cases ``which``, in batches of ``n``.

    Runs in a process of its own (spawned): loads the study and imports what
    a study worker imports before its first task (``warm_up``), waits at
    ``barrier`` with the others, then runs the batches — the first one with
    its first calls, as a study worker's first task is — and puts (start,
    end: ``time.monotonic``, which every process shares; process CPU s;
    cases) on ``queue``.
    """
    import studies.batch as batch_module
    from studies.executor import payloads, task_common
    from studies.store import StudyStore

    study = load_study(Path(study_path))
    root = Path(tempfile.mkdtemp(prefix="bare-", dir=Path(study_path).parent))
    try:
        StudyStore(root).open(study.name, study.digest, len(study.cases), series=study.series)
        items = payloads(study, root)[which]
        common = task_common(study, root)
        batch_module.warm_up()
        barrier.wait(timeout=600)
        start, cpu = time.monotonic(), time.process_time()
        for lo in range(0, len(items), n):
            chunk = items[lo : lo + n]
            batch_module.run_batch(
                {**common, "batch_id": batch_module.new_batch_id(), "items": chunk}
            )
        queue.put((start, time.monotonic(), time.process_time() - cpu, len(items)))
    finally:
        shutil.rmtree(root, ignore_errors=True)


def ceiling(study_path: Path, stride: int, n: int, order: tuple[int, int] = (1, 2)) -> float:
    """The machine's own speed-up of the workers' job on 2 processes against 1.

    The work is the study's: every ``stride``-th case of its own file, all
    in one process, then the same cases dealt to two processes as a study
    deals them to two workers (every other one each), batches of ``n``;
    the processes start together (a barrier) and the rate is the cases over
    the time from their common start to the last one's end. ``order``: which
    count runs first (alternated from round to round). Printed; returned.
    """
    import multiprocessing as mp
    import queue as queue_module

    ctx = mp.get_context("spawn")
    rates = {}
    for k in order:
        barrier, queue = ctx.Barrier(k), ctx.Queue()
        procs = [
            ctx.Process(
                target=bare_worker,
                args=(str(study_path), slice(i * stride, None, k * stride), n, barrier, queue),
            )
            for i in range(k)
        ]
        for proc in procs:
            proc.start()
        got: list[tuple[float, float, float, int]] = []
        while len(got) < k:  # a worker that dies stops the benchmark, not hangs it
            try:
                got.append(queue.get(timeout=1.0))
            except queue_module.Empty:
                codes = [proc.exitcode for proc in procs]
                if any(code not in (None, 0) for code in codes):
                    for proc in procs:
                        proc.terminate()
                    message = f"--ceiling: a bare worker failed (exit codes {codes})"
                    raise SystemExit(message) from None
        for proc in procs:
            proc.join()
        start, end = min(g[0] for g in got), max(g[1] for g in got)
        rates[k] = sum(g[3] for g in got) / (end - start)
        cpu = ", ".join(f"{1e3 * c_cpu / c:.1f}" for _, _, c_cpu, c in got)
        print(
            f"    the workers' job bare, {k} process(es) at once: {rates[k]:.2f} cases/s "
            f"(CPU per case {cpu} ms); {load()}",
            flush=True,
        )
    ratio = rates[2] / rates[1]
    print(f"    the machine's own speed-up of this work, 2 processes vs 1: {ratio:.2f}x")
    return ratio


def summarise(executor: str, ratios: list[float], limits: list[float]) -> None:
    """The median speed-up over the rounds, and the machine's beside it.

    On a machine whose speed drifts by tens of per cent within a minute, one
    pair of runs says little; the rounds alternate their order (odd ones run
    the bare job first and 2 workers before 1) so that a drift falls on both
    sides.
    """
    import statistics

    if len(ratios) > 1:
        print(
            f"{executor}: speed-up after the start-up over {len(ratios)} alternating rounds: "
            f"median {statistics.median(ratios):.2f}x (range {min(ratios):.2f}-{max(ratios):.2f})",
            flush=True,
        )
    if limits and ratios:
        study, machine = statistics.median(ratios), statistics.median(limits)
        print(
            f"{executor}: the machine's own speed-up of the bare job over {len(limits)} rounds: "
            f"median {machine:.2f}x (range {min(limits):.2f}-{max(limits):.2f}); the study's "
            f"median is {100 * study / machine:.0f} % of it",
            flush=True,
        )


def profile_batch(tmp: Path, n: int, samples: int, batches: int = 2, series: str = "all") -> None:
    """Print a worker's CPU per case by function over ``batches`` batches of ``n`` cases."""
    import functools
    import importlib
    from collections import defaultdict

    import studies.batch as batch_module
    from studies.executor import payloads, task_common
    from studies.store import StudyStore

    study = load_study(study_file(tmp, n * (batches + 1), samples, series))
    root = tmp / "profile"
    shutil.rmtree(root, ignore_errors=True)
    StudyStore(root).open(study.name, study.digest, len(study.cases), series=study.series)
    items = payloads(study, root)
    common = task_common(study, root)

    def task(k: int) -> dict:
        chunk = items[n * k : n * (k + 1)]
        return {**common, "batch_id": batch_module.new_batch_id(), "items": chunk}

    batch_module.run_batch(task(0))  # imports, first calls
    spent: dict[str, float] = defaultdict(float)
    parts = [
        ("studies.run", "run_inverse_dynamics"),
        ("studies.run", "case_motion"),  # the case's kinematics and set-up, once for its methods
        ("studies.case", "build_case"),
        ("studies.dataset", "batch_table"),
        ("studies.dataset", "_write_parquet"),
        ("studies.compare", "metrics"),
        ("studies.output", "forces_columns"),
        ("studies.output", "forces_subset"),
        ("studies.output", "status_column"),
        ("studies.config", "validate_case"),
    ]
    # a tree whose worker calls no such function (an older one) times it in the rest
    parts = [(m, f) for m, f in parts if hasattr(importlib.import_module(m), f)]

    def timed(f, name):
        @functools.wraps(f)
        def call(*args, **kwargs):
            start = time.thread_time()
            try:
                return f(*args, **kwargs)
            finally:
                spent[name] += time.thread_time() - start

        return call

    for module_name, name in parts:  # each looked up at call time by its caller
        module = importlib.import_module(module_name)
        setattr(module, name, timed(getattr(module, name), name))
    start = time.thread_time()
    for k in range(1, batches + 1):
        batch_module.run_batch(task(k))
    per = 1e3 / (n * batches)
    total = (time.thread_time() - start) * per
    # the case set-up (case_motion), made once per analysis before its first method
    compute = (spent["run_inverse_dynamics"] + spent["case_motion"]) * per
    shown = {name: spent[name] * per for _, name in parts[2:]}
    rest = total - compute - sum(shown.values())
    size = sum(p.stat().st_size for p in (root / "results").rglob("batch-*.parquet"))
    print(
        f"series = {study.series!r}: batch files {size / (n * (batches + 1)) / 1024:.1f} KiB "
        f"per case ({len(study.analyses[0].allocations or [])} rows, {samples} samples each)",
        flush=True,
    )
    print(
        f"a worker's batch of {n} cases, CPU per case: {compute:.1f} ms in the inverse "
        f"dynamics; overhead {total - compute:.1f} ms ({100 * (total - compute) / compute:.1f} "
        "%): " + ", ".join(f"{k} {v:.2f}" for k, v in shown.items()) + f", the rest {rest:.2f} "
        f"ms (series, configuration, rows); {load()}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=200)
    parser.add_argument("--samples", type=int, default=2001)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--executors", default="processes,dask")
    parser.add_argument("--batch", type=int, default=None)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--large", type=int, default=0, help="one study of this many cases")
    parser.add_argument(
        "--profile-batch", type=int, default=0, help="a worker's CPU by function, N-case batches"
    )
    parser.add_argument("--keep", action="store_true", help="keep the results folders")
    parser.add_argument(
        "--ceiling",
        action="store_true",
        help="also measure the workers' job bare on 1 and on N processes at once",
    )
    parser.add_argument(
        "--series",
        default="all",
        help='[study] series: "all" (default), "none" or comma-separated names/globs',
    )
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="study-scaling-"))
    workers = [int(x) for x in args.workers.split(",")]
    print(f"{load()}; results in {tmp}", flush=True)
    try:
        if args.profile_batch:
            for _ in range(args.repeat):
                profile_batch(tmp, args.profile_batch, args.samples, series=args.series)
            return
        if args.large:
            start = time.perf_counter()
            study = load_study(study_file(tmp, args.large, args.samples, args.series))
            print(
                f"loading and validating {args.large} cases: {time.perf_counter() - start:.1f} s"
            )
            out = tmp / "large"
            wall, stats, *cpu = run(
                study, out, max(workers), args.executors.split(",")[0], args.batch
            )
            rate, _ = report(
                f"{args.large} cases, {max(workers)} workers",
                args.large,
                wall,
                max(workers),
                stats,
                *cpu,
                build_cpu(study),
            )
            size = sum(p.stat().st_size for p in (out / "results").rglob("*.parquet"))
            print(
                f"10^4 cases at this rate: {1e4 / rate / 60:.1f} min; dataset "
                f"{size / 2**30:.2f} GiB ({size / args.large / 2**20:.2f} MiB per case) in "
                f"{len(list((out / 'results').rglob('batch-*.parquet')))} files"
            )
            start = time.perf_counter()
            from studies.dataset import read_results

            table = read_results(out, columns=["case", "peak_drive_1z", "peak_f_int"])
            print(
                f"reading the summary columns of {table.num_rows} rows in one call: "
                f"{time.perf_counter() - start:.2f} s"
            )
            return
        study_path = study_file(tmp, args.cases, args.samples, args.series)
        study = load_study(study_path)
        build_ms = build_cpu(study)
        # the bare runs: every other case of the study's own file (half its work)
        stride, bare_batch = (2 if args.cases >= 40 else 1), args.batch or 50
        for executor in args.executors.split(","):
            ratios: list[float] = []
            limits: list[float] = []
            compare = args.ceiling and 1 in workers and 2 in workers
            for rep in range(args.repeat):
                rates = {}
                odd = rep % 2 == 1  # odd rounds run in the reverse order: a drift falls both ways
                if compare and odd:
                    limits.append(ceiling(study_path, stride, bare_batch, (2, 1)))
                for w in reversed(workers) if odd else workers:
                    out = tmp / f"{executor}-{w}-{rep}"
                    wall, stats, *cpu = run(study, out, w, executor, args.batch)
                    rates[w] = report(
                        f"{executor}, {w} worker(s)", args.cases, wall, w, stats, *cpu, build_ms
                    )
                    if not args.keep:
                        shutil.rmtree(out)
                if 1 in rates and 2 in rates:
                    (one, one_after), (two, two_after) = rates[1], rates[2]
                    print(
                        f"{executor}: speed-up 2 workers vs 1: {two / one:.2f}x "
                        f"({two_after / one_after:.2f}x after the start-up)"
                    )
                    ratios.append(two_after / one_after)
                if compare and not odd:
                    limits.append(ceiling(study_path, stride, bare_batch))
            summarise(executor, ratios, limits)
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
