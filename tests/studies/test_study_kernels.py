"""A large study runs every case on the compiled kernels, decided by its size alone."""

import textwrap

import numpy as np
import pytest

from allocation import kernels
from studies import batch
from studies.executor import payloads, task_common
from studies.store import StudyStore
from studies.sweep import load_study

STUDY = """
[study]
name = "kernels"
[base.mechanism.friction]
model = "none"
[base.trajectory]
kind = "paper"
[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "mp"]
[sweep]
"mechanism.platform.mass" = [400.0, 561.0, 800.0]
"""



def _study(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(STUDY))
    return load_study(path)


def test_the_decision_is_the_number_of_cases_alone(monkeypatch, tmp_path):
    study = _study(tmp_path)
    assert batch.kernels_from(batch.COMPILED_STUDY_CASES - 1) is None
    assert batch.kernels_from(batch.COMPILED_STUDY_CASES) == 0
    assert task_common(study, tmp_path)["kernels_from"] is None  # 3 cases
    monkeypatch.setattr(batch, "COMPILED_STUDY_CASES", 3)
    assert task_common(study, tmp_path)["kernels_from"] == 0


@pytest.mark.parametrize("numpy_only", [False, True])
def test_a_task_runs_its_cases_as_it_says_and_both_paths_agree(monkeypatch, tmp_path, numpy_only):
    monkeypatch.setattr(kernels, "COMPILED", not numpy_only)
    study = _study(tmp_path)
    rows = {}
    for label, setting in (("numpy", None), ("compiled", 0)):
        root = tmp_path / label
        StudyStore(root).open(study.name, study.digest, len(study.cases), series=study.series)
        common = {**task_common(study, root), "kernels_from": setting}
        seen: list[bool] = []

        def spy(n, seen=seen, real=kernels.compiled):
            seen.append(real(n))
            return seen[-1]

        real = kernels.compiled
        monkeypatch.setattr(kernels, "compiled", spy)
        result = batch.run_batch(
            {**common, "batch_id": batch.new_batch_id(), "items": payloads(study, root)}
        )
        monkeypatch.setattr(kernels, "compiled", real)
        assert seen and all(s == (setting == 0 and not numpy_only) for s in seen)
        assert not result["retry"] and len(result["done"]) == 3
        rows[label] = {
            (r["case"], r["method"]): r for rs in result["done"].values() for r in rs
        }
    assert rows["numpy"].keys() == rows["compiled"].keys()
    for key, row in rows["numpy"].items():
        other = rows["compiled"][key]
        assert row["status"] == other["status"] == "ok"
        numbers = [k for k in row if k.startswith(("peak_", "rms_", "max_"))]
        assert len(numbers) >= 12
        for name in numbers:  # the residual is round-off itself: to 1e-9 N
            assert np.isclose(row[name], other[name], rtol=1e-9, atol=1e-9), (key, name)
    assert not kernels.compiled(10)  # the block ended with the batch


def test_every_task_of_a_large_study_carries_the_choice(monkeypatch, tmp_path):
    study = _study(tmp_path)
    monkeypatch.setattr(batch, "COMPILED_STUDY_CASES", 3)
    batcher = batch.Batcher(payloads(study, tmp_path), 2, None, task_common(study, tmp_path))
    tasks = list(batcher)
    assert tasks and all(t["kernels_from"] == 0 for t in tasks)
    # a dead worker's task run again one case at a time keeps it
    assert all(t["kernels_from"] == 0 for t in batch.split(tasks[0]))


def test_an_extension_across_the_threshold_says_its_cases_mix_the_paths(
    monkeypatch, tmp_path, capsys, caplog
):
    from tests.studies.test_extend import run, write

    monkeypatch.setattr(batch, "COMPILED_STUDY_CASES", 6)  # read here, sent in the tasks
    out = tmp_path / "out"
    assert run(write(tmp_path, 4), out, capsys)[0] == 0
    assert "numpy path" not in caplog.text
    assert run(write(tmp_path, 8), out, capsys)[0] == 0
    assert "its first 4 cases ran on the numpy path, the new ones run on the compiled" in (
        caplog.text
    )
