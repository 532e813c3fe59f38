"""``posture-align verify``: the simulation half from the command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tests._helpers import run, write

CASE = """
[trajectory]
kind = "expression"
time = { start = 0.0, stop = 0.6, step = 0.01 }
z = "1.240 + 0.060*sin(t)"
alpha = "t/300"
beta = "t/600"

[mechanism.rods.per_rod.3]
A = 2.75e-4
"""
#: dc puts ~2271 N of internal force into this soft rod 3, beyond the 500 N
#: default: a bound that holds it, for the tests that expect exit 0.
ROOMY = "\n[limits]\ninternal_force = 5000.0\n"


def test_verify_simulates_and_writes_its_report(tmp_path, capsys, monkeypatch):
    import studies.plots_verify as plots_verify

    figures = []
    original = plots_verify.plot_sim_drives
    monkeypatch.setattr(
        plots_verify, "plot_sim_drives", lambda *a, **k: figures.append(original(*a, **k))
    )
    internal = []
    original_internal = plots_verify.plot_sim_internal_force
    monkeypatch.setattr(
        plots_verify,
        "plot_sim_internal_force",
        lambda *a, **k: internal.append(original_internal(*a, **k)),
    )
    case = write(tmp_path, CASE + ROOMY)
    code, out, err = run(capsys, "verify", case, "--out", tmp_path / "o", "--mode", "position")
    assert code == 0, err
    # sim_drives.png draws the servo-compliant model beside the rigid one, and both differences
    (fig,) = figures
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "servo-compliant model (dc)" in labels and "rigid model (dc)" in labels
    assert "MuJoCo − servo-compliant model" in labels
    assert all("compliant: max" in ax.get_title() for ax in fig.axes[5:])
    # each drive panel draws that actuator's bounds of the case
    from studies.entry import load_case

    expected = load_case(case).limits.drive
    for a, ax in enumerate(fig.axes[:5]):
        lines = [ln for ln in ax.get_lines() if "bound" in ln.get_label()]
        drawn = sorted(float(ln.get_ydata()[0]) for ln in lines)
        assert drawn == sorted(float(b) for b in expected[a]) and drawn[0] < 0.0 < drawn[1]
    # sim_internal_force.png draws the case's bound (ROOMY: 5000 N)
    (fig,) = internal
    bounds = [ln for ln in fig.axes[0].get_lines() if "bound" in ln.get_label()]
    assert [float(ln.get_ydata()[0]) for ln in bounds] == [5000.0]
    # and the servo-compliant model's ‖f_int‖ beside the rigid one's (only the rigid one
    # was drawn: a 2x disagreement on a soft rod that the servo springs explain)
    curves = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "dc with the servo compliance" in curves and "model (dc)" in curves
    report = json.loads((tmp_path / "o" / "verify.json").read_text())
    sim = report["simulation"]
    assert sim["simulation"]["force_controlled"] == []
    compliant = sim["dc_with_servo_compliance"]["drives"]
    assert all(d["max_pct"] is None or d["max_pct"] < 1.0 for d in compliant.values())
    # The rigid-servo model the case uses is off by much more on this soft rod.
    assert sim["model"]["drives"]["3z"]["max_pct"] > 5.0
    assert sim["model"]["tracking"]["accuracy"] == "within"
    for png in ("sim_drives.png", "tracking.png", "sim_internal_force.png"):
        assert (tmp_path / "o" / png).stat().st_size > 10_000
    with open(tmp_path / "o" / "simulation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 61
    assert {"sim_drive_1z", "model_drive_1z", "dc_servo_drive_1z", "sim_F3z"} <= set(rows[0])
    f_int = {k: np.array([float(r[k]) for r in rows]) for k in
             ("sim_f_int", "model_f_int", "dc_servo_f_int")}
    assert (np.abs(f_int["sim_f_int"] - f_int["dc_servo_f_int"]).max()
            < np.abs(f_int["sim_f_int"] - f_int["model_f_int"]).max())
    assert "dc with the servo compliance max" in out
    assert "simulation against dc with the servo compliance" in out
    # --mode position is recorded in the resolved case the folder keeps
    assert report["config"]["verify"]["force_controlled"] == []
    recorded = json.loads((tmp_path / "o" / "case.json").read_text())
    assert recorded == report["config"]


def test_verify_in_the_papers_mode_matches_the_setpoint_allocation(tmp_path, capsys):
    case = write(tmp_path, CASE)
    code, out, err = run(
        capsys,
        "verify",
        case,
        "--out",
        tmp_path / "o",
        "--allocation",
        "mp",
        "--no-plots",
        "--check-step",
    )
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["simulation"]
    drives = report["model"]["drives"]
    assert drives["2x"]["controlled"] == "force" and drives["4z"]["controlled"] == "force"
    assert max(drives[a]["max_pct"] for a in ("1z", "2z", "3z")) < 1.0
    assert report["dc_with_servo_compliance"] is None
    assert report["step_halving"]["max_drive_change_N"] < 1e-2
    assert "step halving" in out
    assert "and the CSV files beside it" in out and "plots" not in out.splitlines()[-1]
    assert not list((tmp_path / "o").glob("*.png"))


@pytest.mark.parametrize(
    ("extra", "args", "expect"),
    [
        ('[verify]\nforce_controled = ["2x"]\n', [], "verify.force_controled"),
        ('[verify]\nforce_controlled = ["3x"]\n', [], "verify.force_controlled: '3x'"),
        ("[verify]\nservo_stiffness = -5.0\n", [], "verify.servo_stiffness"),
        ("", ["--timestep", "-1"], "verify.timestep"),
        ("", ["--allocation", "nope"], "nope"),
        ("", ["--no-simulation"], "nothing to verify"),
    ],
)
def test_verify_bad_input_exits_2(tmp_path, capsys, extra, args, expect):
    case = write(tmp_path, CASE + extra)
    code, _, err = run(capsys, "verify", case, "--out", tmp_path / "o", "--no-plots", *args)
    assert code == 2
    assert expect in err
    assert "Traceback" not in err


MEASURED_CASE = """
[trajectory]
kind = "expression"
time = {{ start = 0.0, stop = 6.0, step = {step} }}
z = "1.240 + 0.060*sin(t)"
alpha = "t/300"
beta = "t/600"
"""


def synthetic_log(tmp_path, sigma=5.0, lag=0.05, scale=None):
    """A log of the model's drives at 1 kHz, ``lag`` s late, with Gaussian noise of σ N."""
    import numpy as np

    from studies.case import build_case
    from studies.config import load_case
    from studies.run import run_inverse_dynamics

    fine = write(tmp_path, MEASURED_CASE.format(step=0.001), "fine.toml")
    result = run_inverse_dynamics(build_case(load_case(fine), tmp_path))
    rng = np.random.default_rng(7)
    drive = result.drive + rng.normal(0.0, sigma, result.drive.shape)
    names = result.problem.actuator_names
    if scale is not None:
        drive = drive / np.array([scale[n] for n in names])
    keep = result.t + lag <= result.t[-1]
    lines = ["time," + ",".join(f"I_{n}" for n in names)]
    lines += [
        ",".join(repr(float(v)) for v in (t + lag, *row))
        for t, row in zip(result.t[keep], drive[keep], strict=True)
    ]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    return path, names


