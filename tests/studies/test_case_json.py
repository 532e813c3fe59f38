"""The resolved case an output folder keeps loads back and reproduces the run.

``DIR/case.json`` (and the ``config`` of ``DIR/summary.json``) is a case file:
fed back with ``--out DIR2`` it gives the same ``forces.csv`` byte for byte.
JSON case files are read with the same validation as TOML and YAML, and a
broken one is exit 2 with one clear message.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests._helpers import run, write

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"

SHORT = """
name = "short"
[trajectory]
kind = "expression"
time = { start = 0.0, stop = 2.0, step = 0.1 }
z = "1.240 + 0.060*sin(t)"
alpha = "t/300"
beta = "t/600"
[limits]
internal_force = 1.0
"""


def _same_files(a: Path, b: Path, *names: str) -> None:
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_inverse_dynamics_case_json_reproduces_the_run(tmp_path, capsys):
    case = write(tmp_path, SHORT)
    # a command-line override must be in the recorded config too
    code, _, _ = run(capsys, "inverse-dynamics", case, "--method", "mp", "--out", tmp_path / "a")
    assert code == 0
    first = tmp_path / "a"
    written = json.loads((first / "case.json").read_text())
    assert written["allocation"]["method"] == "mp" and written["name"] == "short"
    assert written == json.loads((first / "summary.json").read_text())["config"]
    code, out, err = run(
        capsys, "inverse-dynamics", first / "case.json", "--out", tmp_path / "b", "--no-plots"
    )
    assert code == 0, err
    assert "allocation mp" in out
    _same_files(first, tmp_path / "b", "forces.csv")
    # summary.json's config, written out on its own, is the same case file
    alone = tmp_path / "from_summary.json"
    alone.write_text(json.dumps(json.loads((first / "summary.json").read_text())["config"]))
    assert run(capsys, "inverse-dynamics", alone, "--out", tmp_path / "c", "--no-plots")[0] == 0
    _same_files(first, tmp_path / "c", "forces.csv")


def test_case_json_keeps_the_name_a_case_takes_from_its_file(tmp_path, capsys):
    text = SHORT.split("[limits]")[0].replace('name = "short"', "")
    case = write(tmp_path, text, "nameless.toml")
    assert run(capsys, "inverse-dynamics", case, "--no-plots", "--out", tmp_path / "a")[0] == 0
    assert json.loads((tmp_path / "a" / "case.json").read_text())["name"] == "nameless"
    again = (tmp_path / "a" / "case.json", "--no-plots", "--out", tmp_path / "b")
    code, _, err = run(capsys, "inverse-dynamics", *again)
    assert code == 0, err
    for folder in ("a", "b"):
        assert json.loads((tmp_path / folder / "summary.json").read_text())["case"] == "nameless"
    _same_files(tmp_path / "a", tmp_path / "b", "forces.csv", "case.json")


def test_a_case_beyond_its_limits_reproduces_with_its_exit_code(tmp_path, capsys):
    tight = EXAMPLES / "tight.toml"
    args = ("--method", "dc", "--no-plots")
    assert run(capsys, "inverse-dynamics", tight, *args, "--out", tmp_path / "a")[0] == 3
    code, _, err = run(
        capsys, "inverse-dynamics", tmp_path / "a" / "case.json", "--out", tmp_path / "b"
    )
    assert code == 3 and "exceeds limits" in err
    _same_files(tmp_path / "a", tmp_path / "b", "forces.csv")


def test_plan_case_json_reproduces_the_plan(tmp_path, capsys):
    plan = EXAMPLES / "plan.toml"
    code, _, err = run(
        capsys, "plan", plan, "--export-step", "0.01", "--no-plots", "--out", tmp_path / "a"
    )
    assert code == 0, err
    recorded = json.loads((tmp_path / "a" / "case.json").read_text())
    assert recorded["plan"]["export_step"] == 0.01  # the flag is part of the run
    code, _, err = run(
        capsys, "plan", tmp_path / "a" / "case.json", "--no-plots", "--out", tmp_path / "b"
    )
    assert code == 0, err
    for name in ("forces.csv", "trajectory.csv", "setpoints.csv"):
        a = np.loadtxt(tmp_path / "a" / name, delimiter=",", skiprows=1, usecols=range(5))
        b = np.loadtxt(tmp_path / "b" / name, delimiter=",", skiprows=1, usecols=range(5))
        # the planner is deterministic: equal to round-off (in practice bit for bit)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=name)


def test_case_json_names_its_files_absolutely(tmp_path, capsys):
    folder = tmp_path / "cases"
    folder.mkdir()
    t = np.arange(0.0, 1.0 + 1e-9, 0.05)
    rows = [f"{a!r},{1.24 + 0.03 * float(np.sin(a))!r},0.0,0.0" for a in t.tolist()]
    (folder / "traj.csv").write_text("t,z,alpha,beta\n" + "\n".join(rows) + "\n")
    case = write(folder, '[trajectory]\nkind = "csv"\nfile = "traj.csv"\n')
    assert run(capsys, "inverse-dynamics", case, "--no-plots", "--out", tmp_path / "a")[0] == 0
    recorded = json.loads((tmp_path / "a" / "case.json").read_text())
    assert recorded["trajectory"]["file"] == str((folder / "traj.csv").resolve())
    code, _, err = run(
        capsys, "inverse-dynamics", tmp_path / "a" / "case.json", "--out", tmp_path / "b"
    )
    assert code == 0, err
    _same_files(tmp_path / "a", tmp_path / "b", "forces.csv")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"trajectory": {"kind": "paper",}}', "not valid JSON: line 1, column"),
        ('{"limits": {"internal_force": NaN}}', "NaN is not a JSON number"),
        ('{"limits": {"internal_force": Infinity}}', "Infinity is not a JSON number"),
        ("[1, 2]", "expected a table of keys at the top, got list"),
        ('{"allocation": {"methd": "dc"}}', "allocation.methd"),
        ('{"limits": {"internal_force": "big"}}', "limits.internal_force"),
        ("", "not valid JSON: line 1, column 1"),
    ],
)
def test_a_bad_json_case_is_exit_2_with_one_message(tmp_path, capsys, text, message):
    case = tmp_path / "case.json"
    case.write_text(text)
    code, out, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


ALIGN = EXAMPLES / "align"


def _align_report(path: Path) -> dict:
    """align.json without what may differ between two equal runs: timings, how files are named."""
    report = json.loads(path.read_text())
    summary = report["motion"]["summary"]
    summary.pop("plan_seconds")
    summary.pop("timings")
    report["notes"] = [n.replace(f"{ALIGN}/", "") for n in report["notes"]]
    return report


def test_align_case_json_reproduces_the_run_from_another_folder(tmp_path, capsys):
    measured = ("--measured", ALIGN / "measured.csv", "--no-plots")
    code, out, err = run(capsys, "align", ALIGN / "case.toml", *measured, "--out", tmp_path / "a")
    assert code == 0, err
    assert f"{tmp_path / 'a' / 'case.json'}" in out
    recorded = json.loads((tmp_path / "a" / "case.json").read_text())
    assert recorded["align"]["nominal"] == str((ALIGN / "nominal.csv").resolve())
    assert recorded["align"]["target"] == str((ALIGN / "target.csv").resolve())
    assert recorded == json.loads((tmp_path / "a" / "align.json").read_text())["config"]
    # fed back from a folder of its own, where no nominal.csv is beside it
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(tmp_path / "a" / "case.json", elsewhere / "case.json")
    code, _, err = run(capsys, "align", elsewhere / "case.json", *measured,
                       "--out", tmp_path / "b")
    assert code == 0, err
    assert _align_report(tmp_path / "b" / "align.json") == _align_report(
        tmp_path / "a" / "align.json"
    )
    _same_files(tmp_path / "a", tmp_path / "b", "trajectory.csv", "forces.csv", "case.json")


def test_align_simulate_config_reproduces_the_simulation(tmp_path, capsys):
    args = ("--measured", ALIGN / "measured.csv", "--no-plots", "--simulate", "2",
            "--tracking", "ideal", "--all-cycles")
    code, _, err = run(capsys, "align", ALIGN / "case.toml", *args, "--out", tmp_path / "a")
    assert code == 0, err
    report = json.loads((tmp_path / "a" / "simulate.json").read_text())
    assert report["config"] == json.loads((tmp_path / "a" / "case.json").read_text())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "case.json").write_text(json.dumps(report["config"]))
    code, _, err = run(capsys, "align", elsewhere / "case.json", *args, "--out", tmp_path / "b")
    assert code == 0, err
    again = json.loads((tmp_path / "b" / "simulate.json").read_text())
    assert again["config"] == report["config"]
    _same_files(tmp_path / "a", tmp_path / "b", "simulate.csv", "trajectory.csv", "forces.csv")


# --------------------------------------------------------------------------- other machines

#: A machine without the paper's coordinates and no [trajectory]: the plan's [path] or the
#: alignment's poses give the motion, and the case.json of the run must not add the paper's.
LAYOUTS = {
    "3ppps": "[[0, 0, 1.2, 0, 0, 0], [0.01, 0, 1.22, 0.002, 0, 0]]",  # x y z alpha beta gamma
    "4dof": "[[1.2, 0, 0, 0], [1.22, 0.002, 0, 0.01]]",  # z alpha beta x
}


def _without_trajectory(name: str) -> str:
    """The example machine ``name`` with its ``[trajectory]`` (and what follows) cut off."""
    text = (EXAMPLES / f"{name}.toml").read_text()
    return text[: text.index("[trajectory]")]


@pytest.mark.parametrize("machine", sorted(LAYOUTS))
def test_plan_case_json_reproduces_the_plan_on_another_machine(tmp_path, capsys, machine):
    path = f'[path]\nkind = "waypoints"\npoints = {LAYOUTS[machine]}\n'
    text = _without_trajectory(machine) + path
    case = write(tmp_path, text)
    code, _, err = run(capsys, "plan", case, "--no-plots", "--out", tmp_path / "a")
    assert code == 0, err
    recorded = json.loads((tmp_path / "a" / "case.json").read_text())
    assert "trajectory" not in recorded  # the run had none: the paper's is not made up
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(tmp_path / "a" / "case.json", elsewhere / "case.json")
    code, _, err = run(
        capsys, "plan", elsewhere / "case.json", "--no-plots", "--out", tmp_path / "b"
    )
    assert code == 0, err
    _same_files(tmp_path / "a", tmp_path / "b", "trajectory.csv", "forces.csv", "case.json")
    # a command that runs a trajectory still says the case has none
    code, _, err = run(
        capsys, "inverse-dynamics", elsewhere / "case.json", "--out", tmp_path / "c"
    )
    assert code == 2 and "trajectory: required here" in err


def _measured_points(path: Path, pose: tuple[float, ...]) -> Path:
    """The example's nominal points moved to ``pose`` (x y z alpha beta gamma), as measured."""
    x, y, z, a, b, g = pose
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    names = np.loadtxt(ALIGN / "nominal.csv", delimiter=",", skiprows=2, usecols=0, dtype=str)
    nominal = np.loadtxt(ALIGN / "nominal.csv", delimiter=",", skiprows=2, usecols=(1, 2, 3))
    moved = np.array([x, y, z]) + nominal @ (rz @ ry @ rx).T
    rows = [f"{n},{p[0]!r},{p[1]!r},{p[2]!r}" for n, p in zip(names, moved.tolist(), strict=True)]
    path.write_text("point,x,y,z\n" + "\n".join(rows) + "\n")
    return path


