"""A value that validates but looks like a slip of units is named once, and the run goes on."""

from __future__ import annotations

import logging

import pytest

import studies.sanity as sanity
from studies.entry import load_case


@pytest.fixture(autouse=True)
def fresh(monkeypatch):
    monkeypatch.setattr(sanity, "_NOTED", set())


def _case(tmp_path, com):
    path = tmp_path / "c.toml"
    path.write_text(f"[mechanism.platform]\ncom = {com}\n")
    return path


def test_a_centre_of_mass_in_millimetres_is_named_once(tmp_path, caplog):
    path = _case(tmp_path, "[100.0, 50.0, -50.0]")
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        load_case(path)
        load_case(path)  # a second load (a study's next case) says nothing more
    [record] = caplog.records
    text = record.getMessage()
    assert text.startswith("mechanism.platform.com = [100, 50, -50] m lies 122.5 m from O_t")
    assert "a value in mm? expected m" in text


def test_a_centre_of_mass_on_the_platform_says_nothing(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        load_case(_case(tmp_path, "[0.1, -0.05, 0.05]"))
    assert not caplog.records
