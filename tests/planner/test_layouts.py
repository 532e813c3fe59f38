"""Planning on layouts other than the paper's (MODEL.md §8): 3ppps, 4ppps, an implicit closure.

A 6-DOF machine has no closure: its path is in all six coordinates. TOPPRA
and the optimal control must agree there as on the paper's machine
(tests/planner/test_ocp.py), hold every limit on the dense re-check, and
the CasADi model must be the numpy model to rounding.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from dynamics.closure import ClosedCoordinates, Closure
from dynamics.limits import Limits
from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import ppps3, ppps4, wang2023
from dynamics.trajectory import Trajectory
from planner import PLANNERS, PlanProblem
from planner.casadi_model import CasadiModel
from planner.implicit_pose import implicit_pose_expr
from planner.ocp import OcpOptions, OcpProblem, solve_ocp
from planner.path import path_from_expressions
from posture_align.errors import ConfigError
from tests._helpers import CASADI_RTOL, mapped

#: Relative agreement of two optimal durations (the issue's 1 %).
DURATION_RTOL = 0.01
#: Relative excess of a limit accepted on the dense re-check (plan.violation_tol).
LIMIT_TOL = 5e-3
#: A short move of 3ppps in its six coordinates from the home pose (m, rad).
MOVE_3PPPS = {
    "x": "0.02*s",
    "y": "-0.01*s",
    "z": "1.2 + 0.03*s",
    "alpha": "0.01*s",
    "beta": "-0.01*s",
    "gamma": "0.02*s",
}


@pytest.fixture(scope="module")
def rigid3():
    return without_friction(ppps3())


def short_path(mech, move=MOVE_3PPPS):
    names = mech.coordinates.names
    return path_from_expressions(*[move[n] for n in names], coordinates=mech.coordinates)


def kinematic_bound(mech, lim, path):
    """Rest-to-rest lower bound from each joint's net travel at its own v, a limits, s."""
    from planner.path import joint_displacements

    d = joint_displacements(mech, path.evaluate(np.array([0.0, 1.0])).q)
    travel = np.abs(d[1] - d[0])
    v, a = lim.velocity, lim.acceleration
    bang = np.where(travel >= v * v / a, travel / v + v / a, 2 * np.sqrt(travel / a))
    return float(bang.max())


@pytest.fixture(scope="module")
def plans(rigid3):
    pytest.importorskip("toppra")
    lim = Limits.defaults(rigid3)
    path = short_path(rigid3)
    toppra = PLANNERS["toppra"](
        PlanProblem(mechanism=rigid3, limits=lim, path=path, allocation="dc", grid=100)
    )
    ocp = solve_ocp(rigid3, lim, OcpProblem(path=path, allocation="dc"), OcpOptions(nodes=30))
    return lim, path, toppra, ocp


def test_toppra_and_ocp_on_3ppps_agree_and_hold_every_limit(rigid3, plans):
    lim, path, toppra, ocp = plans
    bound = kinematic_bound(rigid3, lim, path)
    assert toppra.duration >= bound * (1 - 1e-6)
    assert ocp.T >= bound * (1 - 1e-6)
    assert toppra.check.ok(LIMIT_TOL), toppra.check.worst
    assert ocp.recheck is not None and ocp.recheck.ok(LIMIT_TOL), ocp.recheck.worst
    assert ocp.guess == "toppra"
    assert ocp.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)


@pytest.mark.parametrize("allocation", ["mp", "wpinv", "dc-full"])
def test_toppra_on_3ppps_with_every_fixed_allocation(rigid3, allocation):
    pytest.importorskip("toppra")
    lim = Limits.defaults(rigid3)
    r = PLANNERS["toppra"](
        PlanProblem(
            mechanism=rigid3, limits=lim, path=short_path(rigid3), allocation=allocation, grid=60
        )
    )
    assert r.check.ok(LIMIT_TOL), r.check.worst


