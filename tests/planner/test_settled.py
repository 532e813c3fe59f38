"""The friction certificate: a plan proven to repeat on its folded rows is not planned again.

The certificate (:mod:`planner.settled`) claims that when the fold changes only
slack rows, toppra would return the same plan. These tests plan again anyway,
with the certificate switched off, and compare: toppra itself is the second
path. They also check the certificate refuses a fold that moves a binding row
(the case where friction matters, with binding drive bounds, is
``tests/planner/test_toppra.py::test_friction_iteration_converges``).
"""

import numpy as np
import pytest

import planner.toppra_ as toppra_planner
from dynamics.limits import Limits
from dynamics.presets import preset, wang2023
from planner import PlanProblem, get_planner
from planner.constraints import Rows
from planner.path import path_from_expressions, path_from_waypoints
from planner.settled import CERTIFICATE_SLACK, fold_keeps_plan
from planner.stage import Stage
from tests._helpers import z_only_limits

pytest.importorskip("toppra")
plan = get_planner("toppra")
PAPER = ("1.240 + 0.060*sin(20*s)", "20*s/300", "20*s/600")


def _replanned(monkeypatch, problem):
    with monkeypatch.context() as m:
        m.setattr(toppra_planner, "settle_without_plan", lambda *a, **k: False)
        return plan(problem)


def _same_plan(certified, again):
    """The certified plan is the one toppra returns when made to plan again."""
    assert certified.toppra.friction_certified
    assert certified.toppra.friction_iterations == 1
    assert certified.toppra.friction_converged
    assert not again.toppra.friction_certified
    assert again.toppra.friction_iterations == 2
    assert certified.toppra.backoffs == again.toppra.backoffs
    # the second plan is the first one: same duration, speeds and phase plane
    assert again.toppra.durations[1] == pytest.approx(again.toppra.durations[0], rel=1e-12)
    assert certified.duration == pytest.approx(again.duration, rel=1e-12)
    np.testing.assert_allclose(certified.sd, again.sd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        certified.toppra.controllable, again.toppra.controllable, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        certified.toppra.max_velocity, again.toppra.max_velocity, rtol=1e-12
    )
    assert certified.toppra.binding == again.toppra.binding
    assert certified.solver_status == again.solver_status
    np.testing.assert_allclose(
        certified.evaluation.drive, again.evaluation.drive, rtol=1e-12, atol=1e-9
    )
    assert certified.check.ok(5e-3) and again.check.ok(5e-3)


SHORT_MOVES = {
    "3ppps": dict(
        x="0.02*s", y="-0.01*s", z="1.2 + 0.03*s", alpha="0.01*s", beta="-0.01*s", gamma="0.02*s"
    ),
}


@pytest.mark.parametrize(
    ("grid", "allocation", "backoffs"),
    [(300, "dc", 0), (300, "free", 0), (150, "dc", 1)],
)
def test_certified_plan_is_the_plan_toppra_gives_again(
    machine, monkeypatch, grid, allocation, backoffs
):
    # without a back-off the certified stage (ṡ², K, instance) is the result's;
    # with one, the back-off's plan starts from the certified evaluation's fold
    problem = PlanProblem(
        mechanism=machine,
        limits=Limits.defaults(machine),
        path=path_from_expressions(*PAPER),
        grid=grid,
        allocation=allocation,
    )
    certified = plan(problem)
    assert certified.toppra.backoffs == backoffs
    _same_plan(certified, _replanned(monkeypatch, problem))


def test_certified_free_plan_at_r3_and_a_moving_end(monkeypatch):
    m = preset("3ppps")
    move = SHORT_MOVES["3ppps"]
    path = path_from_expressions(
        *[move[n] for n in m.coordinates.names], coordinates=m.coordinates
    )
    problem = PlanProblem(
        mechanism=m, limits=Limits.defaults(m), path=path, grid=80, allocation="free"
    )
    _same_plan(plan(problem), _replanned(monkeypatch, problem))
    straight = path_from_waypoints([[1.0, 0, 0], [1.23, 0, 0]], wang2023())
    moving = PlanProblem(
        mechanism=wang2023(),
        limits=z_only_limits(wang2023()),
        path=straight,
        grid=100,
        start_velocity=0.2,
        end_velocity=0.3,
    )
    certified = plan(moving)
    assert certified.sd[-1] == pytest.approx(0.3, rel=1e-9)
    _same_plan(certified, _replanned(monkeypatch, moving))


