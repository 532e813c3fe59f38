"""A study row's ``config``, saved as a case file, reruns that row: its method, not the case's."""

import json
import textwrap

import pyarrow.dataset as ds
import pytest

from studies.analyses import row_config
from studies.cli import main
from studies.entry import load_case

# The tight limits of tight.toml, with the case's own method qp and a key only qp reads:
# dc is beyond 1900 N on 2z, qp holds it, so the rows differ.
STUDY = """
[study]
name = "rows"
[base.mechanism.friction]
model = "none"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 2.0, step = 0.1 }
[base.limits]
internal_force = 500.0
[base.limits.drive]
2z = [-4000.0, 1900.0]
4z = [-4000.0, 1900.0]
[base.allocation]
method = "qp"
solver = "osqp"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "qp", "polygon:center"]
[[analyses]]
kind = "compare"
allocations = ["mp"]
[sweep]
"mechanism.rods.3.A" = [2.75e-3]
"""

PLAN = """
[study]
name = "plan-rows"
[base.path]
kind = "waypoints"
points = [[1.24, 0.0, 0.0], [1.27, 0.01, 0.005], [1.30, 0.02, 0.01]]
[base.plan]
grid = 30
[base.limits.drive]
2z = [-4000.0, 1760.0]
[[analyses]]
kind = "plan"
method = "toppra"
allocations = ["dc", "free"]
[sweep]
"mechanism.platform.mass" = [561.0]
"""


def _rows(tmp_path, text):
    (tmp_path / "study.toml").write_text(textwrap.dedent(text))
    out = tmp_path / "out"
    main(["study", str(tmp_path / "study.toml"), "--out", str(out), "--no-progress"])
    rows = ds.dataset(out / "results", partitioning="hive").to_table().to_pylist()
    assert rows and all(r["status"] in ("ok", "infeasible") for r in rows)
    return rows


def _saved(tmp_path, row):
    path = tmp_path / f"{row['analysis']}-{row['method'].replace(':', '-')}.json"
    path.write_text(row["config"])
    return path


