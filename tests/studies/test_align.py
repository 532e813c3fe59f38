"""posture-align align: the fit on the machine, the reachable pose, align.json (MODEL.md §9)."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.stats import chi2

from dynamics.limits import Limits
from dynamics.presets import preset
from posture_align.errors import InfeasibleError
from studies.alignment import AlignStatus, align_points
from studies.config import AlignConfig
from tests._helpers import run, write
from verification.machine_fit import (
    fit_on_machine,
    full_pose,
    pose_jacobian,
    reachable_pose,
)
from verification.outliers import fit_with_outliers
from verification.tracker import PointSet, matrix_from_euler

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "studies" / "examples" / "align"
POSE = ("x", "y", "z", "alpha", "beta", "gamma")
SIGMA = 5e-5
#: Eight tooling balls on a 4 x 2 m panel, platform frame, m (not coplanar).
NOMINAL = np.array([
    [2.0, -0.9, 0.05], [0.0, -0.95, 0.06], [-2.0, -0.9, 0.05], [-2.0, 0.9, 0.05],
    [0.0, 0.95, 0.06], [2.0, 0.9, 0.05], [1.0, 0.0, 0.15], [-1.0, 0.1, 0.12],
])
NAMES = tuple(f"P{k + 1}" for k in range(len(NOMINAL)))
#: Poses on each machine, in its independent coordinates.
MACHINES = {
    "wang2023": np.array([1.25, 0.004, -0.002]),
    "3ppps": np.array([0.01, -0.02, 1.21, 0.003, 0.002, -0.004]),
}
#: Two least-squares solutions of the same smooth problem agree to far below
#: a micrometre (both stop at ~1e-14 relative; 1e-9 m, 1e-9 rad is 1 nm on a 1 m lever).
TOL_SAME = 1e-9


def points_at(q6, nominal=NOMINAL):
    """P + R p_k, computed here from the six coordinates (MODEL.md §8)."""
    q6 = np.asarray(q6, dtype=float)
    return q6[:3] + nominal @ matrix_from_euler(q6[3:]).T


def point_set(xyz, names=NAMES, sigma=None):
    return PointSet(names=tuple(names), xyz=np.asarray(xyz, dtype=float), sigma=sigma)


# --------------------------------------------------------------------------- library


@pytest.mark.parametrize("name", sorted(MACHINES))
def test_pose_jacobian_matches_finite_differences(name):
    mech = preset(name)
    q = MACHINES[name]
    A = pose_jacobian(mech, full_pose(mech, q))
    h = 1e-6
    fd = np.column_stack([
        (full_pose(mech, q + h * e) - full_pose(mech, q - h * e)) / (2 * h)
        for e in np.eye(q.size)
    ])
    assert np.abs(A - fd).max() < 1e-8  # central differences: O(h²) ≈ 1e-12, rounding 1e-10


@pytest.mark.parametrize("name", sorted(MACHINES))
def test_machine_fit_recovers_the_pose_within_its_covariance(name):
    """Σ over seeded draws of (q̂ − q)ᵀ C_q⁻¹ (q̂ − q) is χ² with draws · dimension degrees."""
    mech = preset(name)
    q_true = MACHINES[name]
    exact = points_at(full_pose(mech, q_true))
    rng = np.random.default_rng(14)
    draws, total = 30, 0.0
    for _ in range(draws):
        measured = exact + rng.normal(0.0, SIGMA, exact.shape)
        free = fit_with_outliers(NOMINAL, measured, sigma_default=SIGMA)
        fit = fit_on_machine(mech, NOMINAL, measured, np.full(len(NOMINAL), SIGMA), free.q6)
        dq = fit.q - q_true
        total += float(dq @ np.linalg.solve(fit.covariance_q, dq))
        # on the machine: the dependent coordinates satisfy the closure
        assert np.abs(mech.closure.residual(fit.q6[None])).max(initial=0.0) < 1e-12
    dof = draws * q_true.size
    assert chi2.ppf(0.001, dof) < total < chi2.ppf(0.999, dof)


def test_outliers_are_found_and_only_them():
    mech = preset("3ppps")
    exact = points_at(full_pose(mech, MACHINES["3ppps"]))
    rng = np.random.default_rng(3)
    measured = exact + rng.normal(0.0, SIGMA, exact.shape)
    measured[2] += [0.0, 0.0, 2e-3]
    measured[6] += [1.5e-3, 0.0, 0.0]
    cfg = AlignConfig(sigma=SIGMA, target_pose=dict(zip(POSE, MACHINES["3ppps"], strict=True)))
    result = align_points(mech, Limits.defaults(mech), cfg, point_set(NOMINAL),
                          point_set(measured), None)
    assert sorted(d.name for d in result.free.dropped) == ["P3", "P7"]
    report = result.as_dict()
    assert [o["point"] for o in report["outliers"]] == [d.name for d in result.free.dropped]
    assert {p["point"] for p in report["points"] if p["outlier"]} == {"P3", "P7"}


@pytest.mark.parametrize("name", sorted(MACHINES))
def test_reachable_pose_is_the_independent_least_squares(name):
    """Off-machine target points; no stroke active: the plain least squares over q."""
    mech = preset(name)
    q = MACHINES[name]
    target6 = full_pose(mech, q) + np.array([1e-3, -2e-3, 4e-3, 1e-3, -5e-4, 2e-3])
    target = points_at(target6)
    reach = reachable_pose(mech, Limits.defaults(mech).stroke, NOMINAL, target, target6)
    assert reach.excess == () and reach.active == ()

    def residual(x):
        return (points_at(mech.coordinates.full(x[None], mech.closure)[0]) - target).ravel()

    ref = least_squares(residual, q, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert np.abs(reach.q - ref).max() < TOL_SAME
    # the predicted deviation is the geometry: ‖P + R p_k − m*_k‖ at the reachable pose
    after = np.linalg.norm(points_at(reach.q6) - target, axis=1)
    assert np.allclose(np.linalg.norm(reach.deviation, axis=1), after, rtol=0, atol=1e-12)


def test_alignment_deviation_is_the_geometry():
    mech = preset("wang2023")
    rng = np.random.default_rng(5)
    measured = points_at(full_pose(mech, MACHINES["wang2023"])) + rng.normal(0, SIGMA, (8, 3))
    target = points_at(full_pose(mech, [1.27, 0.0, 0.001]) + [2e-4, 0, 0, 0, 0, 1e-4])
    result = align_points(mech, Limits.defaults(mech), AlignConfig(sigma=SIGMA),
                          point_set(NOMINAL), point_set(measured), point_set(target))
    before = np.linalg.norm(points_at(result.machine.q6) - target, axis=1)
    after = np.linalg.norm(points_at(result.reach.q6) - target, axis=1)
    assert np.allclose(result.deviation_before, before, rtol=0, atol=1e-12)
    assert np.allclose(result.deviation_after, after, rtol=0, atol=1e-12)
    assert result.status is AlignStatus.WITHIN  # 0.2 mm in x, 0.1 mrad in gamma: < 0.5 mm


def test_stroke_limited_target_stays_within_strokes_and_names_the_joints():
    mech = preset("3ppps")
    lim = Limits.defaults(mech)
    target6 = np.array([0.0, 0.0, 1.55, 0.0, 0.01, 0.0])  # every rod ≈ 0.05 m beyond 1.3 m
    reach = reachable_pose(mech, lim.stroke, NOMINAL, points_at(target6), target6)
    assert {x.joint for x in reach.excess} == {"Az", "Bz", "Cz"}
    lo, hi = lim.stroke.T
    assert np.all(reach.d <= hi + 1e-9) and np.all(reach.d >= lo - 1e-9)  # STROKE_TOLERANCE
    assert set(reach.active) >= {"Az", "Bz", "Cz"}
    cfg = AlignConfig(sigma=SIGMA, target_pose=dict(zip(POSE, target6, strict=True)))
    exact = points_at(full_pose(mech, MACHINES["3ppps"]))
    result = align_points(mech, lim, cfg, point_set(NOMINAL), point_set(exact), None)
    assert result.status is AlignStatus.STROKE
    with pytest.raises(InfeasibleError, match=r"joint [ABC]z would need d = .* mm beyond"):
        result.require_within_tolerance()


# --------------------------------------------------------------------------- the command


def write_points(path, names, xyz, sigma=None):
    lines = ["point,x,y,z" + (",sigma" if sigma is not None else "")]
    for k, n in enumerate(names):
        row = n + "," + ",".join(repr(float(v)) for v in xyz[k])
        lines.append(row + (f",{sigma!r}" if sigma is not None else ""))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def case_3ppps(tmp_path, target6, tolerance=5e-4):
    shutil.copy(ROOT / "studies" / "examples" / "3ppps.toml", tmp_path / "machine.toml")
    text = (tmp_path / "machine.toml").read_text()
    text = text[: text.index("[trajectory]")]
    pose = ", ".join(f"{n} = {float(v)!r}" for n, v in zip(POSE, target6, strict=True))
    text += (f'\n[align]\nnominal = "nominal.csv"\ntarget_pose = {{ {pose} }}\n'
             f"sigma = {SIGMA!r}\ntolerance = {tolerance!r}\n")
    write_points(tmp_path / "nominal.csv", NAMES, NOMINAL)
    return write(tmp_path, text)


def test_cli_example_writes_align_json_and_the_motion(tmp_path, capsys):
    out = tmp_path / "o"
    code, stdout, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                            EXAMPLE / "measured.csv", "--out", out)
    assert code == 0, err
    report = json.loads((out / "align.json").read_text())
    assert {"version", "config", "measured_pose_free", "measured_pose", "target_pose",
            "reachable_pose", "outliers", "rms_fit", "covariance", "points",
            "within_tolerance"} <= set(report)
    for key in ("measured_pose_free", "measured_pose", "target_pose", "reachable_pose"):
        assert list(report[key]) == list(POSE)
    assert np.array(report["covariance"]).shape == (6, 6)
    assert report["config"]["align"]["tolerance"] == 5e-4 and report["format"] == 1
    assert [o["point"] for o in report["outliers"]] == ["TB5"]
    assert {"point", "residual", "deviation_before", "deviation_after"} <= set(report["points"][0])
    assert report["within_tolerance"] is True
    assert "TB9" in stdout and "within tolerance" in stdout
    for name in ("trajectory.csv", "forces.csv", "summary.json", "points.png"):
        assert (out / name).is_file()
    check_motion_ends(out, report)


def check_motion_ends(out, report):
    """The motion's first and last poses are its start (the measured pose, or the nearest within
    the strokes when the noise puts it past a stop) and the reachable pose."""
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    cols = [header.index(n) for n in POSE]
    first, last = data[0, cols], data[-1, cols]
    # the planner's spline passes through its knots to rounding; dependent ones from the closure
    assert np.allclose(first, [report["start_pose"][n] for n in POSE], rtol=0, atol=1e-9)
    assert np.allclose(last, [report["reachable_pose"][n] for n in POSE], rtol=0, atol=1e-9)
    assert json.loads((out / "summary.json").read_text())["duration"] == pytest.approx(
        data[-1, header.index("t")])


@pytest.mark.parametrize("method", ["toppra", "ocp"])
def test_cli_3ppps_motion_from_measured_to_reachable(tmp_path, capsys, method):
    measured = points_at(full_pose(preset("3ppps"), MACHINES["3ppps"]))
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.22, 0.001, 0.0, 0.0])
    case.write_text(case.read_text() + f'\n[plan]\nmethod = "{method}"\nnodes = 30\ngrid = 60\n')
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                            "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["motion"]["planner"] == method and report["motion"]["status"] == "ok"
    check_motion_ends(tmp_path / "o", report)


def test_cli_3ppps_within_tolerance_and_stroke_limited(tmp_path, capsys):
    measured = points_at(full_pose(preset("3ppps"), MACHINES["3ppps"]))
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    target6 = [0.0, 0.0, 1.22, 0.001, 0.0, 0.0]
    case = case_3ppps(tmp_path, target6)
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "a", "--no-plan", "--no-plots")
    assert code == 0, err
    report = json.loads((tmp_path / "a" / "align.json").read_text())
    assert np.allclose([report["reachable_pose"][n] for n in POSE], target6, atol=TOL_SAME)
    assert max(p["deviation_after"] for p in report["points"]) < 1e-9
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.55, 0.0, 0.0, 0.0])
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "b", "--no-plan", "--no-plots")
    assert code == 3
    assert "infeasible:" in err and "joint Az would need d = 1.35 m" in err
    report = json.loads((tmp_path / "b" / "align.json").read_text())
    assert report["within_tolerance"] is False and set(report["active_strokes"]) >= {"Az"}


def x_off_case(tmp_path):
    """The example case with a target pose 2 mm off in x, which wang2023 cannot move alone."""
    for name in ("case.toml", "nominal.csv", "measured.csv"):
        shutil.copy(EXAMPLE / name, tmp_path / name)
    text = (tmp_path / "case.toml").read_text().replace(
        'target = "target.csv"',
        "target_pose = { x = -2.2026, y = 1.025, z = 1.262, alpha = 0.0, beta = 0.0015, "
        "gamma = 0.0 }")
    return write(tmp_path, text)


def test_cli_beyond_the_mobility_exits_3(tmp_path, capsys):
    """wang2023 cannot move x on its own: a target 2 mm off in x stays 2 mm off."""
    case = x_off_case(tmp_path)
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plan", "--no-plots")
    assert code == 3 and "cannot correct it" in err
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["within_tolerance"] is False and report["active_strokes"] == []
    assert report["max_deviation_after"] == pytest.approx(2.0e-3, rel=0.05)


def bad_case(tmp_path, measured_text, nominal_names=NAMES, nominal=NOMINAL):
    case = write(tmp_path, '[align]\nnominal = "nominal.csv"\ntarget = "target.csv"\n')
    write_points(tmp_path / "nominal.csv", nominal_names, nominal)
    target = points_at(full_pose(preset("wang2023"), MACHINES["wang2023"]), nominal)
    write_points(tmp_path / "target.csv", nominal_names, target)
    (tmp_path / "measured.csv").write_text(measured_text, encoding="utf-8")
    return case


@pytest.mark.parametrize(("measured", "message"), [
    ("point,x,y,z\nP1,0,0,1\nP2,1,0,1\nQ3,0,1,1\n", "2 points in common (P1, P2)"),
    ("point,x,y,z\nP1,0,0,1\nP2,1,0,1\nP3,abc,1,1\n", "line 4, column 'x' = 'abc'"),
    ("point,x,y,z\nP1,0,0,1\nP2,1,0,1\nP1,0,1,1\n", "point 'P1' is on lines 2 and 4"),
])
def test_cli_bad_measured_file_exits_2(tmp_path, capsys, measured, message):
    case = bad_case(tmp_path, measured)
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plan")
    assert code == 2
    assert message in err and "measured.csv" in err


def test_cli_collinear_points_exit_2(tmp_path, capsys):
    line = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    case = bad_case(tmp_path, "point,x,y,z\nP1,0,0,1\nP2,1,0,1\nP3,2,0,1\n",
                    nominal_names=("P1", "P2", "P3"), nominal=line)
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plan")
    assert code == 2 and "collinear" in err and "P1, P2, P3" in err


def test_cli_missing_keys_exit_2(tmp_path, capsys):
    (tmp_path / "m.csv").write_text("point,x,y,z\nP1,0,0,1\n", encoding="utf-8")
    case = write(tmp_path, "[align]\ntolerance = 1e-3\n")
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "m.csv", "--no-plan",
                       "--out", tmp_path / "o")
    assert code == 2 and "align.nominal: required" in err
    case = write(tmp_path, '[align]\nnominal = "n.csv"\ntarget_pose = { z = 1.2, x = 0.0 }\n')
    write_points(tmp_path / "n.csv", NAMES, NOMINAL)
    write_points(tmp_path / "m.csv", NAMES, points_at(full_pose(preset("wang2023"),
                                                                MACHINES["wang2023"])))
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "m.csv", "--no-plan",
                       "--out", tmp_path / "o")
    assert code == 2 and "align.target_pose" in err and "z alpha beta" in err


def test_cli_bad_out_exits_2_before_computing(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder", encoding="utf-8")
    code, _, err = run(capsys, "align", EXAMPLE / "case.toml", "--measured",
                       EXAMPLE / "measured.csv", "--out", tmp_path / "file")
    assert code == 2 and "file" in err


def test_cli_measured_pose_beyond_a_stroke_writes_align_json_and_exits_2(tmp_path, capsys):
    measured = points_at(full_pose(preset("3ppps"), [0.0, 0.0, 1.52, 0.0, 0.0, 0.0]))
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.22, 0.001, 0.0, 0.0])
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                            "--out", tmp_path / "o", "--no-plots")
    assert code == 2 and "joint Az at d = 1.32 m, 20 mm beyond" in err
    # the platform 0.3 m up lifts all three z axes alike: each is named, not only the first
    assert "also beyond its stroke: Bz Cz" in err
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["motion"]["status"].startswith("not planned")
    assert report["motion"]["status"].endswith("also beyond its stroke: Bz Cz")
    # the verdict is not the prediction of a move that cannot start (it said "within")
    assert report["within_tolerance"] is False
    assert report["status"].startswith("not alignable from this measurement")
    assert report["message"].startswith("the measured pose puts joint Az at d = 1.32 m")
    assert "not alignable from this measurement" in stdout and "were it made" in stdout
    # without a plan it is the alignment's own verdict: exit 3, naming the joint
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o2", "--no-plots", "--no-plan")
    assert code == 3 and "the measured pose puts joint Az at d = 1.32 m" in err
    assert not (tmp_path / "o" / "trajectory.csv").exists()


@pytest.mark.parametrize(
    ("factor", "guess"),
    [(1000.0, "measured.csv in mm?"), (1e-3, "nominal.csv in mm?"), (3.0, "another part?")],
)
def test_points_in_other_units_are_refused_before_any_fit(tmp_path, capsys, factor, guess):
    measured = points_at(full_pose(preset("3ppps"), [0.0, 0.0, 1.22, 0.0, 0.0, 0.0])) * factor
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.22, 0.001, 0.0, 0.0])
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plots")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"lie {factor:.4g} times as far apart as those of nominal.csv" in err
    assert guess in err and not (tmp_path / "o").exists()


def test_no_point_in_common_names_the_measured_files_points(tmp_path, capsys):
    measured = points_at(full_pose(preset("3ppps"), [0.0, 0.0, 1.22, 0.0, 0.0, 0.0]))
    write_points(tmp_path / "measured.csv", tuple(f"Q{k + 1}" for k in range(len(NAMES))),
                 measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.22, 0.001, 0.0, 0.0])
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plots")
    assert code == 2 and "0 points in common (none);" in err
    assert "measured.csv has Q1, Q2, Q3, Q4, Q5, Q6, Q7, Q8; expected at least 3" in err


def test_points_png_names_the_outlier_and_the_floor_its_small_bars_are_drawn_at(tmp_path):
    from studies.alignment import align_case
    from studies.entry import load_case
    from studies.plots_align import plot_points

    case = load_case(EXAMPLE / "case.toml")
    alignment = align_case(case, EXAMPLE / "measured.csv", EXAMPLE)
    fig = plot_points(tmp_path / "points.png", alignment)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert "TB5 (outlier)" in labels and "TB1" in labels  # TB5 is the example's outlier
    hatched = [b.get_x() for b in ax.patches if b.get_hatch()]
    assert len(hatched) == 2  # its two bars
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("values below 0.0005 mm drawn here") for t in legend)
    assert (tmp_path / "points.png").is_file()


def test_a_machine_parked_on_an_end_stop_is_not_refused_for_the_trackers_noise():
    """Az sits exactly on its upper stroke bound; noise puts the fitted d µm past it about half
    the time. Only an excess beyond 3 fitted σ of d is 'not alignable' (40 draws: none)."""
    import dataclasses

    from verification.machine_fit import joint_displacements

    mech = preset("3ppps")
    q = MACHINES["3ppps"]
    q6 = full_pose(mech, q)
    lim = Limits.defaults(mech)
    d = joint_displacements(mech, q6)
    stroke = np.array(lim.stroke, float)
    j = mech.joint_names.index("Az")
    stroke[j, 1] = d[j]
    lim = dataclasses.replace(lim, stroke=stroke)
    cfg = AlignConfig(sigma=SIGMA, target_pose=dict(zip(POSE, q, strict=True)), tolerance=5e-4)
    rng = np.random.default_rng(1)
    past = 0
    for _ in range(40):
        measured = points_at(q6) + rng.normal(0.0, SIGMA, (len(NOMINAL), 3))
        a = align_points(mech, lim, cfg, point_set(NOMINAL), point_set(measured), None)
        assert a.status is AlignStatus.WITHIN, a.message()
        past += a.measured_d[j] > stroke[j, 1]
        assert a.measured_d[j] - stroke[j, 1] < 3.0 * a.measured_d_sigma[j]
    assert 5 < past < 35  # the noise did put it past the bound, often


def parked_on_az(seed=1):
    """3ppps with Az's upper stroke bound at its d, and a noisy measurement that puts the fitted
    d past it: the machine, the limits, the true pose and the measured points."""
    import dataclasses

    from verification.machine_fit import joint_displacements

    mech = preset("3ppps")
    q6 = full_pose(mech, MACHINES["3ppps"])
    lim = Limits.defaults(mech)
    stroke = np.array(lim.stroke, float)
    j = mech.joint_names.index("Az")
    stroke[j, 1] = joint_displacements(mech, q6)[j]
    cfg = AlignConfig(sigma=SIGMA, target_pose=dict(zip(POSE, MACHINES["3ppps"], strict=True)),
                      tolerance=5e-4)
    rng = np.random.default_rng(seed)
    while True:  # a draw that puts it past the bound (about half of them do)
        measured = points_at(q6) + rng.normal(0.0, SIGMA, (len(NOMINAL), 3))
        a = align_points(mech, dataclasses.replace(lim, stroke=stroke), cfg, point_set(NOMINAL),
                         point_set(measured), None)
        if a.measured_d[j] > stroke[j, 1] + 1e-7:
            return mech, a, stroke, j, measured


@pytest.mark.filterwarnings("ignore:delta_grad == 0.0")  # trust-constr's quasi-Newton, benign
def test_a_start_past_its_stop_within_the_noise_is_the_nearest_pose_within_the_strokes():
    """A second solver (trust-constr on the objective written here) finds the same pose."""
    from scipy.optimize import NonlinearConstraint, minimize

    from verification.machine_fit import INSIDE_MARGIN, independent, joint_displacements

    mech, a, stroke, j, _ = parked_on_az()
    assert a.status is AlignStatus.WITHIN and not a.start_beyond
    d = joint_displacements(mech, a.start_q6)
    assert np.array_equal(d, a.start_d)
    assert np.all(d <= stroke[:, 1] + 1e-12) and np.all(d >= stroke[:, 0] - 1e-12)
    assert stroke[j, 1] - d[j] == pytest.approx(INSIDE_MARGIN, abs=2e-9)  # on its (inner) stop
    assert any("nearest pose within the strokes" in n for n in a.notes)
    p0 = points_at(a.machine.q6)

    def cost(q):
        return 1e8 * float(np.sum((points_at(full_pose(mech, q)) - p0) ** 2))

    bound = NonlinearConstraint(
        lambda q: joint_displacements(mech, full_pose(mech, q))[j], -np.inf,
        stroke[j, 1] - INSIDE_MARGIN)
    other = minimize(cost, independent(mech, a.machine.q6), method="trust-constr",
                     constraints=[bound], options={"xtol": 1e-14, "gtol": 1e-14,
                                                   "maxiter": 2000})
    assert other.constr_violation <= 1e-12
    # trust-constr on finite-difference gradients stops within ~1e-8 of the optimum; the
    # pose found here is as close to the measured points, or closer
    assert np.abs(full_pose(mech, other.x) - a.start_q6).max() < 1e-7
    assert cost(independent(mech, a.start_q6)) <= cost(other.x) * (1 + 1e-9)
    # the move is the noise's size: µm, not mm
    moved = np.linalg.norm(points_at(a.start_q6) - p0, axis=1).max()
    assert 0.0 < moved < 3.0 * a.measured_d_sigma[j] * 10


def test_cli_plans_from_the_stop_when_the_noise_puts_the_measured_pose_past_it(tmp_path, capsys):
    """It said 'within tolerance' and then refused to plan the move (exit 2)."""
    mech, a, stroke, j, measured = parked_on_az()
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    target6 = [0.0, 0.0, 1.20, 0.001, 0.0, 0.0]
    case = case_3ppps(tmp_path, target6)
    case.write_text(case.read_text() + f"\n[limits]\nstroke.Az = [{float(stroke[j, 0])!r}, "
                    f"{float(stroke[j, 1])!r}]\n[plan]\ngrid = 60\n")
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                            "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["within_tolerance"] is True and report["motion"]["status"] == "ok"
    az = report["joints"][j]
    assert az["measured"] > stroke[j, 1] and az["start"] <= stroke[j, 1]
    assert "within 3 fitted sigma of d" in stdout and "nearest pose within the strokes" in stdout
    check_motion_ends(tmp_path / "o", report)


def test_point_uncertainty_is_the_spread_of_the_fitted_points_over_noisy_draws():
    """√tr(J_k C J_kᵀ) against the empirical RMS distance of the fitted points from the true
    ones over 400 seeded draws (a Monte Carlo: another path than the covariance)."""
    from verification.machine_fit import fit_on_machine
    from verification.tracker import point_uncertainty

    mech = preset("3ppps")
    q6 = full_pose(mech, MACHINES["3ppps"])
    exact = points_at(q6)
    rng = np.random.default_rng(31)
    far = np.array([[0.0, 0.0, 0.0], [3.0, 2.0, 0.1]])  # an unmeasured point far off the panel
    errors, predicted = [], None
    for _ in range(400):
        measured = exact + rng.normal(0.0, SIGMA, exact.shape)
        free = fit_with_outliers(NOMINAL, measured, sigma_default=SIGMA, outlier_sigma=50.0)
        fit = fit_on_machine(mech, NOMINAL, measured, free.sigma, free.q6)
        errors.append(points_at(fit.q6, far) - points_at(q6, far))
        if predicted is None:
            predicted = point_uncertainty(fit.q6, fit.covariance, far)
    rms = np.sqrt(np.mean(np.sum(np.array(errors) ** 2, axis=2), axis=0))
    # 400 draws: the RMS of a 3-D error is within about 5 % of its expectation
    np.testing.assert_allclose(rms, predicted, rtol=0.12)


def test_three_points_nearly_on_a_line_are_flagged_as_unable_to_tell_the_verdict(tmp_path,
                                                                               capsys):
    """Three points along one edge of the panel (5 cm sag over 4 m): the pose about that edge
    is uncertain by more than the tolerance. It said 'within tolerance' and nothing else."""
    mech = preset("3ppps")
    q6 = full_pose(mech, MACHINES["3ppps"])
    edge = [0, 1, 2]
    rng = np.random.default_rng(3)
    measured = points_at(q6)[edge] + rng.normal(0.0, SIGMA, (3, 3))
    write_points(tmp_path / "measured.csv", [NAMES[k] for k in edge], measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, MACHINES["3ppps"])
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                            "--out", tmp_path / "o", "--no-plots", "--no-plan")
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["uncertainty_within_tolerance"] is False
    assert 3 * report["max_uncertainty"] > report["tolerance"]
    assert "the fit uses 3 of 3 points" in stdout and "cannot be trusted" in stdout
    assert "but the measured pose is uncertain by up to" in stdout
    # eight points spread over the panel: no such note
    write_points(tmp_path / "all.csv", NAMES, points_at(q6) + rng.normal(0, SIGMA, (8, 3)),
                 sigma=SIGMA)
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "all.csv",
                            "--out", tmp_path / "o2", "--no-plots", "--no-plan")
    report = json.loads((tmp_path / "o2" / "align.json").read_text())
    assert code == 0 and report["uncertainty_within_tolerance"] is True
    assert "cannot be trusted" not in stdout
    assert all(p["uncertainty"] < report["tolerance"] / 3 for p in report["points"])


def test_a_target_in_degrees_is_noted_and_stopped_by_the_strokes_with_every_output(tmp_path,
                                                                                   capsys):
    """alpha = 2 (degrees meant): SLSQP from the stroke-free pose ended outside the strokes and
    the run stopped with scipy's words, a joint '23.8 m beyond' and no output at all."""
    measured = points_at(full_pose(preset("3ppps"), MACHINES["3ppps"]))
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.2, 2.0, 0.0, 0.0])
    code, stdout, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                            "--out", tmp_path / "o", "--no-plots", "--no-plan")
    assert code == 3 and "stopped by a stroke" in err and "linesearch" not in err
    assert "align.target_pose.alpha = 2 rad (114.6 deg): in degrees?" in stdout
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["within_tolerance"] is False
    hi = {j["joint"]: j["stroke"] for j in report["joints"]}
    for j in report["joints"]:  # the reachable pose is within every stroke
        assert hi[j["joint"]][0] - 1e-9 <= j["reachable"] <= hi[j["joint"]][1] + 1e-9


