"""posture-align align --simulate N: measure -> move cycles (MODEL.md §9, docs/align.md)."""

import csv
import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from dynamics.presets import preset
from studies.align_simulate import CSV_COLUMNS, SimulateOptions, simulate_alignment
from studies.align_tracking import joint_move
from studies.alignment import align_case, align_points, read_inputs
from studies.entry import load_case
from tests._helpers import run
from tests.studies.test_align import (
    MACHINES,
    NAMES,
    case_3ppps,
    points_at,
    write_points,
    x_off_case,
)
from verification.compare import DESIGN_ANGLE_ACCURACY, DESIGN_POSITION_ACCURACY
from verification.machine_fit import full_pose, independent, joint_displacements
from verification.tracker import PointSet

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "studies" / "examples" / "align"
POSE = ("x", "y", "z", "alpha", "beta", "gamma")
#: A tracker σ far below every other error: the fit is exact to ~1e-12 m, and
#: the least squares of the fit, the reachable pose and the machine's forward
#: kinematics stop at ~1e-14 relative: the pose agrees to well within 1e-10.
TINY = 1e-12
TOL_ROUNDOFF = 1e-10
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None


def example():
    """The shipped example: the case, ``align`` of its measurement, and its point sets."""
    case = load_case(EXAMPLE / "case.toml")
    alignment = align_case(case, EXAMPLE / "measured.csv", EXAMPLE)
    return case, alignment, read_inputs(case, EXAMPLE / "measured.csv", EXAMPLE)


def with_align(case, **update):
    """The case with some ``[align]`` keys changed."""
    align = case.config.align.model_copy(update=update)
    return replace(case, config=case.config.model_copy(update={"align": align}))


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------- the machine


def test_joint_move_from_the_planned_start_is_the_planned_end():
    mech = preset("wang2023")
    start = full_pose(mech, [1.24, 0.002, -0.001])
    end = full_pose(mech, [1.262, 0.0, 0.0015])
    assert np.allclose(joint_move(mech, start, start, end), end, rtol=0, atol=1e-12)


def test_joint_move_carries_the_start_error_through_the_joints():
    """From a start 20 µm / 20 µrad off, the actuators change by the planned increments."""
    mech = preset("wang2023")
    start = full_pose(mech, [1.24, 0.002, -0.001])
    end = full_pose(mech, [1.262, 0.0, 0.0015])
    true = full_pose(mech, [1.24 + 2e-5, 0.002 - 2e-5, -0.001 + 1e-5])
    after = joint_move(mech, true, start, end)
    act = [mech.joint_index(a) for a in mech.actuator_names]
    d = joint_displacements
    want = (d(mech, true) + d(mech, end) - d(mech, start))[act]
    # redundant actuators (5 for 3 coordinates): the increments are consistent only to
    # second order, the 2e-5 rad error times the 0.022 m move: below 4.4e-7 m
    assert np.abs(d(mech, after)[act] - want).max() < 2e-5 * 0.022
    # to first order the error of the start is carried to the end in the coordinates
    delta = independent(mech, after) - independent(mech, end)
    assert np.allclose(delta, independent(mech, true) - independent(mech, start), rtol=0,
                       atol=1e-7)


# --------------------------------------------------------------------------- the cycles


def test_tiny_noise_and_the_ideal_machine_reach_the_reachable_pose_in_one_cycle():
    case, alignment, (nominal, measured, target) = example()
    sim = simulate_alignment(case, alignment, nominal, measured, target,
                             SimulateOptions(cycles=3, noise=TINY, tracking="ideal"))
    first = sim.cycles[0]
    assert first.moved and first.motion["planner"] == "toppra"
    assert np.allclose(first.after_q6, alignment.reach.q6, rtol=0, atol=TOL_ROUNDOFF)
    # the deviation left is the floor: what the machine cannot correct
    assert np.allclose(first.true_after, sim.floor, rtol=0, atol=TOL_ROUNDOFF)
    assert sim.converged and len(sim.cycles) == 2 and not sim.cycles[1].moved
    assert "within the tolerance" in sim.stop and sim.within_tolerance


def test_tiny_noise_on_a_6dof_layout_reaches_the_target(tmp_path):
    mech = preset("3ppps")
    write_points(tmp_path / "measured.csv", NAMES, points_at(full_pose(mech, MACHINES["3ppps"])),
                 sigma=5e-5)
    target6 = np.array([0.0, 0.0, 1.22, 0.001, 0.0, 0.0])
    case = load_case(case_3ppps(tmp_path, target6))
    alignment = align_case(case, tmp_path / "measured.csv", tmp_path)
    sets = read_inputs(case, tmp_path / "measured.csv", tmp_path)
    sim = simulate_alignment(case, alignment, *sets,
                             SimulateOptions(cycles=2, noise=TINY, plan=False))
    assert sim.tracking == "ideal" and "--no-plan" in sim.tracking_reason
    assert np.allclose(sim.cycles[0].after_q6, target6, rtol=0, atol=TOL_ROUNDOFF)
    assert sim.floor.max() < TOL_ROUNDOFF


