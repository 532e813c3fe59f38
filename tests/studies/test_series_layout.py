"""A case's time series as a worker records them: the forces matrix, the status text, the
stroke check of a case's methods (studies.output, studies.store, studies.run)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from allocation.problem import SampleStatus, status_array
from posture_align.errors import ConfigError
from studies.case import allocation_options, build_case
from studies.config import validate_case
from studies.dataset import batch_table
from studies.output import POSE_COLUMNS, forces_columns, pose_values, status_column
from studies.run import check_case_strokes, run_inverse_dynamics
from studies.store import CaseSeries

PAPER = {"kind": "paper", "time": {"start": 0.0, "stop": 2.0, "step": 0.1}}
PPPS3 = {
    "kind": "expression",
    "time": {"start": 0.0, "stop": 1.0, "step": 0.1},
    "x": "0.01*t",
    "y": "-0.02*t",
    "z": "1.2 + 0.01*sin(t)",
    "alpha": "0.001*t",
    "beta": "0",
    "gamma": "0.002*t",
}


def run(data: dict, method: str = "dc"):
    cfg = validate_case(data, "c")
    case = build_case(cfg, Path.cwd())
    case = replace(case, method=method, options=allocation_options(cfg, case.limits, method))
    return case, run_inverse_dynamics(case)


def reference_columns(result) -> tuple[list[str], np.ndarray]:
    """forces.csv's columns one by one, as named in its documentation."""
    names, cols = ["t", *POSE_COLUMNS], [result.t, *pose_values(result).T]
    for j, name in enumerate(result.joint_names):
        names += [f"d_{name}", f"v_{name}", f"a_{name}"]
        cols += [result.joints.d[:, j], result.joints.v[:, j], result.joints.a[:, j]]
    positioners = list(dict.fromkeys(n[:-1] for n in result.joint_names))
    for i, pos in enumerate(positioners):
        for e, axis in enumerate("xyz"):
            names.append(f"F{pos}{axis}")
            cols.append(result.joint_force[:, i, e])
    for a, name in enumerate(result.problem.actuator_names):
        names.append(f"drive_{name}")
        cols.append(result.drive[:, a])
    for j, name in enumerate(result.joint_names):
        names.append(f"fric_{name}")
        cols.append(result.friction[:, j])
    return [*names, "f_int", "residual"], np.column_stack(
        [*cols, result.internal_force, result.residual]
    )


@pytest.mark.parametrize(
    "data",
    [
        {"trajectory": PAPER},
        {
            "trajectory": {**PPPS3, "x": "-2.205 + 0.01*t", "y": "1.025 - 0.01*t", "z": "1.24"},
            "mechanism": {"preset": "4ppps"},
            "allocation": {"method": "mp"},
        },
        {"trajectory": PPPS3, "mechanism": {"preset": "3ppps"}},
    ],
    ids=["wang2023", "4ppps", "3ppps"],
)
def test_the_forces_matrix_is_every_column_in_its_place_column_major(data):
    _, result = run(data, data.get("allocation", {}).get("method", "dc"))
    names, values = forces_columns(result)
    want_names, want = reference_columns(result)
    assert names == want_names
    assert values.flags.f_contiguous and values.dtype == np.float64
    np.testing.assert_array_equal(values, want)
    # bit for bit, the sign of a zero included
    assert values.tobytes(order="F") == np.asfortranarray(want).tobytes(order="F")


def test_the_status_text_is_each_samples_status_as_text():
    status = status_array(9)
    members = list(SampleStatus)
    for k, member in enumerate(members):
        status[2 * k] = member
    status[1] = "exceeds-limits"  # a plain string equal to a member
    status[3] = None  # whatever else: its str
    got = status_column(SimpleNamespace(status=status))
    assert got == [str(s) for s in status]
    assert all(type(s) is str for s in got)
    assert status_column(SimpleNamespace(status=status_array(4))) == ["ok"] * 4


def test_a_series_from_a_matrix_is_the_series_of_its_columns():
    _, result = run({"trajectory": PAPER})
    names, values = forces_columns(result)
    text = status_column(result)
    fast = CaseSeries.from_matrix(names, values, {"status": text})
    slow = CaseSeries({**{n: values[:, k] for k, n in enumerate(names)}, "status": text})
    assert list(fast) == list(slow) == [*names, "status"]
    assert fast.numeric == slow.numeric
    assert fast.matrix is values and slow.matrix is values  # neither copies
    assert fast.other == slow.other
    for name in names:
        np.testing.assert_array_equal(fast[name], slow[name])
    records = [
        {"row": {"case": f"c{k}", "analysis": "a", "method": "dc"}, "config": None, "series": s}
        for k, s in enumerate([fast, slow, None])
    ]
    table = batch_table(records, {}, {})
    for name in names:
        column = table.column(f"series_{name}").to_pylist()
        assert column[0] == column[1] == values[:, names.index(name)].tolist()
        assert column[2] is None
    assert table.column("series_status").to_pylist()[0] == text


