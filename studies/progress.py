"""The progress bar of a study's cases, with an estimate of the time left that leaves out start-up.

The first results of a run carry the workers' start-up: their imports and,
for a study large enough to run the compiled kernels, numba's load of them
(about a minute the first time after an install, while it compiles them into
its cache; seconds after). A rate taken over that start-up would promise
hours for a run of minutes (``1/1000 [00:56<15:35:43]``). So the bar is
labelled as waiting for the workers until each has sent its first result,
and its clock restarts there: the rate and the time left are those of the
cases since (the elapsed time shown then leaves out the start-up; the
command prints the whole run's time at its end).
Written to a file or a pipe (a log), the bar is redrawn at most every 30 s.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["CaseProgress"]

#: The bar's label while no result has come back.
STARTING = "cases (workers starting)"
#: Its label once results come.
RUNNING = "cases"


def _terminal() -> bool:
    """Whether stderr, where the bar goes, is a terminal."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed
        return False


class CaseProgress:
    """Cases done of all, on stderr (tqdm), and the time left once the workers run.

    Parameters
    ----------
    total : int
        The study's cases.
    done : int
        Cases finished by an earlier run (a resume starts there).
    enabled : bool
        Show the bar (False: nothing is written).
    workers : int, optional
        Worker processes: the results that carry a start-up.
    """

    def __init__(self, total: int, done: int, enabled: bool, workers: int = 1) -> None:
        self.total, self.enabled = total, enabled
        self.n = done
        self._running = done >= total  # nothing left to run: no start-up to wait for
        self._bar = self._new(done, RUNNING) if self._running else self._new(done, STARTING, False)
        # each worker's first result carries its own start-up: the clock restarts at the
        # last of them (a run of fewer tasks than workers restarts at its first)
        self._starting = max(1, min(workers, total - done))
        self._results = 0

    def _new(self, initial: int, label: str, leave: bool = True) -> Any:
        from tqdm import tqdm

        return tqdm(
            total=self.total,
            initial=initial,
            unit="case",
            desc=label,
            disable=not self.enabled,
            dynamic_ncols=True,
            smoothing=0.1,
            leave=leave,
            # to a terminal ten redraws a second; to a file or pipe (a log) one at most
            # every 30 s, not thousands of carriage-return updates
            mininterval=0.1 if _terminal() else 30.0,
        )

    def note(self, text: str) -> None:
        """Write ``text`` on its own line above the bar (nothing when the bar is off)."""
        if self.enabled:
            self._bar.write(text, file=sys.stderr)

    def update(self, cases: int) -> None:
        """Count ``cases`` more as finished, from one result (a batch of a worker).

        The first ``workers`` results end the start-up: then a fresh bar at the
        count so far, whose rate is that of the cases from there on (tqdm's rate
        is of its own updates).
        """
        self.n += cases
        self._results += 1
        if self._running:
            self._bar.update(cases)
            return
        if self._results < self._starting:
            self._bar.update(cases)
            return
        self._bar.close()
        self._bar = self._new(self.n, RUNNING)
        self._running = True

    def close(self) -> None:
        """End the bar (it stays on the terminal once results came)."""
        self._bar.close()
