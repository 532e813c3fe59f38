"""A sample without finite joint forces is reported, never a silent NaN."""

from dataclasses import replace

import numpy as np

import dynamics.newton_euler as ne
from allocation import SampleStatus
from dynamics.trajectory import paper_trajectory


def test_a_sample_with_no_finite_forces_is_solver_failed_and_named(rigid, monkeypatch):
    real = ne.get_allocator

    def broken(method):
        alloc = real(method)

        def run(problem, options):
            out = alloc(problem, options)
            f = out.f.copy()
            f[3] = np.nan  # as a singular G gives
            return replace(out, f=f)

        return run

    monkeypatch.setattr(ne, "get_allocator", broken)
    traj = paper_trajectory(1.0)
    r = ne.inverse_dynamics(rigid, traj, "dc")
    assert r.status[3] == SampleStatus.SOLVER_FAILED
    assert all(s == SampleStatus.OK for k, s in enumerate(r.status) if k != 3)
    assert "no finite joint forces" in r.message and f"t = {traj.t[3]:.6g} s" in r.message
    monkeypatch.setattr(ne, "get_allocator", real)
    assert all(s == SampleStatus.OK for s in ne.inverse_dynamics(rigid, traj, "dc").status)
