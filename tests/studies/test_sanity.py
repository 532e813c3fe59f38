"""A value that validates but looks like a slip of units is named once, and the run goes on."""

from __future__ import annotations

import logging

import pytest

import studies.sanity as sanity
from studies.entry import load_case


@pytest.fixture(autouse=True)
def fresh(monkeypatch):
    monkeypatch.setattr(sanity, "_NOTED", {})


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


def _with_rod(mech, name, **rod):
    import dataclasses

    return dataclasses.replace(mech, positioners=tuple(
        dataclasses.replace(p, rod=dataclasses.replace(p.rod, **rod)) if p.name == name else p
        for p in mech.positioners))


@pytest.mark.parametrize(
    ("rod", "expect"),
    [({"A": 3000.0}, "rod.A = 3000 m² lies outside 0 to 0.1 m², what a positioner's rod has: "
                     "in mm²? expected m²"),
     ({"I": 4e6}, "in mm⁴? expected m⁴"),
     ({"E": 205.0}, "rod.E = 205 Pa lies outside 1e+10 to 1e+12 Pa, what a positioner's rod "
                    "has: in GPa or MPa? expected Pa"),
     ({"free_length": 382.5}, "rod.free_length = 382.5 m lies outside -inf to 10 m")],
)
def test_a_rod_value_in_other_units_is_named_once(caplog, rod, expect):
    from dynamics.presets import preset

    mech = _with_rod(preset("3ppps"), "B", **rod)
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        sanity.note_suspicious(mech)
        sanity.note_suspicious(mech)
    [record] = caplog.records
    assert record.getMessage().startswith("mechanism.positioners.B.rod.")
    assert expect in record.getMessage()


def test_a_layout_in_millimetres_is_named_and_the_presets_say_nothing(caplog):
    import dataclasses

    import numpy as np

    from dynamics.presets import PRESETS, preset

    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        for name in PRESETS:
            sanity.note_suspicious(preset(name))
    assert not caplog.records
    mech = preset("3ppps")
    mm = dataclasses.replace(mech, positioners=tuple(
        dataclasses.replace(p, origin=1000 * np.asarray(p.origin)) for p in mech.positioners))
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        sanity.note_suspicious(mm)
    [record] = caplog.records
    text = record.getMessage()
    assert "origin = [" in text and "a value in mm? expected m" in text


def test_a_positioner_without_an_active_axis_is_named(caplog):
    import dataclasses

    from dynamics.presets import preset

    mech = preset("4ppps")
    last = mech.positioners[-1]
    passive = dataclasses.replace(
        last, axes=tuple(dataclasses.replace(a, active=False) for a in last.axes))
    mech = dataclasses.replace(mech, positioners=(*mech.positioners[:-1], passive))
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        sanity.note_suspicious(mech)
    [record] = caplog.records
    assert f"positioner {last.name} supports nothing" in record.getMessage()


def test_a_mass_in_grams_is_named(caplog):
    import dataclasses

    from dynamics.presets import preset

    mech = preset("wang2023")
    heavy = dataclasses.replace(mech, platform=dataclasses.replace(mech.platform, mass=561e3))
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        sanity.note_suspicious(heavy)
    [record] = caplog.records
    assert "mechanism.platform.mass = 561000 kg" in record.getMessage()
    assert "a value in g? expected kg" in record.getMessage()


def test_a_studys_report_lists_the_warnings_of_its_cases_loading(tmp_path):
    """A centre of mass in mm was warned about on the terminal only; the report of its
    study, every case infeasible, did not say it."""
    from studies.cli import main

    (tmp_path / "s.toml").write_text(
        '[study]\nname = "mm"\n[base.mechanism]\npreset = "wang2023"\n'
        '[base.mechanism.platform]\ncom = [100.0, 50.0, -50.0]\n'
        '[base.trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 1.0, step = 0.1 }\n'
        '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["mp"]\n'
        '[sweep]\n"mechanism.platform.mass" = [561.0, 600.0]\n'
    )
    main(["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-progress"])
    page = (tmp_path / "o" / "report.html").read_text()
    assert "Warnings when the cases were loaded" in page
    assert "mechanism.platform.com = [100, 50, -50] m lies 122.5 m from O_t" in page