@pytest.mark.parametrize(
    ("names", "matrix", "other"),
    [
        (["a", "b"], np.zeros((3, 3)), {}),
        (["a", "b"], np.zeros((3, 2), dtype=np.float32), {}),
        (["a", "a"], np.zeros((3, 2)), {}),
        (["a", "b"], np.zeros((3, 2)), {"b": ["x"] * 3}),
    ],
)
def test_a_series_from_a_matrix_refuses_what_does_not_fit(names, matrix, other):
    with pytest.raises(ValueError, match="float64 matrix"):
        CaseSeries.from_matrix(names, matrix, other)


def stroke_case(trajectory: dict, stroke: list[float] | None = None):
    data: dict = {"trajectory": trajectory}
    if stroke is not None:
        data["limits"] = {"stroke": {"1z": stroke}}
    return build_case(validate_case(data, "c"), Path.cwd())


def test_each_method_of_a_case_is_refused_when_its_motion_leaves_a_stroke():
    good = stroke_case(PAPER)
    check_case_strokes(good)
    check_case_strokes(replace(good, method="mp"))  # the same objects: checked once
    narrow = stroke_case(PAPER, [1.2, 1.25])
    assert narrow.mechanism is good.mechanism and narrow.motion is good.motion
    for method in ("dc", "mp"):
        with pytest.raises(ConfigError, match="joint 1z leaves its stroke"):
            check_case_strokes(replace(narrow, method=method))
    # the same machine and limits, a motion beyond the stroke: refused after the good one
    check_case_strokes(good)
    high = {**PAPER, "kind": "expression", "z": "3.0 + 0*t", "alpha": "0*t", "beta": "0*t"}
    beyond = stroke_case(high)
    assert beyond.mechanism is good.mechanism
    with pytest.raises(ConfigError, match="leaves its stroke"):
        check_case_strokes(replace(beyond, limits=good.limits))


def test_the_methods_of_a_case_share_its_set_up_and_get_the_values_of_their_own():
    from dynamics.newton_euler import MotionDynamics, inverse_dynamics
    from studies.run import case_motion

    frictionless = {"trajectory": PAPER, "mechanism": {"friction": {"model": "none"}}}
    for data in ({"trajectory": PAPER}, frictionless):
        cfg = validate_case(data, "c")
        case = build_case(cfg, Path.cwd())
        motion = case_motion(case)
        runs = [
            run_inverse_dynamics(
                replace(case, method=m, options=allocation_options(cfg, case.limits, m)), motion
            )
            for m in ("dc", "mp", "dc")  # dc again: after mp, on the same set-up
        ]
        assert runs[1].platform is runs[0].platform and runs[1].joints is runs[0].joints
        assert runs[1].problem.matrix is runs[0].problem.matrix  # set up once
        for method, shared in zip(("dc", "mp", "dc"), runs, strict=True):
            opts = allocation_options(cfg, case.limits, method)
            own = inverse_dynamics(
                case.mechanism, case.trajectory, method, opts, tol=case.friction_tol
            )  # its own set-up, as without the sharing
            assert own.platform is not shared.platform
            for name in ("drive", "friction", "joint_force", "transmitted_force", "f"):
                np.testing.assert_array_equal(getattr(shared, name), getattr(own, name))
        # no result can change the next one's: the shared arrays are read-only
        p0 = runs[0].problem
        for shared_array in (runs[0].joints.v, runs[0].platform.a_S, p0.w_full, p0.compliance):
            with pytest.raises(ValueError, match="read-only"):
                shared_array[:] *= 2.0
    other = MotionDynamics(case.mechanism, replace(case.trajectory))
    with pytest.raises(ValueError, match="another machine or trajectory"):
        inverse_dynamics(case.mechanism, case.trajectory, "dc", motion=other)


def test_a_study_analysis_sets_its_case_up_once_for_all_its_methods(monkeypatch, tmp_path):
    import studies.run as run_module
    from studies.analyses import run_case

    made = []
    real = run_module.case_motion
    monkeypatch.setattr(run_module, "case_motion", lambda case: made.append(case) or real(case))
    payload = {
        "root": str(tmp_path),
        "case_id": "case-0000",
        "values": {},
        "data": {"trajectory": PAPER},
        "base_dir": str(Path.cwd()),
        "analyses": [{"kind": "inverse-dynamics", "allocations": ["dc", "mp", "wpinv"]}],
    }
    rows = run_case(payload)
    assert [r["status"] for r in rows] == ["ok", "ok", "ok"]
    assert len(made) == 1
