import csv
import json
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from tests._helpers import run, write

ROOT = Path(__file__).resolve().parents[2]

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

#: The six pose coordinates of every output (MODEL.md §8).
POSE = "x y z alpha beta gamma".split()
COLUMNS = [
    "t",
    "s",
    "s_dot",
    "s_ddot",
    *POSE,
    *(f"{n}_dot" for n in POSE),
    *(f"{n}_ddot" for n in POSE),
]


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
    assert traj.shape == (summary["recheck_samples"], 22)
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
    assert fheader[:7] == ["t", *POSE] and len(frows) == traj.shape[0]
    forces = np.array([r[:7] for r in frows], dtype=float)
    np.testing.assert_array_equal(forces[:, 0], traj[:, 0])
    col = {n: traj[:, k] for k, n in enumerate(COLUMNS)}
    # the paper's machine: gamma is 0, and the dependent x, y of trajectory.csv (from
    # the closure) are the platform's of forces.csv; x_dot integrates to x (the
    # trapezoid rule, not a difference quotient: s'' jumps at TOPPRA's grid points)
    assert np.all(col["gamma"] == 0.0) and np.all(col["gamma_dot"] == 0.0)
    np.testing.assert_allclose(forces[:, 1:3], traj[:, 4:6], rtol=0, atol=1e-12)
    rise = np.concatenate(
        [[0.0], np.cumsum(np.diff(col["t"]) * (col["x_dot"][1:] + col["x_dot"][:-1]) / 2)]
    )
    span = np.ptp(col["x"])
    assert span > 1e-4
    np.testing.assert_allclose(rise, col["x"] - col["x"][0], rtol=0, atol=1e-3 * span)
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


def test_an_export_step_longer_than_the_plan_names_where_it_was_given(tmp_path, capsys):
    case = write(tmp_path, PAPER_PATH + "export_step = 1e4\n")
    got, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert got == 2 and err.startswith("error: plan.export_step: 10000 s is longer than the plan")
    case = write(tmp_path, PAPER_PATH)
    argv = ["plan", case, "--out", tmp_path / "o", "--no-plots", "--export-step", "1e4"]
    got, _, err = run(capsys, *argv)
    assert got == 2 and err.startswith("error: --export-step: 10000 s is longer than the plan")


def test_a_drive_the_friction_of_the_motion_breaks_is_not_said_to_fail_at_rest(tmp_path, capsys):
    """2x holds the platform still with ~0 N; the passive axes' friction needs 12.5 N of it
    as soon as the platform moves: the message names the friction, not the rest."""
    examples = Path(__file__).resolve().parents[2] / "studies" / "examples"
    text = (examples / "plan.toml").read_text() + "\n[limits.drive]\n2x = [-5.0, 5.0]\n"
    case = write(tmp_path, text)
    got, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert got == 3
    assert "the dc allocation cannot move the platform past s = " in err and "even slowly" in err
    assert "N to hold it at rest, +" in err and "N the friction of the motion)" in err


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
    assert header == COLUMNS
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


@pytest.mark.parametrize(
    "poses",
    [
        "start = [1.24, 0.0, 0.0]\ngoal = [1.28, 0.02, 0.01]",
        # by coordinate name, in any order
        "start = { beta = 0.0, z = 1.24, alpha = 0.0 }\ngoal = { z = 1.28, alpha = 0.02, "
        "beta = 0.01 }",
    ],
)
def test_toppra_plans_between_start_and_goal_without_a_path(tmp_path, capsys, poses):
    # The same problem type for both planners: start/goal make toppra plan the
    # spline through the poses.
    case = write(
        tmp_path,
        f"""
        [mechanism.friction]
        model = "none"
        [plan]
        grid = 60
        {poses}
        """,
    )
    code, out, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    _, rows = read_csv(tmp_path / "o" / "trajectory.csv")
    traj = np.array(rows, dtype=float)
    zab = [COLUMNS.index(n) for n in ("z", "alpha", "beta")]
    np.testing.assert_allclose(traj[0, zab], [1.24, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(traj[-1, zab], [1.28, 0.02, 0.01], atol=1e-9)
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


WAYPOINTS = """
[mechanism.friction]
model = "none"
[path]
kind = "waypoints"
{points}
[plan]
grid = 40
"""


def test_path_points_in_the_order_path_coordinates_names(tmp_path, capsys):
    # the same waypoints, once in the machine's order and once as [beta, z, alpha]
    rows = []
    for k, points in enumerate(
        (
            "points = [[1.24, 0.0, 0.0], [1.26, 0.01, 0.005], [1.27, 0.02, 0.01]]",
            'coordinates = ["beta", "z", "alpha"]\n'
            "points = [[0.0, 1.24, 0.0], [0.005, 1.26, 0.01], [0.01, 1.27, 0.02]]",
        )
    ):
        case = write(tmp_path, WAYPOINTS.format(points=points), name=f"case{k}.toml")
        code, _, err = run(capsys, "plan", case, "--out", tmp_path / f"o{k}", "--no-plots")
        assert code == 0, err
        rows.append(np.array(read_csv(tmp_path / f"o{k}" / "trajectory.csv")[1], dtype=float))
    np.testing.assert_array_equal(rows[0], rows[1])


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (
            WAYPOINTS.format(
                points='coordinates = ["z", "alpha", "gamma"]\npoints = [[1.24, 0, 0]]'
            ),
            "path.coordinates: 'gamma' is not an independent coordinate of this machine; "
            "its coordinates are z alpha beta",
        ),
        (
            WAYPOINTS.format(points='coordinates = ["z", "alpha"]\npoints = [[1.24, 0]]'),
            "path.coordinates: beta missing",
        ),
        (
            WAYPOINTS.format(points="points = [[1.24, 0.0], [1.26, 0.0]]"),
            "path.points[0]: 2 values",
        ),
        (
            "[plan]\nstart = { z = 1.24, alpha = 0.0, beta = 0.0 }\n"
            "goal = { z = 1.28, alpha = 0.0, gamma = 0.0 }\n",
            "plan.goal: 'gamma' is not an independent coordinate of this machine; "
            "its coordinates are z alpha beta",
        ),
        (
            "[plan]\nstart = { z = 1.24, alpha = 0.0 }\ngoal = [1.28, 0.0, 0.0]\n",
            "plan.start: beta missing",
        ),
        (
            '[path]\nkind = "expression"\nz = "1.24 + 0.02*s"\nalpha = "0"\nbeta = "0"\nx = "0"\n',
            "path.x: not an independent coordinate of this machine",
        ),
    ],
)
def test_poses_and_paths_by_wrong_names_exit_2_naming_them(tmp_path, capsys, text, expect):
    case = write(tmp_path, text)
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2, err
    assert expect in err


