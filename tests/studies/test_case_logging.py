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
