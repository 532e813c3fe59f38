"""One limit verdict: a row's status, its exceeds_limits_samples and the report agree."""

from __future__ import annotations

import csv
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from allocation import SampleStatus
from studies.cli import main
from studies.limits_check import drive_excess, exceeding, internal_force_excess, mark_limits
from studies.report_rows import beyond, holds_limits
from studies.report_uncertainty import exceedances

ROOT = Path(__file__).resolve().parents[2]
SYMMETRIC = {"drive": {"1z": [-4000.0, 4000.0], "2z": [-1900.0, 1900.0]}, "internal_force": 500.0}


def _row(method: str, **extra: object) -> dict[str, object]:
    row: dict[str, object] = {
        "case": "c0",
        "analysis": "plan-toppra",
        "method": method,
        "peak_drive_1z": 1000.0,
        "peak_drive_2z": 1900.0,
        "peak_f_int": 100.0,
        "drive_excess_1z": 0.0,
        "drive_excess_2z": 0.0,
        "max_drive_violation": 0.0,
        "max_f_int_violation": 0.0,
        "status": "ok",
    }
    row.update(extra)
    return row


def _found(rows: list[dict[str, object]]) -> dict[tuple[str, str], int]:
    return {(e.group, e.limit): e.exceeded for e in exceedances(rows, [], {"c0": SYMMETRIC})}


def test_a_row_with_its_tolerance_counts_exactly_its_excess_columns():
    # the columns of a row with limits_rel_tol are already the limits check's: 0 is within
    # (a plan 4.9e-3 N over 1900 N, within its 0.5 %, is written 0), anything above is beyond
    within = _row("dc", limits_rel_tol=5e-3)
    over = _row("mp", limits_rel_tol=1e-9, drive_excess_2z=1e-6, max_drive_violation=1e-6)
    found = _found([within, over])
    assert found[("plan-toppra:dc", "drive bounds (any actuator)")] == 0
    assert found[("plan-toppra:dc", "any limit, or infeasible")] == 0
    assert found[("plan-toppra:mp", "drive bounds (any actuator)")] == 1
    assert found[("plan-toppra:mp", "drive bound 2z")] == 1
    assert holds_limits(within) and not holds_limits(over)


def test_an_older_summary_keeps_the_round_off_rule():
    # no limits_rel_tol: the raw excess, round-off below 1e-9 of the largest force
    old = _row("dc", drive_excess_2z=4.9e-3, max_drive_violation=4.9e-3)
    tiny = _row("mp", drive_excess_2z=4.55e-13, max_drive_violation=4.55e-13)
    assert beyond(old, "max_drive_violation") and not beyond(tiny, "max_drive_violation")
    found = _found([old, tiny])
    assert found[("plan-toppra:dc", "drive bound 2z")] == 1
    assert found[("plan-toppra:mp", "drive bound 2z")] == 0


@pytest.mark.parametrize("tol", [None, 1e-9])
@pytest.mark.parametrize("value", [math.inf, math.nan])
def test_a_non_finite_excess_is_never_within(tol, value):
    # 1e-9 × an infinite peak force is no tolerance at all: such a row exceeds
    extra = {} if tol is None else {"limits_rel_tol": tol}
    row = _row(
        "dc",
        peak_drive_2z=1e303,
        peak_f_int=math.inf,
        drive_excess_2z=value,
        max_drive_violation=value,
        max_f_int_violation=value,
        **extra,
    )
    assert beyond(row, "max_drive_violation") and beyond(row, "max_f_int_violation")
    found = _found([row])
    for limit in ("drive bounds (any actuator)", "drive bound 2z", "internal-force bound"):
        assert found[("plan-toppra:dc", limit)] == 1, limit
    # an old row with a finite excess still counts once the scale is infinite
    old = _row("mp", peak_f_int=math.inf, drive_excess_2z=1e303, max_drive_violation=1e303)
    assert _found([old])[("plan-toppra:mp", "drive bound 2z")] == 1


def test_a_non_finite_force_is_beyond_every_bound_and_marks_the_sample():
    import posture_align as pa

    case = pa.load_case(ROOT / "studies" / "examples" / "tight.toml")
    result = pa.inverse_dynamics(case, method="dc")
    drive, f_int = result.drive.copy(), result.internal_force.copy()
    drive[0, 0], drive[1, 1], f_int[2] = np.nan, -np.inf, np.nan
    assert np.isinf(drive_excess(drive, case.limits)[[0, 1], [0, 1]]).all()
    assert np.isinf(internal_force_excess(f_int, case.limits)[2])
    from dataclasses import replace

    status = np.array([SampleStatus.OK] * result.n, dtype=object)
    bad = replace(result, drive=drive, internal_force=f_int, status=status)
    assert exceeding(bad, case.limits)[:3].all()
    marked = mark_limits(bad, case.limits)
    assert all(marked.status[k] == SampleStatus.EXCEEDS_LIMITS for k in range(3))


