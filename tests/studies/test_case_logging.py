"""A library's log record made while a worker runs a case names the case."""

import logging

import studies.batch as batch
import studies.executor as executor
from tests.studies.test_executor import run, study


def _serial(items, workers, on_done):
    """The local pool's job in this process (its checks, no process start-up)."""
    for item in items:
        on_done(batch.run_one(item))


def test_a_warning_inside_a_case_names_its_case(tmp_path, monkeypatch, caplog):
    real = batch.run_case

    def noisy(payload, store):
        logging.getLogger("dynamics.newton_euler").warning(
            "friction did not converge at %d of %d samples", 3, 7
        )
        return real(payload, store)

    monkeypatch.setattr(executor, "run_local", _serial)
    monkeypatch.setattr(batch, "run_case", noisy)
    path, out = study(tmp_path), tmp_path / "out"
    with caplog.at_level(logging.WARNING):
        assert run(path, out) == 0
    said = [r.getMessage() for r in caplog.records if "did not converge" in r.getMessage()]
    assert said == [
        f"case-000{k}: friction did not converge at 3 of 7 samples" for k in range(3)
    ]
    # outside a case nothing is prefixed
    logging.getLogger("dynamics.newton_euler").warning("after the study")
    assert caplog.records[-1].getMessage() == "after the study"


def test_a_warning_inside_a_row_names_its_analysis_and_method(tmp_path, monkeypatch, caplog):
    """Two rows of one case warned alike: 'case-0238: friction did not converge …' twice,
    neither saying which method it came from."""
    import studies.analyses as analyses

    real = analyses._inverse_dynamics

    def noisy(store, case, case_id, label, method, *rest):
        logging.getLogger("dynamics.newton_euler").warning("friction did not converge")
        return real(store, case, case_id, label, method, *rest)

    monkeypatch.setattr(executor, "run_local", _serial)
    monkeypatch.setattr(analyses, "_inverse_dynamics", noisy)
    path, out = study(tmp_path), tmp_path / "out"
    with caplog.at_level(logging.WARNING):
        assert run(path, out) == 0
    said = [r.getMessage() for r in caplog.records if "did not converge" in r.getMessage()]
    import re

    rows = [re.fullmatch(r"case-000\d \((\S+) (\S+)\): friction did not converge", m)
            for m in said]
    assert rows and all(rows), said
    assert {m.group(1) for m in rows} == {"inverse-dynamics"}
    assert len({m.group(2) for m in rows}) >= 1
