"""The optimal-control planner: optimality against known answers, limits on the exact model.

Node counts are small to keep the suite fast; the tolerances say what the
discretisation costs at those counts.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.limits import Limits
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from planner import PLANNERS, PlanProblem
from planner.ocp import (
    OcpOptions,
    OcpProblem,
    OcpSolver,
    OcpStatus,
    SymbolicPath,
    polynomial_guess,
    solve_ocp,
)
from planner.path import path_from_expressions, path_from_waypoints
from posture_align.errors import ConfigError, InfeasibleError
from tests._helpers import z_only_limits

#: Relative agreement of two optimal durations (the issue's 1 %).
DURATION_RTOL = 0.01
#: Relative excess of a limit accepted on the dense re-check (the issue's 0.5 %).
LIMIT_TOL = 5e-3
START, GOAL = (1.24, 0.0, 0.0), (1.30, 0.03, 0.02)
FAST = OcpOptions(nodes=30, warm_start="polynomial")


def tight_1z(mech, upper=1750.0):
    """Default limits with the 1z drive just above its static share (1700.8 N)."""
    lim = Limits.defaults(mech)
    drive = lim.drive.copy()
    drive[mech.actuator_names.index("1z"), 1] = upper
    return replace(lim, drive=drive)


def test_pure_z_move_takes_the_bang_coast_bang_time(rigid):
    lim = z_only_limits(rigid)
    exact = 0.23 / 0.1 + 0.1 / 0.5  # L / vmax + vmax / amax
    r = solve_ocp(rigid, lim, OcpProblem(start=(1.0, 0, 0), goal=(1.23, 0, 0)), FAST)
    assert r.T == pytest.approx(exact, rel=DURATION_RTOL)
    assert r.T >= exact * (1 - 1e-6)  # never faster than the optimum
    # bang-coast-bang: the rods at their speed limit in the middle, at ±amax at the ends
    mid = np.abs(r.t - r.T / 2) < 0.5
    assert np.allclose(r.qd[mid, 0], 0.1, rtol=1e-4)
    assert r.controls[0, 0] == pytest.approx(0.5, rel=1e-4)
    assert r.controls[-1, 0] == pytest.approx(-0.5, rel=1e-4)
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL)


@pytest.mark.parametrize("allocation", ["dc", "free"])
def test_fixed_path_minimum_time_agrees_with_toppra(rigid, allocation):
    pytest.importorskip("toppra")  # the registry names it whether or not it is installed
    path = path_from_expressions("1.240 + 0.060*sin(3*s)", "3*s/300", "3*s/600")
    lim = Limits.defaults(rigid)
    toppra = PLANNERS["toppra"](
        PlanProblem(mechanism=rigid, limits=lim, path=path, allocation=allocation, grid=200)
    )
    r = solve_ocp(rigid, lim, OcpProblem(path=path, allocation=allocation), OcpOptions(nodes=60))
    assert r.guess == "toppra"
    assert r.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL)
    # rest to rest along the path, from s = 0 to 1
    assert r.states[0, :2] == pytest.approx([0, 0]) and r.states[-1, :2] == pytest.approx([1, 0])


def test_free_path_is_never_slower_than_the_straight_path(rigid):
    lim = Limits.defaults(rigid)
    straight = path_from_waypoints([START, GOAL], rigid)
    fixed = solve_ocp(rigid, lim, OcpProblem(path=straight), FAST)
    free = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL), FAST)
    assert free.T <= fixed.T * (1 + 1e-6)
    np.testing.assert_allclose(free.q[0], START)
    np.testing.assert_allclose(free.q[-1], GOAL, atol=1e-12)
    np.testing.assert_allclose(free.qd[[0, -1]], 0.0, atol=1e-12)


def test_free_allocation_is_never_slower_than_dc_and_uses_the_redundancy(rigid):
    lim = tight_1z(rigid)
    problem = OcpProblem(start=(1.24, 0, 0), goal=(1.30, 0, 0))
    dc = solve_ocp(rigid, lim, replace(problem, allocation="dc"), FAST)
    free = solve_ocp(rigid, lim, replace(problem, allocation="free"), FAST)
    unbounded = solve_ocp(rigid, Limits.defaults(rigid), problem, FAST)
    assert free.T <= dc.T * (1 + 1e-6)
    # dc cannot lift with 0.5 m/s² (1z would need ~1788 N); free shifts load to 2z, 4z.
    assert dc.T > unbounded.T * 1.05
    assert free.T == pytest.approx(unbounded.T, rel=1e-3)
    assert free.internal_force.max() > 20.0
    for r in (dc, free):
        assert r.recheck is not None and r.recheck.ok(LIMIT_TOL), r.recheck.worst


def test_a_tighter_internal_force_bound_is_respected_and_costs_time(rigid):
    loose = tight_1z(rigid)
    tight = replace(loose, internal_force=20.0)
    problem = OcpProblem(start=(1.24, 0, 0), goal=(1.30, 0, 0), allocation="free")
    r_loose = solve_ocp(rigid, loose, problem, FAST)
    r_tight = solve_ocp(rigid, tight, problem, FAST)
    assert r_tight.T >= r_loose.T * (1 - 1e-6)
    assert r_tight.T > r_loose.T * 1.02  # it binds here
    assert r_tight.internal_force.max() <= 20.0 * (1 + 1e-6)
    assert r_tight.recheck is not None and r_tight.recheck.ok(LIMIT_TOL), r_tight.recheck.worst
    assert r_tight.evaluation is not None
    assert r_tight.evaluation.internal_force.max() <= 20.0 * (1 + LIMIT_TOL)


def test_every_limit_holds_on_the_exact_model_with_friction(machine):
    lim = Limits.defaults(machine)
    r = solve_ocp(machine, lim, OcpProblem(start=START, goal=GOAL, allocation="free"), FAST)
    check = r.recheck
    assert check is not None and check.ok(LIMIT_TOL), check.worst
    assert check.samples >= 10 * (r.t.size - 1)
    assert check.allocation in ("polygon", "qp", "dc")
    # An independent evaluation of the planned trajectory (dc): kinematic limits hold.
    ev = inverse_dynamics(machine, r.to_trajectory(10), "dc")
    assert np.abs(ev.joints.v / lim.velocity).max() <= 1 + LIMIT_TOL
    assert np.abs(ev.joints.a / lim.acceleration).max() <= 1 + LIMIT_TOL
    assert np.all(ev.joints.d >= lim.stroke[:, 0]) and np.all(ev.joints.d <= lim.stroke[:, 1])


def test_minimum_effort_at_a_fixed_duration(rigid):
    lim = Limits.defaults(rigid)
    problem = OcpProblem(start=START, goal=GOAL, objective="effort", duration=2.5)
    r = solve_ocp(rigid, lim, problem, FAST)
    assert r.T == pytest.approx(2.5, rel=1e-12)
    # No worse than the quintic rest-to-rest motion of the same duration.
    guess = polynomial_guess(rigid, lim, problem)
    c = guess.t[-1] / 2.5
    t = guess.t / c
    traj = Trajectory.from_arrays(t, guess.q, guess.qd * c, guess.qdd * c**2)
    ev = inverse_dynamics(rigid, traj, "dc")
    quintic = float(np.trapezoid(np.sum(ev.drive**2, axis=1), t))
    assert r.effort <= quintic * (1 + 1e-3)


def test_time_and_energy_trade_off(rigid):
    lim = Limits.defaults(rigid)
    base = OcpProblem(start=START, goal=GOAL)
    fastest = solve_ocp(rigid, lim, base, FAST)
    frugal = solve_ocp(
        rigid,
        lim,
        replace(base, objective="time+energy", weights={"time": 1.0, "energy": 0.05}),
        FAST,
    )
    assert frugal.T >= fastest.T * (1 - 1e-6)
    assert frugal.energy <= fastest.energy * (1 + 1e-6)
    assert frugal.objective_value == pytest.approx(frugal.T + 0.05 * frugal.energy)


def test_jerk_limits_make_the_jerk_the_control_and_hold(rigid):
    lim = Limits.defaults(rigid)
    jerk = {name: 5.0 for name in rigid.joint_names if name.endswith("z")}
    r = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL, jerk=jerk), FAST)
    plain = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL), FAST)
    assert r.control == "jerk"
    assert r.T > plain.T
    assert r.recheck is not None and r.recheck.jerk is not None
    assert r.recheck.ok(LIMIT_TOL), r.recheck.worst
    np.testing.assert_allclose(r.qdd[[0, -1]], 0.0, atol=1e-12)  # at rest, no jump


def test_via_pose_is_passed_and_costs_time(rigid):
    lim = Limits.defaults(rigid)
    via = (1.28, 0.0, 0.02)
    direct = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL), FAST)
    r = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL, via=[via]), FAST)
    assert r.phase_durations.size == 2
    k = int(np.argmin(np.abs(r.t - r.phase_durations[0])))
    np.testing.assert_allclose(r.q[k], via, atol=1e-12)
    assert r.T >= direct.T * (1 - 1e-6)
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL), r.recheck.worst


def test_trajectory_is_the_exact_motion_of_the_nodes(rigid):
    r = solve_ocp(rigid, Limits.defaults(rigid), OcpProblem(start=START, goal=GOAL), FAST)
    traj = r.to_trajectory(1)
    np.testing.assert_allclose(traj.t, r.t)
    np.testing.assert_allclose(traj.q, r.q, atol=1e-12)
    np.testing.assert_allclose(traj.qd, r.qd, atol=1e-12)
    dense = r.to_trajectory(40)
    fd = np.gradient(dense.q, dense.t, axis=0)
    np.testing.assert_allclose(fd[1:-1], dense.qd[1:-1], atol=2e-4)


def test_a_start_that_cannot_be_held_is_infeasible_before_solving(rigid):
    lim = Limits.defaults(rigid)
    drive = lim.drive.copy()
    drive[rigid.actuator_names.index("1z"), 1] = 1000.0  # below its static share, 1700.8 N
    with pytest.raises(InfeasibleError, match=r"held at rest at the start pose.*drive 1z = 1700"):
        OcpSolver(rigid, replace(lim, drive=drive), OcpProblem(start=START, goal=GOAL), FAST)


def test_an_infeasible_duration_reports_ipopt_status_and_the_blocking_limit(rigid):
    lim = Limits.defaults(rigid)
    problem = OcpProblem(start=START, goal=GOAL, objective="effort", duration=0.3)
    solver = OcpSolver(rigid, lim, problem, FAST)  # the move needs 1.55 s
    with pytest.raises(
        InfeasibleError,
        match=r"IPOPT stopped with status \w+.*what blocks.*(velocity|acceleration)",
    ):
        solver.solve()


@pytest.mark.parametrize(
    ("problem", "message"),
    [
        (OcpProblem(start=START, goal=GOAL, duration=2.0), "plan.duration"),
        (OcpProblem(start=START, goal=GOAL, objective="effort"), "plan.duration"),
        (OcpProblem(start=START, goal=GOAL, allocation="wpinv"), "plan.allocation"),
        (OcpProblem(start=START, goal=GOAL, objective="speed"), "plan.objective"),
        (OcpProblem(start=START, goal=(1.60, 0, 0)), r"plan.goal .*stroke"),
        (OcpProblem(start=START), "plan.goal"),
        (OcpProblem(start=START, goal=GOAL, weights={"power": 1.0}), "plan.weights.power"),
        (OcpProblem(start=START, goal=GOAL, jerk={"9z": 1.0}), "unknown joint"),
    ],
)
def test_bad_problems_are_config_errors(rigid, problem, message):
    with pytest.raises(ConfigError, match=message):
        OcpSolver(rigid, Limits.defaults(rigid), problem, FAST)


@pytest.mark.parametrize("end", ["start_velocity", "end_velocity"])
def test_a_moving_start_or_end_is_refused_by_the_optimal_control_not_planned_from_rest(
    rigid, end
):
    path = path_from_expressions("1.240 + 0.060*sin(3*s)", "3*s/300", "3*s/600")
    lim = Limits.defaults(rigid)
    with pytest.raises(ConfigError, match=rf"plan.{end}: 5.0, but method 'ocp' plans rest"):
        PlanProblem(mechanism=rigid, limits=lim, path=path, method="ocp", **{end: 5.0})
    # toppra takes it
    moving = PlanProblem(mechanism=rigid, limits=lim, path=path, **{end: 0.05}, grid=50)
    assert PLANNERS["toppra"](moving).sd[0 if end == "start_velocity" else -1] == pytest.approx(
        0.05
    )


@pytest.mark.parametrize("kind", ["waypoints", "expression"])
def test_symbolic_path_is_the_path(rigid, kind):
    if kind == "waypoints":  # 7 points: a quintic not-a-knot spline
        pts = [[1.24 + 0.01 * k, 0.004 * np.sin(k), 0.003 * k] for k in range(7)]
        path = path_from_waypoints(pts, rigid)
    else:
        path = path_from_expressions("1.24 + 0.05*s**2", "0.02*sin(2*s)", "exp(s)/100 - 0.01")
    sym = SymbolicPath(path)
    s = np.random.default_rng(1).uniform(0, 1, 50)
    exact = path.evaluate(s)
    jet = sym.jet(s)
    # exact up to rounding (the Hermite pieces of a quintic spline are the spline)
    for k, ref in enumerate((exact.q, exact.dq, exact.ddq)):
        np.testing.assert_allclose(jet[k], ref, rtol=0, atol=1e-8 * max(1.0, np.abs(ref).max()))


def test_fixed_path_with_jerk_limits(rigid):
    path = path_from_waypoints([START, (1.27, 0.01, 0.0), GOAL], rigid)
    lim = Limits.defaults(rigid)
    jerk = np.full(len(rigid.joint_names), 5.0)
    r = solve_ocp(rigid, lim, OcpProblem(path=path, jerk=jerk), FAST)
    assert r.control == "jerk" and r.states.shape[1] == 3  # s, ṡ, s̈
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL), r.recheck.worst
    # the nodes lie on the path
    np.testing.assert_allclose(r.q, path.evaluate(r.states[:, 0]).q, atol=1e-9)


@pytest.mark.parametrize(
    ("allocation", "objective"), [("free", "time"), ("dc", "time+effort"), ("free", "time+energy")]
)
def test_assembled_derivatives_equal_casadi_ad_of_the_whole_problem(
    machine, allocation, objective
):
    """The per-block gradient, Jacobian and Hessian, scattered, are those of the NLP."""
    import casadi as ca

    problem = OcpProblem(
        start=START,
        goal=GOAL,
        via=[(1.27, 0.01, 0.01)],  # two phases: two durations, shared by the nodes' terms
        allocation=allocation,
        objective=objective,
    )
    solver = OcpSolver(machine, Limits.defaults(machine), problem, OcpOptions(nodes=7))
    nlp = solver._nlp
    rng = np.random.default_rng(0)
    x0 = solver.initial_point() * (1 + 0.01 * rng.standard_normal(nlp.x.shape[0]))
    p = np.array([0.7, 1.0, 1e-8, 1e-3, 1e-6])
    lam_f, lam_g = 0.9, rng.standard_normal(nlp.g.shape[0])
    lam = ca.MX.sym("lam", nlp.g.shape[0])
    sigma = ca.MX.sym("sigma")
    lagrangian = sigma * nlp.f + ca.dot(lam, nlp.g)
    reference = ca.Function(
        "reference",
        [nlp.x, nlp.p, sigma, lam],
        [
            ca.gradient(nlp.f, nlp.x),
            ca.jacobian(nlp.g, nlp.x),
            ca.triu(ca.hessian(lagrangian, nlp.x)[0]),
        ],
    )
    grad, jac, hess = (np.array(ca.densify(v)) for v in reference(x0, p, lam_f, lam_g))
    np.testing.assert_allclose(np.array(nlp.grad_f(x0, p)[1]), grad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        np.array(ca.densify(nlp.jac_g(x0, p)[1])), jac, rtol=1e-9, atol=1e-9
    )
    ours = np.array(ca.densify(nlp.hess_lag(x0, p, lam_f, lam_g)))
    np.testing.assert_allclose(ours, hess, rtol=1e-8, atol=1e-8 * np.abs(hess).max())


def test_free_allocation_runs_with_a_y_actuator_when_every_drive_bound_is_given(rigid):
    """Regression: the free OCP on a machine with a y drive, all bounds given by the user.

    The default bounds were once computed before the user's, and failed for a
    layout whose defaults the user had replaced.
    """
    from dynamics.mechanism import replace_axes

    mech = replace_axes(rigid, **{"3y": {"active": True}, "2x": {"active": False}})
    assert "3y" in mech.actuator_names and "2x" not in mech.actuator_names
    bounds = np.array([[-2500.0, 2500.0]] * len(mech.actuator_names))
    lim = replace(Limits.defaults(mech), drive=bounds)
    problem = OcpProblem(start=[1.24, 0.0, 0.0], goal=[1.27, 0.01, 0.005], allocation="free")
    r = solve_ocp(mech, lim, problem, OcpOptions(nodes=20))
    assert r.status is OcpStatus.OPTIMAL
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL)
    assert np.all(np.abs(r.drive) <= 2500.0 * (1 + LIMIT_TOL))


def test_the_polynomial_guess_rises_along_the_shared_quintic_hermite():
    """σ, σ', σ'' of the guess are the row of y1 of QUINTIC_HERMITE and its derivatives."""
    from dynamics.hermite import QUINTIC_HERMITE, horner
    from planner.ocp.guess import RISE, _quintic

    np.testing.assert_array_equal(RISE, QUINTIC_HERMITE[3])
    u = np.linspace(0.0, 1.0, 1001)
    dc = RISE[1:] * np.arange(1.0, 6.0)
    ddc = dc[1:] * np.arange(1.0, 5.0)
    for got, want in zip(
        _quintic(u), (horner(RISE, u), horner(dc, u), horner(ddc, u)), strict=True
    ):
        # rounding of a quintic with coefficients up to 60 on [0, 1]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def test_the_dense_samples_end_at_the_last_nodes_state_exactly(rigid):
    """At a rest end the last sample's rates are 0, not the last interval's polynomial at its end
    (1e-20, whose sign made the Coulomb friction of the re-check slide at rest)."""
    lim = Limits.defaults(rigid)
    r = solve_ocp(rigid, lim, OcpProblem(start=START, goal=GOAL), FAST)
    d = r.dense(10)
    assert np.all(d["qd"][-1] == 0.0) and d["t"][-1] == r.t[-1]
    np.testing.assert_array_equal(d["q"][-1], r.states[-1, : d["q"].shape[1]])
    path = path_from_expressions("1.240 + 0.060*sin(3*s)", "3*s/300", "3*s/600")
    along = solve_ocp(rigid, lim, OcpProblem(path=path), FAST)
    d = along.dense(10)
    assert d["sd"][-1] == 0.0 and d["s"][-1] == along.states[-1, 0]


def test_a_jerk_limit_not_above_zero_is_named_by_its_joint():
    from dynamics.presets import wang2023
    from planner.ocp.spec import jerk_limits

    mech = wang2023()
    with pytest.raises(ConfigError, match=r"^plan\.jerk\.1z = -2\.0; plan\.jerk\.3z = 0\.0: "
                       r"expected a jerk limit > 0 in m/s³$"):
        jerk_limits(mech, {"1z": -2.0, "3z": 0.0, "2z": 1.0})
    assert jerk_limits(mech, {"2z": 1.0})[mech.joint_index("2z")] == 1.0