def test_the_error_after_each_move_is_the_fit_covariance():
    """Ideal machine: q_after − q_reach = −(fit error), so its χ² in C_q is χ²(3) per cycle.

    200 cycles from one seed (outlier rejection off, so that every fit uses every
    point). The mean of 200 χ²(3) draws has a standard deviation of sqrt(6 / 200);
    5 of them bound it; no single draw may pass the 1 − 1e-6 quantile.
    """
    case, alignment, (nominal, measured, target) = example()
    case = with_align(case, outlier_sigma=1e6)
    sim = simulate_alignment(case, alignment, nominal, measured, target,
                             SimulateOptions(cycles=200, all_cycles=True, plan=False))
    mech = case.mechanism
    assert len(sim.cycles) == 200 and all(c.moved for c in sim.cycles)
    # the covariance of a fit of exact points at the reachable pose, with the same sigma
    names = sim.measured_names
    exact = points_at(alignment.reach.q6, np.array([nominal.xyz[nominal.names.index(n)]
                                                     for n in names]))
    ref = align_points(mech, case.limits, case.config.align, nominal,
                       PointSet(names=names, xyz=exact, sigma=sim.noise), target)
    C = ref.machine.covariance_q
    q_reach = independent(mech, alignment.reach.q6)
    err = np.array([independent(mech, c.after_q6) - q_reach for c in sim.cycles])
    stat = np.einsum("ki,ij,kj->k", err, np.linalg.inv(C), err)
    dof = mech.coordinates.dimension
    assert abs(stat.mean() - dof) < 5 * np.sqrt(2 * dof / stat.size)
    assert stat.max() < chi2.ppf(1 - 1e-6, dof)
    # and each cycle's own fit error (before its move) has the same law
    fit = np.array([c.fit_chi2 for c in sim.cycles])
    assert abs(fit.mean() - dof) < 5 * np.sqrt(2 * dof / fit.size)
    # the RMS point deviation a move leaves is the noise level the report gives: a cycle's
    # mean square over the points is a quadratic form in the 3 coordinates' errors, relative
    # spread ~ sqrt(2 / 3); over 200 cycles sqrt(2 / 3 / 200) = 0.058, its root 0.029:
    # 5 of them make 0.15
    ms = np.mean([np.nanmean(c.true_after ** 2) for c in sim.cycles])
    floor_ms = np.nanmean(sim.floor ** 2)
    assert np.sqrt(ms) == pytest.approx(np.hypot(sim.noise_level, np.sqrt(floor_ms)), rel=0.15)


def test_the_same_seed_gives_the_same_run_and_another_seed_another():
    case, alignment, sets = example()

    def once(seed):
        opts = SimulateOptions(cycles=4, seed=seed, all_cycles=True, plan=False)
        return simulate_alignment(case, alignment, *sets, opts).csv_text()

    assert once(3) == once(3)
    assert once(3) != once(4)


# --------------------------------------------------------------------------- command line


@pytest.mark.skipif(not HAS_MUJOCO, reason="MuJoCo is not installed")
def test_cli_example_with_mujoco_tracking(tmp_path, capsys):
    """wang2023 in MuJoCo: the move ends where the plan does, within verify's accuracy."""
    out = tmp_path / "o"
    code, stdout, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                            EXAMPLE / "measured.csv", "--out", out, "--simulate", "3")
    assert code == 0, err
    report = json.loads((out / "simulate.json").read_text())
    assert report["tracking"] == "mujoco" and "verify" in report["tracking_reason"]
    assert {"version", "config", "format", "files", "settings"} <= set(report)
    assert report["config"]["align"]["tolerance"] == 5e-4
    first = report["cycles"][0]
    assert first["tracking"] == "mujoco" and first["moved"] == 1
    track = first["tracking_errors"]
    assert track["accuracy"] == "within"
    assert track["position_max"] <= DESIGN_POSITION_ACCURACY
    assert track["angle_max"] <= DESIGN_ANGLE_ACCURACY
    assert track["points_max"] <= DESIGN_POSITION_ACCURACY
    # the same seed on the ideal machine: the same measurement and plan, so the two final
    # poses differ by the simulated tracking of the move alone
    code, _, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                       EXAMPLE / "measured.csv", "--out", tmp_path / "i", "--simulate", "3",
                       "--tracking", "ideal", "--no-plots")
    assert code == 0, err
    ideal = json.loads((tmp_path / "i" / "simulate.json").read_text())["cycles"][0]
    assert ideal["tracking"] == "ideal"
    assert ideal["measured_max_before"] == first["measured_max_before"]
    gap = max(abs(a["true_after"] - b["true_after"])
              for a, b in zip(first["points"], ideal["points"], strict=True))
    assert gap <= track["points_max"] * (1 + 1e-6) + 1e-12
    # the outputs
    rows = read_csv(out / "simulate.csv")
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == report["cycles_run"]
    assert (out / "convergence.png").is_file() and (out / "align.json").is_file()
    assert report["converged"] is True and report["within_tolerance"] is True
    assert "stopped: cycle 2: the measured deviation" in stdout
    assert "cycle 1/3: measured" in err and "tracking: mujoco" in stdout