def test_each_rows_config_selects_its_allocation_and_reruns_it(tmp_path, capsys):
    rows = _rows(tmp_path, STUDY)
    assert {(r["analysis"], r["method"]) for r in rows} == {
        ("inverse-dynamics", "dc"),
        ("inverse-dynamics", "qp"),
        ("inverse-dynamics", "polygon:center"),
        ("compare", "mp"),
    }
    for row in rows:
        case = load_case(_saved(tmp_path, row))  # loads: keys dc does not read are dropped
        name, _, rule = row["method"].partition(":")
        assert case.method == name == case.config.allocation.method
        assert case.config.allocation.rule == (rule or None)
        assert case.config.allocation.solver == ("osqp" if name == "qp" else None)
    dc = next(r for r in rows if r["method"] == "dc")
    qp = next(r for r in rows if r["method"] == "qp")
    assert dc["status"] == "infeasible" and qp["status"] == "ok"
    assert dc["peak_drive_2z"] > 1900.0 >= qp["peak_drive_2z"] - 1e-6
    # the dc row's config run alone gives the dc row, not the case's qp
    out = tmp_path / "dc"
    main(["inverse-dynamics", str(_saved(tmp_path, dc)), "--out", str(out), "--no-plots"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "dc"
    for act, peak in summary["peak_drive"].items():
        assert peak == pytest.approx(dc[f"peak_drive_{act}"], rel=1e-9)


def test_a_plan_rows_config_selects_its_planner_and_allocation(tmp_path, capsys):
    rows = _rows(tmp_path, PLAN)
    for row in rows:
        plan = load_case(_saved(tmp_path, row)).config.plan
        assert (plan.method, plan.allocation) == ("toppra", row["method"])
    free = next(r for r in rows if r["method"] == "free")
    out = tmp_path / "free"
    main(["plan", str(_saved(tmp_path, free)), "--out", str(out), "--no-plots"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["allocation"] == "free"
    assert summary["duration"] == pytest.approx(free["duration"], rel=1e-9)
    # an ocp analysis selects its planner the same way
    config = json.loads(free["config"])
    assert row_config(config, {"kind": "plan", "method": "ocp"}, "dc")["plan"] == {
        **config["plan"],
        "method": "ocp",
        "allocation": "dc",
    }


def test_a_study_in_a_relative_folder_runs_where_the_worker_stands(tmp_path, monkeypatch):
    """A remote scheduler's worker has a working folder of its own: the case's files and the
    results folder reach it absolute, and each row's config names its file absolute, so that
    it reruns from any folder."""
    from studies.analyses import run_case
    from studies.entry import run_study
    from studies.executor import payloads
    from studies.store import StudyStore
    from studies.sweep import load_study

    here = tmp_path / "here"
    here.mkdir()
    rows = "\n".join(f"{0.5 * k},{1.24 + 0.01 * k},{0.001 * k},{0.0005 * k}" for k in range(5))
    (here / "traj.csv").write_text("t,z,alpha,beta\n" + rows + "\n")
    (here / "base.toml").write_text(
        '[mechanism.friction]\nmodel = "none"\n[trajectory]\nkind = "csv"\nfile = "traj.csv"\n'
    )
    (here / "study.toml").write_text(
        '[study]\nname = "csv"\nbase = "base.toml"\nseries = "none"\n'
        '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["dc"]\n'
        '[sweep]\n"mechanism.platform.mass" = [500.0, 600.0]\n'
    )
    monkeypatch.chdir(here)
    study = load_study("study.toml")
    outcome = run_study(study, "out")
    assert outcome.out == here / "out" and outcome.out.is_absolute()
    [payload] = payloads(study, (tmp_path / "elsewhere-out").absolute())[:1]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the worker's own folder
    store = StudyStore(tmp_path / "elsewhere-out")
    [row] = run_case(payload, store)
    assert row["status"] == "ok", row["error"]
    config = json.loads(store.configs[payload["case_id"]][""])
    assert config["trajectory"]["file"] == str(here / "traj.csv")
    # the dataset's config of the study run in `here` too, rerun from another folder
    table = ds.dataset(here / "out" / "results", partitioning="hive").to_table(
        columns=["config"]
    )
    saved = json.loads(table.column("config")[0].as_py())
    assert saved["trajectory"]["file"] == str(here / "traj.csv")
    (elsewhere / "case.json").write_text(json.dumps(saved))
    assert main(["inverse-dynamics", "case.json", "--out", "rerun", "--no-plots"]) == 0


def test_a_polygon_rule_is_spelt_alike_on_every_command(tmp_path, capsys):
    """``polygon:center`` as compare and a study take it runs with inverse-dynamics --method
    too, its case.json naming the rule; an unknown rule is refused by name on both."""
    out = tmp_path / "p"
    assert main(["inverse-dynamics", "--method", "polygon:center", "--out", str(out),
                 "--no-plots"]) == 0  # fmt: skip
    saved = json.loads((out / "case.json").read_text())
    assert saved["allocation"] == {"method": "polygon", "rule": "center"}
    capsys.readouterr()
    rows = [["inverse-dynamics", "--method", "polygon:centre"], ["compare", "--methods",
            "polygon:centre"], ["inverse-dynamics", "--method", "dc:center"]]  # fmt: skip
    for argv in rows:
        assert main([*argv, "--out", str(tmp_path / "x"), "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert (
            "unknown polygon rule 'centre'; expected one of nearest, center, minmax" in err
            if "centre" in argv[-1]
            else "'dc:center': only polygon takes a ':rule' suffix" in err
        ), err


def test_a_method_whose_backend_is_missing_is_refused_before_any_runs(monkeypatch):
    from posture_align.errors import SolverError
    from studies import compare

    def missing(name):
        if name == "qp":
            raise SolverError("allocation 'qp' needs the package osqp, which is not installed")
        return object()

    monkeypatch.setattr(compare, "get_allocator", missing)
    with pytest.raises(SolverError, match=r"^--methods: qp: allocation 'qp' needs the package"):
        compare.parse_methods("dc,qp")
