"""Provenance: version and resolved config in every JSON output, units and config in Parquet."""

import csv
import json

import numpy as np
import pyarrow.parquet as pq
import yaml

from posture_align.version import version
from studies.entry import load_case
from studies.provenance import column_unit, resolved_config
from studies.store import StudyStore
from tests._helpers import run, write

CASE = """
[trajectory]
kind = "paper"
time = { start = 0.0, stop = 1.0, step = 0.1 }

[mechanism.platform]
mass = 600.0
"""


def drives(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    names = [k for k in rows[0] if k.startswith("drive_")]
    return np.array([[float(r[n]) for n in names] for r in rows])


def test_summary_config_reproduces_the_run(tmp_path, capsys):
    case = write(tmp_path, CASE)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "a", "--no-plots")
    assert code == 0, err
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["version"] == version()
    config = summary["config"]
    assert config["mechanism"]["platform"]["mass"] == 600.0
    assert config["allocation"]["method"]  # the default filled in
    # fed back as a case file, YAML and JSON (JSON is YAML), it gives the same drives
    (tmp_path / "again.yaml").write_text(yaml.safe_dump(config))
    (tmp_path / "again_json.yaml").write_text(json.dumps(config))
    for name in ("again.yaml", "again_json.yaml"):
        out = tmp_path / name.replace(".", "_")
        code, _, err = run(capsys, "inverse-dynamics", tmp_path / name, "--out", out, "--no-plots")
        assert code == 0, err
        np.testing.assert_array_equal(
            drives(out / "forces.csv"), drives(tmp_path / "a" / "forces.csv")
        )
        again = json.loads((out / "summary.json").read_text())["config"]
        assert again == config


def test_comparison_sidecar_carries_version_and_config(tmp_path, capsys):
    case = write(tmp_path, CASE)
    code, _, err = run(
        capsys, "compare", case, "--out", tmp_path / "c", "--methods", "dc,mp", "--no-plots"
    )
    assert code == 0, err
    side = json.loads((tmp_path / "c" / "comparison.json").read_text())
    assert side["version"] == version()
    assert side["config"] == resolved_config(load_case(case))
    assert side["methods"] == ["dc", "mp"]


def test_parquet_schema_holds_units_and_config(tmp_path):
    from studies.dataset import write_batch

    case = load_case(write(tmp_path, CASE))
    store = StudyStore(tmp_path / "s")
    store.write_series("c0", "x-dc", {"t": [0.0, 1.0], "drive_1z": [1.0, 2.0], "d_2x": [0.0, 0.1]})
    store.write_config("c0", resolved_config(case))
    store.write_rows("c0", [{"case": "c0", "analysis": "x", "method": "dc", "status": "ok"}])
    meta = {b"posture_align.version": version().encode()}
    [path] = write_batch(tmp_path / "s", "b", store.take("c0"), {}, meta)
    schema = pq.read_schema(tmp_path / "s" / path)
    units = json.loads(schema.metadata[b"posture_align.units"])
    assert units["series_t"] == "s" and units["series_drive_1z"] == "N"
    assert units["series_d_2x"] == "m"
    [row] = pq.read_table(tmp_path / "s" / path).to_pylist()
    assert json.loads(row["config"]) == resolved_config(case)
    assert schema.metadata[b"posture_align.version"].decode() == version()


def test_column_units():
    assert column_unit("alpha_dot") == "rad/s"
    assert column_unit("force_z") == "m"
    assert column_unit("z_ddot") == "m/s²"
    assert column_unit("s_dot") == "1/s"
    assert column_unit("F3y") == "N"
    assert column_unit("a_4z") == "m/s²"


STUDY = """
[study]
name = "p"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.1 }
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc"]
[sweep]
mode = "grid"
"mechanism.platform.mass" = [500.0, 600.0]
"""


def test_study_case_folders_keep_their_resolved_case(tmp_path, capsys):
    from studies.cli import main

    (tmp_path / "study.toml").write_text(STUDY)
    out = tmp_path / "o"
    assert main(["study", str(tmp_path / "study.toml"), "--out", str(out), "--no-progress"]) == 0
    import pyarrow.dataset as ds

    rows = ds.dataset(out / "results", partitioning="hive").to_table().to_pylist()
    assert len(rows) == 2
    masses = set()
    for row in rows:
        config = json.loads(row["config"])
        masses.add(config["mechanism"]["platform"]["mass"])
        assert config["mechanism"]["platform"]["mass"] == row["mechanism.platform.mass"]
    assert masses == {500.0, 600.0}