def test_a_tolerance_in_mm_is_noted(tmp_path, capsys):
    measured = points_at(full_pose(preset("3ppps"), MACHINES["3ppps"]))
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, MACHINES["3ppps"], tolerance=0.5)
    code, stdout, _ = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                          "--out", tmp_path / "o", "--no-plots", "--no-plan")
    assert code == 0 and "align.tolerance = 0.5 m (500 mm): in mm?" in stdout


@pytest.mark.parametrize("past", [2e-12, 5e-10, 2e-9, 2e-6])
def test_a_start_past_its_stop_by_any_amount_within_the_noise_is_planned(tmp_path, capsys, past):
    """Past by less than the 1e-9 m STROKE_TOLERANCE the start was taken as on the stop, and
    the planner (1e-12 m) refused it: exit 2, no align.json (review)."""
    mech = preset("3ppps")
    q6 = full_pose(mech, MACHINES["3ppps"])
    rng = np.random.default_rng(5)
    measured = points_at(q6) + rng.normal(0.0, SIGMA, (len(NOMINAL), 3))
    cfg = AlignConfig(sigma=SIGMA, target_pose=dict(zip(POSE, MACHINES["3ppps"], strict=True)),
                      tolerance=5e-4)
    first = align_points(mech, Limits.defaults(mech), cfg, point_set(NOMINAL),
                         point_set(measured), None)
    j = mech.joint_names.index("Az")
    lo = float(Limits.defaults(mech).stroke[j, 0])
    hi = float(first.measured_d[j]) - past
    write_points(tmp_path / "measured.csv", NAMES, measured, sigma=SIGMA)
    case = case_3ppps(tmp_path, [0.0, 0.0, 1.20, 0.001, 0.0, 0.0])
    case.write_text(case.read_text() + f"\n[limits]\nstroke.Az = [{lo!r}, {hi!r}]\n"
                    "[plan]\ngrid = 60\n")
    code, _, err = run(capsys, "align", case, "--measured", tmp_path / "measured.csv",
                       "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err
    report = json.loads((tmp_path / "o" / "align.json").read_text())
    assert report["joints"][j]["start"] <= hi and report["motion"]["status"] == "ok"
