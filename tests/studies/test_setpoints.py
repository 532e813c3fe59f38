"""``plan --export-step``: the planned motion itself on a uniform time grid."""

import csv
import json

import numpy as np
import pytest

from dynamics.kinematics import joint_state, platform_state
from studies.entry import load_case
from studies.planning import plan_case
from studies.setpoints import export_times, planned_motion
from tests._helpers import run, write

PATH_CASE = """
name = "paper-path"
[mechanism.friction]
model = "none"
[path]
kind = "expression"
z = "1.240 + 0.060*sin(20*s)"
alpha = "20*s/300"
beta = "20*s/600"
[plan]
grid = 60
"""

OCP_CASE = """
[mechanism.friction]
model = "none"
[plan]
method = "ocp"
nodes = 20
allocation = "dc"
start = [1.24, 0.0, 0.0]
goal = [1.26, 0.01, 0.005]
"""

#: The export and the plan's own samples are one time law evaluated twice: rounding only.
SAME_M = 1e-9


def read(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.parametrize("text", [PATH_CASE, OCP_CASE], ids=["toppra", "ocp"])
def test_export_is_the_plans_own_motion(tmp_path, text):
    case = load_case(write(tmp_path, text))
    problem, result = plan_case(case)
    traj = result.trajectory
    again = planned_motion(problem, result, traj.t)
    mech = case.mechanism
    want = joint_state(mech, platform_state(mech, traj))
    got = joint_state(mech, platform_state(mech, again))
    assert np.abs(got.d - want.d).max() <= SAME_M
    assert np.abs(got.v - want.v).max() <= 1e-8  # m/s: q' ṡ of the same s(t)


def test_plan_writes_uniform_setpoints_ending_at_the_final_time(tmp_path, capsys):
    case = write(tmp_path, PATH_CASE)
    out = tmp_path / "o"
    code, _, err = run(capsys, "plan", case, "--out", out, "--no-plots", "--export-step", "0.01")
    assert code == 0, err
    names, values = read(out / "setpoints.csv")
    joints = "1z 2x 2z 3x 3y 3z 4x 4y 4z".split()
    assert names == [
        "t",
        *(f"{p}_{j}" for j in joints for p in "dva"),
        *(f"drive_{a}" for a in "1z 2x 2z 3z 4z".split()),
    ]
    t = values[:, 0]
    duration = json.loads((out / "summary.json").read_text())["duration"]
    assert t[0] == 0.0 and t[-1] == duration
    np.testing.assert_allclose(np.diff(t[:-1]), 0.01, rtol=0, atol=1e-12)
    assert 0 < t[-1] - t[-2] <= 0.01 + 1e-12
    # the drives at the end agree with forces.csv's last row (same sample, same allocation)
    with open(out / "forces.csv", newline="") as fh:
        last = list(csv.DictReader(fh))[-1]
    for a in "1z 2x 2z 3z 4z".split():
        assert values[-1, names.index(f"drive_{a}")] == pytest.approx(
            float(last[f"drive_{a}"]), abs=1e-6
        )


@pytest.mark.parametrize("step", ["0", "-0.1", "nan", "inf", "1e6"])
def test_bad_export_step_exits_2(tmp_path, capsys, step):
    case = write(tmp_path, PATH_CASE)
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--export-step", step)
    assert code == 2
    assert "export" in err


def test_export_times():
    t = export_times(1.0, 0.3)
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-15)
    assert export_times(0.9, 0.3)[-1] == 0.9 and export_times(0.9, 0.3).size == 4


def test_export_step_from_the_case_file(tmp_path, capsys):
    case = write(tmp_path, PATH_CASE + "export_step = 0.5\n")
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    _, values = read(tmp_path / "o" / "setpoints.csv")
    np.testing.assert_allclose(np.diff(values[:-1, 0]), 0.5, rtol=0, atol=1e-12)
    bad = write(tmp_path, PATH_CASE + "export_step = 0.0\n", "bad.toml")
    code, _, err = run(capsys, "plan", bad, "--out", tmp_path / "b", "--no-plots")
    assert code == 2 and "export_step" in err


@pytest.mark.parametrize("step", [0.004, 0.01, 1e-3, 2.5e-3])
def test_export_times_are_the_steps_digits_not_their_float_products(step):
    """351 x 0.004 is 1.4040000000000001 in floats; the setpoint is written at 1.404 (its
    repr, in the CSV, as short as the step's)."""
    t = export_times(2.0, step)
    k = np.arange(t.size - 1)
    assert all(repr(float(x)) == repr(round(int(i) * step, 10))
               for i, x in zip(k, t[:-1], strict=True))
    np.testing.assert_allclose(t[:-1], k * step, rtol=0, atol=1e-15)
    assert t[-1] == 2.0
