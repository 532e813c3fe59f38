"""The public facade: light to import, every name resolves, and docs/api.md runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import posture_align as pa

ROOT = Path(__file__).resolve().parents[1]
#: Backends a plain import must not load (the issue's list).
HEAVY = (
    "osqp",
    "qpsolvers",
    "clarabel",
    "casadi",
    "toppra",
    "mujoco",
    "matplotlib",
    "dask",
    "pyarrow",
)


def _loaded_after(statement: str) -> list[str]:
    code = f"import sys; {statement}; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return out.stdout.split()


@pytest.mark.parametrize(
    "statement",
    [
        "import posture_align",
        "import dynamics.newton_euler",
        "import allocation, planner",
        "from studies.cli import build_parser; build_parser()",
    ],
)
def test_imports_load_no_backend(statement):
    assert _loaded_after(statement) == []


def test_help_loads_no_numerics():
    # `posture-align --help` builds the parser only: numpy alone is ~0.1 s of
    # a 0.3 s budget. The probe can fail: numpy loads once a case is read.
    code = (
        "import sys; from studies.cli import build_parser; build_parser(); "
        "print(' '.join(m for m in ('numpy', 'scipy', 'pydantic') if m in sys.modules))"
    )

    def loaded(statement: str) -> list[str]:
        out = subprocess.run(
            [sys.executable, "-c", statement], capture_output=True, text=True, check=True, cwd=ROOT
        )
        return out.stdout.split()

    assert loaded(code) == []
    case = "build_parser(); import posture_align as pa; pa.load_case(); "
    assert "numpy" in loaded(code.replace("build_parser(); ", case))


def test_a_backend_loads_when_first_used():
    # The check above can fail: the same probe sees osqp once qp has run.
    assert "osqp" in _loaded_after(
        "import posture_align as pa; pa.inverse_dynamics(pa.load_case(), method='qp')"
    )


def test_every_exported_name_resolves():
    for name in pa.__all__:
        assert getattr(pa, name) is not None, name
    assert set(dir(pa)) == set(pa.__all__)
    with pytest.raises(AttributeError, match="no attribute 'bogus'"):
        _ = pa.bogus  # type: ignore[attr-defined]


def test_errors_are_one_hierarchy():
    for cls in (pa.ConfigError, pa.InfeasibleError, pa.SolverError):
        assert issubclass(cls, pa.PostureAlignError)
    with pytest.raises(pa.ConfigError, match="no such|not found|does not exist"):
        pa.load_case(ROOT / "no-such-case.toml")


def test_inverse_dynamics_of_a_case_equals_the_library_call():
    case = pa.load_case()
    from dynamics.newton_euler import inverse_dynamics

    direct = inverse_dynamics(case.mechanism, case.trajectory, case.method, case.options)
    via = pa.inverse_dynamics(case)
    assert (via.drive == direct.drive).all()
    with pytest.raises(pa.ConfigError, match="carries its own trajectory"):
        pa.inverse_dynamics(case, case.trajectory)
    with pytest.raises(pa.ConfigError, match="needs a trajectory"):
        pa.inverse_dynamics(case.mechanism)


def test_version_on_the_command_line(capsys):
    from studies.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"posture-align {pa.__version__}"


def test_docs_api_example_runs(capsys, monkeypatch):
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = max(blocks, key=len)
    assert "pa.plan(" in example and "pa.inverse_dynamics(" in example
    monkeypatch.chdir(ROOT)
    exec(compile(example, "docs/api.md", "exec"), {"__name__": "docs_api"})
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) >= 5


def test_verify_refuses_an_unknown_setting_by_name():
    case = pa.load_case()
    with pytest.raises(pa.ConfigError, match="unknown setting 'bogus'"):
        pa.verify(case, options={"bogus": 1})
    with pytest.raises(pa.ConfigError, match="mode: expected one of"):
        pa.verify(case, options={"mode": "sideways"})


def test_loading_a_case_loads_no_solver():
    # tight.toml uses qp: the name is checked at load, the backend imported only when solving.
    assert (
        _loaded_after("import posture_align as pa; pa.load_case('studies/examples/tight.toml')")
        == []
    )


def test_a_machines_motion_out_of_stroke_is_refused_and_its_excess_marked():
    import numpy as np

    import posture_align as pa

    tri = pa.presets.preset("3ppps")
    t = np.linspace(0.0, 2.0, 51)

    def motion(z: str):
        return pa.trajectory_from_expressions(
            t, coordinates=tri.coordinates, x="0", y="0", z=z, alpha="0", beta="0", gamma="0"
        )

    # a height typed in mm: the command line refuses it, and so does the API
    with pytest.raises(pa.ConfigError, match=r"joint Az leaves its stroke .* d = 1249\.8 m"):
        pa.inverse_dynamics(tri, motion("1250"))
    ok = pa.inverse_dynamics(tri, motion("1.0 + 0.01*t"))
    assert {str(s) for s in ok.status} == {"ok"}
    # the limits given are the ones checked: a bound below Az's share marks every sample
    limits = pa.Limits.defaults(tri)
    drive = limits.drive.copy()
    az = tri.actuator_names.index("Az")
    drive[az] = [-100.0, 100.0]
    low = pa.inverse_dynamics(tri, motion("1.0 + 0.01*t"), limits=replace(limits, drive=drive))
    assert np.all(ok.drive[:, az] > 100.0)
    assert {str(s) for s in low.status} == {"exceeds-limits"}
    np.testing.assert_array_equal(low.drive, ok.drive)  # marked, not changed


def test_a_study_outcome_prints_as_one_line_of_counts():
    from pathlib import Path

    from studies.entry import StudyOutcome

    rows = [{"status": "ok"}] * 1000 + [{"status": "infeasible"}] * 3 + [{"status": "failed"}]
    text = repr(StudyOutcome("tol", Path("/tmp/x"), 502, 300, 202, rows, 12.345))
    assert text == (
        "StudyOutcome(name='tol', out='/tmp/x', cases=502, ran=300, skipped=202, "
        "rows=1004 (3 infeasible, 1 failed), seconds=12.3)"
    )
    assert str(StudyOutcome("tol", Path("/tmp/x"), 502, 300, 202, rows, 12.345)) == text


def test_a_machines_limits_are_the_ones_a_limit_aware_method_holds():
    import numpy as np

    import posture_align as pa

    mech, traj = pa.presets.wang2023(), pa.paper_trajectory(0.1)
    limits = pa.Limits.defaults(mech)
    k = mech.actuator_names.index("2z")
    cap = 0.95 * float(pa.inverse_dynamics(mech, traj, "dc").drive[:, k].max())
    drive = limits.drive.copy()
    drive[k, 1] = cap
    mine = replace(limits, drive=drive)
    held = pa.inverse_dynamics(mech, traj, "qp", limits=mine)  # as a case's [limits]
    assert float(held.drive[:, k].max()) <= cap + 1e-6
    assert {str(s) for s in held.status} == {"ok"}
    assert {str(s) for s in pa.inverse_dynamics(mech, traj, "dc", limits=mine).status} == {
        "exceeds-limits"
    }
    # bounds given as options are what the samples are checked against: 2z held to 80 % of
    # its load takes some 690 N of internal force, within the 5000 N the options allow
    # (beyond the 500 N default, against which every sample was marked before)
    options = {"drive_bounds": {"2z": [-4000.0, 0.8 * cap / 0.95]}, "internal_force": 5000.0}
    wide = pa.inverse_dynamics(mech, traj, "qp", options)
    assert float(wide.internal_force.max()) > 600.0
    assert {str(s) for s in wide.status} == {"ok"}
    with pytest.raises(pa.ConfigError, match="motion: not taken with a machine"):
        pa.inverse_dynamics(mech, traj, "dc", motion=None)
    assert np.isfinite(held.drive).all()


def test_docs_api_machine_in_python_is_the_same_machine_as_its_case_file(tmp_path, capsys):
    """The block that builds a machine in Python gives the drives of the same layout written
    as a case file (the friction included: an Axis has none unless it is given)."""
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S)
                if "pa.Mechanism(" in b]
    scope: dict = {"__name__": "docs_api"}
    exec(compile(block, "docs/api.md", "exec"), scope)
    mech = scope["mech"]
    corners = [(-1.5, -1.0), (1.5, -1.0), (1.5, 1.0), (-1.5, 1.0)]
    positioners = "".join(
        f'\n[[mechanism.positioners]]\nname = "P{i + 1}"\norigin = [{x}, {y}, 0.0]\n'
        f"anchor = [{x}, {y}, -0.2]\naxes = [\n"
        + "".join(f'  {{ direction = "{d}", active = {str(d == "z" or i < 2).lower()}, '
                  f"mass = {m} }},\n" for d, m in (("x", 80.0), ("y", 50.0), ("z", 30.0)))
        + f"]\nrod = {{ E = 2.05e11, A = {5.5e-3 if i < 2 else 3e-3}, "
        f"I = {4e-6 if i < 2 else 2e-6} }}\n"
        for i, (x, y) in enumerate(corners)
    )
    case_text = (
        '[mechanism]\ngravity = 9.81\n[mechanism.platform]\nmass = 600.0\n'
        'com = [0.0, 0.0, 0.0]\ninertia = [[200.0, 0, 0], [0, 500.0, 0], [0, 0, 650.0]]\n'
        + positioners
        + '\n[trajectory]\nkind = "expression"\ntime = { start = 0.0, stop = 2.0, step = 0.01 }\n'
        'x = "0.01*t"\ny = "0"\nz = "1.0 + 0.02*t*t"\n'
        'alpha = "0.001*t"\nbeta = "0"\ngamma = "0"\n'
    )
    (tmp_path / "case.toml").write_text(case_text, encoding="utf-8")
    case = pa.load_case(tmp_path / "case.toml")
    assert case.mechanism == mech
    by_file = pa.inverse_dynamics(case, method="dc")
    by_python = pa.inverse_dynamics(mech, case.trajectory, method="dc")
    assert np.array_equal(by_file.drive, by_python.drive)
    assert np.abs(by_python.friction).max() > 1.0  # the default friction, not none


def test_compare_log_is_what_verify_measured_writes(tmp_path):
    """The API's log comparison and the command's verify.json agree figure for figure (one
    path shared, studies.log_compare; the command's JSON is written from it)."""
    import json

    from studies.cli import main

    assert main(["inverse-dynamics", "--out", str(tmp_path / "m"), "--no-plots"]) == 0
    log = tmp_path / "m" / "forces.csv"
    cmp = pa.compare_log(pa.load_case(), log)
    assert main(["verify", "--measured", str(log), "--no-simulation", "--out",
                 str(tmp_path / "v"), "--no-plots"]) == 0
    written = json.loads((tmp_path / "v" / "verify.json").read_text())["measured"]
    summary = cmp.summary()
    for key in ("lag_s", "max_deviation_N", "rms_deviation_N", "suspect_channels", "notes"):
        assert written[key] == summary[key], key
    assert abs(cmp.lag) < 1e-9 and cmp.suspect == ()
    with pytest.raises(pa.ConfigError, match="verify.measured.file: no log given"):
        pa.compare_log(pa.load_case())
