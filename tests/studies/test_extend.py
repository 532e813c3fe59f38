"""Extending a sampling study in its folder: only the new samples computed, the result that
of a fresh run; refused, with the reason, when the folder cannot hold the first samples."""

from __future__ import annotations

import csv
import json
import shutil
import textwrap

import numpy as np
import pytest

from posture_align.errors import ConfigError
from studies.cli import main
from studies.dataset import read_results
from studies.entry import _sampling_settings, run_study
from studies.extend import extend_folder, first_samples
from studies.ledger import LEDGER
from studies.sampling import parse_distribution, unit_samples
from studies.study_digest import study_digest
from studies.sweep import load_study
from tests._helpers import TIMING

STUDY = """
[study]
name = "tol"
[base.trajectory]
kind = "paper"
time = {{ start = 0.0, stop = 1.0, step = 0.5 }}
[base.mechanism.friction]
model = "none"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["mp"]
[sweep]
mode = "{mode}"
samples = {samples}
seed = {seed}
"mechanism.platform.mass" = {{ normal = [{mean}, 20.0] }}
"mechanism.platform.com" = {{ uniform = [[-0.1, -0.05, -0.05], [0.1, 0.05, 0.05]] }}
"""
ARGS = ["--workers", "1", "--no-progress"]


def write(tmp_path, samples, mode="random", seed=1, mean=561.0, grid="", name=None):
    path = tmp_path / (name or f"{mode}-{samples}-{seed}-{mean}.toml")
    text = STUDY.format(mode=mode, samples=samples, seed=seed, mean=mean)
    path.write_text(text + textwrap.dedent(grid))
    return path