def test_each_loaded_study_keeps_its_own_warnings(tmp_path):
    """Through the API two studies loaded in turn: the warnings went with the last loaded."""
    from studies.sweep import load_study

    def study(name, com):
        path = tmp_path / f"{name}.toml"
        path.write_text(
            f'[study]\nname = "{name}"\n[base.mechanism.platform]\ncom = {com}\n'
            '[base.trajectory]\nkind = "paper"\ntime = { start = 0.0, stop = 1.0, step = 0.1 }\n'
            '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["mp"]\n'
            '[sweep]\n"mechanism.platform.mass" = [561.0, 600.0]\n'
        )
        return path

    mm = load_study(study("mm", "[100.0, 50.0, -50.0]"))
    clean = load_study(study("clean", "[0.0, 0.0, 0.0]"))
    assert len(mm.notes) == 1 and "mechanism.platform.com" in mm.notes[0]
    assert clean.notes == []


@pytest.mark.parametrize(("name", "text"), [("c.toml", ""), ("c.toml", "# all commented\n"),
                                            ("c.yaml", "# nothing\n"), ("c.json", "{}")])
def test_a_case_file_that_sets_nothing_says_it_is_the_paper_case(tmp_path, caplog, name, text):
    path = tmp_path / name
    path.write_text(text)
    with caplog.at_level(logging.WARNING, logger="studies.config"):
        case = load_case(path)
    [record] = caplog.records
    assert record.getMessage().startswith(f"{path} sets no value")
    assert "built-in paper case" in record.getMessage()
    assert case.mechanism.joint_names == load_case().mechanism.joint_names


def test_a_case_file_that_sets_a_value_says_nothing_of_defaults(tmp_path, caplog):
    path = tmp_path / "c.toml"
    path.write_text('name = "mine"\n')
    with caplog.at_level(logging.WARNING, logger="studies.config"):
        load_case(path)
    assert not caplog.records


def test_limits_far_beyond_a_positioner_axis_are_named_once_each(tmp_path, caplog):
    """velocity in mm/s, a drive in mN, f_int in mN (the tester's u1.toml, planned silently)."""
    path = tmp_path / "c.toml"
    path.write_text("[limits]\nvelocity.3z = 100.0\nacceleration.1z = 500.0\n"
                    "drive.2z = [-4e6, 4e6]\ninternal_force = 5e5\n")
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        load_case(path)
        load_case(path)
    said = [r.getMessage() for r in caplog.records]
    assert said == [
        "limits.velocity.3z = 100 m/s: more than 10 m/s, beyond what a positioner axis "
        "reaches: in mm/s? expected m/s",
        "limits.acceleration.1z = 500 m/s²: more than 100 m/s², beyond what a positioner "
        "axis reaches: in mm/s²? expected m/s²",
        "limits.drive.2z = 4e+06 N: more than 1e+06 N, beyond what a positioner axis "
        "reaches: in mN? expected N",
    ]


def test_the_default_limits_say_nothing(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        load_case()
    assert not caplog.records


def test_a_motion_file_s_rates_in_other_units_are_noted_once_and_in_the_report(tmp_path, caplog):
    """A study of 2 cases on one CSV whose z_dot is in mm/s: one note, said and reported."""
    import numpy as np

    from studies.cli import main

    t = np.linspace(0.0, 1.0, 21)
    z, z_dot = 1.24 + 0.01 * np.sin(t), 0.01 * np.cos(t) * 1e3  # mm/s
    cells = zip(t.tolist(), z.tolist(), z_dot.tolist(), strict=True)
    rows = [f"{a!r},{b!r},0.0,0.0,{c!r},0.0,0.0,0.0,0.0,0.0" for a, b, c in cells]
    header = "t,z,alpha,beta,z_dot,alpha_dot,beta_dot,z_ddot,alpha_ddot,beta_ddot"
    (tmp_path / "m.csv").write_text("\n".join([header, *rows]) + "\n")
    (tmp_path / "s.toml").write_text(
        '[study]\nname = "mm"\n[base.mechanism.friction]\nmodel = "none"\n'
        '[base.trajectory]\nkind = "csv"\nfile = "m.csv"\n'
        '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["mp"]\n'
        '[sweep]\n"mechanism.platform.mass" = [561.0, 600.0]\n'
    )
    with caplog.at_level(logging.WARNING, logger="studies.sanity"):
        main(["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-progress",
              "--workers", "1"])
    told = [r.getMessage() for r in caplog.records if "z_dot does not fit z" in r.getMessage()]
    assert len(told) == 1, told
    page = (tmp_path / "o" / "report.html").read_text()
    assert "Warnings when the cases were loaded" in page and "z_dot does not fit z" in page