def test_a_6_dof_machine_plans_between_poses_by_name(tmp_path, capsys):
    # 3ppps without a [trajectory]: a plan needs none; the poses name all six coordinates
    layout = (ROOT / "studies" / "examples" / "3ppps.toml").read_text()
    text = layout[: layout.index("[trajectory]")] + (
        "[plan]\ngrid = 30\n"
        "start = { x = 0.0, y = 0.0, z = 1.2, alpha = 0.0, beta = 0.0, gamma = 0.0 }\n"
        "goal = { gamma = 0.01, x = 0.02, y = 0.01, z = 1.22, alpha = 0.005, beta = 0.002 }\n"
    )
    case = write(tmp_path, text)
    code, out, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    header, rows = read_csv(tmp_path / "o" / "trajectory.csv")
    assert header == COLUMNS
    traj = np.array(rows, dtype=float)
    six = [COLUMNS.index(n) for n in POSE]
    np.testing.assert_allclose(traj[0, six], [0.0, 0.0, 1.2, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(traj[-1, six], [0.02, 0.01, 1.22, 0.005, 0.002, 0.01], atol=1e-9)
    fheader, _ = read_csv(tmp_path / "o" / "forces.csv")
    assert fheader[:7] == ["t", *POSE] and "drive_Cz" in fheader and "FCz" in fheader
    assert "6 DOF (6 - 0 constraints); coordinates x y z alpha beta gamma" in out


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (
            '[plan]\nmethod = "ocp"\nstart = [1.24, 0.0, 0.0]\ngoal = [1.24, 0.0, 0.0]\n',
            "plan.goal = {z: 1.24, alpha: 0.0, beta: 0.0} repeats plan.start",
        ),
        (
            '[plan]\nmethod = "ocp"\nstart = [1.24, 0.0, 0.0]\ngoal = [1.25, 0.0, 0.0]\n'
            'control = "jerk"\njerk = { 9z = 1.0 }\n',
            "plan.jerk.9z: unknown joint",
        ),
        (  # every z out at 1.6 m: the farthest named first, then the others
            '[plan]\nmethod = "ocp"\nstart = [1.24, 0.0, 0.0]\ngoal = [1.6, 0.0, 0.01]\n',
            "m, outside [0.7, 1.3] m; also ",
        ),
    ],
)
def test_plan_messages_name_the_right_field(tmp_path, capsys, text, expect):
    case = write(tmp_path, text)
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2 and expect in err and "Traceback" not in err


def drives_of(path):
    """The drive_* columns of a forces.csv, shape (n, n_actuators), N."""
    header, rows = read_csv(path)
    columns = [k for k, name in enumerate(header) if name.startswith("drive_")]
    return np.array([[row[k] for k in columns] for row in rows], dtype=float)