MEASURED_KEYS = """
[verify.measured]
time_column = "time"
columns = {{ {columns} }}
{extra}
"""


def measured_case(tmp_path, names, extra=""):
    columns = ", ".join(f'"{n}" = "I_{n}"' for n in names)
    text = MEASURED_CASE.format(step=0.01) + MEASURED_KEYS.format(columns=columns, extra=extra)
    return write(tmp_path, text)


def test_verify_a_measured_log(tmp_path, capsys):
    log, names = synthetic_log(tmp_path)
    case = measured_case(tmp_path, names)
    code, out, err = run(
        capsys, "verify", case, "--measured", log, "--no-simulation", "--out", tmp_path / "o"
    )
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["measured"]
    assert abs(report["lag_s"] - 0.05) < 5e-3
    for name in ("1z", "2z", "3z", "4z"):
        # σ = 5 N on about 1.7 kN: the denoised log lies well inside the paper's 1.61 %.
        assert report["max_deviation_pct"][name] < 0.3
    assert (tmp_path / "o" / "measured.png").stat().st_size > 10_000
    assert (tmp_path / "o" / "measured.csv").exists()
    assert "lag" in out
    # the 99th percentile and the time of the largest deviation, from the file's own columns
    data = np.genfromtxt(tmp_path / "o" / "measured.csv", delimiter=",", names=True)
    for name in ("1z", "2z"):
        dev = np.abs(data[f"denoised_{name}"] - data[f"model_{name}"])
        assert report["p99_deviation_N"][name] == pytest.approx(np.percentile(dev, 99.0))
        assert report["t_max_deviation_s"][name] == data["t"][np.argmax(dev)]
        assert report["p99_deviation_N"][name] <= report["max_deviation_N"][name]
    assert "99 % N" in out and "at t s" in out
    # what the denoising used and estimated: the level resolved, σ near the log's 5 N
    denoise = report["denoise"]
    assert denoise["wavelet"] == "sym8" and isinstance(denoise["level"], int)
    assert all(3.0 < s < 7.0 for s in denoise["noise_sigma_N"].values())


