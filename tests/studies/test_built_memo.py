"""Machines and motions built once per distinct configuration in a process (studies.memo).

A case shares a machine (or a motion) with another only when their configurations
are the same; every value that differs gives its own object, equal to one built
afresh; a refused configuration is refused every time.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

import studies.case as case_module
from dynamics import presets
from dynamics.limits import Limits
from posture_align.errors import ConfigError
from studies.case import MACHINES, _build_mechanism, build_case, build_mechanism
from studies.case_motion import CSV_MOTIONS, MOTIONS
from studies.config import validate_case
from studies.memo import BuiltMemo, canonical
from studies.provenance import resolved_machine
from studies.sweep import load_study

TRAJECTORY = {"kind": "paper", "time": {"start": 0.0, "stop": 2.0, "step": 0.1}}


def case_config(**tables):
    return validate_case({"trajectory": TRAJECTORY, **tables}, "c")


@pytest.fixture(autouse=True)
def fresh_memos():
    """Each test starts from empty memos, whatever ran before in this process."""
    MACHINES.clear()
    MOTIONS.clear()
    CSV_MOTIONS.clear()
    yield
    MACHINES.clear()
    MOTIONS.clear()
    CSV_MOTIONS.clear()


#: One change per table of [mechanism]: each gives another machine than the base's.
CHANGES = [
    {"platform": {"mass": 600.0}},
    {"platform": {"com": [0.0, 0.0, -0.01]}},
    {"platform": {"inertia": [200.0, 900.0, 1100.0]}},
    {"gravity": 9.81},
    {"masses": {"3x": 80.0}},
    {"masses": {"3x": 75.9000001}},
    {"servo_compliance": {"2x": 1e-8}},
    {"friction": {"mu_c": 0.006}},
    {"friction": {"axes": {"3y": {"F_s": 25.0}}}},
    {"rods": {"E": 2.0e11}},
    {"rods": {"2": {"free_length": 0.4}}},
    {"external": {"force": [0.0, 0.0, -100.0]}},
    {"external": {"moment": [5.0, 0.0, 0.0]}},
    {"coordinates": ["x", "z", "alpha"]},
    {"preset": "4ppps"},
]


@pytest.mark.parametrize("change", CHANGES, ids=lambda c: canonical_id(c))
def test_a_machine_is_never_shared_between_cases_whose_mechanism_differs(change):
    base = build_case(case_config()).mechanism
    cfg = case_config(mechanism=change)
    changed = build_mechanism(cfg.mechanism)  # the mechanism alone: 4ppps takes no paper motion
    assert changed is not base
    assert changed != base
    # the one the case got is the one built afresh, every value alike
    fresh = _build_mechanism(cfg.mechanism)
    assert changed == fresh
    assert resolved_machine_of(changed) == resolved_machine_of(fresh)
    # and asking again gives the same object, the base's still the base's
    assert build_mechanism(cfg.mechanism) is changed
    assert build_case(case_config()).mechanism is base


def canonical_id(change):
    return "-".join(f"{k}={v}" for k, v in change.items())[:40]


def resolved_machine_of(mech):
    """Every value of the machine, as a study's provenance writes it."""
    case = replace(build_case(case_config()), mechanism=mech, limits=Limits.defaults(mech))
    return resolved_machine(case)["mechanism"]


def test_cases_that_differ_outside_the_mechanism_share_one_machine():
    a = build_case(case_config(allocation={"method": "dc"}))
    b = build_case(case_config(allocation={"method": "mp"}, dynamics={"friction_tol": 1e-4}))
    assert a.mechanism is b.mechanism
    assert a.motion is b.motion
    assert a.method != b.method


def test_a_sweep_over_the_platform_mass_gives_each_case_its_own_mass(tmp_path):
    masses = [400.0, 561.0, 400.0 + 1e-9, 800.0]
    path = tmp_path / "study.toml"
    path.write_text(
        '[study]\nname = "m"\n[base.trajectory]\nkind = "paper"\n'
        "time = { start = 0.0, stop = 2.0, step = 0.1 }\n"
        '[[analyses]]\nkind = "inverse-dynamics"\n'
        f'[sweep]\n"mechanism.platform.mass" = {masses!r}\n'
    )
    study = load_study(path)  # validation builds every case, filling the memo
    built = [
        build_case(validate_case(spec.data, spec.case_id), study.base_dir, spec.case_id)
        for spec in study.cases
    ]
    assert [c.mechanism.platform.mass for c in built] == masses
    assert len({id(c.mechanism) for c in built}) == len(masses)
    assert len({id(c.motion) for c in built}) == 1  # one motion for all
    for c in built:
        assert c.mechanism == _build_mechanism(c.config.mechanism)


