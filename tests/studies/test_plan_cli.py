import csv
import json

import numpy as np
import pytest

from studies.cli import main
from tests._helpers import run, write

PAPER_PATH = """
name = "paper-path"
[mechanism.friction]
model = "none"
[path]
kind = "expression"
z = "1.240 + 0.060*sin(20*s)"
alpha = "20*s/300"
beta = "20*s/600"
[plan]
grid = 80
"""

COLUMNS = (
    "t s s_dot s_ddot z alpha beta z_dot alpha_dot beta_dot z_ddot alpha_ddot beta_ddot".split()
)


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_plan_writes_trajectory_forces_summary_and_plots(tmp_path, capsys):
    case = write(tmp_path, PAPER_PATH)
    code, out, err = run(capsys, "plan", case, "--out", tmp_path / "o")
    assert code == 0, err
    header, rows = read_csv(tmp_path / "o" / "trajectory.csv")
    assert header == COLUMNS
    traj = np.array(rows, dtype=float)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert traj.shape == (summary["recheck_samples"], 13)
    assert traj[0, 1] == 0.0 and traj[-1, 1] == 1.0
    assert traj[-1, 0] == pytest.approx(summary["duration"])
    assert summary["grid"] == 80 and summary["recheck_samples"] >= 10 * 79
    assert set(summary["max_violation"]) == {
        "velocity",
        "acceleration",
        "drive",
        "internal_force",
        "stroke",
    }
    assert max(v["excess"] for v in summary["max_violation"].values()) <= 5e-3
    assert summary["plan_seconds"] > 0 and summary["iterations"]["friction"] == 1
    fheader, frows = read_csv(tmp_path / "o" / "forces.csv")
    assert fheader[:4] == ["t", "z", "alpha", "beta"] and len(frows) == traj.shape[0]
    np.testing.assert_array_equal(np.array([r[0] for r in frows], dtype=float), traj[:, 0])
    for name in ("phase.png", "joints.png", "drives.png"):
        assert (tmp_path / "o" / name).stat().st_size > 10_000
    assert "binding constraint along the path" in out
    assert "velocity 1z" in out and "duration" in out


def test_plan_with_waypoints_and_end_speed(tmp_path, capsys):
    case = write(
        tmp_path,
        """
        [mechanism.friction]
        model = "none"
        [path]
        kind = "waypoints"
        points = [[1.20, 0.0, 0.0], [1.26, 0.01, 0.005], [1.22, 0.02, 0.0]]
        [plan]
        grid = 60
        allocation = "mp"
        end_velocity = 0.05
        """,
    )
    code, out, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    _, rows = read_csv(tmp_path / "o" / "trajectory.csv")
    assert float(rows[-1][2]) == pytest.approx(0.05, rel=1e-3)
    assert not (tmp_path / "o" / "phase.png").exists()


@pytest.mark.parametrize(
    ("extra", "code", "expect"),
    [
        ('allocation = "qp"\n', 2, "plan.allocation: 'qp'"),
        ("[limits.drive]\n2z = [-1000.0, 1000.0]\n", 3, "drive 2z"),
        (
            '[path]\nkind = "expression"\nz = "1.24 + 0.5*s"\nalpha = "0"\nbeta = "0"\n',
            2,
            "joint 1z leaves its stroke",
        ),
        ('[path]\nkind = "waypoints"\n', 2, "path.points: required"),
    ],
)
def test_plan_refuses_with_a_named_reason(tmp_path, capsys, extra, code, expect):
    # PAPER_PATH ends in its [plan] table: plain keys extend it.
    text = "[plan]\ngrid = 40\n" if extra.startswith("[path]") else PAPER_PATH
    case = write(tmp_path, text + extra)
    got, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert got == code
    assert expect in err


def test_plan_without_a_path_table(tmp_path, capsys):
    case = write(tmp_path, "[plan]\ngrid = 40\n")
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o")
    assert code == 2
    assert "path: required by 'posture-align plan'" in err


