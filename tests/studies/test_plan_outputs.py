"""The ``plan`` command's plots, messages and summaries (the command itself: test_plan_cli.py)."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from tests._helpers import run, write
from tests.studies.test_plan_cli import OCP_R2R, PAPER_PATH

ROOT = Path(__file__).resolve().parents[2]


def _capture(monkeypatch, module, name):
    """Wrap ``module.name`` so that the figures it returns are kept, in call order."""
    figures = []
    original = getattr(module, name)

    def keep(*args, **kwargs):
        figures.append(original(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(module, name, keep)
    return figures


def test_ocp_with_jerk_limits_plots_phase_and_jerk_and_compare_says_so(
    tmp_path, capsys, monkeypatch
):
    import studies.plots_plan as plots_plan

    jerks = _capture(monkeypatch, plots_plan, "plot_jerk")
    phases = _capture(monkeypatch, plots_plan, "plot_phase")
    case = tmp_path / "ocp.toml"
    case.write_text(OCP_R2R + "jerk = { 1z = 0.5, 3z = 0.5 }\n")
    out = tmp_path / "o"
    code = main(["plan", str(case), "--out", str(out), "--compare", "toppra"])
    text = capsys.readouterr().out
    assert code == 0
    for name in ("phase.png", "jerk.png", "drives.png", "joints.png"):
        assert (out / name).stat().st_size > 10_000
    assert "TOPPRA, which cannot take jerk limits" in text
    summary = json.loads((out / "summary.json").read_text())
    assert "1z, 3z" in summary["compare"]["jerk_limits"]
    (fig,) = jerks
    panels = {a.get_ylabel(): a for a in fig.axes if a.get_visible()}
    for joint in ("1z", "3z"):
        ax = panels[f"jerk {joint} (m/s³)"]
        flat = {
            ln.get_label(): float(ln.get_ydata()[0])
            for ln in ax.get_lines()
            if "bound" in ln.get_label()
        }
        assert flat == {
            f"lower bound {joint} -0.5 m/s³": -0.5,
            f"upper bound {joint} 0.5 m/s³": 0.5,
        }
    # a joint without a jerk limit has no bound lines
    assert not [ln for ln in panels["jerk 2z (m/s³)"].get_lines() if "bound" in ln.get_label()]
    # rest to rest: one phase portrait per pose coordinate
    (fig,) = phases
    assert [a.get_xlabel() for a in fig.axes] == ["z (m)", "alpha (rad)", "beta (rad)"]


def test_ocp_without_jerk_limits_writes_no_jerk_plot(tmp_path, capsys):
    case = tmp_path / "ocp.toml"
    case.write_text(OCP_R2R)
    out = tmp_path / "o"
    assert main(["plan", str(case), "--out", str(out), "--compare", "toppra"]) == 0
    assert "cannot take jerk limits" not in capsys.readouterr().out
    assert (out / "phase.png").is_file() and not (out / "jerk.png").exists()
    assert "jerk_limits" not in json.loads((out / "summary.json").read_text())["compare"]


def test_toppra_plan_plots_its_limits(tmp_path, capsys, monkeypatch):
    import studies.plots_plan as plots_plan

    drives = _capture(monkeypatch, plots_plan, "plot_drives_limits")
    joints = _capture(monkeypatch, plots_plan, "plot_joint_limits")
    case = write(tmp_path, PAPER_PATH)
    assert run(capsys, "plan", case, "--out", tmp_path / "o")[0] == 0
    assert (tmp_path / "o" / "phase.png").is_file()
    (fig,) = drives
    labels = {ln.get_label() for ax in fig.axes for ln in ax.get_lines()}
    assert {
        "upper bound 2z 4000 N (above view)",
        "upper bound ‖f_int‖ 500 N (above view)",
    } <= labels
    (fig,) = joints
    for ax in fig.axes:
        flat = [ln for ln in ax.get_lines() if ln.get_label() == "±limit"]
        assert flat and float(flat[0].get_ydata()[0]) == 1.0


def test_the_limits_table_gives_a_drive_past_its_own_bound_in_newtons_and_percent_of_it():
    from studies.commands.plan import EXCESS_NOTE, limits_table

    # 2z lifts 1346.47 N against an upper bound of 1346 N of [-4000, 1346]: 0.47 N, which is
    # 0.0349 % of 1346 N (the re-check's excess, 0.47 / 4000, is what its tolerance reads)
    drive = {"name": "2z", "value": 1346.47, "bound": 1346.0, "excess": 0.47 / 4000.0,
             "beyond": 0.47, "unit": "N", "s": 0.5, "t": 1.0}  # fmt: skip
    stroke = {"name": "3z", "value": 1.1, "bound": 1.3, "excess": -0.2 / 0.6,
              "beyond": -0.2, "unit": "m", "s": 1.0, "t": 2.0}  # fmt: skip
    rows = limits_table({"max_violation": {"drive": drive, "stroke": stroke}}, at_s=True)
    assert rows[0].split() == ["limit", "where", "worst", "value", "bound", "beyond", "%",
                               "at", "s", "unit"]  # fmt: skip
    assert rows[1].split() == ["drive", "2z", "1346.47", "1346", "0.47", "0.0349%", "0.5", "N"]
    assert rows[2].split()[5] == "-33.3%"  # a stroke's: of its length, 0.6 m
    assert rows[-1] == EXCESS_NOTE and "violation_tol" in EXCESS_NOTE


def test_joint_rate_lines_stay_distinct_past_ten_joints(tmp_path):
    from types import SimpleNamespace

    import numpy as np

    from studies.plots_plan import plot_joint_limits

    n, names = 50, tuple(f"{p}{a}" for p in "1234" for a in "yxz")  # 4ppps: 12 joints
    t = np.linspace(0.0, 1.0, n)
    rates = np.outer(np.sin(t), np.arange(1, 13))
    evaluation = SimpleNamespace(joints=SimpleNamespace(v=rates, a=rates), t=t, joint_names=names)
    limits = SimpleNamespace(velocity=np.full(12, 20.0), acceleration=np.full(12, 20.0))
    fig = plot_joint_limits(tmp_path / "joints.png", evaluation, limits)
    for ax in fig.axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label() in names]
        assert [ln.get_label() for ln in lines] == list(names)
        looks = {(ln.get_color(), str(ln.get_linestyle())) for ln in lines}
        assert len(looks) == 12  # no two joints drawn alike
    assert (tmp_path / "joints.png").is_file()


@pytest.mark.parametrize(
    ("plan", "compare", "said"),
    [
        ({"method": "ocp", "grid": 300}, False, "plan.grid = 300 is for method 'toppra'"),
        ({"method": "ocp", "grid": 300}, True, None),  # --compare toppra plans on it
        ({"method": "ocp", "nodes": 30}, False, None),
        ({"method": "toppra", "nodes": 30}, False, "plan.nodes = 30 is for method 'ocp'"),
        ({"method": "toppra", "grid": 300}, False, None),
        ({"method": "toppra", "nodes": 100, "grid": 200}, False, None),  # case.json: defaults
    ],
)
def test_the_other_planners_resolution_set_alone_is_named(caplog, plan, compare, said):
    import logging

    from studies.config import PlanConfig
    from studies.planning import warn_unread_resolution

    with caplog.at_level(logging.WARNING, logger="studies.planning"):
        warn_unread_resolution(PlanConfig.model_validate(plan), compare=compare)
    messages = [r.getMessage() for r in caplog.records]
    assert (messages == []) if said is None else (len(messages) == 1 and said in messages[0])


def test_an_export_step_too_fine_for_the_memory_is_refused_before_it_is_computed(
    tmp_path, capsys, monkeypatch
):
    import studies.resources as resources

    monkeypatch.setattr(resources, "physical_memory", lambda: 64 * 2**20)  # 64 MiB
    case = write(tmp_path, PAPER_PATH)
    code, _, err = run(
        capsys, "plan", case, "--out", tmp_path / "o", "--no-plots", "--export-step", "1e-9"
    )
    assert code == 2
    assert err.startswith("error: --export-step: ") and "samples would need about" in err
    assert not (tmp_path / "o").exists()


def test_an_export_step_just_longer_than_the_plan_shows_the_digits_that_differ():
    import numpy as np

    from posture_align.errors import ConfigError
    from studies.setpoints import export_times

    duration = 1.255680794011267
    step = float(np.nextafter(duration, 2.0))
    with pytest.raises(ConfigError, match=r"1\.255680794011267\d s is longer than the plan "
                                          r"\(1\.255680794011267\d? s\)"):  # fmt: skip
        export_times(duration, step)
    with pytest.raises(ConfigError, match=r"10000 s is longer than the plan \(10\.4 s\)"):
        export_times(10.4, 10000.0)


def test_the_last_setpoint_row_is_the_plans_end_at_rest(tmp_path, capsys):
    """At a rest end the setpoints' last row has v = 0 exactly (a 1e-18 left by the last
    segment's formula made the friction slide there), and without friction its drives are
    forces.csv's last row. On grid 200 the last segment's ṡ comes out at +3.6e-16."""
    case = write(tmp_path, PAPER_PATH.replace("grid = 80", "grid = 200"))
    out = tmp_path / "o"
    assert run(capsys, "plan", case, "--out", out, "--no-plots", "--export-step", "0.05")[0] == 0

    def last(name):
        with open(out / name, newline="") as fh:
            return list(csv.DictReader(fh))[-1]

    sp, fc = last("setpoints.csv"), last("forces.csv")
    assert float(sp["t"]) == float(fc["t"])
    assert all(float(v) == 0.0 for k, v in sp.items() if k.startswith("v_"))
    drives = [k for k in sp if k.startswith("drive_")]
    assert max(abs(float(sp[k]) - float(fc[k])) for k in drives) < 1e-9


def test_recheck_samples_forces_csv_marks_are_said_with_their_count():
    from studies.commands.plan import recheck_notes

    assert recheck_notes({"recheck_infeasible_samples": 0}, "qp") == []
    notes = recheck_notes(
        {"recheck_infeasible_samples": 15, "friction_not_converged_samples": 639}, "qp"
    )
    assert notes[0].startswith("note: the re-check's allocation (qp) finds no forces within")
    assert "at 15 samples (forces.csv marks them)" in notes[0]
    assert notes[1].startswith("warning: the friction of 639 samples of the re-check did not")


def test_a_plans_summary_counts_the_samples_whose_friction_did_not_converge(tmp_path, capsys):
    case = write(tmp_path, PAPER_PATH.replace('model = "none"', 'model = "coulomb"'))
    out = tmp_path / "o"
    assert run(capsys, "plan", case, "--out", out, "--no-plots")[0] == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["friction_not_converged_samples"] == 0
    assert summary["recheck_infeasible_samples"] == 0
    # one fixed-point iteration cannot settle the friction: counted and said
    once = write(
        tmp_path,
        PAPER_PATH.replace('model = "none"', 'model = "coulomb"') + "[dynamics]\nmax_iter = 1\n",
    )
    code, _, err = run(capsys, "plan", once, "--out", tmp_path / "o1", "--no-plots")
    summary = json.loads((tmp_path / "o1" / "summary.json").read_text())
    n = summary["friction_not_converged_samples"]
    assert 0 < n <= summary["recheck_samples"]
    assert f"warning: the friction of {n} samples of the re-check did not converge" in err


def test_a_free_plans_drive_that_jumps_across_its_range_between_samples_is_said():
    from studies.commands.plan import recheck_notes
    from studies.planning import largest_drive_step

    t = np.arange(5) * 0.01
    drive = np.array([[50.0, 10.0], [50.0, 11.0], [-50.0, 12.0], [-50.0, 12.0], [49.0, 12.5]])
    bounds = np.array([[-50.0, 50.0], [-4000.0, np.inf]])
    step = largest_drive_step(drive, t, ("1x", "3x"), bounds)
    assert step == {"actuator": "1x", "step": 100.0, "range": 100.0, "fraction": 1.0, "t": 0.02}
    summary = {"largest_drive_step": step}
    [line] = recheck_notes(summary, "qp", free=True)
    assert line.startswith("warning: the re-check's drive 1x changes by 100 N between two")
    assert "(100 % of its 100 N bound range)" in line
    assert recheck_notes(summary, "dc", free=False) == []  # a fixed allocation's own steps
    half = {"largest_drive_step": {**step, "fraction": 0.4}}
    assert recheck_notes(half, "qp", free=True) == []


def test_a_start_too_fast_is_said_once_in_the_plans_terms(tmp_path, capsys):
    case = write(tmp_path, PAPER_PATH + "start_velocity = 100.0\n")
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    assert "plan.start_velocity = 100 1/s is too fast" in err
    assert "not controllable" not in err  # toppra's own line, in ṡ², is not repeated
    [line] = [ln for ln in err.splitlines() if ln.strip()]


def test_a_plan_longer_than_a_day_asks_about_the_units():
    from studies.commands.plan import recheck_notes

    [line] = recheck_notes({"duration": 6.9e10}, "dc")
    assert line.startswith("warning: the plan takes 6.9e+10 s (7.99e+05 days): a limit in")
    assert recheck_notes({"duration": 3600.0}, "dc") == []


FREE_DC = """
name = "free-dc"
[mechanism]
preset = "3ppps"
[path]
kind = "waypoints"
coordinates = ["x","y","z","alpha","beta","gamma"]
points = [[0.0,0.0,1.20,0.0,0.0,0.0],[0.03,0.01,1.23,0.005,0.003,0.004],
          [0.06,0.02,1.26,0.01,0.006,0.008]]