def _stage(C, scale=None):
    n, k = C.shape
    A = np.ones((n, k))
    B = np.zeros((n, k))
    rows = Rows(
        A,
        B,
        C,
        np.ones((n, k)) if scale is None else scale,
        np.zeros((n, k), dtype=np.intp),
        ("row",),
    )
    return Stage(rows, np.full(n, 10.0), np.zeros(n, dtype=np.intp))


def test_fold_keeps_plan_needs_every_changed_entry_slack():
    s = np.linspace(0.0, 1.0, 5)
    x = np.array([0.0, 1.0, 2.0, 1.0, 0.0])  # u = ±2 on the segments
    # row: u ≤ C. Binding where C = 2 on an accelerating segment's ends.
    C = np.full((5, 2), 3.0)
    C[:, 0] = 2.0  # column 0 binds on segments 0 and 1
    before = _stage(C)
    # fold moves only column 1, slack by 1 (relative to scale 1): certified
    C1 = C.copy()
    C1[:, 1] = 2.5
    assert fold_keeps_plan(before, _stage(C1), s, x)
    # a move that brings the changed entry within the margin of binding: refused
    C2 = C.copy()
    C2[2, 1] = 2.0 + 0.5 * CERTIFICATE_SLACK
    assert not fold_keeps_plan(before, _stage(C2), s, x)
    # a move of the binding column, however small: refused
    C3 = C.copy()
    C3[1, 0] = 2.0 + 1e-12
    assert not fold_keeps_plan(before, _stage(C3), s, x)
    # a changed entry that is binding only before the fold: refused
    C4 = C.copy()
    C4[1, 0] = 5.0
    assert not fold_keeps_plan(before, _stage(C4), s, x)
    # nothing changed: certified
    assert fold_keeps_plan(before, _stage(C.copy()), s, x)


def test_fold_keeps_plan_refuses_non_finite_and_unscaled_entries():
    s = np.linspace(0.0, 1.0, 5)
    x = np.array([0.0, 1.0, 2.0, 1.0, 0.0])
    C = np.full((5, 2), 3.0)
    before = _stage(C)
    nan = C.copy()
    nan[3, 1] = np.nan
    assert not fold_keeps_plan(before, _stage(nan), s, x)
    # a row of zero scale: any slack divided by it looks large
    scale = np.ones((5, 2))
    scale[:, 1] = 0.0
    moved = C.copy()
    moved[2, 1] = 2.0 + 1e-14
    assert not fold_keeps_plan(_stage(C, scale), _stage(moved, scale), s, x)
    # the same move with a positive scale is certified (it is slack by 1)
    moved[2, 1] = 3.5
    assert fold_keeps_plan(_stage(C), _stage(moved), s, x)


def test_fold_keeps_plan_refuses_other_row_sets():
    s = np.linspace(0.0, 1.0, 5)
    x = np.array([0.0, 1.0, 2.0, 1.0, 0.0])
    C = np.full((5, 2), 3.0)
    before = _stage(C)
    assert not fold_keeps_plan(before, _stage(np.full((5, 3), 3.0)), s, x)
    other = _stage(C.copy())
    other.xmax = other.xmax * 0.5
    assert not fold_keeps_plan(before, other, s, x)
    assert not fold_keeps_plan(before, _stage(C.copy(), scale=np.full((5, 2), 2.0)), s, x)


def test_a_plan_pickles_and_copies_with_its_phase_plane(machine):
    import copy
    import pickle

    problem = PlanProblem(
        mechanism=machine,
        limits=Limits.defaults(machine),
        path=path_from_expressions(*PAPER),
        grid=120,
    )
    r = plan(problem)
    back = pickle.loads(pickle.dumps(r))  # the solver instance does not pickle: the sets do
    np.testing.assert_array_equal(back.toppra.max_velocity, r.toppra.max_velocity)
    np.testing.assert_array_equal(back.toppra.controllable, r.toppra.controllable)
    np.testing.assert_array_equal(back.sd, r.sd)
    again = copy.deepcopy(plan(problem).toppra)
    np.testing.assert_array_equal(again.controllable, r.toppra.controllable)
    assert r.toppra.phase._instance is None  # released once both sets were read