def test_resolved_gives_every_value_the_config_leaves_to_the_preset(tmp_path, capsys):
    from pathlib import Path

    import posture_align as pa
    from studies.cli import main

    root = Path(__file__).resolve().parents[2]
    case_file = root / "studies" / "examples" / "tight.toml"
    assert main(["inverse-dynamics", str(case_file), "--method", "dc", "--out",
                 str(tmp_path / "o"), "--no-plots"]) == 3  # fmt: skip
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    config, resolved = summary["config"], summary["resolved"]
    assert "1z" not in config["limits"]["drive"]  # left to the defaults ...
    case = pa.load_case(case_file)
    for k, name in enumerate(case.mechanism.actuator_names):  # ... given here
        assert resolved["limits"]["drive"][name] == case.limits.drive[k].tolist()
    for k, name in enumerate(case.mechanism.joint_names):
        assert resolved["limits"]["stroke"][name] == case.limits.stroke[k].tolist()
    rods = [p["rod"] for p in resolved["mechanism"]["positioners"]]
    assert [r["A"] for r in rods] == [p.rod.A for p in case.mechanism.positioners]
    assert resolved["mechanism"]["platform"]["mass"] == case.mechanism.platform.mass


def test_a_rod_override_is_written_as_the_case_file_writes_it(tmp_path, capsys):
    """[mechanism.rods.3] comes back as mechanism.rods."3" (not the model's per_rod), and
    the written case reruns to the same drives, which differ from the rods' defaults."""
    rods = CASE + "\n[mechanism.rods]\nE = 2.0e11\n[mechanism.rods.3]\nA = 2.75e-3\n"
    case = write(tmp_path, rods)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "a", "--no-plots")
    assert code in (0, 3), err
    written = json.loads((tmp_path / "a" / "case.json").read_text())
    assert written["mechanism"]["rods"] == {"E": 2.0e11, "3": {"A": 2.75e-3}}
    code, _, err = run(
        capsys, "inverse-dynamics", tmp_path / "a" / "case.json", "--out", tmp_path / "b",
        "--no-plots",
    )  # fmt: skip
    assert code in (0, 3), err
    np.testing.assert_array_equal(
        drives(tmp_path / "b" / "forces.csv"), drives(tmp_path / "a" / "forces.csv")
    )
    code, _, err = run(
        capsys,
        "inverse-dynamics",
        write(tmp_path, CASE, "plain.toml"),
        "--out",
        tmp_path / "c",
        "--no-plots",
    )
    assert code == 0, err
    assert not np.array_equal(
        drives(tmp_path / "c" / "forces.csv"), drives(tmp_path / "a" / "forces.csv")
    )


def test_the_trajectory_table_holds_the_keys_its_kind_reads(tmp_path, capsys):
    (tmp_path / "m.csv").write_text(
        "\n".join(["t,z,alpha,beta", *(f"{0.1 * k!r},1.24,0.0,0.0" for k in range(11))]) + "\n"
    )
    csv_case = write(tmp_path, '[trajectory]\nkind = "csv"\nfile = "m.csv"\n', name="csv.toml")
    paper = write(tmp_path, CASE, name="paper.toml")
    for case, unread, read in ((csv_case, "time", "derivatives"), (paper, "derivatives", "time")):
        config = resolved_config(load_case(case))
        assert unread not in config["trajectory"] and read in config["trajectory"]
        # and the case.json written loads back to the same run
        out = tmp_path / case.stem
        assert run(capsys, "inverse-dynamics", case, "--out", out, "--no-plots")[0] == 0
        again = tmp_path / f"{case.stem}-again"
        assert run(capsys, "inverse-dynamics", out / "case.json", "--out", again, "--no-plots")[
            0
        ] == 0
        np.testing.assert_array_equal(drives(again / "forces.csv"), drives(out / "forces.csv"))
