"""The limits check: statuses, summary figures and exit codes for drives beyond [limits]."""

import csv
import json

import numpy as np

from allocation import SampleStatus
from studies.entry import load_case, with_method
from studies.limits_check import ABS_TOL, REL_TOL, limits_summary, mark_limits, tolerance
from studies.run import run_inverse_dynamics
from tests._helpers import run, write

# The paper's motion, 2 s; rigid rods, no friction.
SHORT = """
[trajectory]
kind = "paper"
time = { start = 0.0, stop = 2.0, step = 0.1 }

[mechanism.friction]
model = "none"
"""

# studies/examples/tight.toml's softer rod 3 and its 1900 N bounds on 2z, 4z:
# deformation compatibility (dc) loads rods 2 and 4 beyond 1900 N.
TIGHT = (
    SHORT
    + """
[mechanism.rods.3]
A = 2.75e-3

[limits.drive]
2z = [-4000.0, 1900.0]
4z = [-4000.0, 1900.0]

[allocation]
method = "dc"
"""
)


def statuses(path):
    with open(path, newline="") as fh:
        return [row["status"] for row in csv.DictReader(fh)]


def test_fixed_allocation_beyond_its_limits_is_flagged_and_exits_3(tmp_path, capsys):
    case = write(tmp_path, TIGHT)
    code, out, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3, err
    status = statuses(tmp_path / "o" / "forces.csv")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    entry = summary["exceeds_limits"]
    assert entry["count"] == status.count("exceeds-limits") > 0
    assert set(status) <= {"ok", "exceeds-limits"}
    # the worst excess per actuator is the peak beyond the bound
    assert entry["drive"]["2z"] > 0 or entry["drive"]["4z"] > 0
    for name in ("2z", "4z"):
        excess = max(summary["peak_drive"][name] - 1900.0, 0.0)
        assert abs(entry["drive"][name] - excess) <= 1e-9 * 1900.0
    assert entry["drive"]["1z"] == 0.0
    assert entry["first_time"] is not None
    assert "exceeds limits" in out and "exceeds limits" in err


def test_case_within_its_limits_stays_ok(tmp_path, capsys):
    case = write(tmp_path, SHORT + '\n[allocation]\nmethod = "dc"\n')
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    assert set(statuses(tmp_path / "o" / "forces.csv")) == {"ok"}
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["exceeds_limits"]["count"] == 0


def test_round_off_at_the_bound_is_not_flagged(tmp_path):
    # the bound set to the peak drive itself, and a few ulp below it
    case = load_case(write(tmp_path, SHORT))
    result = run_inverse_dynamics(with_method(case, "dc"))
    peak = result.drive.max(axis=0)
    drive = case.limits.drive.copy()
    drive[:, 1] = peak
    limits = type(case.limits)(
        stroke=case.limits.stroke,
        velocity=case.limits.velocity,
        acceleration=case.limits.acceleration,
        drive=drive,
        internal_force=float(result.internal_force.max()) - 4.55e-13,
    )
    marked = mark_limits(result, limits)
    assert all(s == SampleStatus.OK for s in marked.status)
    assert limits_summary(marked, limits)["count"] == 0
    # a real excess (1 mN) is flagged
    drive[0, 1] = peak[0] - 1e-3
    limits = type(limits)(
        limits.stroke, limits.velocity, limits.acceleration, drive, limits.internal_force
    )
    assert limits_summary(result, limits)["count"] >= 1
    marked = mark_limits(result, limits)
    n = int(np.sum(marked.status == SampleStatus.EXCEEDS_LIMITS))
    assert n >= 1
    # the note's noun and verb agree with the count ("1 sample exceeds", "3 samples exceed")
    one = n == 1
    words = f"{n} sample{'' if one else 's'} exceed{'s' if one else ''} the [limits]"
    assert words in marked.message
    assert tolerance(0.0) == ABS_TOL and tolerance(4000.0) == REL_TOL * 4000.0


def test_infeasible_samples_keep_their_status(tmp_path):
    case = load_case(write(tmp_path, TIGHT))
    result = run_inverse_dynamics(case)
    status = result.status.copy()
    status[0] = SampleStatus.INFEASIBLE
    from dataclasses import replace

    marked = mark_limits(replace(result, status=status), case.limits)
    assert marked.status[0] == SampleStatus.INFEASIBLE
    assert np.any(marked.status == SampleStatus.EXCEEDS_LIMITS)


def test_compare_counts_and_exits_3_for_a_fixed_allocation_beyond_its_limits(tmp_path, capsys):
    case = write(tmp_path, TIGHT)
    code, _, err = run(
        capsys, "compare", case, "--out", tmp_path / "c", "--methods", "dc,qp", "--no-plots"
    )
    assert code == 3, err
    with open(tmp_path / "c" / "comparison.csv", newline="") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert int(rows["dc"]["exceeds_limits_samples"]) > 0
    assert int(rows["qp"]["exceeds_limits_samples"]) == 0
    assert "exceeds limits: dc" in err
    assert "exceeds-limits" in set(statuses(tmp_path / "c" / "forces_dc.csv"))


def test_a_study_row_beyond_the_limits_says_so_once_in_the_singular(tmp_path):
    """Two samples, the second beyond 2z's bound: the row's error says '1 sample exceeds the
    [limits]' once (not '1 sample not ok (1 exceed …): 1 samples exceed …')."""
    from studies.cli import main

    study = tmp_path / "s.toml"
    study.write_text(
        '[study]\nname = "one"\nseries = "none"\n'
        '[base.mechanism.friction]\nmodel = "none"\n'
        '[base.trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 20.0, step = 20.0 }\n'
        '[base.limits.drive]\n2z = [-4000.0, 1701.0]\n'
        '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["dc"]\n'
        '[sweep]\n"mechanism.platform.mass" = [561.0]\n'
    )
    assert main(["study", str(study), "--out", str(tmp_path / "o"), "--no-progress"]) == 3
    with open(tmp_path / "o" / "summary.csv", newline="") as fh:
        [row] = list(csv.DictReader(fh))
    assert row["status"] == "infeasible"
    # and which actuator, by how much: the row's own excess column
    excess = float(row["drive_excess_2z"])
    assert excess > 0 and all(
        float(v) == 0.0 for k, v in row.items() if k.startswith("drive_excess_") and k[-2:] != "2z"
    )
    assert row["error"] == (
        f"1 sample exceeds the [limits] (drives or internal force), worst excess 2z "
        f"+{excess:.6g} N; first at t = 20 s"
    )


def test_a_limit_aware_allocation_that_cannot_hold_says_where_once(tmp_path, capsys):
    """qp with 2z and 4z held to 1200 N: every sample infeasible; the line gives the count and
    the first sample once, and the shortfall as that sample's."""
    case = write(
        tmp_path,
        '[mechanism.friction]\nmodel = "none"\n[trajectory]\nkind = "paper"\n'
        "time = { start = 0.0, stop = 20.0, step = 1.0 }\n"
        '[allocation]\nmethod = "qp"\n[limits]\ninternal_force = 500.0\n'
        "[limits.drive]\n2z = [-4000.0, 1200.0]\n4z = [-4000.0, 1200.0]\n",
    )
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    [line] = [x for x in err.splitlines() if x.startswith("infeasible:")]
    assert line.startswith("infeasible: 21 of 21 samples; first at sample 0 (t = 0 s): ")
    assert line.count("first") == 1 and line.endswith(" N at that sample")
