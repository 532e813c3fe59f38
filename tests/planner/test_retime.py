import numpy as np
import pytest

from planner.path import path_from_expressions
from planner.retime import grid_times, retime
from posture_align.errors import InfeasibleError


def test_constant_acceleration_segments_are_exact():
    # ṡ² = 2 a s (uniform acceleration a from rest): s(t) = a t² / 2.
    a = 0.7
    s = np.linspace(0, 1, 11)
    r = retime(s, 2 * a * s, 7)
    np.testing.assert_allclose(r.s, 0.5 * a * r.t**2, atol=1e-14)
    np.testing.assert_allclose(r.sd, a * r.t, atol=1e-14)
    np.testing.assert_allclose(r.sdd, a)
    assert r.duration == pytest.approx(np.sqrt(2 / a), rel=1e-14)
    np.testing.assert_array_equal(r.s[r.grid_index], s)
    assert np.all(np.diff(r.t) > 0)


def test_trajectory_rates_are_time_derivatives():
    path = path_from_expressions("1.24 + 0.06*sin(20*s)", "s/15", "s/30")
    s = np.linspace(0, 1, 41)
    x = 0.01 * np.sin(np.pi * s) ** 2 + 1e-4
    r = retime(s, x, 50)
    traj = r.trajectory(path)
    mid = slice(1, -1)
    dqdt = np.gradient(traj.q, r.t, axis=0)
    np.testing.assert_allclose(dqdt[mid], traj.qd[mid], atol=2e-3 * np.abs(traj.qd).max())


def test_zero_speed_at_both_ends_of_a_segment_is_infeasible():
    with pytest.raises(InfeasibleError, match=r"zero on \[s = 0\.5"):
        grid_times(np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.0, 0.0]) + [1.0, 0.0, 0.0])
