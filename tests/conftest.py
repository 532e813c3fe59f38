"""Shared fixtures: the paper's machine with and without friction, random motions."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.mechanism import Mechanism, without_friction
from dynamics.presets import wang2023
from dynamics.trajectory import Trajectory, trajectory_from_expressions


@pytest.fixture(autouse=True)
def _allocator_of_this_process_untouched(monkeypatch: pytest.MonkeyPatch) -> None:
    """No test fixes the pytest process's malloc thresholds (an in-process CLI run would).

    The thresholds would hold for the rest of the session and keep its freed
    memory; processes a test starts tune as they would
    (tests/studies/test_malloc_tuning.py tests the function itself).
    """
    from studies import malloc_tuning

    monkeypatch.setattr(malloc_tuning, "_mallopt", False)


@pytest.fixture
def machine() -> Mechanism:
    """The paper's machine with the preset's (assumed) friction."""
    return wang2023()


@pytest.fixture
def rigid() -> Mechanism:
    """The paper's machine with friction off."""
    return without_friction(wang2023())


def smooth_motion(t: np.ndarray, seed: int = 0) -> Trajectory:
    """A random smooth motion inside the strokes: sums of sines with random phases."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.3, 1.0, size=(3, 2))
    w = rng.uniform(0.5, 2.0, size=(3, 2))
    ph = rng.uniform(0, 2 * np.pi, size=(3, 2))
    amp = (0.03, 0.01, 0.015)
    base = ("1.24", "0.0", "0.0")
    exprs = [
        base[k]
        + "".join(
            f" + {float(amp[k] * a[k, i])!r}*sin({float(w[k, i])!r}*t + {float(ph[k, i])!r})"
            for i in range(2)
        )
        for k in range(3)
    ]
    return trajectory_from_expressions(t, *exprs)
