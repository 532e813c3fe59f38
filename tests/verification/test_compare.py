"""Figures of a comparison: the deviation per actuator."""

from __future__ import annotations

import numpy as np
import pytest


def test_deviation_figures_of_a_single_spike():
    from verification.compare import drive_deviations

    t = np.linspace(0.0, 1.0, 1001)
    model = np.column_stack([np.full_like(t, 1700.0), np.full_like(t, 0.5)])
    other = model.copy()
    other[500, 0] += 50.0
    other[:, 1] += 0.1
    dev = drive_deviations(t, model, other, ("1z", "2x"))
    assert dev[0].max_abs == pytest.approx(50.0)
    assert dev[0].max_pct == pytest.approx(100 * 50.0 / 1700.0)
    assert dev[0].t_max == pytest.approx(0.5)
    assert dev[0].p99 == 0.0  # one sample in a thousand
    assert dev[0].rms == pytest.approx(50.0 / np.sqrt(1001))
    assert dev[1].max_pct is None  # 0.5 N peak: under 1 % of the largest