def test_the_key_tells_apart_what_json_would_merge():
    """A missing value, the tiniest and the nearest floats, -0.0 and 0.0: all different."""
    from studies.config import PlatformConfig

    given = [PlatformConfig(mass=m) for m in (1e-300, 400.0, 400.0 + 1e-13)]
    keys = {canonical(c) for c in [PlatformConfig(), *given]}  # the first: mass left out
    assert len(keys) == 4
    com = {canonical(PlatformConfig(com=[0.0, 0.0, z])) for z in (0.0, -0.0)}
    assert len(com) == 2


def test_a_refused_mechanism_is_refused_every_time():
    bad = {"masses": {"9z": 1.0}}
    for _ in range(2):
        with pytest.raises(ConfigError, match=r"mechanism\.masses\.9z: unknown joint"):
            build_mechanism(case_config(mechanism=bad).mechanism)
    assert len(MACHINES) == 0


def test_a_refused_coordinate_choice_is_refused_every_time():
    """The layout's decomposition is remembered; a choice the closure refuses is not."""
    good = case_config(mechanism={"coordinates": ["z", "alpha", "beta"]}).mechanism
    bad = case_config(mechanism={"coordinates": ["x", "y", "gamma"]}).mechanism
    for _ in range(2):
        build_mechanism(good)
        with pytest.raises(ConfigError, match=r"mechanism\.coordinates: x y gamma"):
            build_mechanism(bad)


def layout(passive_x: bool) -> dict:
    """A 3-PPPS written out; with ``passive_x`` nothing holds the platform along x."""
    anchors = {"A": (-1.5, -0.8, -0.2), "B": (1.5, -0.8, -0.2), "C": (0.0, 0.8, -0.2)}
    return {
        "positioners": [
            {
                "name": name,
                "origin": [x, y, 0.0],
                "anchor": [x, y, z],
                "axes": [
                    {"direction": "x", "active": not passive_x, "mass": 90.0},
                    {"direction": "y", "active": True, "mass": 60.0},
                    {"direction": "z", "active": True, "mass": 35.0},
                ],
            }
            for name, (x, y, z) in anchors.items()
        ]
    }


def test_a_layout_not_held_is_refused_after_one_of_the_same_geometry_was_held():
    held = case_config(mechanism=layout(passive_x=False)).mechanism
    free = case_config(mechanism=layout(passive_x=True)).mechanism
    for _ in range(2):
        assert build_mechanism(held).dof == 6
        with pytest.raises(ConfigError, match="every x axis is passive"):
            build_mechanism(free)


def test_a_preset_is_built_once_and_a_new_builder_is_used(monkeypatch):
    assert presets.preset("wang2023") is presets.preset("wang2023")
    lighter = presets.wang2023()
    lighter = type(lighter)(
        positioners=lighter.positioners,
        platform=type(lighter.platform)(mass=1.0, com=np.zeros(3), inertia=np.eye(3)),
    )
    monkeypatch.setitem(presets.PRESETS, "wang2023", lambda: lighter)
    assert presets.preset("wang2023") is lighter


def test_motions_by_formula_are_shared_and_a_csv_is_read_again_when_it_changes(tmp_path):
    a = build_case(case_config()).motion
    assert build_case(case_config(mechanism={"platform": {"mass": 700.0}})).motion is a
    finer = validate_case(
        {"trajectory": {**TRAJECTORY, "time": {"start": 0.0, "stop": 2.0, "step": 0.05}}}, "c"
    )
    b = build_case(finer).motion
    assert b is not a and b.n == 41 and a.n == 21
    path = tmp_path / "m.csv"
    cfg = validate_case({"trajectory": {"kind": "csv", "file": str(path)}}, "c")
    motion = np.column_stack(
        [np.linspace(0, 1, 11), np.full(11, 1.24), np.zeros(11), np.zeros(11)]
    )
    np.savetxt(path, motion, delimiter=",", header="t,z,alpha,beta", comments="")
    first = build_case(cfg, tmp_path).motion
    # the same file (by content), the same machine: parsed once, one motion shared
    assert build_case(case_config(mechanism={"platform": {"mass": 700.0}}).model_copy(
        update={"trajectory": cfg.trajectory}), tmp_path).motion is first
    # rewritten at once (the same size, perhaps the same modification time): read anew
    np.savetxt(path, motion + [0, 0.01, 0, 0], delimiter=",", header="t,z,alpha,beta", comments="")
    second = build_case(cfg, tmp_path).motion
    np.testing.assert_allclose(second.q[:, 0] - first.q[:, 0], 0.01, rtol=1e-12)


def test_the_memory_bound_applies_to_a_motion_already_built(monkeypatch):
    import studies.resources as resources

    cfg = case_config()
    build_case(cfg)
    monkeypatch.setattr(resources, "physical_memory", lambda: 2**10)
    with pytest.raises(ConfigError, match="trajectory.time"):
        build_case(cfg)


