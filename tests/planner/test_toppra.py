"""The TOPPRA planner: physics of the result, the limits on the full model, failures."""

from dataclasses import replace

import numpy as np
import pytest

from dynamics.limits import Limits
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from planner import PlanProblem, get_planner
from planner.path import path_from_expressions, path_from_waypoints
from posture_align.errors import ConfigError, InfeasibleError
from tests._helpers import z_only_limits

pytest.importorskip("toppra")
plan = get_planner("toppra")
PAPER = ("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")


def bang_coast_bang(L, vmax, amax):
    return L / vmax + vmax / amax


@pytest.fixture
def straight(rigid):
    # A pure z move of L = 0.23 m: every rod moves by dz, nothing else moves.
    return path_from_waypoints([[1.0, 0, 0], [1.23, 0, 0]], rigid)


def test_straight_move_has_the_bang_coast_bang_duration(rigid, straight):
    lim = z_only_limits(rigid)
    exact = bang_coast_bang(0.23, 0.1, 0.5)
    errors = []
    for grid in (25, 50, 100, 200, 400):
        r = plan(PlanProblem(mechanism=rigid, limits=lim, path=straight, grid=grid))
        errors.append(abs(r.duration - exact) / exact)
        assert r.duration >= exact * (1 - 1e-6)  # never faster than the optimum
    # The error is the switching point falling between grid points: O(Δs).
    assert errors[-1] < 2e-3
    assert errors[-1] < errors[0] / 4
    assert [b.constraint for b in r.toppra.binding] == [
        "acceleration 1z (max)",
        "velocity 1z",
        "acceleration 1z (min)",
    ]
    # the switch is at s = (v²/2a)/L
    assert r.toppra.binding[0].s_end == pytest.approx(0.01 / 0.23, abs=2 / 400)


def test_rechecked_limits_hold_on_the_full_model(machine):
    path = path_from_expressions(*PAPER)
    lim = Limits.defaults(machine)
    r = plan(PlanProblem(mechanism=machine, limits=lim, path=path, grid=150))
    assert r.check.ok(5e-3)
    # An independent evaluation of the written trajectory gives the same limits.
    ev = inverse_dynamics(machine, r.trajectory, "dc")
    assert np.abs(ev.joints.v / lim.velocity).max() <= 1.005
    assert np.abs(ev.joints.a / lim.acceleration).max() <= 1.005
    assert np.all(ev.drive <= lim.drive[:, 1]) and np.all(ev.drive >= lim.drive[:, 0])
    assert ev.internal_force.max() <= lim.internal_force
    assert r.retimed.t.size >= 10 * (r.grid - 1)
    np.testing.assert_allclose(ev.drive, r.evaluation.drive)
    # rest to rest
    assert r.sd[0] == 0.0 and r.sd[-1] == pytest.approx(0.0, abs=1e-6)


def test_loosening_a_limit_never_lengthens_the_motion(rigid):
    path = path_from_expressions(*PAPER)
    base = replace(Limits.defaults(rigid), drive=np.array([[-4000.0, 2600.0]] * 5))
    t0 = plan(PlanProblem(mechanism=rigid, limits=base, path=path, grid=120)).duration
    j = rigid.joint_index("3z")
    looser = [
        replace(base, velocity=base.velocity + np.eye(9)[j] * 0.05),
        replace(base, acceleration=base.acceleration * 1.5),
        replace(base, drive=base.drive * 1.1),
        replace(base, internal_force=2 * base.internal_force),
    ]
    for lim in looser:
        t = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=120)).duration
        assert t <= t0 * (1 + 1e-6)
    assert plan(PlanProblem(mechanism=rigid, limits=looser[0], path=path, grid=120)).duration < t0


def test_free_is_never_slower_than_a_fixed_allocation(rigid):
    # Drive bounds that bind during the fast stretches (static load 1700 N).
    path = path_from_waypoints([[1.10, 0.0, 0.0], [1.30, 0.03, -0.02], [1.20, 0.05, 0.01]], rigid)
    lim = replace(
        z_only_limits(rigid, vmax=0.5, amax=10.0),
        drive=np.array(
            [[0.0, 2400.0], [-300.0, 300.0], [0.0, 2400.0], [0.0, 2400.0], [0.0, 2400.0]]
        ),
        internal_force=400.0,
    )
    first = {}
    for allocation in ("free", "dc", "mp"):
        r = plan(
            PlanProblem(
                mechanism=rigid,
                limits=lim,
                path=path,
                allocation=allocation,
                grid=150,
                backoff=0,
                violation_tol=1.0,
            )
        )
        first[allocation] = r.toppra.durations[0]
    assert first["free"] <= first["dc"] * (1 + 1e-6)
    assert first["free"] <= first["mp"] * (1 + 1e-6)
    assert first["free"] < min(first["dc"], first["mp"]) * 0.999  # the redundancy is used