def test_verify_a_current_log_with_force_constants(tmp_path, capsys):
    constants = {"1z": 250.0, "2x": 120.0, "2z": 250.0, "3z": 260.0, "4z": 240.0}
    log, names = synthetic_log(tmp_path, scale=constants)
    extra = (
        'unit = "A"\nforce_constant = { '
        + ", ".join(f'"{n}" = {k}' for n, k in constants.items())
        + " }"
    )
    case = measured_case(tmp_path, names, extra)
    code, _, err = run(
        capsys,
        "verify",
        case,
        "--measured",
        log,
        "--no-simulation",
        "--out",
        tmp_path / "o",
        "--no-plots",
    )
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["measured"]
    assert max(report["max_deviation_pct"][n] for n in ("1z", "2z", "3z", "4z")) < 0.3


def verify_log(tmp_path, capsys, log, names, *extra):
    """``verify --measured LOG --no-simulation`` on the measured case: code, out, err."""
    case = measured_case(tmp_path, names)
    return run(
        capsys,
        "verify",
        case,
        "--measured",
        log,
        "--no-simulation",
        "--out",
        tmp_path / "o",
        *extra,
    )


def test_verify_a_log_with_a_missing_column_exits_2(tmp_path, capsys):
    log, names = synthetic_log(tmp_path)
    text = log.read_text().splitlines()
    header = text[0].split(",")
    drop = header.index("I_3z")
    log.write_text(
        "\n".join(",".join(c for i, c in enumerate(r.split(",")) if i != drop) for r in text)
    )
    code, _, err = verify_log(tmp_path, capsys, log, names)
    assert code == 2
    assert "I_3z" in err and "Traceback" not in err


def test_verify_a_log_with_time_going_back_exits_2(tmp_path, capsys):
    log, names = synthetic_log(tmp_path)
    text = log.read_text().splitlines()
    text[100], text[101] = text[101], text[100]
    log.write_text("\n".join(text) + "\n")
    code, _, err = verify_log(tmp_path, capsys, log, names)
    assert code == 2
    assert "increasing" in err and "Traceback" not in err


def test_verify_a_bad_wavelet_exits_2(tmp_path, capsys):
    log, names = synthetic_log(tmp_path)
    code, _, err = verify_log(tmp_path, capsys, log, names, "--wavelet", "sym88")
    assert code == 2
    assert "verify.measured.wavelet" in err


