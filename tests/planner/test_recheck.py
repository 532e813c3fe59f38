"""The one dense re-check of every planner: each limit's worst sample, the jerk when limited."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.limits import Limits
from planner import PlanProblem, plan
from planner.ocp import OcpOptions, OcpProblem, solve_ocp
from planner.path import path_from_waypoints
from planner.recheck import FREE_RECHECK, KINDS, recheck, recheck_allocation
from tests._helpers import z_only_limits

#: Relative excess of a limit accepted on the dense re-check (the issue's 0.5 %).
LIMIT_TOL = 5e-3
BASE = ("velocity", "acceleration", "drive", "internal_force", "stroke")


@pytest.fixture
def planned(rigid):
    path = path_from_waypoints([[1.20, 0.0, 0.0], [1.26, 0.01, 0.005], [1.22, 0.02, 0.0]], rigid)
    lim = Limits.defaults(rigid)
    return lim, plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=60))


def test_every_kind_reports_its_largest_excess(planned):
    lim, r = planned
    check = recheck(r.evaluation, lim, r.retimed)
    assert tuple(check.by_kind()) == BASE == KINDS[:5]
    assert check.jerk is None
    js = r.evaluation.joints
    # independent of the re-check: the largest relative excess of each kind from the samples
    v = check.by_kind()["velocity"]
    assert v.excess == pytest.approx(np.max(np.abs(js.v) / lim.velocity) - 1.0, abs=1e-15)
    k = int(np.argmin(np.abs(r.retimed.t - v.t)))
    assert abs(js.v[k, r.evaluation.joint_names.index(v.name)]) == pytest.approx(abs(v.value))
    f = check.by_kind()["internal_force"]
    assert f.value == pytest.approx(r.evaluation.internal_force.max())
    np.testing.assert_allclose(check.velocity, np.max(np.abs(js.v) / lim.velocity, axis=0) - 1)
    assert check.worst.excess == check.largest_excess == max(c.excess for c in check.checks)
    assert check.ok(LIMIT_TOL) and not check.ok(check.largest_excess - 1e-3)
    assert check.allocation == r.evaluation.method == "dc"
    assert check.samples == r.retimed.t.size


def test_each_worst_value_says_how_far_it_is_past_its_own_bound_in_its_unit(planned):
    lim, r = planned
    ev = r.evaluation
    # an asymmetric bound just under the plan's largest lift on one actuator
    k = int(np.argmax(np.max(ev.drive, axis=0)))
    peak = float(ev.drive[:, k].max())
    drive = lim.drive.copy()
    drive[k] = [-4000.0, peak - 3.0]
    check = recheck(ev, replace(lim, drive=drive), r.retimed).by_kind()
    d = check["drive"]
    assert d.name == ev.problem.actuator_names[k] and d.bound == peak - 3.0
    assert d.beyond == pytest.approx(3.0, abs=1e-9)  # N past its own 'peak - 3' bound
    assert d.excess == pytest.approx(3.0 / 4000.0)  # of the larger bound magnitude
    for kind in ("velocity", "acceleration", "internal_force"):
        c = check[kind]
        assert c.beyond == pytest.approx(abs(c.value) - c.bound, abs=1e-12), kind
    st = check["stroke"]
    j = r.evaluation.joint_names.index(st.name)
    length = lim.stroke[j, 1] - lim.stroke[j, 0]
    assert st.beyond == pytest.approx(st.excess * length, abs=1e-15)
    assert st.beyond == pytest.approx(
        max(st.value - lim.stroke[j, 1], lim.stroke[j, 0] - st.value), abs=1e-15
    )


def test_jerk_is_checked_only_when_limited(planned):
    lim, r = planned
    n, joints = r.retimed.t.size, r.evaluation.joint_names
    jerk = np.zeros((n, len(joints)))
    j = joints.index("2z")
    jerk[n // 3, j] = -7.5  # the worst sample, m/s³
    jerk[n // 2, joints.index("1z")] = 100.0  # a joint without a jerk limit
    limits = np.full(len(joints), np.inf)
    limits[j] = 5.0
    check = recheck(r.evaluation, lim, r.retimed, jerk, limits)
    assert tuple(check.by_kind()) == KINDS
    worst = check.by_kind()["jerk"]
    assert (worst.name, worst.value, worst.bound, worst.unit) == ("2z", -7.5, 5.0, "m/s³")
    assert worst.excess == pytest.approx(0.5) and worst.t == r.retimed.t[n // 3]
    assert check.jerk is not None and check.jerk[j] == pytest.approx(0.5)
    assert np.all(np.isneginf(np.delete(check.jerk, j)))
    assert not check.ok(LIMIT_TOL) and check.worst is worst
    # no finite limit: no jerk term at all
    unlimited = recheck(r.evaluation, lim, r.retimed, jerk, np.full(len(joints), np.inf))
    assert "jerk" not in unlimited.by_kind() and unlimited.jerk is None
    with pytest.raises(ValueError, match="jerk limits need the joint jerks"):
        recheck(r.evaluation, lim, r.retimed, None, limits)


def test_the_ocp_plan_is_rechecked_by_the_same_function(rigid):
    lim = z_only_limits(rigid)
    fast = OcpOptions(nodes=30, warm_start="polynomial")
    problem = OcpProblem(start=(1.24, 0, 0), goal=(1.28, 0.01, 0))
    plain = solve_ocp(rigid, lim, problem, fast)
    assert plain.recheck is not None and plain.evaluation is not None
    assert "jerk" not in plain.recheck.by_kind()
    # the same numbers as the re-check run by hand on the plan's dense samples
    again = recheck(plain.evaluation, lim, plain.retimed(10))
    for a, b in zip(plain.recheck.checks, again.checks, strict=True):
        assert a == b
    jerk = {name: 5.0 for name in rigid.joint_names if name.endswith("z")}
    limited = solve_ocp(rigid, lim, replace(problem, jerk=jerk), fast)
    assert limited.recheck is not None and limited.recheck.by_kind()["jerk"].unit == "m/s³"
    assert limited.recheck.ok(LIMIT_TOL), limited.recheck.worst


def test_the_recheck_allocation_of_a_free_plan_is_limit_aware(rigid):
    from allocation import ALLOCATORS

    lim = Limits.defaults(rigid)
    name, options = recheck_allocation("free", lim)
    assert name == next(m for m in FREE_RECHECK if m in ALLOCATORS)
    if name in ("polygon", "qp"):
        np.testing.assert_array_equal(options["drive_bounds"], lim.drive)
        assert options["internal_force"] == lim.internal_force
    # a fixed allocation re-checks itself, with its own options
    assert recheck_allocation("wpinv", lim, "qp", None, {"weights": [1.0]}) == (
        "wpinv",
        {"weights": [1.0]},
    )


def test_the_outputs_reuse_the_rechecks_evaluation_unchanged(planned, rigid, tmp_path):
    """trajectory.csv takes the pose of the re-check's evaluation: the values full_rates gives."""
    from studies.output import TRAJECTORY_COLUMNS, trajectory_values, write_trajectory_csv

    _, r = planned
    tr = r.trajectory
    assert r.evaluation.traj is tr  # the evaluation ran on these very samples
    values = trajectory_values(r, rigid.closure)
    q6, qd6, qdd6 = tr.coordinates.full_rates(tr.q, tr.qd, tr.qdd, rigid.closure)
    np.testing.assert_array_equal(values[:, 4:], np.column_stack([q6, qd6, qdd6]))
    np.testing.assert_array_equal(
        values[:, :4].T, [r.retimed.t, r.retimed.s, r.retimed.sd, r.retimed.sdd]
    )
    # written at full precision: every value reads back exactly
    write_trajectory_csv(tmp_path / "trajectory.csv", r, rigid.closure)
    back = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert back.shape == (r.retimed.t.size, len(TRAJECTORY_COLUMNS))
    np.testing.assert_array_equal(back, values)