def test_a_planned_trajectory_replays_to_the_plan_s_drives(tmp_path, capsys, caplog):
    # a plan's trajectory.csv fed back as [trajectory] kind = "csv" takes the file's
    # _dot and _ddot columns: the same drives as the plan's forces.csv, where a
    # spline through the positions misses TOPPRA's jumps in s'' by newtons
    assert run(capsys, "plan", write(tmp_path, PAPER_PATH), "--out", tmp_path / "o")[0] == 0
    replay = """
    name = "replay"
    [mechanism.friction]
    model = "none"
    [trajectory]
    kind = "csv"
    file = "o/trajectory.csv"
    """
    drives = {}
    for derivatives in ("auto", "spline"):
        text = replay + f'derivatives = "{derivatives}"\n'
        case = write(tmp_path, text, name=f"{derivatives}.toml")
        code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / derivatives)
        assert code == 0, err
        # the plan's rates fit its positions, none is dropped, and its x, y, gamma are the
        # closure's: nothing is said (in-process, warnings reach the log, not stderr)
        assert "warning" not in err
        assert not [r.getMessage() for r in caplog.records if r.levelno >= 30]
        drives[derivatives] = drives_of(tmp_path / derivatives / "forces.csv")
    planned = drives_of(tmp_path / "o" / "forces.csv")
    np.testing.assert_allclose(drives["auto"], planned, rtol=0, atol=1e-9)
    assert np.max(np.abs(drives["spline"] - planned)) > 1.0


def test_a_motion_file_of_another_machine_is_told(tmp_path, capsys, caplog):
    # the paper machine reads z, alpha, beta of a file; its x, y, gamma follow from its
    # closure: a file whose x is not the closure's (another machine's plan) is said, and run
    assert run(capsys, "plan", write(tmp_path, PAPER_PATH), "--out", tmp_path / "o")[0] == 0
    lines = (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
    x = lines[0].split(",").index("x")
    moved = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        cells[x] = repr(float(cells[x]) + 0.05)
        moved.append(",".join(cells))
    (tmp_path / "other.csv").write_text("\n".join(moved) + "\n")
    text = 'name = "other"\n[trajectory]\nkind = "csv"\nfile = "other.csv"\n'
    code, _, err = run(capsys, "inverse-dynamics", write(tmp_path, text), "--out", tmp_path / "r")
    assert code == 0, err
    (told,) = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert "columns x, y, gamma are not read" in told
    assert "x by up to 0.05 m" in told and "y by" not in told


def test_one_case_file_plans_and_then_replays_its_own_plan(tmp_path, capsys):
    # plan reads [path], not [trajectory]: a [trajectory] replaying the plan's own
    # output is not read (it does not exist yet), and is kept in the plan's case.json
    text = PAPER_PATH + '[trajectory]\nkind = "csv"\nfile = "o/trajectory.csv"\n'
    case = write(tmp_path, text)
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o")
    assert code == 0, err
    kept = json.loads((tmp_path / "o" / "case.json").read_text())["trajectory"]
    assert kept == {"kind": "csv", "file": str(tmp_path / "o" / "trajectory.csv"),
                    "derivatives": "auto"}
    for source, out in ((case, "r"), (tmp_path / "o" / "case.json", "r2")):
        code, _, err = run(capsys, "inverse-dynamics", source, "--out", tmp_path / out)
        assert code == 0, err
        np.testing.assert_allclose(
            drives_of(tmp_path / out / "forces.csv"),
            drives_of(tmp_path / "o" / "forces.csv"),
            rtol=0,
            atol=1e-9,
        )


def test_a_study_of_plans_does_not_read_the_cases_trajectory(tmp_path, capsys):
    # as the plan command: the base's [trajectory] replays a plan not made yet
    text = PAPER_PATH + '[trajectory]\nkind = "csv"\nfile = "nowhere/trajectory.csv"\n'
    write(tmp_path, text, name="case.toml")
    study = write(
        tmp_path,
        """
        [study]
        name = "plans"
        base = "case.toml"
        [[analyses]]
        kind = "plan"
        method = "toppra"
        allocations = ["dc"]
        [sweep]
        "mechanism.platform.mass" = [561.0, 600.0]
        """,
        name="study.toml",
    )
    out = tmp_path / "s"
    code, _, err = run(capsys, "study", study, "--out", out, "--no-progress", "--workers", "1")
    assert code == 0, err
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    inputs = json.loads((out / "study.json").read_text())["inputs"]
    assert list(inputs) == ["case.toml"]  # the base case, not the motion no plan reads
    # an analysis that runs the motion reads it, and names the file it cannot read
    code, _, err = run(capsys, "inverse-dynamics", tmp_path / "case.toml", "--out", tmp_path / "i")
    assert code == 2 and "nowhere" in err and "cannot be read" in err


def test_a_case_loaded_without_its_motion_says_so_when_asked_for_it(tmp_path):
    from posture_align.errors import ConfigError
    from studies.entry import load_case

    case = load_case(write(tmp_path, PAPER_PATH), motion=False)
    assert case.motion is None
    with pytest.raises(ConfigError, match=r"^trajectory: not built: the case was loaded with "):
        _ = case.trajectory
