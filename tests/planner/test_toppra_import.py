"""toppra is imported without matplotlib, and matplotlib stays the real one for everyone else."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys
import planner.toppra_
assert "matplotlib" not in sys.modules and "matplotlib.pyplot" not in sys.modules
import matplotlib.pyplot as plt
assert hasattr(plt, "__file__") and type(plt).__name__ == "module"
import toppra.algorithm.algorithm as algorithm
assert algorithm.plt.figure is plt.figure  # toppra's own name reaches the real pyplot
print("ok")
"""

ALREADY = """
import sys
import matplotlib.pyplot as plt
import planner.toppra_lib
import toppra.algorithm.algorithm as algorithm
assert algorithm.plt is plt  # matplotlib already there: no stand-in
print("ok")
"""


def _run(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_importing_the_toppra_planner_loads_no_matplotlib():
    assert _run(SCRIPT) == "ok"


def test_a_matplotlib_already_imported_is_left_alone():
    assert _run(ALREADY) == "ok"