def test_cli_ideal_run_is_reproducible_and_runs_all_cycles(tmp_path, capsys):
    args = ["align", EXAMPLE / "case.toml", "--measured", EXAMPLE / "measured.csv",
            "--simulate", "3", "--all-cycles", "--no-plan", "--no-plots", "--seed", "7"]
    assert run(capsys, *args, "--out", tmp_path / "a")[0] == 0
    assert run(capsys, *args, "--out", tmp_path / "b")[0] == 0
    text = (tmp_path / "a" / "simulate.csv").read_text()
    assert text == (tmp_path / "b" / "simulate.csv").read_text()
    rows = read_csv(tmp_path / "a" / "simulate.csv")
    assert [r["moved"] for r in rows] == ["1", "1", "1"]
    report = json.loads((tmp_path / "a" / "simulate.json").read_text())
    assert report["settings"]["seed"] == 7 and report["tracking"] == "ideal"
    assert report["stop"] == "ran all 3 cycles"


def test_cli_floor_beyond_the_tolerance_exits_3(tmp_path, capsys):
    """wang2023 cannot move x: 2 mm off in x stays 2 mm off, cycle after cycle."""
    case = x_off_case(tmp_path)
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plan", "--simulate", "3")
    assert code == 3 and "simulate:" in err and "cannot correct" in err
    report = json.loads((tmp_path / "o" / "simulate.json").read_text())
    floor = report["floor"]["max"]
    assert floor == pytest.approx(2.0e-3, rel=0.05)
    assert report["cycles_run"] == 3 and report["within_tolerance"] is False
    for c in report["cycles"]:
        # never below what the machine cannot correct, less the noise a move leaves
        assert abs(c["true_max_after"] - floor) < 10 * report["noise_level"]
    assert (tmp_path / "o" / "convergence.png").is_file()


def test_cli_noise_above_the_tolerance_exits_3(tmp_path, capsys):
    """A 3 mm tracker cannot align to 0.5 mm: the deviation a move leaves is the noise."""
    code, _, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                       EXAMPLE / "measured.csv", "--out", tmp_path / "o", "--simulate", "1",
                       "--noise", "3e-3", "--no-plan", "--no-plots")
    assert code == 3 and "infeasible: simulate:" in err and "measurement noise" in err
    report = json.loads((tmp_path / "o" / "simulate.json").read_text())
    assert report["noise_level"] > report["tolerance"] and report["within_tolerance"] is False
    assert report["cycles"][0]["true_max_after"] > report["tolerance"]


@pytest.mark.parametrize(("args", "message"), [
    (["--simulate", "0"], "--simulate: '0'; expected a whole number >= 1"),
    (["--simulate", "-2"], "--simulate: '-2'"),
    (["--simulate", "abc"], "--simulate: 'abc'"),
    (["--simulate", "1.5"], "--simulate: '1.5'"),
    (["--simulate", "2", "--seed", "x"], "--seed: 'x'; expected a whole number >= 0"),
    (["--simulate", "2", "--noise=-1e-5"], "--noise: -1e-05"),
    (["--simulate", "2", "--noise", "nan"], "--noise: nan"),
    (["--simulate", "2", "--noise", "25um"], "--noise: '25um'; expected the tracker's"),
    (["--seed", "3"], "--seed: only with --simulate N"),
    (["--simulate", "2", "--no-plan", "--tracking", "mujoco"], "--tracking mujoco: no motion"),
])
def test_cli_bad_simulate_options_exit_2(tmp_path, capsys, args, message):
    code, _, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                       EXAMPLE / "measured.csv", "--out", tmp_path / "o", *args)
    assert code == 2 and message in err, err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_convergence_png_says_where_values_below_its_floor_are_drawn(tmp_path):
    """A reachable target's floor is round-off (7e-15 mm): it was drawn at 5e-7 mm and
    labelled 7.33e-15 mm."""
    from studies.plots_align import plot_convergence

    q6 = full_pose(preset("3ppps"), MACHINES["3ppps"])
    write_points(tmp_path / "measured.csv", NAMES, points_at(q6), sigma=5e-5)
    case = load_case(case_3ppps(tmp_path, [0.0, 0.0, 1.22, 0.001, 0.0, 0.0]))
    alignment = align_case(case, tmp_path / "measured.csv", tmp_path)
    nominal, measured, target = read_inputs(case, tmp_path / "measured.csv", tmp_path)
    sim = simulate_alignment(case, alignment, nominal, measured, target,
                             SimulateOptions(cycles=2, tracking="ideal", plan=False))
    fig = plot_convergence(tmp_path / "c.png", sim)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    floor = next(t for t in labels if t.startswith("floor:"))
    assert "drawn at 5e-07 mm" in floor
    assert any(t.startswith("values below 5e-07 mm drawn at 5e-07 mm") for t in labels)