def test_the_memo_keeps_the_most_recently_used_and_stores_no_failure():
    memo = BuiltMemo(2)
    calls = []

    def build(v):
        calls.append(v)
        return [v]

    a = memo.get("a", lambda: build("a"))
    memo.get("b", lambda: build("b"))
    assert memo.get("a", lambda: build("a2")) is a  # a used last: b goes first
    memo.get("c", lambda: build("c"))
    assert len(memo) == 2
    assert memo.get("a", lambda: build("a3")) is a
    assert memo.get("b", lambda: build("b2")) == ["b2"]
    assert calls == ["a", "b", "c", "b2"]

    def fail():
        raise ConfigError("no")

    with pytest.raises(ConfigError):
        memo.get("d", fail)
    assert memo.get("d", lambda: build("d")) == ["d"]


def test_a_shared_machine_is_immutable():
    mech = build_case(case_config()).mechanism
    with pytest.raises(ValueError, match="read-only"):
        mech.platform.inertia[0, 0] = 1.0
    with pytest.raises(AttributeError):
        mech.gravity = 1.0  # type: ignore[misc]
    assert copy.deepcopy(mech) == mech


def test_build_case_uses_the_memo_module_level_objects():
    """What the tests above clear is what build_case reads."""
    assert case_module.MACHINES is MACHINES
    build_case(case_config())
    assert len(MACHINES) == 1 and len(MOTIONS) == 1


def test_the_memo_keeps_at_most_its_bytes_and_not_an_object_heavier_than_them():
    memo = BuiltMemo(10, max_bytes=100, weigh=len)
    a = memo.get("a", lambda: "x" * 60)
    memo.get("b", lambda: "y" * 30)
    assert memo.nbytes == 90 and len(memo) == 2
    memo.get("c", lambda: "z" * 30)  # 120 > 100: a, used least recently, goes
    assert memo.nbytes == 60 and len(memo) == 2
    assert memo.get("a", lambda: "new") == "new"
    big = memo.get("d", lambda: "w" * 101)
    assert len(big) == 101 and memo.get("d", lambda: "again") == "again"
    assert memo.nbytes <= 100
    assert a == "x" * 60


def test_motions_of_a_sweep_over_the_time_step_are_not_all_kept():
    """Each fine grid is 2 MB (t, q, qd, qdd over 25001 samples): 64 MiB hold 33 of them,
    fewer than the 64 entries the memo would keep by count."""
    for k in range(100):
        step = 1e-3 * (1 + k * 1e-6)
        data = {"trajectory": {**TRAJECTORY, "time": {"start": 0.0, "stop": 25.0, "step": step}}}
        build_case(validate_case(data, "c"))
    assert MOTIONS.nbytes <= MOTIONS.max_bytes
    assert 0 < len(MOTIONS) <= 33


def test_the_cases_of_a_sweep_share_their_friction_sets_and_a_bad_one_is_refused_each_time():
    # a study's cases set the same friction on every axis: it is validated once, not per case
    friction = {"model": "coulomb", "mu_c": 0.01}
    machines = [
        _build_mechanism(
            case_config(mechanism={"friction": friction, "platform": {"mass": m}}).mechanism
        )
        for m in (500.0, 510.0)
    ]
    first, second = ([a.friction for p in m.positioners for a in p.axes] for m in machines)
    assert all(a is b for a, b in zip(first, second, strict=True))
    assert all(f.mu_c == 0.01 and f.model.value == "coulomb" for f in first)
    signed = _build_mechanism(
        case_config(mechanism={"friction": {**friction, "z0": -0.0}}).mechanism
    )
    z0 = signed.positioners[0].axes[0].friction.z0
    assert np.copysign(1.0, z0) == -1.0  # not the kept set of z0 = 0.0
    bad = {"model": "elastoplastic", "F_s": 0.0}
    for _ in range(2):
        with pytest.raises(ConfigError, match=r"F_s = 0.0: expected a value > 0"):
            _build_mechanism(case_config(mechanism={"friction": bad}).mechanism)


def test_the_friction_memo_keeps_a_signed_zero_of_the_base_apart():
    import math

    from dynamics.friction import FrictionModel, FrictionParams
    from studies.case import _friction

    base = FrictionParams(model=FrictionModel.ELASTOPLASTIC)
    plus = _friction(replace(base, z0=0.0), {"mu_c": 0.02}, "f")
    minus = _friction(replace(base, z0=-0.0), {"mu_c": 0.02}, "f")
    assert math.copysign(1.0, plus.z0) == 1.0 and math.copysign(1.0, minus.z0) == -1.0
