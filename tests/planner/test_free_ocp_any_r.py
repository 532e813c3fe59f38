"""``free`` planning for any redundancy r: TOPPRA against the optimal control, and r = 0.

On a fixed path the two planners solve the same problem by different methods
(TOPPRA: the inner hull of the projected (s̈, ṡ²) set, :func:`planner.free.inner_hull`;
the OCP: the joint forces as decision variables with the exact cone
‖f_int‖ ≤ r, IPOPT), so their durations agree to the discretisation. On a
layout without redundancy (r = 0) the only allocation is the free one.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.mechanism import replace_axes, without_friction
from dynamics.presets import ppps3
from planner.free import GAP_RTOL
from planner.ocp import OcpOptions, OcpProblem, OcpStatus, solve_ocp
from tests.planner.test_free_any_r import machine, path_of, plan, tight_limits

#: Relative agreement of TOPPRA (grid 200) and the OCP (40 nodes) on one path:
#: the issue's 1 % for two discretisations of the same problem.
DURATION_RTOL = 0.01
#: Relative excess of a limit accepted on the dense re-check (the issue's 0.5 %).
LIMIT_TOL = 5e-3
#: The OCP's constraint tolerance on ‖f_int‖ ≤ r (IPOPT's, relative), with margin.
CONE_RTOL = 1e-6
CASES = [("3ppps", 30.0), ("4ppps", 15.0)]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def case(request):
    pytest.importorskip("toppra")
    name, margin = request.param
    mech = machine(name)
    path = path_of(mech, name)
    return name, mech, path, tight_limits(mech, path, margin)


def test_toppra_free_agrees_with_ocp_free_on_a_fixed_path(case):
    """r = 3 and 6: same duration within the discretisation, both re-checked."""
    name, mech, path, lim = case
    toppra = plan(mech, lim, path, "free", grid=200)
    ocp = solve_ocp(mech, lim, OcpProblem(path=path, allocation="free"), OcpOptions(nodes=40))
    assert ocp.status is OcpStatus.OPTIMAL
    assert ocp.guess == "toppra"  # warm-started from the TOPPRA plan, at any r
    assert ocp.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)
    assert toppra.check.ok(LIMIT_TOL), toppra.check.worst
    assert ocp.recheck is not None and ocp.recheck.ok(LIMIT_TOL), ocp.recheck.worst
    # the drives bind: both are slower than the kinematic plan
    loose = replace(lim, drive=lim.drive * 1e6, internal_force=1e9)
    kinematic = plan(mech, loose, path, "dc", grid=200)
    assert min(ocp.T, toppra.duration) > kinematic.duration * 1.05


def test_ocp_free_holds_a_tighter_internal_force_bound_at_any_r(case):
    """The OCP's cone ‖f_int‖ ≤ r at r = 3 and 6 binds, holds, and costs time (warm start
    from the polynomial guess; the fixed-path test above warm-starts from TOPPRA)."""
    name, mech, path, lim = case
    problem = OcpProblem(path=path, allocation="free")
    options = OcpOptions(nodes=30, warm_start="polynomial")
    loose = solve_ocp(mech, lim, problem, options)
    bound = 0.2 * float(loose.internal_force.max())
    tight = solve_ocp(mech, replace(lim, internal_force=bound), problem, options)
    assert loose.guess == tight.guess == "polynomial"
    assert loose.status is tight.status is OcpStatus.OPTIMAL
    assert tight.internal_force.max() <= bound * (1 + CONE_RTOL)
    assert tight.internal_force.max() >= bound * (1 - 1e-3)  # it binds
    assert tight.T > loose.T * (1 + 1e-5)  # a tighter bound is never faster; here it costs
    assert tight.recheck is not None and tight.recheck.ok(LIMIT_TOL), tight.recheck.worst
    # and TOPPRA's free plan agrees with the tighter bound too
    toppra = plan(mech, replace(lim, internal_force=bound), path, "free", grid=200)
    assert tight.T == pytest.approx(toppra.duration, rel=DURATION_RTOL)


def test_free_on_a_layout_without_redundancy_is_its_only_allocation():
    """r = 0: free = dc = mp (one allocation), within the inner hull's tolerance."""
    pytest.importorskip("toppra")
    mech = without_friction(
        replace_axes(ppps3(), Ax={"active": False}, Ay={"active": False}, Bx={"active": False})
    )
    assert mech.redundancy == 0
    path = path_of(mech, "3ppps")
    lim = tight_limits(mech, path, 30.0)
    free = plan(mech, lim, path, "free")
    loose = replace(lim, drive=lim.drive * 1e6, internal_force=1e9)
    kinematic = plan(mech, loose, path, "dc")
    assert free.check.ok(LIMIT_TOL), free.check.worst
    for fixed in ("dc", "mp"):
        other = plan(mech, lim, path, fixed)
        # never faster than the only allocation, slower at most by the hull's tolerance
        assert free.duration >= other.duration * (1 - 1e-9), fixed
        assert free.duration <= other.duration * (1 + GAP_RTOL), fixed
    assert free.duration > kinematic.duration * 1.05  # the drives bind
    np.testing.assert_allclose(free.evaluation.drive.max(axis=0) <= lim.drive[:, 1] * 1.005, True)
