"""``[study] series``: which time series a study's rows store, checked before anything runs."""

import csv
import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from posture_align.errors import ConfigError
from posture_align.version import version
from studies.cli import main
from studies.dataset import SCHEMA_FILE, SERIES_PREFIX, read_results
from studies.series_select import check_setting, selected
from studies.study_digest import LIMITS_RULE, MINMAX_SCALE_RULE
from studies.sweep import load_study
from tests._helpers import TIMING

ROOT = Path(__file__).resolve().parents[2]

# an inverse-dynamics analysis (two methods) and a plan, on two cases
STUDY = """
[study]
name = "series"
{series}
[base.trajectory]
kind = "expression"
time = {{ start = 0.0, stop = 1.0, step = 0.05 }}
z = "1.24 + 0.05*sin(t)"
alpha = "0"
beta = "0"
[base.mechanism.friction]
model = "none"
[base.path]
kind = "waypoints"
points = [[1.24, 0.0, 0.0], [1.27, 0.01, 0.005]]
[base.plan]
grid = 30
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "mp"]
{plan}
[sweep]
"mechanism.platform.mass" = [400.0, 500.0]
"""

PLAN = """
[[analyses]]
kind = "plan"
method = "toppra"
allocations = ["dc"]
"""

ACTUATORS = ("1z", "2x", "2z", "3z", "4z")


