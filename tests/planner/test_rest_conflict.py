"""Naming what to relax when no allocation holds the platform at rest (planner.rest_conflict)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import linprog

import planner.rest_conflict as rc

INF = np.inf


def point(D, lower, upper, radius=INF):
    """One grid point of drives c + D λ (c = 0), bounds per drive, ‖λ‖ ≤ radius."""
    D = np.asarray(D, float)
    n = D.shape[0]
    coef = SimpleNamespace(
        s=np.array([0.25]),
        drive_c=np.zeros((1, n)),
        drive_per_lambda=D[None],
        actuator_names=[chr(ord("a") + k) for k in range(n)],
    )
    limits = SimpleNamespace(
        drive_lower=np.asarray(lower, float)[None],
        drive_upper=np.asarray(upper, float)[None],
        internal_force=np.array([radius]),
    )
    return coef, limits


def feasible(D, lower, upper, members):
    """scipy's LP (HiGHS), no bound on λ: whether some λ meets every member's bounds."""
    D, lo, up = np.asarray(D, float), np.asarray(lower, float), np.asarray(upper, float)
    rows, rhs = [], []
    for a in members:
        if np.isfinite(up[a]):
            rows.append(D[a])
            rhs.append(up[a])
        if np.isfinite(lo[a]):
            rows.append(-D[a])
            rhs.append(-lo[a])
    res = linprog(np.zeros(D.shape[1]), A_ub=rows, b_ub=rhs, bounds=(None, None))
    assert res.status in (0, 2), res.message
    return res.status == 0


# a, b: λ1 ≥ 1 and λ1 ≤ −1; c, d, e: λ2 ≥ 1, λ1 − λ2 ≥ 1, λ1 + λ2 ≤ 0 (two conflicts apart)
D2 = [[1, 0], [1, 0], [0, 1], [1, -1], [1, 1]]
LO2 = [1, -INF, 1, 1, -INF]
UP2 = [INF, -1, INF, INF, 0]


def test_two_conflicts_apart_are_both_named():
    """A deletion filter alone names one minimal set; relaxing one of its bounds would not
    do, as the other set conflicts on its own: both are named, each checked by an LP."""
    coef, limits = point(D2, LO2, UP2)
    sets = rc.conflicting_drives(coef, limits, 0)
    assert sorted(map(sorted, sets)) == [[0, 1], [2, 3, 4]]
    for members in sets:
        assert not feasible(D2, LO2, UP2, members)
        for drop in members:  # minimal: any one dropped, the rest hold
            assert feasible(D2, LO2, UP2, [m for m in members if m != drop])
    text = rc.rest_conflict_message(coef, limits, 0)
    assert "drives a b cannot all" in text and "drives c d e cannot all" in text, text
    assert text.endswith("relax one bound in each of these 2 sets"), text
    assert "whatever the internal force" in text


def test_a_solver_failure_gives_the_verdict_without_a_culprit(monkeypatch):
    coef, limits = point(D2, LO2, UP2)

    def failing(*args, **kwargs):
        raise RuntimeError("Clarabel: NumericalError")

    monkeypatch.setattr(rc, "rest_margin", failing)
    text = rc.rest_conflict_message(coef, limits, 0)
    assert "leave no margin at rest" in text and "a b c d e" in text


def test_an_infinite_internal_force_bound_is_no_bound():
    """One drive within reach, 0 ≤ λ1 ≤ 10, and an infinite radius: no conflict (Clarabel
    made no progress on the infinite cone before, and that read as one)."""
    coef, limits = point([[1.0, 0.0]], [0.0], [10.0], radius=INF)
    assert rc.conflicting_drives(coef, limits, 0) is None


def test_an_unsolved_programme_raises(monkeypatch):
    """A status other than solved or unbounded (here: no iterations allowed) is an error."""
    import clarabel

    real = clarabel.DefaultSettings

    def no_iterations():
        settings = real()
        settings.max_iter = 0
        return settings

    monkeypatch.setattr(clarabel, "DefaultSettings", no_iterations)
    with pytest.raises(RuntimeError, match="Clarabel: MaxIterations"):
        rc.rest_margin(np.zeros(1), np.array([[1.0, 0.0]]), np.zeros(1), np.ones(1), 1.0, [0])


def test_a_drive_out_of_reach_and_a_conflict_apart_are_both_named():
    """Drive c is fixed at 5 N above its 1 N bound; a and b conflict apart from it: relaxing
    c alone would not do, so the message names both."""
    D = [[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]
    coef, limits = point(D, [1.0, -INF, -INF], [INF, -1.0, 1.0])
    coef.drive_c[0, 2] = 5.0
    text = rc.rest_conflict_message(coef, limits, 0)
    assert text.startswith(
        "no allocation can hold the platform at s = 0.25: drive c is at least 5 N"
    )
    assert "drives a b cannot all be within their bounds" in text
    assert text.endswith("relax that bound and one of these"), text


def test_the_value_named_is_what_the_whole_path_asks():
    """At the first failing point drive a needs 5 N, further on 7 N: both are said, so a
    bound relaxed to the value named holds along the path."""
    coef = SimpleNamespace(
        s=np.array([0.0, 0.5, 1.0]),
        drive_c=np.array([[5.0], [7.0], [6.0]]),
        drive_per_lambda=np.zeros((3, 1, 2)),
        actuator_names=["a"],
    )
    limits = SimpleNamespace(
        drive_lower=np.full((3, 1), -10.0),
        drive_upper=np.full((3, 1), 1.0),
        internal_force=np.full(3, 100.0),
    )
    text = rc.single_drive_conflict(coef, limits, 0)
    assert "drive a is at least 5 N" in text
    assert text.endswith("along the path it must reach 7 N (at s = 0.5)"), text


def test_the_friction_fold_is_in_the_drives_the_message_names():
    """3ppps, Az bounded to 100 N: at rest Az is 1372 N by statics; with a friction fold of
    +5 N on Az (what the full model adds) the message says 1377 N, as the rows hold it."""
    from dataclasses import replace

    from dynamics.limits import Limits
    from planner.coefficients import path_coefficients
    from planner.constraints import GridLimits
    from planner.stage import build_rows
    from posture_align.errors import InfeasibleError
    from tests.planner.test_free_any_r import machine, path_of

    mech = machine("3ppps")
    lim = Limits.defaults(mech)
    a = mech.actuator_names.index("Az")
    drive = lim.drive.copy()
    drive[a] = [-100.0, 100.0]
    lim = replace(lim, drive=drive)
    coef = path_coefficients(mech, path_of(mech, "3ppps").evaluate(np.linspace(0, 1, 6)), "mp")
    fold = np.zeros_like(coef.drive_c)
    fold[:, a] = 5.0
    for f, value in ((None, "1372"), (fold, "1377")):
        with pytest.raises(InfeasibleError, match=f"drive Az is at least {value} N"):
            build_rows(coef, GridLimits.of(lim, 6), True, 16, f)


def test_drives_beyond_floating_point_are_refused_by_name_not_as_a_solver_failure():
    """A 1e300 kg platform: the free plan says its drives at rest are beyond what the cone
    programmes can hold (it was 'Clarabel NumericalError', exit 1)."""
    from dataclasses import replace

    from dynamics.limits import Limits
    from planner.coefficients import path_coefficients
    from planner.constraints import GridLimits
    from planner.stage import build_rows
    from posture_align.errors import InfeasibleError
    from tests.planner.test_free_any_r import machine, path_of

    mech = machine("3ppps")
    coef = path_coefficients(mech, path_of(mech, "3ppps").evaluate(np.linspace(0, 1, 6)), "mp")
    huge = replace(coef, drive_c=coef.drive_c * 1e297)
    grid = GridLimits.of(Limits.defaults(mech), 6)
    with pytest.raises(InfeasibleError, match=r"drives at rest reach .*e\+300 N, beyond 1e\+100"):
        build_rows(huge, grid, True, 16)
    build_rows(coef, grid, True, 16)  # the machine's own drives pass