def test_align_case_json_reproduces_the_run_on_another_machine(tmp_path, capsys):
    text = _without_trajectory("3ppps") + (
        "[align]\n"
        f'nominal = "{ALIGN / "nominal.csv"}"\n'
        "target_pose = { x = 0.0, y = 0.0, z = 1.21, alpha = 0.0, beta = 0.001, gamma = 0.0 }\n"
        "[plan]\ngrid = 60\n"
    )
    case = write(tmp_path, text)
    measured = _measured_points(tmp_path / "measured.csv", (2e-3, -1e-3, 1.205, 1e-3, 0, 3e-4))
    args = ("--measured", measured, "--no-plots")
    code, _, err = run(capsys, "align", case, *args, "--out", tmp_path / "a")
    assert code == 0, err
    report = json.loads((tmp_path / "a" / "align.json").read_text())
    assert report["motion"]["status"] == "ok" and report["motion"]["duration"] > 0
    assert "trajectory" not in report["config"]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(tmp_path / "a" / "case.json", elsewhere / "case.json")
    code, _, err = run(capsys, "align", elsewhere / "case.json", *args, "--out", tmp_path / "b")
    assert code == 0, err
    again = json.loads((tmp_path / "b" / "align.json").read_text())
    for r in (report, again):
        r["motion"]["summary"].pop("plan_seconds")
        r["motion"]["summary"].pop("timings")
    assert again == report
    _same_files(tmp_path / "a", tmp_path / "b", "trajectory.csv", "forces.csv", "case.json")