def test_toppra_on_4ppps_holds_a_binding_internal_force_bound():
    """r = 6: the internal-force bound of a fixed allocation binds and is held."""
    pytest.importorskip("toppra")
    mech = without_friction(ppps4())
    move = {
        "x": "-2.205 + 0.02*s",
        "y": "1.025 - 0.01*s",
        "z": "1.24 + 0.03*s",
        "alpha": "0.01*s",
        "beta": "-0.01*s",
        "gamma": "0.005*s",
    }
    path = short_path(mech, move)
    lim = Limits.defaults(mech)
    loose = PLANNERS["toppra"](PlanProblem(mechanism=mech, limits=lim, path=path, grid=60))
    assert loose.check.ok(LIMIT_TOL), loose.check.worst
    assert loose.evaluation.internal_force.max() > 0.5
    tight = replace(lim, internal_force=0.9 * float(loose.evaluation.internal_force.max()))
    slow = PLANNERS["toppra"](PlanProblem(mechanism=mech, limits=tight, path=path, grid=60))
    assert slow.duration > loose.duration * (1 + 1e-3)
    assert slow.check.ok(LIMIT_TOL), slow.check.worst
    # The OCP holds the (here tiny, 7 N) internal-force bound at its nodes
    # only; on the loose limits it agrees with TOPPRA and holds every limit.
    ocp = solve_ocp(mech, lim, OcpProblem(path=path, allocation="dc"), OcpOptions(nodes=30))
    assert ocp.T == pytest.approx(loose.duration, rel=DURATION_RTOL)
    assert ocp.recheck is not None and ocp.recheck.ok(LIMIT_TOL), ocp.recheck.worst


def test_casadi_model_is_the_numpy_model_on_3ppps():
    mech = ppps3()  # with its (assumed) friction
    rng = np.random.default_rng(0)
    n = 20
    home = np.array([0.0, 0.0, 1.2, 0.0, 0.0, 0.0])
    q = home + rng.uniform(-1, 1, (n, 6)) * [0.05, 0.05, 0.1, 0.05, 0.05, 0.05]
    qd = rng.uniform(-1, 1, (n, 6)) * [0.04, 0.04, 0.08, 0.02, 0.02, 0.02]
    qdd = rng.uniform(-1, 1, (n, 6)) * 0.3
    traj = Trajectory.from_arrays(np.arange(n), q, qd, qdd, coordinates=mech.coordinates)
    ref = inverse_dynamics(without_friction(mech), traj, "dc")
    model = CasadiModel(without_friction(mech))
    d, v, a = mapped(model.kinematics, n, q, qd, qdd)
    np.testing.assert_allclose(d, ref.joints.d, rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, ref.joints.v, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a, ref.joints.a, rtol=0, atol=1e-13)
    out = mapped(model.dynamics, n, q, qd, qdd, ref.f)
    scale = np.abs(ref.drive).max()
    np.testing.assert_allclose(out[0], ref.drive, rtol=0, atol=CASADI_RTOL * scale)
    np.testing.assert_allclose(out[1], 0.0, atol=CASADI_RTOL * scale)  # G f = w


def test_a_polygon_recheck_refuses_r_other_than_2_by_name(rigid3):
    lim = Limits.defaults(rigid3)
    path = short_path(rigid3)
    with pytest.raises(
        ConfigError, match=r"plan.recheck_allocation: 'polygon' needs .* r = 9 - 6 = 3"
    ):
        PlanProblem(
            mechanism=rigid3, limits=lim, path=path, method="ocp", allocation="free",
            recheck_allocation="polygon",
        )  # fmt: skip


def test_ocp_free_on_3ppps_is_rechecked_by_a_limit_aware_allocation_of_any_r(rigid3):
    lim = Limits.defaults(rigid3)
    start = {"x": 0.0, "y": 0.0, "z": 1.2, "alpha": 0.0, "beta": 0.0, "gamma": 0.0}
    goal = dict(start, z=1.23, gamma=0.01)
    r = solve_ocp(
        rigid3, lim, OcpProblem(start=start, goal=goal, allocation="free"), OcpOptions(nodes=20)
    )
    assert r.recheck is not None and r.recheck.ok(LIMIT_TOL), r.recheck.worst
    assert r.evaluation is not None and r.evaluation.method != "polygon"


def implicit_closure():
    """The paper's closure with S2 0.3 m deeper: S2·y = 0 then ties γ to α and β implicitly."""
    c = wang2023().closure
    anchors = np.array(c.anchors)
    anchors[1, 2] -= 0.3
    return Closure(np.array(c.origins), anchors, tuple(c.held))