def test_free_allocation_infeasible_message(tmp_path, capsys):
    case = write(
        tmp_path,
        PAPER_PATH.replace("grid = 80", 'grid = 40\nallocation = "free"')
        + "[limits.drive]\n"
        + "".join(f"{a} = [-1500.0, 1500.0]\n" for a in ("1z", "2z", "3z", "4z")),
    )
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    assert "infeasible: no allocation can hold the platform at s = 0" in err


OCP_R2R = """
[plan]
method = "ocp"
nodes = 30
allocation = "free"
start = [1.24, 0.0, 0.0]
goal = [1.28, 0.02, 0.01]
"""


def test_ocp_rest_to_rest_writes_the_planner_outputs(tmp_path, capsys):
    case = tmp_path / "ocp.toml"
    case.write_text(OCP_R2R)
    out = tmp_path / "o"
    assert main(["plan", str(case), "--out", str(out), "--compare", "toppra"]) == 0
    text = capsys.readouterr().out
    assert "toppra" in text and "ocp" in text
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert (
        header
        == (
            "t s s_dot s_ddot z alpha beta z_dot alpha_dot beta_dot z_ddot alpha_ddot beta_ddot"
        ).split()
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planner"] == "ocp" and summary["ipopt"]["iterations"] > 0
    # every limit holds on the dense re-check with the exact model
    assert all(c["excess"] <= 5e-3 for c in summary["max_violation"].values())
    c = summary["compare"]
    assert c["ocp_duration"] == summary["duration"]
    for name in ("trajectory.csv", "forces.csv", "joints.png", "drives.png"):
        assert (out / name).is_file()


def test_ocp_start_without_goal_exits_2(tmp_path, capsys):
    case = tmp_path / "bad.toml"
    case.write_text('[plan]\nmethod = "ocp"\nstart = [1.24, 0.0, 0.0]\n')
    assert main(["plan", str(case), "--out", str(tmp_path / "o")]) == 2
    assert "plan.goal" in capsys.readouterr().err


def test_compare_needs_ocp(tmp_path, capsys):
    case = tmp_path / "t.toml"
    case.write_text('[path]\nkind = "waypoints"\npoints = [[1.24, 0, 0], [1.26, 0, 0]]\n')
    assert main(["plan", str(case), "--out", str(tmp_path / "o"), "--compare", "toppra"]) == 2
    assert "--compare" in capsys.readouterr().err


def test_toppra_plans_between_start_and_goal_without_a_path(tmp_path, capsys):
    # The same problem type for both planners: start/goal make toppra plan the
    # spline through the poses.
    case = write(
        tmp_path,
        """
        [mechanism.friction]
        model = "none"
        [plan]
        grid = 60
        start = [1.24, 0.0, 0.0]
        goal = [1.28, 0.02, 0.01]
        """,
    )
    code, out, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    _, rows = read_csv(tmp_path / "o" / "trajectory.csv")
    traj = np.array(rows, dtype=float)
    np.testing.assert_allclose(traj[0, 4:7], [1.24, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(traj[-1, 4:7], [1.28, 0.02, 0.01], atol=1e-9)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["planner"] == "toppra"
    assert max(v["excess"] for v in summary["max_violation"].values()) <= 5e-3


def test_a_path_and_poses_together_are_refused(tmp_path, capsys):
    case = write(tmp_path, PAPER_PATH + "start = [1.24, 0.0, 0.0]\ngoal = [1.28, 0.0, 0.0]\n")
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2
    assert "path: give either [path] or [plan] start/goal, not both" in err


def test_planning_library_does_not_import_the_commands():
    # studies.planning (case -> problem -> plan) and the study's plan analyses use
    # the library; only the command modules may import studies.commands.
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "studies"
    for name in ("planning.py", "plan_study.py", "analyses.py", "output.py", "plots_plan.py"):
        tree = ast.parse((root / name).read_text())
        imported = [
            node.module
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module
        ] + [a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names]
        assert not [m for m in imported if m.startswith("studies.commands")], name
