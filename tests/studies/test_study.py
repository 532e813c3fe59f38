import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from posture_align.errors import ConfigError
from studies.cli import main
from studies.sweep import expand, load_study
from tests._helpers import TIMING

ROOT = Path(__file__).resolve().parents[2]

STUDY = """
[study]
name = "t"
[base.trajectory]
kind = "paper"
time = {{ start = 0.0, stop = {stop}, step = 0.05 }}
[base.mechanism.friction]
model = "none"
# dc puts up to ~890 N of internal force into the softer rod 3 (800 kg): beyond
# the 500 N default, which would mark those rows infeasible (exceeds-limits)
[base.limits]
internal_force = 2000.0
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "mp"]
[sweep]
mode = "{mode}"
"mechanism.platform.mass" = [400.0, 561.0, 800.0]
"mechanism.rods.3.A" = {areas}
"""


def write_study(tmp_path, mode="grid", areas="[5.5e-3, 2.75e-3]", stop=2.0, extra=""):
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(mode=mode, areas=areas, stop=stop) + textwrap.dedent(extra))
    return path


def summary(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in row.items() if k not in TIMING} for row in rows]


def test_grid_and_zip_expansion():
    grid = expand("grid", {"a": [1, 2, 3], "b": ["x", "y"]})
    assert len(grid) == 6 and grid[0] == {"a": 1, "b": "x"} and grid[-1] == {"a": 3, "b": "y"}
    zipped = expand("zip", {"a": [1, 2], "b": ["x", "y"]})
    assert zipped == [{"a": 1, "b": "x"}, {"a": 2, "b": "y"}]
    with pytest.raises(ConfigError, match="equal length"):
        expand("zip", {"a": [1, 2], "b": ["x"]})
    assert expand("grid", {}) == [{}]


def test_study_cases_carry_the_swept_values(tmp_path):
    study = load_study(write_study(tmp_path))
    assert len(study.cases) == 6
    assert study.paths == ["mechanism.platform.mass", "mechanism.rods.3.A"]
    c = study.cases[1]
    assert c.values == {"mechanism.platform.mass": 400.0, "mechanism.rods.3.A": 2.75e-3}
    assert c.data["mechanism"]["rods"]["3"]["A"] == 2.75e-3
    assert (
        len(load_study(write_study(tmp_path, mode="zip", areas="[1e-3, 2e-3, 3e-3]")).cases) == 3
    )


