"""Parallel speed-up of a study: 40 inverse-dynamics cases on 2 workers against 1.

Run:  python benchmarks/study_scaling.py [--cases 40] [--samples 2001]

Each case is the paper's motion with a different platform mass (dc and mp).
Reports wall time per worker count, the speed-up, and the per-case overhead
(scheduling, serialisation, Parquet and JSON writes) beside the compute time
the cases themselves report.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import tempfile
import time
from pathlib import Path

from studies.executor import execute
from studies.sweep import load_study

STUDY = """
[study]
name = "scaling"
[base.trajectory]
kind = "paper"
time = {{ start = 0.0, stop = 20.0, step = {step} }}
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "mp"]
[sweep]
"mechanism.platform.mass" = {masses}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=40)
    parser.add_argument("--samples", type=int, default=2001)
    parser.add_argument("--workers", default="1,2")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp())
    masses = [400.0 + 10.0 * k for k in range(args.cases)]
    path = tmp / "study.toml"
    path.write_text(STUDY.format(step=20.0 / (args.samples - 1), masses=masses))
    study = load_study(path)
    wall = {}
    for w in (int(x) for x in args.workers.split(",")):
        out = tmp / f"out{w}"
        start = time.perf_counter()
        execute(study, out, w, progress=False)
        wall[w] = time.perf_counter() - start
        from studies.store import StudyStore

        store = StudyStore(out)
        rows = [r for c in study.cases for r in store.read_rows(c.case_id)]
        store.write_summary(rows, study.paths)
        with open(out / "summary.csv", newline="") as fh:
            compute = sum(float(r["seconds"]) for r in csv.DictReader(fh))
        per_case = wall[w] * w / args.cases
        print(
            f"{w} worker(s): {wall[w]:.2f} s wall for {args.cases} cases; compute "
            f"{compute / args.cases * 1e3:.1f} ms per case, overhead "
            f"{(per_case - compute / args.cases) * 1e3:.1f} ms per case (worker-seconds "
            "per case minus compute, including process start-up)"
        )
    if 1 in wall and 2 in wall:
        print(f"speed-up 2 workers vs 1: {wall[1] / wall[2]:.2f}x")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