def write(tmp_path, series="", plan=True, name="study.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(STUDY.format(series=series, plan=PLAN if plan else "")))
    return path


def run(path, out, *extra):
    return main(["study", str(path), "--out", str(out), "--no-progress", "--workers", "1", *extra])


def summary(out):
    with open(out / "summary.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def rows(out):
    """The dataset's rows, keyed by (case, analysis, method), timing columns left out."""
    table = ds.dataset(out / "results", partitioning="hive").to_table()
    return {
        (r["case"], r["analysis"], r["method"]): {k: v for k, v in r.items() if k not in TIMING}
        for r in table.to_pylist()
    }


def stored(row):
    """The series a row holds (the dataset's read gives the other analyses' columns as null)."""
    return [
        k.removeprefix(SERIES_PREFIX)
        for k, v in row.items()
        if k.startswith(SERIES_PREFIX) and v is not None
    ]


def series_columns(out):
    return {
        n
        for p in (out / "results").rglob("*.parquet")
        for n in pq.read_schema(p).names
        if n.startswith(SERIES_PREFIX)
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study run with the default (every series stored)."""
    tmp = tmp_path_factory.mktemp("all")
    out = tmp / "out"
    assert run(write(tmp), out) == 0
    return out


def test_the_default_stores_every_series_and_keeps_the_digest(reference, tmp_path):
    study = load_study(write(tmp_path))
    assert study.series == "all"
    # the digest of a study without the key is computed as before the key existed
    # (with the rules of the limits check and of minmax's scales, held since each changed)
    old = hashlib.sha256(
        json.dumps(
            {
                "analyses": [a.model_dump() for a in study.analyses],
                "cases": [c.data for c in study.cases],
                "inputs": study.inputs,
                "version": version(),
                "limits_rule": LIMITS_RULE,
                "minmax_scale_rule": MINMAX_SCALE_RULE,
            },
            sort_keys=True,
            default=str,
        ).encode()
    ).hexdigest()[:16]
    assert study.digest == old
    assert load_study(write(tmp_path, 'series = "all"', name="b.toml")).digest == old
    assert "series" not in json.loads((reference / "study.json").read_text())
    got = rows(reference)
    dc = got[("case-0000", "inverse-dynamics", "dc")]
    assert len(stored(dc)) == 63  # forces.csv's columns and status
    assert len(dc["series_t"]) == 21 and dc["series_status"] == ["ok"] * 21
    plan = got[("case-0000", "plan-toppra", "dc")]
    assert plan["series_s_dot"] is not None and plan["series_force_t"] is not None


def test_a_star_stores_what_the_default_stores_bit_for_bit(reference, tmp_path):
    """Every column made one by one (forces_subset, the plan's subset) equals the whole matrix."""
    out = tmp_path / "out"
    assert run(write(tmp_path, 'series = ["*"]'), out) == 0
    got, want = rows(out), rows(reference)
    assert got.keys() == want.keys()
    for key, row in want.items():
        assert list(got[key]) == list(row), key  # the same columns, in the same order
        assert got[key] == row, key
    assert summary(out) == summary(reference)


def test_none_stores_no_series_and_the_dataset_reads_in_one_call(reference, tmp_path):
    out = tmp_path / "out"
    assert run(write(tmp_path, 'series = "none"'), out) == 0
    assert series_columns(out) == set()
    assert series_columns(reference)  # the default's do
    # the metrics are computed from the full result, as with every series stored
    assert summary(out) == summary(reference)
    table = read_results(out)
    assert table.num_rows == len(summary(out)) == 6
    csv_columns = set(summary(out)[0]) | TIMING
    assert csv_columns <= set(table.column_names)
    assert ds.dataset(out / "results", partitioning="hive").to_table().num_rows == 6
    partitions = {p.parent for p in (out / "results").rglob("batch-*.parquet")}
    assert len(partitions) == 3
    for folder in partitions:  # the schema files hold the dataset's columns, no series
        names = pq.read_schema(folder / SCHEMA_FILE).names
        assert "peak_f_int" in names and not any(n.startswith(SERIES_PREFIX) for n in names)
    assert json.loads((out / "study.json").read_text())["series"] == "none"
    assert "Time series: none stored" in (out / "report.html").read_text(encoding="utf-8")
    assert "Time series:" not in (reference / "report.html").read_text(encoding="utf-8")
    # much smaller than the default's files
    size = sum(p.stat().st_size for p in (out / "results").rglob("*.parquet"))
    assert size < 0.5 * sum(p.stat().st_size for p in (reference / "results").rglob("*.parquet"))


def test_a_pattern_list_stores_exactly_the_columns_it_matches(reference, tmp_path):
    out = tmp_path / "out"
    patterns = '["t", "drive_*", "status", "s_dot", "force_z"]'
    assert run(write(tmp_path, f"series = {patterns}"), out) == 0
    got, want = rows(out), rows(reference)
    drives = [f"drive_{a}" for a in ACTUATORS]
    expect = {
        "inverse-dynamics": ["t", *drives, "status"],
        "plan-toppra": ["t", "s_dot", "force_z", *drives],  # a plan has no status series
    }
    for key, row in got.items():
        assert sorted(stored(row)) == sorted(expect[key[1]]), key
        for name in stored(row):
            assert row[SERIES_PREFIX + name] == want[key][SERIES_PREFIX + name], (key, name)
    assert series_columns(out) == {SERIES_PREFIX + n for v in expect.values() for n in v}
    for label, names in expect.items():  # each file's columns in the order of the full set
        for path in (out / "results" / f"analysis={label}").rglob("batch-*.parquet"):
            held = [n for n in pq.read_schema(path).names if n.startswith(SERIES_PREFIX)]
            assert held == [SERIES_PREFIX + n for n in names], path
    assert summary(out) == summary(reference)


def test_a_pattern_that_matches_nothing_names_the_field_and_the_columns(tmp_path):
    path = write(tmp_path, 'series = ["drive_*", "drve_*", "series_t"]', plan=False)
    with pytest.raises(ConfigError) as err:
        load_study(path)
    text = str(err.value)
    assert "study.series" in text and "'drve_*'" in text and "'series_t'" in text
    assert "'drive_*'" not in text.partition(" match ")[0]  # that one matches
    assert "without the 'series_' prefix" in text
    assert "drive_1z" in text and "f_int" in text and "status" in text  # what exists
    assert len(text.splitlines()) == 1
    # a plan's columns count: s_dot matches only there
    load_study(write(tmp_path, 'series = ["s_dot"]', name="plan.toml"))
    with pytest.raises(ConfigError, match="study.series"):
        load_study(write(tmp_path, 'series = ["s_dot"]', plan=False, name="id.toml"))


@pytest.mark.parametrize(
    "value, expect",
    [
        ('"drive_*"', "a single pattern goes in a list"),
        ("[]", 'write series = "none"'),
        ('[""]', "non-empty string"),
        ("3", 'expected "all", "none"'),
        ('"None"', 'expected "all", "none"'),
    ],
)
def test_a_bad_setting_is_one_message_naming_study_series(tmp_path, value, expect):
    with pytest.raises(ConfigError) as err:
        load_study(write(tmp_path, f"series = {value}", plan=False))
    lines = str(err.value).splitlines()
    assert len(lines) == 1 and "study.series" in lines[0] and expect in lines[0]


def test_the_cli_refuses_a_bad_value_with_exit_2_and_no_traceback(tmp_path):
    path = write(tmp_path, 'series = ["drive_9*"]', plan=False)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "studies.cli", "study", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr
    assert "study.series" in proc.stderr and "drive_9*" in proc.stderr
    assert "drive_1z" in proc.stderr  # the columns there are
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # refused before anything was made


def test_resuming_with_another_setting_is_refused_naming_it(tmp_path, capsys):
    out = tmp_path / "out"
    none = write(tmp_path, 'series = "none"', plan=False, name="none.toml")
    assert run(none, out) == 0
    capsys.readouterr()
    for other in ("", 'series = ["drive_*"]'):  # the default, and a list
        assert run(write(tmp_path, other, plan=False, name="other.toml"), out) == 2
        err = capsys.readouterr().err
        assert 'study.series = "none"' in err and "mix rows" in err, err
    assert series_columns(out) == set()  # nothing was added
    # the same setting resumes
    assert run(none, out) == 0
    assert "0 cases run, 2 already done" in capsys.readouterr().out


def test_a_folder_of_the_default_refuses_a_selection(reference, tmp_path, capsys):
    path = write(tmp_path, 'series = ["drive_*"]')
    assert run(path, reference) == 2
    assert 'study.series = "all"' in capsys.readouterr().err


def test_selection_helpers():
    names = ["t", "drive_1z", "drive_2x", "Drive_2x", "f_int", "status"]
    assert selected(names, "all") == names
    assert selected(names, "none") == []
    assert selected(names, ["f_int", "drive_*"]) == ["drive_1z", "drive_2x", "f_int"]
    assert selected(names, ["[Dd]rive_?x"]) == ["drive_2x", "Drive_2x"]
    assert selected(names, ["DRIVE_*"]) == []  # case-sensitive
    assert check_setting(["t"]) == ["t"]
    with pytest.raises(ValueError, match="a list"):
        check_setting("t")
    for slip, word in (("ALL", "all"), (" None", "none")):
        with pytest.raises(ValueError, match=f'lower case: "{word}"'):
            check_setting(slip)


def test_a_changed_rule_of_the_results_changes_the_digest(tmp_path, monkeypatch):
    """A folder computed under another limits or minmax-scale rule is not resumed into it."""
    import studies.study_digest as digest

    path = write(tmp_path)
    now = load_study(path).digest
    for rule in ("LIMITS_RULE", "MINMAX_SCALE_RULE"):
        with monkeypatch.context() as m:
            m.setattr(digest, rule, getattr(digest, rule) - 1)
            assert load_study(path).digest != now, rule
    # the csv rates' rule is only in the digest of a study with a csv motion
    with monkeypatch.context() as m:
        m.setattr(digest, "CSV_RATES_RULE", digest.CSV_RATES_RULE - 1)
        assert load_study(path).digest == now


def test_a_study_of_a_csv_motion_holds_the_rule_of_its_rates(tmp_path, monkeypatch):
    """A folder whose csv motion was splined (rule 1) is not resumed by one reading its rates."""
    import studies.study_digest as digest

    lines = ["t,z,alpha,beta"] + [f"{0.1 * k!r},1.24,0.0,0.0" for k in range(11)]
    (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    path = tmp_path / "csv.toml"
    path.write_text(
        textwrap.dedent(
            """
            [study]
            name = "csv"
            [base]
            trajectory = { kind = "csv", file = "m.csv" }
            [[analyses]]
            kind = "inverse-dynamics"
            allocations = ["dc"]
            [sweep]
            "mechanism.platform.mass" = [500.0, 600.0]
            """
        )
    )
    now = load_study(path).digest
    with monkeypatch.context() as m:
        m.setattr(digest, "CSV_RATES_RULE", digest.CSV_RATES_RULE - 1)
        assert load_study(path).digest != now