[limits]
internal_force = 300.0
drive.Cz = [-4000.0, 2470.0]
drive.Ax = [-120.0, 120.0]
[plan]
allocation = "free"
recheck_allocation = "dc"
grid = {grid}
"""


def test_a_free_plan_dc_cannot_carry_says_to_plan_for_dc_not_to_refine_the_grid(tmp_path, capsys):
    """The free plan's motion re-checked by dc leaves Ax's bound near the end whatever the
    grid (it said "refine plan.grid", and grid 1000 failed the same): the message says to
    plan for dc, and planning for dc then succeeds."""
    for grid in (200, 600):
        case = write(tmp_path, FREE_DC.format(grid=grid), f"g{grid}.toml")
        code, _, err = run(capsys, "plan", case, "--out", tmp_path / f"o{grid}", "--no-plots")
        assert code == 3, err
        assert "still exceeds drive Ax" in err and "refine plan.grid" not in err
        assert "plan with plan.allocation = 'dc' for a motion dc carries" in err
    dc = write(tmp_path, FREE_DC.format(grid=200).replace('allocation = "free"\n'
                                                          'recheck_allocation = "dc"\n',
                                                          'allocation = "dc"\n'), "dc.toml")
    code, _, err = run(capsys, "plan", dc, "--out", tmp_path / "dc", "--no-plots")
    assert code == 0, err


def test_a_fixed_duration_below_the_fastest_motion_says_so(tmp_path, capsys):
    """effort at 0.01 s for a 20 mm move: IPOPT says only Infeasible_Problem_Detected and a
    continuity row; the message adds TOPPRA's fastest motion (0.40 s) to compare with."""
    case = write(tmp_path, '[mechanism]\npreset = "wang2023"\n[plan]\nmethod = "ocp"\n'
                           'start = [1.24, 0.0, 0.0]\ngoal = [1.26, 0.0, 0.0]\n'
                           'objective = "effort"\nduration = 0.01\n')
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    assert "plan.duration = 0.01 s is shorter than TOPPRA's fastest motion along the " \
           "straight path within the limits (0.4" in err


@pytest.mark.parametrize("method", ["toppra", "ocp"])
def test_a_goal_out_of_stroke_is_named_as_the_goal_by_either_planner(tmp_path, capsys, method):
    case = write(tmp_path, f'[mechanism]\npreset = "wang2023"\n[plan]\nmethod = "{method}"\n'
                           'start = [1.24, 0.0, 0.0]\ngoal = [1.62, 0.0, 0.0]\n')
    code, _, err = run(capsys, "plan", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2
    assert "plan.goal = [1.62, 0.0, 0.0]: joint 1z would be at d = 1.38 m, outside its stroke " \
           "[0.7, 1.3] m (see limits.stroke.1z)" in err
