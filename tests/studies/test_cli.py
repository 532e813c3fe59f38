import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from tests._helpers import run, write

ROOT_EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"

SHORT = """
[trajectory]
kind = "expression"
time = { start = 0.0, stop = 2.0, step = 0.1 }
z = "1.240 + 0.060*sin(t)"
alpha = "t/300"
beta = "t/600"
"""


EXPECTED_COLUMNS = (
    "t x y z alpha beta gamma "
    + " ".join(f"d_{j} v_{j} a_{j}" for j in "1z 2x 2z 3x 3y 3z 4x 4y 4z".split())
    + " F1x F1y F1z F2x F2y F2z F3x F3y F3z F4x F4y F4z"
    + " drive_1z drive_2x drive_2z drive_3z drive_4z "
    + " ".join(f"fric_{j}" for j in "1z 2x 2z 3x 3y 3z 4x 4y 4z".split())
    + " f_int residual status"
).split()


def test_inverse_dynamics_writes_outputs(tmp_path, capsys):
    case = write(tmp_path, SHORT)
    code, out, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 0, err
    with open(tmp_path / "o" / "forces.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == EXPECTED_COLUMNS
    assert len(rows) == 1 + 21
    assert {row[-1] for row in rows[1:]} == {"ok"}
    values = np.array([row[:-1] for row in rows[1:]], dtype=float)
    col = {name: values[:, EXPECTED_COLUMNS.index(name)] for name in EXPECTED_COLUMNS[:-1]}
    # equilibrium residual at round-off, and the vertical drives carry the machine:
    # on the platform and the four z carriages, Newton's law along z is
    # sum(drive_z) = sum(fric_z) + m_p (g + z'') + sum_j m_j (g + a_jz), with
    # z'' = -0.06 sin t from the case's formula (not from the tool).
    assert col["residual"].max() < 1e-9
    from dynamics.presets import wang2023

    mech = wang2023()
    z_joints = ("1z", "2z", "3z", "4z")
    carriage = {f"{p + 1}z": pos.axes[-1].mass for p, pos in enumerate(mech.positioners)}
    g = mech.gravity
    need = mech.platform.mass * (g - 0.06 * np.sin(col["t"])) + sum(
        carriage[j] * (g + col[f"a_{j}"]) for j in z_joints
    )
    carried = sum(col[f"drive_{j}"] - col[f"fric_{j}"] for j in z_joints)
    np.testing.assert_allclose(carried, need, rtol=1e-12, atol=1e-9)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["samples"] == 21
    assert set(summary["peak_drive"]) == {"1z", "2x", "2z", "3z", "4z"}
    peak = np.abs(values[:, [EXPECTED_COLUMNS.index(f"drive_{a}") for a in summary["peak_drive"]]])
    np.testing.assert_array_equal(peak.max(axis=0), list(summary["peak_drive"].values()))
    assert (tmp_path / "o" / "drives.png").stat().st_size > 10_000
    assert "peak |drive|" in out and "1z" in out
    # the paper's machine does not turn about z, and the six coordinates close it: the
    # spherical joints stay on their positioners' origins along every held direction
    assert np.all(col["gamma"] == 0.0)
    from dynamics.closure import rotation

    R = rotation(col["alpha"], col["beta"], col["gamma"])
    P = np.column_stack([col["x"], col["y"], col["z"]])
    for pos in mech.positioners:
        S = P + R @ pos.anchor
        for e in pos.constrained:
            k = "xyz".index(e)
            np.testing.assert_allclose(S[:, k], pos.origin[k], rtol=0, atol=1e-12)
    assert summary["machine"]["mobility"] == mech.mobility()
    assert summary["machine"]["redundancy"] == 2 and summary["machine"]["dof"] == 3
    assert mech.mobility() in out


def test_floats_round_trip(tmp_path, capsys):
    from dynamics.newton_euler import inverse_dynamics
    from studies.case import build_case
    from studies.config import load_case

    path = write(tmp_path, SHORT)
    case = build_case(load_case(path), tmp_path)
    r = inverse_dynamics(case.mechanism, case.trajectory, case.method)
    assert main(["inverse-dynamics", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    with open(tmp_path / "o" / "forces.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    drive = np.array(
        [[float(row[f"drive_{a}"]) for a in case.mechanism.actuator_names] for row in rows]
    )
    np.testing.assert_array_equal(drive, r.drive)  # bit for bit


def test_builtin_case_runs_without_a_file(tmp_path, capsys):
    code, out, _ = run(capsys, "inverse-dynamics", "--out", tmp_path, "--no-plots")
    assert code == 0
    assert "2001 samples" in out


def test_yaml_case(tmp_path, capsys):
    case = write(
        tmp_path,
        """
        mechanism:
          rods:
            E: 2.05e11
            3: {A: 2.75e-3}
        trajectory: {kind: paper, time: {start: 0, stop: 1, step: 0.5}}
        limits: {internal_force: 1000.0}
        """,
        "case.yaml",
    )
    same = write(
        tmp_path,
        """
        [mechanism.rods]
        E = 2.05e11
        3 = { A = 2.75e-3 }
        [trajectory]
        kind = "paper"
        time = { start = 0, stop = 1, step = 0.5 }
        [limits]
        internal_force = 1000.0
        """,
    )
    stiff = write(
        tmp_path,
        '[trajectory]\nkind = "paper"\ntime = { start = 0, stop = 1, step = 0.5 }\n',
        "stiff.toml",
    )
    drives = {}
    for name, path in (("yaml", case), ("toml", same), ("stiff", stiff)):
        code, _, err = run(
            capsys, "inverse-dynamics", path, "--out", tmp_path / name, "--no-plots"
        )
        assert code == 0, err
        with open(tmp_path / name / "forces.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        drives[name] = np.array(
            [[float(r[f"drive_{a}"]) for a in "1z 2x 2z 3z 4z".split()] for r in rows]
        )
    # The YAML values were applied: the same drives as the TOML case with the same values,
    # and not those of the preset's stiffer rod 3 (dc sheds load from a softer rod).
    # (the softer rod 3 puts ~574 N into f_int: its 500 N default bound is raised to 1000 N)
    np.testing.assert_array_equal(drives["yaml"], drives["toml"])
    assert np.abs(drives["yaml"] - drives["stiff"]).max() > 1.0


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ('[mechanism.platform]\nmass = "heavy"\n', "mechanism.platform.mass"),
        ("[mechanism.platfrom]\nmass = 1.0\n", "did you mean 'mechanism.platform'"),
        ("[mechanism.platform]\nmas = 500.0\n", "did you mean 'mechanism.platform.mass'"),
        ("[mechanism.platform]\nmass = inf\n", "finite"),
        ("[mechanism.platform]\nmass = -3.0\n", "greater than 0"),
        ("[mechanism.platform]\ninertia = [1.0, 2.0]\n", "mechanism.platform.inertia"),
        ('[mechanism]\npreset = "wang2024"\n', "known: 3ppps, 4ppps, wang2023"),
        ("[mechanism.rods.7]\nI = 1e-6\n", "mechanism.rods.7"),
        (
            "[mechanism.friction.axes.5x]\nmu_c = 0.1\n",
            "mechanism.friction.axes.5x: unknown joint",
        ),
        ('[mechanism.friction]\nmodel = "stribeck"\n', "mechanism.friction.model"),
        ("[mechanism.friction.axes.3x]\nk_ba = 1.5\n", "k_ba"),
        ('[allocation]\nmethod = "magic"\n', "known: mp, wpinv, dc, dc-full"),
        (
            '[trajectory]\nkind = "expression"\nz = "__import__(\'os\')"\n'
            'alpha = "0"\nbeta = "0"\n',
            "trajectory.z",
        ),
        (
            '[trajectory]\nkind = "expression"\nz = "1.24"\nalpha = "t.real"\nbeta = "0"\n',
            "trajectory.alpha",
        ),
        (
            '[trajectory]\nkind = "expression"\nz = "1.24"\nalpha = "0"\n',
            "trajectory.beta: required",
        ),
        ("[trajectory]\ntime = { start = 0.0, stop = 0.005, step = 0.01 }\n", "trajectory.time"),
        ('[trajectory]\nkind = "csv"\nfile = "nowhere.csv"\n', "nowhere.csv"),
        (
            '[trajectory]\nkind = "expression"\nz = "1.24 + 0.5*sin(t)"\nalpha = "0"\nbeta = "0"\n'
            "time = { start = 0.0, stop = 4.0, step = 0.01 }\n",
            "joint 1z leaves its stroke",
        ),
        ("[limits.stroke]\n1z = [1.2, 0.8]\n", "lower < upper"),
        ("[limits.drive]\n9z = [-1.0, 1.0]\n", "limits.drive.9z: unknown actuator"),
        ("[limits.drive]\n3x = [-1.0, 1.0]\n", "limits.drive.3x: 3x is a passive axis (no drive"),
        (
            '[mechanism.rods]\nfree_length = 0.2\n[trajectory]\nkind = "expression"\n'
            'z = "0.96"\nalpha = "0"\nbeta = "0"\n'
            "time = { start = 0.0, stop = 1.0, step = 0.1 }\n",
            "mechanism.positioners.1.rod: rod free length L_f = -0.0",
        ),
        ("name = 3\n", "name"),
        ("this is not toml\n", "not valid toml"),
    ],
)
def test_bad_input_exits_2_with_a_message(tmp_path, capsys, text, expect):
    case = write(tmp_path, text)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2
    assert expect in err
    assert "Traceback" not in err
    assert not (tmp_path / "o" / "forces.csv").exists()


def test_stroke_message_names_the_time(tmp_path, capsys):
    case = write(
        tmp_path,
        '[trajectory]\nkind = "expression"\nz = "1.24 + 0.5*sin(t)"\n'
        'alpha = "0"\nbeta = "0"\ntime = { start = 0.0, stop = 4.0, step = 0.01 }\n',
    )
    _, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    # d_1z = z - h = 1.0 + 0.5 sin t > 1.30 first when sin t > 0.6, i.e. t > 0.6435 s
    assert "t = 0.65 s" in err


def test_missing_case_file(tmp_path, capsys):
    code, _, err = run(capsys, "inverse-dynamics", tmp_path / "absent.toml", "--out", tmp_path)
    assert code == 2 and "no such file" in err


def test_help_explains_itself():
    for args in (["--help"], ["inverse-dynamics", "--help"]):
        proc = subprocess.run(
            [sys.executable, "-m", "studies.cli", *args],
            capture_output=True,
            text=True,
            check=False,
        )
        assert proc.returncode == 0
        assert "posture-align" in proc.stdout


def test_no_traceback_from_the_console(tmp_path):
    case = write(tmp_path, "[mechanism.platform]\nmass = nan\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "studies.cli",
            "inverse-dynamics",
            str(case),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "mechanism.platform.mass" in proc.stderr and "Traceback" not in proc.stderr


def test_a_bad_out_fails_before_any_computation(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    for out in (tmp_path / "file", tmp_path / "file" / "o"):
        code, _, err = run(capsys, "inverse-dynamics", "--out", out, "--no-plots")
        assert code == 2 and "is a file" in err and "Traceback" not in err


@pytest.mark.parametrize(
    "command",
    [
        ["inverse-dynamics"],
        ["compare"],
        ["plan", "case.toml"],
        ["verify"],
        ["align", "case.toml", "--measured", "m.csv"],
        ["study", "study.toml"],
    ],
)
@pytest.mark.parametrize("out", ["", "  "])
def test_an_empty_out_is_refused_by_every_command(tmp_path, capsys, monkeypatch, command, out):
    monkeypatch.chdir(tmp_path)  # Path("") is the current folder: nothing may be written there
    code, _, err = run(capsys, *command, "--out", out)
    assert code == 2 and f"--out: expected a folder, got {out!r}" in err, err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []


def test_outputs_are_one_set_and_stale_files_are_named(tmp_path, capsys):
    case = write(tmp_path, SHORT)
    out = tmp_path / "o"
    assert run(capsys, "inverse-dynamics", case, "--out", out)[0] == 0
    assert (out / "drives.png").exists()
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", out, "--no-plots")
    assert code == 0
    # drives.png of the first run is not this run's: it goes with the old set, and is named
    assert not (out / "drives.png").exists()
    assert "removed from an earlier run: drives.png" in err
    assert sorted(p.name for p in out.iterdir()) == [
        ".posture-align.json",
        "case.json",
        "forces.csv",
        "summary.json",
    ]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []


def test_a_full_disk_is_one_line_and_exit_2(tmp_path):
    # RLIMIT_FSIZE makes every write past 64 kB fail with EFBIG, as a full disk would
    # (Python ignores SIGXFSZ, so the write raises instead of killing the process).
    code = (
        "import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536)); "
        "from studies.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    out = tmp_path / "o"
    proc = subprocess.run(
        [sys.executable, "-c", code, "inverse-dynamics", "--out", str(out), "--no-plots"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert f"cannot write {out}/forces.csv" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # and nothing half-written is left: no set, no staging folder
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []


def test_every_problem_of_a_case_at_once(tmp_path, capsys):
    case = write(
        tmp_path,
        '[allocation]\nmethod = "magic"\n[limits.drive]\n9z = [-1.0, 1.0]\n'
        '[trajectory]\nkind = "expression"\nz = "1.24"\nalpha = "t.real"\nbeta = "0"\n',
    )
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2 and "Traceback" not in err
    for field in ("allocation.method", "limits.drive.9z", "trajectory.alpha"):
        assert field in err


def test_every_bad_limit_at_once_each_on_its_line_named_by_the_file(tmp_path, capsys):
    """limits.velocity.9z and limits.drive.2q both unknown, a stroke reversed, a passive axis
    bounded: all four said in one run (only the first was, one per run)."""
    case = write(tmp_path, '[limits]\nvelocity.9z = 0.1\ndrive.2q = [-10.0, 10.0]\n'
                           'stroke.1z = [1.3, 0.7]\ndrive.3x = [-1.0, 1.0]\n')
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2 and "Traceback" not in err
    lines = [ln.removeprefix("error: ") for ln in err.strip().splitlines()]
    assert all(ln.startswith(f"{case}: limits.") for ln in lines), lines
    for said in ("limits.velocity.9z: unknown joint", "limits.drive.2q: unknown actuator",
                 "limits.stroke.1z: expected [lower, upper] with lower < upper",
                 "limits.drive.3x: 3x is a passive axis"):
        assert sum(said in ln for ln in lines) == 1, (said, lines)


#: A motion long enough (20 001 samples with elastoplastic friction) to be
#: interrupted while it loads, computes, writes and plots.
def test_the_exit_codes_of_the_cli_and_the_commands_agree():
    from studies import cli
    from studies.commands import common

    assert (cli.EXIT_FAILURE, cli.EXIT_USAGE, cli.EXIT_INFEASIBLE) == (
        common.EXIT_FAILURE,
        common.EXIT_USAGE,
        common.EXIT_INFEASIBLE,
    )


TINY_STUDY = """
[study]
name = "tiny"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 2.0, step = 0.1 }
[base.mechanism.friction]
model = "none"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc"]
[sweep]
"mechanism.platform.mass" = [400.0, 561.0]
"""


def test_dask_logs_only_with_verbose(tmp_path):
    import socket

    study = write(tmp_path, TINY_STUDY, "study.toml")
    # Another cluster's dashboard on Dask's default port makes Dask warn: quiet too.
    taken = socket.socket()
    try:
        taken.bind(("", 8787))
        taken.listen()
    except OSError:  # already taken, by another cluster: the case this is about
        pass
    errs = {}
    for flags in ([], ["-v"]):
        proc = subprocess.run(
            [sys.executable, "-m", "studies.cli", *flags, "study", str(study)]
            + ["--out", str(tmp_path / f"o{len(flags)}"), "--scheduler", "local"]
            + ["--workers", "2", "--no-progress"],
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr
        errs[len(flags)] = proc.stderr
    taken.close()
    assert "distributed" not in errs[0], errs[0]  # Dask's own lines: hidden by default
    assert "INFO" not in errs[0]
    assert "distributed" in errs[1]  # and there with -v


def test_help_names_the_docs_this_installation_ships():
    from studies.cli import COMMAND_DOCS, build_parser, docs_dir

    docs = Path(docs_dir())
    for page in ("commands.md", "config.md", "model.md", "study.md", "verify.md", "align.md",
                 "api.md"):
        assert (docs / page).is_file(), page
    # the shipped pages are the repository's docs/ (pyproject ships them as package data)
    repo = ROOT_EXAMPLES.parents[1] / "docs"
    assert (docs / "config.md").read_bytes() == (repo / "config.md").read_bytes()
    pyproject = (ROOT_EXAMPLES.parents[1] / "pyproject.toml").read_text()
    assert '"docs/*.md"' in pyproject

    def squeezed(text):  # help is wrapped at spaces and hyphens: compare without whitespace
        return "".join(text.split())

    parser = build_parser()
    assert squeezed(f"{docs}/") in squeezed(parser.format_help())
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, command in sub.choices.items():
        page = f"{docs}/{COMMAND_DOCS.get(name, 'config.md')}"
        assert squeezed(page) in squeezed(command.format_help()), name


def test_a_case_that_does_not_build_is_named_by_its_file_as_when_invalid(tmp_path, capsys):
    case = tmp_path / "b3.toml"
    case.write_text("[trajectory]\ntime = {start = 0.0, stop = -1.0, step = 0.1}\n")
    assert main(["inverse-dynamics", str(case), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {case}: trajectory.time: stop = -1.0 s with start = 0.0 s; expected stop > start"
    )


def test_every_joint_out_of_stroke_and_every_missing_coordinate_is_named(tmp_path, capsys):
    """Not only the first: the strokes of all joints out of theirs, the coordinates missing."""
    low = tmp_path / "low.toml"
    low.write_text('[trajectory]\nkind = "expression"\nz = "0.56"\nalpha = "0"\nbeta = "0"\n')
    assert main(["inverse-dynamics", str(low), "--out", str(tmp_path / "a"), "--no-plots"]) == 2
    assert capsys.readouterr().err.rstrip().endswith("; also out of stroke: 2z 3z 4z")
    six = tmp_path / "six.toml"
    six.write_text(
        '[mechanism]\npreset = "3ppps"\n'
        '[trajectory]\nkind = "expression"\nz = "1.0"\nalpha = "0"\nbeta = "0"\n'
    )
    assert main(["inverse-dynamics", str(six), "--out", str(tmp_path / "b"), "--no-plots"]) == 2
    err = capsys.readouterr().err.rstrip()
    assert "trajectory.x: required when trajectory.kind = 'expression'" in err
    assert err.endswith("; y gamma too")


def test_a_shipped_example_case_runs_by_its_name_and_a_near_miss_is_named(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # no file of that name here
    code, out, err = run(capsys, "inverse-dynamics", "3ppps", "--out", tmp_path / "o",
                         "--no-plots")
    assert code == 0, err
    assert "case 3ppps:" in out
    code, _, err = run(capsys, "inverse-dynamics", "tigt", "--out", tmp_path / "o")
    assert code == 2
    assert "tigt: no such file, nor a shipped example case (did you mean 'tight'?)" in err


def test_an_examples_file_name_typed_where_there_is_no_such_file_names_the_example(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # no 3ppps.toml here: the shipped one is named 3ppps
    code, _, err = run(capsys, "plan", "3ppps.toml", "--out", tmp_path / "o")
    assert code == 2
    assert "3ppps.toml: no such file here" in err and "by its name alone: '3ppps'" in err
    code, _, err = run(capsys, "plan", "study_mass.toml", "--out", tmp_path / "o")
    assert code == 2 and "a study, run as: posture-align study mass" in err
    (tmp_path / "3ppps.toml").write_text("name = 'mine'\n")  # a file of that name comes first
    code, _, err = run(capsys, "plan", "3ppps.toml", "--out", tmp_path / "o")
    assert "no such file" not in err
    (tmp_path / "plan").mkdir()  # a folder of an example's name (an --out): the example
    code, _, err = run(capsys, "plan", "plan", "--out", tmp_path / "q", "--no-plots")
    assert code == 0, err
    (tmp_path / "3ppps").write_text('name = "mine"\n')  # a file of that name comes first
    code, out, _ = run(capsys, "inverse-dynamics", "3ppps", "--out", tmp_path / "p",
                       "--no-plots")
    assert code == 0 and "case mine:" in out


def test_writing_a_csv_never_imports_pandas_where_it_is_installed(tmp_path):
    """pyarrow's pa.array looks for pandas objects first, importing pandas wherever it is
    installed: 0.2 s of a small command's 0.9 s. A stand-in pandas on the path records any
    import of it (the test venv has no real one to notice)."""
    fake = tmp_path / "site" / "pandas"
    fake.mkdir(parents=True)
    marker = tmp_path / "imported"
    (fake / "__init__.py").write_text(
        f"open({str(marker)!r}, 'w').close()\nraise ImportError('stand-in pandas')\n"
    )
    import os

    root = ROOT_EXAMPLES.parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(root)])}
    out = subprocess.run(
        [sys.executable, "-m", "studies.cli", "inverse-dynamics", "--out", str(tmp_path / "o"),
         "--no-plots"], env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "o" / "forces.csv").stat().st_size > 0
    assert not marker.exists()


def test_verbose_is_taken_before_or_after_the_command():
    from studies.cli import build_parser

    parser = build_parser()
    for argv in (["-v", "plan", "x.toml"], ["plan", "x.toml", "-v"], ["plan", "-v", "x.toml"]):
        assert parser.parse_args(argv).verbose is True, argv
    assert parser.parse_args(["plan", "x.toml"]).verbose is False  # not given: quiet
    assert parser.parse_args(["study", "s.toml", "--verbose"]).verbose is True


def test_the_method_names_help_lists_are_the_registrys():
    from allocation import ALLOCATORS
    from studies.commands.common import METHOD_NAMES

    assert METHOD_NAMES == tuple(ALLOCATORS)