def test_drive_bounds_bind_and_are_held(rigid):
    path = path_from_waypoints([[1.10, 0.0, 0.0], [1.30, 0.0, 0.0]], rigid)
    lim = replace(z_only_limits(rigid, vmax=1.0, amax=50.0), drive=np.array([[0.0, 2000.0]] * 5))
    r = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=200))
    assert any("drive" in b.constraint for b in r.toppra.binding)
    assert r.evaluation.drive.max() <= 2000.0 * 1.005
    assert r.evaluation.drive.max() > 1990.0


def test_friction_iteration_converges(machine):
    path = path_from_waypoints([[1.10, 0.0, 0.0], [1.25, 0.02, 0.0]], machine)
    lim = replace(
        z_only_limits(machine, vmax=1.0, amax=50.0),
        drive=np.array(
            [[0.0, 2000.0], [-50.0, 50.0], [0.0, 2000.0], [0.0, 2000.0], [0.0, 2000.0]]
        ),
    )
    r = plan(PlanProblem(mechanism=machine, limits=lim, path=path, grid=120))
    assert r.toppra.friction_converged
    # the fold moves binding drive rows: no certificate, the iteration plans again
    assert not r.toppra.friction_certified
    assert any("drive" in b.constraint for b in r.toppra.binding)
    assert 2 <= r.toppra.friction_iterations <= 10
    d = np.array(r.toppra.durations[: r.toppra.friction_iterations])
    assert abs(d[-1] - d[-2]) <= 1e-3 * d[-1]
    rigid = plan(PlanProblem(mechanism=without_friction(machine), limits=lim, path=path, grid=120))
    assert rigid.toppra.friction_iterations == 1
    assert r.duration != pytest.approx(rigid.duration, rel=1e-6)  # friction mattered
    assert r.check.ok(5e-3)


def test_end_velocity_is_reached_and_start_velocity_is_checked(rigid, straight):
    lim = z_only_limits(rigid)
    r = plan(
        PlanProblem(
            mechanism=rigid,
            limits=lim,
            path=straight,
            grid=100,
            start_velocity=0.2,
            end_velocity=0.3,
        )
    )
    assert r.sd[0] == pytest.approx(0.2)
    assert r.sd[-1] == pytest.approx(0.3, rel=1e-3)
    with pytest.raises(InfeasibleError, match="end_velocity = 5 1/s exceeds"):
        plan(PlanProblem(mechanism=rigid, limits=lim, path=straight, grid=50, end_velocity=5.0))
    with pytest.raises(InfeasibleError, match="start_velocity"):
        plan(PlanProblem(mechanism=rigid, limits=lim, path=straight, grid=50, start_velocity=5.0))


def test_drive_bound_below_the_static_load_is_infeasible(rigid):
    path = path_from_expressions(*PAPER)
    lim = Limits.defaults(rigid)
    lim = replace(lim, drive=lim.drive * np.array([[1.0], [1.0], [1.0], [0.4], [1.0]]))
    with pytest.raises(
        InfeasibleError,
        match=r"at s = 0: drive 3z = 170\d\.\d+ N at rest is "
        r"outside \[-1600, 1600\] N \(limits.drive.3z\)",
    ):
        plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=50))


def test_no_allocation_can_carry_the_platform(rigid):
    path = path_from_expressions(*PAPER)
    lim = replace(Limits.defaults(rigid), drive=np.array([[-1500.0, 1500.0]] * 5))
    with pytest.raises(InfeasibleError, match="no allocation can hold the platform at s = 0"):
        plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=50, allocation="free"))