def test_an_implicit_closure_is_solved_exactly_and_differentiably():
    closure = implicit_closure()
    names = ("z", "alpha", "beta")
    q, qd, qdd = (ca.SX.sym(n, 3) for n in ("q", "qd", "qdd"))
    P, R, _ = implicit_pose_expr(names, closure, q)
    pose = ca.vertcat(*P, *[R[i][j] for i in range(3) for j in range(3)])
    rate = ca.jtimes(pose, q, qd)
    accel = ca.jtimes(rate, q, qd) + ca.jtimes(pose, q, qdd)
    fn = ca.Function("pose", [q, qd, qdd], [pose, rate, accel])
    rng = np.random.default_rng(1)
    n = 20
    Q = np.column_stack([1.24 + rng.uniform(-0.05, 0.05, n), rng.uniform(-0.1, 0.1, (n, 2))])
    Qd, Qdd = rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)) * 0.1
    ref = ClosedCoordinates(closure, names).solve(Q, Qd, Qdd)
    assert np.abs(ref.q[:, 5]).max() > 1e-3  # γ really is tied
    X, V, A = (np.array(m).T for m in fn.map(n)(Q.T, Qd.T, Qdd.T))
    np.testing.assert_allclose(X[:, :3], ref.q[:, :3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(X[:, 3:], ref.R.reshape(n, 9), rtol=0, atol=1e-14)
    np.testing.assert_allclose(V[:, :3], ref.qd[:, :3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(A[:, :3], ref.qdd[:, :3], rtol=0, atol=1e-14)


def test_a_choice_the_closure_does_not_fix_is_refused_by_name():
    with pytest.raises(
        ConfigError, match=r"coordinates: z alpha beta are 3; the closure leaves 6"
    ):
        implicit_pose_expr(("z", "alpha", "beta"), ppps3().closure, ca.SX.sym("q", 3))


def yaw_from_closure():
    """3ppps with B's y axis removed (stack x, z): 5 DOF, γ follows from S_B·y = 0 implicitly."""
    mech = without_friction(ppps3())
    b = mech.positioners[1]
    axes = tuple(a for a in b.axes if a.direction != "y")
    return replace(
        mech, positioners=(mech.positioners[0], replace(b, axes=axes), mech.positioners[2])
    )


def test_casadi_model_is_the_numpy_model_with_the_yaw_from_closure():
    mech = yaw_from_closure()
    assert mech.coordinates.names == ("x", "y", "z", "alpha", "beta")
    rng = np.random.default_rng(2)
    n = 10
    q = np.array([0.0, 0.0, 1.2, 0.0, 0.0]) + rng.uniform(-0.03, 0.03, (n, 5))
    qd, qdd = rng.uniform(-0.03, 0.03, (n, 5)), rng.uniform(-0.2, 0.2, (n, 5))
    traj = Trajectory.from_arrays(np.arange(n), q, qd, qdd, coordinates=mech.coordinates)
    ref = inverse_dynamics(mech, traj, "dc")
    model = CasadiModel(mech)
    d, v, a = mapped(model.kinematics, n, q, qd, qdd)
    np.testing.assert_allclose(d, ref.joints.d, rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, ref.joints.v, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a, ref.joints.a, rtol=0, atol=1e-13)
    out = mapped(model.dynamics, n, q, qd, qdd, ref.f)
    scale = np.abs(ref.drive).max()
    np.testing.assert_allclose(out[0], ref.drive, rtol=0, atol=CASADI_RTOL * scale)


def test_toppra_and_ocp_agree_with_the_yaw_from_closure():
    pytest.importorskip("toppra")
    mech = yaw_from_closure()
    lim = Limits.defaults(mech)
    path = short_path(mech)
    toppra = PLANNERS["toppra"](
        PlanProblem(mechanism=mech, limits=lim, path=path, allocation="dc", grid=100)
    )
    ocp = solve_ocp(mech, lim, OcpProblem(path=path, allocation="dc"), OcpOptions(nodes=30))
    assert toppra.duration >= kinematic_bound(mech, lim, path) * (1 - 1e-6)
    assert toppra.check.ok(LIMIT_TOL) and ocp.recheck is not None and ocp.recheck.ok(LIMIT_TOL)
    assert ocp.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)


def test_a_binding_drive_bound_on_3ppps_costs_time_and_the_planners_agree(rigid3):
    """Cz (2401 N at rest) bounded at 2430 N: the drives, not the joints, set the pace."""
    pytest.importorskip("toppra")
    lim = Limits.defaults(rigid3)
    drive = lim.drive.copy()
    k = rigid3.actuator_names.index("Cz")
    drive[k, 1] = 2430.0
    tight = replace(lim, drive=drive)
    path = short_path(rigid3)
    toppra = PLANNERS["toppra"](
        PlanProblem(mechanism=rigid3, limits=tight, path=path, allocation="dc", grid=100)
    )
    dc = solve_ocp(rigid3, tight, OcpProblem(path=path, allocation="dc"), OcpOptions(nodes=30))
    free = solve_ocp(rigid3, tight, OcpProblem(path=path, allocation="free"), OcpOptions(nodes=30))
    assert toppra.duration > 1.1 * kinematic_bound(rigid3, tight, path)
    assert toppra.evaluation.drive[:, k].max() == pytest.approx(2430.0, rel=LIMIT_TOL)
    assert dc.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)
    assert free.T <= dc.T * (1 + 1e-6)
    for r in (dc, free):
        assert r.recheck is not None and r.recheck.ok(LIMIT_TOL), r.recheck.worst