def test_compare_metrics_agree_with_the_status_at_each_tolerance():
    import posture_align as pa
    from studies.compare import MethodRun, metrics

    case = pa.load_case(ROOT / "studies" / "examples" / "tight.toml")
    result = pa.inverse_dynamics(case, method="dc")
    k = result.problem.actuator_names.index("2z")
    raw = float(np.max(result.drive[:, k] - case.limits.drive[k, 1]))  # 2z over its 1900 N
    assert raw > 0
    # the tolerance is of the drive's larger bound magnitude, 4000 N of [-4000, 1900]: the
    # scale the plan's re-check measures a drive's excess in
    scale = float(np.max(np.abs(case.limits.drive[k])))
    assert scale == 4000.0
    for tol in (1e-9, 0.5 * raw / scale, 2.0 * raw / scale):
        row = metrics(MethodRun("dc", result, 1.0), case, tol)
        assert row["limits_rel_tol"] == tol
        flagged = bool(exceeding(result, case.limits, tol).any())
        said = row["max_drive_violation"] > 0 or row["max_f_int_violation"] > 0
        assert said == flagged, tol
        # the actuator's excess is the raw one where beyond, 0 within
        assert row["drive_excess_2z"] == (raw if raw > tol * scale else 0.0)


def _numbers(row: dict[str, str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in row.items():
        try:
            out[k] = float(v) if k not in ("case", "analysis", "method", "status") else v
        except ValueError:
            out[k] = v
    return out


def test_a_plan_within_its_recheck_tolerance_is_ok_everywhere(tmp_path):
    # dc plans these two masses to 1745.005 N and 1745.001 N on 2z: over its 1745 N
    # bound but within the plan's 0.5 % violation_tol. ok, 0 samples beyond, and the
    # report's probabilities say so too.
    path = tmp_path / "plan.toml"
    path.write_text(
        textwrap.dedent("""
        [base.path]
        kind = "waypoints"
        points = [[1.24, 0.0, 0.0], [1.27, 0.01, 0.005], [1.30, 0.02, 0.01]]
        [base.plan]
        grid = 100
        [base.limits.drive]
        2z = [-4000.0, 1745.0]
        [[analyses]]
        kind = "plan"
        method = "toppra"
        allocations = ["dc"]
        [sweep]
        "mechanism.platform.mass" = [564.7236072614522, 560.2709360581708]
        """)
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    with open(out / "summary.csv", newline="") as fh:
        rows = [_numbers(r) for r in csv.DictReader(fh)]
    assert any(float(r["peak_drive_2z"]) > 1745.0 for r in rows)  # the case this is about
    for r in rows:
        assert r["status"] == "ok" and r["exceeds_limits_samples"] == 0
        assert r["limits_rel_tol"] == 5e-3 and r["drive_excess_2z"] == 0.0
        assert holds_limits(r)
    limits = {"drive": {"2z": [-4000.0, 1745.0]}, "internal_force": math.inf}
    found = exceedances(rows, [], {r["case"]: limits for r in rows})  # type: ignore[misc]
    assert found and all(e.exceeded == 0 for e in found)


def test_a_platform_beyond_floating_point_range_is_never_ok(tmp_path):
    # ~1e304 kg (a lognormal's mu given as 700 instead of ln 700): forces overflow to
    # inf. Every row is infeasible with a message, qp's included, and the report's
    # probabilities count every limit exceeded.
    path = tmp_path / "huge.toml"
    path.write_text(
        textwrap.dedent("""
        [base.mechanism.friction]
        model = "none"
        [base.trajectory]
        kind = "paper"
        time = { start = 0.0, stop = 2.0, step = 0.5 }
        [base.limits]
        internal_force = 500.0
        [[analyses]]
        kind = "inverse-dynamics"
        allocations = ["dc", "qp"]
        [sweep]
        "mechanism.platform.mass" = [1e304, 3e305]
        """)
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--workers", "1", "--no-progress"]) == 3
    with open(out / "summary.csv", newline="") as fh:
        rows = [_numbers(r) for r in csv.DictReader(fh)]
    assert {r["status"] for r in rows} == {"infeasible"}, [r["error"] for r in rows]
    assert not any("Error" in str(r["error"]) for r in rows)
    # at r = 2 the exact planar kernels overflow on such loads, and the message says so
    assert all("too large for floating-point arithmetic" in str(r["error"])
               for r in rows if r["method"] == "qp")
    assert all(not holds_limits(r) and beyond(r, "max_f_int_violation") for r in rows)
    limits = {"drive": {}, "internal_force": 500.0}
    found = exceedances(rows, [], {r["case"]: limits for r in rows})  # type: ignore[misc]
    assert found and all(e.exceeded == e.cases == 2 for e in found)


def test_a_choice_input_is_listed_with_its_values_and_probabilities():
    from studies.report_uncertainty import MAX_CHOICES_SHOWN, describe_input
    from studies.sampling import parse_distribution

    d = parse_distribution("x", {"choice": [2.75e-3, 4.0e-3, 5.5e-3], "weights": [1, 1, 2]})
    text = describe_input(d)
    assert text.startswith("choice of 3: ")
    for value, p in (("0.00275", "0.25"), ("0.004", "0.25"), ("0.0055", "0.5")):
        assert f"{value} (p = {p})" in text
    even = describe_input(parse_distribution("m", {"choice": ["none", "lugre", [1, 2]]}))
    assert even == "choice of 3, equally likely: none, lugre, [1, 2]"
    many = list(range(MAX_CHOICES_SHOWN + 5))
    long = describe_input(parse_distribution("n", {"choice": [[0.0] * 100, *many]}))
    assert long.endswith(f"… {len(many) + 1 - MAX_CHOICES_SHOWN} more")
    assert "0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0" not in long