def test_internal_force_of_dc_at_rest_is_infeasible_but_free_is_not(rigid):
    from dynamics.mechanism import Rod

    soft = replace(
        rigid,
        positioners=tuple(
            replace(p, rod=Rod(A=2.75e-3)) if p.name == "3" else p for p in rigid.positioners
        ),
    )
    path = path_from_waypoints(
        [[1.24 + 0.06 * np.sin(5), 5 / 300, 5 / 600], [1.24, 0.0, 0.0]], soft
    )
    lim = Limits.defaults(soft)
    with pytest.raises(
        InfeasibleError,
        match=r"internal force at rest .* exceeds the bound "
        r"r = 500 N",
    ):
        plan(PlanProblem(mechanism=soft, limits=lim, path=path, grid=40))
    # free can shift the load so that the internal force stays within r: the plan
    # holds every limit on the dense re-check at the normal tolerance, at once.
    r = plan(PlanProblem(mechanism=soft, limits=lim, path=path, grid=40, allocation="free"))
    assert r.duration > 0
    assert r.check.ok(5e-3), r.check.worst
    assert r.toppra.backoffs == 0
    assert r.check.infeasible_samples == 0
    assert r.evaluation.internal_force.max() <= lim.internal_force * (1 + 5e-3)


def test_problem_validation_names_the_field(rigid, straight):
    lim = Limits.defaults(rigid)
    with pytest.raises(ConfigError, match="plan.allocation: 'qp'"):
        PlanProblem(mechanism=rigid, limits=lim, path=straight, allocation="qp")
    with pytest.raises(ConfigError, match="plan.grid"):
        PlanProblem(mechanism=rigid, limits=lim, path=straight, grid=1)
    with pytest.raises(ConfigError, match="plan.start_velocity"):
        PlanProblem(mechanism=rigid, limits=lim, path=straight, start_velocity=-1.0)
    with pytest.raises(ConfigError, match="no joint moves"):
        plan(
            PlanProblem(mechanism=rigid, limits=lim, path=path_from_expressions("1.24", "0", "0"))
        )
    with pytest.raises(ConfigError, match="plan.method: unknown method 'nope'; known: toppra"):
        get_planner("nope")
    with pytest.raises(ConfigError, match="plan.method: unknown planner 'nope'"):
        PlanProblem(mechanism=rigid, limits=lim, path=straight, method="nope")
    with pytest.raises(ConfigError, match="plan.goal: required with plan.start"):
        PlanProblem(mechanism=rigid, limits=lim, start=(1.24, 0, 0))
    with pytest.raises(ConfigError, match="path: give either a path"):
        PlanProblem(mechanism=rigid, limits=lim, path=straight, start=(1, 0, 0), goal=(1.2, 0, 0))
    with pytest.raises(ConfigError, match="path: required"):
        PlanProblem(mechanism=rigid, limits=lim)


def test_overshoot_between_grid_points_is_backed_off(rigid):
    # 30 grid points over three periods of the paper's z: toppra's speeds at the
    # grid points leave the joint speeds 18 % too high between them.
    path = path_from_expressions(*PAPER)
    lim = Limits.defaults(rigid)
    raw = plan(
        PlanProblem(mechanism=rigid, limits=lim, path=path, grid=30, backoff=0, violation_tol=1.0)
    )
    assert raw.check.largest_excess > 0.05
    r = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=30))
    assert r.toppra.backoffs >= 1
    assert r.check.ok(5e-3)
    assert r.duration > raw.duration
    with pytest.raises(InfeasibleError, match="after 0 back-offs .* exceeds velocity .*refine"):
        plan(PlanProblem(mechanism=rigid, limits=lim, path=path, grid=30, backoff=0))


def test_free_plan_is_carried_by_a_limit_aware_allocation(rigid):
    from allocation import ALLOCATORS
    from posture_align.errors import SolverError

    def loads(name):  # the lazy registry names every allocation; loading one may fail
        try:
            ALLOCATORS[name]
        except SolverError:
            return False
        return True

    if not any(loads(n) for n in ("polygon", "qp")):
        pytest.skip("no limit-aware allocation loads: the free plan is re-checked with dc")
    path = path_from_waypoints([[1.10, 0.0, 0.0], [1.30, 0.03, -0.02], [1.20, 0.05, 0.01]], rigid)
    lim = replace(
        z_only_limits(rigid, vmax=0.5, amax=10.0),
        drive=np.array(
            [[0.0, 2400.0], [-300.0, 300.0], [0.0, 2400.0], [0.0, 2400.0], [0.0, 2400.0]]
        ),
        internal_force=400.0,
    )
    free = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, allocation="free", grid=150))
    dc = plan(PlanProblem(mechanism=rigid, limits=lim, path=path, allocation="dc", grid=150))
    assert free.recheck_allocation in ("polygon", "qp")
    assert free.check.ok(5e-3)
    assert free.evaluation.drive.max() <= 2400.0 * 1.005
    assert free.evaluation.internal_force.max() <= 400.0 * 1.005
    assert free.duration <= dc.duration * (1 + 1e-6)
