"""Start-up time of the CLI: ``posture-align --help`` and a small ``inverse-dynamics`` call.

Run:  python benchmarks/cli_start.py [--repeat 5] [--top 8]

Each command runs in a fresh interpreter (``python -m studies.cli``), as a
user starts it; the best wall time of ``--repeat`` runs is reported, then one
run under ``python -X importtime`` gives the total import time and the
heaviest top-level packages (cumulative, ms) — what the command paid for
before doing any work. Goal: ``--help`` under 0.3 s.

The ``inverse-dynamics`` calls run the paper case (studies/examples/paper.toml,
2001 samples) into a temporary folder, with and without its plot.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_HELP = 0.3


def commands(out: str) -> list[tuple[str, list[str]]]:
    """The measured commands: a label and the arguments after ``python -m studies.cli``."""
    case = str(ROOT / "studies" / "examples" / "paper.toml")
    return [
        ("--help", ["--help"]),
        (
            "inverse-dynamics paper.toml --no-plots",
            ["inverse-dynamics", case, "--out", out, "--no-plots"],
        ),
        ("inverse-dynamics paper.toml (with plot)", ["inverse-dynamics", case, "--out", out]),
    ]


def run(args: list[str], env: dict[str, str], importtime: bool = False) -> tuple[float, str]:
    """Wall time of one run, s, and its stderr."""
    flags = ["-X", "importtime"] if importtime else []
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, *flags, "-m", "studies.cli", *args],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    seconds = time.perf_counter() - start
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return seconds, proc.stderr


def heaviest_packages(stderr: str) -> tuple[float, list[tuple[float, str]]]:
    """Total import time and every package by the cumulative time of its root import, ms.

    A package's root (``numpy``, ``scipy``, ``studies``) is imported once, where
    it is first needed; its cumulative time includes what it imports then.
    """
    rows: dict[str, float] = {}
    total = 0.0
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|")
        if cumulative.strip() == "cumulative":
            continue
        module = name.strip()
        if name.startswith(" ") and not name.startswith("  "):  # depth 0: one space
            total += int(cumulative) / 1e3
        if "." not in module and not module.startswith("_"):
            rows[module] = rows.get(module, 0.0) + int(cumulative) / 1e3
    return total, sorted(((ms, n) for n, ms in rows.items()), reverse=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--top", type=int, default=8, help="packages listed per command")
    args = parser.parse_args()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env["MPLBACKEND"] = "Agg"
    print(f"python -m studies.cli, fresh interpreter each run, best of {args.repeat}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, cli_args in commands(str(Path(tmp) / "out")):
            best = min(run(cli_args, env)[0] for _ in range(args.repeat))
            total, top = heaviest_packages(run(cli_args, env, importtime=True)[1])
            note = ""
            if label == "--help":
                note = f"  (goal < {GOAL_HELP} s: {'met' if best < GOAL_HELP else 'missed'})"
            print(f"\n{label}: {best:.3f} s wall{note}; imports {total:.0f} ms")
            print("  " + ", ".join(f"{name} {ms:.0f}" for ms, name in top[: args.top]))


if __name__ == "__main__":
    main()