def test_run_writes_summary_and_physics_holds(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "study",
                str(write_study(tmp_path)),
                "--out",
                str(out),
                "--workers",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    rows = summary(out / "summary.csv")
    assert len(rows) == 12
    assert list(rows[0])[:5] == [
        "case",
        "analysis",
        "method",
        "mechanism.platform.mass",
        "mechanism.rods.3.A",
    ]
    assert {r["status"] for r in rows} == {"ok"}
    # heavier platform: every vertical peak grows, for both allocations
    for method in ("dc", "mp"):
        peaks = [
            float(r["peak_drive_1z"])
            for r in rows
            if r["method"] == method and r["mechanism.rods.3.A"] == "0.0055"
        ]
        assert peaks == sorted(peaks) and peaks[0] < peaks[-1]
    # mp has no internal force; dc with a softer rod 3 does
    assert all(float(r["peak_f_int"]) < 1e-8 for r in rows if r["method"] == "mp")
    assert all(
        float(r["peak_f_int"]) > 100
        for r in rows
        if r["method"] == "dc" and r["mechanism.rods.3.A"] == "0.00275"
    )
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Best strategy per metric" in html
    import pyarrow.dataset as ds

    table = ds.dataset(out / "results", partitioning="hive").to_table()
    [row] = [r for r in table.to_pylist() if r["case"] == "case-0000" and r["method"] == "dc"]
    assert len(row["series_t"]) == 41 and len(row["series_drive_3z"]) == 41


def test_bad_dotted_path_exits_2_before_running(tmp_path, capsys):
    path = write_study(tmp_path, extra='"mechanism.platform.mas" = [1.0]\n')
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "mechanism.platform.mas" in err and "did you mean" in err
    assert not out.exists()


def test_bad_value_exits_2_naming_the_path(tmp_path, capsys):
    path = write_study(tmp_path, areas='[5.5e-3, "thick"]')
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "mechanism.rods.3.A" in err and "thick" in err


def test_failing_case_is_recorded_and_others_finish(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        textwrap.dedent("""
        [base.trajectory]
        kind = "expression"
        time = { start = 0.0, stop = 2.0, step = 0.1 }
        alpha = "0"
        beta = "0"
        [[analyses]]
        kind = "inverse-dynamics"
        allocations = ["dc"]
        [sweep]
        "trajectory.z" = ["1.24 + 0.05*sin(t)", "1.24 + 0.5*sin(t)", "1.24 - 0.05*sin(t)"]
        """)
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--workers", "2", "--no-progress"]) == 1
    rows = summary(out / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert "leaves its stroke" in rows[1]["error"]


def _run_cli(args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "studies.cli", *args], env=env, **kw)


def _saved(out):
    from studies.ledger import LEDGER, Ledger

    return len(Ledger(out).load().done) if (out / LEDGER).exists() else 0


def test_resume_after_kill_gives_identical_summary(tmp_path):
    path = write_study(tmp_path, stop=20.0)
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert (
        _run_cli(["study", str(path), "--out", str(ref), "--workers", "1", "--no-progress"]).wait(
            timeout=300
        )
        == 0
    )
    proc = _run_cli(
        ["study", str(path), "--out", str(out), "--workers", "1", "--no-progress"],
        start_new_session=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and not _saved(out):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the scheduler and its worker, mid-study
    proc.wait()
    done = _saved(out)
    assert 1 <= done < 6, "the kill should land mid-study"
    assert not (out / "summary.csv").exists()
    assert (
        _run_cli(["study", str(path), "--out", str(out), "--workers", "1", "--no-progress"]).wait(
            timeout=300
        )
        == 0
    )
    assert summary(out / "summary.csv") == summary(ref / "summary.csv")


def test_dask_local_cluster_matches_local_processes(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    path = write_study(tmp_path, areas="[5.5e-3]")
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["study", str(path), "--out", str(a), "--workers", "2", "--no-progress"]) == 0
    assert (
        main(
            [
                "study",
                str(path),
                "--out",
                str(b),
                "--workers",
                "2",
                "--scheduler",
                "local",
                "--no-progress",
            ]
        )
        == 0
    )
    assert summary(a / "summary.csv") == summary(b / "summary.csv")


def test_other_study_in_the_same_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "study",
                str(write_study(tmp_path, areas="[5.5e-3]")),
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "study",
                str(write_study(tmp_path, areas="[2.0e-3]")),
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    # the study file's changed value named (it said only "a different study")
    err = capsys.readouterr().err
    assert "holds results of study 't' from another study file" in err
    assert "[0.0055] there, [0.002] in this run" in err


def test_plan_analysis_free_never_slower(tmp_path, capsys):
    path = tmp_path / "plan.toml"
    path.write_text(
        textwrap.dedent("""
        [base.path]
        kind = "waypoints"
        points = [[1.24, 0.0, 0.0], [1.27, 0.01, 0.005], [1.30, 0.02, 0.01]]
        [base.plan]
        grid = 60
        [base.limits.drive]
        2z = [-4000.0, 1760.0]
        [[analyses]]
        kind = "plan"
        method = "toppra"
        allocations = ["dc", "mp", "free"]
        [sweep]
        "mechanism.platform.mass" = [561.0, 600.0]
        """)
    )
    out = tmp_path / "out"
    # with 600 kg, dc and mp cannot hold the platform within 1760 N on 2z; free can
    assert main(["study", str(path), "--out", str(out), "--workers", "2", "--no-progress"]) == 3
    rows = summary(out / "summary.csv")
    status = {(r["case"], r["method"]): r["status"] for r in rows}
    assert status == {
        ("case-0000", "dc"): "ok",
        ("case-0000", "mp"): "ok",
        ("case-0000", "free"): "ok",
        ("case-0001", "dc"): "infeasible",
        ("case-0001", "mp"): "infeasible",
        ("case-0001", "free"): "ok",
    }
    assert all("limits.drive.2z" in r["error"] for r in rows if r["status"] == "infeasible")
    # the limit as a column of its own too (the report counts those rows as breaches of it)
    broken = {(r["case"], r["method"]): r["broken_limit"] for r in rows}
    assert broken[("case-0001", "dc")] == broken[("case-0001", "mp")] == "limits.drive.2z"
    assert broken[("case-0000", "dc")] == broken[("case-0001", "free")] == ""
    d = {r["method"]: float(r["duration"]) for r in rows if r["case"] == "case-0000"}
    assert d["free"] <= min(d["dc"], d["mp"]) * (1 + 1e-6)
    assert all(float(r["max_limit_excess"]) <= 5e-3 for r in rows if r["status"] == "ok")


@pytest.mark.parametrize("name", ["paper", "mass", "planning", "tolerance"])
def test_shipped_examples_run_by_name(tmp_path, capsys, name):
    out = tmp_path / name
    code = main(["study", name, "--out", str(out), "--workers", "2", "--no-progress"])
    rows = summary(out / "summary.csv")
    if name == "mass":
        # dc with the softer rod 3 puts more than the 500 N default into f_int from
        # 561 kg on (624 N ... 1111 N): those rows, and only they, exceed the limits
        beyond = {(r["mechanism.platform.mass"], r["method"]) for r in rows if r["status"] != "ok"}
        assert code == 3
        assert beyond == {(m, "dc") for m in ("561.0", "700.0", "850.0", "1000.0")}
        assert all(
            float(r["peak_f_int"]) > 500.0 and "exceed the [limits]" in r["error"]
            for r in rows
            if r["status"] != "ok"
        )
        assert all(r["mechanism.rods.3.A"] == "0.00275" for r in rows if r["status"] != "ok")
        # exit 3 is said to be the study's finding, not an error
        err = capsys.readouterr().err
        assert "note: exit 3: 4 rows beyond a limit or infeasible — the study's finding" in err
        rows = [r for r in rows if r["status"] == "ok"]
    elif name == "tolerance":
        # 64 Latin-hypercube parts: dc breaks a limit on some, the limit-aware qp on none
        assert code == 3 and len({r["case"] for r in rows}) == 64
        beyond = {r["method"] for r in rows if r["status"] != "ok"}
        assert beyond == {"dc"}
        assert all(float(r["mechanism.platform.com[2]"]) <= 0.05 for r in rows)
        html = (out / "report.html").read_text()
        assert "Probability of exceeding each limit" in html and "Spearman" in html
        assert "Table II" not in html  # the paper's timings are of its machine, not varied parts
        rows = [r for r in rows if r["status"] == "ok"]
    else:
        assert code == 0
    assert rows and {r["status"] for r in rows} == {"ok"}
    html = (out / "report.html").read_text()
    if name == "paper":
        assert "Table II" in html and "31.68" in html
    if name == "planning":
        # any allocation is never slower than a fixed one; TOPPRA and ocp agree on a fixed path
        for case in {r["case"] for r in rows}:
            d = {
                (r["analysis"], r["method"]): float(r["duration"])
                for r in rows
                if r["case"] == case
            }
            assert d[("plan-toppra", "free")] <= d[("plan-toppra", "dc")] * (1 + 1e-6)
            assert d[("plan-ocp", "dc")] == pytest.approx(d[("plan-toppra", "dc")], rel=0.01)


MINI = """
[study]
name = "mini"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.05 }
[[analyses]]
"""


def test_a_label_cannot_escape_out(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        MINI + 'kind = "inverse-dynamics"\nallocations = ["dc"]\nlabel = "../../escape"\n'
    )
    out = tmp_path / "a" / "b" / "out"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "analyses[0].label: expected a plain name" in err and "'../../escape'" in err
    assert not list(tmp_path.rglob("*.parquet")) and not out.exists()


@pytest.mark.parametrize(
    ("analysis", "message"),
    [
        (
            'kind = "compare"\nallocations = ["polygon:bogus"]',
            "analyses[0].allocations[0]: 'polygon:bogus': unknown polygon rule 'bogus'; "
            "expected one of",
        ),
        ('kind = "compare"\nallocations = ["polygon:../../x"]', "unknown polygon rule '../../x'"),
        (
            'kind = "compare"\nallocations = ["dc:center"]',
            "analyses[0].allocations[0]: 'dc:center': only polygon takes a ':rule' suffix",
        ),
        ('kind = "compare"\nallocations = ["nope"]', "analyses[0].allocations[0]:"),
        (
            'kind = "plan"\nmethod = "toppra"\nallocations = ["dc"]',
            "sweep (the base case): analyses[0] (toppra, dc): path: required",
        ),
        ('kind = "plan"', "analyses[0].method: required for kind 'plan'"),
    ],
)
def test_analyses_are_validated_at_load(tmp_path, capsys, analysis, message):
    path = tmp_path / "s.toml"
    path.write_text(MINI + analysis + "\n")
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_too_many_cases_are_refused_before_expanding(tmp_path, capsys):
    values = "[" + ", ".join(str(400.0 + i) for i in range(10_000)) + "]"
    areas = "[" + ", ".join(f"{1e-3 + i * 1e-7!r}" for i in range(10_000)) + "]"
    path = tmp_path / "s.toml"
    path.write_text(
        MINI + 'kind = "inverse-dynamics"\n[sweep]\n'
        f'"mechanism.platform.mass" = {values}\n"mechanism.rods.3.A" = {areas}\n'
    )
    start = time.perf_counter()
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert time.perf_counter() - start < 10
    err = capsys.readouterr().err
    assert "sweep: 100000000 cases (10000 × 10000, mode 'grid'); a study has at most 10000" in err


def test_every_problem_of_a_study_file_at_once(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        textwrap.dedent("""
        [study]
        name = 3
        [base.mechanism.platform]
        mass = "heavy"
        [[analyses]]
        kind = "inverse-dynamics"
        """)
    )
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "study.name: input should be a valid string" in err
    assert "base: mechanism.platform.mass: input should be a valid number" in err


LAYOUT_STUDY = """
[study]
name = "layout"
base = "{base}"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc"]
[sweep]
mode = "grid"
"mechanism.positioners.B.rod.A" = [5.5e-3, 2.75e-3]
"mechanism.positioners.A.anchor" = [[-1.5, -0.8, -0.2], [-1.4, -0.8, -0.2]]
"""


def test_a_sweep_sets_a_layouts_positioners_by_name(tmp_path, capsys):
    from studies.case import build_case
    from studies.config import validate_case

    path = tmp_path / "study.toml"
    path.write_text(LAYOUT_STUDY.format(base=ROOT / "studies" / "examples" / "3ppps.toml"))
    study = load_study(path)
    assert len(study.cases) == 4
    for c in study.cases:
        mech = build_case(validate_case(c.data), ROOT / "studies" / "examples").mechanism
        a, b, other = mech.positioners
        assert b.rod.A == c.values["mechanism.positioners.B.rod.A"]
        assert a.rod.A == other.rod.A == 5.5e-3  # only B's rod
        # a vector value is one summary column per element, each a number
        anchor = [c.values[f"mechanism.positioners.A.anchor[{k}]"] for k in range(3)]
        assert a.anchor.tolist() == anchor
    # the base file is left as it is, and the study runs
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    rows = summary(tmp_path / "o" / "summary.csv")
    assert len(rows) == 4 and "mechanism.positioners.A.anchor" not in rows[0]
    for r, c in zip(rows, study.cases, strict=True):
        for k in range(3):
            column = f"mechanism.positioners.A.anchor[{k}]"
            assert float(r[column]) == c.values[column]


@pytest.mark.parametrize(
    ("key", "message"),
    [
        (
            "mechanism.positioners.B2.rod.A",
            "no entry of mechanism.positioners is named 'B2'; did you mean "
            "mechanism.positioners.B? (the names: A B C)",
        ),
        (
            "mechanism.positioners.A",
            "mechanism.positioners is a list; name an entry and a key in it",
        ),
    ],
)
def test_a_sweep_by_a_positioner_name_that_is_not_there_exits_2(tmp_path, capsys, key, message):
    path = tmp_path / "study.toml"
    text = LAYOUT_STUDY.format(base=ROOT / "studies" / "examples" / "3ppps.toml")
    path.write_text(text.replace('"mechanism.positioners.B.rod.A"', f'"{key}"'))
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err


def test_a_sweep_into_positioners_the_base_does_not_write_out_exits_2(tmp_path, capsys):
    path = write_study(tmp_path, extra='"mechanism.positioners.B.rod.A" = [1e-3]\n')
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "the base case has no mechanism.positioners" in capsys.readouterr().err


def test_a_study_argument_that_is_a_folder_or_a_misspelt_example_is_told_so(tmp_path, capsys):
    (tmp_path / "adir").mkdir()
    assert main(["study", str(tmp_path / "adir"), "--out", str(tmp_path / "o")]) == 2
    assert "adir: a folder, not a study file" in capsys.readouterr().err
    assert main(["study", "tolerence", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "tolerence: no such study file" in err and "did you mean 'tolerance'?" in err
    assert main(["study", "study_tolerance.toml", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err  # the shipped file's name, typed in a folder without it
    assert "no such study file here" in err and "posture-align study tolerance" in err
    assert not (tmp_path / "o").exists()


def test_a_case_file_given_as_a_study_is_named_so_in_one_line(tmp_path, capsys):
    case = ROOT / "studies" / "examples" / "3ppps.toml"
    code = main(["study", str(case), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "3ppps.toml: a case file ([mechanism] [trajectory] [allocation]), not a study" in err[0]
    assert '[study] base = "3ppps.toml"' in err[0]
    assert not (tmp_path / "o").exists()