def test_verify_with_an_infeasible_allocation_writes_everything_and_exits_3(tmp_path, capsys):
    tight = CASE + '[allocation]\nmethod = "qp"\n[limits.drive]\n3z = [-4000.0, 900.0]\n'
    case = write(tmp_path, tight)
    code, _, err = run(capsys, "verify", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    assert "infeasible" in err and "simulation setpoints (qp)" in err
    assert (tmp_path / "o" / "verify.json").exists()


def test_servo_compliance_from_the_case_file_is_what_dc_uses(tmp_path, capsys):
    # With the simulation's own servo compliance in the case, the case's dc is
    # the simulated machine's: simulation and model agree as dc-with-servo does.
    servo = "[mechanism.servo_compliance]\n" + "\n".join(
        f"{a} = 1e-9" for a in ("1z", "2x", "2z", "3z", "4z")
    )
    case = write(tmp_path, CASE + servo + "\n" + ROOMY)
    code, _, err = run(
        capsys, "verify", case, "--out", tmp_path / "o", "--mode", "position", "--no-plots"
    )
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["simulation"]
    model, compliant = report["model"]["drives"], report["dc_with_servo_compliance"]["drives"]
    for name in ("1z", "2z", "3z", "4z"):
        assert model[name]["max_pct"] < 0.1  # measured 0.025 % on this soft rod
        assert model[name]["max_abs_N"] == pytest.approx(compliant[name]["max_abs_N"], abs=1e-6)


def test_servo_compliance_of_a_passive_axis_is_refused(tmp_path, capsys):
    case = write(tmp_path, CASE + "[mechanism.servo_compliance]\n3x = 1e-9\n")
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2
    assert "mechanism.servo_compliance.3x: not an actuator" in err


def test_an_impossible_inertia_is_refused_before_anything_runs(tmp_path, capsys):
    case = write(tmp_path, CASE + "[mechanism.platform]\ninertia = [100.0, 900.0, 1105.6]\n")
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o")
    assert code == 2
    assert "triangle inequality" in err


def test_a_bad_log_is_reported_before_the_simulation_runs(tmp_path, capsys):
    case = write(tmp_path, CASE)
    code, out, err = run(
        capsys, "verify", case, "--measured", tmp_path / "missing.csv", "--out", tmp_path / "o"
    )
    assert code == 2
    assert "missing.csv" in err
    assert "simulated" not in out


@pytest.mark.parametrize(
    ("mechanism", "forced"),
    [
        ("", ("2x", "4z")),  # the paper's machine: its servo modes
        ('[mechanism]\npreset = "4ppps"\n', ()),  # has a 2x and a 4z, but twelve actuators
        ('[mechanism]\npreset = "3ppps"\n', ()),
    ],
)
def test_the_papers_servo_modes_are_the_default_on_the_papers_actuators_only(
    tmp_path, mechanism, forced
):
    import posture_align as pa

    path = tmp_path / "c.toml"
    trajectory = (
        '[trajectory]\nkind = "expression"\ntime = { start = 0.0, stop = 1.0, step = 0.1 }\n'
        'z = "1.2"\n' + ("" if not mechanism else 'x = "0"\ny = "0"\ngamma = "0"\n')
        + 'alpha = "0"\nbeta = "0"\n'
    )  # fmt: skip
    path.write_text(mechanism + trajectory)
    assert pa.simulation_options(pa.load_case(path)).force_controlled == forced


def test_twelve_actuators_wrap_to_rows_of_six_panels(tmp_path, capsys, monkeypatch):
    import studies.plots_verify as plots_verify

    figures = []
    original = plots_verify.plot_sim_drives
    monkeypatch.setattr(
        plots_verify, "plot_sim_drives", lambda *a, **k: figures.append(original(*a, **k))
    )
    case = tmp_path / "v4.toml"
    case.write_text(
        '[mechanism]\npreset = "4ppps"\n[trajectory]\nkind = "expression"\n'
        "time = { start = 0.0, stop = 0.2, step = 0.01 }\n"
        'x = "-2.205"\ny = "1.025"\nz = "1.24 + 0.01*sin(t)"\nalpha = "t/300"\n'
        'beta = "0"\ngamma = "0"\n'
    )
    code, _, err = run(capsys, "verify", case, "--out", tmp_path / "o")
    assert code == 0, err
    (fig,) = figures
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == 24  # a drive and a difference panel per actuator
    columns = {round(ax.get_position().x0, 3) for ax in shown}
    assert len(columns) == plots_verify.SIM_COLUMNS == 6
    titles = [ax.get_title() for ax in shown if "control" in ax.get_title()]
    assert len(titles) == 12 and titles[0] == "1x (position control)"


def test_verify_setpoints_beyond_the_limits_say_which_actuator_and_by_how_much(tmp_path, capsys):
    # a 2z bound below what dc gives it: the line names 2z and its excess, as verify.json has it
    tight = CASE + '[allocation]\nmethod = "dc"\n[limits.drive]\n2z = [-4000.0, 1650.0]\n'
    case = write(tmp_path, tight)
    code, _, err = run(capsys, "verify", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 3
    [line] = [ln for ln in err.splitlines() if ln.startswith("exceeds limits:")]
    assert "simulation setpoints (dc)" in line
    excess = json.loads((tmp_path / "o" / "verify.json").read_text())
    worst = excess["simulation"]["exceeds_limits"]["drive"]["2z"]
    assert worst > 0 and f"; worst excess 2z +{worst:.6g} N" in line


def test_the_reports_config_names_the_log_so_that_it_is_found_from_any_folder(tmp_path, capsys):
    log, names = synthetic_log(tmp_path)
    case = measured_case(tmp_path, names, extra='file = "log.csv"')  # relative to the case
    code, _, err = run(capsys, "verify", case, "--no-simulation", "--out", tmp_path / "o")
    assert code == 0, err
    config = json.loads((tmp_path / "o" / "verify.json").read_text())["config"]
    assert config["verify"]["measured"]["file"] == str(log.resolve())
    case_json = json.loads((tmp_path / "o" / "case.json").read_text())
    assert case_json == config  # the report's config is the case file it writes


def test_a_log_beyond_a_drive_bound_is_said_exits_3_and_is_drawn(tmp_path, capsys, monkeypatch):
    """1z logged 2600 N above the model for 1 s (about 4.3 kN against its 4000 N bound): the
    log is checked against [limits] as the model is, exit 3, and measured.png draws the
    bounds (the check's own count, from measured.csv's denoised column: a second path)."""
    import studies.plots_measured as plots_measured

    log, names = synthetic_log(tmp_path)
    lines = log.read_text().splitlines()
    out_lines = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        if 2.0 <= float(cells[0]) <= 3.0:
            cells[1 + names.index("1z")] = repr(float(cells[1 + names.index("1z")]) + 2600.0)
        out_lines.append(",".join(cells))
    log.write_text("\n".join(out_lines) + "\n")
    drawn = {}
    real = plots_measured.draw_bounded

    def spy(ax, series, panel, colours, rel_tol):
        drawn[panel.name] = (panel.lower, panel.upper)
        return real(ax, series, panel, colours, rel_tol)

    monkeypatch.setattr(plots_measured, "draw_bounded", spy)
    code, out, err = verify_log(tmp_path, capsys, log, names)
    assert code == 3, err
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["measured"]
    beyond = report["log_exceeds_limits"]
    data = np.genfromtxt(tmp_path / "o" / "measured.csv", delimiter=",", names=True)
    assert beyond["count"] == int(np.sum(data["denoised_1z"] > 4000.0 * (1 + 1e-9)))
    assert beyond["count"] > 500
    assert beyond["worst"]["actuator"] == "1z" and beyond["worst"]["side"] == "upper"
    assert beyond["worst"]["excess_N"] == pytest.approx(data["denoised_1z"].max() - 4000.0)
    assert "the log leaves the drive bounds at" in out and "beyond its upper bound 4000 N" in out
    assert drawn["1z"] == (-4000.0, 4000.0) and set(drawn) == set(names)
    assert report["suspect_channels"] == ["1z"]  # and the lag is the others'
    assert abs(report["lag_s"] - 0.05) < 5e-3


@pytest.mark.parametrize(("accept", "code", "said"), [
    (20.0, 0, "acceptance: the log's largest deviations are within the accepted 20 %"),
    (0.01, 3, "acceptance: the log's largest deviations are beyond the accepted 0.01 %: 1z "),
])
def test_an_acceptance_percentage_gives_a_verdict_and_its_exit_code(
    tmp_path, capsys, accept, code, said
):
    """σ = 5 N: the denoised log's largest deviations are about 0.1 % of the z drives' 1.7 kN
    and about 9 % of 2x's 30 N (test above), so all within 20 % and all beyond 0.01 %."""
    log, names = synthetic_log(tmp_path)
    case = write(tmp_path, MEASURED_CASE.format(step=0.01) + MEASURED_KEYS.format(
        columns=", ".join(f'"{n}" = "I_{n}"' for n in names), extra=f"acceptance_pct = {accept}"))
    got, out, err = run(capsys, "verify", case, "--measured", log, "--no-simulation", "--out",
                        tmp_path / "o", "--no-plots")
    assert got == code, err
    assert said in out
    report = json.loads((tmp_path / "o" / "verify.json").read_text())["measured"]
    verdict = report["acceptance"]
    pct = report["max_deviation_pct"]
    assert verdict["not_judged"] == [n for n in names if pct[n] is None] == []
    assert sorted(verdict["within"] + verdict["beyond"]) == sorted(names)
    assert all(pct[n] <= accept for n in verdict["within"])
    assert all(pct[n] > accept for n in verdict["beyond"])
    assert (verdict["beyond"] == []) == (code == 0)


def test_force_constants_of_no_actuator_are_refused_and_unused_ones_said(
    tmp_path, capsys, caplog
):
    import logging

    log, names = synthetic_log(tmp_path)
    columns = ", ".join(f'"{n}" = "I_{n}"' for n in names)
    bad = write(tmp_path, MEASURED_CASE.format(step=0.01) + MEASURED_KEYS.format(
        columns=columns, extra='unit = "A"\nforce_constant = { "5z" = 3.0 }'), "bad.toml")
    code, _, err = run(capsys, "verify", bad, "--measured", log, "--no-simulation", "--out",
                       tmp_path / "o", "--no-plots")
    assert code == 2
    assert "verify.measured.force_constant.5z: '5z' is not an actuator of this machine" in err
    unused = write(tmp_path, MEASURED_CASE.format(step=0.01) + MEASURED_KEYS.format(
        columns=columns, extra='force_constant = { "1z" = 3.0 }'), "unused.toml")
    with caplog.at_level(logging.WARNING):
        code, _, err = run(capsys, "verify", unused, "--measured", log, "--no-simulation",
                           "--out", tmp_path / "o2", "--no-plots")
    assert code == 0, err
    assert any("force constants are not used (set unit = 'A' for currents)" in r.getMessage()
               for r in caplog.records)


def test_a_case_named_as_an_example_reads_its_log_beside_its_file(tmp_path, capsys, monkeypatch):
    """A shipped example's name resolves to its file before the command runs, so a relative
    [verify.measured] file is read beside the case file, not in the current folder."""
    import studies.entry as entry

    code, _, err = run(capsys, "inverse-dynamics", "--out", tmp_path / "m", "--no-plots")
    assert code == 0, err
    folder = tmp_path / "examples"
    folder.mkdir()
    (folder / "log.csv").write_bytes((tmp_path / "m" / "forces.csv").read_bytes())
    (folder / "mine.toml").write_text('[verify.measured]\nfile = "log.csv"\n')
    real = entry.resolve_case
    monkeypatch.setattr(entry, "resolve_case",
                        lambda arg: folder / "mine.toml" if str(arg) == "mine" else real(arg))
    monkeypatch.chdir(tmp_path)  # no log.csv here
    code, out, err = run(capsys, "verify", "mine", "--no-simulation", "--out", tmp_path / "v",
                         "--no-plots")
    assert code == 0, err
    assert "measured log" in out and str(folder / "log.csv") in out