def run(path, out, capsys):
    code = main(["study", str(path), "--out", str(out), *ARGS])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def summary(out):
    with open(out / "summary.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def dataset(out):
    rows = [{k: v for k, v in r.items() if k not in TIMING} for r in read_results(out).to_pylist()]
    return sorted(rows, key=lambda r: (r["case"], r["analysis"], r["method"]))


def committed(out):
    """Every case id the ledger commits, as often as it is committed."""
    lines = (out / LEDGER).read_text().splitlines()
    return [case for line in lines for case in json.loads(line)["done"]]


def manifest(out):
    return json.loads((out / "study.json").read_text())


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """A folder holding the 4-sample random study, run once (copied by the tests)."""
    tmp = tmp_path_factory.mktemp("four")
    out = tmp / "out"
    assert main(["study", str(write(tmp, 4)), "--out", str(out), *ARGS]) == 0
    return out


def copy(four, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(four, out)
    return out


# ----------------------------------------------------------------- the draws' prefixes


@pytest.mark.parametrize("mode", ["random", "sobol"])
def test_the_first_samples_of_more_are_those_drawn_alone(mode):
    mass = parse_distribution("mechanism.platform.mass", {"normal": [561.0, 20.0]})
    com = parse_distribution("mechanism.platform.com", {"uniform": [[-1, -1, -1], [1, 1, 1]]})
    for seed in (0, 1, 12345):
        many = unit_samples(mode, 64, [mass, com], seed)
        for k in (1, 2, 4, 8, 32):
            assert np.array_equal(many[:k], unit_samples(mode, k, [mass, com], seed))


def test_lhs_first_samples_are_not_those_drawn_alone():
    # why lhs is refused: its strata depend on the number of samples
    mass = parse_distribution("mechanism.platform.mass", {"normal": [561.0, 20.0]})
    assert not np.array_equal(
        unit_samples("lhs", 8, [mass], 1)[:4], unit_samples("lhs", 4, [mass], 1)
    )


@pytest.mark.parametrize(("mode", "k", "n", "held"), [("random", 3, 10, 3), ("sobol", 3, 16, 4)])
def test_the_first_samples_of_the_larger_study_have_the_smaller_ones_digest(
    tmp_path, mode, k, n, held
):
    # sobol draws a power of 2: 3 samples are 4, the first 4 of 16
    small, large = load_study(write(tmp_path, k, mode)), load_study(write(tmp_path, n, mode))
    prefix = first_samples(large, held)
    assert [c.case_id for c in prefix] == [c.case_id for c in small.cases]
    dumped = [a.model_dump() for a in large.analyses]
    data = [c.data for c in prefix]
    assert study_digest(dumped, data, large.inputs, large.version) == small.digest
    assert small.digest != large.digest


# ----------------------------------------------------------------- extending


@pytest.mark.parametrize("mode", ["random", "sobol"])
def test_an_extended_study_computes_only_the_new_samples_and_equals_a_fresh_one(
    tmp_path, capsys, caplog, mode
):
    out, ref = tmp_path / "out", tmp_path / "ref"
    first = run(write(tmp_path, 4, mode), out, capsys)
    assert first[0] == 0 and "4 cases run, 0 already done" in first[1]
    old = manifest(out)
    code, text, _ = run(write(tmp_path, 8, mode), out, capsys)
    assert code == 0
    assert "4 cases run, 4 already done; 8 rows" in text
    assert (
        "extending study tol from 4 to 8 samples: the 4 finished samples are kept" in caplog.text
    )
    # nothing computed or committed twice, nothing lost
    assert sorted(committed(out)) == sorted(set(committed(out)))
    assert len(committed(out)) == 8
    assert run(write(tmp_path, 8, mode), ref, capsys)[0] == 0
    assert summary(out) == summary(ref)
    assert len(summary(out)) == 8
    assert dataset(out) == dataset(ref)
    assert "8 samples, seed 1" in (out / "report.html").read_text()
    # the folder is now the 8-sample study, its history kept
    new, fresh = manifest(out), manifest(ref)
    begun = ("extended", "created_utc", "argv")  # when and how each folder was begun
    assert {k: v for k, v in new.items() if k not in begun} == {
        k: v for k, v in fresh.items() if k not in begun
    }
    assert (new["created_utc"], new["argv"]) == (old["created_utc"], old["argv"])  # kept
    assert new["extended"] == [{"samples": 4, "drawn": 4, "digest": old["digest"]}]
    # and resumes as it: nothing left to compute
    again = run(write(tmp_path, 8, mode), out, capsys)
    assert again[0] == 0 and "0 cases run, 8 already done" in again[1]


def test_an_extension_killed_after_study_json_is_rewritten_resumes(
    tmp_path, capsys, monkeypatch, four
):
    import studies.executor

    out, ref = copy(four, tmp_path), tmp_path / "ref"
    path = write(tmp_path, 8)

    def killed(*args, **kwargs):
        raise RuntimeError("killed")

    monkeypatch.setattr(studies.executor, "execute", killed)
    with pytest.raises(RuntimeError, match="killed"):
        run_study(path, out, workers=1)
    monkeypatch.undo()
    assert manifest(out)["cases"] == 8 and manifest(out)["extended"][0]["samples"] == 4
    code, text, _ = run(path, out, capsys)
    assert code == 0 and "4 cases run, 4 already done" in text
    assert run(path, ref, capsys)[0] == 0
    assert summary(out) == summary(ref)
    assert dataset(out) == dataset(ref)


def test_an_extension_that_computed_nothing_goes_back_to_the_smaller_study(
    tmp_path, capsys, caplog, monkeypatch, four
):
    # as when the scheduler does not answer: study.json rewritten, no new case run
    import studies.executor

    out = copy(four, tmp_path)
    before, rows = manifest(out), summary(out)

    def unreachable(*args, **kwargs):
        raise RuntimeError("no scheduler")

    monkeypatch.setattr(studies.executor, "execute", unreachable)
    with pytest.raises(RuntimeError):
        run_study(write(tmp_path, 8), out, workers=1)
    monkeypatch.undo()
    assert manifest(out)["cases"] == 8
    code, text, err = run(write(tmp_path, 4), out, capsys)
    assert code == 0 and "0 cases run, 4 already done" in text, err
    assert "none beyond this run's 4 was computed" in caplog.text
    assert manifest(out) == before and summary(out) == rows


def test_the_smaller_study_on_a_completed_extension_is_refused_naming_the_samples(
    tmp_path, capsys, four
):
    out = copy(four, tmp_path)
    assert run(write(tmp_path, 8), out, capsys)[0] == 0
    before = (out / "study.json").read_text()
    code, _, err = run(write(tmp_path, 4), out, capsys)
    assert code == 2 and "Traceback" not in err
    assert "extended to 8 cases (samples = 8)" in err
    assert "4 of them computed (or to be computed again) beyond the 4 of this run" in err
    assert "with more samples to go on" in err
    assert (out / "study.json").read_text() == before


def test_a_sobol_extension_records_the_samples_written_and_drawn(tmp_path, capsys, caplog):
    out = tmp_path / "out"
    assert run(write(tmp_path, 3, "sobol"), out, capsys)[0] == 0  # drawn: 4
    assert run(write(tmp_path, 8, "sobol"), out, capsys)[0] == 0
    assert "from 4 to 8 samples" in caplog.text
    assert manifest(out)["extended"][0] | {"digest": None} == {
        "samples": 3,
        "drawn": 4,
        "digest": None,
    }


def test_extending_twice_keeps_both_steps(tmp_path, capsys, four):
    out = copy(four, tmp_path)
    study8, study16 = load_study(write(tmp_path, 8)), load_study(write(tmp_path, 16))
    four_digest = manifest(out)["digest"]
    assert extend_folder(out, study8, _sampling_settings(study8)) == 4
    assert extend_folder(out, study8, _sampling_settings(study8)) is None  # already it
    assert extend_folder(out, study16, _sampling_settings(study16)) == 8
    assert manifest(out)["extended"] == [
        {"samples": 4, "drawn": 4, "digest": four_digest},
        {"samples": 8, "drawn": 8, "digest": study8.digest},
    ]
    assert manifest(out)["digest"] == study16.digest and manifest(out)["cases"] == 16


# ----------------------------------------------------------------- refused


def test_lhs_is_refused_naming_it_and_what_to_do(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(write(tmp_path, 2, "lhs"), out, capsys)[0] == 0
    before = (out / "study.json").read_text()
    code, _, err = run(write(tmp_path, 4, "lhs"), out, capsys)
    assert code == 2
    assert "Traceback" not in err
    assert "mode 'lhs' cannot be extended" in err
    assert "strata depend on the number of samples" in err
    assert "new --out" in err and "'random' or 'sobol'" in err
    assert (out / "study.json").read_text() == before


def test_grid_keys_with_sampling_are_refused(tmp_path, capsys):
    grid = '"mechanism.rods.3.A" = [5.5e-3, 2.75e-3]\n'
    out = tmp_path / "out"
    assert run(write(tmp_path, 2, grid=grid), out, capsys)[0] == 0
    before = (out / "study.json").read_text()
    code, _, err = run(write(tmp_path, 4, grid=grid), out, capsys)
    assert code == 2 and "Traceback" not in err
    assert "grid keys combined with sampling cannot be extended" in err
    assert "new --out" in err
    assert (out / "study.json").read_text() == before


@pytest.mark.parametrize(
    ("samples", "changed", "message"),
    [
        (2, {}, "sweep.samples = 4 there, 2 in this run"),  # fewer: refused as before
        (8, {"seed": 2}, "sweep.seed = 1 there, 2 in this run"),  # as before
        # more samples, but a distribution changed: the first 4 are not those computed
        (8, {"mean": 570.0}, "its first 4 samples are not those in the folder"),
    ],
)
def test_a_study_that_is_not_an_extension_is_refused_and_the_folder_kept(
    tmp_path, capsys, four, samples, changed, message
):
    out = copy(four, tmp_path)
    before = (out / "study.json").read_text()
    code, _, err = run(write(tmp_path, samples, **changed), out, capsys)
    assert code == 2 and "Traceback" not in err
    assert message in err
    assert (out / "study.json").read_text() == before


def test_a_folder_without_recorded_sampling_is_refused_as_before(tmp_path, capsys, four):
    # as execute() writes it, called directly: no sampling settings in study.json
    out = copy(four, tmp_path)
    record = manifest(out)
    del record["sampling"]
    del record["study_file"]  # nor the study file (a folder of an earlier version)
    (out / "study.json").write_text(json.dumps(record))
    code, _, err = run(write(tmp_path, 8), out, capsys)
    assert code == 2
    assert "holds results of a different study" in err
    assert "sampling" not in manifest(out)


def test_a_ledger_with_other_cases_is_refused(tmp_path, four):
    out = copy(four, tmp_path)
    line = json.loads((out / LEDGER).read_text().splitlines()[0])
    line["done"] = {"case-0009-00000000": next(iter(line["done"].values()))}
    with open(out / LEDGER, "a") as fh:
        fh.write(json.dumps(line) + "\n")
    study = load_study(write(tmp_path, 8))
    with pytest.raises(ConfigError, match=r"1 case that is not among them \(case-0009"):
        extend_folder(out, study, _sampling_settings(study))
    assert manifest(out)["cases"] == 4


def test_a_base_file_is_an_input_of_the_first_samples_and_a_changed_one_is_named(tmp_path, capsys):
    base = tmp_path / "case.toml"
    base.write_text(
        '[trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 1.0, step = 0.5 }\n'
        '[mechanism.friction]\nmodel = "none"\n'
    )

    def study(samples):
        path = write(tmp_path, samples)
        text = path.read_text().split("[[analyses]]", 1)[1]
        path.write_text(f'[study]\nname = "tol"\nbase = "case.toml"\n[[analyses]]{text}')
        return path

    out = tmp_path / "out"
    assert run(study(2), out, capsys)[0] == 0
    assert list(manifest(out)["inputs"]) == ["case.toml"]
    changed = tmp_path / "changed"
    shutil.copytree(out, changed)
    code, text, _ = run(study(4), out, capsys)
    assert code == 0 and "2 cases run, 2 already done" in text
    base.write_text(base.read_text() + "# an edit\n")
    code, _, err = run(study(4), changed, capsys)
    assert code == 2 and "changed since: case.toml" in err


CSV_CHOICE = """
[study]
name = "files"
[base.trajectory]
kind = "csv"
file = "a.csv"
[base.mechanism.friction]
model = "none"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["mp"]
[sweep]
mode = "random"
samples = {samples}
seed = {seed}
"trajectory.file" = {{ choice = ["a.csv", "b.csv"] }}
"""


def test_a_file_only_the_new_samples_read_does_not_refuse_the_extension(tmp_path, capsys):
    # the first samples' inputs are compared, not the larger study's (which adds b.csv)
    from studies.sampling import draw

    choice = parse_distribution("trajectory.file", {"choice": ["a.csv", "b.csv"]})
    seed = next(
        s
        for s in range(1, 500)
        if [d["trajectory.file"] for d in draw("random", 6, [choice], s)][:2] == ["a.csv"] * 2
        and "b.csv" in [d["trajectory.file"] for d in draw("random", 6, [choice], s)]
    )
    for name, amplitude in (("a.csv", 0.01), ("b.csv", 0.02)):
        t = np.arange(0.0, 1.0 + 1e-9, 0.25)
        rows = [f"{a!r},{float(1.24 + amplitude * np.sin(a))!r},0.0,0.0" for a in t.tolist()]
        (tmp_path / name).write_text("t,z,alpha,beta\n" + "\n".join(rows) + "\n")
    small, large = tmp_path / "small.toml", tmp_path / "large.toml"
    small.write_text(CSV_CHOICE.format(samples=2, seed=seed))
    large.write_text(CSV_CHOICE.format(samples=6, seed=seed))
    out = tmp_path / "out"
    assert run(small, out, capsys)[0] == 0
    assert "b.csv" not in manifest(out)["inputs"]
    code, text, err = run(large, out, capsys)
    assert code == 0 and "4 cases run, 2 already done" in text, err
    assert "b.csv" in manifest(out)["inputs"]
